"""Floquet multipliers and periodic orbits from the time integration (shooting).

For the T-periodic system y' = f(t, y) of :mod:`geardyn.engine.rk` (T = 2 pi / w) the Poincaré
(stroboscopic) map over m excitation periods is P_m(y0) = y(m T; y0). Its Jacobian, the
monodromy matrix

    Phi(m T) = d y(m T) / d y0,   Phi' = J(t, y(t)) Phi,  Phi(0) = I,

is obtained by integrating the variational equations alongside the state (route chosen
here: the element laws give analytic df/du, df/dv, so J is exact; the tangent is advanced
by the same Runge-Kutta steps, with its own error control, see :mod:`geardyn.engine.rk`). The
Floquet multipliers are the eigenvalues of Phi(m T): the orbit is asymptotically stable
when all lie inside the unit circle; a multiplier leaving through -1 is a period
doubling, through +1 a fold (jump).

Gear contact is a kink of the mesh law (smoothed over 1/sigma_g): the force is continuous,
so no saltation matrix is needed, but the tangent must be resolved across each contact
change; the tangent error control does that. Accuracy: with ``tangent_factor`` = 1 (the
tangent held to the state's tolerance) the multipliers agree with central differences of
the flow map; with 100 (used inside Newton iterations, where only convergence matters)
the multipliers of impacting orbits are off by a few per cent.

:func:`periodic_orbit` solves P_m(y0) - y0 = 0 by Newton's method in the scaled
variables of :func:`geardyn.engine.rk.state_scale`, with the monodromy matrix as Jacobian
(shooting). The result is a periodic NS orbit exact to the integration tolerance, stable
or not; failure is flagged (``converged=False`` with the reason), never returned as a
solution.

:func:`return_residual` is the one-period shooting check of an HBM point: how far the
time integration from the HBM state comes back to it.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._checks import check_integer, check_number
from . import rk
from .newton import NewtonOptions, solve
from .system import System

TANGENT_FACTOR = 1.0          # accurate multipliers: tangent held to the state's tolerance
NEWTON_TANGENT_FACTOR = 100.0  # Newton iterations only need a usable Jacobian


@dataclasses.dataclass
class Monodromy:
    """Monodromy of the orbit from y0 over ``duration``."""
    matrix: np.ndarray      # Phi (2n x 2n)
    y0: np.ndarray
    y_end: np.ndarray       # P(y0)
    duration: float
    success: bool
    message: str

    @property
    def multipliers(self) -> np.ndarray:
        """Floquet multipliers, sorted by decreasing modulus."""
        return _sorted_eig(self.matrix)


@dataclasses.dataclass
class PeriodicOrbit:
    """A periodic orbit of the Poincaré map over ``n_periods`` excitation periods."""
    y0: np.ndarray                 # state at the stroboscopic instant t = 0 (mod T)
    w: float
    n_periods: int
    converged: bool
    iterations: int
    residual: float                # scaled |P_m(y0) - y0| (RMS)
    multipliers: np.ndarray        # of P_m at y0 (decreasing modulus)
    message: str
    accurate: bool = False         # multipliers from an accurate monodromy at y0

    @property
    def stable(self) -> bool:
        return bool(self.converged and np.max(np.abs(self.multipliers)) < 1.0)

    @property
    def max_multiplier(self) -> float:
        return float(np.max(np.abs(self.multipliers)))


def _sorted_eig(A):
    mu = np.linalg.eigvals(A)
    return mu[np.argsort(-np.abs(mu), kind="stable")]


def _integrator(system, integrator, tol, method):
    if integrator is not None:
        return integrator
    if not isinstance(system, System):
        raise TypeError("system: expected a geardyn.engine.system.System")
    return rk.Integrator(system, method=method, tol=tol, tangent_factor=TANGENT_FACTOR)


def monodromy(system: System, w, y0, period=None, n_periods=1, tol=1e-8, method="DP5",
              h=None, integrator=None, tangent_factor=TANGENT_FACTOR) -> Monodromy:
    """Monodromy matrix of the flow from (t = 0, y0) over ``period`` seconds (default
    ``n_periods`` excitation periods 2 pi n / w), by the variational equations.

    ``w``: excitation frequency (rad/s); ``tol``: integration tolerance (or that of
    ``integrator``); ``tangent_factor``: tangent error relative to the state's.
    """
    it = _integrator(system, integrator, tol, method)
    w = check_number("w", w, positive=True)
    if period is None:
        period = 2 * np.pi / w * check_integer("n_periods", n_periods, 1)
    period = float(period)
    if not (np.isfinite(period) and period > 0):
        raise ValueError(f"period: must be positive, got {period!r}")
    y0 = np.asarray(y0, dtype=float).ravel()
    n2 = 2 * it.n
    r = it.run(w, 0.0, period, y0, h=h, tangent=np.eye(n2), tangent_factor=tangent_factor)
    return Monodromy(r.y[n2:].reshape(n2, n2), y0.copy(), r.y[:n2].copy(), period,
                     r.success, r.message)


class _PoincareMap:
    """P_m of one integrator at one frequency, in the scaled variables of the module."""

    def __init__(self, it, w, m, h):
        self.it, self.w, self.m, self.h = it, w, m, h
        self.n2 = 2 * it.n
        self.s = rk.state_scale(it.system, w)
        self.duration = 2 * np.pi / w * m
        self.eye = np.eye(self.n2)

    def norm(self, z):
        """Scaled RMS of a state difference."""
        return float(np.sqrt(np.mean((z / self.s) ** 2)))

    def linearise(self, y):
        """(P_m(y) - y, scaled Phi - I) from the variational equations with the loose
        Newton tangent tolerance; (None, None) when the integration fails."""
        r = self.it.run(self.w, 0.0, self.duration, y, h=self.h, tangent=self.eye,
                        tangent_factor=NEWTON_TANGENT_FACTOR)
        if not r.success:
            return None, None
        n2, s = self.n2, self.s
        Phi = r.y[n2:].reshape(n2, n2)
        return r.y[:n2] - y, (Phi - self.eye) * (1.0 / s)[:, None] * s[None, :]

    def residual(self, y):
        """P_m(y) - y by a plain integration, None when it fails."""
        r = self.it.run(self.w, 0.0, self.duration, y, h=self.h)
        return (r.y - y) if r.success else None

    def iterate(self, y, times):
        """The map itself applied ``times`` times (stops at a failed integration)."""
        for _ in range(times):
            r = self.it.run(self.w, 0.0, self.duration, y, h=self.h)
            if not r.success:
                break
            y = r.y
        return y


def periodic_orbit(system: System, w, y0, n_periods=1, tol=1e-8, newton_tol=1e-9,
                   res_tol=None, max_iter=20, method="DP5", h=None, integrator=None,
                   max_step=1.0, accurate_multipliers=True, broyden=False, relax=5,
                   max_relax=2, raise_on_failure=False) -> PeriodicOrbit:
    """Shooting Newton on the Poincaré map P_m (m = ``n_periods``) from the guess ``y0``.

    Iterates y <- y - (Phi - I)^-1 (P_m(y) - y) in scaled variables until the scaled RMS
    residual |P_m(y) - y| is below ``res_tol`` (default 10 x the integration tolerance:
    the computed map is only smooth to about that level, because the adaptive step
    sequence depends on y) or the Newton step is below ``newton_tol``. Steps longer than
    ``max_step`` (scaled RMS) are shortened, and a step that does not decrease the
    residual is halved (up to 6 times); when even that fails (the guess is too far for
    Newton), the map itself is iterated ``relax`` times - it contracts towards a stable
    orbit - and Newton restarts, at most ``max_relax`` times (0: never). ``tol`` is the
    integration tolerance (see :mod:`geardyn.engine.rk`); with ``integrator`` given, its
    tolerance is used.

    Jacobians come from the variational equations with a loose tangent tolerance
    (``NEWTON_TANGENT_FACTOR``); with ``broyden=True`` only the first one (and one after a
    failed line search), later iterations using Broyden's rank-one update (each
    iteration then costs one plain integration instead of a tangent one). The iteration
    is the one Newton, :func:`geardyn.engine.newton.solve`, with ``jacobian="after"``
    (``"broyden"``), RMS norms, 7 step lengths and the map iteration as its remedy.

    Multipliers: with ``accurate_multipliers`` an accurate monodromy
    (``TANGENT_FACTOR``) at the converged y0; otherwise, when the first Jacobian (at the
    guess) is clearly off the unit circle (max |mu| outside (0.8, 1.25)), a loose one (a few
    per cent for impacting orbits), recomputed accurately when within 10 % of the unit
    circle (``accurate`` tells which). ``raise_on_failure``: raise RuntimeError instead of
    returning converged=False.
    """
    it = _integrator(system, integrator, tol, method)
    m = check_integer("n_periods", n_periods, 1)
    w = check_number("w", w, positive=True)
    n2 = 2 * it.n
    y = np.asarray(y0, dtype=float).ravel().copy()
    if y.shape != (n2,) or not np.all(np.isfinite(y)):
        raise ValueError(f"y0: must be {n2} finite numbers")
    res_tol = 10 * it.tol if res_tol is None else check_number("res_tol", res_tol, True)
    for name, v in (("newton_tol", newton_tol), ("max_step", max_step)):
        check_number(name, v, positive=True)
    check_integer("max_iter", max_iter, 1)
    check_integer("relax", relax, 1)
    check_integer("max_relax", max_relax, 0)
    pm = _PoincareMap(it, w, m, h)
    s, eye = pm.s, pm.eye

    opt = NewtonOptions(norm="rms", tol_done=res_tol, tol_r=math.inf, tol_x=newton_tol,
                        max_iter=max_iter, max_step=max_step, max_step_norm="rms", trials=7,
                        decrease="norm", jacobian="broyden" if broyden else "after",
                        remedies=max_relax)

    def evaluate(yy, jacobian):
        g, J = pm.linearise(yy) if jacobian else (pm.residual(yy), None)
        return (None, None, "integration failed") if g is None else (g, J, None)

    mu = np.full(n2, np.nan, dtype=complex)
    mu0 = None
    first = evaluate(y, True)
    if first[0] is None:
        converged, k, res, message = False, 0, np.inf, "integration failed"
    else:
        # similar to Phi (a diagonal similarity of scaled Phi - I, plus I): its multipliers
        mu = mu0 = _sorted_eig(first[1] / s[:, None] * s[None, :] + eye)
        nr = solve(evaluate, y, opt, scale=s, residual_scale=s, start=first,
                   remedy=lambda yy: pm.iterate(yy, relax))
        y, converged, k, res, message = nr.y, nr.converged, nr.iterations, nr.residual, \
            nr.reason
    accurate = False
    if converged:
        mu, accurate = _orbit_multipliers(it, w, y, m, h, mu, mu0, accurate_multipliers)
    orbit = PeriodicOrbit(y, w, m, converged, k, res, mu, message, accurate)
    if raise_on_failure and not converged:
        raise RuntimeError(f"periodic_orbit: no periodic orbit found ({message}, scaled "
                           f"residual {res:.3g} after {k} iterations)")
    return orbit


def _orbit_multipliers(it, w, y, m, h, mu, mu0, accurate_multipliers):
    """Floquet multipliers of the converged orbit through y, and whether they come from an
    accurate monodromy (see :func:`periodic_orbit`); ``mu`` is kept when none succeeds."""
    loose = None
    first = np.max(np.abs(mu0)) if mu0 is not None else np.nan
    if not accurate_multipliers and not 0.8 < first < 1.25:
        # the first Jacobian (at the guess) says clearly stable or unstable: a loose
        # monodromy at the orbit suffices unless it lands near the unit circle
        lm = monodromy(it.system, w, y, n_periods=m, h=h, integrator=it,
                       tangent_factor=NEWTON_TANGENT_FACTOR)
        loose = lm.multipliers if lm.success else None
    if loose is not None and abs(np.max(np.abs(loose)) - 1.0) >= 0.1:
        return loose, False
    mono = monodromy(it.system, w, y, n_periods=m, h=h, integrator=it,
                     tangent_factor=TANGENT_FACTOR)
    if mono.success:
        return mono.multipliers, True
    if loose is not None:
        return loose, False
    return mu, False


# ----------------------------------------------------------------- the HBM shooting check
ORBIT_RESIDUAL = 0.03
"""Above this one-period return residual an HBM point is labelled "not an orbit".

