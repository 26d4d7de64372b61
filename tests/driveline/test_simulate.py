"""Time-domain simulation and NS sweeps (geardyn.driveline.response, NS side): time histories, the energy
balance over a steady period, the start state, steady-state detection, and the paper's
coexisting responses at w_bar = 0.9 (Case IV, zeta = 0.013).
"""
import numpy as np
import pandas as pd
import pytest

import geardyn
from geardyn.engine import shooting as mo
from geardyn.engine import rk
from geardyn.driveline.response import harmonic_guess, simulate, simulate_sweep, steady_state
from geardyn.driveline.results import TimeSweep
from geardyn.engine.energy import energy_balance
from geardyn.engine.starts import linear_start, static_equilibrium

P = geardyn.paper_parameters("IV", zeta=0.013)
DL = geardyn.Driveline(P)
S = DL.system()


def test_simulate_history():
    sim = simulate(P, 0.9, 3, samples_per_period=64)
    T = 2 * np.pi / (0.9 * P.omega_n)
    assert sim.t.shape == (3 * 64 + 1,) and np.isclose(sim.t[-1], 3 * T)
    assert sim.q.shape == (5, sim.t.size) and sim.theta.shape == (6, sim.t.size)
    assert np.array_equal(sim.d4, sim.q[2])
    # physical angles: D theta = q and the rigid-body gauge r^T M theta = 0
    assert np.allclose(DL.D @ sim.theta, sim.q, rtol=0, atol=1e-12)
    assert np.max(np.abs(DL.r @ DL.M @ sim.theta)) < 1e-12
    assert np.array_equal(sim.strobe[-1], sim.y_end) and np.array_equal(sim.strobe[0], sim.y0)
    assert np.allclose(sim.q[:, -1], sim.y_end[:5], rtol=0, atol=1e-15)
    assert sim["d4"] is sim.d4  # dict-like access
    # same inputs, same numbers
    again = simulate(P, 0.9, 3, samples_per_period=64)
    assert np.array_equal(again.q, sim.q)


def test_simulate_system_input_and_rk4():
    """A System is accepted (wbar = w/omega_ref); RK4 with a fine step agrees with DP5."""
    a = simulate(S, 0.95, 2, samples_per_period=32, tol=1e-9)
    assert a.theta is None
    b = simulate(S, 0.95, 2, samples_per_period=32, method="RK4", h=2e-6)
    sc = rk.state_scale(S, 0.95 * S.omega_ref)
    assert np.max(np.abs(a.y_end - b.y_end) / sc) < 1e-6
    assert np.max(np.abs(a.d4 - b.d4)) < 1e-11  # m


def test_static_equilibrium():
    """Mean loads only: the unloaded gear rests on its drive flank compressed by its drag,
    rho_u - b/2 = F0_u / k_g (0.75 um for Case IV), and the engaged mesh carries the rest."""
    x = static_equilibrium(S)
    f, _, _ = S.nonlinear(x[:, None], np.zeros((5, 1)))
    assert np.allclose(S.K @ x + S.W.T @ f[:, 0], S.F0, rtol=0, atol=1e-8 * np.abs(S.F0).max())
    assert np.isclose(x[2] - P.b / 2, S.F0[2] / P.k_g, rtol=1e-6)
    assert np.isclose((x[2] - P.b / 2) * 1e6, P.T_Du / P.R_ou / P.k_g * 1e6, rtol=0.01)
    assert x[3] > P.b / 2


def _energy_terms(y0, wbar, spp=4096):
    """The energy identity over one period from y0 (geardyn.engine.energy.energy_balance:
    input, modal damping, element works, stored-energy change), with the work of the
    constant loads (drags) and of the springs apart."""
    w = wbar * S.omega_ref
    sim = simulate(S, wbar, 1, x0=y0, samples_per_period=spp, tol=1e-9)
    t, q, qd = sim.t, sim.q, sim.qdot
    eb = energy_balance(S, t, w, q.T, qd.T, periodic=False)
    trap = lambda z: np.trapezoid(z, t)   # noqa: E731  (periodic integrands)
    drags = trap(S.F0 @ qd)
    return dict(work=eb.work_in - drags,  # the harmonic part of T_E (Eq. 9)
                damping=eb.damping, clutch=eb.elements[0],
                gears=eb.elements[1] + eb.elements[2], stored=eb.stored,
                residual=eb.residual, drags=drags,
                springs=trap(np.einsum("nt,nm,mt->t", qd, S.K, q)))


