"""Pseudo-arclength continuation of HBM solutions in the excitation frequency.

Unknowns y = [X (harmonics, H n), lam] with lam = w / omega_ref (the normalised frequency
w_bar). In scaled unknowns z = [X / x_scale, lam / lam_scale] the branch is followed by

    predictor   z_p = z_i + ds t_i,            t_i = unit tangent: [J_z] t = 0, t.t_{i-1} > 0
    corrector   R(z) = 0,  t_i . (z - z_p) = 0     (Newton, geardyn.newton)

Step control: ds grows by up to 2x when the corrector needs few iterations and is halved
on failure (no convergence, a turn of the tangent by more than ``max_angle``, or a flip of
the orientation sign det [J_z; t^T]) down to ``ds_min``, where the continuation stops and
says so. The orientation is constant along a branch, through its folds; a step that lands
on the other leg of a fold tighter than itself flips it (the N_max = 24 branch has folds
that turn through 2 rad within 1e-4 of arclength), and is retried shorter. A flip is
accepted at the smallest step only (a simple branch point flips it too). A fold is
flagged where the lam-component of the tangent changes sign. Hill stability
(geardyn.hill) is computed at every point when ``stability=True``; period-doubling (a real
multiplier crossing -1), branch points (+1 without a fold) and Neimark-Sacker crossings
are flagged from it. The frequency continuation's Newton is compiled
(:func:`geardyn.newton.newton_hbm`), a parameter continuation's is the generic one.
"""
from __future__ import annotations

import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from . import hbm, hill, rk
from .newton import newton, newton_hbm, tangent


@dataclasses.dataclass
class Branch:
    system: object
    basis: hbm.HarmonicBasis
    lam: list = dataclasses.field(default_factory=list)        # w_bar (or the parameter)
    w: list = dataclasses.field(default_factory=list)          # excitation frequency, rad/s
    X: list = dataclasses.field(default_factory=list)          # (H, n) harmonics
    tangent: list = dataclasses.field(default_factory=list)
    iterations: list = dataclasses.field(default_factory=list)
    exponents: list = dataclasses.field(default_factory=list)
    stable: list = dataclasses.field(default_factory=list)
    fold: list = dataclasses.field(default_factory=list)
    bifurcation: list = dataclasses.field(default_factory=list)  # "", "pd", "bp", "ns"
    stop_reason: str = ""
    completed: bool = False
    seconds: float = 0.0
    param_name: str = "wbar"
    extra: dict = dataclasses.field(default_factory=dict)
    requested: hbm.HarmonicBasis | None = None   # the (nmax, eta) asked for

    @property
    def reduced(self) -> bool:
        """True when the branch was computed in the sub-harmonic-free (eta = 1) subspace."""
        return self.requested is not None and self.requested.eta != self.basis.eta

    def harmonics(self, i, requested=True):
        """Harmonics at point i, in the requested (nmax, eta) layout unless requested=False."""
        X = self.X[i]
        if not requested or not self.reduced:
            return X.copy()
        return _to_full(X, self.requested)

    def __len__(self):
        return len(self.lam)

    def omega(self, i):
        """Excitation frequency (rad/s) at point i."""
        return self.w[i]

    def time(self, i, output="d4", n_samples=1024):
        """One base period of an output (system units) at point i, sampled uniformly."""
        x = hbm.time_samples(self.basis, self.X[i], n_samples)
        return x @ self.system.output(output)

    def d4_time(self, i, n_samples=256):
        """delta_4(t) in mm over one base period at point i (t from :meth:`period`)."""
        return self.time(i, "d4", n_samples) * 1e3

    def period(self, i):
        """The base period 2 pi eta / w (s) of the basis the point was computed in."""
        return 2 * np.pi * self.basis.eta / self.w[i]

    def state(self, i):
        """[x(0), x'(0)] of point i at excitation phase zero (a start for the integrator)."""
        return hbm.start_state(self.basis, self.X[i], self.w[i])

    def return_residual(self, i, tol=1e-8, system=None):
        """Shooting check of point i: RMS of (y(T_b) - y(0)) / rk.state_scale, y integrated
        over one base period T_b by geardyn.rk (the same force laws) from :meth:`state`.
        On a branch in a model parameter pass ``system``, the System at that point's
        parameter value (the branch only holds the one at its start).

        A true periodic orbit comes back to within the HBM truncation error; a spurious
        HBM solution (a truncation artefact with no orbit of the equations nearby) does
        not. Hill's stability is a statement about the truncated system only, so this is
        the check to make before reading an HBM point as a motion. Non-finite when the
        integration fails.
        """
        if system is None:
            if self.param_name != "wbar":
                raise ValueError(f"system: this branch runs in {self.param_name!r}; pass the "
                                 f"System at {self.param_name} = {self.lam[i]!r}")
            system = self.system
        w = self.w[i]
        y0 = self.state(i)
        r = rk.integrate(system, w, 0.0, self.period(i), y0, tol=tol)
        if not r.success:
            return float("nan")
        return float(np.sqrt(np.mean(((r.y[:y0.size] - y0) / rk.state_scale(system, w)) ** 2)))

    def stats(self, output="d4", n_samples=1024):
        """(max, mean, min) of an output along the branch: array (len, 3), system units."""
        vec = self.system.output(output)
        E = self.basis.synthesis(2 * np.pi * np.arange(n_samples) / n_samples)
        out = np.empty((len(self), 3))
        for i, X in enumerate(self.X):
            s = E @ (X @ vec)
            out[i] = s.max(), X[0] @ vec, s.min()
        return out


