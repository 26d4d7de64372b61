"""Solution curves in a parameter at fixed frequency (geardyn.engine.curves), checked
with numbers on the Duffing oscillator:

* Duffing oscillator x'' + c x' + w0^2 x + gamma x^3 = F cos(w t) continued in the forcing
  amplitude F: with one harmonic the HBM is the closed-form cubic in A = a^2

      A [(w0^2 - w^2 + 3/4 gamma A)^2 + (c w)^2] = F^2,

  whose folds dF^2/dA = 0 sit at A = (-2 d +- sqrt(d^2 - 3 c^2 w^2)) / (3 u),
  d = w0^2 - w^2, u = 3/4 gamma. The curve, its folds, the number of solutions and the
  unstable middle branch are compared with it.
"""
import numpy as np
import pytest

import geardyn
from geardyn.engine import curves as B
from geardyn.engine import forces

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
    # Hill's verdict (the truncated system's, whose stability changes at its folds)
    return B.parameter_diagram(duffing, starts, 0.4, 0.05, 1.0, W, nmax=1, eta=1, output="x",
                               stability="hill")


def _amplitude2(df):
    X = df.harmonics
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
    folds = duffing_h1.folds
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
    a = duffing_h1
    assert a.completed
    assert [s["note"] for s in a.starts] == ["traced", "lies on a curve traced already",
                                                "lies on a curve traced already"]
    assert set(duffing_h1["curve"]) == {0} and set(duffing_h1["branch"]) == {0}
    up = [g_ for g_ in a.curves[0]["legs"] if g_["direction"] == "up"]
    # lower branch -> fold -> back over F = 0.4 (restart) -> fold -> over 0.4 -> F = 1
    assert [g_["stop_reason"].split(" at ")[0] for g_ in up] == [B.TURNED_BACK, B.TURNED_BACK,
                                                                  "reached p=1.0"]


def test_duffing_middle_branch_unstable_three_harmonics():
    """Hill with 3 harmonics: stable outside the two folds, unstable between them."""
    X0 = np.array([[0.0], [0.05 / D]])            # linear response, padded to 3 harmonics
    df = B.parameter_diagram(duffing, [X0], 0.05, 0.05, 1.0, W, nmax=3, eta=1, output="x")
    assert df.completed and len(df.folds) == 2
    i0, i1 = (f["row"] for f in df.folds)
    st = df["stable"].to_numpy(bool)
    assert st[:i0].all() and st[i1 + 1:].all()
    assert not st[i0 + 1:i1].any()
    assert i1 - i0 > 20
    # the 3-harmonic folds lie within 1 % of the one-harmonic closed form (0.4 %, 0.7 %)
    F_f = np.sqrt(g(fold_amplitudes()))
    assert [f["p"] for f in df.folds] == pytest.approx(F_f, rel=0.01)


def test_duffing_stability_is_the_sign_of_dF2_dA_one_harmonic(duffing_h1):
    """One harmonic: Hill-stable exactly where dF^2/dA > 0 (away from the folds)."""
    df = duffing_h1
    A = _amplitude2(df)
    clear = np.abs(dg(A)) > 1e-3
    assert np.array_equal(df["stable"].to_numpy(bool)[clear], dg(A)[clear] > 0)
