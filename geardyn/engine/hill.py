"""Hill's method: Floquet exponents of an HBM solution from its Jacobian.

A perturbation y = e^{lambda t} p(t) of the periodic solution, p with the base period,
satisfies the linearised equations M y'' + (C + J_v(t)) y' + (K + J_u(t)) y = 0. In the
harmonic basis of :mod:`geardyn.engine.hbm` this is the quadratic eigenproblem

    (Delta_0 + lambda Delta_1 + lambda^2 Delta_2) Y = 0,
    Delta_0 = dR/dX (the HBM Jacobian),
    Delta_1 = 2 W D (x) M + I (x) C + sum_e P diag(df_e/dv) E (x) w_e w_e^T,
    Delta_2 = I (x) M,

solved through its companion linearisation (size 2 n H). Of its 2 n H eigenvalues only
2 n are Floquet exponents; the others repeat them shifted by i k W (W = w/eta) or are
truncation artefacts.

Selection rule (documented choice): each eigenvector Y is rewritten in complex
exponentials, p(tau) = sum_{k=-N..N} c_k e^{i k tau} (c_{+-k} = (a_k -+ i b_k)/2), and given
the signed centroid kappa = sum_k k |c_k|^2 / sum_k |c_k|^2 of its spectrum. A copy
lambda + i k W of an exponent has the spectrum of p shifted by -k, so its centroid moves
by -k; the representative with p(t) "most centred" (|kappa| smallest) is kept, 2 n of them
(the eigenvector-symmetry criterion of Lazarus & Thomas 2010, in the form of a centroid).
Two simpler rules fail on this system: the smallest |Im lambda| (the mesh modes at 1.8
and 4.5 kHz lie far outside the harmonic window, so no copy of theirs comes near the real
axis), and the unsigned centroid sum |k| |Y_k|^2 (the critical mode at a fold is the
branch tangent, dominated by the forcing harmonic, not by harmonic 0).

Period doubling: a real negative multiplier has Im lambda = W/2 (mod W), so the conjugate
partner conj(lambda) = lambda - i W of its exponent is a copy of the same exponent, with
the same |kappa| (conjugation flips the sign of kappa). Past the split of such a pair the
four most centred eigenvalues are lambda_1, conj(lambda_1), lambda_2, conj(lambda_2) at
|kappa| = 1/2 (ties): taking 2 of them by |kappa| alone can take lambda_1 twice and miss
lambda_2 (the unstable one, say). So, walking the eigenvalues by increasing |kappa|, the
conjugate partner of an exponent already kept is skipped when its multiplier is real
negative to |sin(Im lambda T_b)| <= TOL_PD. (Too large a TOL_PD only merges a complex
pair lying within TOL_PD of the negative real axis, which changes its multipliers by at
most 2 TOL_PD |mu| and never their modulus.)

The companion eigenproblem (LAPACK dgeev, :mod:`geardyn.engine.lapack`) and the centroids
are one compiled kernel that releases the GIL, so the continuation runs it in worker threads.

Floquet multipliers are mu = exp(lambda T_b), T_b = 2 pi eta / w; the solution is stable
when every selected exponent has Re lambda < tol_re * W.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from . import hbm
from .lapack import dgeev
from .system import SystemArrays

TOL_RE = 1e-6
TOL_PD = 1e-2   # a conjugate pair with |sin(Im lambda T_b)| <= TOL_PD, Re mu < 0, is one exponent


def floquet_exponents(sys, basis, w, J, fv, return_all=False):
    """The 2 n Floquet exponents selected by the eigenvector-centroid rule (sorted by Re, desc).

    ``J`` is the HBM Jacobian dR/dX at the solution, ``fv`` its force-rate samples. With
    ``return_all`` also the full Hill spectrum and the centroids. The eigenproblem and the
    centroids are one numba kernel (:func:`spectrum`) that releases the GIL. A point whose
    Hill problem cannot be solved (non-finite J or fv, LAPACK failure) gets NaN exponents
    (not stable, and no bifurcation flag next to it) instead of an exception.
    """
    n = sys.n
    lin = hbm.linear_blocks(sys, basis)
    if not np.all(np.isfinite(lin.Minv)):
        raise np.linalg.LinAlgError("sys.M: singular mass matrix; Hill's method needs M^-1")
    lam, centroid, info = spectrum(np.ascontiguousarray(J, dtype=float),
                                   np.ascontiguousarray(fv, dtype=float), w / basis.eta,
                                   tuple(lin), tuple(sys.arrays), tuple(basis.arrays))
    if info != 0 or not np.all(np.isfinite(lam)):
        return _failed(n, basis, return_all)
    # exact ties (a heavily truncated basis clips a copy's spectrum back onto k = 0) go
    # to the representative nearest the real axis
    score = centroid + 1e-6 * np.abs(lam.imag) / (w / basis.eta)
    pick = _pick(lam, np.argsort(score, kind="stable"), 2 * n, 2 * np.pi * basis.eta / w)
    sel = lam[pick]
    sel = sel[np.argsort(-sel.real, kind="stable")]
    if return_all:
        return sel, lam, centroid
    return sel


def _failed(n, basis, return_all):
    """Exponents of a point whose Hill problem cannot be solved (a non-finite Jacobian or a
    LAPACK failure): NaN, which :func:`is_stable` reads as not stable."""
    sel = np.full(2 * n, np.nan + 0j)
    if return_all:
        m2 = 2 * n * basis.H
        return sel, np.full(m2, np.nan + 0j), np.full(m2, np.nan)
    return sel


@njit(cache=True, nogil=True)
def spectrum(J, fv, Wb, lin, sa, ba):
    """Hill spectrum lam (2 m) of the module's quadratic eigenproblem by LAPACK dgeev on
    its companion matrix [[0, I], [-Delta_2^-1 Delta_0, -Delta_2^-1 Delta_1]], and the
    |centroid| of each eigenvector's exponential spectrum; returns (lam, centroid, info),
    info = -1 (nothing computed) when J or fv is not finite. ``lin``, ``sa``, ``ba``: the
    kernel records :class:`~geardyn.engine.hbm.LinearBlocks`,
    :class:`~geardyn.engine.system.SystemArrays`, :class:`~geardyn.engine.hbm.BasisArrays`."""
    lin, sa, ba = hbm.LinearBlocks(*lin), SystemArrays(*sa), hbm.BasisArrays(*ba)
    DM, IC, Minv, W, E2 = lin.DM, lin.IC, lin.Minv, sa.W, ba.E2
    nmax = (ba.E.shape[1] - 1) // 2          # the basis' kmax: harmonics of w / eta
    m = J.shape[0]
    n = Minv.shape[0]
    H = m // n
    nt = E2.shape[0]
    if not (np.all(np.isfinite(J)) and np.all(np.isfinite(fv))):
        return np.zeros(2 * m, np.complex128), np.zeros(2 * m), -1
    D1 = 2.0 * Wb * DM + IC
    for e in range(W.shape[0]):
        nz = False
        if sa.rate[e]:
            for j in range(nt):
                if fv[e, j] != 0.0:
                    nz = True
                    break
        if not nz:
            continue
        G = hbm.gram(fv[e], E2, H)          # P diag(fv_e) E
        for h in range(H):
            for k in range(H):
                for a in range(n):
                    for b in range(n):
                        D1[h * n + a, k * n + b] += G[h, k] * W[e, a] * W[e, b]
    # the companion matrix, stored transposed (C order) = itself in Fortran order
    N2 = 2 * m
    At = np.zeros((N2, N2))
    for r in range(m):
        At[m + r, r] = 1.0
    for h in range(H):
        for i in range(n):
            r = m + h * n + i
            for c in range(m):
                s0 = 0.0
                s1 = 0.0
                for j in range(n):
                    s0 += Minv[i, j] * J[h * n + j, c]
                    s1 += Minv[i, j] * D1[h * n + j, c]
                At[c, r] = -s0
                At[m + c, r] = -s1
    jobvl = np.array([78], np.uint8)      # 'N'
    jobvr = np.array([86], np.uint8)      # 'V'
    nn = np.array([N2], np.int32)
    one = np.array([1], np.int32)
    wr, wi = np.empty(N2), np.empty(N2)
    vl, vr = np.empty(1), np.empty((N2, N2))
    lw = np.array([-1], np.int32)
    info = np.zeros(1, np.int32)
    wq = np.empty(1)
    dgeev(jobvl.ctypes, jobvr.ctypes, nn.ctypes, At.ctypes, nn.ctypes, wr.ctypes, wi.ctypes,
           vl.ctypes, one.ctypes, vr.ctypes, nn.ctypes, wq.ctypes, lw.ctypes, info.ctypes)
    work = np.empty(max(int(wq[0]), 4 * N2))
    lw[0] = work.size
    dgeev(jobvl.ctypes, jobvr.ctypes, nn.ctypes, At.ctypes, nn.ctypes, wr.ctypes, wi.ctypes,
           vl.ctypes, one.ctypes, vr.ctypes, nn.ctypes, work.ctypes, lw.ctypes, info.ctypes)
    lam = wr + 1j * wi
    centroid = np.zeros(N2)
    # vr[j] is column j of LAPACK's VR; a complex pair (wi[j] > 0) is vr[j] +- i vr[j + 1]
    j = 0
    while j < N2:
        pair = wi[j] > 0.0 and j + 1 < N2
        tot = 0.0
        mom = 0.0
        for i in range(n):
            y0 = vr[j, i] + 1j * (vr[j + 1, i] if pair else 0.0)
            tot += abs(y0) ** 2
        for k in range(1, nmax + 1):
            for i in range(n):
                a = vr[j, (2 * k - 1) * n + i] + 1j * (vr[j + 1, (2 * k - 1) * n + i] if pair else 0.0)
                b = vr[j, 2 * k * n + i] + 1j * (vr[j + 1, 2 * k * n + i] if pair else 0.0)
                ep = abs(a - 1j * b) ** 2 / 4.0
                em = abs(a + 1j * b) ** 2 / 4.0
                tot += ep + em
                mom += k * (ep - em)
        centroid[j] = abs(mom) / max(tot, 1e-300)
        if pair:
            centroid[j + 1] = centroid[j]      # the conjugate vector: mirrored spectrum
            j += 2
        else:
            j += 1
    return lam, centroid, info[0]


def _pick(lam, order, count, T):
    """The first ``count`` eigenvalues of ``order`` (increasing |kappa|), the conjugate
    partner of a kept exponent with a real negative multiplier skipped (module docstring);
    if fewer than ``count`` remain, the skipped ones fill up, in order."""
    negative_real = negative_real_multiplier(lam, T)
    pick, skipped = [], []
    for j in order:
        if len(pick) == count:
            break
        if negative_real[j] and any(abs(lam[j] - np.conj(lam[p])) <= 1e-12 * (abs(lam[p]) + 1.0 / T)
                                    for p in pick):
            skipped.append(j)
            continue
        pick.append(j)
    pick += skipped[:count - len(pick)]
    return np.asarray(pick, dtype=int)


def negative_real_multiplier(lam, T):
    """Which exponents have a real negative multiplier over the base period T, to TOL_PD
    (the period-doubling case of :func:`_pick`, module docstring)."""
    phase = np.asarray(lam).imag * T
    return (np.cos(phase) < 0) & (np.abs(np.sin(phase)) <= TOL_PD)


def multipliers(exponents, w, eta):
    """Floquet multipliers exp(lambda T_b) over the base period T_b = 2 pi eta / w."""
    return np.exp(np.asarray(exponents) * 2 * np.pi * eta / w)


def is_stable(exponents, w, eta, tol_re=TOL_RE):
    """Every exponent has Re lambda < tol_re W; False when any is NaN (Hill failed)."""
    re = np.asarray(exponents).real
    return bool(np.all(np.isfinite(re)) and np.max(re) < tol_re * w / eta)


def critical_eigenpair(sys, basis, w, J, fv, target=-1.0):
    """Hill's eigenpair whose Floquet multiplier (over the base period) lies nearest to
    ``target`` (-1: a period doubling, +1: a fold or branch point), from a dense eigen-
    decomposition of the companion matrix (numpy; meant for one located point, not for
    every point of a branch). Returns ``(exponent, Y)`` with Y (H x n, complex) the
    eigenvector's harmonics in the basis' layout: the perturbation is
    Re[e^{lambda t} sum_h Y_h phi_h(W t)], phi_h = 1, cos k W t, sin k W t."""
    n, H = sys.n, basis.H
    m = n * H
    lin = hbm.linear_blocks(sys, basis)
    Wb = w / basis.eta
    D1 = 2.0 * Wb * lin.DM + lin.IC
    fv = np.asarray(fv, float)
    for e in range(sys.n_el):
        if np.any(fv[e] != 0.0):
            G = basis.P @ (fv[e][:, None] * basis.E)
            D1 = D1 + np.einsum("hk,ij->hjki", G, np.outer(sys.W[e], sys.W[e])).reshape(m, m)
    Minv = np.kron(np.eye(H), lin.Minv)
    A = np.block([[np.zeros((m, m)), np.eye(m)], [-Minv @ J, -Minv @ D1]])
    lam, V = np.linalg.eig(A)
    mu = np.exp(lam * 2 * np.pi * basis.eta / w)
    j = int(np.argmin(np.abs(mu - target)))
    Y = V[:m, j].reshape(H, n)
    return lam[j], Y / np.max(np.abs(Y))
