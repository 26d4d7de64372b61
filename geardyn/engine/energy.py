"""The energy balance of a motion of a :class:`~geardyn.engine.system.System`.

Multiplying M x'' + C x' + K x + W^T f(W x, W x') = F(t) by x'^T and integrating over a
window [t_0, t_1] gives the identity

    W_in = int F(t)^T x' dt
         = int x'^T C x' dt  +  sum_e int f_e(u_e, v_e) v_e dt  +  Delta(1/2 x'^T M x' + 1/2 x^T K x)

with u_e = W_e x, v_e = W_e x' (:func:`energy_balance`). Over a periodic motion the
stored-energy change Delta vanishes and the conservative part of each element's work
integrates to zero (it is the change of the element's potential), so the element terms are
the energy each element *dissipates* per window (a hysteresis loop, a rate-dependent law;
zero, up to the quadrature, for an elastic law such as the gear mesh), and x'^T C x' the
viscous (for the driveline: modal) damping. Over a window that is not a period the element
terms also hold the change of their potentials.

The residual ``(W_in - damping - sum_e elements - Delta) / |W_in|`` of the sampled motion
measures how well the samples satisfy the identity: the quadrature, and the error of the
motion itself (time integration; for a harmonic-balance solution the residual of its
equations, see below). NaN when W_in = 0.

Quadrature: the samples are uniform in time. ``periodic=True``: N samples t_j = t_0 + j h
over one period of the motion (the first one not repeated at the end), periodic
trapezoid h sum_j; ``periodic=False``: N + 1 samples including both ends, trapezoid, and
Delta from the first and last samples. The periodic trapezoid is spectrally accurate for
smooth periodic integrands; with contact kinks (continuous force, kinked in u) it is
second order in h.

A harmonic-balance (Galerkin) solution x(t) = E X satisfies the projection of its
equations on the retained harmonics: the residual r(t) = M x'' + ... - F of the truncated
series is orthogonal to them (as the AFT evaluates it), and x' lies in their span, so
int x'^T r dt = 0 up to the AFT's quadrature. The balance of an HBM point therefore holds
up to the difference between the AFT's projection (its N_t cell-mean samples) and the
fine quadrature here, plus the part of the work that the truncated series carries in
harmonics the HBM does not retain; the truncation error of the motion itself (how far the
HBM point is from an orbit of the equations) does not show in it. Compare the energies of
an HBM point with those of the time integration for that.

:func:`accelerations` gives x'' of the equations at the samples (used for the velocity at
a located event by Hermite interpolation of x' with its derivative), and
:func:`element_mass` the mass an element's coordinate feels, (W_e M^-1 W_e^T)^-1.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .system import System


@dataclasses.dataclass(frozen=True)
class EnergyBalance:
    """The terms of the energy identity over one window (J; module docstring).

    ``work_in`` = int F^T x' dt (the excitation and the constant loads), ``damping`` =
    int x'^T C x' dt, ``elements`` (n_el,) = int f_e v_e dt per element, ``stored`` the
    change of 1/2 x'^T M x' + 1/2 x^T K x over the window (0 for ``periodic``), ``span``
    the window length (s) and ``residual`` (W_in - damping - sum elements - stored) / |W_in|.
    """
    work_in: float
    damping: float
    elements: np.ndarray
    stored: float
    span: float
    residual: float

    def per(self, n_periods):
        """The same terms divided by ``n_periods`` (e.g. per excitation period)."""
        k = float(n_periods)
        return dataclasses.replace(self, work_in=self.work_in / k, damping=self.damping / k,
                                   elements=self.elements / k, stored=self.stored / k)


def _check_samples(system, x, xd):
    x = np.asarray(x, dtype=float)
    xd = np.asarray(xd, dtype=float)
    n = system.n
    if x.ndim != 2 or x.shape[1] != n or xd.shape != x.shape:
        raise ValueError(f"x, xd: samples of shape (N, {n}) expected, got {x.shape} and "
                         f"{xd.shape}")
    if x.shape[0] < 2:
        raise ValueError("x: at least two samples are needed")
    return x, xd


def energy_balance(system: System, t, w, x, xd, periodic=True) -> EnergyBalance:
    """The energy identity of the module docstring for the sampled motion x(t), x'(t).

    ``t`` (N,) uniform times (s), ``w`` the excitation frequency (rad/s), ``x``, ``xd``
    (N, n) positions and velocities at ``t``. ``periodic``: the samples cover one period
    of the motion exactly, t_N = t_0 + N h not included (periodic trapezoid, Delta = 0);
    otherwise the window is [t_0, t_{N-1}] (trapezoid, Delta from its ends).
    """
    if not isinstance(system, System):
        raise TypeError("system: expected a geardyn.engine.system.System")
    x, xd = _check_samples(system, x, xd)
    t = np.asarray(t, dtype=float)
    if t.shape != (x.shape[0],):
        raise ValueError(f"t: {x.shape[0]} times expected, got shape {t.shape}")
    h = float(t[1] - t[0])
    if not h > 0 or np.max(np.abs(np.diff(t) - h)) > 1e-9 * max(abs(h), 1e-300) * t.size:
        raise ValueError("t: times must be uniform and increasing")
    if periodic:
        wts = np.full(t.size, h)
        span = h * t.size
    else:
        wts = np.full(t.size, h)
        wts[0] = wts[-1] = 0.5 * h
        span = h * (t.size - 1)
    F = system.forcing(t, w)                                   # (N, n)
    f, _, _ = system.nonlinear(x.T, xd.T)                      # (n_el, N)
    v = system.W @ xd.T                                        # (n_el, N)
    work_in = float(np.sum(F * xd, axis=1) @ wts)
    damping = float(np.sum((xd @ system.C) * xd, axis=1) @ wts)
    elements = (f * v) @ wts
    if periodic:
        stored = 0.0
    else:
        def energy(k):
            return 0.5 * (xd[k] @ system.M @ xd[k] + x[k] @ system.K @ x[k])
        stored = float(energy(-1) - energy(0))
    total = damping + float(elements.sum()) + stored
    residual = (work_in - total) / abs(work_in) if work_in != 0 else float("nan")
    return EnergyBalance(work_in, damping, np.asarray(elements, float), stored, span,
                         float(residual))


def accelerations(system: System, t, w, x, xd) -> np.ndarray:
    """x'' = M^-1 (F(t) - C x' - K x - W^T f(W x, W x')) at the samples: (N, n)."""
    x, xd = _check_samples(system, x, xd)
    F = system.forcing(np.asarray(t, dtype=float), w)
    f, _, _ = system.nonlinear(x.T, xd.T)
    rhs = F - xd @ system.C - x @ system.K - f.T @ system.W
    return np.linalg.solve(system.M, rhs.T).T


def element_mass(system: System, e: int) -> float:
    """The mass an element's own coordinate u_e = W_e x feels: (W_e M^-1 W_e^T)^-1.

    Its force f_e enters the equations through W_e^T, so u_e'' = -(W_e M^-1 W_e^T) f_e +
    (the other forces): u_e moves like that mass on the element's spring, and
    1/2 m u_e'^2 is the kinetic energy of the relative motion the element sees (for the
    driveline's unloaded mesh, the pair's equivalent mass of Eqs. 1c-1d).
    """
    w_e = system.W[int(e)]
    return 1.0 / float(w_e @ np.linalg.solve(system.M, w_e))
