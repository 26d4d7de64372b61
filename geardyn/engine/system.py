"""A second-order system with nonlinear elements: the common input of HBM and NS.

    M x'' + C x' + K x + W^T f(W x, W x') = F(t),
    F(t) = F0 + sum_h [Fc_h cos(r_h w t) + Fs_h sin(r_h w t)]

Each nonlinear element e acts on the linear combination u_e = W[e] x (rate v_e = W[e] x')
through the law ``kinds[e]`` of :mod:`geardyn.engine.forces` with parameters
``pars[offsets[e]:offsets[e+1]]``; its force enters the equations through W[e]^T. The
excitation orders r_h multiply the excitation frequency w. ``x_scale`` gives each
coordinate's characteristic size, used to scale Newton unknowns and RK error norms.

The compiled kernels take the system as one record, :attr:`System.arrays`
(:class:`SystemArrays`, a namedtuple: numba passes it as one typed tuple), which adds
the per-element facts of the force-law registry (:data:`geardyn.engine.forces.LAWS`):
``rate`` (the law depends on the rate v), ``cell_h0`` (the floor of its AFT cell mean,
0 for sampled elements) and its kinks (the values of u where df/du jumps, element e's in
``kinks[kink_off[e]:kink_off[e+1]]``: the piece boundaries of :mod:`geardyn.engine.floquet`)
with ``pars_sharp``, the parameters with those kinks unrounded (the law between them).
``observed`` names the output whose contact the driveline-level measures read (the
paper's ``"d4"``; empty for a system without one).
"""
from __future__ import annotations

import collections
import dataclasses
import functools

import numpy as np

from . import forces

SystemArrays = collections.namedtuple("SystemArrays",
                                      "M C K W kinds offsets pars rate cell_h0 kinks "
                                      "kink_off pars_sharp")


@dataclasses.dataclass(frozen=True, eq=False)
class System:
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    W: np.ndarray
    kinds: np.ndarray
    offsets: np.ndarray
    pars: np.ndarray
    F0: np.ndarray
    orders: np.ndarray
    Fc: np.ndarray
    Fs: np.ndarray
    x_scale: np.ndarray
    names: tuple = ()
    outputs: dict = dataclasses.field(default_factory=dict)
    omega_ref: float = 1.0  # the frequency that normalises w (w_bar = w / omega_ref)
    observed: str = ""      # the output a driveline measures (regimes, impacts), or none

    @property
    def n(self) -> int:
        return self.M.shape[0]

    @property
    def n_el(self) -> int:
        return self.W.shape[0]

    def output(self, name: str) -> np.ndarray:
        try:
            return self.outputs[name]
        except KeyError:
            raise ValueError(f"output: unknown output {name!r}; this system has "
                             f"{sorted(self.outputs)}") from None

    def forcing(self, t, w):
        """F(t) at times ``t`` (array) for excitation frequency ``w`` (rad/s): (len(t), n)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        F = np.tile(self.F0, (t.size, 1))
        for r, fc, fs in zip(self.orders, self.Fc, self.Fs):
            F += np.outer(np.cos(r * w * t), fc) + np.outer(np.sin(r * w * t), fs)
        return F

    def nonlinear(self, x, xd):
        """Element forces at states x, xd of shape (n, n_s): returns f, dfu, dfv (n_el, n_s)."""
        u = np.ascontiguousarray(self.W @ x)
        v = np.ascontiguousarray(self.W @ xd)
        f, fu, fv = np.empty_like(u), np.empty_like(u), np.empty_like(u)
        forces.element_forces(self.kinds, self.offsets, self.pars, u, v, f, fu, fv)
        return f, fu, fv

    def replace(self, **changes) -> "System":
        return dataclasses.replace(self, **changes)

    @functools.cached_property
    def arrays(self) -> SystemArrays:
        """The system as the kernels' record (module docstring), built once."""
        c = np.ascontiguousarray
        rate = np.zeros(self.n_el, dtype=np.bool_)
        cell_h0 = np.zeros(self.n_el)
        kinks, kink_off, sharp = [], [0], []
        for e in range(self.n_el):
            law = forces.law(self.kinds[e])
            par = self.pars[self.offsets[e]:self.offsets[e + 1]]
            rate[e] = law.rate
            if law.cell_width is not None:
                cell_h0[e] = law.cell_width(par)
            kinks += list(law.kinks(par))
            kink_off.append(len(kinks))
            sharp.append(np.asarray(law.sharp(par), dtype=float))
        return SystemArrays(c(self.M, dtype=float), c(self.C, dtype=float),
                            c(self.K, dtype=float), c(self.W, dtype=float),
                            c(self.kinds, dtype=np.int64), c(self.offsets, dtype=np.int64),
                            c(self.pars, dtype=float), rate, cell_h0,
                            np.array(kinks, dtype=float), np.array(kink_off, dtype=np.int64),
                            c(np.concatenate(sharp) if sharp else np.zeros(0), dtype=float))


