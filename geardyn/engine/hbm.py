"""Harmonic balance residual with alternating frequency-time (AFT) forces.

A response periodic over the base period T_b = 2 pi eta / w (docs/model.md, section 12) is
written as a real Fourier series in the base frequency W = w / eta with the harmonics
k = 0 ... K, K = eta N_max: N_max is the highest harmonic of the excitation frequency w,
and eta the sub-harmonic index that adds the orders in between (k w / eta),

    x(t) = a_0 + sum_k [a_k cos(k W t) + b_k sin(k W t)],      X = [a_0, a_1, b_1, ...]  (H x n)

with H = 2 K + 1 (:class:`HarmonicBasis`: ``nmax`` = N_max, ``kmax`` = K). Below, N_max
in an index bound means the basis' K.

and the Galerkin residual of M x'' + C x' + K x + W_el^T f(W_el x, W_el x') = F(t) is

    R(X, w) = (W^2 D^2 X M + W D X C + X K) + P[f(E X, W E D X) W_el] - F_hat      (H x n)

with E the (N_t x H) synthesis matrix on N_t equidistant samples of the base period, P its
least-squares inverse (the real DFT, P E = I), D the derivative in tau = W t. The nonlinear
term is evaluated in time by the force kernels of :mod:`geardyn.engine.forces` (the same ones the
Runge-Kutta integrator calls) and projected back: that is the AFT. The analytic Jacobian

    dR/dX = kron-sum of W^2 D^2 (x) M + W D (x) C + I (x) K
            + sum_e [P diag(df_e/du) E + W P diag(df_e/dv) E D] (x) w_e w_e^T

comes from the kernels' derivatives; dR/dw follows from the W-dependence of the linear
terms and of the rate argument. Unknowns are flattened harmonic-major (index h*n + j).

The blocks G(c) = P diag(c) E (c a sample vector: df/du, df/dv) are not multiplied out
(H x N_t x H operations) but filled from the first 2 N_max harmonics of c by the product
formulas, e.g. (2/N_t) sum_j c_j cos(h tau_j) cos(k tau_j) = (C_{h-k} + C_{h+k}) / N_t
with C_q = sum_j c_j cos(q tau_j) (:func:`gram`, exact for N_t > 4 N_max: then
P = diag(1, 2, 2, ...) E^T / N_t); the rate and neighbour terms are G(df/dv) D and
G(dF/drho_{j-+1}) S_{-+1}, with S_{-+1} = P E_{-+1} the rotation of each harmonic by one
sample. The coefficients C_q, S_q cost N_t (4 N_max + 1) operations per element and term,
the fill O(H^2): the Jacobian's cost hardly grows with N_t.

Aliasing: N_t samples represent the products of the nonlinear law exactly only up to a
polynomial degree; ``N_t <= 4 N_max`` aliases even a cubic term back onto the retained
harmonics and is refused. The default oversamples the contact kinks: per excitation period
the power of two >= max(256, 16 (N_max + 1)) samples (:func:`default_nt`), eta times that
over the base period, so that every basis of the same N_max samples time alike.

Cell quadrature of the contact kinks (``quadrature="cell"``, the default). Sampling the
mesh force F_g(rho_j) at the kinks rho = +-b/2 makes R piecewise smooth in X: every time a
sample crosses a kink the Jacobian jumps, and the branch gets a corner that no tangent
predictor follows (the N_max >= 12 branches near grazing are a maze of them). Instead each
gear sample is the time average of F_g over its cell [t_j - dt/2, t_j + dt/2]; with rho
linear across the cell that is the mean of F_g over rho in [rho_j - h_j, rho_j + h_j],
computed in closed form by :func:`geardyn.engine.forces.gear_force_mean`, with

    h_j = sqrt(a_j^2 + c_j^2 + h_0^2),  a_j = (rho_{j+1} - rho_{j-1}) / 4,
                                        c_j = (rho_{j+1} - 2 rho_j + rho_{j-1}) / 4,

a_j the half-range swept by the slope (exact for rho linear across the cell) and c_j a
smoothing width at an extremum, where a_j -> 0 (of the order of the one-sided excursion
there, |rho''| dt^2 / 8, not equal to it: at extrema the mean is a consistent O(dt^2)
smoothing, not the exact cell average), and h_0 = 1/sigma_g the law's own rounding. Where
the interval lies on one side of a kink the mean equals the sample exactly (in free flight
and in steady contact the AFT is unchanged), and R is C^1 in X everywhere. The mean is that
of the sharp dead zone: for the paper's sigma_g b = 1e6 the tanh rounding changes it by less
than k_g / sigma_g. A law rounded more visibly (sigma_g b < 1e4, where that bound is no longer
small against the forces) is sampled as it is; if its rounding is still narrower than the
cells, the sample-crossing corners are then back. Its Jacobian gains the neighbour terms
P diag(dF/drho_{j-+1}) E_{-+1} (E_{-+1}: E shifted by one sample). ``quadrature="point"``
samples the law (the classical AFT). Which elements get cell means, and their floor h_0,
is the force-law registry's (:data:`geardyn.engine.forces.LAWS`, ``cell_width``).

Kernel records. The compiled residual :func:`aft` takes the basis as
:class:`BasisArrays` (:attr:`HarmonicBasis.arrays`), the system as
:class:`geardyn.engine.system.SystemArrays` and the linear blocks as
:class:`LinearBlocks` (:func:`linear_blocks`): namedtuples, which numba passes as typed
tuples, so a kernel that needs one more array gains a field, not an argument everywhere.
From Python they are handed over as plain tuples (``tuple(record)``: numba types a plain
tuple of arrays as fast as separate arguments, a namedtuple about 2 us slower per call),
and the entry kernel names them again on its first line (``BasisArrays(*ba)``).

Sub-harmonic-free layout. A T-periodic X of an eta > 1 basis has only the harmonics
k = j eta (j w, j = 0 ... N_max); :meth:`HarmonicBasis.reduced` is the eta = 1 basis of
those (the same N_max and samples per excitation period), :func:`to_reduced`
and :func:`to_full` map between the layouts and :func:`is_T_periodic` tells whether X is one.
"""
from __future__ import annotations

