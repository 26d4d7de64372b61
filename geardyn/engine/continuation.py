"""Pseudo-arclength continuation of HBM solutions, in the frequency or in a parameter.

Unknowns y = [X (harmonics, H n), lam] with lam = w / omega_ref (the normalised frequency
w_bar) or a model parameter p at a fixed frequency. In scaled unknowns
z = [X / x_scale, lam / lam_scale] the branch is followed by

    predictor   z_p = z_i + ds t_i,            t_i = unit tangent: [J_z] t = 0, t.t_{i-1} > 0
    corrector   R(z) = 0,  t_i . (z - z_p) = 0     (Newton, geardyn.engine.newton)

The loop, its step control and the rewind are the one of every branch
(:mod:`geardyn.engine.arclength`); what is said here is what it does on an HBM branch.
Step control: ds grows by up to 2x when the corrector needs few iterations and is halved
on failure (no convergence, a turn of the tangent by more than ``max_angle``, or a flip of
the orientation sign det [J_z; t^T]) down to ``ds_min``. Where even ``ds_min`` fails (and
the corner rescue finds nothing) the tracer does not stop at once: the steps that led
there were too long for the branch's curvature (a grazing fold of the contact can turn the
branch through pi within 1e-5 of arclength, and a step of the normal size lands on it
slightly off, where no short step continues), so it *rewinds* - drops the last 4 2^level
points - and traces on with ``ds_max`` and ``max_angle`` reduced by 4 and 0.6 per level
(at most ``max_rewinds`` levels); ``rewind_points`` accepted points later the level drops
back one step. Only when the smallest level fails too does the continuation stop, and it
says so. The rewinds are listed in ``Branch.rewinds``: the caller never has to find the
right step settings by hand. The orientation is constant along a branch, through its folds; a step that lands
on the other leg of a fold tighter than itself flips it (the N_max = 24 branch has folds
that turn through 2 rad within 1e-4 of arclength), and is retried shorter. A flip is
accepted at the smallest step only (a simple branch point flips it too). A fold is
flagged where the lam-component of the tangent changes sign. The stability of every
point is the verdict chosen by ``stability`` (:mod:`geardyn.engine.stability`:
``"floquet"``, the default for True, or ``"hill"``; False for none); period-doubling
(a real multiplier crossing -1), branch points (+1 without a fold) and Neimark-Sacker
crossings are flagged from it.

The pieces: :class:`TraceOptions` (the tracer's settings, an immutable validated record),
:class:`FrequencyProblem` / :class:`ParameterProblem` (R(y) and its Jacobian; the fixed-p
solve of both is :func:`geardyn.engine.newton.solve_fixed`, the frequency corrector is
compiled, a parameter corrector is the generic Newton with dR/dp by differences),
:class:`Tracer` (the HBM branch as the problem of :func:`geardyn.engine.arclength.trace`:
its steps and their state - orientation, pending Hill problems, the scaled points of the
branch), :class:`Branch` (the result).
"""
from __future__ import annotations

import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .._checks import check_integer, check_number
from . import arclength, hbm
from . import stability as _stability
from .newton import NEWTON_TOL, hbm_problem, newton, newton_hbm, solve_fixed, tangent
from .starts import linear_guess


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
    corners: list = dataclasses.field(default_factory=list)    # points reached by a corner rescue
    rewinds: list = dataclasses.field(default_factory=list)    # (point, lam, level) of each rewind
    start: str = "guess"          # how the first point was found ("guess", "forcing homotopy")
    lam_scale: float = 0.01       # the tracer's scale of lam in the scaled unknowns
    residual_scale: np.ndarray | None = None   # the tracer's residual row scales s_r
    requested: hbm.HarmonicBasis | None = None   # the (nmax, eta) asked for
    verdict: object = None        # the stability Verdict of ``stable`` (None: not computed)

    @property
    def reduced(self) -> bool:
        """True when the branch was computed in the sub-harmonic-free (eta = 1) subspace."""
        return self.requested is not None and self.requested.eta != self.basis.eta

    def harmonics(self, i, requested=True):
        """Harmonics at point i, in the requested (nmax, eta) layout unless requested=False."""
        X = self.X[i]
        if not requested or not self.reduced:
            return X.copy()
        return hbm.to_full(X, self.requested)

    def __len__(self):
        return len(self.lam)

    def time(self, i, output, n_samples=1024):
        """One base period (:meth:`period`) of a System output at point i, sampled
        uniformly from excitation phase zero (system units)."""
        x = hbm.time_samples(self.basis, self.X[i], n_samples)
        return x @ self.system.output(output)

    def period(self, i):
        """The base period 2 pi eta / w (s) of the basis the point was computed in."""
        return 2 * np.pi * self.basis.eta / self.w[i]

    def state(self, i):
        """[x(0), x'(0)] of point i at excitation phase zero (a start for the integrator)."""
        return hbm.start_state(self.basis, self.X[i], self.w[i])

    def stats(self, output, n_samples=1024):
        """(max, mean, min) of an output along the branch: array (len, 3), system units."""
        vec = self.system.output(output)
        E = self.basis.synthesis(2 * np.pi * np.arange(n_samples) / n_samples)
        out = np.empty((len(self), 3))
        for i, X in enumerate(self.X):
            s = E @ (X @ vec)
            out[i] = s.max(), X[0] @ vec, s.min()
        return out


