"""Shooting continuation of the driveline's orbits (geardyn.driveline.orbits).

Case IV, zeta = 0.013. At w_bar = 0.9 the double-sided period-1 orbit
(delta_4 0.0553 / 0.0345 / -0.0551 mm, Floquet multiplier -1.68) and a period-2 orbit
(multiplier -3.27) are started from the states below - both found by
``geardyn.monodromy.periodic_orbit`` from the NS down-sweep state at 0.9
(``simulate_sweep(p, [0.93, 0.915, 0.90], "down")``, as in tests/test_simulate.py), here
rounded to 6 digits: the tests check that the corrector converges from them. The full
range 0.80 -> 1.00 is run by benchmarks/bench_orbits.py.
"""
import numpy as np
import pandas as pd
import pytest

import geardyn
from geardyn.engine import rk
from geardyn.driveline.orbits import orbit_bifurcation, orbit_response
from geardyn.engine import orbits as ob
from geardyn.driveline.response import simulate, steady_state

P = geardyn.paper_parameters("IV", zeta=0.013)
S = geardyn.Driveline(P).system()
Y_DOUBLE = np.array([2.21191e-01, 1.25927e-02, -3.76778e-05, 6.35539e-05, -2.91166e-01,
                     -2.32551e+01, 5.81225e+00, -3.23988e-02, 8.13513e-04, -8.71306e+00])
Y_PERIOD2 = np.array([2.21183e-01, 1.25947e-02, -3.64193e-05, 6.37992e-05, -2.91164e-01,
                      -2.32562e+01, 5.74990e+00, -2.94533e-02, 5.04842e-03, -8.66984e+00])


def test_double_sided_period1_orbit_at_0p9():
    res = orbit_response(P, 0.9, 0.9001, y0=Y_DOUBLE, switch=False)
    df = res.to_frame()
    r = df.iloc[0]
    assert r.wbar == 0.9 and r.period == 1 and r.branch == 0
    assert r.d4_max == pytest.approx(0.0553, abs=5e-5)
    assert r.d4_mean == pytest.approx(0.0345, abs=5e-5)
    assert r.d4_min == pytest.approx(-0.0551, abs=5e-5)
    assert r.regime == "double" and not r.stable
    mu0 = r.multipliers[0]
    assert abs(mu0.imag) < 1e-12 and mu0.real == pytest.approx(-1.683, abs=1e-3)
    assert r.max_multiplier == pytest.approx(1.683, abs=1e-3)
    assert r.residual < 5e-9                       # an orbit of the equations
    assert res.completed and df.wbar.iloc[-1] == 0.9001
    # the shape figures overlay with hbm_response
    for c in ("wbar", "d4_max", "d4_mean", "d4_min", "regime", "stable", "max_multiplier",
              "multipliers", "period", "bifurcation", "branch"):
        assert c in df.columns


def test_period2_orbit_at_0p9():
    df = orbit_response(P, 0.9, 0.90002, y0=Y_PERIOD2, period=2, switch=False)
    r = df.to_frame().iloc[0]
    assert r.period == 2 and r.regime == "double" and not r.stable
    assert r.multipliers[0].real == pytest.approx(-3.272, abs=2e-3)
    # a true period-2 orbit: the one-period return misses by far more than the tolerance
    w = 0.9 * S.omega_ref
    y = np.array(r.state)
    one = rk.Integrator(S, tol=1e-10).run(w, 0.0, 2 * np.pi / w, y).y
    d1 = np.sqrt(np.mean(((one - y) / rk.state_scale(S, w)) ** 2))
    assert d1 > 1e-3 and r.residual < 5e-9


@pytest.fixture(scope="module")
def pd_near_0p9014():
    """The period-1 branch 0.90125 -> 0.90145 through its period doubling, and the switched
    period-2 branch (its doublings are not followed: max_period=2)."""
    return orbit_response(P, 0.90125, 0.90145, y0=Y_DOUBLE, max_period=2)


