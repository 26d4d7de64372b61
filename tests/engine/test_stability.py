"""The stability seam (geardyn.engine.stability): one choice of verdict, read the same way by
the tracer, the locator and the driveline's entry points.

1. Where the HBM solution is converged (a hardening Duffing oscillator with 9 harmonics,
   an orbit to 1e-6), Floquet's and Hill's verdicts agree at every point, and both change
   at the branch's two folds; the multipliers agree to 1e-4.
2. On the paper's driveline (Case IV, zeta = 0.013, harmonics up to 6 w), the two agree
   wherever the gear does not impact, and Floquet's calls unstable most of the impacting
   points that Hill calls stable (docs/model.md, section 20): the default verdict is the
   one that holds there. The paper's method stays available by name.
3. The rows say whether a point can be trusted: ``mu_max``, ``return_residual``,
   ``orbit`` and ``motion_ok`` (an orbit and stable), and the table names its verdict.
4. The located stability boundary uses the branch's own verdict.
5. A bad ``stability=`` is named with the allowed values, at every entry point.
"""
import numpy as np
import pytest

import geardyn
from geardyn.engine import forces, stability
from geardyn.engine.continuation import solve_and_continue


def duffing(c=0.05, g=0.1, F=0.5):
    return geardyn.make_system([[1.0]], [[c]], [[1.0]], [([1.0], forces.KIND_CUBIC, [g])],
                               harmonics=[(1.0, [F], [0.0])])


def test_converged_duffing_both_verdicts_agree():
    sys = duffing()
    kw = dict(nmax=9, eta=1, lam_scale=1.0, ds_max=0.05, hill_workers=0)
    fl = solve_and_continue(sys, 0.5, 2.5, stability="floquet", **kw)
    hi = solve_and_continue(sys, 0.5, 2.5, stability="hill", **kw)
    assert fl.completed and hi.completed
    assert fl.verdict.name == "floquet" and hi.verdict.name == "hill"
    assert len(fl) == len(hi) and np.allclose(fl.lam, hi.lam, rtol=0, atol=1e-12)
    assert fl.stable == hi.stable
    folds = [i for i, f in enumerate(fl.fold) if f]
    changes = [i for i in range(1, len(fl)) if fl.stable[i] != fl.stable[i - 1]]
    assert len(folds) == 2 and changes == folds
    for i in range(0, len(fl), 7):
        mf = np.sort(np.abs(stability.Verdict.multipliers(fl.exponents[i], fl.w[i], 1)))
        mh = np.sort(np.abs(stability.Verdict.multipliers(hi.exponents[i], hi.w[i], 1)))
        assert np.max(np.abs(mf - mh)) < 1e-4, (fl.lam[i], mf, mh)


@pytest.fixture(scope="module")
def responses():
    p = geardyn.paper_parameters(case="IV", zeta=0.013)
    kw = dict(nmax=6, eta=2, measures=False, verify=True)
    return (geardyn.hbm_response(p, 0.80, 1.00, **kw),
            geardyn.hbm_response(p, 0.80, 1.00, stability="hill", **kw))


def test_driveline_default_is_floquet_and_differs_from_hill_where_the_gear_impacts(responses):
    fl, hi = responses
    assert fl.stability == "floquet" and hi.stability == "hill"
    assert np.allclose(fl["wbar"], hi["wbar"], rtol=0, atol=1e-12)
    free = (fl["regime"] == "none").to_numpy()
    assert free.sum() > 50
    assert np.array_equal(fl["stable"][free].to_numpy(bool), hi["stable"][free].to_numpy(bool))
    assert np.allclose(fl["mu_max"][free], hi["mu_max"][free], rtol=2e-3)
    only_hill = (hi["stable"].to_numpy(bool) & ~fl["stable"].to_numpy(bool))
    # Hill-stable impacting solutions whose converged linearisation grows per period
    assert only_hill.sum() >= 40, only_hill.sum()
    assert np.median(fl["mu_max"][only_hill]) > 10.0
    assert not (fl["stable"].to_numpy(bool) & ~hi["stable"].to_numpy(bool) & free).any()


def test_rows_say_whether_a_point_is_a_motion(responses):
    fl, hi = responses
    for df in (fl, hi):
        for col in ("stable", "mu_max", "return_residual", "orbit", "motion_ok"):
            assert col in df.columns, col
        ok = df["motion_ok"].to_numpy(bool)
        assert np.array_equal(ok, df["orbit"].to_numpy(bool) & df["stable"].to_numpy(bool))
        assert np.array_equal(df["stable"].to_numpy(bool), df["mu_max"].to_numpy() < 1 + 1e-5)
    # every motion found by Floquet's verdict is one by Hill's, the converse fails only
    # where Hill calls stable a solution that is no orbit
    assert (fl["motion_ok"] <= hi["motion_ok"]).all()
    assert fl["motion_ok"].sum() > 20


def test_located_stability_boundary_uses_the_branch_verdict(responses):
    from geardyn.engine.locate import Locator, stability_margin
    fl, hi = responses
    br = fl.branch
    st = np.asarray(br.stable, bool)
    fold = np.asarray(br.fold, bool)
    changes = [i for i in np.flatnonzero(st[1:] != st[:-1]) + 1
               if not fold[max(i - 1, 0):i + 2].any()]
    assert changes
    i = int(changes[0])
    loc = Locator(br)
    pt, exact = loc.boundary(i, lambda q: stability_margin(loc, q) < 0)
    assert pt.i == i and 0.0 <= pt.u <= 1.0
    assert min(br.lam[i - 1], br.lam[i]) <= pt.lam <= max(br.lam[i - 1], br.lam[i])
    m_fl = stability_margin(loc, pt)
    assert abs(m_fl) < 1e-3
    assert np.isfinite(stability_margin(loc, pt, "hill"))


@pytest.mark.parametrize("bad", ["Hill", "monodromy", 1, "true"])
def test_bad_stability_is_named(bad):
    with pytest.raises(ValueError, match=r"stability: must be one of 'floquet', 'hill'"):
        stability.choose(bad)
    p = geardyn.paper_parameters()
    with pytest.raises(ValueError, match=r"stability: must be one of"):
        geardyn.hbm_response(p, 0.8, 0.81, stability=bad)
    with pytest.raises(ValueError, match=r"stability: must be one of"):
        geardyn.bifurcation(p, "T_Du", 0.9, 1.1, stability=bad)
    with pytest.raises(ValueError, match=r"stability: must be one of"):
        geardyn.rattle_map(p, stability=bad)
    with pytest.raises(ValueError, match=r"stability: must be one of"):
        solve_and_continue(duffing(), 0.5, 0.6, nmax=1, stability=bad)


def test_choose():
    assert stability.choose(True).name == stability.DEFAULT == "floquet"
    assert stability.choose(False) is None and stability.choose(None) is None
    assert stability.choose("hill").name == "hill"
    v = stability.choose("floquet")
    assert stability.choose(v) is v