def _scales(sys, basis, lam_scale):
    """Scales of y = [X, p]: x_scale for every harmonic, lam_scale for p."""
    return np.concatenate([np.tile(sys.x_scale, basis.H), [lam_scale]])


def static_solution(sys, x0=None, tol=1e-10):
    """Equilibrium K x + W^T f(W x, 0) = F0 by Newton, started at ``x0`` (default +x_scale)."""
    x0 = sys.x_scale.copy() if x0 is None else np.asarray(x0, float)

    def fun(x):
        f, fu, _ = sys.nonlinear(x[:, None], np.zeros((sys.n, 1)))
        R = sys.K @ x + sys.W.T @ f[:, 0] - sys.F0
        J = sys.K + sys.W.T @ (fu[:, 0, None] * sys.W)
        return R, J, None

    s_r = np.abs(fun(x0)[1]) @ sys.x_scale + np.abs(sys.F0) + 1e-300
    res = newton(fun, x0, sys.x_scale, s_r, tol_r=tol, tol_x=tol, max_iter=60)
    if not res.converged:
        raise RuntimeError(f"static equilibrium not found: {res.reason} (residual {res.residual:.3g})")
    return res.y


def linear_guess(sys, basis, w, x_static):
    """Harmonics of the response of the system linearised at ``x_static`` (H x n)."""
    f, fu, fv = sys.nonlinear(x_static[:, None], np.zeros((sys.n, 1)))
    Kt = sys.K + sys.W.T @ (fu[:, 0, None] * sys.W)
    Ct = sys.C + sys.W.T @ (fv[:, 0, None] * sys.W)
    F = basis.forcing(sys)
    X = np.zeros((basis.H, sys.n))
    X[0] = x_static
    Wb = w / basis.eta
    for k in range(1, basis.nmax + 1):
        Fk = F[2 * k - 1] - 1j * F[2 * k]          # F cos + G sin = Re[(F - iG) e^{ikWt}]
        if not np.any(Fk):
            continue
        Z = Kt - (k * Wb) ** 2 * sys.M + 1j * k * Wb * Ct
        Xk = np.linalg.solve(Z, Fk)
        X[2 * k - 1] = Xk.real
        X[2 * k] = -Xk.imag
    return X


