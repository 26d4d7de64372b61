"""The one Newton: R(z) = 0 by scaled, damped Newton iterations, and its compiled HBM twin.

Unknowns y = z * s_x (s_x the unknowns' scales, e.g. rad, um of mesh penetration and kN
in one vector); the caller's ``evaluate`` returns the scaled residual F = R / s_r and the
scaled Jacobian J_s = diag(1/s_r) dR/dy diag(s_x). Each iteration solves

    J_s d = -F                      (or, bordered, [J_s; t^T] d = -[F; t . (z - z_p)])

shortens d to ``max_step``, and backtracks: z + a d with a = 1, 1/2, ... (``trials``
values) until the sufficient decrease ||F(z + a d)|| < (1 - 1e-4 a) ||F(z)|| holds
(``decrease="squared"``: ||F||_2^2 <= (1 - 1e-4 a) ||F(z)||_2^2). Converged when
||F|| <= ``tol_done`` before a step, or ||F|| <= ``tol_r`` and ||a d|| <= ``tol_x`` after
one; any other end (``max_iter`` steps, a singular matrix, a failed evaluation, a failed
line search) is reported as not converged, with its reason; the caller must not use such
a point as a solution.

The variants are options of the one loop (:class:`NewtonOptions`):

- ``jacobian="every"``: a fresh Jacobian at every trial point (full Newton; the HBM
  corrector, the static equilibrium, the HBM continuation in a model parameter);
- ``"after"``: trial points by residual only, a fresh Jacobian at the accepted one (a
  shooting Newton whose Jacobian costs a tangent integration: :func:`~geardyn.engine.
  shooting.periodic_orbit`);
- ``"broyden"``: chord iterations with Broyden's rank-one update
  J += ((F_new - F) - J dz) dz^T / (dz . dz), from a given Jacobian (the previous point's
  on an orbit branch) or a fresh one; a fresh Jacobian whenever the update misleads (no
  decrease, a singular matrix) or contracts the residual by less than ``refresh_ratio``
  (the orbit corrector of :mod:`geardyn.engine.orbits`, the NS steady-state
  acceleration).

When even a fresh Jacobian gives no decrease, ``remedy(z)`` (at most ``remedies`` times:
iterating a contracting map towards its stable orbit) restarts the iteration; a residual
already below ``noise_floor`` x tol_done is accepted (a computed map is smooth only to its
noise, which is higher next to a grazing contact); ``stall="any decrease"`` takes the
last trial if it lowered ||F|| at all.

:func:`newton_hbm` is the ``"every"`` variant compiled with numba for the HBM equations of
a frequency continuation, R of :mod:`geardyn.engine.hbm` with or without the
pseudo-arclength row: the whole solve is one call that releases the GIL (Hill
eigenproblems run in threads beside it), and a test holds it to :func:`newton` iterate by
iterate. It is a twin, not a second algorithm: the HBM corrector is the hot path of every
frequency response, and numba cannot call the loop with a residual passed in without
compiling it again in every process (a function argument defeats numba's cache).
:func:`newton` is the ``"every"`` variant on an unscaled ``fun(y) -> (R, J, extra)``.

:func:`solve_fixed` is the one fixed-frequency HBM solve: Newton (:func:`newton_hbm`) on
R(X, w) = 0 at a given w_bar, to :data:`NEWTON_TOL` unless told otherwise. Every
isolated HBM solution (the start of a branch, its landing on the end of the range, a
corner rescue, the starts and refinements of a bifurcation diagram) comes from it.

:func:`tangent` is the continuation's tangent and orientation from one compiled LU
factorisation (LAPACK dgetrf, :mod:`geardyn.engine.lapack`).
"""
from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
from numba import njit

from .._checks import check_integer, check_number
from . import hbm
from .lapack import dgetrf
from .system import SystemArrays

NEWTON_TOL = 1e-9   # tol_r = tol_x of every fixed-frequency HBM solve (solve_fixed)

JACOBIANS = ("every", "after", "broyden")