# ------------------------------------------------------------------------------ options
@dataclasses.dataclass(frozen=True)
class TraceOptions(arclength.StepOptions):
    """The HBM tracer's settings: the shared :class:`~geardyn.engine.arclength.StepOptions`
    (``ds, ds_min, ds_max, lam_scale, max_points, max_iter, target_iter, max_angle,
    max_rewinds, rewind_points, progress``) and ``tol`` the corrector's Newton tolerance
    along the branch (tol_r = tol_x; the isolated solves of a trace - its start, its
    landing on the end of the range, a corner rescue - are fixed-parameter solves at
    :data:`geardyn.engine.newton.NEWTON_TOL`, like every other; the start gets 4 x
    ``max_iter``), ``hill_workers`` threads for the stability problems (Hill's or
    Floquet's; 0: inline). Validated when built.
    """
    tol: float = 1e-6
    hill_workers: int = 2

    def __post_init__(self):
        super().__post_init__()
        check_number("tol", self.tol, positive=True)
        check_integer("hill_workers", self.hill_workers, 0)


def trace_options(options: dict, **defaults) -> TraceOptions:
    """The tracer's options from the keyword options of an entry point: either
    ``options=TraceOptions(...)`` alone, or :class:`TraceOptions` fields (over
    ``defaults``)."""
    if "options" in options:
        opts = options.pop("options")
        if options:
            raise ValueError(f"{next(iter(options))}: give tracer options as keywords or as "
                             f"options=TraceOptions(...), not both")
        if not isinstance(opts, TraceOptions):
            raise ValueError(f"options: expected a TraceOptions, got {type(opts).__name__}")
        return opts
    return TraceOptions.from_options({**defaults, **options})


# ----------------------------------------------------------------------------- problems
def scales(sys, basis, lam_scale):
    """Scales of y = [X, p]: x_scale for every harmonic, lam_scale for p."""
    return np.concatenate([np.tile(sys.x_scale, basis.H), [lam_scale]])


class FrequencyProblem:
    """R(y) and [dR/dX | dR/dp] for y = [X, p] with p = w_bar (frequency continuation)."""

    def __init__(self, sys, basis):
        self.sys0, self.basis = sys, basis
        self.Fhat = basis.forcing(sys)
        self.m = basis.H * sys.n
        self.n = sys.n
        self.record = hbm_problem(sys, basis, self.Fhat)

    def system(self, p):
        return self.sys0

    def w(self, p):
        return p * self.sys0.omega_ref

    def eval(self, y):
        X = y[:self.m].reshape(self.basis.H, self.n)
        R, J, Jw, aux = hbm.residual(self.sys0, self.basis, X, self.w(y[self.m]), self.Fhat)
        return R, np.column_stack([J, Jw * self.sys0.omega_ref]), aux

    def solve_fixed(self, x0, p, s_r, tol, max_iter):
        """Newton on R(X, p) = 0 at fixed p; the result's J is [dR/dX | dR/dp]."""
        return solve_fixed(self.sys0, self.basis, x0, p, tol=tol, max_iter=max_iter,
                           s_r=s_r, problem=self.record)

    def solve_arc(self, yp, zt, s, s_r, tol, max_iter):
        """Newton on R(y) = 0, zt . (y - yp) / s = 0 from yp; J as in solve_fixed."""
        return newton_hbm(self.sys0, self.basis, self.Fhat, yp, s, s_r, zt=zt, yp=yp,
                          tol_r=tol, tol_x=tol, max_iter=max_iter, problem=self.record)