import collections
import math

import numpy as np
from numba import njit

from . import forces
from .system import SystemArrays

BasisArrays = collections.namedtuple("BasisArrays", "E ED P D E2 Sm Sp cell")
LinearBlocks = collections.namedtuple("LinearBlocks", "L2 L1 L0 DM IC Minv")


def _trig(tau, nmax):
    """Columns [1, cos tau, sin tau, ..., cos nmax tau, sin nmax tau] at the phases tau."""
    tau = np.asarray(tau, dtype=float)
    k = np.arange(1, nmax + 1)
    E = np.empty((tau.size, 2 * nmax + 1))
    E[:, 0] = 1.0
    E[:, 1::2] = np.cos(np.outer(tau, k))
    E[:, 2::2] = np.sin(np.outer(tau, k))
    return E


def default_nt(nmax: int) -> int:
    """AFT samples per excitation period for harmonics up to ``nmax`` times w: the power of
    two >= max(256, 16 (nmax + 1))."""
    return int(2 ** math.ceil(math.log2(max(256, 16 * (nmax + 1)))))


class HarmonicBasis:
    """Real Fourier basis of the harmonics k w / eta, k = 0 ... eta nmax (docs/model.md,
    section 12), on ``nt`` samples per excitation period.

    ``nmax`` is the highest harmonic of the excitation frequency w, ``eta`` the
    sub-harmonic index: the base frequency is W = w / eta and the base period
    T_b = eta T holds ``kmax = eta nmax`` harmonics of W. N_max = 6, eta = 2 thus means
    0, w/2, w, 3w/2 ... 6w, and contains N_max = 6, eta = 1 (its even harmonics of W).
    ``nt`` samples per excitation period (default :func:`default_nt` of nmax) make
    ``eta nt`` samples over the base period, so that an eta > 1 basis and its
    sub-harmonic-free subspace (:meth:`reduced`, the eta = 1 basis of the same nmax)
    sample time alike: a branch without sub-harmonics is then the same computation in
    either. Attributes: ``nmax``, ``eta``, ``kmax``, ``H = 2 kmax + 1`` coefficients per
    coordinate, ``nt`` samples over the base period (the rows of E), ``nt_period``.
    """

    def __init__(self, nmax: int, eta: int = 1, nt: int | None = None, quadrature: str = "cell"):
        if not isinstance(nmax, (int, np.integer)) or isinstance(nmax, bool) or nmax < 1:
            raise ValueError(f"nmax: the highest harmonic of the excitation frequency must be "
                             f"an integer >= 1, got {nmax!r}")
        if not isinstance(eta, (int, np.integer)) or isinstance(eta, bool) or eta < 1:
            raise ValueError(f"eta: sub-harmonic index must be an integer >= 1, got {eta!r}")
        nt = default_nt(nmax) if nt is None else nt
        if not isinstance(nt, (int, np.integer)) or isinstance(nt, bool) or nt <= 4 * nmax:
            raise ValueError(f"nt: {nt!r} time samples per excitation period alias the nonlinear "
                             f"forces for nmax={nmax}; need nt > 4*nmax = {4 * nmax} (default "
                             f"{default_nt(nmax)})")
        if quadrature not in ("cell", "point"):
            raise ValueError(f"quadrature: must be 'cell' or 'point', got {quadrature!r}")
        self.nmax, self.eta, self.quadrature = int(nmax), int(eta), quadrature
        self.nt_period = int(nt)
        self.kmax = self.eta * self.nmax
        self.nt = self.eta * self.nt_period
        self.H = 2 * self.kmax + 1
        tau = 2 * np.pi * np.arange(self.nt) / self.nt
        self.E = self.synthesis(tau)
        self.P = np.linalg.pinv(self.E)
        k = np.arange(1, self.kmax + 1)
        D = np.zeros((self.H, self.H))
        # d/dtau (a cos k tau + b sin k tau) = k b cos - k a sin
        D[2 * k - 1, 2 * k] = k
        D[2 * k, 2 * k - 1] = -k
        self.D = D
        self.D2 = D @ D
        self.ED = self.E @ D
        self.harmonic_of_row = np.concatenate([[0], np.repeat(k, 2)])
        # harmonics 0..2 kmax on the same samples (products of two retained harmonics), and
        # E shifted by -+1 sample in the basis: a rotation of each harmonic (block-diagonal)
        self.E2 = _trig(tau, 2 * self.kmax)
        block = self.harmonic_of_row[:, None] == self.harmonic_of_row[None, :]
        self.Sm = np.where(block, self.P @ np.roll(self.E, 1, axis=0), 0.0)
        self.Sp = np.where(block, self.P @ np.roll(self.E, -1, axis=0), 0.0)
        self.arrays = BasisArrays(self.E, self.ED, self.P, self.D, self.E2, self.Sm, self.Sp,
                                  self.quadrature == "cell")

    def __repr__(self):
        return (f"HarmonicBasis(nmax={self.nmax}, eta={self.eta}, nt={self.nt_period}, "
                f"quadrature={self.quadrature!r})")

    def reduced(self) -> "HarmonicBasis":
        """The sub-harmonic-free subspace of this basis: its harmonics j eta of W (= j w),
        j = 0 ... nmax, as the eta = 1 basis of the same nmax and samples per period."""
        return HarmonicBasis(self.nmax, 1, self.nt_period, self.quadrature)

    def synthesis(self, tau):
        """Matrix mapping coefficients to samples at base-period phases ``tau``."""
        return _trig(tau, self.kmax)

    def forcing(self, sys) -> np.ndarray:
        """F_hat (H x n): constant load and excitation orders r placed at harmonic r*eta."""
        F = np.zeros((self.H, sys.n))
        F[0] = sys.F0
        for r, fc, fs in zip(sys.orders, sys.Fc, sys.Fs):
            k = r * self.eta
            if abs(k - round(k)) > 1e-12:
                raise ValueError(f"eta: excitation order {r} is not a multiple of 1/eta = "
                                 f"1/{self.eta} (harmonic {k:g} of w/eta); an order p/q "
                                 f"needs eta a multiple of q")
            if round(k) > self.kmax:
                raise ValueError(f"nmax: excitation order {r} (harmonic {k:g} of w/eta) is "
                                 f"beyond nmax={self.nmax}")
            k = int(round(k))
            F[2 * k - 1] += fc
            F[2 * k] += fs
        return F


