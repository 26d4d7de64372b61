"""Bifurcation diagrams of the driveline (geardyn.driveline.diagrams), checked with numbers.

* The threshold definitions on known polylines.
* The driveline: a short T_Du diagram, continuous, complete, and at sample ratios the
  same solutions (count, delta_4 statistics, stability, regime) as a direct HBM with the
  parameter changed; the NS cross-checks started on it.
"""
import numpy as np
import pandas as pd
import pytest

import geardyn
from geardyn.driveline import diagrams as B
from geardyn.driveline.measures import classify_regime
from geardyn.driveline.results import CrossCheck, Diagram
from geardyn.engine.curves import count_solutions


# ------------------------------------------------------------------ threshold definitions
def _table(rows, b=1e-4, parameter="T_Du", rng=(0.5, 2.0), folds=()):
    df = pd.DataFrame(rows, columns=["ratio", "d4_min", "branch", "stable"])
    df["d4_max"] = 0.052
    df["d4_mean"] = 0.051
    df["regime"] = [classify_regime(v * 1e-3, b) for v in df["d4_min"]]
    return Diagram(table=df, b=b, parameter=parameter, ratio_range=rng, folds=list(folds),
                   completed=True)


def test_thresholds_from_a_known_polyline():
    # one curve impacting up to where d4_min (mm) crosses b/2 - 0.1 um = 0.0499 on [1, 1.5]
    df = _table([(0.5, 0.03, 0, True), (1.0, 0.04, 0, True), (1.5, 0.0505, 0, True),
                 (2.0, 0.0506, 0, True)])
    th = B.thresholds(df, "above")
    u = (0.04 - 0.0499) / (0.04 - 0.0505)
    assert th["no_impact"]["ratio"] == pytest.approx(1.0 + 0.5 * u, rel=1e-12)
    assert th["single_solution"]["status"] == "whole range"
    # an S: lower 0.5 -> 1.2, middle back to 0.8, upper on to 2; no impact anywhere
    s = [(0.5, 0.0506, 0, True), (1.2, 0.0506, 0, False), (0.8, 0.0506, 0, False),
         (2.0, 0.0506, 0, True)]
    th = B.thresholds(_table(s), "above")
    assert th["no_impact"]["status"] == "whole range"
    assert th["single_solution"]["ratio"] == pytest.approx(1.2)
    assert B.thresholds(_table(s), side="below")["single_solution"]["ratio"] == pytest.approx(0.8)
    assert [count_solutions(_table(s), r) for r in (0.6, 0.8, 1.0, 1.5)] == [1, 2, 3, 1]
    # the refined fold replaces its vertex
    th = B.thresholds(_table(s, folds=[dict(vertex_ratio=1.2, ratio=1.2031)]), "above")
    assert th["single_solution"]["ratio"] == pytest.approx(1.2031)
    # coexistence up to the end of the range: never a single solution above
    th = B.thresholds(_table([(0.5, 0.0506, 0, True), (2.0, 0.0506, 0, True),
                              (1.0, 0.0506, 0, False), (2.0, 0.0506, 0, False)]), "above")
    assert th["single_solution"]["status"] == "never"
    assert th["single_solution"]["ratio"] is None
    # the paper's value stands beside it once the claims are consulted (pipeline)
    from geardyn.pipeline import claims
    assert claims.with_paper(th)["single_solution"]["paper"] == "never"
    with pytest.raises(ValueError, match="side"):
        B.thresholds(_table(s), side="left")
    # a diagram without its backlash cannot say what impacts: refused, naming df
    with pytest.raises(ValueError, match=r"^df: the diagram's backlash b"):
        B.thresholds(_table(s, b=float("nan")), "above")
    # without its requested range, the range of its rows (the same thresholds here)
    th = B.thresholds(_table(s, rng=(float("nan"), float("nan"))), "above")
    assert th["single_solution"]["ratio"] == pytest.approx(1.2)
    assert th["ratio_range"] == (0.5, 2.0)


def test_bad_inputs_name_the_argument():
    p = geardyn.paper_parameters()
    with pytest.raises(ValueError, match="parameter"):
        geardyn.bifurcation(p, "T_Dx", 0.9, 1.1)
    with pytest.raises(ValueError, match="ratio_start"):
        geardyn.bifurcation(p, "T_Du", -1.0, 1.1)
    with pytest.raises(ValueError, match="ratio_end"):
        geardyn.bifurcation(p, "T_Du", 1.1, 0.9)
    with pytest.raises(ValueError, match="ratio_start, ratio_end"):
        geardyn.bifurcation(p, "T_Du", 1.1, 1.5)        # does not contain the nominal 1
    with pytest.raises(ValueError, match="ratio_end"):
        geardyn.bifurcation(p, "zeta", 0.5, 100.0)     # zeta = 1.3 is no damping ratio
    with pytest.raises(ValueError, match="ratio_start"):
        geardyn.bifurcation(p, "k_C4", float("nan"), 1.1)


