"""Read-outs located on the branch (geardyn.driveline.located, geardyn.engine.locate).

The claims' jumps, impact ranges, peaks and excursions must not depend on the
continuation step. Case IV, zeta = 0.013, harmonics up to 6 w (the paper's N_max = 6,
eta = 2) over 0.85 - 0.95 (both folds of the resonance and the double-sided region),
traced with ds_max = 0.5 (default) and 0.25: every located value agrees to 1e-8, while
the point-based read-outs differ in the 4th digit. Plus the locator's own checks: a
corrected point lies on the branch, a located fold is an extremum of w_bar, a located
regime boundary has d4_min on the boundary.
"""
import numpy as np
import pytest

import geardyn
from geardyn.driveline import located as LC
from geardyn.driveline.measures import REGIME_TOL
from geardyn.engine import hbm
from geardyn.engine.locate import Locator

P = geardyn.paper_parameters(zeta=0.013)


@pytest.fixture(scope="module")
def traces():
    out = {}
    for ds_max in (0.5, 0.25):
        # Hill's verdict, the paper's method that the claims read (under Floquet's, the
        # impacting HBM solutions' stability has islands narrower than these steps)
        up = geardyn.hbm_response(P, 0.85, 0.95, nmax=6, eta=2, ds_max=ds_max,
                                  stability="hill", verify=False)
        down = geardyn.hbm_response(P, 0.95, 0.85, nmax=6, eta=2, ds_max=ds_max,
                                    stability="hill", verify=False)
        out[ds_max] = (up, down)
    return out


def test_located_values_do_not_depend_on_the_step(traces):
    vals = {}
    for ds_max, (up, down) in traces.items():
        su = geardyn.hbm_sweep(P, 0.85, 0.95, "up", response=up)
        sd = geardyn.hbm_sweep(P, 0.85, 0.95, "down", response=down)
        vals[ds_max] = dict(
            up=[j["at"] for j in LC.sweep_jumps(su, up)],
            down=[j["at"] for j in LC.sweep_jumps(sd, down)],
            length=LC.impact_length(up, P.b),
            peak=LC.stable_extreme(up, "d4_max"),
            low=LC.stable_extreme(up, "d4_min"))
    a, b = vals[0.5], vals[0.25]
    assert len(a["up"]) == len(b["up"]) >= 1 and len(a["down"]) == len(b["down"]) >= 1
    assert np.allclose(a["up"], b["up"], rtol=0, atol=1e-8)
    assert np.allclose(a["down"], b["down"], rtol=0, atol=1e-8)
    assert a["length"] > 0 and a["length"] == pytest.approx(b["length"], abs=1e-8)
    assert np.allclose(a["peak"], b["peak"], rtol=0, atol=1e-8)
    assert np.allclose(a["low"], b["low"], rtol=0, atol=1e-8)
    # read off the points, the same quantity moves with the step: the union of segments
    # whose two ends are stable and impacting
    def by_points(df):
        x, ok = df["wbar"].to_numpy(), ((df["regime"] != "none") & df["stable"]).to_numpy()
        segs = sorted((min(x[i], x[i + 1]), max(x[i], x[i + 1])) for i in range(len(x) - 1)
                      if ok[i] and ok[i + 1])
        total, cur = 0.0, None
        for a, c in segs:
            if cur is None or a > cur[1]:
                total += 0.0 if cur is None else cur[1] - cur[0]
                cur = [a, c]
            else:
                cur[1] = max(cur[1], c)
        return total + (0.0 if cur is None else cur[1] - cur[0])
    pts = {d: by_points(t[0]) for d, t in traces.items()}
    assert abs(pts[0.5] - pts[0.25]) > 1e-6


def test_located_points_lie_on_the_branch(traces):
    up = traces[0.5][0]
    br = up.branch
    loc = Locator(br)
    i = len(br) // 2
    pt = loc.point(i, 0.37)
    assert pt.converged
    R = hbm.residual(br.system, br.basis, pt.X, pt.lam * br.system.omega_ref)[0]
    assert np.max(np.abs(R / br.residual_scale)) < 1e-6
    # between the two points it interpolates (in w_bar, away from folds)
    if not LC._fold_between(br, i):
        assert min(br.lam[i - 1], br.lam[i]) - 1e-9 <= pt.lam <= max(br.lam[i - 1], br.lam[i]) + 1e-9


def test_located_fold_and_regime_boundary(traces):
    up = traces[0.5][0]
    br = up.branch
    f = next(i for i in range(1, len(br)) if LC._fold_between(br, i))
    lam_f, pt = LC.fold_location(br, f)
    # an extremum of w_bar: both neighbours of the located fold lie on the same side
    assert max(br.lam[f - 1], br.lam[f]) <= lam_f + 1e-12 or min(br.lam[f - 1], br.lam[f]) >= lam_f - 1e-12
    ends = [v for iv in LC.intervals(up, P.b, stable_only=False) for v in iv]
    d = LC._d4_of(br)
    limit = (0.5 * P.b - REGIME_TOL) * 1e3
    dm = up["d4_min"].to_numpy()
    crossings = [i for i in range(1, len(br)) if (dm[i - 1] < limit) != (dm[i] < limit)]
    assert crossings
    for i in crossings:
        pt, exact = d.loc.boundary(i, lambda q: d.d4_min(q) < limit)
        assert exact
        # on the boundary, to the bisection's resolution
        assert d.d4_min(pt) == pytest.approx(limit, abs=1e-6)
        # and an end of an impact interval (unless inside one: another solution impacts)
        inside = any(a < pt.lam < c for a, c in LC.intervals(up, P.b, stable_only=False))
        assert inside or min(abs(pt.lam - e) for e in ends) < 1e-9


def test_bad_input():
    df = geardyn.hbm_response(P, 0.8, 0.81, nmax=2, eta=1)
    with pytest.raises(ValueError, match="sweep"):
        LC.sweep_jumps(df)
    with pytest.raises(ValueError, match="column"):
        LC.stable_extreme(df, "d4_mean")


def test_flat_resonance_peak_located_independent_of_the_step():
    """Fig. 8's k_C4 = 1279.2 response has a flat stable peak (w_bar ~ 0.834): with the
    sampled maximum of delta_4 (a staircase in w_bar) its location moved by 1.1e-4 between
    ds_max 0.5 and 0.25; with the time maximum refined on the trigonometric polynomial it
    agrees to 1e-7, and the refined maximum is never below the samples'."""
    p = geardyn.paper_parameters(case="IV", zeta=0.013, k_C4=1279.2)
    loc = {}
    for ds_max in (0.5, 0.25):
        df = geardyn.hbm_response(p, 0.80, 0.88, nmax=6, eta=2, ds_max=ds_max,
                                  stability="hill", verify=False)
        loc[ds_max] = LC.stable_extreme(df, "d4_max")
        assert loc[ds_max][1] >= df.to_frame().loc[df["stable"], "d4_max"].max() - 1e-12
    assert 0.82 < loc[0.5][0] < 0.85
    assert loc[0.5][0] == pytest.approx(loc[0.25][0], abs=1e-7)
    assert loc[0.5][1] == pytest.approx(loc[0.25][1], abs=1e-10)
