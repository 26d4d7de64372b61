"""Frequency responses and sweeps (geardyn.driveline.response).

* hbm_response on the paper's Case IV at zeta = 0.013 (N_max = 3, eta = 2: harmonics up to
  3 w, a branch with one S-shaped resonance and two folds): the table is
  the branch (statistics recomputed from the harmonics, regimes from d4_min).
* hbm_sweep up and down: each jumps where the branch folds (up: upper fold, down: lower
  fold), lands on the other stable part at a crossing of the jump frequency, and never
  visits an unstable point.
* sweep_path on synthetic S-curves with known answers.
"""
import numpy as np
import pytest

import geardyn
from geardyn.driveline.measures import classify_regime
from geardyn.driveline.response import COLUMNS, hbm_response, hbm_sweep, sweep_path
from geardyn.engine.shooting import return_residual

P = geardyn.paper_parameters(zeta=0.013)


@pytest.fixture(scope="module")
def up_response():
    return hbm_response(P, 0.8, 1.05, nmax=3, eta=2, stability="hill", verify=False)


@pytest.fixture(scope="module")
def down_response():
    return hbm_response(P, 1.05, 0.8, nmax=3, eta=2, stability="hill", verify=False)


def test_response_table_is_the_branch(up_response):
    resp = up_response
    assert resp.completed, resp.stop_reason
    assert tuple(resp.columns) == COLUMNS
    br = resp.branch
    assert len(br) == len(resp)
    df = resp.to_frame()
    assert df.wbar.iloc[0] == 0.8 and abs(df.wbar.iloc[-1] - 1.05) < 1e-15
    for i in range(0, len(df), 7):
        d4 = br.time(i, "d4", n_samples=1024) * 1e3    # mm
        assert np.isclose(d4.max(), df.d4_max[i], rtol=0, atol=1e-12)
        assert np.isclose(d4.min(), df.d4_min[i], rtol=0, atol=1e-12)
        assert np.isclose(d4.mean(), df.d4_mean[i], rtol=0, atol=1e-12)
        assert df.regime[i] == classify_regime(df.d4_min[i] * 1e-3, P.b)
        # the requested (N = 3, eta = 2) layout: harmonics 0..6 of w/2, the odd ones (the
        # sub-harmonics) zero, forcing at harmonic 2
        X = br.harmonics(i)
        assert X.shape == (13, 5)
        assert np.all(X[br.requested.harmonic_of_row % 2 == 1] == 0.0)
    assert df.newton_iterations.min() >= 0
    assert set(df.regime) <= {"none", "single", "double"}
    # Case IV at zeta = 0.013 has single-sided impacts on the upper branch (Fig. 7)
    assert (df.regime == "single").any()


def fold_rows(df):
    return [i for i in range(len(df)) if df["fold"][i]]


@pytest.mark.parametrize("direction", ["up", "down"])
def test_sweep_jumps_at_the_folds(direction, up_response, down_response):
    resp = up_response if direction == "up" else down_response
    sgn = 1.0 if direction == "up" else -1.0
    sw = hbm_sweep(P, 0.8, 1.05, direction=direction, response=resp)
    assert sw.direction == direction
    sw, resp = sw.to_frame(), resp.to_frame()         # the rows
    w = sw.wbar.to_numpy()
    assert np.all(sgn * np.diff(w) > 0)                 # monotonic in the sweep direction
    assert sw.stable.all()                              # a sweep only follows stable points
    assert w[0] == resp.wbar.iloc[0] and w[-1] == resp.wbar.iloc[-1]
    folds = fold_rows(resp)
    assert len(folds) == 2
    # the fold where the branch turns back against the sweep direction comes first
    f = folds[0]
    jumps = np.nonzero(sw.jump.to_numpy())[0]
    assert len(jumps) == 1
    k = jumps[0]
    dep, land = sw.branch_index[k - 1], sw.branch_index[k]
    # departure: the last stable point before the fold, within the fold's bracket
    assert dep == f - 1
    assert abs(sw.wbar[k - 1] - resp.wbar[f]) < 1e-4
    # landing: past the other fold, on the segment that crosses the departure frequency
    assert land > folds[1]
    lo, hi = sorted((resp.wbar[land - 1], resp.wbar[land]))
    assert lo <= sw.wbar[k - 1] <= hi
    # up: jump up onto the resonant (impacting) branch; down: drop off it
    jump_d4 = sw.d4_max[k] - sw.d4_max[k - 1]
    assert jump_d4 * sgn > 0
    print(f"{direction}-sweep jump at wbar={sw.wbar[k - 1]:.6f} (fold {f}: "
          f"{resp.wbar[f]:.6f}), lands at {sw.wbar[k]:.6f}, d4_max {sw.d4_max[k - 1]:.5f} -> "
          f"{sw.d4_max[k]:.5f} mm")