# --------------------------------------------------------------------------- driveline
# Harmonics up to 3 w (N_max = 3, eta = 2): at w_bar = 0.9 one S-curve of three solutions,
# the shape these checks of the machinery are written for (with the paper's 6 w there are
# five; the notebooks' diagrams use those and are checked by tests/test_reproduce.py).
NMAX = 3


@pytest.fixture(scope="module")
def tdu():
    return geardyn.bifurcation(geardyn.paper_parameters(), "T_Du", 0.9, 1.1, nmax=NMAX, eta=2)


def test_driveline_diagram_complete_and_continuous(tdu):
    a = tdu
    assert a.completed, a.stop_reasons
    nominal = [s for s in a.starts if s["ratio"] == 1.0]
    assert len(nominal) == 3                      # low (stable), middle (unstable), high
    assert [s["stable"] for s in nominal] == [True, False, True]
    assert {s["ratio"] for s in a.starts} == {0.9, 1.0, 1.1}     # plus the range ends
    p = geardyn.paper_parameters()
    xs = B.system_of_ratio(p, "T_Du")(1.0).x_scale
    X = a.harmonics
    assert X.shape == (len(tdu), 13, 5)
    for _, g_ in tdu.to_frame().groupby("branch"):
        assert g_["ratio"].min() == pytest.approx(0.9) and g_["ratio"].max() == pytest.approx(1.1)
        i = g_.index.to_numpy()
        Z = np.column_stack([(X[i] / xs).reshape(len(i), -1), g_["ratio"] / a.lam_scale])
        steps = np.linalg.norm(np.diff(Z, axis=0), axis=1)
        assert steps.max() < 0.55                 # ds_max = 0.5 in the tracer's scaling
    assert np.isfinite(tdu[["d4_max", "d4_mean", "d4_min"]].to_numpy()).all()
    assert (tdu["d4_max"] >= tdu["d4_mean"]).all() and (tdu["d4_mean"] >= tdu["d4_min"]).all()


def test_diagram_impact_columns(tdu):
    """Every diagram row carries the impact and energy measures of its own System: zero
    impacts exactly where the regime is "none", the Galerkin energy balance closed, and
    the same values as the measures of the row's harmonics computed directly."""
    from geardyn.driveline import impacts as im
    for c in im.COLUMNS:
        assert c in tdu.columns
    none = tdu["regime"] == "none"
    assert none.any() and (~none).any()
    assert (tdu["impacts_drive"][none] == 0).all() and (tdu["impact_energy"][none] == 0).all()
    assert (tdu["impacts_drive"][~none] >= 1).all() and (tdu["impact_energy"][~none] > 0).all()
    assert tdu["energy_residual"].abs().max() < 1e-5
    p = geardyn.paper_parameters()
    i = int(np.flatnonzero(~none.to_numpy())[0])
    r = tdu["ratio"].iloc[i]
    dl = geardyn.Driveline(p.replace(T_Du=r * p.T_Du))
    from geardyn.engine import hbm
    one = im.full_layout_measures(dl.system(), hbm.HarmonicBasis(NMAX, 2),
                                  tdu.harmonics[i], 0.9 * dl.omega_n, p.b)
    for c in im.COLUMNS:
        assert one[c] == pytest.approx(tdu[c].iloc[i], rel=1e-12, abs=1e-300), c


@pytest.mark.parametrize("ratio", [0.95, 1.07])
def test_driveline_solutions_match_direct_hbm(tdu, ratio):
    """The diagram at a ratio = the HBM of the changed model found from its frequency branch."""
    p = geardyn.paper_parameters()
    direct, _ = B.start_solutions(p.replace(T_Du=ratio * p.T_Du), nmax=NMAX, eta=2)
    direct = [s for s in direct if s["X"] is not None]
    diag = B.hbm_solutions_at(tdu, ratio)
    assert count_solutions(tdu, ratio) == len(diag) == len(direct) == 3
    for s, d in zip(diag, direct):
        assert np.allclose(s["d4"], d["d4"], rtol=0, atol=1e-8)    # mm
        assert s["stable"] == d["stable"]
        assert classify_regime(s["d4"][2] * 1e-3, p.b) == \
            classify_regime(d["d4"][2] * 1e-3, p.b)
    # the interpolated read-out: one crossing per solution, each between its segment ends
    lin = B.solutions_at(tdu, ratio)
    assert len(lin) == 3
    for s in lin:
        seg = tdu.to_frame().loc[[s["row"], s["row"] + 1], "d4_min"]
        assert seg.min() <= s["d4_min"] <= seg.max()