def test_period_doubling_located_and_switched(pd_near_0p9014):
    res = pd_near_0p9014
    df = res.to_frame()
    pds = [b for b in res.bifurcations if b["type"] == "pd" and b["period"] == 1]
    assert len(pds) == 1
    pd1 = pds[0]
    assert pd1["wbar"] == pytest.approx(0.901358, abs=2e-6)
    assert pd1["lam_error_bound"] <= 1e-8
    assert abs(pd1["multiplier"] + 1) < 1e-5 and pd1["switched"]
    row = df[(df.branch == 0) & (df.bifurcation == "pd")]
    assert len(row) == 1 and row.wbar.iloc[0] == pd1["wbar"]
    # the period-1 orbit is unstable below the PD (multiplier < -1), stable above
    b0 = df[df.branch == 0]
    below, above = b0[b0.wbar < pd1["wbar"] - 1e-7], b0[b0.wbar > pd1["wbar"] + 1e-7]
    assert not below.stable.any() and above.stable.all()
    assert all(m[0].real < -1 for m in below.multipliers)
    # the period-2 branch: its own id, parent 0, starts at the PD, runs below it and is
    # stable there (a supercritical doubling), with distinct period-2 orbits
    b1 = df[df.branch == 1]
    assert (b1.period == 2).all() and (b1.parent == 0).all()
    assert b1.wbar.iloc[0] == pd1["wbar"] and (b1.wbar.iloc[1:] < pd1["wbar"]).all()
    assert b1.iloc[1:3].stable.all()
    d4_p1 = np.interp(b1.wbar.iloc[1:], b0.wbar, b0.d4_max)
    assert (b1.d4_max.iloc[1:] > d4_p1 + 1e-5).all()     # the period-2 orbit swings further
    fam = res.family
    sub = [q.sub_distance for q in fam.branches[1].points[1:]]
    assert min(sub) > 1e-3
    (chain,) = res.cascades
    assert chain["periods"] == [1] and pd1["child"] == 1   # period 2's own PD lies below
    assert res.completed


def test_period_doubling_location_is_repeatable():
    """The PD found with the map 10x looser (tol 1e-10, tangents 1e-7): the same w_bar to
    well below 1e-6 (located to <= 1e-6 is a property of the computation, not only of the
    bracket)."""
    df = orbit_response(P, 0.9013, 0.9014, y0=Y_DOUBLE, switch=False, tol=1e-10,
                        tangent_tol=1e-7)
    (pd1,) = [b for b in df.bifurcations if b["type"] == "pd"]
    assert pd1["wbar"] == pytest.approx(0.9013577, abs=3e-7)


def test_multipliers_against_finite_difference_monodromy():
    """The multipliers of a branch point against the eigenvalues of the central-difference
    Jacobian of the shooting map (plain integrations at 1e-12, steps 1e-4 x scale: the
    map is smooth to ~5e-11 there, so the differences carry ~1e-6 of noise)."""
    df = orbit_response(P, 0.9, 0.9001, y0=Y_DOUBLE, switch=False, max_points=2, warn=False)
    y = np.array(df["state"].iloc[0])
    M = ob.ShootingMap(S, tol=1e-12)
    sc = rk.state_scale(S, 0.9 * S.omega_ref)
    cols = []
    for j in range(y.size):
        e = np.zeros(y.size)
        e[j] = 1e-4 * sc[j]
        cols.append((M.evaluate(y + e, 0.9, 1).value - M.evaluate(y - e, 0.9, 1).value)
                    / (2 * e[j]))
    mu_fd = np.linalg.eigvals(np.column_stack(cols))
    mu_fd = mu_fd[np.argsort(-np.abs(mu_fd))]
    mu = np.array(df["multipliers"].iloc[0])
    assert np.allclose(mu[:3], mu_fd[:3], rtol=3e-5, atol=1e-6), (mu[:3], mu_fd[:3])
    # and the largest one is far from what a 10x coarser difference would give
    assert abs(mu[0] - (-1.6826)) < 1e-4


def test_shooting_against_the_time_integration():
    """w_bar = 0.93, single-sided impacts, stable: the NS steady state (geardyn.simulate)
    is the shooting orbit, and the NS started on the shooting state returns to it."""
    row = steady_state(P, 0.93)
    assert row["converged"] and row["regime"] == "single"
    df = orbit_response(P, 0.93, 0.9301, y0=row["state"], switch=False)
    r = df.to_frame().iloc[0]
    assert r.stable and r.regime == "single" and r.period == 1
    w = 0.93 * S.omega_ref
    s = rk.state_scale(S, w)
    y = np.array(r.state)
    assert np.sqrt(np.mean(((y - row["state"]) / s) ** 2)) < 1e-3
    sim = simulate(P, 0.93, 8, x0=y, samples_per_period=512, tol=1e-10)
    d = np.sqrt(np.mean(((sim.strobe - y) / s) ** 2, axis=1))
    assert d.max() < 1e-7
    # extrema on the dense interpolant bound the sampled ones, and agree closely
    d4 = sim.d4[-513:] * 1e3
    assert r.d4_max >= d4.max() - 1e-9 and r.d4_min <= d4.min() + 1e-9
    assert abs(r.d4_max - d4.max()) < 2e-5 and abs(r.d4_min - d4.min()) < 2e-5
    assert abs(row["d4_max"] - r.d4_max) < 1e-4 and abs(row["d4_min"] - r.d4_min) < 1e-4