class ParameterProblem(FrequencyProblem):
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

    def solve_fixed(self, x0, p, s_r, tol, max_iter):
        """The fixed-frequency solve in the System at p; J is then [dR/dX | dR/dp]."""
        sysp = self.system(p)
        res = solve_fixed(sysp, self.basis, x0, self.w_fixed / sysp.omega_ref, tol=tol,
                          max_iter=max_iter, s_r=s_r)
        if res.converged:
            res.J, res.extra = self.eval(np.concatenate([res.y, [p]]))[1:]
        return res

    def solve_arc(self, yp, zt, s, s_r, tol, max_iter):
        def fun(yv):
            R, Jf, aux = self.eval(yv)
            g = zt @ ((yv - yp) / s)
            return np.concatenate([R, [g]]), np.vstack([Jf, (zt / s)[None, :]]), (Jf, aux)
        res = newton(fun, yp, s, s_r, tol_r=tol, tol_x=tol, max_iter=max_iter)
        if res.extra is not None:          # the form of newton_hbm's result
            res.J, res.extra = res.extra
        return res


# ------------------------------------------------------------------------------ entries
def solve_and_continue(sys, w_start, w_end, nmax, eta=1, nt=None, X0=None, stability=True,
                       symmetry=True, quadrature="cell", **options):
    """Trace the HBM response branch from w_bar = ``w_start`` towards ``w_end``.

    ``w_start``/``w_end`` are normalised frequencies (w / sys.omega_ref). ``X0`` (H x n, or
    any smaller harmonic set to be padded) is the initial guess at w_start; default: the
    response of the system linearised at its static equilibrium
    (:func:`geardyn.engine.starts.linear_guess`). ``options`` are :class:`TraceOptions`
    fields (``ds, ds_min, ds_max, lam_scale, max_points, tol, max_iter, target_iter,
    max_angle, progress, hill_workers``), or ``options=TraceOptions(...)``; ``quadrature``
    ("cell" or "point") is the AFT's treatment of the contact kinks
    (:mod:`geardyn.engine.hbm`). Returns a :class:`Branch` with ``completed`` True only if
    w_end was reached; otherwise ``stop_reason`` says why.
    """
    opts = trace_options(dict(options))
    for name, v in (("w_start", w_start), ("w_end", w_end)):
        if not np.isfinite(v) or v <= 0:
            raise ValueError(f"{name}: must be a positive finite normalised frequency, got {v!r}")
    if w_start == w_end:
        raise ValueError("w_end: must differ from w_start")
    basis = hbm.HarmonicBasis(nmax, eta, nt, quadrature)
    guess = X0 is None
    if guess:
        X0 = linear_guess(sys, basis, w_start * sys.omega_ref)
    basis, requested, X0 = _choose_basis(basis, X0, sys.n, symmetry)
    br = Branch(sys, basis, requested=requested)
    stability = _stability.choose(stability)
    br = Tracer(FrequencyProblem(sys, basis), br, opts, stability).run(X0, w_start, w_end)
    if guess and not len(br):
        # the linear response is too far from the nonlinear one at w_start (e.g. a gear
        # rattling there): reach it from the linear regime by the forcing homotopy
        Xh, why = forcing_homotopy(sys, basis, w_start, opts)
        if Xh is None:
            br.stop_reason += f"; the forcing homotopy found no start either ({why})"
            return br
        t0 = br.seconds
        br = Branch(sys, basis, requested=requested, start="forcing homotopy")
        br = Tracer(FrequencyProblem(sys, basis), br, opts, stability).run(Xh, w_start, w_end)
        br.seconds += t0
    return br