def test_cross_check_low_branch_lands(tdu):
    """NS from the low-branch state at ratio 1.05 settles on the low HBM solution."""
    cc = B.cross_check(tdu, ratios=[1.05])
    assert isinstance(cc, CrossCheck) and cc.parameter == "T_Du" and cc.wbar == 0.9
    assert list(cc["start"]) == ["low", "high"]
    low = cc.to_frame().iloc[0]
    assert low["converged"] and low["landed"] == low["expected"] == "low"
    # HBM truncation (harmonics up to 3 w) against NS: far below the gap to the other solution
    assert low["deviation_mm"] < 0.05 * low["separation_mm"]
    high = cc.to_frame().iloc[1]
    # a motion that did not settle is never reported as landed
    assert pd.isna(high["landed"]) or high["converged"]


def test_ns_impact_scan_brackets_the_ns_threshold(tdu):
    scan = B.ns_impact_scan(tdu, "above", ratios=[1.02, 1.1])
    assert list(scan["ratio"]) == [1.02, 1.1] and scan.side == "above"
    imp = list(scan["ns_regime"] != "none")
    lo, hi = scan.bracket
    if not any(imp):
        assert (lo, hi) == (None, 1.02)
    elif imp[-1]:
        assert (lo, hi) == (1.1, None)
    else:
        assert (lo, hi) == (1.02, 1.1)
    # regime and numbers are those of the NS run (d4_min against b/2 - 0.1 um)
    for _, row in scan.to_frame().iterrows():
        assert row["ns_regime"] == classify_regime(row["ns_d4_min"] * 1e-3, 1e-4)
    # coexisting: the low and the high start's runs (the same cross-check) ended on
    # different motions; the single-solution bracket follows those flags
    cc = B.cross_check(tdu, ratios=[1.02, 1.1]).to_frame()
    for r, row in zip(scan["ratio"], scan.to_frame().itertuples()):
        low = cc[(cc.ratio == r) & (cc.start == "low")].iloc[0]
        high = cc[(cc.ratio == r) & (cc.start == "high")].iloc[0]
        assert row.coexisting == (not B.same_motion(low, high))
    flags = list(scan["coexisting"])
    one = scan.single_bracket
    if not any(flags):                     # then NS decides at the nominal ratio itself
        nominal = scan.coexisting_nominal
        c1 = B.cross_check(tdu, ratios=[1.0]).to_frame()
        assert nominal == (not B.same_motion(c1[c1.start == "low"].iloc[0],
                                             c1[c1.start == "high"].iloc[0]))
        assert one == ((1.0, 1.02) if nominal else (None, 1.02))
    elif flags[-1]:
        assert one == (1.1, None)
    else:
        assert one == (1.02, 1.1)


def _ns_row(d4, converged=True, regime="none", motion=None):
    motion = motion or ("periodic" if converged else "chaotic")
    return {"ns_d4_max": d4[0], "ns_d4_mean": d4[1], "ns_d4_min": d4[2],
            "converged": converged, "ns_regime": regime, "motion": motion}


def test_same_motion():
    a = _ns_row((0.0512, 0.0507, 0.0503))
    assert B.same_motion(a, _ns_row((0.0512 + 0.9e-3, 0.0507, 0.0503)))      # within 1 um
    assert not B.same_motion(a, _ns_row((0.0512 + 1.1e-3, 0.0507, 0.0503)))
    # a run stopped at its cap within 1 um of the other's orbit is arriving on it; one
    # farther away is another motion; two irregular ones differ by their regime only
    assert B.same_motion(a, _ns_row((0.0512, 0.0507, 0.0503 + 0.5e-3), converged=False))
    assert not B.same_motion(a, _ns_row((0.0512, 0.0507, 0.0503 + 2e-3), converged=False))
    c1 = _ns_row((0.056, 0.034, -0.054), False, "double")
    assert B.same_motion(c1, _ns_row((0.058, 0.031, -0.056), False, "double"))
    assert not B.same_motion(c1, _ns_row((0.056, 0.045, 0.002), False, "single"))
    # two transients stopped at their caps (not settled, not classified): the same regime
    # does not make them one motion
    t1 = _ns_row((0.0512, 0.0507, 0.0503), False, motion="not settled")
    t2 = _ns_row((0.056, 0.045, 0.010), False, motion="not settled")
    assert not B.same_motion(t1, t2) and not B.same_motion(t2, t1)
    # a failed run is an error in either position, not a motion
    for bad in (_ns_row((0.05, np.nan, np.nan), False), _ns_row((np.nan,) * 3, False)):
        for x, y in ((bad, a), (a, bad)):
            with pytest.raises(ValueError, match="no statistics"):
                B.same_motion(x, y)


