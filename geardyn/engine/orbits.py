"""Shooting continuation of periodic orbits, their bifurcations and period-doubling cascades.

Problem. A periodic orbit of period p (in units of a map's base period, e.g. excitation
periods) is a fixed point of the Poincaré map P_p(y; lam), p = 1, 2, 4 ... a property of
the branch. The algorithm sees only the small interface :class:`PoincareMap`:
``evaluate(y, lam, p, jacobian)`` -> P_p, dP_p/dy, dP_p/dlam (:class:`MapValue`), a
``noise`` level and a per-component ``scale``. Implementations: :class:`ExplicitMap`
(a map given by one step, composed p times with the chain rule: :func:`henon`,
:func:`delayed_logistic`, for exact tests) and :class:`ShootingMap` (the stroboscopic map
of a forced :class:`~geardyn.engine.system.System` through the Runge-Kutta integrator of
:mod:`geardyn.engine.rk` and its variational equations, in w_bar or in a model parameter given
as ``system_of(p)``).

Continuation (:func:`continue_orbits`). In z = [y / s, lam / lam_scale] (s fixed at the
branch's start):

    predictor  z_p = z_i + ds t_i
    corrector  F(z) = (P_p(y; lam) - y) / s = 0,   t_i . (z - z_p) = 0

The one Newton (:func:`geardyn.engine.newton.solve`) with the bordered matrix
[[Phi - I, G], [t_i^T]] (scaled): chord iterations from
the previous point's accurate Jacobian with Broyden updates of the map rows, a fresh
Jacobian (``"newton"``: loose tangents) whenever an iteration contracts the residual by
less than 0.3; full Newton for cheap-Jacobian problems; converged at a scaled RMS
residual below ``res_tol`` (10 x the map's noise) - or, when even a fresh Jacobian
gives no decrease, below ``noise_floor`` x res_tol (the map's noise is higher next to a
grazing contact); anything else is a failed corrector, never a point.
Every accepted point gets an accurate evaluation: the Floquet multipliers (eigenvalues of
Phi = dP_p/dy), the unit tangent (null vector of [Phi - I, G], oriented along the previous
one), the orientation sign det [J; t^T] and the condition numbers of Phi - I and of the
bordered matrix. The loop is the one of every branch (:mod:`geardyn.engine.arclength`,
its adaptive rewind included: a trace stuck at ``ds_min``, as between the grazing folds
of an impacting branch, goes back a few points and retries with shorter steps and smaller
turns before it stops): ds x clip(sqrt(target_iter /
iterations), 1/2, 2); halved on a failed corrector, a turn of the tangent by more than
``max_angle`` (unless a corner: the secant within ``max_angle`` of both tangents, as at a
grazing contact), a flip of the orientation sign (a step across a tight fold; accepted at
2 ds_min only) or a change of the multipliers by more than ``max_multiplier_change`` (in f(mu) = mu /
max(1, |mu|) and in ln |mu| / ln 4 outside the unit circle; steps longer than
``multiplier_change_min_ds`` only: two crossings in one step would go unseen, and a jump
to a nearby branch shows there first) or a corrector that moved more than
``max_correction`` ds from the predictor. A branch ends exactly on the range boundary (a
fixed-lam Newton), on closing onto itself, on ``max_points`` or below ``ds_min`` - with
the reason in ``stop_reason``.

Bifurcations are located, not read off the point spacing. Test functions at every point:

    fold   t_lam (the tangent's lam component; Phi has a multiplier +1 there),
    PD     det(Phi + I) = prod (mu_i + 1),
    NS     prod_{i<j} (mu_i mu_j - 1)  (the bialternate product; zero for a complex pair on
           the unit circle - and for a real pair with mu_i mu_j = 1, a neutral saddle,
           recorded as "neutral_saddle", not as NS; a sign change with the number of
           complex multipliers outside the circle unchanged is one, and is not located).

A sign change between consecutive points is bracketed in sigma, the arclength from the
first point along its tangent (the second point is the corrector's solution at sigma =
t . (z_2 - z_1)), and refined by Illinois regula falsi with a bisection safeguard, the
corrector (constraint t . (z - z_1 - sigma t) = 0) and the accurate evaluation run at
every trial, until lam_scale x (bracket width) <= ``locate_tol``: that bounds the error in
lam, since |d lam / d sigma| <= lam_scale (at a fold, where lam(sigma) is quadratic, very
conservatively). The located orbit is inserted into the branch with its flag; its bound
is ``lam_error_bound``. A located point is ``smooth`` when its critical multiplier lies
within ``crossing_tol`` of -1 / +1 / the unit circle and changes by less than that across
the final bracket; otherwise the multiplier jumped across the critical value inside the
bracket - a non-smooth crossing such as a border collision, or on the driveline a
low-velocity contact grazing (the mesh law's kink is rounded over 0.1 nm only, so the
monodromy changes by O(1) within ~1e-8 of w_bar). Such points are reported (smooth=False,
the multiplier either side in ``across``), and a PD of that kind is not switched at. On the Hénon map the PDs land on the closed forms to < 1e-11 and
the fold to < 1e-12 (tests/engine/test_orbits.py).

Period-doubling branch switching (:func:`switch_period_doubling`). At a located PD
(y*, lam*) of the period-p branch, Phi_p v = -v: y* is a fixed point of P_2p = P_p o P_p
with a multiplier +1, and the period-2p orbits branch off as y* + h v + O(h^2), lam* +
O(h^2) (a pitchfork with tangent (v, 0)). Predictor z* + h (v, 0), corrector with that
tangent on P_2p. The first point counts only if it is not the period-p orbit (P_p return
distance > 0.05 h / sqrt(n) and > 100 res_tol), has not passed a bifurcation on the way
(pd and ns test signs unchanged from the branch point) and lies within a quarter of the
parent's spacing lam* - lam_origin of the PD (the next spacing of a cascade is ~1/4.67 of
it); h = ``switch_step`` x 4^-k otherwise. The PD point is the new branch's first row. A
period-2p branch whose P_p return distance falls (while decreasing) below ``rejoin_tol``
has reached period-p orbits again - the other end of a period-doubling bubble - and
stops there; a PD near which a switched branch already ended is not switched again.

Cascade. Every located PD is switched (breadth first) unless the new period would exceed
``max_period``, the PD lies within ``cascade_spacing`` (default 1e-6 in lam) of the PD its
own branch came from, or ``max_branches`` is reached. With children="first_pd" a switched
branch is followed only to its first PD (what the Feigenbaum ratios need). A cascade is
the chain PD_1, the first PD on its child, ...; delta_k = (lam_k - lam_{k-1}) /
(lam_{k+1} - lam_k) (:func:`feigenbaum_ratios`). The stated spacing: the cascade is
followed until the next doubling lies closer than ``cascade_spacing`` to the previous
one - at 1e-6 the located values (bounds <= 1e-8 on the driveline, 1e-12 on maps) still
give each ratio to better than 2 % (the measured ratios on the Henon and quadratic
maps: docs/results.md, "True orbits").

Single shooting, not multiple: on the driveline the stiff mesh modes are damped, so Phi
over a period is small (scaled norm 7-18) and multiple shooting is worse conditioned, with
m times the unknowns (measured: docs/results.md, "True orbits"; benchmarks/bench_orbits.py).
"""
from __future__ import annotations

import abc
import dataclasses
import math
import time

import numpy as np

from geardyn._checks import check_integer, check_number
from geardyn.engine import arclength, locate, rk
from geardyn.engine.newton import NewtonOptions, solve
from geardyn.engine.system import System

JACOBIAN_MODES = ("none", "newton", "accurate")
EVENT_KINDS = ("fold", "pd", "ns")


# =============================================================================== problems
@dataclasses.dataclass
class MapValue:
    """One evaluation of a Poincaré map P_p(y; lam) (see :class:`PoincareMap`).

    ``value``: P_p(y; lam); ``dy`` (n x n), ``dlam`` (n): its derivatives (None when not
    asked for); ``iterates`` (p x n, optional): P_1(y) ... P_p(y), the intermediate returns,
    used to measure how far a period-p orbit is from being of period p/2; ``extra``:
    problem-specific read-outs kept with each accepted point (e.g. output extrema);
    ``ok``/``message``: a failed evaluation (integration failure, non-finite state).
    """
    value: np.ndarray
    dy: np.ndarray | None = None
    dlam: np.ndarray | None = None
    iterates: np.ndarray | None = None
    extra: dict = dataclasses.field(default_factory=dict)
    ok: bool = True
    message: str = ""