@pytest.mark.parametrize("wbar,regime", [(0.9, "none"), (0.93, "single")])
def test_energy_balance_over_a_steady_period(wbar, regime):
    """Over a steady period the work of the engine torque harmonic equals the energy
    dissipated by the modal damping C and the clutch hysteresis:
    int F_harm . q' dt = int q'^T C q' dt + int T_C delta_1' dt, while drags, springs
    and the (conservative) gear meshes integrate to zero. Tolerance: 1e-6 of the work."""
    row = steady_state(P, wbar)
    assert row["converged"] and row["regime"] == regime
    po = mo.periodic_orbit(S, wbar * S.omega_ref, row["state"], tol=1e-9, res_tol=1e-8)
    assert po.converged
    e = _energy_terms(po.y0, wbar)
    assert e["work"] > 0 and e["damping"] > 0 and e["clutch"] > 0
    resid = e["work"] - e["damping"] - e["clutch"]
    assert abs(resid) < 1e-6 * e["work"], e
    assert abs(e["residual"]) < 1e-6, e
    for k in ("gears", "drags", "springs", "stored"):
        assert abs(e[k]) < 1e-6 * e["work"], (k, e)


def test_energy_balance_fails_off_the_orbit():
    """The same balance over the first period from the linear start (not periodic yet)
    does not close: the check can fail."""
    e = _energy_terms(linear_start(S, 0.9 * S.omega_ref), 0.9, spp=1024)
    assert abs(e["work"] - e["damping"] - e["clutch"]) > 1e-3 * e["work"]
    # ... because energy is being stored: the full identity still closes
    assert abs(e["stored"]) > 1e-3 * e["work"] and abs(e["residual"]) < 1e-5


def test_steady_state_accelerated_matches_pure_integration():
    """The shooting acceleration changes the cost, not the answer: at w_bar = 0.9 the
    steady delta_4 statistics equal those of plain integration until the Poincaré state
    stops changing (~150 periods from the linear start, against 4 with shooting)."""
    a = steady_state(P, 0.9, tol=1e-6)
    b = steady_state(P, 0.9, tol=1e-6, accelerate=False, verify_stability=False,
                     ss_tol=1e-4, max_periods=2000)
    assert a["converged"] and a["accelerated"] and a["periods"] < 20
    assert b["converged"] and not b["accelerated"] and b["periods"] > 50
    for k in ("d4_max", "d4_min", "d4_mean"):
        assert abs(a[k] - b[k]) < 1e-5, k   # mm: 0.01 um
    assert a["multiplicity"] == b["multiplicity"] == 1
    assert 0.98 < a["max_multiplier"] < 1.0


def test_not_settled_is_flagged():
    row = steady_state(P, 0.9, accelerate=False, max_periods=5)
    assert not row["converged"] and row["multiplicity"] == 0
    assert row["message"].startswith("not steady within max_periods=5")


def test_sweep_columns_continuation_and_determinism():
    grid = [0.85, 0.86]
    sw = simulate_sweep(P, grid, "up", progress=False)
    assert isinstance(sw, TimeSweep) and sw.direction == "up"
    df = sw.to_frame()
    for c in ("wbar", "d4_max", "d4_mean", "d4_min", "regime", "periods", "converged",
              "seconds", "multiplicity", "state"):
        assert c in df.columns
    assert list(df.wbar) == grid and df.converged.all() and (df.regime == "none").all()
    assert np.allclose(sw.final_state, df.state.iloc[-1])
    assert np.vstack(df["state"].to_list()).shape == (2, 10)
    # same inputs, same numbers
    df2 = simulate_sweep(P, grid, "up", progress=False).to_frame()
    num = ["d4_max", "d4_mean", "d4_min", "periods", "multiplicity", "steps"]
    pd.testing.assert_frame_equal(df[num], df2[num])
    # restarting from the final state at the same frequency: already steady
    df3 = simulate_sweep(P, [0.86], "down", x0=sw.final_state, progress=False).to_frame()
    assert df3.converged.iloc[0] and df3.periods.iloc[0] <= 5
    assert abs(df3.d4_min.iloc[0] - df.d4_min.iloc[-1]) < 1e-5
    # pd.concat of sweeps' rows works
    assert len(pd.concat([df, df3])) == 3


def test_coexisting_responses_at_0p9():
    """Case IV, zeta = 0.013, w_bar = 0.9: arriving from below the response has no
    impact; arriving from above (through the jump near 0.91) it has double-sided
    impacts - the paper's coexisting responses (Figs. 4, 5, 11). The impacting response
    of this model is not periodic: it is chaotic (a positive largest Lyapunov exponent,
    many standard errors above zero), wandering near unstable orbits."""
    up = simulate_sweep(P, [0.88, 0.89, 0.90], "up", progress=False)
    down = simulate_sweep(P, [0.93, 0.915, 0.90], "down", progress=False)
    u, d = up.to_frame().iloc[-1], down.to_frame().iloc[-1]
    assert u.wbar == d.wbar == 0.9
    assert u.regime == "none" and u.converged and u.multiplicity == 1
    assert u.d4_min > 0.05 and u.d4_max < 0.0515                   # mm, on the drive flank
    assert d.regime == "double"
    assert d.d4_min < -0.05 and d.d4_max > 0.055                     # reaches the coast flank
    assert d.message.startswith("not settled")                       # bounded, stationary
    assert u.motion == "periodic" and u.motion_period == 1 and u.lyapunov < 0
    assert d.motion == "chaotic" and d.lyapunov > 5 * d.lyapunov_stderr > 0
    # one excitation period is 1/(0.9 * 60.6 Hz): more than 0.2 e-foldings per period
    assert d.lyapunov * 2 * np.pi / (0.9 * S.omega_ref) > 0.2
    assert down["regime"].iloc[1] == "single" and down["converged"].iloc[1]


