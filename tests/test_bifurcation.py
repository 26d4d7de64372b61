"""Parameter continuation at fixed frequency (geardyn.bifurcation), checked with numbers.

* Duffing oscillator x'' + c x' + w0^2 x + gamma x^3 = F cos(w t) continued in the forcing
  amplitude F: with one harmonic the HBM is the closed-form cubic in A = a^2

      A [(w0^2 - w^2 + 3/4 gamma A)^2 + (c w)^2] = F^2,

  whose folds dF^2/dA = 0 sit at A = (-2 d +- sqrt(d^2 - 3 c^2 w^2)) / (3 u),
  d = w0^2 - w^2, u = 3/4 gamma. The curve, its folds, the number of solutions and the
  unstable middle branch are compared with it.
* The driveline: a short T_Du diagram, continuous, complete, and at sample ratios the
  same solutions (count, delta_4 statistics, stability, regime) as a direct HBM with the
  parameter changed.
"""
import importlib

import numpy as np
import pandas as pd
import pytest

import geardyn
from geardyn import forces

B = importlib.import_module("geardyn.bifurcation")   # geardyn.bifurcation is the function

W0, C, GAMMA, W = 1.0, 0.1, 1.0, 1.5
D, U = W0 ** 2 - W ** 2, 0.75 * GAMMA


def duffing(F):
    return geardyn.make_system([[1.0]], [[C]], [[W0 ** 2]],
                               [([1.0], forces.KIND_CUBIC, [GAMMA])],
                               harmonics=[(1.0, [F], [0.0])], outputs={"x": np.array([1.0])},
                               omega_ref=1.0)


def g(A):
    """F^2 of the one-harmonic Duffing response with squared amplitude A."""
    return A * ((D + U * A) ** 2 + (C * W) ** 2)


def dg(A):
    return 3 * U * U * A * A + 4 * D * U * A + D * D + (C * W) ** 2


def fold_amplitudes():
    return np.sort((-2 * D + np.array([-1.0, 1.0]) * np.sqrt(D * D - 3 * (C * W) ** 2)) / (3 * U))


def closed_form(F):
    """The one-harmonic solutions [a0, a1, b1] at forcing F, by increasing amplitude."""
    A = np.roots([U * U, 2 * D * U, D * D + (C * W) ** 2, -F * F])
    A = np.sort(A[np.abs(A.imag) < 1e-9].real)
    out = []
    for a2 in A:
        k = D + U * a2
        out.append(np.array([[0.0], [F * k / (k * k + (C * W) ** 2)],
                             [F * C * W / (k * k + (C * W) ** 2)]]))
    return out


@pytest.fixture(scope="module")
def duffing_h1():
    """One harmonic, started from all three closed-form solutions at F = 0.4."""
    starts = closed_form(0.4)
    assert len(starts) == 3
    return B.parameter_diagram(duffing, starts, 0.4, 0.05, 1.0, W, nmax=1, eta=1, output="x")


def _amplitude2(df):
    X = df.attrs["harmonics"]
    return X[:, 1, 0] ** 2 + X[:, 2, 0] ** 2


def test_duffing_curve_solves_the_closed_form_cubic(duffing_h1):
    df = duffing_h1
    F = df["p"].to_numpy()
    assert F.min() == pytest.approx(0.05) and F.max() == pytest.approx(1.0)
    rel = np.abs(g(_amplitude2(df)) - F ** 2) / F ** 2
    assert rel.max() < 1e-7


def test_duffing_folds_at_the_analytic_forcings(duffing_h1):
    A_f = fold_amplitudes()
    F_f = np.sqrt(g(A_f))                      # 0.6312 (A = 0.568) and 0.1933 (A = 1.655)
    folds = duffing_h1.attrs["folds"]
    assert len(folds) == 2
    assert folds[0]["p"] == pytest.approx(F_f[0], rel=1e-6)
    assert folds[1]["p"] == pytest.approx(F_f[1], rel=1e-6)
    # amplitude at the fold (max of x = a), interpolated between the two bracketing points
    assert folds[0]["max"] == pytest.approx(np.sqrt(A_f[0]), rel=2e-3)
    assert folds[1]["max"] == pytest.approx(np.sqrt(A_f[1]), rel=2e-3)
    # the refinement beats the nearest traced vertex
    for f, Fa in zip(folds, F_f):
        assert abs(f["p"] - Fa) <= abs(f["vertex_p"] - Fa)


def test_duffing_solution_count_is_the_number_of_cubic_roots(duffing_h1):
    for F in np.linspace(0.06, 0.99, 48):
        assert B.count_solutions(duffing_h1, F, x="p") == len(closed_form(F)), F


