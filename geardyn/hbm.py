"""Harmonic balance residual with alternating frequency-time (AFT) forces.

A T-periodic response (T = 2 pi eta / w, INTERPRETATION 12) is written as a real Fourier
series in the base frequency W = w / eta with harmonics k = 0 ... N_max,

    x(t) = a_0 + sum_k [a_k cos(k W t) + b_k sin(k W t)],      X = [a_0, a_1, b_1, ...]  (H x n)

and the Galerkin residual of M x'' + C x' + K x + W_el^T f(W_el x, W_el x') = F(t) is

    R(X, w) = (W^2 D^2 X M + W D X C + X K) + P[f(E X, W E D X) W_el] - F_hat      (H x n)

with E the (N_t x H) synthesis matrix on N_t equidistant samples of the base period, P its
least-squares inverse (the real DFT, P E = I), D the derivative in tau = W t. The nonlinear
term is evaluated in time by the force kernels of :mod:`geardyn.forces` (the same ones the
Runge-Kutta integrator calls) and projected back: that is the AFT. The analytic Jacobian

    dR/dX = kron-sum of W^2 D^2 (x) M + W D (x) C + I (x) K
            + sum_e [P diag(df_e/du) E + W P diag(df_e/dv) E D] (x) w_e w_e^T

comes from the kernels' derivatives; dR/dw follows from the W-dependence of the linear
terms and of the rate argument. Unknowns are flattened harmonic-major (index h*n + j).

Aliasing: N_t samples represent the products of the nonlinear law exactly only up to a
polynomial degree; ``N_t <= 4 N_max`` aliases even a cubic term back onto the retained
harmonics and is refused. The default oversamples the contact kinks: N_t = the power of
two >= max(256, 16 (N_max + 1)).
"""
from __future__ import annotations

import math

import numpy as np

from . import forces


def default_nt(nmax: int) -> int:
    return int(2 ** math.ceil(math.log2(max(256, 16 * (nmax + 1)))))


class HarmonicBasis:
    """Real Fourier basis with harmonics 0..nmax of the base frequency w/eta, on nt samples."""

    def __init__(self, nmax: int, eta: int = 1, nt: int | None = None):
        if not isinstance(nmax, (int, np.integer)) or nmax < 1:
            raise ValueError(f"nmax: must be an integer >= 1, got {nmax!r}")
        if not isinstance(eta, (int, np.integer)) or eta < 1:
            raise ValueError(f"eta: sub-harmonic index must be an integer >= 1, got {eta!r}")
        nt = default_nt(nmax) if nt is None else nt
        if not isinstance(nt, (int, np.integer)) or nt <= 4 * nmax:
            raise ValueError(f"nt: {nt!r} time samples alias the nonlinear forces for "
                             f"nmax={nmax}; need nt > 4*nmax = {4 * nmax} (default {default_nt(nmax)})")
        self.nmax, self.eta, self.nt = int(nmax), int(eta), int(nt)
        self.H = 2 * self.nmax + 1
        tau = 2 * np.pi * np.arange(self.nt) / self.nt
        self.E = self.synthesis(tau)
        self.P = np.linalg.pinv(self.E)
        k = np.arange(1, self.nmax + 1)
        D = np.zeros((self.H, self.H))
        # d/dtau (a cos k tau + b sin k tau) = k b cos - k a sin
        D[2 * k - 1, 2 * k] = k
        D[2 * k, 2 * k - 1] = -k
        self.D = D
        self.D2 = D @ D
        self.ED = self.E @ D
        self.harmonic_of_row = np.concatenate([[0], np.repeat(k, 2)])

    def synthesis(self, tau):
        """Matrix mapping coefficients to samples at base-period phases ``tau``."""
        tau = np.asarray(tau, dtype=float)
        k = np.arange(1, self.nmax + 1)
        E = np.empty((tau.size, self.H))
        E[:, 0] = 1.0
        E[:, 1::2] = np.cos(np.outer(tau, k))
        E[:, 2::2] = np.sin(np.outer(tau, k))
        return E

    def forcing(self, sys) -> np.ndarray:
        """F_hat (H x n): constant load and excitation orders r placed at harmonic r*eta."""
        F = np.zeros((self.H, sys.n))
        F[0] = sys.F0
        for r, fc, fs in zip(sys.orders, sys.Fc, sys.Fs):
            k = r * self.eta
            if abs(k - round(k)) > 1e-12 or round(k) > self.nmax:
                raise ValueError(f"nmax: excitation order {r} needs harmonic {k} of the base "
                                 f"frequency, beyond nmax={self.nmax} or not an integer for eta={self.eta}")
            k = int(round(k))
            F[2 * k - 1] += fc
            F[2 * k] += fs
        return F