class PoincareMap(abc.ABC):
    """The problem interface of the continuation: a parametrised map y -> P_p(y; lam).

    A periodic orbit of period p (in units of the map's base period, e.g. excitation
    periods) is a fixed point P_p(y; lam) = y. An implementation provides

    * ``dim``: the dimension n of y;
    * :meth:`evaluate` ``(y, lam, period, jacobian)`` -> :class:`MapValue` with
      ``jacobian`` one of ``"none"`` (the value only), ``"newton"`` (derivatives good
      enough for Newton directions) and ``"accurate"`` (derivatives accurate enough for
      Floquet multipliers, plus the read-outs ``extra``);
    * ``noise``: the scaled RMS level to which the value is a smooth function of (y, lam)
      (rounding for an explicit map; the integration error for a shooting map). The
      corrector's residual tolerance defaults to 10 x noise;
    * optionally :meth:`scale` (per-component scale of y; the continuation works in
      y / scale), :meth:`check` (raise ValueError for a lam outside the problem's domain)
      and ``cheap_jacobian`` (True: derivatives cost about as much as the value, so the
      corrector uses full Newton; False: chord/Broyden iterations with fresh Jacobians only
      when convergence is slow).
    """
    dim: int = 0
    noise: float = 1e-13
    cheap_jacobian: bool = False
    lam_name: str = "lam"

    def scale(self, lam) -> np.ndarray:
        return np.ones(self.dim)

    def check(self, lam) -> None:
        """Raise ValueError when lam lies outside the problem's domain."""

    @abc.abstractmethod
    def evaluate(self, y, lam, period: int, jacobian: str = "none") -> MapValue:
        """P_period(y; lam) and, unless ``jacobian == "none"``, dP/dy and dP/dlam."""


class ExplicitMap(PoincareMap):
    """A map given by one step ``step(y, lam) -> (f, df/dy, df/dlam)``; P_p is its p-fold
    composition with the derivatives by the chain rule (exact to rounding).
    """
    cheap_jacobian = True

    def __init__(self, step, dim, lam_name="lam", noise=1e-13, domain=None):
        self.step, self.dim, self.lam_name, self.noise = step, int(dim), lam_name, float(noise)
        self.domain = domain

    def check(self, lam):
        if self.domain is not None and not self.domain[0] <= lam <= self.domain[1]:
            raise ValueError(f"{self.lam_name}: {lam!r} outside {self.domain}")

    def evaluate(self, y, lam, period, jacobian="none"):
        Y = np.array(y, dtype=float)
        jac = jacobian != "none"
        A = np.eye(self.dim) if jac else None
        g = np.zeros(self.dim) if jac else None
        its = np.empty((period, self.dim))
        for k in range(period):
            f, Jy, Jl = self.step(Y, lam)
            if jac:
                A = Jy @ A
                g = Jy @ g + Jl
            Y = np.asarray(f, dtype=float)
            if not np.all(np.isfinite(Y)):
                return MapValue(Y, ok=False, message=f"non-finite state after {k + 1} steps")
            its[k] = Y
        return MapValue(Y, A, g, its)


def henon(b=0.3):
    """The Hénon map x' = 1 - a x^2 + y, y' = b x (Hénon 1976, Commun. Math. Phys. 50,
    69-77) with the continuation parameter lam = a (b = 0: the quadratic map x' = 1 - a x^2).
    """
    b = float(b)

    def step(Y, a):
        x, y = Y[0], Y[1]
        return (np.array([1.0 - a * x * x + y, b * x]),
                np.array([[-2.0 * a * x, 1.0], [b, 0.0]]),
                np.array([-x * x, 0.0]))
    return ExplicitMap(step, 2, lam_name="a")


def delayed_logistic():
    """The delayed logistic map x' = y, y' = a y (1 - x), lam = a: its fixed point
    (1 - 1/a, 1 - 1/a) has the multipliers of [[0, 1], [1 - a, 1]], a complex pair on the
    unit circle at a = 2 (a Neimark-Sacker point, mu = exp(+-i pi/3))."""
    def step(Y, a):
        x, y = Y[0], Y[1]
        return (np.array([y, a * y * (1.0 - x)]),
                np.array([[0.0, 1.0], [-a * y, a * (1.0 - x)]]),
                np.array([0.0, y * (1.0 - x)]))
    return ExplicitMap(step, 2, lam_name="a")