def test_duffing_one_curve_through_all_three_starts(duffing_h1):
    a = duffing_h1.attrs
    assert a["complete"]
    assert [s["note"] for s in a["starts"]] == ["traced", "lies on a curve traced already",
                                                "lies on a curve traced already"]
    assert set(duffing_h1["curve"]) == {0} and set(duffing_h1["branch"]) == {0}
    up = [g_ for g_ in a["curves"][0]["legs"] if g_["direction"] == "up"]
    # lower branch -> fold -> back over F = 0.4 (restart) -> fold -> over 0.4 -> F = 1
    assert [g_["stop_reason"].split(" at ")[0] for g_ in up] == [B.TURNED_BACK, B.TURNED_BACK,
                                                                  "reached p=1.0"]


def test_duffing_middle_branch_unstable_three_harmonics():
    """Hill with 3 harmonics: stable outside the two folds, unstable between them."""
    X0 = np.array([[0.0], [0.05 / D]])            # linear response, padded to 3 harmonics
    df = B.parameter_diagram(duffing, [X0], 0.05, 0.05, 1.0, W, nmax=3, eta=1, output="x")
    assert df.attrs["complete"] and len(df.attrs["folds"]) == 2
    i0, i1 = (f["row"] for f in df.attrs["folds"])
    st = df["stable"].to_numpy(bool)
    assert st[:i0].all() and st[i1 + 1:].all()
    assert not st[i0 + 1:i1].any()
    assert i1 - i0 > 20
    # the 3-harmonic folds lie within 1 % of the one-harmonic closed form (0.4 %, 0.7 %)
    F_f = np.sqrt(g(fold_amplitudes()))
    assert [f["p"] for f in df.attrs["folds"]] == pytest.approx(F_f, rel=0.01)


def test_duffing_stability_is_the_sign_of_dF2_dA_one_harmonic(duffing_h1):
    """One harmonic: Hill-stable exactly where dF^2/dA > 0 (away from the folds)."""
    df = duffing_h1
    A = _amplitude2(df)
    clear = np.abs(dg(A)) > 1e-3
    assert np.array_equal(df["stable"].to_numpy(bool)[clear], dg(A)[clear] > 0)


# ------------------------------------------------------------------ threshold definitions
def _table(rows, b=1e-4, parameter="T_Du", rng=(0.5, 2.0), folds=()):
    df = pd.DataFrame(rows, columns=["ratio", "d4_min", "branch", "stable"])
    df["d4_max"] = 0.052
    df["d4_mean"] = 0.051
    df["regime"] = [geardyn.measures.classify_regime(v * 1e-3, b) for v in df["d4_min"]]
    df.attrs.update(b=b, parameter=parameter, ratio_range=rng, folds=list(folds), complete=True)
    return df


def test_thresholds_from_a_known_polyline():
    # one curve impacting up to where d4_min (mm) crosses b/2 - 0.1 um = 0.0499 on [1, 1.5]
    df = _table([(0.5, 0.03, 0, True), (1.0, 0.04, 0, True), (1.5, 0.0505, 0, True),
                 (2.0, 0.0506, 0, True)])
    th = B.thresholds(df)
    u = (0.04 - 0.0499) / (0.04 - 0.0505)
    assert th["no_impact"]["ratio"] == pytest.approx(1.0 + 0.5 * u, rel=1e-12)
    assert th["single_solution"]["status"] == "whole range"
    # an S: lower 0.5 -> 1.2, middle back to 0.8, upper on to 2; no impact anywhere
    s = [(0.5, 0.0506, 0, True), (1.2, 0.0506, 0, False), (0.8, 0.0506, 0, False),
         (2.0, 0.0506, 0, True)]
    th = B.thresholds(_table(s))
    assert th["no_impact"]["status"] == "whole range"
    assert th["single_solution"]["ratio"] == pytest.approx(1.2)
    assert B.thresholds(_table(s), side="below")["single_solution"]["ratio"] == pytest.approx(0.8)
    assert [B.count_solutions(_table(s), r) for r in (0.6, 0.8, 1.0, 1.5)] == [1, 2, 3, 1]
    # the refined fold replaces its vertex
    th = B.thresholds(_table(s, folds=[dict(vertex_ratio=1.2, ratio=1.2031)]))
    assert th["single_solution"]["ratio"] == pytest.approx(1.2031)
    # coexistence up to the end of the range: never a single solution above
    th = B.thresholds(_table([(0.5, 0.0506, 0, True), (2.0, 0.0506, 0, True),
                              (1.0, 0.0506, 0, False), (2.0, 0.0506, 0, False)]))
    assert th["single_solution"]["status"] == "never"
    assert th["single_solution"]["ratio"] is None and th["single_solution"]["paper"] == "never"
    with pytest.raises(ValueError, match="side"):
        B.thresholds(_table(s), side="left")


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
@pytest.fixture(scope="module")
def tdu():
    return geardyn.bifurcation(geardyn.paper_parameters(), "T_Du", 0.9, 1.1)