def residual(sys, basis: HarmonicBasis, X, w, Fhat=None, jacobian=True):
    """R(X, w), dR/dX and dR/dw of the module equation; X of shape (H, n), w in rad/s.

    Returns ``(R, J, Jw, aux)`` with R (H*n,), J (H*n, H*n), Jw (H*n,), and ``aux`` the
    per-element derivative samples (dfu, dfv) reused by Hill's method (J, Jw are None
    without ``jacobian``). The work is one numba kernel, :func:`aft`.
    """
    b = basis
    n, H = sys.n, b.H
    X = np.ascontiguousarray(X, dtype=float).reshape(H, n)
    if Fhat is None:
        Fhat = b.forcing(sys)
    R, J, Jw, fu, fv = aft(X, w / b.eta, tuple(b.arrays), tuple(sys.arrays),
                           tuple(linear_blocks(sys, b)), Fhat, jacobian)
    if not jacobian:
        return R, None, None, (fu, fv)
    return R, J, Jw / b.eta, (fu, fv)


@njit(cache=True)
def gram(c, E2, H):
    """G(c) = P diag(c) E (H x H) from the harmonics 0..2 N_max of the samples c (module
    docstring): C_q = sum_j c_j cos(q tau_j), S_q = sum_j c_j sin(q tau_j) (S_{-q} = -S_q)."""
    nt = c.shape[0]
    nmax = (H - 1) // 2          # the basis' kmax (harmonics of the base frequency)
    coef = np.zeros(E2.shape[1])
    for j in range(nt):
        cj = c[j]
        if cj != 0.0:
            for q in range(E2.shape[1]):
                coef[q] += cj * E2[j, q]
    Cq = np.empty(2 * nmax + 1)
    Sq = np.zeros(2 * nmax + 1)
    Cq[0] = coef[0]
    for q in range(1, 2 * nmax + 1):
        Cq[q] = coef[2 * q - 1]
        Sq[q] = coef[2 * q]
    a = 1.0 / nt
    G = np.empty((H, H))
    G[0, 0] = a * Cq[0]
    for k in range(1, nmax + 1):
        G[0, 2 * k - 1] = a * Cq[k]
        G[0, 2 * k] = a * Sq[k]
        G[2 * k - 1, 0] = 2.0 * a * Cq[k]
        G[2 * k, 0] = 2.0 * a * Sq[k]
    for h in range(1, nmax + 1):
        for k in range(1, nmax + 1):
            d = h - k
            sd = Sq[d] if d > 0 else -Sq[-d]          # S_{h-k}
            ca, cb = Cq[abs(d)], Cq[h + k]
            G[2 * h - 1, 2 * k - 1] = a * (ca + cb)           # cos h . cos k
            G[2 * h - 1, 2 * k] = a * (Sq[h + k] - sd)       # cos h . sin k
            G[2 * h, 2 * k - 1] = a * (Sq[h + k] + sd)       # sin h . cos k
            G[2 * h, 2 * k] = a * (ca - cb)                   # sin h . sin k
    return G


