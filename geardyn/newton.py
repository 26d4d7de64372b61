"""Scaled, damped Newton corrector for HBM systems.

Solves R(y) = 0 in scaled unknowns xi = y / s_x and scaled residual r = R / s_r (angles in
rad, sub-micron mesh penetrations in m and kN forces live in one vector; the scales make
them O(1)). Each step solves J_s d = -r with J_s = diag(1/s_r) J diag(s_x), then backtracks
(Armijo on ||r||_2, halving, at most ``max_halvings`` times).

Convergence test (stated): ||r||_inf <= tol_r and ||d||_inf <= tol_x for the last full
step, or ||r||_inf <= 1e-3 tol_r. Anything else after ``max_iter`` steps, a singular
Jacobian, a non-finite residual or a failed line search is reported as not converged with
its reason; the caller must not use such a point as a solution.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg


@dataclasses.dataclass
class NewtonResult:
    y: np.ndarray
    converged: bool
    iterations: int
    residual: float          # ||r||_inf at y
    step: float              # ||d||_inf of the last step
    reason: str
    J: np.ndarray | None = None   # unscaled Jacobian at y (when available)
    extra: object = None          # whatever ``fun`` returned beyond (R, J) at y


def newton(fun, y0, s_x, s_r, tol_r=1e-8, tol_x=1e-8, max_iter=25, max_halvings=8):
    """Damped Newton on ``fun(y) -> (R, J, extra)``; see the module docstring."""
    y = np.array(y0, dtype=float)
    s_x = np.asarray(s_x, dtype=float)
    s_r = np.asarray(s_r, dtype=float)
    R, J, extra = fun(y)
    r = R / s_r
    if not np.all(np.isfinite(r)):
        return NewtonResult(y, False, 0, np.inf, np.inf, "non-finite residual at start", J, extra)
    rn = float(np.max(np.abs(r)))
    step = np.inf
    for it in range(1, max_iter + 1):
        if rn <= 1e-3 * tol_r:
            return NewtonResult(y, True, it - 1, rn, 0.0 if it == 1 else step, "residual", J, extra)
        Js = (J / s_r[:, None]) * s_x[None, :]
        try:
            lu = scipy.linalg.lu_factor(Js, check_finite=False)
            d = -scipy.linalg.lu_solve(lu, r, check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            return NewtonResult(y, False, it, rn, np.inf, "singular Jacobian", J, extra)
        if not np.all(np.isfinite(d)):
            return NewtonResult(y, False, it, rn, np.inf, "singular Jacobian", J, extra)
        step = float(np.max(np.abs(d)))
        alpha = 1.0
        n2 = float(np.dot(r, r))
        for _ in range(max_halvings + 1):
            y_new = y + alpha * d * s_x
            R_new, J_new, extra_new = fun(y_new)
            r_new = R_new / s_r
            if np.all(np.isfinite(r_new)) and np.dot(r_new, r_new) <= (1 - 1e-4 * alpha) * n2:
                break
            alpha *= 0.5
        else:
            if not (np.all(np.isfinite(r_new)) and np.dot(r_new, r_new) < n2):
                return NewtonResult(y, False, it, rn, step, "line search failed", J, extra)
        y, R, J, extra, r = y_new, R_new, J_new, extra_new, r_new
        rn = float(np.max(np.abs(r)))
        if rn <= tol_r and alpha * step <= tol_x:
            return NewtonResult(y, True, it, rn, alpha * step, "residual and step", J, extra)
    return NewtonResult(y, False, max_iter, rn, step, f"no convergence in {max_iter} iterations",
                        J, extra)