class _Problem:
    """R(y) and [dR/dX | dR/dp] for y = [X, p] with p = w_bar (frequency continuation)."""

    def __init__(self, sys, basis):
        self.sys0, self.basis = sys, basis
        self.Fhat = basis.forcing(sys)
        self.m = basis.H * sys.n
        self.n = sys.n

    def system(self, p):
        return self.sys0

    def w(self, p):
        return p * self.sys0.omega_ref

    def eval(self, y):
        X = y[:self.m].reshape(self.basis.H, self.n)
        R, J, Jw, aux = hbm.residual(self.sys0, self.basis, X, self.w(y[self.m]), self.Fhat)
        return R, np.column_stack([J, Jw * self.sys0.omega_ref]), aux

    def solve_fixed(self, x0, p, s_x, s_r, tol, max_iter):
        """Newton on R(X, p) = 0 at fixed p; the result's J is [dR/dX | dR/dp]."""
        return newton_hbm(self.sys0, self.basis, self.Fhat, x0, s_x, s_r, p=p, tol_r=tol,
                          tol_x=tol, max_iter=max_iter)

    def solve_arc(self, yp, zt, s, s_r, tol, max_iter):
        """Newton on R(y) = 0, zt . (y - yp) / s = 0 from yp; J as in solve_fixed."""
        return newton_hbm(self.sys0, self.basis, self.Fhat, yp, s, s_r, zt=zt, yp=yp,
                          tol_r=tol, tol_x=tol, max_iter=max_iter)


class _ParameterProblem(_Problem):
    """The same for a model parameter p at a fixed frequency; dR/dp by central differences.

    ``system_of(p)`` builds the System at parameter value p (e.g. a driveline whose modal
    damping is rebuilt for a changed inertia); dR/dp uses steps of ``rel_step * max(|p|, 1)``.
    """

    def __init__(self, system_of, basis, w, p0, rel_step=1e-6):
        super().__init__(system_of(p0), basis)
        self.system_of, self.w_fixed, self.rel_step = system_of, w, rel_step
        self._cache = {}

    def system(self, p):
        p = float(p)
        if p not in self._cache:
            if len(self._cache) > 8:
                self._cache.clear()
            self._cache[p] = self.system_of(p)
        return self._cache[p]

    def w(self, p):
        return self.w_fixed

    def eval(self, y):
        X = y[:self.m].reshape(self.basis.H, self.n)
        p = float(y[self.m])
        h = self.rel_step * max(abs(p), 1.0)
        try:
            sysp = self.system(p)
        except ValueError:
            # a Newton iterate outside the parameter's valid range (e.g. a negative
            # stiffness): a non-finite residual, which Newton's line search backs off from
            nan = np.full(self.m, np.nan)
            return nan, np.full((self.m, self.m + 1), np.nan), None
        R, J, _, aux = hbm.residual(sysp, self.basis, X, self.w_fixed)
        pts, vals = [], []            # the stencil p +- h; one-sided at the valid range's edge
        for q in (p + h, p - h):
            try:
                vals.append(hbm.residual(self.system(q), self.basis, X, self.w_fixed,
                                         jacobian=False)[0])
                pts.append(q)
            except ValueError:
                pass
        if not pts:
            raise ValueError(f"p: no valid parameter within {h:g} of {p!r} for dR/dp")
        if len(pts) == 1:
            pts, vals = pts + [p], vals + [R]
        dRdp = (vals[0] - vals[1]) / (pts[0] - pts[1])
        return R, np.column_stack([J, dRdp]), aux

    def solve_fixed(self, x0, p, s_x, s_r, tol, max_iter):
        m = self.m

        def fun(xv):
            R, Jf, aux = self.eval(np.concatenate([xv, [p]]))
            return R, Jf[:, :m], (Jf, aux)
        return _unpack(newton(fun, x0, s_x, s_r, tol_r=tol, tol_x=tol, max_iter=max_iter))

    def solve_arc(self, yp, zt, s, s_r, tol, max_iter):
        def fun(yv):
            R, Jf, aux = self.eval(yv)
            g = zt @ ((yv - yp) / s)
            return np.concatenate([R, [g]]), np.vstack([Jf, (zt / s)[None, :]]), (Jf, aux)
        return _unpack(newton(fun, yp, s, s_r, tol_r=tol, tol_x=tol, max_iter=max_iter))