def test_up_and_down_sweeps_share_the_fold_frequencies(up_response, down_response):
    """The same branch traced both ways: the up-sweep jumps at the upper fold, the down
    sweep at the lower one, and the two fold frequencies agree between the traces."""
    fu = sorted(up_response["wbar"][fold_rows(up_response)])
    fd = sorted(down_response["wbar"][fold_rows(down_response)])
    assert np.allclose(fu, fd, rtol=0, atol=1e-4)
    up = hbm_sweep(P, 0.8, 1.05, "up", response=up_response)
    down = hbm_sweep(P, 0.8, 1.05, "down", response=down_response)
    w_up = up["wbar"][np.nonzero(up["jump"].to_numpy())[0][0] - 1]
    w_down = down["wbar"][np.nonzero(down["jump"].to_numpy())[0][0] - 1]
    assert abs(w_up - fu[1]) < 1e-4 and abs(w_down - fd[0]) < 1e-4
    assert w_down < w_up                               # a hysteresis loop


# ---------------------------------------------------------------- synthetic S-curves
def s_curve(n1=11, n2=9, n3=13):
    """lam rising 0 -> 1.03, falling to 0.47 (unstable), rising to 1.52 (stable)."""
    a = np.linspace(0.0, 1.03, n1)
    b = np.linspace(1.03, 0.47, n2 + 2)[1:-1]
    c = np.linspace(0.47, 1.52, n3)
    lam = np.concatenate([a, b, c])
    stable = np.concatenate([np.ones(n1, bool), np.zeros(n2, bool), np.ones(n3, bool)])
    stable[n1 + n2] = False                        # the lower fold point itself
    return lam, stable, (n1, n2, n3)


def test_sweep_path_up_s_curve():
    lam, stable, (n1, n2, n3) = s_curve()
    idx, jumps = sweep_path(lam, stable, +1)
    # first segment to its fold, then onto the third segment just past lam = 1.03
    third = n1 + n2 + np.nonzero(lam[n1 + n2:] > 1.03)[0][0]
    expect = list(range(n1)) + list(range(third, lam.size))
    assert idx.tolist() == expect
    assert jumps.tolist() == [False] * n1 + [True] + [False] * (lam.size - third - 1)
    assert np.all(np.diff(lam[idx]) > 0)


def test_sweep_path_down_s_curve():
    """The same S traced from its top end: down the third segment to the lower fold,
    then a jump onto the first segment just below lam = 0.47."""
    lam, stable, (n1, n2, n3) = s_curve()
    lam, stable = lam[::-1].copy(), stable[::-1].copy()
    stable[n3 - 1] = True                          # (re-mark: folds at both ends of b)
    stable[n3] = False
    idx, jumps = sweep_path(lam, stable, -1)
    first = n3 + n2 + np.nonzero(lam[n3 + n2:] < 0.47)[0][0]
    assert idx.tolist() == list(range(n3)) + list(range(first, lam.size))
    assert jumps.sum() == 1 and jumps[n3]
    assert np.all(np.diff(lam[idx]) < 0)


def test_sweep_path_two_loops():
    """Two successive hysteresis loops: two jumps, both up in lam's ordering."""
    up1 = np.linspace(0.0, 1.0, 6)
    back1 = np.linspace(0.95, 0.75, 5)
    up2 = np.linspace(0.8, 2.0, 7)
    back2 = np.linspace(1.9, 1.5, 5)
    up3 = np.linspace(1.6, 3.0, 8)
    lam = np.concatenate([up1, back1, up2, back2, up3])
    stable = np.concatenate([np.ones(6, bool), np.zeros(5, bool), np.ones(7, bool),
                             np.zeros(5, bool), np.ones(8, bool)])
    idx, jumps = sweep_path(lam, stable, +1)
    assert jumps.sum() == 2
    # lam = 1.0 and 2.0 lie on both the old and the new segment: those jumps land at the
    # very frequency they leave
    k = np.nonzero(jumps)[0]
    assert np.allclose(lam[idx[k]], lam[idx[k - 1]]) and np.allclose(lam[idx[k]], [1.0, 2.0])
    assert np.all(np.diff(lam[idx])[~jumps[1:]] > 0) and np.all(stable[idx])
    assert idx.tolist() == list(range(6)) + list(range(12, 18)) + list(range(25, 31))


def test_sweep_path_stops_where_nothing_stable_runs_on():
    """Stability lost without a fold (e.g. a period doubling): the period-1 branch offers
    no stable continuation at that frequency, so the path ends at the last stable point
    (it never walks through unstable points)."""
    lam = np.linspace(0, 1, 21)
    stable = np.ones(21, bool)
    stable[12:16] = False
    idx, jumps = sweep_path(lam, stable, +1)
    assert idx.tolist() == list(range(12)) and not jumps.any()


# ------------------------------------------------------------------------- inputs
def test_bad_inputs():
    with pytest.raises(TypeError, match="params"):
        hbm_response({"zeta": 0.013})
    with pytest.raises(ValueError, match="direction"):
        hbm_sweep(P, direction="sideways")
    resp = hbm_response(P, 0.8, 0.82, nmax=2, eta=1, stability=False)
    with pytest.raises(ValueError, match="response"):
        hbm_sweep(P, 0.8, 0.82, "up", nmax=2, eta=1, response=resp)