def test_orbit_bifurcation_in_k_C4():
    res = orbit_bifurcation(P, "k_C4", 1.0, 1.01, wbar=0.85, switch=False)
    df = res.to_frame()
    assert list(df.columns[:3]) == ["ratio", "value", "d4_max"]
    assert res.completed and df.ratio.iloc[0] == 1.0 and df.ratio.iloc[-1] == 1.01
    assert np.allclose(df.value, df.ratio * P.k_C4)
    assert df.stable.all() and (df.regime == "none").all()
    assert res.parameter == "k_C4" and res.fixed_wbar == 0.85
    assert not res.bifurcations


def test_failed_start_is_reported():
    with pytest.warns(UserWarning, match="^orbit_response: no orbit was traced"):
        df = orbit_response(P, 0.9, 0.91, y0=Y_DOUBLE * 1.5, start_max_iter=1)
    assert len(df) == 0 and not df.completed
    assert df.stop_reasons[0].startswith("no period-1 orbit found")


def test_bad_options_and_ranges():
    with pytest.raises(ValueError, match="^ds_maxx: unknown option"):
        orbit_response(P, 0.9, 0.91, ds_maxx=1.0)
    with pytest.raises(ValueError, match="^wbar_end: must differ"):
        orbit_response(P, 0.9, 0.9)
    with pytest.raises(ValueError, match="^wbar_start: must be a positive"):
        orbit_response(P, -0.9, 0.9)
    with pytest.raises(ValueError, match="^start: 0.95 lies outside"):
        orbit_response(P, 0.9, 0.91, start=0.95)
    with pytest.raises(ValueError, match="^y0: must be 10 finite numbers"):
        orbit_response(P, 0.9, 0.91, y0=[1.0, 2.0])
    with pytest.raises(ValueError, match="^tol: must be a positive number"):
        orbit_response(P, 0.9, 0.91, tol=0.0)
    with pytest.raises(ValueError, match="^max_period: must be an integer >= 1, got 1.5"):
        orbit_response(P, 0.9, 0.91, max_period=1.5)
    with pytest.raises(ValueError, match="^period: must be a positive integer"):
        orbit_response(P, 0.9, 0.91, period=0)
    with pytest.raises(ValueError, match="^start_tol: must be a positive number"):
        orbit_response(P, 0.9, 0.91, start_tol=-1.0)
    with pytest.raises(ValueError, match="^period: must be a positive integer"):
        orbit_bifurcation(P, "T_Du", 0.9, 1.1, period=0)
    with pytest.raises(ValueError, match="^parameter: 'k_x' is not a scalar parameter of "
                                         "the paper's driveline"):
        orbit_bifurcation(P, "k_x", 0.9, 1.1)
    with pytest.raises(ValueError, match="^ratio_end: zeta at ratio 100"):
        orbit_bifurcation(P, "zeta", 1.0, 100.0)
    with pytest.raises(ValueError, match="^wbar: must be a positive"):
        orbit_bifurcation(P, "T_Du", 0.9, 1.1, wbar=0.0)
    with pytest.raises(TypeError, match="^params"):
        orbit_response(S, 0.9, 0.91)


def test_table_concatenates():
    """The rows of two runs concatenate."""
    a = orbit_response(P, 0.85, 0.8501, switch=False)
    b = orbit_response(P, 0.8501, 0.8502, switch=False)
    assert len(pd.concat([a.to_frame(), b.to_frame()])) == len(a) + len(b)


def test_response_holds_the_impacting_family():
    """orbit_response starts also from the impacting HBM solutions: over 0.895-0.905 the
    trace from the range's end stays quiet, and the double-sided period-1 family (delta_4
    ~ +-0.055 mm, a multiplier ~ -1.7 at 0.9, unstable) comes from the HBM start, as a
    branch of its own; without the impacting starts it is missing."""
    kw = dict(max_points=6, switch=False, impacting_points=8, warn=False)   # traces cut short
    res = orbit_response(P, 0.895, 0.905, **kw)
    df = res.to_frame()
    starts = res.impacting_starts
    assert starts and any(s["traced"] for s in starts), starts
    fam = df[df.branch == next(s["branch"] for s in starts if s["traced"])]
    assert len(fam) >= 8 and (fam.regime == "double").all()
    assert not fam.stable.any()
    assert (fam.residual < 1e-6).all()
    near = fam.iloc[int(np.argmin(np.abs(fam.wbar.to_numpy() - 0.9)))]
    lead = near.multipliers[0]
    assert abs(lead.imag) < 1e-6 and -2.5 < lead.real < -1.2, lead
    assert (df[df.branch == 0].regime == "none").all()
    quiet = orbit_response(P, 0.895, 0.905, impacting_starts=False, **kw)
    assert quiet.impacting_starts == [] and (quiet["regime"] == "none").all()
    with pytest.raises(ValueError, match="impacting_points"):
        orbit_response(P, 0.895, 0.905, impacting_points=-1)