def _unpack(res):
    """A Python-newton result with extra = (Jf, aux) in the form of newton_hbm's."""
    if res.extra is not None:
        res.J, res.extra = res.extra
    return res


def _tangent(Jfull_scaled, t_prev):
    """Unit null vector t of the scaled (m x m+1) Jacobian J, oriented along t_prev, and the
    orientation sign det [J; t^T] of the branch there (:func:`geardyn.newton.tangent`, one
    LU factorisation of [J; t_prev^T]).

    The sign is constant along a regularly traced branch, folds included; it flips where
    a step jumps from one leg of a tight fold onto the other without going round it, and
    at a simple branch point.
    """
    return tangent(np.ascontiguousarray(Jfull_scaled, dtype=float),
                   np.ascontiguousarray(t_prev, dtype=float))


def solve_and_continue(sys, w_start, w_end, nmax, eta=1, nt=None, X0=None, stability=True,
                       symmetry=True, quadrature="cell", **options):
    """Trace the HBM response branch from w_bar = ``w_start`` towards ``w_end``.

    ``w_start``/``w_end`` are normalised frequencies (w / sys.omega_ref). ``X0`` (H x n, or
    any smaller harmonic set to be padded) is the initial guess at w_start; default: the
    response of the system linearised at its static equilibrium. ``options`` go to the
    tracer (``ds, ds_min, ds_max, lam_scale, max_points, tol, max_iter, target_iter,
    max_angle, progress, hill_workers``); ``quadrature`` ("cell" or "point") is the AFT's treatment of
    the contact kinks (:mod:`geardyn.hbm`). Returns a :class:`Branch` with ``completed`` True only if
    w_end was reached; otherwise ``stop_reason`` says why.
    """
    for name, v in (("w_start", w_start), ("w_end", w_end)):
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name}: must be a positive finite normalised frequency, got {v!r}")
    if w_start == w_end:
        raise ValueError("w_end: must differ from w_start")
    basis = hbm.HarmonicBasis(nmax, eta, nt, quadrature)
    if X0 is None:
        X0 = linear_guess(sys, basis, w_start * sys.omega_ref, static_solution(sys))
    basis, requested, X0 = _choose_basis(basis, X0, sys.n, symmetry)
    br = Branch(sys, basis, requested=requested)
    return _trace(_Problem(sys, basis), br, X0, w_start, w_end, stability, **options)