def test_harmonic_guess_of_linear_orbit():
    """HBM initial guess from an NS state: the Fourier coefficients of the exact
    periodic orbit of a forced linear system (harmonic 1 of eta = 2 sits in row 2k)."""
    from geardyn.engine.hbm import HarmonicBasis
    from geardyn.engine.system import make_system
    s = make_system(np.diag([1.0, 0.5]), [[0.3, -0.1], [-0.1, 0.1]],
                    [[300.0, -100.0], [-100.0, 100.0]], [], F0=[1.0, 0.0],
                    harmonics=[(1.0, [2.0, 0.0], [0.0, 1.0])], omega_ref=10.0)
    w = 7.0
    X = np.linalg.solve(s.K - w ** 2 * s.M + 1j * w * s.C, s.Fc[0] - 1j * s.Fs[0])
    x_static = np.linalg.solve(s.K, s.F0)
    y0 = np.r_[x_static + X.real, (1j * w * X).real]
    basis = HarmonicBasis(4, eta=2, nt=64)
    C = harmonic_guess(s, w / 10.0, y0, basis, tol=1e-10)
    expect = np.zeros((basis.H, 2))
    expect[0] = x_static
    expect[3], expect[4] = X.real, -X.imag      # x = Re X cos(w t) - Im X sin(w t), k = 2
    assert np.allclose(C, expect, atol=1e-9)


def test_bad_input():
    with pytest.raises(ValueError, match="direction"):
        simulate_sweep(P, [0.9], "sideways", progress=False)
    with pytest.raises(ValueError, match="wbar"):
        simulate_sweep(P, [0.9, -1], progress=False)
    with pytest.raises(ValueError, match="bogus"):
        simulate_sweep(P, [0.9], progress=False, bogus=1)
    with pytest.raises(ValueError, match="periods"):
        simulate(P, 0.9, 0)
    with pytest.raises(ValueError, match="wbar"):
        simulate(P, float("nan"), 1)
    with pytest.raises(ValueError, match="x0"):
        simulate(P, 0.9, 1, x0=np.zeros(3))
    with pytest.raises(ValueError, match="x0"):
        simulate(P, 0.9, 1, x0="hot")
    with pytest.raises(ValueError, match="ss_tol"):
        steady_state(P, 0.9, ss_tol=-1)
    with pytest.raises(TypeError, match="params"):
        simulate("IV", 0.9, 1)


@pytest.fixture(scope="module")
def rattle_state():
    """The phase-zero state of the double-sided HBM solution at w_bar = 0.9 (Case IV,
    zeta = 0.013): a start on the chaotic rattle of the down-sweep."""
    df = geardyn.hbm_response(P, 0.95, 0.88, nmax=6, eta=2, stability="hill", verify=False,
                              measures=False)
    br = df.branch
    near = np.abs(df["wbar"].to_numpy() - 0.9)
    i = int(np.flatnonzero((df["regime"] == "double").to_numpy())[
        np.argmin(near[(df["regime"] == "double").to_numpy()])])
    return br.state(i)


def test_chaotic_rattle_power_comes_with_its_interval(rattle_state):
    """simulate_sweep(interval=0.05): a chaotic motion is integrated on until the 95 %
    batch-means interval of its rattle power is within 5 % of the mean; a tighter one
    (0.5 %, capped at 400 periods) on the same motion, over more periods, lands inside the
    first one's (widened by its own); a periodic motion has a zero half-width."""
    a = simulate_sweep(P, [0.9], "down", x0=rattle_state, progress=False, interval=0.05)
    r = a.to_frame().iloc[0]
    assert r["motion"] == "chaotic" and r["regime"] == "double"
    assert r["ci_periods"] >= 100 and r["ci_periods"] % 10 == 0
    assert 0 < r["rattle_power_hw"] <= 0.05 * r["rattle_power"]
    assert r["impact_energy_hw"] > 0
    b = simulate_sweep(P, [0.9], "down", x0=rattle_state, progress=False, interval=0.005,
                       max_interval_periods=400).to_frame().iloc[0]
    assert b["ci_periods"] > r["ci_periods"]
    assert b["rattle_power_hw"] < r["rattle_power_hw"]
    assert abs(b["rattle_power"] - r["rattle_power"]) <= r["rattle_power_hw"] + b["rattle_power_hw"]
    quiet = simulate_sweep(P, [0.85], "up", progress=False, interval=0.05).to_frame().iloc[0]
    assert quiet["motion"] == "periodic" and quiet["rattle_power_hw"] == 0.0
    with pytest.raises(ValueError, match="interval"):
        simulate_sweep(P, [0.9], progress=False, interval=-0.05)
    with pytest.raises(ValueError, match="max_interval_periods"):
        simulate_sweep(P, [0.9], progress=False, interval=0.05, max_interval_periods=5)