def forcing_homotopy(sys, basis, wbar, options=None, s0=1e-3):
    """Harmonics (``basis``) of a solution at w_bar reached from the linear regime:
    the excitation amplitudes Fc, Fs are scaled by s and s is continued from ``s0`` (where
    the linear guess is exact to O(s0)) to 1 by the same tracer, through folds in s.

    Returns ``(X, "")`` or ``(None, reason)``. Used by :func:`solve_and_continue` when
    Newton from the linear guess finds no solution at the start.
    """
    def system_of(s):
        return sys.replace(Fc=s * sys.Fc, Fs=s * sys.Fs)
    opts = (options or TraceOptions()).replace(lam_scale=0.01, hill_workers=0, progress=None)
    X0 = linear_guess(system_of(s0), basis, wbar * sys.omega_ref)
    prob = ParameterProblem(system_of, basis, wbar * sys.omega_ref, s0)
    br = Branch(prob.sys0, basis, param_name="forcing scale")
    br = Tracer(prob, br, opts, stability=False).run(X0, s0, 1.0)
    if not br.completed:
        return None, br.stop_reason
    return br.X[-1].copy(), ""


def continue_parameter(system_of, p_start, p_end, wbar, X0, nmax, eta=1, nt=None,
                       stability=True, symmetry=True, param_name="p", quadrature="cell",
                       **options):
    """Trace HBM solutions at fixed w_bar while a model parameter p runs p_start -> p_end.

    ``system_of(p)`` returns the System at p; ``X0`` are harmonics of a solution (or a
    guess) at p_start in the (nmax, eta) layout or the sub-harmonic-free one. Same tracer
    and options as :func:`solve_and_continue` (``lam_scale`` defaults to
    0.01 max(|p_start|, |p_end|)); ``lam`` of the branch holds p.
    """
    opts = trace_options(dict(options), lam_scale=0.01 * max(abs(p_start), abs(p_end)))
    for name, v in (("p_start", p_start), ("p_end", p_end), ("wbar", wbar)):
        if not np.isfinite(v):
            raise ValueError(f"{name}: must be finite, got {v!r}")
    if p_start == p_end:
        raise ValueError("p_end: must differ from p_start")
    sys0 = system_of(p_start)
    basis = hbm.HarmonicBasis(nmax, eta, nt, quadrature)
    X0 = np.asarray(X0, float)
    if X0.shape[0] != basis.H and eta > 1 and X0.shape[0] == 2 * nmax + 1:
        X0 = hbm.to_full(X0, basis)                 # the sub-harmonic-free layout
    basis, requested, X0 = _choose_basis(basis, X0, sys0.n, symmetry)
    br = Branch(sys0, basis, requested=requested, param_name=param_name)
    prob = ParameterProblem(system_of, basis, wbar * sys0.omega_ref, p_start)
    return Tracer(prob, br, opts, _stability.choose(stability)).run(X0, p_start, p_end)


def _choose_basis(basis, X0, n, symmetry):
    X0 = hbm.pad(np.asarray(X0, float), basis.H, n)
    requested = basis
    if symmetry and basis.eta > 1 and hbm.is_T_periodic(X0, basis):
        # A guess without sub-harmonics stays without them (the residual of a T-periodic X
        # has none and Newton adds none): the branch is exactly the eta = 1 branch of the
        # same nmax (harmonics of w up to nmax w), computed so at 1/eta^3 of the cost. Its Hill exponents
        # (mod i w) hold every Floquet exponent of the T-periodic orbit, period-doubling
        # (multiplier -1 over T) included.
        return basis.reduced(), requested, hbm.to_reduced(X0, basis)
    return basis, requested, X0