def continue_parameter(system_of, p_start, p_end, wbar, X0, nmax, eta=1, nt=None,
                       stability=True, symmetry=True, param_name="p", quadrature="cell",
                       **options):
    """Trace HBM solutions at fixed w_bar while a model parameter p runs p_start -> p_end.

    ``system_of(p)`` returns the System at p; ``X0`` are harmonics of a solution (or a
    guess) at p_start in the (nmax, eta) layout or the sub-harmonic-free one. Same tracer
    and options as :func:`solve_and_continue`; ``lam`` of the branch holds p.
    """
    for name, v in (("p_start", p_start), ("p_end", p_end), ("wbar", wbar)):
        if not np.isfinite(v):
            raise ValueError(f"{name}: must be finite, got {v!r}")
    if p_start == p_end:
        raise ValueError("p_end: must differ from p_start")
    sys0 = system_of(p_start)
    basis = hbm.HarmonicBasis(nmax, eta, nt, quadrature)
    X0 = np.asarray(X0, float)
    if X0.shape[0] != basis.H and eta > 1 and X0.shape[0] == 2 * (nmax // eta) + 1:
        X0 = Branch(sys0, hbm.HarmonicBasis(nmax // eta, 1, None if nt is None else nt // eta),
                    requested=basis, X=[X0]).harmonics(0)
    basis, requested, X0 = _choose_basis(basis, X0, sys0.n, symmetry)
    br = Branch(sys0, basis, requested=requested, param_name=param_name)
    prob = _ParameterProblem(system_of, basis, wbar * sys0.omega_ref, p_start)
    options.setdefault("lam_scale", 0.01 * max(abs(p_start), abs(p_end)))
    return _trace(prob, br, X0, p_start, p_end, stability, **options)


def _choose_basis(basis, X0, n, symmetry):
    X0 = _pad(np.asarray(X0, float), basis.H, n)
    requested = basis
    if symmetry and basis.eta > 1 and _is_T_periodic(X0, basis):
        # A guess without sub-harmonics stays without them (the residual of a T-periodic X
        # has none and Newton adds none): the branch is exactly the eta = 1 branch with
        # nmax // eta harmonics, computed so at 1/eta^3 of the cost. Its Hill exponents
        # (mod i w) hold every Floquet exponent of the T-periodic orbit, period-doubling
        # (multiplier -1 over T) included.
        nt = basis.nt // basis.eta
        reduced = hbm.HarmonicBasis(basis.nmax // basis.eta, 1,
                                    max(nt, 4 * (basis.nmax // basis.eta) + 1), basis.quadrature)
        return reduced, requested, _subharmonic_free(X0, basis)
    return basis, requested, X0


def _trace(prob, br, X0, p_start, p_end, stability, ds=0.05, ds_min=1e-6, ds_max=0.5,
           lam_scale=0.01, max_points=3000, tol=1e-6, max_iter=20, target_iter=4,
           max_angle=0.35, progress=None, hill_workers=2):
    """The predictor-corrector loop of the module docstring, from (X0, p_start).

    With ``hill_workers`` > 0 the Hill eigenproblem of each point runs in that many worker
    threads while the tracer goes on (LAPACK releases the GIL); the results are collected,
    in order, before the branch is returned, and are the same as computed inline
    (``hill_workers=0``). A ``progress`` callback sees ``stable[-1]`` and ``exponents[-1]``
    as None while that point's Hill problem is pending (inline: already set).
    """
    if not isinstance(hill_workers, (int, np.integer)) or hill_workers < 0:
        raise ValueError(f"hill_workers: must be an integer >= 0, got {hill_workers!r}")
    pool = ThreadPoolExecutor(int(hill_workers)) if stability and hill_workers else None
    try:
        return _trace_loop(prob, br, X0, p_start, p_end, stability, ds, ds_min, ds_max,
                           lam_scale, max_points, tol, max_iter, target_iter, max_angle,
                           progress, pool)
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)


def _trace_loop(prob, br, X0, p_start, p_end, stability, ds, ds_min, ds_max, lam_scale,
                max_points, tol, max_iter, target_iter, max_angle, progress, pool):
    t0 = time.perf_counter()
    br.extra["_pool"] = pool
    sys, basis = prob.sys0, prob.basis
    n, H = sys.n, basis.H
    m = n * H
    name = br.param_name
    direction = 1.0 if p_end > p_start else -1.0
    s = _scales(sys, basis, lam_scale)
    y = np.concatenate([X0.reshape(-1), [p_start]])
    R, Jf, _ = prob.eval(y)
    # residual scale: row norms of the scaled Jacobian at the start, fixed along the branch
    s_r = np.max(np.abs(Jf[:, :m] * s[None, :m]), axis=1) + 1e-300

    res = prob.solve_fixed(y[:m], p_start, s[:m], s_r, tol, 4 * max_iter)
    if not res.converged:
        br.stop_reason = (f"no HBM solution at the start {name}={p_start}: {res.reason} "
                          f"(scaled residual {res.residual:.2e})")
        br.seconds = time.perf_counter() - t0
        br.extra.pop("_pool", None)
        return br
    y = np.concatenate([res.y, [p_start]])
    Jf, aux = res.J, res.extra
    t_prev = np.zeros(m + 1)
    t_prev[-1] = direction
    tan, orient = _tangent((Jf / s_r[:, None]) * s[None, :], t_prev)
    orient = [orient]
    _record(br, prob, y, tan, res.iterations, aux, Jf, stability)

    s_r_aug = np.concatenate([s_r, [1.0]])

    def corrector(y, zt, ds):
        """One predictor-corrector step along zt; (y_new, t_new, result) or None."""
        lam = y[-1]
        yp = y + ds * zt * s
        if (yp[-1] - p_end) * direction > 0 and zt[-1] * direction > 0:
            # land exactly on p_end
            res = prob.solve_fixed(y[:m] + (yp[:m] - y[:m]) * (p_end - lam) / (yp[-1] - lam),
                                   p_end, s[:m], s_r, tol, max_iter)
            ynew = np.concatenate([res.y, [p_end]]) if res.converged else None
        else:
            res = prob.solve_arc(yp, zt, s, s_r_aug, tol, max_iter)
            ynew = res.y if res.converged else None
        if ynew is None:
            return None, None, res
        Jf, aux = res.J, res.extra          # Newton's last evaluation is at ynew
        tnew, o = _tangent((Jf / s_r[:, None]) * s[None, :], zt)
        if not np.all(np.isfinite(tnew)):
            return None, None, res          # [J; t] singular: no tangent, retry shorter
        if tnew @ ((ynew - y) / s) < 0:
            # a hairpin: keep moving away from the last point, not back along the branch
            tnew, o = -tnew, -o
        if np.arccos(np.clip(tnew @ zt, -1, 1)) > max_angle and (
                ds > 2 * ds_min or _on_traced(br, s, ynew / s, y / s)):
            # a sharp turn is accepted only at the smallest step and off the traced path
            return None, None, res
        if o != orient[0] and ds > 2 * ds_min:
            # the orientation flipped: the step jumped across a tight fold onto its other
            # leg (or crossed a branch point); retry shorter, accepted only at the smallest
            return None, None, res
        orient[0] = o
        return ynew, tnew, (res, Jf, aux)

    while len(br) < max_points:
        if (y[-1] - p_end) * direction >= 0:
            br.completed = True
            br.stop_reason = f"reached {name}={p_end}"
            break
        ynew = None
        last_reason = ""
        while ds >= ds_min:
            ynew, tnew, out = corrector(y, tan, ds)
            if ynew is not None:
                break
            last_reason = out.reason
            ds *= 0.5
        corner = False
        if ynew is None and len(br) >= 2:
            ynew, tnew, out = _corner(prob, y, br, tan, s, s_r, tol, max_iter)
            corner = ynew is not None
        if ynew is None:
            br.stop_reason = (f"step size below ds_min={ds_min} at {name}={y[-1]:.5f} "
                              f"(last corrector: {last_reason}; corner rescue found nothing)")
            break
        if corner:
            res, Jf, aux, orient[0] = out     # a corner starts the orientation afresh
        else:
            res, Jf, aux = out
        y, tan = ynew, tnew
        _record(br, prob, y, tan, res.iterations, aux, Jf, stability)
        if corner:
            br.extra.setdefault("corners", []).append(len(br) - 1)
        if _returns_onto_itself(br, s):
            br.stop_reason = f"the branch closes onto itself (a loop) at {name}={y[-1]:.5f}"
            break
        if (y[-1] - p_start) * direction < -1e-12 and tan[-1] * direction < 0:
            br.stop_reason = f"branch turned back out of the range at {name}={y[-1]:.5f}"
            break
        factor = np.clip(np.sqrt(target_iter / max(res.iterations, 1)), 0.5, 2.0)
        ds = float(np.clip(ds * factor, ds_min, ds_max))
        if progress is not None:
            progress(br)
    else:
        br.stop_reason = f"max_points={max_points} reached at {name}={y[-1]:.5f}"
    for i, fut in br.extra.pop("_hill", {}).items():
        br.exponents[i] = ex = fut.result()
        br.stable[i] = hill.is_stable(ex, br.w[i], br.basis.eta)
    br.extra.pop("_pool", None)
    _flag(br)
    br.extra.pop("_z", None)
    br.seconds = time.perf_counter() - t0
    return br


def _corner(prob, y, br, tan, s, s_r, tol, max_iter):
    """Rescue at a corner of the branch; (y, tangent, (result, Jf, aux)) or (None, None, None).

    A contact that switches on within a fraction of a time sample turns the branch at a
    corner (a grazing fold) that no tangent predictor follows. At a fixed frequency a
    little behind (then ahead of) the last point, Newton is started from extrapolations
    of the last steps; a solution counts only if it is not on the branch already traced
    (its distance to the last segments exceeds half its distance to the last point).
    """
    m = prob.m
    x, lam = y[:m], y[-1]
    z = y / s

    def near_old(zc):
        return _on_traced(br, s, zc, z)

    back = -np.sign(tan[-1]) or 1.0
    refs = [br.X[-j].reshape(-1) for j in (2, 3, 5, 9) if len(br) >= j]
    for sgn in (back, -back):
        for dl in (1e-6, 1e-5, 1e-4):
            for xr in refs:
                for k in (1.0, 3.0):
                    lam_new = lam + sgn * dl
                    res = prob.solve_fixed(x + k * (x - xr), lam_new, s[:m], s_r, tol, max_iter)
                    if not res.converged:
                        continue
                    ynew = np.concatenate([res.y, [lam_new]])
                    if near_old(ynew / s):
                        continue
                    Jf, aux = res.J, res.extra
                    step = (ynew - y) / s
                    t, o = _tangent((Jf / s_r[:, None]) * s[None, :], step / np.linalg.norm(step))
                    return ynew, t, (res, Jf, aux, o)
    return None, None, None


def _scaled_points(br, s):
    """The branch points as scaled vectors [X, p] / s (n_points x m+1), grown incrementally
    during a trace (kept in br.extra["_z"], dropped when the trace ends)."""
    buf, k = br.extra.get("_z", (np.empty((64, s.size)), 0))
    if len(br) > buf.shape[0]:
        buf = np.concatenate([buf, np.empty((max(len(br), 2 * buf.shape[0]) - buf.shape[0],
                                             s.size))])
    for i in range(k, len(br)):
        buf[i, :-1] = br.X[i].reshape(-1)
        buf[i, -1] = br.lam[i]
        buf[i] /= s
    br.extra["_z"] = (buf, len(br))
    return buf[:len(br)]


def _near_segments(Z, z, r):
    """Indices of the segments Z[i] -> Z[i+1] whose p-range (the last coordinate) comes
    within r of z's: only these can lie within r of z."""
    pa, pb = Z[:-1, -1], Z[1:, -1]
    return np.flatnonzero((np.minimum(pa, pb) - r <= z[-1]) & (np.maximum(pa, pb) + r >= z[-1]))


def _distances(Z, idx, z):
    """Distance of z to the segments Z[i] -> Z[i+1], i in idx, and the segments."""
    a, ab = Z[idx], Z[idx + 1] - Z[idx]
    t = np.clip(np.einsum("ij,ij->i", z - a, ab)
                / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1)
    return np.linalg.norm(z - a - t[:, None] * ab, axis=1), ab


def _on_traced(br, s, zc, z):
    """zc (scaled) lies on the traced polyline: closer to it than half its step from z."""
    old = _scaled_points(br, s)
    if len(old) < 2:
        return False
    r = 0.5 * np.linalg.norm(zc - z)
    idx = _near_segments(old, zc, r)
    return bool(idx.size) and bool(np.any(_distances(old, idx, zc)[0] < r))


def _returns_onto_itself(br, s, skip=10):
    """The newest step runs along a part of the branch traced more than ``skip`` points ago.

    True when the new point lies within a tenth of the last step length of an old
    segment whose direction agrees with the current tangent (cosine > 0.99).
    """
    if len(br) <= skip + 2:
        return False
    Z = _scaled_points(br, s)
    z, step = Z[-1], np.linalg.norm(Z[-1] - Z[-2])
    old = Z[:-skip]
    idx = _near_segments(old, z, 0.1 * step)
    if not idx.size:
        return False
    d, ab = _distances(old, idx, z)
    cos = (ab @ br.tangent[-1]) / np.maximum(np.linalg.norm(ab, axis=1), 1e-300)
    return bool(np.any((d < 0.1 * step) & (cos > 0.99)))


def _is_T_periodic(X, basis, rtol=1e-12):
    """No harmonic k with k mod eta != 0 (relative to the largest coefficient)."""
    k = basis.harmonic_of_row
    sub = np.abs(X[k % basis.eta != 0]).max(initial=0.0)
    return sub <= rtol * max(np.abs(X).max(), 1e-300)


def _subharmonic_free(X, basis):
    """Harmonics k = j eta of X (eta basis) as harmonics j of the eta = 1 basis."""
    eta = basis.eta
    nr = basis.nmax // eta
    out = np.zeros((2 * nr + 1, X.shape[1]))
    out[0] = X[0]
    for j in range(1, nr + 1):
        out[2 * j - 1] = X[2 * j * eta - 1]
        out[2 * j] = X[2 * j * eta]
    return out


def _to_full(Xr, full):
    """Harmonics j of the eta = 1 basis as harmonics j eta of the ``full`` (eta) basis."""
    eta = full.eta
    out = np.zeros((full.H, Xr.shape[1]))
    out[0] = Xr[0]
    for j in range(1, full.nmax // eta + 1):
        out[2 * j * eta - 1] = Xr[2 * j - 1]
        out[2 * j * eta] = Xr[2 * j]
    return out


def _pad(X0, H, n):
    X0 = np.atleast_2d(X0)
    if X0.shape == (H, n):
        return X0.copy()
    if X0.ndim == 2 and X0.shape[1] == n:
        out = np.zeros((H, n))
        k = min(H, X0.shape[0])
        out[:k] = X0[:k]
        return out
    raise ValueError(f"X0: expected harmonics of shape ({H}, {n}), got {X0.shape}")


def _record(br, prob, y, tan, iters, aux, Jf, stability):
    basis = br.basis
    m = prob.m
    p = float(y[-1])
    w = prob.w(p)
    br.lam.append(p)
    br.w.append(w)
    br.X.append(y[:m].reshape(basis.H, prob.n).copy())
    br.tangent.append(tan.copy())
    br.iterations.append(int(iters))
    pool = br.extra.get("_pool")
    if stability and pool is not None:
        br.extra.setdefault("_hill", {})[len(br) - 1] = pool.submit(
            hill.floquet_exponents, prob.system(p), basis, w, Jf[:, :m], aux[1])
        br.exponents.append(None)
        br.stable.append(None)
    elif stability:
        ex = hill.floquet_exponents(prob.system(p), basis, w, Jf[:, :m], aux[1])
        br.exponents.append(ex)
        br.stable.append(hill.is_stable(ex, w, basis.eta))
    else:
        br.exponents.append(None)
        br.stable.append(None)


def _flag(br):
    """Fold (tangent lam-component sign change) and bifurcation flags between points."""
    nb = len(br)
    br.fold = [False] * nb
    br.bifurcation = [""] * nb
    for i in range(1, nb):
        if np.sign(br.tangent[i][-1]) != np.sign(br.tangent[i - 1][-1]):
            br.fold[i] = True
    if not br.exponents or br.exponents[0] is None:
        return
    for i in range(1, nb):
        if br.stable[i] == br.stable[i - 1] or br.fold[i] or (i + 1 < nb and br.fold[i + 1]):
            continue
        j = i if not br.stable[i] else i - 1          # the unstable one of the pair
        if not (np.all(np.isfinite(br.exponents[i])) and np.all(np.isfinite(br.exponents[i - 1]))):
            continue                                  # Hill failed at one of them
        w = br.w[j]
        mu = hill.multipliers(br.exponents[j], w, br.basis.eta)
        lead = mu[np.argmax(np.abs(mu))]
        if abs(lead.imag) > 1e-6 * abs(lead):
            br.bifurcation[i] = "ns"
        elif lead.real < 0:
            br.bifurcation[i] = "pd"
        else:
            br.bifurcation[i] = "bp"
