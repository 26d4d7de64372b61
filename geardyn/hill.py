"""Hill's method: Floquet exponents of an HBM solution from its Jacobian.

A perturbation y = e^{lambda t} p(t) of the periodic solution, p with the base period,
satisfies the linearised equations M y'' + (C + J_v(t)) y' + (K + J_u(t)) y = 0. In the
harmonic basis of :mod:`geardyn.hbm` this is the quadratic eigenproblem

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

Floquet multipliers are mu = exp(lambda T_b), T_b = 2 pi eta / w; the solution is stable
when every selected exponent has Re lambda < tol_re * W.
"""
from __future__ import annotations

import numpy as np

from . import hbm

TOL_RE = 1e-6
TOL_PD = 1e-2   # a conjugate pair with |sin(Im lambda T_b)| <= TOL_PD, Re mu < 0, is one exponent


def hill_matrices(sys, basis, w, J, fv):
    """Delta_0, Delta_1, Delta_2 (flattened like the HBM Jacobian)."""
    b = basis
    n, H = sys.n, b.H
    Wb = w / b.eta
    D1 = np.einsum("hk,ij->hjki", 2 * Wb * b.D, sys.M) + np.einsum("hk,ij->hjki", np.eye(H), sys.C)
    D1 = D1.reshape(H * n, H * n)
    has_v = np.any(fv != 0.0, axis=1)
    if np.any(has_v):
        Gv = b.P @ (fv[has_v, :, None] * b.E[None, :, :])
        WW = (sys.W[has_v, :, None] * sys.W[has_v, None, :]).reshape(-1, n * n)
        D1 += hbm.element_blocks(Gv, WW, n)
    D2 = np.einsum("hk,ij->hjki", np.eye(H), sys.M)
    return J, D1, D2.reshape(H * n, H * n)


def floquet_exponents(sys, basis, w, J, fv, return_all=False):
    """The 2 n Floquet exponents selected by the eigenvector-centroid rule (sorted by Re, desc).

    With ``return_all`` also the full Hill spectrum and the centroids.
    """
    n, H = sys.n, basis.H
    m = n * H
    Minv = np.linalg.inv(sys.M)
    D0, D1, _ = hill_matrices(sys, basis, w, J, fv)
    # Delta_2^{-1} = I (x) M^{-1}: apply block-wise
    BinvD0 = np.einsum("ij,hjk->hik", Minv, D0.reshape(H, n, m)).reshape(m, m)
    BinvD1 = np.einsum("ij,hjk->hik", Minv, D1.reshape(H, n, m)).reshape(m, m)
    A = np.zeros((2 * m, 2 * m))
    A[:m, m:] = np.eye(m)
    A[m:, :m] = -BinvD0
    A[m:, m:] = -BinvD1
    lam, V = np.linalg.eig(A)      # LAPACK dgeev; numpy releases the GIL (threads overlap)
    Y = V[:m, :].reshape(H, n, -1)
    N = basis.nmax
    # complex-exponential coefficients c_{+k} = (a_k - i b_k)/2, c_{-k} = (a_k + i b_k)/2
    e0 = (np.abs(Y[0]) ** 2).sum(axis=0)
    ep = (np.abs(Y[1::2] - 1j * Y[2::2]) ** 2).sum(axis=1) / 4     # (N, 2m)
    em = (np.abs(Y[1::2] + 1j * Y[2::2]) ** 2).sum(axis=1) / 4
    k = np.arange(1, N + 1, dtype=float)[:, None]
    total = e0 + ep.sum(axis=0) + em.sum(axis=0)
    centroid = np.abs((k * (ep - em)).sum(axis=0)) / np.maximum(total, 1e-300)
    # exact ties (a heavily truncated basis clips a copy's spectrum back onto k = 0) go
    # to the representative nearest the real axis
    score = centroid + 1e-6 * np.abs(lam.imag) / (w / basis.eta)
    pick = _pick(lam, np.argsort(score, kind="stable"), 2 * n, 2 * np.pi * basis.eta / w)
    sel = lam[pick]
    sel = sel[np.argsort(-sel.real, kind="stable")]
    if return_all:
        return sel, lam, centroid
    return sel


def _pick(lam, order, count, T):
    """The first ``count`` eigenvalues of ``order`` (increasing |kappa|), the conjugate
    partner of a kept exponent with a real negative multiplier skipped (module docstring);
    if fewer than ``count`` remain, the skipped ones fill up, in order."""
    phase = lam.imag * T
    negative_real = (np.cos(phase) < 0) & (np.abs(np.sin(phase)) <= TOL_PD)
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


def multipliers(exponents, w, eta):
    """Floquet multipliers exp(lambda T_b) over the base period T_b = 2 pi eta / w."""
    return np.exp(np.asarray(exponents) * 2 * np.pi * eta / w)


def is_stable(exponents, w, eta, tol_re=TOL_RE):
    return bool(np.max(np.asarray(exponents).real) < tol_re * w / eta)