class ShootingMap(PoincareMap):
    """The stroboscopic map of a T-periodically forced :class:`~geardyn.engine.system.System`
    (T = 2 pi / w), P_p(y) = y(p T; y), by the Runge-Kutta integrator of :mod:`geardyn.engine.rk`.

    Two parametrisations:

    * frequency (``system`` given): lam = w_bar = w / system.omega_ref;
    * model parameter (``system_of`` given, with ``wbar``): lam = the parameter, the
      System rebuilt as ``system_of(lam)`` and w = wbar * system_of(lam).omega_ref.

    The value is one plain integration at ``tol`` (the map's single definition: the step
    sequence starts from the fixed step T/200, so P is a deterministic function of
    (y, lam), smooth to ~50 tol). dP/dy is the monodromy matrix from the variational
    equations integrated alongside (:mod:`geardyn.engine.rk`) at ``tangent_tol``, the tangent held
    to the state's tolerance for ``"accurate"`` (Floquet multipliers) and 100x looser for
    ``"newton"``; dP/dlam is a forward difference with step ``fd_step * max(|lam|, 1)``
    (one plain integration; its noise ~ 50 tol / step and its truncation error ~ step are
    far below what Newton and the tangent need; a fold is where Phi - I is singular, so
    its location does not depend on dP/dlam). ``outputs`` (System output names): their
    minimum, maximum (located on the dense interpolant) and mean (exact integral) over the
    p periods in ``extra[name] = (min, max, mean)``, and the intermediate returns
    P_1 ... P_p by dense output, with every value; the last plain integration is kept, so
    an accurate evaluation at the corrector's last iterate costs no second one.
    """

    def __init__(self, system: System | None = None, system_of=None, wbar=None, tol=1e-11,
                 tangent_tol=1e-8, fd_step=1e-5, outputs=("d4",), method="DP5",
                 lam_name=None, rate_frequencies=None):
        if (system is None) == (system_of is None):
            raise ValueError("system, system_of: give exactly one (frequency or parameter "
                             "continuation)")
        for name, v in (("tol", tol), ("tangent_tol", tangent_tol), ("fd_step", fd_step)):
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        self.tol, self.tangent_tol, self.fd_step, self.method = (float(tol), float(tangent_tol),
                                                                 float(fd_step), method)
        self.noise = 50.0 * self.tol
        self._last = None
        self.outputs = tuple(outputs)
        if rate_frequencies is not None:
            rate_frequencies = np.asarray(rate_frequencies, dtype=float)
            if rate_frequencies.ndim != 1 or not np.all(np.isfinite(rate_frequencies)) or \
                    np.any(rate_frequencies < 0):
                raise ValueError("rate_frequencies: must be n non-negative numbers (rad/s)")
        self.rate_frequencies = rate_frequencies
        self.system_of = system_of
        if system is not None:
            if not isinstance(system, System):
                raise TypeError("system: expected a geardyn.engine.system.System")
            self.wbar = None
            self.lam_name = lam_name or "wbar"
            self._fixed = self._make(system)
            self.dim = 2 * system.n
        else:
            if wbar is None or not np.isfinite(wbar) or wbar <= 0:
                raise ValueError(f"wbar: a parameter continuation needs a positive frequency, "
                                 f"got {wbar!r}")
            self.wbar = float(wbar)
            self.lam_name = lam_name or "p"
            self._fixed = None
            self._cache = {}
            self.dim = None

    # --------------------------------------------------------------- systems, frequency
    def _make(self, system):
        it = rk.Integrator(system, method=self.method, tol=self.tol)
        itt = rk.Integrator(system, method=self.method, tol=self.tangent_tol)
        rows = it.output_rows(self.outputs) if self.outputs else None
        return system, it, itt, rows

    def _at(self, lam):
        """(system, map integrator, tangent integrator, output rows, w) at lam."""
        if self._fixed is not None:
            system = self._fixed[0]
            return self._fixed + (float(lam) * system.omega_ref,)
        lam = float(lam)
        if lam not in self._cache:
            if len(self._cache) > 16:
                self._cache.clear()
            self._cache[lam] = self._make(self.system_of(lam))
        entry = self._cache[lam]
        return entry + (self.wbar * entry[0].omega_ref,)

    def system(self, lam) -> System:
        return self._at(lam)[0]

    def w(self, lam) -> float:
        """Excitation frequency (rad/s) at lam."""
        return self._at(lam)[4]

    def check(self, lam):
        lam = float(lam)
        if not np.isfinite(lam):
            raise ValueError(f"{self.lam_name}: must be finite, got {lam!r}")
        if self._fixed is not None:
            if lam <= 0:
                raise ValueError(f"{self.lam_name}: the frequency must be positive, got {lam!r}")
        else:
            sys_ = self._at(lam)[0]      # system_of raises ValueError for invalid values
            if self.dim is None:
                self.dim = 2 * sys_.n

    def scale(self, lam):
        """[x_scale, x_scale max(w, rate_frequencies)]: positions in their characteristic
        size, rates in that size times the coordinate's characteristic frequency (default
        the excitation frequency w, :func:`geardyn.engine.rk.state_scale`)."""
        system, _, _, _, w = self._at(lam)
        if self.dim is None:
            self.dim = 2 * system.n
        if self.rate_frequencies is None:
            return rk.state_scale(system, w)
        if self.rate_frequencies.shape != (system.n,):
            raise ValueError(f"rate_frequencies: need {system.n} values")
        return np.concatenate([system.x_scale,
                               system.x_scale * np.maximum(abs(w), self.rate_frequencies)])

    def _dlam_step(self, lam):
        return self.fd_step * max(abs(float(lam)), 1.0)

    # ----------------------------------------------------------------------- the map
    def _value(self, y, lam, period):
        """One plain integration over ``period`` periods with the output extrema and the
        intermediate returns; the last one is kept (the corrector's final residual and the
        accurate evaluation at the same point share it)."""
        key = (y.tobytes(), float(lam), int(period))
        if self._last is not None and self._last[0] == key:
            return self._last[1]
        system, it, _, orow, w = self._at(lam)
        T = 2 * np.pi / w
        t_eval = T * np.arange(1, period) if period > 1 else None
        r = it.run(w, 0.0, period * T, y, t_eval=t_eval, out_rows=orow)
        self._last = (key, (r, T))
        return r, T

    def evaluate(self, y, lam, period, jacobian="none"):
        y = np.ascontiguousarray(y, dtype=float)
        if self.dim is None:
            self.dim = y.size
        accurate = jacobian == "accurate"
        r, T = self._value(y, lam, period)
        if not r.success:
            return MapValue(r.y, ok=False, message=f"integration failed: {r.message}")
        mv = MapValue(r.y.copy())
        mv.iterates = np.vstack([r.y_eval, r.y[None, :]]) if period > 1 else r.y[None, :]
        dur = period * T
        for k, name in enumerate(self.outputs):
            mv.extra[name] = (float(r.out_min[k]), float(r.out_max[k]),
                              float(r.out_int[k] / dur))
        if jacobian == "none":
            return mv
        _, _, itt, _, w = self._at(lam)
        n2 = y.size
        rt = itt.run(w, 0.0, period * T, y, tangent=np.eye(n2),
                     tangent_factor=1.0 if accurate else 100.0)
        if not rt.success:
            return MapValue(r.y, ok=False, message=f"tangent integration failed: {rt.message}")
        mv.dy = rt.y[n2:].reshape(n2, n2)
        # dP/dlam: a forward difference (backward at the edge of the domain)
        h = self._dlam_step(lam)
        base = r.y.copy()
        for q in (lam + h, lam - h):
            try:
                self.check(q)
            except ValueError:
                continue
            rq, _ = self._value(y, q, period)
            if not rq.success:
                return MapValue(r.y, ok=False, message=f"integration failed at "
                                f"{self.lam_name}={q:.9g}: {rq.message}")
            mv.dlam = (rq.y - base) / (q - lam)
            return mv
        return MapValue(r.y, ok=False, message="no valid parameter for dP/dlam")

    def monodromy_segments(self, y, lam, period, n_segments):
        """Monodromy matrices of ``n_segments`` equal time segments of the orbit from y
        (accurate tangents), for the multiple-shooting conditioning: [Phi_1, ...]."""
        _, _, itt, _, w = self._at(lam)
        dur = period * 2 * np.pi / w
        n2 = np.asarray(y).size
        out = []
        yy = np.asarray(y, dtype=float)
        for k in range(n_segments):
            r = itt.run(w, k * dur / n_segments, (k + 1) * dur / n_segments, yy,
                        tangent=np.eye(n2), tangent_factor=1.0)
            if not r.success:
                raise RuntimeError(f"monodromy_segments: {r.message}")
            out.append(r.y[n2:].reshape(n2, n2))
            yy = r.y[:n2].copy()
        return out


# =============================================================================== options
@dataclasses.dataclass(frozen=True)
class OrbitOptions(arclength.StepOptions):
    """Settings of :func:`continue_orbits` (see the module docstring): the shared
    :class:`~geardyn.engine.arclength.StepOptions` with the defaults of shooting, and the
    fields below."""
    ds: float = 0.05              # first arclength step (scaled units)
    max_points: int = 2000        # per branch (located points included)
    max_iter: int = 12            # corrector iterations
    max_newton_step: float = 0.5  # scaled 2-norm limit of one Newton step
    max_correction: float = 0.5   # |z_new - z_predicted| <= max_correction * ds, else shorter
    max_multiplier_change: float = 0.25  # per step (see _multiplier_change), ...
    multiplier_change_min_ds: float = 1e-3  # not enforced on steps shorter than this
    res_tol: float | None = None  # scaled RMS residual (default 10 x problem noise)
    step_tol: float = 1e-13       # converged also when the step is below this ...
    noise_floor: float = 100.0    # ... or, the line search stalling with a fresh Jacobian,
    #                               the residual below noise_floor x res_tol
    locate: tuple = EVENT_KINDS   # ... and the residual below 100 res_tol
    locate_tol: float = 1e-9      # located to |lam error| <= locate_tol (bracket bound)
    locate_max_iter: int = 60
    ns_min_angle: float = 1e-3    # a pair on the unit circle with |arg mu| below: not NS
    crossing_tol: float = 1e-3    # a located point is a smooth crossing when its critical
    #                               multiplier is within this of -1 / +1 / the unit circle
    #                               and changes by less across the final bracket
    switch: bool = True           # switch to the period-2p branch at each located PD
    max_period: int = 64          # no switching beyond this period
    cascade_spacing: float = 1e-6  # a PD closer than this to its branch's origin: not switched
    children: str = "range"       # "range": trace a switched branch over the whole range;
    #                               "first_pd": stop it at its first located PD
    switch_step: float = 0.05     # first step along the critical eigenvector (scaled)
    rejoin_tol: float = 1e-3      # a period-2p branch whose P_p-return distance falls
    #                               below this (decreasing) has rejoined a period-p orbit
    max_branches: int = 64

    def __post_init__(self):
        super().__post_init__()
        for name in ("max_newton_step", "max_correction", "max_multiplier_change",
                     "multiplier_change_min_ds", "step_tol", "locate_tol", "cascade_spacing",
                     "switch_step", "rejoin_tol", "noise_floor", "crossing_tol",
                     "ns_min_angle"):
            check_number(name, getattr(self, name), positive=True)
        if self.res_tol is not None:
            check_number("res_tol", self.res_tol, positive=True)
        for name in ("locate_max_iter", "max_period", "max_branches"):
            check_integer(name, getattr(self, name), 1)
        loc = (self.locate,) if isinstance(self.locate, str) else tuple(self.locate)
        for k in loc:
            if k not in EVENT_KINDS:
                raise ValueError(f"locate: unknown bifurcation kind {k!r}; choose from "
                                 f"{EVENT_KINDS}")
        object.__setattr__(self, "locate", loc)
        if self.children not in ("range", "first_pd"):
            raise ValueError(f"children: must be 'range' or 'first_pd', got {self.children!r}")
        if not isinstance(self.switch, (bool, np.bool_)):
            raise ValueError(f"switch: must be True or False, got {self.switch!r}")