def make_system(M, C, K, elements, F0=None, harmonics=(), x_scale=None, names=(),
                outputs=None, omega_ref=1.0, observed=None) -> System:
    """Build a :class:`System`, checking shapes.

    ``elements``: list of ``(w, kind, par)``, w of length n. ``harmonics``: list of
    ``(order, Fc, Fs)`` with Fc, Fs of length n. ``observed``: an output's name (default
    ``"d4"`` when there is such an output, else none).
    """
    M = np.array(M, dtype=float, ndmin=2)
    n = M.shape[0]
    C = np.array(C, dtype=float, ndmin=2)
    K = np.array(K, dtype=float, ndmin=2)
    for name, A in (("M", M), ("C", C), ("K", K)):
        if A.shape != (n, n) or not np.all(np.isfinite(A)):
            raise ValueError(f"{name}: must be a finite {n}x{n} matrix, got shape {A.shape}")
        if np.max(np.abs(A - A.T), initial=0.0) > 1e-10 * np.max(np.abs(A), initial=0.0):
            # the HBM layout (geardyn.engine.hbm, rows = harmonics) and Hill's Delta_2^-1 take the
            # matrices as symmetric
            raise ValueError(f"{name}: must be symmetric (max |{name} - {name}^T| = "
                             f"{np.max(np.abs(A - A.T)):.3g})")
    if np.any(np.linalg.eigvalsh(0.5 * (M + M.T)) <= 0):
        raise ValueError("M: mass matrix must be symmetric positive definite")
    W = np.zeros((len(elements), n))
    kinds = np.zeros(len(elements), dtype=np.int64)
    offsets = np.zeros(len(elements) + 1, dtype=np.int64)
    pars = []
    for e, (w, kind, par) in enumerate(elements):
        w = np.asarray(w, dtype=float)
        if w.shape != (n,):
            raise ValueError(f"elements[{e}]: direction must have length {n}")
        try:
            forces.law(kind)
        except ValueError as exc:
            raise ValueError(f"elements[{e}]: {exc}") from None
        W[e] = w
        kinds[e] = kind
        par = np.atleast_1d(np.asarray(par, dtype=float))
        pars.append(par)
        offsets[e + 1] = offsets[e] + par.size
    pars = np.concatenate(pars) if pars else np.zeros(0)
    F0 = np.zeros(n) if F0 is None else np.asarray(F0, dtype=float)
    orders = np.array([h[0] for h in harmonics], dtype=float)
    if np.any(orders <= 0):
        raise ValueError("harmonics: excitation orders must be positive")
    Fc = np.array([np.asarray(h[1], float) for h in harmonics]).reshape(len(harmonics), n)
    Fs = np.array([np.asarray(h[2], float) for h in harmonics]).reshape(len(harmonics), n)
    x_scale = np.ones(n) if x_scale is None else np.asarray(x_scale, dtype=float)
    if x_scale.shape != (n,) or np.any(x_scale <= 0):
        raise ValueError("x_scale: must be n positive numbers")
    outputs = dict(outputs or {})
    if observed is None:
        observed = "d4" if "d4" in outputs else ""
    elif observed not in outputs:
        raise ValueError(f"observed: {observed!r} is not an output (outputs: "
                         f"{sorted(outputs)})")
    return System(M, C, K, W, kinds, offsets, pars, F0, orders, Fc, Fs, x_scale,
                  tuple(names), outputs, float(omega_ref), observed)