@pytest.mark.parametrize("condition", ["no_impact", "single_solution"])
def test_locate_ns_threshold_bisects_to_the_switch(monkeypatch, condition):
    """The bisection on known switches: the cross-check replaced by one whose high start
    impacts below ratio 1.2345 and differs from the low start's motion below 1.1789 (the
    low start lands on the high one's rattle between them), so the two conditions have
    different answers."""
    def fake(df, ratios, params=None, land_tol_mm=B.LAND_TOL_MM, **kw):
        (r,) = ratios
        r = r + 1e-15                      # the table's ratio need not equal the input bit for bit
        rattles, two = r < 1.2345, r < 1.1789
        rattle, rest = (0.056, 0.034, -0.054), (0.0512, 0.0507, 0.0503)
        high = _ns_row(rattle if rattles else rest, not rattles, "double" if rattles else "none")
        low = _ns_row(rest) if two else dict(high)
        return CrossCheck(pd.DataFrame([{"ratio": r, "start": "low", **low},
                                        {"ratio": r, "start": "high", **high}]))
    monkeypatch.setattr(B, "cross_check", fake)
    at = {"no_impact": 1.2345, "single_solution": 1.1789}[condition]
    loc = B.locate_ns_threshold(None, (1.1, 1.3), xtol=1e-4, condition=condition)
    assert loc["bracket"][0] <= at <= loc["bracket"][1]
    assert loc["bracket"][1] - loc["bracket"][0] <= 1e-4
    assert abs(loc["ratio"] - at) <= 0.5e-4
    assert loc["evaluations"] == int(np.ceil(np.log2(0.2 / 1e-4)))
    with pytest.raises(ValueError, match="condition: must be one of"):
        B.locate_ns_threshold(None, (1.1, 1.3), condition="one_solution")


def _s_curve(n=201, fold=True):
    t = np.linspace(0.0, 1.0, n)
    ratio = 0.5 + t + (0.25 * np.sin(2 * np.pi * t) if fold else 0.0)  # folds back once
    d4_min = np.where(t < 0.7, -0.05, 0.05)
    df = pd.DataFrame({"ratio": ratio, "d4_max": 0.05 + t, "d4_mean": 0.05 + t / 2,
                       "d4_min": d4_min, "stable": True, "branch": 0,
                       "regime": np.where(t < 0.7, "double", "none")})
    return Diagram(table=df, b=1e-4, parameter="T_Du",
                   ratio_range=(ratio.min(), ratio.max()), folds=[], completed=True)


def test_thresholds_on_a_folded_branch():
    """The folded-branch cases of the former report.threshold (one set of threshold
    helpers now): the same values from the diagram-aware thresholds."""
    df = _s_curve()
    t = np.linspace(0, 1, 201)
    r = df["ratio"].to_numpy()
    lo_fold, hi_fold = r[t < 0.5].max(), r[t > 0.5].min()   # the multivalued ratio interval
    assert B.thresholds(df, "above")["single_solution"]["measured"] == \
        pytest.approx(lo_fold, abs=0.02)
    assert B.thresholds(df, "below")["single_solution"]["measured"] == \
        pytest.approx(hi_fold, abs=0.02)
    r_imp = r[t < 0.7].max()  # last ratio that any impacting solution reaches
    assert B.thresholds(df, "above")["no_impact"]["measured"] == pytest.approx(r_imp, abs=0.02)
    assert B.thresholds(df, "below")["no_impact"]["measured"] == "never"
    single = _s_curve(fold=False)
    assert B.thresholds(single, "above")["single_solution"]["measured"] == "whole range"


def test_no_impact_threshold_located_independent_of_the_step():
    """The no-impact threshold of Fig. 15 (I_ou, below) is located on the continuous curve
    (Brent on the refined min of delta_4 at fixed ratio), not interpolated on the polyline:
    halving the continuation's maximum step leaves it unchanged to 1e-9 (interpolated it
    moved by 2e-5 in the full diagram), and at the located ratio the solution's minimum
    lies on the impact limit."""
    p = geardyn.paper_parameters(case="IV", zeta=0.013)
    got = {}
    for ds_max in (0.5, 0.25):
        df = geardyn.bifurcation(p, "I_ou", 0.6, 1.0, wbar=0.9, nmax=6, eta=2, ds_max=ds_max)
        th = B.thresholds(df, "below")["no_impact"]
        assert th["status"] == "threshold" and th["located"] == "located"
        got[ds_max] = th["ratio"]
    assert 0.7 < got[0.5] < 0.8
    assert got[0.5] == pytest.approx(got[0.25], abs=1e-9)