def test_driveline_diagram_complete_and_continuous(tdu):
    a = tdu.attrs
    assert a["complete"], a["stop_reasons"]
    nominal = [s for s in a["starts"] if s["ratio"] == 1.0]
    assert len(nominal) == 3                      # low (stable), middle (unstable), high
    assert [s["stable"] for s in nominal] == [True, False, True]
    assert {s["ratio"] for s in a["starts"]} == {0.9, 1.0, 1.1}     # plus the range ends
    p = geardyn.paper_parameters()
    xs = B.system_of_ratio(p, "T_Du")(1.0).x_scale
    X = a["harmonics"]
    assert X.shape == (len(tdu), 13, 5)
    for _, g_ in tdu.groupby("branch"):
        assert g_["ratio"].min() == pytest.approx(0.9) and g_["ratio"].max() == pytest.approx(1.1)
        i = g_.index.to_numpy()
        Z = np.column_stack([(X[i] / xs).reshape(len(i), -1), g_["ratio"] / a["lam_scale"]])
        steps = np.linalg.norm(np.diff(Z, axis=0), axis=1)
        assert steps.max() < 0.55                 # ds_max = 0.5 in the tracer's scaling
    assert np.isfinite(tdu[["d4_max", "d4_mean", "d4_min"]].to_numpy()).all()
    assert (tdu["d4_max"] >= tdu["d4_mean"]).all() and (tdu["d4_mean"] >= tdu["d4_min"]).all()


@pytest.mark.parametrize("ratio", [0.95, 1.07])
def test_driveline_solutions_match_direct_hbm(tdu, ratio):
    """The diagram at a ratio = the HBM of the changed model found from its frequency branch."""
    p = geardyn.paper_parameters()
    direct, _ = B.start_solutions(p.replace(T_Du=ratio * p.T_Du))
    direct = [s for s in direct if s["X"] is not None]
    diag = B.hbm_solutions_at(tdu, ratio)
    assert B.count_solutions(tdu, ratio) == len(diag) == len(direct) == 3
    for s, d in zip(diag, direct):
        assert np.allclose(s["d4"], d["d4"], rtol=0, atol=1e-8)    # mm
        assert s["stable"] == d["stable"]
        assert geardyn.measures.classify_regime(s["d4"][2] * 1e-3, p.b) == \
            geardyn.measures.classify_regime(d["d4"][2] * 1e-3, p.b)
    # the interpolated read-out: one crossing per solution, each between its segment ends
    lin = B.solutions_at(tdu, ratio)
    assert len(lin) == 3
    for s in lin:
        seg = tdu.loc[[s["row"], s["row"] + 1], "d4_min"]
        assert seg.min() <= s["d4_min"] <= seg.max()


def test_cross_check_low_branch_lands(tdu):
    """NS from the low-branch state at ratio 1.05 settles on the low HBM solution."""
    cc = B.cross_check(tdu, ratios=[1.05])
    assert list(cc["start"]) == ["low", "high"]
    low = cc.iloc[0]
    assert low["converged"] and low["landed"] == low["expected"] == "low"
    # HBM truncation (N_max = 6) against NS: far below the gap to the other solution
    assert low["deviation_mm"] < 0.05 * low["separation_mm"]
    high = cc.iloc[1]
    # a motion that did not settle is never reported as landed
    assert pd.isna(high["landed"]) or high["converged"]


def test_ns_impact_scan_brackets_the_ns_threshold(tdu):
    scan = B.ns_impact_scan(tdu, ratios=[1.02, 1.1])
    assert list(scan["ratio"]) == [1.02, 1.1] and scan.attrs["side"] == "above"
    imp = list(scan["ns_regime"] != "none")
    lo, hi = scan.attrs["bracket"]
    if not any(imp):
        assert (lo, hi) == (None, 1.02)
    elif imp[-1]:
        assert (lo, hi) == (1.1, None)
    else:
        assert (lo, hi) == (1.02, 1.1)
    # regime and numbers are those of the NS run (d4_min against b/2 - 0.1 um)
    for _, row in scan.iterrows():
        assert row["ns_regime"] == geardyn.measures.classify_regime(row["ns_d4_min"] * 1e-3, 1e-4)