Calibrated on the driveline (Case IV, zeta = 0.013, harmonics up to 3, 6 and 12 omega,
0.80 - 1.05, every point checked by Newton-shooting from its state): below 0.03 the
shooting converged (84 % of the points; the others ran out of iterations) to an orbit whose
delta_4 max/mean/min lie within 6e-5 mm (0.1 % of b/2) of the HBM point's; above it the
nearest orbit, where one was found at all (36 %), differed by up to 0.1 mm - twice b/2 -
and above 0.1 it was mostly not found. With few harmonics (3 omega) the truncation error
alone reaches 0.1 - 0.3 on the drive flank: such points are labelled "not an orbit" too,
correctly - they are not the orbit to within 3 % of the state scale."""


def _system_of(branch, i, system):
    """The System of point i: ``system`` if given, else the branch's own - which holds only
    on a branch in w_bar (a branch in a model parameter keeps the System at its start)."""
    if system is not None:
        return system
    if branch.param_name != "wbar":
        raise ValueError(f"system: this branch runs in {branch.param_name!r}; pass the "
                         f"System at {branch.param_name} = {branch.lam[i]!r}")
    return branch.system


def return_residual(branch, i, tol=1e-8, system=None) -> float:
    """Shooting check of point i of an HBM branch (:class:`~geardyn.engine.continuation.Branch`):
    RMS of (y(T_b) - y(0)) / rk.state_scale, y integrated over one base period T_b by
    :mod:`geardyn.engine.rk` (the same force laws) from the point's state
    (``branch.state(i)``). On a branch in a model parameter pass ``system``, the System at
    that point's parameter value (the branch only holds the one at its start).

    A true periodic orbit comes back to within the HBM truncation error; a spurious HBM
    solution (a truncation artefact with no orbit of the equations nearby) does not.
    Hill's stability is a statement about the truncated system only, so this is the check
    to make before reading an HBM point as a motion. Non-finite when the integration fails.
    """
    system = _system_of(branch, i, system)
    w = branch.w[i]
    y0 = branch.state(i)
    r = rk.integrate(system, w, 0.0, branch.period(i), y0, tol=tol)
    if not r.success:
        return float("nan")
    return float(np.sqrt(np.mean(((r.y[:y0.size] - y0) / rk.state_scale(system, w)) ** 2)))


def nearest_orbit(branch, i, output, tol=1e-8, max_iter=10, system=None):
    """The true periodic orbit nearest to HBM point i: Newton-shooting (:func:`periodic_orbit`
    over the point's base period) started from its state, and the distance of the two in
    an output's statistics: ``(orbit, distance)`` with distance = max over (max, mean,
    min) of |orbit - HBM| (system units, e.g. metres for delta_4); (orbit, NaN) when the
    shooting does not converge."""
    system = _system_of(branch, i, system)
    w = branch.w[i]
    m = int(branch.basis.eta)
    it = rk.Integrator(system, tol=tol, tangent_factor=TANGENT_FACTOR)
    orb = periodic_orbit(system, w, branch.state(i), n_periods=m, integrator=it,
                         max_iter=max_iter, max_relax=0, accurate_multipliers=False)
    if not orb.converged:
        return orb, float("nan")
    rows = it.output_rows([output])
    r = it.run(w, 0.0, 2 * np.pi * m / w, orb.y0, out_rows=rows)
    if not r.success:
        return orb, float("nan")
    T = 2 * np.pi * m / w
    mine = np.array([r.out_max[0], r.out_int[0] / T, r.out_min[0]])
    x = branch.time(i, output)
    hbm = np.array([x.max(), branch.X[i][0] @ branch.system.output(output), x.min()])
    return orb, float(np.max(np.abs(mine - hbm)))