OPTION_NAMES = tuple(f.name for f in dataclasses.fields(OrbitOptions))


def orbit_options(**options) -> OrbitOptions:
    """Validated :class:`OrbitOptions`; an unknown name raises ValueError naming it."""
    return OrbitOptions.from_options(options, what="option")


# ============================================================================ results
@dataclasses.dataclass(eq=False)
class OrbitPoint:
    """One periodic orbit on a branch (scaled coordinates z = [y / s, lam / lam_scale])."""
    z: np.ndarray
    lam: float
    y: np.ndarray
    tangent: np.ndarray          # unit tangent in z, oriented along the branch
    orientation: float           # sign det [J; t^T]
    multipliers: np.ndarray      # Floquet multipliers of P_p, decreasing modulus
    vectors: np.ndarray          # their eigenvectors (columns, unscaled y)
    J: np.ndarray                # scaled [Phi - I | dP/dlam] at the point (n x n+1)
    tests: dict                  # test functions: fold (t_lam), pd (det(Phi + I)), ns
    iterations: int
    residual: float              # scaled RMS |P_p(y) - y| (accurate evaluation)
    extra: dict
    cond_newton: float           # 2-norm condition number of the scaled Phi - I
    cond_bordered: float         # ... of the scaled bordered matrix [Phi - I, G; t^T]
    sub_distance: float = np.nan  # scaled RMS |P_{p/2}(y) - y| (p even)
    flag: str = ""               # "fold", "pd", "ns" at a located point
    ds: float = np.nan           # arclength step that produced the point
    rejected: str = ""           # why longer steps were refused before it (last reason)
    located: bool = False
    event: dict | None = None

    @property
    def stable(self) -> bool:
        return bool(np.max(np.abs(self.multipliers)) < 1.0)

    @property
    def max_multiplier(self) -> float:
        return float(np.max(np.abs(self.multipliers)))


@dataclasses.dataclass(eq=False)
class OrbitBranch:
    """A branch of period-``period`` orbits in branch order."""
    period: int
    scale: np.ndarray
    lam_scale: float
    points: list = dataclasses.field(default_factory=list)
    events: list = dataclasses.field(default_factory=list)
    id: int = 0
    parent: int | None = None
    origin: dict | None = None       # the PD event this branch was switched from
    stop_reason: str = ""
    completed: bool = False
    seconds: float = 0.0
    lam_name: str = "lam"
    rejoin: dict | None = None       # where a period-2p branch rejoined period-p orbits
    rewinds: list = dataclasses.field(default_factory=list)  # (point, lam, level) of each

    def __len__(self):
        return len(self.points)

    @property
    def lam(self) -> np.ndarray:
        return np.array([q.lam for q in self.points])

    @property
    def stable(self) -> np.ndarray:
        return np.array([q.stable for q in self.points])

    def summary(self) -> dict:
        return dict(branch=self.id, period=self.period, parent=self.parent,
                    points=len(self), completed=self.completed, stop_reason=self.stop_reason,
                    seconds=round(self.seconds, 3),
                    lam_first=float(self.points[0].lam) if self.points else None,
                    lam_last=float(self.points[-1].lam) if self.points else None,
                    origin=None if self.origin is None else float(self.origin["lam"]))


@dataclasses.dataclass(eq=False)
class OrbitFamily:
    """The result of :func:`continue_orbits`: the branches (the start branch first, then
    the switched ones in the order traced), every located bifurcation, the cascades."""
    branches: list
    events: list
    cascades: list
    lam_range: tuple
    completed: bool
    seconds: float
    evaluations: dict
    lam_name: str = "lam"
    stop_reason: str = ""


def feigenbaum_ratios(values) -> list:
    """delta_k = (lam_k - lam_{k-1}) / (lam_{k+1} - lam_k) of successive doubling values."""
    v = [float(x) for x in values]
    return [(v[k] - v[k - 1]) / (v[k + 1] - v[k]) for k in range(1, len(v) - 1)]


# ============================================================================== helpers
def _rms(v):
    return float(np.sqrt(np.mean(np.square(v))))


def _sorted_eig(A):
    mu, V = np.linalg.eig(A)
    order = np.argsort(-np.abs(mu), kind="stable")
    return mu[order], V[:, order]


def _test_values(mu, tangent):
    """Test functions at a point: fold t_lam, pd det(Phi + I) = prod (mu_i + 1), ns the
    bialternate product prod_{i<j} (mu_i mu_j - 1) (zero at a complex pair on the unit
    circle, and at a real pair mu_i mu_j = 1, a neutral saddle, sorted out afterwards)."""
    pd = np.prod(mu + 1.0).real
    iu = np.triu_indices(mu.size, 1)
    ns = np.prod(np.outer(mu, mu)[iu] - 1.0).real if mu.size > 1 else 1.0
    return dict(fold=float(tangent[-1]), pd=float(pd), ns=float(ns))


def _multiplier_change(mu, nu):
    """How far two multiplier sets lie apart, over the best matching (an assignment on
    the distances): max over pairs of |f(mu) - f(nu)| and |ln max(1, |mu|) - ln max(1,
    |nu|)| / ln 4, with f(mu) = mu / max(1, |mu|) - inside the unit circle the plain
    distance, outside it the change of direction and (a factor 4^0.25 = 1.41 counting as
    0.25) of modulus."""
    from scipy.optimize import linear_sum_assignment
    f = mu / np.maximum(1.0, np.abs(mu))
    g = nu / np.maximum(1.0, np.abs(nu))
    lf = np.log(np.maximum(1.0, np.abs(mu)))
    lg = np.log(np.maximum(1.0, np.abs(nu)))
    D = np.maximum(np.abs(f[:, None] - g[None, :]),
                   np.abs(lf[:, None] - lg[None, :]) / np.log(4.0))
    r, c = linear_sum_assignment(D)
    return float(np.max(D[r, c])) if r.size else 0.0


def _critical_value(mu, kind):
    """The real critical quantity of a kind: the real multiplier nearest -1 (pd) or
    +1 (fold), the modulus of the complex multiplier nearest the unit circle (ns)."""
    if kind == "ns":
        cplx = np.abs(mu.imag) > 1e-9 * np.maximum(np.abs(mu), 1e-300)
        if not cplx.any():
            return np.nan
        m = np.abs(mu[cplx])
        return float(m[np.argmin(np.abs(m - 1.0))])
    real = mu[np.abs(mu.imag) <= 1e-9 * np.maximum(np.abs(mu), 1e-300)].real
    if not real.size:
        return np.nan
    target = -1.0 if kind == "pd" else 1.0
    return float(real[np.argmin(np.abs(real - target))])


def _complex_outside(mu):
    """The number of non-real multipliers outside the unit circle (changes by 2 at a
    Neimark-Sacker point)."""
    cplx = np.abs(mu.imag) > 1e-9 * np.maximum(np.abs(mu), 1e-300)
    return int(np.sum(cplx & (np.abs(mu) > 1.0)))


def _tangent(J, t_ref):
    """Unit null vector of J (n x n+1) oriented along t_ref, the orientation sign
    det [J; t^T] and cond [J; t^T]; NaNs when [J; t_ref^T] is singular."""
    A = np.vstack([J, t_ref[None, :]])
    rhs = np.zeros(A.shape[0])
    rhs[-1] = 1.0
    try:
        u = np.linalg.solve(A, rhs)
    except np.linalg.LinAlgError:
        return np.full(A.shape[0], np.nan), 0.0, np.inf
    if not np.all(np.isfinite(u)) or not np.any(u):
        return np.full(A.shape[0], np.nan), 0.0, np.inf
    t = u / np.linalg.norm(u)
    B = np.vstack([J, t[None, :]])
    sign, _ = np.linalg.slogdet(B)
    return t, float(sign), float(np.linalg.cond(B))