def test_verify_adds_the_return_residual():
    p = geardyn.paper_parameters(case="IV", zeta=0.013)
    df = geardyn.hbm_response(p, 0.80, 0.83, nmax=3, eta=2, verify=True)
    assert "return_residual" in df.columns and df.settings["verify"]
    r = df["return_residual"].to_numpy()
    # far below resonance, no impact: the HBM points are orbits to the truncation level
    assert np.all(np.isfinite(r)) and r.max() < 2e-3
    br = df.branch
    assert r[len(r) // 2] == return_residual(br, len(r) // 2)
    assert "return_residual" not in geardyn.hbm_response(p, 0.80, 0.81, verify=False).columns
    default = geardyn.hbm_response(p, 0.80, 0.81)        # the check is on by default
    assert {"return_residual", "orbit", "motion_ok", "mu_max"} <= set(default.columns)


def test_ns_impact_intervals_locate_the_switches_of_each_sweep(monkeypatch):
    """A hysteretic synthetic motion: from a motion that does not impact, the gear impacts
    for 0.9123 <= w_bar <= 0.95; from one that impacts, down to 0.9011. The up-sweep's
    interval is [0.9123, 0.95], the down-sweep's [0.9011, 0.95], the union the latter; the
    edges are located to xtol between the grid's rows (step 0.01), carrying the state of
    the un-switched side (from the switched side's state the down edge would be ~0.9097,
    the top of its bracket). A sweep that starts or ends impacting has its interval end
    at the first or last frequency; a motion without a regime is an error."""
    import pandas as pd
    from geardyn.driveline import response as R
    from geardyn.driveline.results import TimeSweep

    def motion(w, state):
        hit = 0.9123 <= w <= 0.95 or (state[0] > 0.5 and 0.9011 <= w <= 0.95)
        return dict(wbar=w, regime="double" if hit else "none", state=np.array([float(hit)]))

    def sweep(params, wbar, direction="up", **options):
        s, rows = np.zeros(1), []
        for w in (sorted(wbar) if direction == "up" else sorted(wbar)[::-1]):
            rows.append(motion(w, s))
            s = rows[-1]["state"]
        return TimeSweep(pd.DataFrame(rows), final_state=list(s), direction=direction)

    monkeypatch.setattr(R, "steady_state", lambda params, w, x0=None, **o: motion(w, x0))
    monkeypatch.setattr(R, "simulate_sweep", sweep)
    grid = np.round(np.arange(0.85, 1.0001, 0.01), 6)
    xtol = 1e-3
    up = R.ns_impact_intervals(P, grid, directions="up", xtol=xtol)
    (lo, hi), = up["intervals"]
    assert abs(lo - 0.9123) <= xtol / 2 and abs(hi - 0.95) <= xtol / 2
    assert [e["impacts_after"] for e in up["edges"]["up"]] == [True, False]
    both = R.ns_impact_intervals(P, grid, xtol=xtol)
    assert set(both["sweeps"]) == {"up", "down"}
    (lo, hi), = both["intervals"]
    assert abs(lo - 0.9011) <= xtol / 2 and abs(hi - 0.95) <= xtol / 2
    assert abs(both["length"] - (0.95 - 0.9011)) <= xtol
    assert both["evaluations"] == 4 * 4          # four edges, 0.01 -> <= 1e-3 in 4 halvings
    # starting inside the impact range (up from 0.92) and ending inside it (up to 0.94)
    (lo, hi), = R.ns_impact_intervals(P, grid[grid >= 0.915], directions="up", xtol=xtol)["intervals"]
    assert lo == 0.92 and abs(hi - 0.95) <= xtol / 2
    (lo, hi), = R.ns_impact_intervals(P, grid[grid <= 0.945], directions="up", xtol=xtol)["intervals"]
    assert abs(lo - 0.9123) <= xtol / 2 and hi == 0.94
    def no_regime_at_093(*a, **k):
        sw = sweep(*a, **k)
        return sw.replace(table=sw.to_frame().assign(
            regime=lambda d: d.regime.where(d.wbar != 0.93, None)))
    monkeypatch.setattr(R, "simulate_sweep", no_regime_at_093)
    with pytest.raises(ValueError, match=r"w_bar = 0.93 \(up-sweep\) has no impact regime"):
        R.ns_impact_intervals(P, grid, directions="up")
    for bad in ({"progress": True}, {"interval": 0.05}, {"tol": "x"}, {"tolerance": 1e-6}):
        with pytest.raises(ValueError, match=list(bad)[0]):
            R.ns_impact_intervals(P, grid, **bad)
    with pytest.raises(ValueError, match="directions: 'up', 'down' or both"):
        R.ns_impact_intervals(P, grid, directions=("up", "sideways"))
    with pytest.raises(ValueError, match="xtol"):
        R.ns_impact_intervals(P, grid, xtol=0)
