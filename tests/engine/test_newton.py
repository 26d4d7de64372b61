"""The one Newton (geardyn.engine.newton.solve) on problems with known roots: each Jacobian
variant reaches the root, full Newton converges quadratically and Broyden superlinearly,
the line search, the remedy, the noise floor, bordering and held unknowns, and every
failure reported with its reason."""
import math

import numpy as np
import pytest

from geardyn.engine.newton import NewtonOptions, solve

ROOT = np.array([math.log(2.0), (3.0 - 0.1 * math.log(2.0)) ** (1 / 3)])


def exp_cubic(log=None):
    """F = [e^x0 - 2, x1^3 + 0.1 x0 - 3]: root (ln 2, (3 - 0.1 ln 2)^(1/3))."""
    def evaluate(z, jacobian):
        F = np.array([math.exp(z[0]) - 2.0, z[1] ** 3 + 0.1 * z[0] - 3.0])
        if log is not None:
            log.append((float(np.max(np.abs(F))), jacobian))
        J = np.array([[math.exp(z[0]), 0.0], [0.1, 3 * z[1] ** 2]]) if jacobian else None
        return F, J, None
    return evaluate


@pytest.mark.parametrize("jacobian", ["every", "after", "broyden"])
def test_each_variant_finds_the_root(jacobian):
    opt = NewtonOptions(jacobian=jacobian, tol_done=1e-14, tol_x=1e-300, max_iter=40)
    res = solve(exp_cubic(), [0.2, 1.0], opt)
    assert res.converged, res.reason
    assert np.max(np.abs(res.y - ROOT)) < 1e-13
    assert res.residual <= 1e-14


def test_convergence_orders():
    """Full Newton: r_{k+1} <= C r_k^2 near the root; Broyden: superlinear (the last
    contraction far below the first), with more iterations than Newton."""
    log = []
    opt = NewtonOptions(tol_done=1e-15, tol_x=1e-300, max_iter=40)
    res = solve(exp_cubic(log), [0.2, 1.0], opt)
    assert res.converged
    r = [v for v, _ in log]
    tail = [(a, b) for a, b in zip(r, r[1:]) if 1e-12 < a < 1e-2]
    assert tail and all(b <= 5.0 * a * a for a, b in tail), tail

    log_b = []
    res_b = solve(exp_cubic(log_b), [0.2, 1.0], opt.replace(jacobian="broyden"))
    assert res_b.converged and res_b.iterations > res.iterations
    rb = [v for v, jac in log_b if not jac]            # the accepted residuals
    ratios = [b / a for a, b in zip(rb, rb[1:]) if a > 1e-14]
    assert ratios[-1] < 0.05 * max(ratios[:2]), ratios


def arctan(z, jacobian):
    return np.array([math.atan(z[0])]), np.array([[1.0 / (1.0 + z[0] ** 2)]]), None


def test_line_search_rescues_a_diverging_newton():
    """Newton on atan(x) from 3 overshoots to -9.5 and diverges; backtracking converges."""
    res = solve(arctan, [3.0], NewtonOptions(tol_done=1e-14))
    assert res.converged and abs(res.y[0]) < 1e-14
    res = solve(arctan, [3.0], NewtonOptions(tol_done=1e-14, trials=1))
    assert not res.converged and res.reason.startswith("line search failed")
    # ... and the remedy (here: a contraction towards the root) restarts it
    calls = []

    def remedy(z):
        calls.append(z.copy())
        return z / 10.0
    res = solve(arctan, [3.0], NewtonOptions(tol_done=1e-14, trials=1, remedies=2),
                remedy=remedy)
    assert res.converged and abs(res.y[0]) < 1e-14 and len(calls) == 1


def test_a_failed_trial_is_backtracked_and_a_failed_start_reported():
    """sqrt(x) - 2 from x = 20: the full step lands at x < 0, where the evaluation fails."""
    def evaluate(z, jacobian):
        if z[0] < 0:
            return None, None, "x below zero"
        return np.array([math.sqrt(z[0]) - 2.0]), np.array([[0.5 / math.sqrt(z[0])]]), None
    res = solve(evaluate, [20.0], NewtonOptions(tol_done=1e-14))
    assert res.converged and abs(res.y[0] - 4.0) < 1e-13
    res = solve(evaluate, [-1.0], NewtonOptions())
    assert not res.converged and res.reason == "evaluation failed at the start: x below zero"
    res = solve(lambda z, j: (np.array([np.nan]), np.eye(1), None), [1.0], NewtonOptions())
    assert not res.converged and res.reason.endswith("non-finite residual")