def _critical(mu, target):
    """Index of the multiplier closest to ``target`` (-1, +1) or, for "ns", of the member
    of the pair (i, j) minimising |mu_i mu_j - 1| with i < j (returns (i, j))."""
    if target == "ns":
        n = mu.size
        best, ij = np.inf, (0, 1)
        for i in range(n):
            for j in range(i + 1, n):
                d = abs(mu[i] * mu[j] - 1.0)
                if d < best:
                    best, ij = d, (i, j)
        return ij
    return int(np.argmin(np.abs(mu - target)))


# ============================================================================== tracer
class _Tracer:
    """Predictor-corrector continuation of the fixed points of P_p on one branch."""

    def __init__(self, problem, opt, period, s, ls, lo, hi, counters, lam_name):
        self.P, self.o, self.p = problem, opt, int(period)
        self.s, self.ls = np.asarray(s, dtype=float), float(ls)
        self.n = self.s.size
        self.lo, self.hi = lo, hi
        self.anchors = [lo, hi]
        self.res_tol = opt.res_tol if opt.res_tol is not None else 10.0 * problem.noise
        cheap = problem.cheap_jacobian
        self.newton_options = NewtonOptions(
            norm="rms", tol_done=self.res_tol, tol_r=100.0 * self.res_tol, tol_x=opt.step_tol,
            max_iter=opt.max_iter, max_step=opt.max_newton_step, max_step_norm="2", trials=4,
            decrease="norm", jacobian="every" if cheap else "broyden",
            refresh_ratio=math.inf if cheap else 0.3, noise_floor=opt.noise_floor)
        self.count = counters
        self.lam_name = lam_name
        self.eye = np.eye(self.n)

    # ------------------------------------------------------------------ coordinates
    def y_lam(self, z):
        lam = float(z[self.n] * self.ls)
        for a in self.anchors:        # the range ends and the start, exactly (no 1-ulp drift)
            if abs(lam - a) <= 1e-13 * max(abs(a), 1e-300):
                lam = a
        return z[:self.n] * self.s, lam

    def z_of(self, y, lam):
        return np.concatenate([np.asarray(y, float) / self.s, [lam / self.ls]])

    def evaluate(self, z, mode, period=None):
        """(F, J, MapValue): scaled residual (P(y) - y) / s, scaled [Phi - I | G] or None;
        (None, None, message) on failure."""
        y, lam = self.y_lam(z)
        try:
            self.P.check(lam)
        except ValueError as exc:
            return None, None, f"{self.lam_name}={lam:.9g} outside the domain ({exc})"
        mv = self.P.evaluate(y, lam, self.p if period is None else period, mode)
        self.count[mode] = self.count.get(mode, 0) + 1
        if not mv.ok or not np.all(np.isfinite(mv.value)):
            return None, None, mv.message or "non-finite map value"
        F = (mv.value - y) / self.s
        J = None
        if mode != "none":
            if mv.dy is None or mv.dlam is None or not (np.all(np.isfinite(mv.dy))
                                                       and np.all(np.isfinite(mv.dlam))):
                return None, None, "non-finite derivatives"
            Js = mv.dy / self.s[:, None] * self.s[None, :] - self.eye
            J = np.column_stack([Js, mv.dlam * self.ls / self.s])
        return F, J, mv

    # ---------------------------------------------------------------- the corrector
    def correct(self, zp, t=None, lam_fixed=None, J=None):
        """Newton from zp on P(y) - y = 0 with t . (z - zp) = 0 (``t`` given) or
        lam = ``lam_fixed``: the one Newton (:func:`geardyn.engine.newton.solve`), chord
        iterations with Broyden updates from ``J`` (a scaled Jacobian; full Newton for
        cheap-Jacobian problems). Returns (z, iterations, reason); z None on failure."""
        n = self.n
        z = zp.copy()
        if lam_fixed is not None:
            z[n] = lam_fixed / self.ls

        def evaluate(zz, jacobian):
            F, Jz, mv = self.evaluate(zz, "newton" if jacobian else "none")
            return (F, Jz, None) if F is not None else (None, None, str(mv))
        res = solve(evaluate, z, self.newton_options, chord=J,
                    border=None if lam_fixed is not None else (t, zp),
                    free=n if lam_fixed is not None else None)
        return (res.y if res.converged else None), res.iterations, res.reason

    def point(self, z, t_ref, iterations=0):
        """The accurate evaluation at a corrected z: an :class:`OrbitPoint` or (None,
        reason)."""
        F, J, mv = self.evaluate(z, "accurate")
        if F is None:
            return None, f"accurate evaluation failed: {mv}"
        res = _rms(F)
        if res > self.o.noise_floor * self.res_tol:
            return None, (f"the accurate evaluation does not return (residual {res:.2e} > "
                          f"noise_floor x res_tol)")
        t, orient, condb = _tangent(J, t_ref)
        if not np.all(np.isfinite(t)):
            return None, "singular bordered matrix (no tangent)"
        mu, V = _sorted_eig(mv.dy)
        y, lam = self.y_lam(z)
        sub = np.nan
        if self.p % 2 == 0 and mv.iterates is not None and len(mv.iterates) == self.p:
            sub = _rms((mv.iterates[self.p // 2 - 1] - y) / self.s)
        try:
            condn = float(np.linalg.cond(J[:, :self.n]))
        except np.linalg.LinAlgError:
            condn = np.inf
        return OrbitPoint(z.copy(), lam, y, t, orient, mu, V, J, _test_values(mu, t),
                          int(iterations), res, dict(mv.extra), condn, condb, sub), ""

    # -------------------------------------------------------------------- one step
    def step(self, pt, ds, max_angle):
        """Predictor-corrector step of length ds from pt: ((OrbitPoint, bound), "") with
        bound the range end it landed on (else None), or (None, reason)."""
        n, o = self.n, self.o
        z, t = pt.z, pt.tangent
        zp = z + ds * t
        lam_p = zp[n] * self.ls
        bound = None
        if lam_p > self.hi and t[n] > 0:
            bound = self.hi
        elif lam_p < self.lo and t[n] < 0:
            bound = self.lo
        if bound is not None:
            f = (bound - pt.lam) / (lam_p - pt.lam)
            znew, its, why = self.correct(z + f * ds * t, lam_fixed=bound, J=pt.J)
        else:
            znew, its, why = self.correct(zp, t=t, J=pt.J)
        if znew is None:
            return None, why
        zpred = z + f * ds * t if bound is not None else zp
        corr = float(np.linalg.norm(znew - zpred))
        if corr > o.max_correction * ds and ds > 2 * o.ds_min:
            # the corrector went far from the predictor: a jump to another part of the
            # branch (or to another branch) is likely; retry shorter
            return None, f"corrector moved {corr / ds:.2f} ds from the predictor"
        q, why = self.point(znew, t, its)
        if q is None:
            return None, why
        q.tangent, q.orientation = arclength.oriented_away(q.tangent, q.orientation, znew - z)
        q.tests["fold"] = float(q.tangent[-1])
        ang = arclength.turn(q.tangent, t)
        if ang > max_angle and ds > 2 * o.ds_min:
            # a corner (the tangent turns within a short arc, e.g. at a grazing contact) is
            # passed when the secant lies between the two tangents, each within max_angle
            sec = (znew - z) / max(np.linalg.norm(znew - z), 1e-300)
            a1, a2 = arclength.turn(sec, t), arclength.turn(sec, q.tangent)
            if max(a1, a2) > max_angle:
                return None, (f"tangent turned by {ang:.2f} rad (secant {a1:.2f} / "
                              f"{a2:.2f} rad)")
        if arclength.orientation_flipped(q.orientation, pt.orientation, ds, o.ds_min):
            return None, "orientation flipped (a fold jumped or a branch point)"
        dmu = _multiplier_change(pt.multipliers, q.multipliers)
        if dmu > o.max_multiplier_change and ds > o.multiplier_change_min_ds:
            return None, f"multipliers changed by {dmu:.2f}"
        return (q, bound), ""

    # ------------------------------------------------------------------ locating
    def locate(self, a, b, kind):
        """Zero of test function ``kind`` between consecutive points a, b:
        :func:`geardyn.engine.locate.root` (Illinois, safeguarded) on the arclength sigma
        from a along a's tangent, the corrector run at every trial. Returns (OrbitPoint or
        None, info)."""
        o = self.o
        ta = a.tangent
        sb = float(ta @ (b.z - a.z))
        cache = {}

        def trial(sig):
            if sig in cache:
                return cache[sig]
            if sig == 0.0:
                q = a
            elif sig == sb:
                q = b
            else:
                zz, its, why = self.correct(a.z + sig * ta, t=ta, J=a.J)
                q = None
                if zz is not None:
                    q, why = self.point(zz, ta, its)
                if q is not None and q.tangent @ ta < 0:
                    q.tangent, q.orientation = -q.tangent, -q.orientation
                    q.tests["fold"] = float(q.tangent[-1])
            cache[sig] = q
            return q

        def value(sig):
            q = trial(sig)
            return None if q is None else q.tests[kind]
        br = locate.root(value, 0.0, sb, a.tests[kind], b.tests[kind], o.locate_tol,
                         o.locate_max_iter, scale=self.ls)
        lo_s, hi_s, n_trials = br.lo, br.hi, br.evaluations
        reason = "corrector failed inside the bracket" if br.failed else ""
        bound = self.ls * abs(hi_s - lo_s)
        ends = [trial(lo_s), trial(hi_s)]
        if ends[0] is None or ends[1] is None:
            return None, dict(located=False, reason=reason or "no point", trials=n_trials,
                              bound=bound)
        best = ends[int(np.argmin([abs(e.tests[kind]) for e in ends]))]
        crit = [_critical_value(e.multipliers, kind) for e in ends]
        info = dict(located=bound <= o.locate_tol, bound=float(bound), trials=n_trials,
                    reason=reason or ("located" if bound <= o.locate_tol else
                                      f"bracket {bound:.2e} after {n_trials} trials"),
                    sigma=float(ta @ (best.z - a.z)), jump=float(abs(crit[1] - crit[0])),
                    across=(crit[0], crit[1]))
        return best, info

    def event_of(self, q, kind, info, branch):
        """The event record of a located point (None for a neutral saddle)."""
        mu = q.multipliers
        ev = dict(type=kind, lam=float(q.lam), period=self.p, branch=branch.id,
                  located=bool(info["located"]), lam_error_bound=info["bound"],
                  trials=info["trials"], note=info["reason"], y=q.y.copy(),
                  multipliers=[complex(m) for m in mu], extra=dict(q.extra))
        if kind == "pd":
            k = _critical(mu, -1.0)
            v = np.real(q.vectors[:, k])
            ev.update(multiplier=complex(mu[k]), vector=v / np.linalg.norm(v / self.s))
        elif kind == "fold":
            k = _critical(mu, 1.0)
            ev.update(multiplier=complex(mu[k]))
        else:
            i, j = _critical(mu, "ns")
            ang = abs(np.angle(mu[i]))
            conj = abs(mu[i] - np.conj(mu[j])) < 1e-6 * max(1.0, abs(mu[i]))
            if not (conj and self.o.ns_min_angle < ang < np.pi - self.o.ns_min_angle):
                return None
            ev.update(multiplier=complex(mu[i]), angle=float(ang),
                      modulus=float(abs(mu[i])))
        # a smooth crossing changes the critical multiplier by ~|d mu / d lam| x bound
        # across the final bracket; a jump (the monodromy changing within the bracket,
        # e.g. where a contact grazes) is reported, flagged, and not switched at
        target = {"pd": -1.0, "fold": 1.0, "ns": 1.0}[kind]
        defect = abs((abs(ev["multiplier"]) if kind == "ns" else ev["multiplier"]) - target)
        ev.update(smooth=bool(info["jump"] <= self.o.crossing_tol
                              and defect <= self.o.crossing_tol),
                  jump=info["jump"], defect=float(defect),
                  across=[float(v) for v in info["across"]])
        if not ev["smooth"]:
            ev["note"] += (f"; not a smooth crossing: the critical multiplier goes "
                           f"{info['across'][0]:.4g} -> {info['across'][1]:.4g} across the "
                           f"final bracket (|mu - {target:+g}| = {defect:.1e} at the point)")
        return ev


# ============================================================================ tracing
class _Branch:
    """One orbit branch as the problem of :func:`geardyn.engine.arclength.trace`: the
    steps of a :class:`_Tracer`, the bifurcations located on every accepted segment
    (inserted before its end point), and the stops of shooting - the range boundary
    reached (``end_bounds``: completed; the other one: turned back), the first period
    doubling (``first_pd_stop``), a rejoined period-p orbit (``watch_rejoin``), the
    branch closing onto itself."""

    def __init__(self, tr, branch, end_bounds, first_pd_stop, watch_rejoin):
        self.tr, self.branch, self.end_bounds = tr, branch, end_bounds
        self.first_pd_stop, self.watch_rejoin = first_pd_stop, watch_rejoin
        self.bound, self.found = None, []
        # len(branch.events) after each point, for a rewind (a switched branch's PD point
        # is appended before the trace)
        self.n_events = [len(branch.events)] * len(branch.points)
        self.floor = len(branch.points) + 1    # a rewind keeps those and the first point

    def __len__(self):
        return len(self.branch)

    def last_lam(self):
        return self.branch.points[-1].lam

    def iterations(self, point):
        return point[0].iterations

    def step(self, ds, max_angle):
        return self.tr.step(self.branch.points[-1], ds, max_angle)

    def rescue(self):
        return None

    def append(self, q):
        self.branch.points.append(q)
        self.n_events.append(len(self.branch.events))

    def drop(self, keep):
        """A rewind: forget the points from ``keep`` on, never the first point of the trace
        (nor, on a switched branch, the PD point and the first point off it: the segment
        between them is not searched), and never a located point without the end of its
        segment (its event would be located again)."""
        pts = self.branch.points
        keep = max(keep, self.floor)
        while keep > self.floor and pts[keep - 1].located:
            keep -= 1
        del self.branch.points[keep:]
        del self.branch.events[self.n_events[keep - 1]:]
        del self.n_events[keep:]

    def accept(self, point, ds, last, rescued):
        tr, branch = self.tr, self.branch
        q, self.bound = point
        pt = branch.points[-1]
        q.ds, q.rejected = ds, last
        # ---- bifurcations on the segment pt -> q
        found = []
        for kind in tr.o.locate:
            fa, fb = pt.tests[kind], q.tests[kind]
            if fa == 0.0 or fb == 0.0 or np.sign(fa) == np.sign(fb):
                continue
            if kind == "ns" and _complex_outside(pt.multipliers) == _complex_outside(
                    q.multipliers):
                # the bialternate product changed sign without a complex pair crossing
                # the unit circle: a real pair through mu_i mu_j = 1 (a neutral saddle)
                branch.events.append(dict(type="neutral_saddle", period=tr.p,
                                          lam=float(0.5 * (pt.lam + q.lam)),
                                          branch=branch.id, located=False,
                                          note="real pair with mu_i mu_j = 1 (not a "
                                               "bifurcation; not located)"))
                continue
            lp, info = tr.locate(pt, q, kind)
            if lp is None or not info["located"]:
                branch.events.append(dict(type=kind, lam=float(0.5 * (pt.lam + q.lam)),
                                          period=tr.p, branch=branch.id, located=False,
                                          note=f"not located: {info['reason']}",
                                          lam_error_bound=abs(q.lam - pt.lam)))
                continue
            ev = tr.event_of(lp, kind, info, branch)
            if ev is None:
                branch.events.append(dict(type="neutral_saddle", lam=float(lp.lam),
                                          period=tr.p, branch=branch.id,
                                          located=info["located"],
                                          note="real pair with mu_i mu_j = 1 (not a "
                                               "bifurcation)"))
                continue
            lp.flag, lp.located, lp.event = kind, True, ev
            found.append((info["sigma"], lp, ev))
        for _, lp, ev in sorted(found, key=lambda f: f[0]):
            branch.events.append(ev)
            self.append(lp)
        self.append(q)
        self.found = found

    def stop(self, ds):
        tr, branch, q = self.tr, self.branch, self.branch.points[-1]
        if self.bound is not None:
            if self.bound in self.end_bounds:
                return True, f"reached {tr.lam_name}={self.bound}"
            return False, f"branch turned back out of the range at {tr.lam_name}={self.bound}"
        if self.first_pd_stop and any(ev["type"] == "pd" for _, _, ev in self.found):
            return True, "stopped at its first period doubling (children='first_pd')"
        if self.watch_rejoin and len(branch) >= 3:
            d0, d1 = branch.points[-2].sub_distance, q.sub_distance
            if np.isfinite(d1) and d1 < tr.o.rejoin_tol and d1 < d0:
                branch.rejoin = dict(lam=float(q.lam), z=q.z.copy())
                return True, (f"rejoins the period-{tr.p // 2} orbits at "
                              f"{tr.lam_name}={q.lam:.7f} (P_{tr.p // 2} return "
                              f"distance {d1:.1e})")
        if len(branch) > 12 and np.linalg.norm(q.z - branch.points[0].z) < 0.5 * ds and \
                q.tangent @ branch.points[0].tangent > 0.9:
            return True, f"the branch closes onto itself at {tr.lam_name}={q.lam:.6f}"
        return None

    def stop_message(self, kind, last="", rewinds=(), ds_max=None):
        o, name, lam = self.tr.o, self.tr.lam_name, self.branch.points[-1].lam
        if kind == "max_points":
            return f"max_points={o.max_points} reached at {name}={lam:.6f}"
        return (f"step size below ds_min={o.ds_min} at {name}={lam:.7f} (last corrector: "
                f"{last}" + (f"; after {len(rewinds)} rewind(s), ds_max down to "
                             f"{ds_max:.3g}" if rewinds else "") + ")")


def _trace(tr: _Tracer, branch: OrbitBranch, first: OrbitPoint, end_bounds, opt,
           first_pd_stop=False, watch_rejoin=False):
    """Continue from ``first`` (already on the branch, tangent oriented) until the branch
    leaves [lo, hi] (at one of ``end_bounds``: completed), reaches its first period
    doubling (``first_pd_stop``), rejoins period-p orbits (``watch_rejoin``), closes onto
    itself, runs out of points or the step falls below ds_min (:class:`_Branch`)."""
    t0 = time.perf_counter()
    problem = _Branch(tr, branch, end_bounds, first_pd_stop, watch_rejoin)
    problem.append(first)
    out = arclength.trace(problem, opt)
    branch.completed, branch.stop_reason = out.completed, out.stop_reason
    branch.rewinds.extend(out.rewinds)
    branch.seconds += time.perf_counter() - t0
    return branch


def _start_point(tr: _Tracer, y0, lam0, direction):
    """Newton at fixed lam0 from y0, then the accurate point with its tangent oriented
    towards ``direction`` (+1: increasing lam)."""
    tr.anchors.append(float(lam0))
    z0 = tr.z_of(y0, lam0)
    z, its, why = tr.correct(z0, lam_fixed=lam0)
    if z is None:
        return None, f"no periodic orbit at the start {tr.lam_name}={lam0}: {why}"
    t_ref = np.zeros(tr.n + 1)
    t_ref[-1] = direction
    q, why = tr.point(z, t_ref, its)
    if q is None:
        return None, f"start {tr.lam_name}={lam0}: {why}"
    if q.tangent[-1] * direction < 0:
        q.tangent, q.orientation = -q.tangent, -q.orientation
        q.tests["fold"] = float(q.tangent[-1])
    return q, ""


def _reversed(br: OrbitBranch):
    """The points of a branch in reverse order, tangents flipped (one orientation)."""
    out = []
    for q in reversed(br.points):
        q = dataclasses.replace(q, tangent=-q.tangent, orientation=-q.orientation,
                                tests=dict(q.tests, fold=-q.tests["fold"]))
        out.append(q)
    return out


def continue_orbits(problem: PoincareMap, y0, lam0, lam_end, period=1, lam_range=None,
                    both_ways=None, **options) -> OrbitFamily:
    """Trace the period-``period`` branch through the orbit near ``y0`` at ``lam0``
    towards ``lam_end``, locating folds, period doublings and Neimark-Sacker points and
    (``switch=True``) following the period-doubling cascade (module docstring).

    ``lam_range`` (lo, hi): the range every branch is confined to (default: lam0 ..
    lam_end). ``both_ways`` (default: when lam0 lies strictly inside lam_range): also trace
    from lam0 away from lam_end; the two legs are joined into one branch. ``options``:
    fields of :class:`OrbitOptions` (unknown names raise ValueError).
    """
    t_start = time.perf_counter()
    opt = orbit_options(**options)
    if not isinstance(problem, PoincareMap):
        raise TypeError("problem: expected a PoincareMap")
    for name, v in (("lam0", lam0), ("lam_end", lam_end)):
        if not isinstance(v, (int, float, np.floating, np.integer)) or isinstance(v, bool) \
                or not np.isfinite(v):
            raise ValueError(f"{name}: must be a finite number, got {v!r}")
    lam0, lam_end = float(lam0), float(lam_end)
    if lam0 == lam_end:
        raise ValueError("lam_end: must differ from lam0")
    if not isinstance(period, (int, np.integer)) or isinstance(period, bool) or period < 1:
        raise ValueError(f"period: must be a positive integer, got {period!r}")
    if lam_range is None:
        lo, hi = sorted((lam0, lam_end))
    else:
        lo, hi = (float(v) for v in lam_range)
        if not (lo < hi and lo <= lam0 <= hi and lo <= lam_end <= hi):
            raise ValueError(f"lam_range: ({lo}, {hi}) must be increasing and contain lam0 "
                             f"and lam_end")
    for name, v in (("lam0", lam0), ("lam_end", lam_end)):
        try:
            problem.check(v)
        except ValueError as exc:
            raise ValueError(f"{name}: {exc}") from None
    if both_ways is None:
        both_ways = lo < lam0 < hi
    y0 = np.asarray(y0, dtype=float).ravel()
    s = np.asarray(problem.scale(lam0), dtype=float)
    if y0.shape != s.shape or not np.all(np.isfinite(y0)):
        raise ValueError(f"y0: must be {s.size} finite numbers, got shape {y0.shape}")
    counters = {}
    name = getattr(problem, "lam_name", "lam")
    tr = _Tracer(problem, opt, period, s, opt.lam_scale, lo, hi, counters, name)
    direction = 1.0 if lam_end > lam0 else -1.0
    main = OrbitBranch(period, s, opt.lam_scale, id=0, lam_name=name)
    first, why = _start_point(tr, y0, lam0, direction)
    if first is None:
        main.stop_reason = why
        return OrbitFamily([main], [], [], (lo, hi), False, time.perf_counter() - t_start,
                           counters, name, why)
    ends = {lam_end}
    _trace(tr, main, first, ends, opt, watch_rejoin=period % 2 == 0)
    if both_ways:
        back = OrbitBranch(period, s, opt.lam_scale, id=0, lam_name=name)
        q = dataclasses.replace(first, tangent=-first.tangent, orientation=-first.orientation,
                                tests=dict(first.tests, fold=-first.tests["fold"]))
        other = hi if lam_end == lo else lo
        _trace(tr, back, q, {other}, opt, watch_rejoin=period % 2 == 0)
        pts = _reversed(back)[:-1] + main.points
        main = OrbitBranch(period, s, opt.lam_scale, points=pts,
                           events=back.events + main.events, id=0, lam_name=name,
                           completed=main.completed and back.completed,
                           stop_reason=f"towards {lam_end}: {main.stop_reason}; towards "
                                       f"{other}: {back.stop_reason}",
                           seconds=main.seconds + back.seconds,
                           # the legs' point indices as indices of the joined branch
                           rewinds=[(len(back) - 1 - i, lam, lev) for i, lam, lev in back.rewinds]
                           + [(len(back) - 1 + i, lam, lev) for i, lam, lev in main.rewinds])
    branches = [main]
    if opt.switch:
        _cascade(problem, opt, branches, lo, hi, counters, name)
    events = [ev for br in branches for ev in br.events]
    cascades = _cascades(branches)
    completed = all(br.completed for br in branches)
    return OrbitFamily(branches, events, cascades, (lo, hi), completed,
                       time.perf_counter() - t_start, counters, name,
                       "; ".join(f"branch {br.id} (period {br.period}): {br.stop_reason}"
                                 for br in branches))


def switch_period_doubling(problem, opt, event, s, ls, lo, hi, counters, name, branch_id):
    """The period-2p branch born at a located period doubling ``event`` (of the period-p
    branch): started along the critical eigenvector v (Phi_p v = -v) - at the PD the
    period-2p orbits y* +- h v + O(h^2) branch off the doubled period-p orbit with tangent
    (v, 0) - then continued. Returns (OrbitBranch, reason); the branch is None when no
    period-2p orbit distinct from the period-p one was found."""
    p2 = 2 * event["period"]
    tr = _Tracer(problem, opt, p2, s, ls, lo, hi, counters, name)
    trp = _Tracer(problem, opt, event["period"], s, ls, lo, hi, counters, name)
    zs = tr.z_of(event["y"], event["lam"])
    v = event["vector"] / s
    v = v / np.linalg.norm(v)
    t0 = np.concatenate([v, [0.0]])
    first, why = tr.point(zs, t0)
    if first is None:
        return None, f"period-{p2} map at the PD point: {why}"
    first.tangent, first.orientation = t0, first.orientation
    br = OrbitBranch(p2, s, ls, id=branch_id, parent=event["branch"], origin=event,
                     lam_name=name)
    last = ""
    # the distance in lam to the next doubling is not known; in a cascade it is about the
    # last spacing / 4.67, so the first point may go at most a quarter of the last spacing
    # from the PD, and no test function may change sign on the way (a skipped bifurcation)
    parent_origin = event.get("parent_origin")
    max_jump = np.inf if parent_origin is None else 0.25 * abs(event["lam"] - parent_origin)
    h = opt.switch_step
    tries = [h * 0.25 ** k for k in range(7)] + [2 * h, 4 * h]
    for h in tries:
        z, its, why = tr.correct(zs + h * t0, t=t0)
        if z is None:
            last = why
            continue
        Fp, _, mv = trp.evaluate(z, "none")
        if Fp is None:
            last = f"period-{event['period']} return failed: {mv}"
            continue
        d = _rms(Fp)
        if d < max(0.05 * h / np.sqrt(tr.n), 100 * tr.res_tol):
            last = (f"the corrector returned to the period-{event['period']} orbit "
                    f"(step {h:g}, P_p distance {d:.1e})")
            continue
        q, why = tr.point(z, t0, its)
        if q is None:
            last = why
            continue
        jump = abs(q.lam - event["lam"])
        flipped = [k for k in ("pd", "ns") if k in opt.locate
                   and np.sign(q.tests[k]) != np.sign(first.tests[k])]
        if jump > max_jump or flipped:
            last = (f"first point {jump:.2e} from the PD" + (f", {flipped} changed sign"
                                                            if flipped else ""))
            continue
        if q.tangent @ (z - zs) < 0:
            q.tangent, q.orientation = -q.tangent, -q.orientation
            q.tests["fold"] = float(q.tangent[-1])
        first.orientation = q.orientation
        br.points.append(first)
        _trace(tr, br, q, {lo, hi}, opt, first_pd_stop=opt.children == "first_pd",
               watch_rejoin=True)
        # the segment PD point -> q is not searched for bifurcations (at the branch point
        # the period-2p map has the multiplier +1 and the bordered matrix is singular)
        return br, ""
    return None, f"no period-{p2} orbit found off the PD: {last}"


def _near(branch, z, tol):
    """Is z within tol (scaled 2-norm) of the polyline of ``branch``?"""
    Z = np.array([q.z for q in branch.points])
    if len(Z) == 0:
        return False
    if len(Z) == 1:
        return bool(np.linalg.norm(Z[0] - z) < tol)
    A, AB = Z[:-1], Z[1:] - Z[:-1]
    t = np.clip(np.einsum("ij,ij->i", z - A, AB) / np.maximum(np.einsum("ij,ij->i", AB, AB),
                                                               1e-300), 0, 1)
    return bool(np.min(np.linalg.norm(A + t[:, None] * AB - z, axis=1)) < tol)


def _cascade(problem, opt, branches, lo, hi, counters, name):
    """Switch at every located PD (breadth first) within the limits of the options."""
    k = 0
    while k < len(branches):
        br = branches[k]
        k += 1
        for ev in br.events:
            if ev["type"] != "pd" or not ev.get("located"):
                continue
            p2 = 2 * br.period
            ev["switched"] = False
            if not ev.get("smooth", True):
                ev["switch_note"] = "not switched: not a smooth crossing of -1"
                continue
            if p2 > opt.max_period:
                ev["switch_note"] = f"not switched: period {p2} > max_period={opt.max_period}"
                continue
            if br.origin is not None and abs(ev["lam"] - br.origin["lam"]) < opt.cascade_spacing:
                ev["switch_note"] = (f"not switched: {abs(ev['lam'] - br.origin['lam']):.2e} "
                                     f"from its branch's origin < cascade_spacing="
                                     f"{opt.cascade_spacing}")
                continue
            if len(branches) >= opt.max_branches:
                ev["switch_note"] = f"not switched: max_branches={opt.max_branches}"
                continue
            z = np.concatenate([ev["y"] / br.scale, [ev["lam"] / br.lam_scale]])
            joined = [b.id for b in branches if b.period == p2 and b.parent == br.id
                      and _near(b, z, 0.05)]
            if joined:
                ev["switch_note"] = (f"not switched: the period-{p2} branch {joined[0]} "
                                     f"already ends here")
                ev["joined"] = joined[0]
                continue
            ev["parent_origin"] = None if br.origin is None else br.origin["lam"]
            child, why = switch_period_doubling(problem, opt, ev, br.scale, br.lam_scale, lo,
                                                hi, counters, name, len(branches))
            if child is None:
                ev["switch_note"] = f"switch failed: {why}"
                continue
            ev["switched"] = True
            ev["child"] = child.id
            branches.append(child)


def _cascades(branches):
    """Chains of period doublings: from each PD of a branch that has no origin (or whose
    PD was switched), the first PD along the child branch, and so on."""
    by_id = {b.id: b for b in branches}
    chains = []
    for br in branches:
        if br.origin is not None:
            continue
        for ev in br.events:
            if ev["type"] != "pd" or not ev.get("located") or not ev.get("smooth", True):
                continue
            chain = [ev]
            cur = ev
            while cur.get("child") is not None:
                child = by_id[cur["child"]]
                nxt = [e for e in child.events if e["type"] == "pd" and e.get("located")
                       and e.get("smooth", True)]
                if not nxt:
                    break
                cur = nxt[0]
                chain.append(cur)
            vals = [c["lam"] for c in chain]
            chains.append(dict(periods=[c["period"] for c in chain], lam=vals,
                               branches=[c["branch"] for c in chain],
                               multipliers=[c["multiplier"] for c in chain],
                               ratios=feigenbaum_ratios(vals),
                               spacings=[vals[i + 1] - vals[i] for i in range(len(vals) - 1)]))
    return chains


# ================================================================== conditioning
def multiple_shooting_matrix(Phis, G=None, t=None):
    """The Newton matrix of multiple shooting with m segments: unknowns y_0 .. y_{m-1},
    equations phi_k(y_k) - y_{k+1 mod m} = 0, so block (k, k) = Phi_k and block
    (k, k+1 mod m) = -I (for m = 1: Phi - I). Optionally bordered by a parameter column G
    (m n) and a row t (m n + 1)."""
    m = len(Phis)
    n = Phis[0].shape[0]
    A = np.zeros((m * n, m * n))
    for k, Ph in enumerate(Phis):
        A[k * n:(k + 1) * n, k * n:(k + 1) * n] += Ph
        j = (k + 1) % m
        A[k * n:(k + 1) * n, j * n:(j + 1) * n] -= np.eye(n)
    if G is not None:
        A = np.column_stack([A, G])
        if t is not None:
            A = np.vstack([A, t[None, :]])
    return A