def residual(sys, basis: HarmonicBasis, X, w, Fhat=None, jacobian=True):
    """R(X, w), dR/dX and dR/dw of the module equation; X of shape (H, n), w in rad/s.

    Returns ``(R, J, Jw, aux)`` with R (H*n,), J (H*n, H*n), Jw (H*n,), and ``aux`` the
    per-element derivative samples (dfu, dfv) reused by Hill's method.
    """
    b = basis
    n = sys.n
    X = np.asarray(X, dtype=float).reshape(b.H, n)
    Wb = w / b.eta
    if Fhat is None:
        Fhat = b.forcing(sys)
    Xt = b.E @ X                       # samples (nt, n)
    Xdt = Wb * (b.ED @ X)              # rates
    u = np.ascontiguousarray((Xt @ sys.W.T).T)
    v = np.ascontiguousarray((Xdt @ sys.W.T).T)
    f, fu, fv = np.empty_like(u), np.empty_like(u), np.empty_like(u)
    forces.element_forces(sys.kinds, sys.offsets, sys.pars, u, v, f, fu, fv)
    R = (Wb * Wb) * (b.D2 @ X @ sys.M) + Wb * (b.D @ X @ sys.C) + X @ sys.K
    R += b.P @ (f.T @ sys.W) - Fhat
    if not jacobian:
        return R.reshape(-1), None, None, (fu, fv)
    H = b.H
    J4 = np.einsum("hk,ij->hjki", (Wb * Wb) * b.D2, sys.M) + np.einsum("hk,ij->hjki", Wb * b.D, sys.C)
    for h in range(H):
        J4[h, :, h, :] += sys.K.T
    # nonlinear part: G_e = P diag(fu_e) E + W P diag(fv_e) E D
    Gu = (b.P[None, :, :] * fu[:, None, :]) @ b.E
    has_v = np.any(fv != 0.0, axis=1)
    if np.any(has_v):
        Gu[has_v] += Wb * ((b.P[None, :, :] * fv[has_v, None, :]) @ b.ED)
    J4 += np.einsum("ehk,ej,ei->hjki", Gu, sys.W, sys.W)
    J = J4.reshape(H * n, H * n)
    # dR/dw = (1/eta) dR/dW
    dR = 2 * Wb * (b.D2 @ X @ sys.M) + b.D @ X @ sys.C
    if np.any(has_v):
        dv = (b.ED @ X) @ sys.W.T          # d v / dW  (nt, n_el)
        dR += b.P @ ((fv.T * dv) @ sys.W)
    Jw = dR.reshape(-1) / b.eta
    return R.reshape(-1), J, Jw, (fu, fv)


def time_samples(basis: HarmonicBasis, X, n_samples=1024, derivative=False, w=None):
    """x(t) over one base period on ``n_samples`` points: array (n_samples, n)."""
    tau = 2 * np.pi * np.arange(n_samples) / n_samples
    E = basis.synthesis(tau)
    X = np.asarray(X).reshape(basis.H, -1)
    if derivative:
        return (w / basis.eta) * (E @ (basis.D @ X))
    return E @ X