@njit(cache=True)
def _add_times_blocks(G, T, B, scale):
    """G += scale T B for B block-diagonal in the harmonics (1 x 1 at 0, 2 x 2 per k)."""
    H = G.shape[0]
    for r in range(H):
        G[r, 0] += scale * T[r, 0] * B[0, 0]
    for k in range(1, (H - 1) // 2 + 1):
        c, s_ = 2 * k - 1, 2 * k
        for r in range(H):
            G[r, c] += scale * (T[r, c] * B[c, c] + T[r, s_] * B[s_, c])
            G[r, s_] += scale * (T[r, c] * B[c, s_] + T[r, s_] * B[s_, s_])


@njit(cache=True)
def _has_rate(sa, fv, e):
    """Element e's law depends on the rate and its df/dv samples are not all zero."""
    if not sa.rate[e]:
        return False
    for j in range(fv.shape[1]):
        if fv[e, j] != 0.0:
            return True
    return False


@njit(cache=True)
def aft(X, Wb, ba, sa, lin, Fhat, jacobian):
    """The module equation's R, dR/dX and dR/dW (W = w / eta) with the AFT forces.

    ``ba``: :class:`BasisArrays`, ``sa``: :class:`~geardyn.engine.system.SystemArrays`,
    ``lin``: :class:`LinearBlocks`. Nonlinear part of the Jacobian: G_e = G(fu_e) +
    W G(fv_e) D (+ the cell means' neighbour terms G(dF/drho_{j-+1}) S_{-+1}), G(c) =
    P diag(c) E by :func:`gram`, entering as G_e (x) w_e w_e^T:
    J[h n + j, k n + i] += G_e[h, k] w_e[j] w_e[i]. Returns (R, J, Jw, fu, fv).
    """
    ba, sa, lin = BasisArrays(*ba), SystemArrays(*sa), LinearBlocks(*lin)
    E, ED, P, D, E2 = ba.E, ba.ED, ba.P, ba.D, ba.E2
    W = sa.W
    nt, H = E.shape
    n = X.shape[1]
    ne = W.shape[0]
    m = H * n
    u = np.ascontiguousarray((E @ X @ W.T).T)          # element arguments (n_el, nt)
    dv = np.ascontiguousarray((ED @ X @ W.T).T)        # rates / W
    v = Wb * dv
    f, fu, fv = np.empty_like(u), np.empty_like(u), np.empty_like(u)
    forces.element_forces(sa.kinds, sa.offsets, sa.pars, u, v, f, fu, fv)
    f_prev, f_next = np.zeros_like(u), np.zeros_like(u)
    if ba.cell:
        cell_means(sa, u, f, fu, f_prev, f_next)
    DX = D @ X
    DDX = D @ DX
    Rm = ((Wb * Wb) * (DDX @ sa.M) + Wb * (DX @ sa.C) + X @ sa.K
          + P @ (np.ascontiguousarray(f.T) @ W) - Fhat)
    R = Rm.reshape(m)
    if not jacobian:
        return R, np.zeros((0, 0)), np.zeros(0), fu, fv
    L2, L1, L0 = lin.L2, lin.L1, lin.L0
    J = np.empty((m, m))
    for a in range(m):
        for c in range(m):
            J[a, c] = (Wb * Wb) * L2[a, c] + Wb * L1[a, c] + L0[a, c]
    dR = 2.0 * Wb * (DDX @ sa.M) + DX @ sa.C
    for e in range(ne):
        has_v = _has_rate(sa, fv, e)
        G = gram(fu[e], E2, H)
        if has_v:
            _add_times_blocks(G, gram(fv[e], E2, H), D, Wb)
        if ba.cell and sa.cell_h0[e] > 0.0:
            _add_times_blocks(G, gram(f_prev[e], E2, H), ba.Sm, 1.0)
            _add_times_blocks(G, gram(f_next[e], E2, H), ba.Sp, 1.0)
        for h in range(H):
            for k in range(H):
                g = G[h, k]
                if g == 0.0:
                    continue
                for j in range(n):
                    wj = g * W[e, j]
                    if wj == 0.0:
                        continue
                    for i in range(n):
                        J[h * n + j, k * n + i] += wj * W[e, i]
        if has_v:
            # d/dW of P f(u, W dv): P diag(fv) dv, through w_e
            s = np.empty(nt)
            for j in range(nt):
                s[j] = fv[e, j] * dv[e, j]
            ps = P @ s
            for h in range(H):
                for i in range(n):
                    dR[h, i] += ps[h] * W[e, i]
    Jw = dR.reshape(m).copy()
    return R, J, Jw, fu, fv


def linear_blocks(sys, basis) -> LinearBlocks:
    """D^2 (x) M, D (x) C, I (x) K of the residual, D (x) M, I (x) C of Hill's Delta_1 and
    M^-1 (:mod:`geardyn.engine.hill`; NaN if M is singular), the blocks flattened like J,
    cached on the basis per system."""
    cache = basis.__dict__.setdefault("_linear_cache", {})
    hit = cache.get(id(sys))
    if hit is not None and hit[0] is sys:
        return hit[1]
    H, n = basis.H, sys.n

    def block(A, B):       # [h n + j, k n + i] = A[h, k] B[i, j]
        return np.einsum("hk,ij->hjki", A, B).reshape(H * n, H * n)
    try:
        Minv = np.linalg.inv(sys.M)
    except np.linalg.LinAlgError:
        Minv = np.full((n, n), np.nan)   # the residual does not need it; Hill refuses it
    out = LinearBlocks(block(basis.D2, sys.M), block(basis.D, sys.C), block(np.eye(H), sys.K),
                       block(basis.D, sys.M), block(np.eye(H), sys.C), Minv)
    if len(cache) > 8:
        cache.clear()
    cache[id(sys)] = (sys, out)
    return out


@njit(cache=True)
def cell_means(sa, u, f, fu, f_prev, f_next):
    """Replace the samples of f, fu (n_el, nt) of the elements with a cell width
    (``sa.cell_h0 > 0``) by their cell means (module docstring), in place, and write
    dF_j/drho_{j-1}, dF_j/drho_{j+1} into f_prev, f_next."""
    nt = u.shape[1]
    a, c, h, fh = np.empty(nt), np.empty(nt), np.empty(nt), np.empty(nt)
    for e in range(sa.kinds.shape[0]):
        h0 = sa.cell_h0[e]
        if not h0 > 0.0:
            continue                     # sampled as it is
        par = sa.pars[sa.offsets[e]:sa.offsets[e + 1]]
        r = u[e]
        for j in range(nt):
            a[j] = 0.25 * (r[(j + 1) % nt] - r[j - 1])
            c[j] = 0.25 * (r[(j + 1) % nt] - 2.0 * r[j] + r[j - 1])
            h[j] = math.sqrt(a[j] * a[j] + c[j] * c[j] + h0 * h0)
        forces.element_force_mean(sa.kinds[e], r, h, par, f[e], fu[e], fh)
        for j in range(nt):
            g = fh[j] / (4.0 * h[j])
            fu[e, j] -= 2.0 * c[j] * g
            f_prev[e, j] = (c[j] - a[j]) * g
            f_next[e, j] = (a[j] + c[j]) * g


def time_samples(basis: HarmonicBasis, X, n_samples=1024, derivative=False, w=None):
    """x(t) over one base period on ``n_samples`` points: array (n_samples, n)."""
    tau = 2 * np.pi * np.arange(n_samples) / n_samples
    E = basis.synthesis(tau)
    X = np.asarray(X).reshape(basis.H, -1)
    if derivative:
        return (w / basis.eta) * (E @ (basis.D @ X))
    return E @ X


def start_state(basis: HarmonicBasis, X, w):
    """[x(0), x'(0)] of harmonics X at excitation phase zero (a start for geardyn.engine.rk)."""
    x = time_samples(basis, X, 1)[0]
    v = time_samples(basis, X, 1, derivative=True, w=w)[0]
    return np.concatenate([x, v])


# ------------------------------------------------------------ the sub-harmonic-free layout
def is_T_periodic(X, basis, rtol=1e-12) -> bool:
    """No harmonic k with k mod eta != 0 (relative to the largest coefficient)."""
    k = basis.harmonic_of_row
    sub = np.abs(X[k % basis.eta != 0]).max(initial=0.0)
    return bool(sub <= rtol * max(np.abs(X).max(), 1e-300))


def to_reduced(X, basis):
    """Harmonics k = j eta of X (``basis``, eta layout: j w) as harmonics j of the eta = 1
    basis of the same nmax (:meth:`HarmonicBasis.reduced`)."""
    eta = basis.eta
    nr = basis.nmax
    out = np.zeros((2 * nr + 1, X.shape[1]))
    out[0] = X[0]
    for j in range(1, nr + 1):
        out[2 * j - 1] = X[2 * j * eta - 1]
        out[2 * j] = X[2 * j * eta]
    return out


def to_full(Xr, full):
    """Harmonics j of the eta = 1 basis as harmonics j eta of the ``full`` (eta) basis."""
    eta = full.eta
    out = np.zeros((full.H, Xr.shape[1]))
    out[0] = Xr[0]
    for j in range(1, full.nmax + 1):
        out[2 * j * eta - 1] = Xr[2 * j - 1]
        out[2 * j * eta] = Xr[2 * j]
    return out


def pad(X0, H, n):
    """X0 as harmonics of shape (H, n): copied, or its first rows padded with zeros."""
    X0 = np.atleast_2d(X0)
    if X0.shape == (H, n):
        return X0.copy()
    if X0.ndim == 2 and X0.shape[1] == n:
        out = np.zeros((H, n))
        k = min(H, X0.shape[0])
        out[:k] = X0[:k]
        return out
    raise ValueError(f"X0: expected harmonics of shape ({H}, {n}), got {X0.shape}")
