"""Events located on the continuous branch, not read off the spacing of its points.

A traced :class:`~geardyn.engine.continuation.Branch` is a sequence of solutions with
their unit tangents. Between two neighbours z_{i-1}, z_i (scaled unknowns
z = [X / x_scale, lam / lam_scale], chord length L) the branch is approximated by the cubic
Hermite curve

    z(u) = h00(u) z_{i-1} + h10(u) L t_{i-1} + h01(u) z_i + h11(u) L t_i,    u in [0, 1],

and each trial point z(u) is corrected back onto the branch by the tracer's own corrector
in the hyperplane through z(u) orthogonal to the chord (pseudo-arclength with the chord as
direction: valid through folds, where lam is not monotone in u). A scalar quantity g of a
solution (the minimum of an output, the stability margin, ...) is then located where
g = level by :func:`root` on u, and an extremum of g by a bounded scalar minimisation:
the located value depends on the points only through the bracket, and is exact to the
corrector's tolerance (geardyn.engine.newton.NEWTON_TOL) and the root finder's ``xtol``.

Two one-dimensional searches serve every event geardyn locates, whatever it traced:
:func:`root` for a sign change of a continuous quantity (a test function of an orbit's
multipliers, the margin of an HBM point, an output against a threshold) and
:func:`bisect` for a yes/no property (stable, impacting, a different motion).

:class:`Locator` does this for one branch; ``g(point)`` receives a :class:`Point` (the
corrected solution y = [X, lam], its Newton result with the Jacobian [dR/dX | dR/dlam] and
the force derivative samples, so the Floquet exponents can be computed there).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import scipy.optimize

from . import stability as _stability
from .continuation import FrequencyProblem, scales
from .newton import NEWTON_TOL


@dataclasses.dataclass
class Point:
    """A solution on the branch between points i-1 and i at Hermite parameter u."""
    i: int
    u: float
    y: np.ndarray              # [X (flattened), lam]
    lam: float
    X: np.ndarray              # harmonics (H, n) in the branch's basis
    result: object             # the corrector's NewtonResult (J = [dR/dX | dR/dlam], extra)
    converged: bool

    @property
    def J(self):
        return self.result.J

    @property
    def fv(self):
        return self.result.extra[1]


class Locator:
    """Corrected points, roots and extrema of scalar functions on one branch.

    ``problem``: the branch's :class:`~geardyn.engine.continuation.FrequencyProblem` or
    ``ParameterProblem`` (default: a frequency problem of the branch's system and basis,
    for a branch in w_bar). The scales are the tracer's: ``branch.lam_scale`` and
    ``branch.residual_scale``.
    """

    def __init__(self, branch, problem=None, tol=NEWTON_TOL, max_iter=20):
        if problem is None:
            if branch.param_name != "wbar":
                raise ValueError(f"problem: a branch in {branch.param_name!r} needs its "
                                 "ParameterProblem (the System at every value)")
            problem = FrequencyProblem(branch.system, branch.basis)
        if branch.residual_scale is None:
            raise ValueError("branch: no residual scale (traced before geardyn recorded it)")
        self.br, self.prob, self.tol, self.max_iter = branch, problem, tol, max_iter
        self.s = scales(branch.system, branch.basis, branch.lam_scale)
        self.s_r = np.concatenate([branch.residual_scale, [1.0]])
        self._cache = {}

    def _z(self, i):
        br = self.br
        return np.concatenate([br.X[i].reshape(-1), [br.lam[i]]]) / self.s

    def point(self, i, u) -> Point:
        """The solution between points i-1 and i at Hermite parameter u (module docstring);
        u = 0 and 1 give the points themselves (corrected again: the same to tol)."""
        key = (int(i), float(u))
        if key in self._cache:
            return self._cache[key]
        br = self.br
        if not 1 <= i < len(br):
            raise ValueError(f"i: a segment end 1 ... {len(br) - 1}, got {i!r}")
        z0, z1 = self._z(i - 1), self._z(i)
        chord = z1 - z0
        L = float(np.linalg.norm(chord))
        t0, t1 = br.tangent[i - 1], br.tangent[i]
        h00, h10 = 2 * u ** 3 - 3 * u ** 2 + 1, u ** 3 - 2 * u ** 2 + u
        h01, h11 = -2 * u ** 3 + 3 * u ** 2, u ** 3 - u ** 2
        zp = h00 * z0 + h10 * L * t0 + h01 * z1 + h11 * L * t1
        res = self.prob.solve_arc(zp * self.s, chord / L, self.s, self.s_r, self.tol,
                                  self.max_iter)
        y = res.y
        m = self.prob.m
        pt = Point(int(i), float(u), y, float(y[-1]), y[:m].reshape(br.basis.H, -1), res,
                   bool(res.converged))
        self._cache[key] = pt
        return pt

    def root(self, i, g, level=0.0, xtol=1e-10):
        """The point between i-1 and i where g(point) = level (g - level changing sign
        over the segment; :func:`root` on u to ``xtol``); None when it does not, or a
        corrector fails."""
        def f(u):
            pt = self.point(i, u)
            return g(pt) - level if pt.converged else None
        fa, fb = f(0.0), f(1.0)
        if fa is None or fb is None:
            return None
        if fa == 0.0:
            return self.point(i, 0.0)
        if fb == 0.0:
            return self.point(i, 1.0)
        if fa * fb > 0:
            return None
        br = root(f, 0.0, 1.0, fa, fb, xtol)
        return self.point(i, br.best()) if br.converged and not br.failed else None

    def boundary(self, i, predicate, utol=1e-9):
        """Where a yes/no property of the solution (stable, impacting, ...) changes between
        points i-1 and i: bisection in u on corrected points (robust where a margin
        function is not smooth, e.g. when the selected Floquet exponent switches).
        Returns (point, exact) - ``exact`` False when the property does not differ at the
        corrected ends (a change within the corrector's tolerance) or a corrector failed;
        the point is then the segment's middle."""
        lo, hi = self.point(i, 0.0), self.point(i, 1.0)
        if not (lo.converged and hi.converged):
            return self.point(i, 0.5), False
        a = bool(predicate(lo))
        if a == bool(predicate(hi)):
            return self.point(i, 0.5), False
        def switched(u):
            pt = self.point(i, u)
            return bool(predicate(pt)) != a if pt.converged else None
        u0, u1, _, answered = bisect(switched, 0.0, 1.0, utol)
        return self.point(i, 0.5 * (u0 + u1)), answered

    def extremum(self, i, g, sign=1.0, xatol=1e-9, segments=None):
        """The point of largest sign * g(point) over the segments i-1 -> i and i -> i+1
        around point i (or the given ``segments``, each named by its end), by a bounded
        minimisation on each."""
        segs = [j for j in ((i, i + 1) if segments is None else segments)
                if 1 <= j < len(self.br)]
        if not segs:
            raise ValueError(f"i: no segment around point {i}")
        best = (-np.inf, segs[0], 1.0)
        for j in segs:
            def f(u, j=j):
                pt = self.point(j, u)
                return -sign * g(pt) if pt.converged else 1e300
            r = scipy.optimize.minimize_scalar(f, bounds=(0.0, 1.0), method="bounded",
                                               options=dict(xatol=xatol))
            if r.success and -r.fun > best[0]:
                best = (-r.fun, j, float(r.x))
        return self.point(best[1], best[2])


@dataclasses.dataclass
class Bracket:
    """The end of :func:`root`: the final bracket [lo, hi] with the values of f there
    (lo's sign is the start's ``f_lo``), the evaluations made, ``converged`` when the
    bracket met the tolerance (or an exact zero was hit), and ``failed`` when ``f`` had
    no value inside (the bracket is then the last one with values at both ends)."""
    lo: float
    hi: float
    f_lo: float
    f_hi: float
    evaluations: int
    failed: bool = False
    converged: bool = False

    def best(self) -> float:
        """The end where |f| is smaller (lo on a tie)."""
        return self.hi if abs(self.f_hi) < abs(self.f_lo) else self.lo


def root(f, lo, hi, f_lo, f_hi, xtol, max_iter=100, scale=1.0) -> Bracket:
    """A zero of ``f`` between ``lo`` and ``hi`` (``f_lo``, ``f_hi`` of opposite signs):
    the Illinois method (regula falsi, the value at the end kept twice in a row halved),
    safeguarded by bisection where the secant leaves the bracket, is not finite, or
    the bracket did not halve in two steps; trials are kept 1e-3 of the width off the
    ends (a noisy f, e.g. an integration, repeats itself there). Stops when
    ``scale`` |hi - lo| <= ``xtol``, after ``max_iter`` evaluations, or on an exact zero
    (lo = hi). ``f(x)`` returns a float, or None when it has no value at x (a failed
    corrector): the middle is tried instead, and a second None ends the search
    (``failed``). Superlinear where f is smooth and never worse than bisection, with one
    evaluation per step: it serves the expensive events (an orbit's test functions, one
    shooting corrector per trial) and the cheap ones (an HBM point, a threshold on a
    curve) alike.
    """
    side, n, widths = 0, 0, [abs(hi - lo)]
    failed = False
    v_lo, v_hi = f_lo, f_hi          # f at the ends (f_lo, f_hi: halved by Illinois)
    while scale * abs(hi - lo) > xtol and n < max_iter:
        c = hi - f_hi * (hi - lo) / (f_hi - f_lo) if f_hi != f_lo else 0.5 * (lo + hi)
        w = hi - lo
        if (not np.isfinite(c) or not min(lo, hi) < c < max(lo, hi)
                or (len(widths) >= 3 and abs(w) > 0.5 * widths[-3])):
            c = 0.5 * (lo + hi)
        eps = 1e-3 * abs(w)
        c = min(max(c, min(lo, hi) + eps), max(lo, hi) - eps)
        fc = f(c)
        n += 1
        if fc is None:
            c = 0.5 * (lo + hi)
            fc = f(c)
            n += 1
            if fc is None:
                failed = True
                break
        if fc == 0.0:
            lo = hi = c
            f_lo = f_hi = v_lo = v_hi = 0.0
            break
        if np.sign(fc) == np.sign(f_hi):
            hi, f_hi, v_hi = c, fc, fc
            if side == -1:
                f_lo *= 0.5
            side = -1
        else:
            lo, f_lo, v_lo = c, fc, fc
            if side == +1:
                f_hi *= 0.5
            side = +1
        widths.append(abs(hi - lo))
    return Bracket(lo, hi, v_lo, v_hi, n, failed, lo == hi or scale * abs(hi - lo) <= xtol)


def bisect(switched, before, after, xtol):
    """Where a yes/no property switches between ``before`` (where it has not) and
    ``after`` (where it has): the bracket is halved, ``switched(middle)`` moving the end of
    its answer there, until |after - before| <= ``xtol``. ``switched`` returns True,
    False, or None when it has no answer (a failed corrector or run), which ends the
    bisection. Returns (before, after, evaluations, answered): the final bracket, its
    ends in the roles given, and False when it ended on a None. The one bisection of
    geardyn: boundaries on a branch (:meth:`Locator.boundary`), the switches of an NS
    sweep and the thresholds of the true motion (:mod:`geardyn.driveline.response`,
    :mod:`geardyn.driveline.diagrams`).
    """
    n = 0
    while abs(after - before) > xtol:
        mid = 0.5 * (before + after)
        answer = switched(mid)
        n += 1
        if answer is None:
            return before, after, n, False
        if answer:
            after = mid
        else:
            before = mid
    return before, after, n, True


def stability_margin(locator: Locator, pt: Point, stability=None) -> float:
    """The stability margin max Re(lambda) / W - TOL_RE at a located point by the verdict
    ``stability`` (:func:`geardyn.engine.stability.choose`; default: the one the branch was
    traced with, else the default verdict): negative when stable, NaN when it fails."""
    br, prob = locator.br, locator.prob
    v = _stability.choose(stability if stability is not None else (br.verdict or True))
    m = prob.m
    w = prob.w(pt.lam)
    ex = v.exponents(prob.system(pt.lam), br.basis, w, pt.X, pt.J[:, :m], pt.fv)
    return v.margin(ex, w, br.basis.eta)