# ------------------------------------------------------------------------------- tracer
class Tracer:
    """One HBM branch traced by the one loop (:func:`geardyn.engine.arclength.trace`): its
    start, its steps (the compiled corrector, the landing on the end of the range, the
    refusals), the corner rescue, the rewind's bookkeeping and its stops.

    State of a trace: the scales s and residual scales s_r (fixed at the start), the
    orientation sign of the branch, the Hill problems pending in worker threads, and the
    branch points in scaled form (for the checks that a step does not run back along the
    traced path). With ``hill_workers`` > 0 each point's Hill eigenproblem runs in a
    worker thread while the tracer goes on (LAPACK releases the GIL); the results are
    collected, in order, before the branch is returned, and are the same as computed
    inline (``hill_workers=0``). A ``progress`` callback sees ``stable[-1]`` and
    ``exponents[-1]`` as None while that point's Hill problem is pending.
    """

    def __init__(self, problem, branch: Branch, options: TraceOptions, stability=True):
        stability = _stability.choose(stability)
        self.prob, self.br, self.opt, self.stability = problem, branch, options, stability
        branch.verdict = stability
        self.m = problem.m
        self.s = scales(problem.sys0, problem.basis, options.lam_scale)
        self.s_r = None
        self.orientation = None
        self.pool = None
        self.pending = {}                      # point index -> future of its exponents
        self.orient_hist = []                  # the orientation sign at every point
        self._Z = np.empty((64, self.s.size))  # scaled points [X, p] / s, grown as traced
        self._nz = 0

    def run(self, X0, p_start, p_end, t_start=None) -> Branch:
        """Trace from (X0, p_start) towards p_end; the finished :class:`Branch`.
        ``t_start`` (scaled, length m + 1): the direction the first tangent is oriented
        along (default: increasing p towards p_end), e.g. away from a branch point."""
        workers = self.opt.hill_workers
        self.pool = (ThreadPoolExecutor(workers) if self.stability is not None and workers
                     else None)
        t0 = time.perf_counter()
        try:
            if not self._start(X0, p_start, p_end, t_start):
                pass
            elif (p_start - p_end) * self.direction >= 0:
                # started at the end of the range already (a doubling at the range's end)
                self.br.completed, self.br.stop_reason = True, f"reached {self.br.param_name}={p_end}"
            else:
                self.p_start, self.p_end = p_start, p_end
                out = arclength.trace(self, self.opt)
                self.br.completed, self.br.stop_reason = out.completed, out.stop_reason
                self.br.rewinds.extend(out.rewinds)
            self._collect_hill()
            flag_points(self.br)
        finally:
            if self.pool is not None:
                self.pool.shutdown(wait=True, cancel_futures=True)
        self.br.seconds = time.perf_counter() - t0
        return self.br

    # -- the first point
    def _start(self, X0, p_start, p_end, t_start=None):
        prob, br, opt, m, s = self.prob, self.br, self.opt, self.m, self.s
        self.direction = 1.0 if p_end > p_start else -1.0
        y = np.concatenate([X0.reshape(-1), [p_start]])
        _, Jf, _ = prob.eval(y)
        # residual scale: row norms of the scaled Jacobian at the start, fixed along the branch
        self.s_r = np.max(np.abs(Jf[:, :m] * s[None, :m]), axis=1) + 1e-300
        self.s_r_aug = np.concatenate([self.s_r, [1.0]])
        br.lam_scale, br.residual_scale = opt.lam_scale, self.s_r
        res = prob.solve_fixed(y[:m], p_start, self.s_r, NEWTON_TOL, 4 * opt.max_iter)
        if not res.converged:
            br.stop_reason = (f"no HBM solution at the start {br.param_name}={p_start}: "
                              f"{res.reason} (scaled residual {res.residual:.2e})")
            return False
        self.y = np.concatenate([res.y, [p_start]])
        t_prev = np.zeros(m + 1)
        t_prev[-1] = self.direction
        if t_start is not None:
            t_prev = np.asarray(t_start, float) / np.linalg.norm(t_start)
        self.tan, self.orientation = self._tangent(res.J, t_prev)
        self._record(self.y, self.tan, res.iterations, res.extra, res.J)
        return True

    def _tangent(self, Jf, t_prev):
        """Unit null vector t of the scaled Jacobian, oriented along t_prev, and the
        orientation sign det [J_z; t^T] (:func:`geardyn.engine.newton.tangent`)."""
        Js = (Jf / self.s_r[:, None]) * self.s[None, :]
        return tangent(np.ascontiguousarray(Js, dtype=float),
                       np.ascontiguousarray(t_prev, dtype=float))

    # -- the steps: the problem of :func:`geardyn.engine.arclength.trace`
    def __len__(self):
        return len(self.br)

    def last_lam(self):
        return self.br.lam[-1]

    @property
    def branch(self):
        return self.br

    def iterations(self, point):
        return point[2][0].iterations

    def drop(self, keep):
        """A rewind: forget the points from ``keep`` on and the Hill problems pending there."""
        br = self.br
        for name in ("lam", "w", "X", "tangent", "iterations", "exponents", "stable"):
            del getattr(br, name)[keep:]
        br.corners[:] = [c for c in br.corners if c < keep]
        for i in [i for i in self.pending if i >= keep]:
            self.pending.pop(i).cancel()
        del self.orient_hist[keep:]
        self._nz = min(self._nz, keep)
        self.y = np.concatenate([br.X[-1].reshape(-1), [br.lam[-1]]])
        self.tan = br.tangent[-1].copy()
        self.orientation = self.orient_hist[-1]

    def rescue(self):
        if len(self.br) < 2:
            return None
        ynew, tnew, out = self._corner(self.y, self.tan)
        return None if ynew is None else (ynew, tnew, out)

    def accept(self, point, ds, last, rescued):
        ynew, tnew, out = point
        if rescued:
            res, Jf, aux, self.orientation = out   # a corner starts the orientation afresh
        else:
            res, Jf, aux = out
        self.y, self.tan = ynew, tnew
        self._record(ynew, tnew, res.iterations, aux, Jf)
        if rescued:
            self.br.corners.append(len(self.br) - 1)

    def stop(self, ds):
        y, name, direction = self.y, self.br.param_name, self.direction
        if self._returns_onto_itself():
            return False, f"the branch closes onto itself (a loop) at {name}={y[-1]:.5f}"
        if (y[-1] - self.p_start) * direction < -1e-12 and self.tan[-1] * direction < 0:
            return False, f"branch turned back out of the range at {name}={y[-1]:.5f}"
        if (y[-1] - self.p_end) * direction >= 0:
            return True, f"reached {name}={self.p_end}"
        return None

    def stop_message(self, kind, last="", rewinds=(), ds_max=None):
        name, lam = self.br.param_name, self.y[-1]
        if kind == "max_points":
            return f"max_points={self.opt.max_points} reached at {name}={lam:.5f}"
        return (f"step size below ds_min={self.opt.ds_min} at {name}={lam:.5f} (last "
                f"corrector: {last}; corner rescue found nothing"
                + (f"; after {len(rewinds)} rewind(s), ds_max down to {ds_max:.3g}"
                   if rewinds else "") + ")")

    def step(self, ds, max_angle):
        """One predictor-corrector step along the last tangent; ((y_new, t_new, (result,
        Jf, aux)), "") or (None, why): the corrector failed, or the step is refused (a
        turn beyond ``max_angle`` or an orientation flip, accepted at the smallest step
        only; a sharp turn there only off the traced path)."""
        prob, opt, m, s, direction = self.prob, self.opt, self.m, self.s, self.direction
        y, zt, p_end = self.y, self.tan, self.p_end
        lam = y[-1]
        yp = y + ds * zt * s
        if (yp[-1] - p_end) * direction > 0 and zt[-1] * direction > 0:
            # land exactly on p_end
            res = prob.solve_fixed(y[:m] + (yp[:m] - y[:m]) * (p_end - lam) / (yp[-1] - lam),
                                   p_end, self.s_r, NEWTON_TOL, opt.max_iter)
            ynew = np.concatenate([res.y, [p_end]]) if res.converged else None
        else:
            res = prob.solve_arc(yp, zt, s, self.s_r_aug, opt.tol, opt.max_iter)
            ynew = res.y if res.converged else None
        if ynew is None:
            return None, res.reason
        Jf, aux = res.J, res.extra          # Newton's last evaluation is at ynew
        tnew, o = self._tangent(Jf, zt)
        if not np.all(np.isfinite(tnew)):
            return None, res.reason         # [J; t] singular: no tangent, retry shorter
        tnew, o = arclength.oriented_away(tnew, o, (ynew - y) / s)
        if arclength.turn(tnew, zt) > max_angle and (
                ds > 2 * opt.ds_min or self._on_traced(ynew / s, y / s)):
            # a sharp turn is accepted only at the smallest step and off the traced path
            return None, res.reason
        if arclength.orientation_flipped(o, self.orientation, ds, opt.ds_min):
            return None, res.reason
        self.orientation = o
        return (ynew, tnew, (res, Jf, aux)), ""

    def _corner(self, y, tan):
        """Rescue at a corner of the branch; (y, tangent, (result, Jf, aux, orientation))
        or (None, None, None).

        A contact that switches on within a fraction of a time sample turns the branch at
        a corner (a grazing fold) that no tangent predictor follows. At a fixed parameter a
        little behind (then ahead of) the last point, Newton is started from
        extrapolations of the last steps; a solution counts only if it is not on the
        branch already traced (its distance to the last segments exceeds half its
        distance to the last point).
        """
        prob, br, opt, m, s = self.prob, self.br, self.opt, self.m, self.s
        x, lam = y[:m], y[-1]
        z = y / s
        back = -np.sign(tan[-1]) or 1.0
        refs = [br.X[-j].reshape(-1) for j in (2, 3, 5, 9) if len(br) >= j]
        for sgn in (back, -back):
            for dl in (1e-6, 1e-5, 1e-4):
                for xr in refs:
                    for k in (1.0, 3.0):
                        lam_new = lam + sgn * dl
                        res = prob.solve_fixed(x + k * (x - xr), lam_new, self.s_r,
                                               NEWTON_TOL, opt.max_iter)
                        if not res.converged:
                            continue
                        ynew = np.concatenate([res.y, [lam_new]])
                        if self._on_traced(ynew / s, z):
                            continue
                        Jf, aux = res.J, res.extra
                        step = (ynew - y) / s
                        t, o = self._tangent(Jf, step / np.linalg.norm(step))
                        return ynew, t, (res, Jf, aux, o)
        return None, None, None

    # -- the points
    def _record(self, y, tan, iters, aux, Jf):
        br, prob, basis, m = self.br, self.prob, self.br.basis, self.m
        p = float(y[-1])
        w = prob.w(p)
        br.lam.append(p)
        br.w.append(w)
        br.X.append(y[:m].reshape(basis.H, prob.n).copy())
        br.tangent.append(tan.copy())
        br.iterations.append(int(iters))
        self.orient_hist.append(self.orientation)
        v = self.stability
        if v is not None and self.pool is not None:
            self.pending[len(br) - 1] = self.pool.submit(
                v.exponents, prob.system(p), basis, w, br.X[-1], Jf[:, :m], aux[1])
            br.exponents.append(None)
            br.stable.append(None)
        elif v is not None:
            ex = v.exponents(prob.system(p), basis, w, br.X[-1], Jf[:, :m], aux[1])
            br.exponents.append(ex)
            br.stable.append(v.is_stable(ex, w, basis.eta))
        else:
            br.exponents.append(None)
            br.stable.append(None)

    def _collect_hill(self):
        br = self.br
        for i, fut in self.pending.items():
            br.exponents[i] = ex = fut.result()
            br.stable[i] = self.stability.is_stable(ex, br.w[i], br.basis.eta)
        self.pending = {}

    def _scaled_points(self):
        """The branch points as scaled vectors [X, p] / s (n_points x m+1)."""
        br, n = self.br, len(self.br)
        if n > self._Z.shape[0]:
            grow = max(n, 2 * self._Z.shape[0]) - self._Z.shape[0]
            self._Z = np.concatenate([self._Z, np.empty((grow, self.s.size))])
        for i in range(self._nz, n):
            self._Z[i, :-1] = br.X[i].reshape(-1)
            self._Z[i, -1] = br.lam[i]
            self._Z[i] /= self.s
        self._nz = n
        return self._Z[:n]

    def _on_traced(self, zc, z):
        """zc (scaled) lies on the traced polyline: closer to it than half its step from z."""
        old = self._scaled_points()
        if len(old) < 2:
            return False
        r = 0.5 * np.linalg.norm(zc - z)
        idx = _near_segments(old, zc, r)
        return bool(idx.size) and bool(np.any(_distances(old, idx, zc)[0] < r))

    def _returns_onto_itself(self, skip=10):
        """The newest step runs along a part of the branch traced more than ``skip`` points
        ago: the new point lies within a tenth of the last step length of an old segment
        whose direction agrees with the current tangent (cosine > 0.99)."""
        br = self.br
        if len(br) <= skip + 2:
            return False
        Z = self._scaled_points()
        z, step = Z[-1], np.linalg.norm(Z[-1] - Z[-2])
        old = Z[:-skip]
        idx = _near_segments(old, z, 0.1 * step)
        if not idx.size:
            return False
        d, ab = _distances(old, idx, z)
        cos = (ab @ br.tangent[-1]) / np.maximum(np.linalg.norm(ab, axis=1), 1e-300)
        return bool(np.any((d < 0.1 * step) & (cos > 0.99)))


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


def flag_points(br):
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
        mu = _stability.Verdict.multipliers(br.exponents[j], w, br.basis.eta)
        lead = mu[np.argmax(np.abs(mu))]
        if abs(lead.imag) > 1e-6 * abs(lead):
            br.bifurcation[i] = "ns"
        elif lead.real < 0:
            br.bifurcation[i] = "pd"
        else:
            br.bifurcation[i] = "bp"