def test_singular_and_exhausted():
    res = solve(lambda z, j: (np.array([z[0] ** 2 + 1.0]), np.array([[2 * z[0]]]), None),
                [0.0], NewtonOptions())
    assert not res.converged and res.reason == "singular Jacobian"
    res = solve(exp_cubic(), [0.2, 1.0], NewtonOptions(max_iter=2, tol_done=1e-15))
    assert not res.converged and res.iterations == 2
    assert res.reason.startswith("no convergence in 2 iterations")


def test_noise_floor():
    """A residual with a 1e-9 floor (sqrt((x - 1)^2 + 1e-18), with the Jacobian 1 of the
    line it approximates) cannot go below it: accepted only under noise_floor."""
    def noisy(z, jacobian):
        return np.array([math.sqrt((z[0] - 1.0) ** 2 + 1e-18)]), np.eye(1), None
    opt = NewtonOptions(norm="rms", tol_done=1e-12, tol_x=1e-300, decrease="norm", trials=4)
    res = solve(noisy, [3.0], opt)
    assert not res.converged and res.reason.startswith("line search failed")
    res = solve(noisy, [3.0], opt.replace(noise_floor=1e4))
    assert res.converged and res.reason == "converged (at the noise floor)"
    assert abs(res.y[0] - 1.0) < 3e-9


def test_bordered_and_held_unknowns():
    """x^2 + y^2 = 1 with the border (1, 0) . (z - (0.6, 0.9)) = 0: (0.6, 0.8); and
    x^2 + y = 1 with y held at 0.36: x = 0.8."""
    def circle(z, jacobian):
        return np.array([z[0] ** 2 + z[1] ** 2 - 1.0]), np.array([[2 * z[0], 2 * z[1]]]), None
    zp = np.array([0.6, 0.9])
    res = solve(circle, zp, NewtonOptions(tol_done=1e-15), border=(np.array([1.0, 0.0]), zp))
    assert res.converged and np.allclose(res.y, [0.6, 0.8], atol=1e-14, rtol=0)

    def parabola(z, jacobian):
        return np.array([z[0] ** 2 + z[1] - 1.0]), np.array([[2 * z[0], 1.0]]), None
    res = solve(parabola, [2.0, 0.36], NewtonOptions(tol_done=1e-15), free=1)
    assert res.converged and abs(res.y[0] - 0.8) < 1e-14 and res.y[1] == 0.36


def test_broyden_from_a_wrong_chord_refreshes():
    """Chord iterations from a Jacobian twice too large contract by 1/2 per step: with
    refresh_ratio 0.3 a fresh Jacobian is taken, and the root is still found."""
    log = []
    J0 = 2.0 * np.array([[math.exp(0.2), 0.0], [0.1, 3.0]])
    opt = NewtonOptions(jacobian="broyden", tol_done=1e-14, tol_x=1e-300, max_iter=40)
    res = solve(exp_cubic(log), [0.2, 1.0], opt.replace(refresh_ratio=0.3), chord=J0)
    assert res.converged and np.max(np.abs(res.y - ROOT)) < 1e-13
    assert not log[0][1] and any(jac for _, jac in log)          # started without one
    log_no = []
    res_no = solve(exp_cubic(log_no), [0.2, 1.0], opt, chord=J0)
    assert res_no.converged
    assert sum(j for _, j in log_no) < sum(j for _, j in log)     # fewer fresh ones


@pytest.mark.parametrize("field,value", [("norm", "l1"), ("jacobian", "fresh"),
                                         ("trials", 0), ("tol_done", -1.0), ("max_iter", 1.5),
                                         ("noise_floor", -1.0), ("max_step", 0.0),
                                         ("stall", "retry"), ("remedies", -1)])
def test_options_are_checked(field, value):
    with pytest.raises(ValueError, match=f"^{field}:"):
        NewtonOptions(**{field: value})