@dataclasses.dataclass(frozen=True)
class NewtonOptions:
    """The variants of the one Newton (:func:`solve`, module docstring); every field is
    checked and named in its error."""
    norm: str = "inf"            # "inf" or "rms": the measure of the scaled F and step
    tol_done: float = 1e-11      # converged when ||F|| <= tol_done before a step ...
    tol_r: float = 1e-8          # ... or when ||F|| <= tol_r and ||a d|| <= tol_x after
    tol_x: float = 1e-8          # one (tol_r may be inf: the step alone decides)
    max_iter: int = 25           # steps at most
    max_step: float = math.inf   # a longer d is shortened to this ...
    max_step_norm: str = "2"     # ... measured in this norm ("2" or "rms")
    trials: int = 9              # line-search step lengths 1, 1/2, ..., 2^-(trials-1)
    decrease: str = "squared"    # "squared" (||F||_2^2) or "norm" (||F||): the Armijo test
    jacobian: str = "every"      # "every", "after" or "broyden" (module docstring)
    refresh_ratio: float = math.inf  # broyden: fresh Jacobian when ||F_new|| > ratio ||F||
    stall: str = "fail"          # "fail" or "any decrease" (last trial, if lower at all)
    noise_floor: float = 0.0     # a stall below noise_floor x tol_done is converged (0: never)
    remedies: int = 0            # calls of ``remedy(z)`` on a stall with a fresh Jacobian

    def __post_init__(self):
        for name, allowed in (("norm", ("inf", "rms")), ("max_step_norm", ("2", "rms")),
                              ("decrease", ("squared", "norm")), ("jacobian", JACOBIANS),
                              ("stall", ("fail", "any decrease"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name}: must be one of {allowed}, got "
                                 f"{getattr(self, name)!r}")
        check_number("tol_x", self.tol_x, positive=True)
        if check_number("tol_done", self.tol_done) < 0:      # 0: the step test alone
            raise ValueError(f"tol_done: must be >= 0, got {self.tol_done!r}")
        for name in ("tol_r", "max_step", "refresh_ratio"):
            v = getattr(self, name)
            if not (v == math.inf or check_number(name, v, positive=True)):
                raise ValueError(f"{name}: must be positive, got {v!r}")
        check_integer("max_iter", self.max_iter, 1)
        check_integer("trials", self.trials, 1)
        check_integer("remedies", self.remedies, 0)
        if not (self.noise_floor == 0 or check_number("noise_floor", self.noise_floor,
                                                      positive=True)):
            raise ValueError(f"noise_floor: must be >= 0, got {self.noise_floor!r}")

    def replace(self, **changes) -> "NewtonOptions":
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass
class NewtonResult:
    y: np.ndarray
    converged: bool
    iterations: int
    residual: float          # ||F|| at y, in the options' norm
    step: float              # ||a d|| of the last step (0 before the first)
    reason: str
    J: np.ndarray | None = None   # the Jacobian at y (scaled in solve, unscaled in newton)
    extra: object = None          # whatever ``evaluate`` returned beyond (F, J) at y


def _norm(v, kind):
    if kind == "inf":
        return float(np.max(np.abs(v)))
    if kind == "rms":
        return float(np.sqrt(np.mean(np.square(v))))
    return float(np.linalg.norm(v))


def solve(evaluate, z0, opt: NewtonOptions, scale=None, residual_scale=None, start=None,
          chord=None, border=None, free=None, remedy=None) -> NewtonResult:
    """The one Newton (module docstring) on ``evaluate(z, jacobian) -> (G, J, extra)``.

    ``evaluate`` gives the residual G at z, scaled as F = G / ``residual_scale`` (None: F
    = G), and, when ``jacobian``, the scaled Jacobian J = dF/dz (else None); a failed
    evaluation is G None with ``extra`` its reason (a non-finite G counts as failed).
    Steps are z + a d ``scale`` (``scale`` None: 1). ``start``: what ``evaluate(z0,
    True)`` returned, when the caller has it; ``chord``: a Jacobian to start chord
    iterations from (``jacobian="broyden"``; G is then evaluated without one). ``border``:
    (t, z_p) for the bordered system [J; t^T] d = -[F; t . (z - z_p)] (J then has one
    column more than F has rows); ``free``: solve for the first ``free`` unknowns only,
    the others held (J[:, :free]). ``remedy(z) -> z``: see ``remedies``. The result's
    ``y`` is the last iterate (the solution when converged), ``J`` and ``extra`` those
    at it.
    """
    z = np.array(z0, dtype=float)
    s = 1.0 if scale is None else scale
    rs = residual_scale
    every, broyden = opt.jacobian == "every", opt.jacobian == "broyden"

    def ev(zz, jacobian, got=None):
        """(G, F, J, extra) at zz; G None on failure (extra its reason)."""
        G, Jz, e = evaluate(zz, jacobian) if got is None else got
        if G is None or not np.all(np.isfinite(G)):
            return None, None, None, e if isinstance(e, str) else "non-finite residual"
        return G, (G if rs is None else G / rs), Jz, e

    if start is not None:
        G, F, J, extra = ev(z, True, start)
        fresh = True
    elif chord is not None and broyden:
        G, F, _, extra = ev(z, False)
        J, fresh = np.array(chord, dtype=float), False
    else:
        G, F, J, extra = ev(z, True)
        fresh = True
    if G is None:
        return NewtonResult(z, False, 0, math.inf, math.inf,
                            f"evaluation failed at the start: {extra}", None, None)
    r = _norm(F, opt.norm)
    step, it, n_remedy = 0.0, 0, 0

    def done(ok, reason):
        return NewtonResult(z, ok, it, r, step, reason, J, extra)

    def refresh():
        """A fresh Jacobian at z: False (G, F, J, r set) or the failed evaluation's reason."""
        nonlocal G, F, J, extra, fresh, r
        Gz, Fz, Jz, ez = ev(z, True)
        if Gz is None:
            return ez
        G, F, J, extra, fresh, r = Gz, Fz, Jz, ez, True, _norm(Fz, opt.norm)
        return False

    while True:
        if r <= opt.tol_done:
            return done(True, "converged (residual)")
        if it >= opt.max_iter:
            return done(False, f"no convergence in {opt.max_iter} iterations (residual "
                               f"{r:.2e})")
        it += 1
        if border is not None:
            t, zp = border
            A, rhs = np.vstack([J, t[None, :]]), np.concatenate([F, [t @ (z - zp)]])
        elif free is not None:
            A, rhs = J[:, :free], F
        else:
            A, rhs = J, F
        try:
            d = -np.linalg.solve(A, rhs)
            solved = bool(np.all(np.isfinite(d)))
        except (np.linalg.LinAlgError, ValueError):
            solved = False
        if not solved:
            if not fresh:
                why = refresh()
                if why:
                    return done(False, f"evaluation failed: {why}")
                continue
            return done(False, "singular Jacobian")
        if free is not None:
            d = np.concatenate([d, np.zeros(z.size - free)])
        dn = _norm(d, opt.max_step_norm)
        if dn > opt.max_step:
            d *= opt.max_step / dn
        n0 = float(np.dot(F, F)) if opt.decrease == "squared" else r
        a, nt = 2.0, math.inf
        accepted = False
        for _ in range(opt.trials):
            a *= 0.5
            Gt, Ft, Jt, et = ev(z + a * d * s, every)
            if Gt is not None:
                if opt.decrease == "squared":
                    nt = float(np.dot(Ft, Ft))
                    accepted = nt <= (1 - 1e-4 * a) * n0
                else:
                    nt = _norm(Ft, opt.norm)
                    accepted = nt < (1 - 1e-4 * a) * n0
                if accepted:
                    break
        if not accepted:
            if not fresh:
                why = refresh()
                if why:
                    return done(False, f"evaluation failed: {why}")
                continue
            if n_remedy < opt.remedies and remedy is not None:
                n_remedy += 1
                z = np.array(remedy(z), dtype=float)
                why = refresh()
                if why:
                    return done(False, f"evaluation failed: {why}")
                continue
            if r <= opt.noise_floor * opt.tol_done:
                return done(True, "converged (at the noise floor)")
            if not (opt.stall == "any decrease" and Gt is not None and nt < n0):
                return done(False, f"line search failed (residual {r:.2e})")
        dz = a * d
        z = z + dz * s
        step = _norm(dz, opt.norm)
        if every:
            G, F, J, extra = Gt, Ft, Jt, et
        elif broyden:
            dF = Ft - F if rs is None else (Gt - G) / rs
            J = J + np.outer(dF - J @ dz, dz) / (dz @ dz)
            G, F, extra, fresh = Gt, Ft, et, False
        else:
            why = refresh()
            if why:
                return done(False, f"evaluation failed: {why}")
        rn = _norm(F, opt.norm) if every or broyden else r
        if broyden and rn > opt.tol_done and rn > opt.refresh_ratio * r:
            why = refresh()          # slow contraction: a fresh Jacobian at the new iterate
            if why:
                return done(False, f"evaluation failed: {why}")
            rn = r
        r = rn
        if r <= opt.tol_r and step <= opt.tol_x:
            return done(True, "converged (residual and step)")


DAMPED = NewtonOptions(stall="any decrease")
"""The variant of :func:`newton` and :func:`newton_hbm`: full Newton, inf-norm tests,
Armijo on ||F||_2^2 over 9 step lengths, the last one taken if it lowers ||F|| at all."""


def newton(fun, y0, s_x, s_r, tol_r=1e-8, tol_x=1e-8, max_iter=25, max_halvings=8):
    """:func:`solve` (``DAMPED``) on an unscaled ``fun(y) -> (R, J, extra)``: F = R / s_r,
    J_s = diag(1/s_r) J diag(s_x); converged at ||F||_inf <= 1e-3 tol_r, or <= tol_r with
    the last step <= tol_x. The result's J is the unscaled J at y."""
    s_x = np.asarray(s_x, dtype=float)
    s_r = np.asarray(s_r, dtype=float)
    opt = DAMPED.replace(tol_done=1e-3 * tol_r, tol_r=tol_r, tol_x=tol_x, max_iter=max_iter,
                         trials=max_halvings + 1)

    def evaluate(y, jacobian):
        R, J, extra = fun(y)
        return R, (J / s_r[:, None]) * s_x[None, :], (J, extra)
    res = solve(evaluate, y0, opt, scale=s_x, residual_scale=s_r)
    res.J, res.extra = res.extra if isinstance(res.extra, tuple) else (None, None)
    return res


# --- the same Newton, compiled, on the HBM residual of a frequency continuation -----------

REASONS = ("converged (residual)", "converged (residual and step)",
           "evaluation failed at the start: non-finite residual", "singular Jacobian",
           "line search failed", "no convergence")


HBMProblem = collections.namedtuple("HBMProblem", "basis system lin Fhat omega_ref eta")
HBMProblem.__doc__ = """The fixed data of the compiled HBM Newton:
:class:`~geardyn.engine.hbm.BasisArrays`, :class:`~geardyn.engine.system.SystemArrays`,
:class:`~geardyn.engine.hbm.LinearBlocks`, the forcing F_hat (H x n), omega_ref and eta
(w = w_bar omega_ref, W = w / eta)."""


def hbm_problem(sys, basis, Fhat=None) -> HBMProblem:
    """The :class:`HBMProblem` record of ``sys`` in ``basis``."""
    Fhat = basis.forcing(sys) if Fhat is None else Fhat
    return HBMProblem(basis.arrays, sys.arrays, hbm.linear_blocks(sys, basis),
                      np.ascontiguousarray(Fhat, dtype=float), float(sys.omega_ref),
                      float(basis.eta))


def _plain(pr: HBMProblem) -> tuple:
    """The record as nested plain tuples, the fast form to hand to a kernel (see
    :mod:`geardyn.engine.hbm`, kernel records); :func:`_named` names it again."""
    return (tuple(pr.basis), tuple(pr.system), tuple(pr.lin), pr.Fhat, pr.omega_ref, pr.eta)


@njit(cache=True)
def _named(pr):
    return HBMProblem(hbm.BasisArrays(*pr[0]), SystemArrays(*pr[1]), hbm.LinearBlocks(*pr[2]),
                      pr[3], pr[4], pr[5])


@njit(cache=True)
def _hbm_eval(y, mode, p, zt, yp, s_x, pr):
    """The corrector's equations at y and their Jacobian (see :func:`newton_hbm`), with
    [dR/dX | dR/dp] (m x m+1) and the force-rate samples fv."""
    H, n = pr.Fhat.shape
    m = H * n
    if mode == 1:
        p = y[m]
    X = np.ascontiguousarray(y[:m]).reshape(H, n)
    R, J, Jw, fu, fv = hbm.aft(X, p * pr.omega_ref / pr.eta, pr.basis, pr.system, pr.lin,
                               pr.Fhat, True)
    Jf = np.empty((m, m + 1))
    Jf[:, :m] = J
    Jf[:, m] = Jw * (pr.omega_ref / pr.eta)
    if mode == 0:
        return R, J, Jf, fu, fv
    Ra = np.empty(m + 1)
    Ra[:m] = R
    Ra[m] = np.sum(zt * (y - yp) / s_x)
    Ja = np.empty((m + 1, m + 1))
    Ja[:m] = Jf
    Ja[m] = zt / s_x
    return Ra, Ja, Jf, fu, fv


@njit(cache=True, nogil=True)
def _newton_hbm(y0, s_x, s_r, tol_r, tol_x, max_iter, max_halvings, mode, p, zt, yp, pr):
    """:func:`solve` with ``DAMPED`` (statement by statement) on :func:`_hbm_eval`."""
    pr = _named(pr)
    tol_done = 1e-3 * tol_r
    y = y0.copy()
    R, J, Jf, fu, fv = _hbm_eval(y, mode, p, zt, yp, s_x, pr)
    r = R / s_r
    if not np.all(np.isfinite(r)):
        return y, False, 0, np.inf, np.inf, 2, Jf, fu, fv
    rn = np.max(np.abs(r))
    step = 0.0
    it = 0
    while True:
        if rn <= tol_done:
            return y, True, it, rn, step, 0, Jf, fu, fv
        if it >= max_iter:
            return y, False, it, rn, step, 5, Jf, fu, fv
        it += 1
        Js = (J / s_r.reshape(-1, 1)) * s_x.reshape(1, -1)
        try:
            d = -np.linalg.solve(Js, r)
        except Exception:  # noqa: BLE001 (numba: singular or non-finite matrix)
            return y, False, it, rn, step, 3, Jf, fu, fv
        if not np.all(np.isfinite(d)):
            return y, False, it, rn, step, 3, Jf, fu, fv
        a = 2.0
        n2 = np.dot(r, r)
        accepted = False
        finite = False
        nt = np.inf
        for _ in range(max_halvings + 1):
            a *= 0.5
            y_new = y + a * d * s_x
            R_new, J_new, Jf_new, fu_new, fv_new = _hbm_eval(y_new, mode, p, zt, yp, s_x, pr)
            r_new = R_new / s_r
            finite = np.all(np.isfinite(r_new))
            if finite:
                nt = np.dot(r_new, r_new)
                accepted = nt <= (1 - 1e-4 * a) * n2
                if accepted:
                    break
        if not accepted and not (finite and nt < n2):
            return y, False, it, rn, step, 4, Jf, fu, fv
        dz = a * d
        y = y + dz * s_x
        step = np.max(np.abs(dz))
        R, J, Jf, fu, fv, r = R_new, J_new, Jf_new, fu_new, fv_new, r_new
        rn = np.max(np.abs(r))
        if rn <= tol_r and step <= tol_x:
            return y, True, it, rn, step, 1, Jf, fu, fv


def newton_hbm(sys, basis, Fhat, y0, s_x, s_r, p=None, zt=None, yp=None, tol_r=1e-8,
               tol_x=1e-8, max_iter=25, max_halvings=8, problem=None):
    """:func:`newton` compiled for the HBM equations of a frequency continuation.

    Unknowns y = X (harmonics, flattened) at the fixed w_bar ``p``, or y = [X, w_bar] with
    the pseudo-arclength condition zt . (y - yp) / s_x = 0 appended (``zt``, ``yp`` given,
    ``p`` None); R is :func:`geardyn.engine.hbm.residual`. Same steps, line search,
    convergence test and reasons as :func:`newton`. The result's ``J`` is [dR/dX | dR/dw_bar]
    (m x m+1) at y and ``extra`` the force derivative samples (fu, fv). ``problem``: the
    :class:`HBMProblem` of (sys, basis, Fhat) when the caller keeps one.
    """
    pr = hbm_problem(sys, basis, Fhat) if problem is None else problem
    m = basis.H * sys.n
    if p is None:
        mode, pv = 1, 0.0
        zt = np.ascontiguousarray(zt, dtype=float)
        yp = np.ascontiguousarray(yp, dtype=float)
    else:
        mode, pv = 0, float(p)
        zt = yp = np.zeros(m)
    y, ok, it, rn, step, code, Jf, fu, fv = _newton_hbm(
        np.ascontiguousarray(y0, dtype=float), np.ascontiguousarray(s_x, dtype=float),
        np.ascontiguousarray(s_r, dtype=float), float(tol_r), float(tol_x), int(max_iter),
        int(max_halvings), mode, pv, zt, yp, _plain(pr))
    reason = REASONS[code]
    if code in (4, 5):              # the wording of solve()
        reason = (f"line search failed (residual {rn:.2e})" if code == 4 else
                  f"no convergence in {max_iter} iterations (residual {rn:.2e})")
    return NewtonResult(y, bool(ok), int(it), float(rn), float(step), reason, Jf, (fu, fv))


def residual_scale(sys, basis, X, w, s_x=None):
    """Row scales s_r of the residual: the row maxima of the scaled Jacobian
    |dR/dX| diag(s_x) at X (w in rad/s; s_x default x_scale per harmonic)."""
    s_x = np.tile(sys.x_scale, basis.H) if s_x is None else s_x
    J = hbm.residual(sys, basis, X, w)[1]
    return np.max(np.abs(J * s_x[None, :]), axis=1) + 1e-300


def solve_fixed(sys, basis, X0, wbar, tol=NEWTON_TOL, max_iter=60, s_r=None, Fhat=None,
                problem=None) -> NewtonResult:
    """The fixed-frequency HBM solve (module docstring): R(X, w_bar) = 0 from ``X0``.

    Unknowns scaled by x_scale per harmonic; ``s_r`` the residual scales (default
    :func:`residual_scale` at X0); ``tol`` both tol_r and tol_x. The result's ``y`` is X
    flattened (reshape to (basis.H, sys.n)), ``J`` [dR/dX | dR/dw_bar], ``extra`` (fu, fv).
    """
    x0 = np.asarray(X0, float).reshape(-1)
    s_x = np.tile(sys.x_scale, basis.H)
    if s_r is None:
        s_r = residual_scale(sys, basis, x0, wbar * sys.omega_ref, s_x)
    return newton_hbm(sys, basis, Fhat, x0, s_x, s_r, p=wbar, tol_r=tol, tol_x=tol,
                      max_iter=max_iter, problem=problem)


# --- the tangent of the continuation: one LU of [J; t_prev^T] ------------------------------

@njit(cache=True, nogil=True)
def tangent(Js, t_prev):
    """Unit null vector t of the scaled m x (m+1) Jacobian ``Js``, oriented along ``t_prev``,
    and the orientation sign det [Js; t^T] of the branch there: (t, sign).

    With u the solution of A u = e_{m+1}, A = [Js; t_prev^T], and t = +-u / |u|, the
    determinant lemma gives det [Js; t^T] = det A (t . u), so one LU factorisation
    P L U = A (LAPACK dgetrf) gives both: det A = (-1)^(row swaps) prod diag U. A singular A
    (dgetrf's info > 0) or a non-finite one gives t = NaN and sign 0.
    """
    m = Js.shape[0]
    N = m + 1
    F = np.empty((N, N))            # F[j, i] = A[i, j]: C-order F is A in Fortran order
    for i in range(m):
        for j in range(N):
            F[j, i] = Js[i, j]
    for j in range(N):
        F[j, m] = t_prev[j]
    nn = np.array([N], np.int32)
    piv = np.empty(N, np.int32)
    info = np.zeros(1, np.int32)
    dgetrf(nn.ctypes, nn.ctypes, F.ctypes, nn.ctypes, piv.ctypes, info.ctypes)
    u = np.zeros(N)
    if info[0] != 0:
        u[:] = np.nan
        return u, 0.0
    u[N - 1] = 1.0
    swaps = 0
    for i in range(N):              # u <- P^T e_{m+1}
        k = piv[i] - 1
        if k != i:
            u[i], u[k] = u[k], u[i]
            swaps += 1
    for k in range(N):              # L (unit lower, L[i, k] = F[k, i]) by columns
        for i in range(k + 1, N):
            u[i] -= F[k, i] * u[k]
    sign = 1.0 if swaps % 2 == 0 else -1.0
    for k in range(N - 1, -1, -1):  # U (U[i, k] = F[k, i]) by columns
        d = F[k, k]
        sign *= 1.0 if d > 0 else -1.0
        u[k] /= d
        for i in range(k):
            u[i] -= F[k, i] * u[k]
    if not np.all(np.isfinite(u)):
        u[:] = np.nan
        return u, 0.0
    nu = np.sqrt(np.sum(u * u))
    t = u / nu
    tu = np.sum(t * u)
    if np.sum(t * t_prev) < 0:
        t = -t
        tu = -tu
    return t, sign * (1.0 if tu > 0 else -1.0)
