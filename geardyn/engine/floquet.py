"""Floquet multipliers of an HBM solution's linearisation, in the time domain, converged.

A perturbation y of the HBM solution x(t) obeys the linear periodic system that Hill's
method (:mod:`geardyn.engine.hill`) truncates to a few harmonics,

    M y'' + C(t) y' + K(t) y = 0,   K(t) = K + sum_e w_e w_e^T df_e/du(u_e(t), v_e(t)),
                                    C(t) = C + sum_e w_e w_e^T df_e/dv(u_e(t), v_e(t)),

with u_e = w_e . x(t), v_e = w_e . x'(t) the element coordinates of the solution's series.
Its multipliers are the 2 n eigenvalues of the monodromy matrix Phi(T_b) over the base
period T_b = 2 pi eta / w: no selection among copies, no truncation.

Why it converges where cell samples do not: a contact law's derivative jumps where u_e(t)
crosses a kink (the gear mesh at u = +-b/2), so K(t) is piecewise smooth with jumps at
crossing times that no fixed grid contains; a grid smears each jump over a cell, an O(dt)
error multiplied by the mesh stiffness. Here the crossings are located on the solution's
trigonometric series itself (sign changes of u_e - kink on a grid of 8 K points, K the
highest harmonic of W = w / eta, and an extremum between two samples checked for a double
crossing; each root refined by safeguarded Newton to 1e-14 in phase), they become the
boundaries of the pieces, and each piece - smooth coefficients - is propagated by the
fourth-order Magnus method with two Gauss points,

    Omega = h/2 (A_1 + A_2) + sqrt(3)/12 h^2 [A_2, A_1],   Phi <- exp(Omega) Phi,
    A(t) = [[0, s I], [-M^-1 K(t) / s, -M^-1 C(t)]],

in steps of at most T_b / n_steps (``steps`` per excitation period). The force-law
derivatives at the Gauss points come from the one force kernel
(:func:`geardyn.engine.forces.element_forces`), with the law's kinks unrounded (its
``sharp`` parameters: inside a piece the mesh stiffness is exactly 0 or k_g, as the AFT's
cell means take it); the kinks from the law registry (:data:`geardyn.engine.forces.LAWS`,
``kinks``). The first-order form is balanced: the
positions are scaled by s, the largest natural frequency of the stiffest state, so that
||Omega|| ~ s h stays small and the scaling and squaring of exp (Pade 13, Higham 2005)
needs two or three squarings, not the seventeen of the unscaled form. Within a piece the
mesh stiffness is constant and exp is exact for it; the Magnus error comes from the
smooth variation of the clutch stiffness only (fourth order in h, measured in
tests/engine/test_floquet.py and benchmarks/floquet_vs_hill.py).

The whole computation - crossings, Gauss samples, Magnus steps, exponentials, the
eigenvalues - is one compiled kernel that allocates its work arrays once per call and
releases the GIL.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import forces
from .lapack import dgeev
from .system import SystemArrays

STEPS = 64          # Magnus steps per excitation period (module docstring; converged to
#                     1e-3 in |mu|max on the paper's impacting points, benchmarks/README.md)
TOL_MU = 1e-6       # stable: every |mu| < 1 + TOL_MU (as Hill's Re lambda < 1e-6 W)

_PADE13 = np.array([64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
                    1187353796428800.0, 129060195264000.0, 10559470521600.0,
                    670442572800.0, 33522128640.0, 1323241920.0, 40840800.0, 960960.0,
                    16380.0, 182.0, 1.0])
_THETA13 = 5.371920351148152


def multipliers(sys, basis, X, w, steps=STEPS):
    """The 2 n Floquet multipliers over the base period of the linearisation along the HBM
    solution ``X`` (H x n, in ``basis``) at excitation frequency ``w`` (rad/s), sorted by
    decreasing modulus (module docstring). NaN when the kernel fails (non-finite input)."""
    X = np.ascontiguousarray(np.asarray(X, dtype=float).reshape(basis.H, sys.n))
    if not (np.isfinite(w) and w > 0):
        raise ValueError(f"w: must be a positive finite frequency, got {w!r}")
    if (not isinstance(steps, (int, np.integer)) or isinstance(steps, bool) or steps < 4):
        raise ValueError(f"steps: Magnus steps per excitation period, an integer >= 4, got "
                         f"{steps!r}")
    U = np.ascontiguousarray(X @ sys.W.T)                       # (H, n_el) element series
    mu = _multipliers(U, w / basis.eta, basis.kmax, int(steps) * basis.eta,
                      tuple(sys.arrays))
    return mu[np.argsort(-np.abs(mu), kind="stable")]


def exponents(sys, basis, X, w, steps=STEPS):
    """Floquet exponents log(mu) / T_b (rad/s; principal branch, so exp(lambda T_b) gives the
    multipliers back exactly), sorted by decreasing real part, as Hill's
    :func:`geardyn.engine.hill.floquet_exponents` returns them."""
    mu = multipliers(sys, basis, X, w, steps)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = np.log(mu.astype(complex)) / (2 * np.pi * basis.eta / w)
    return lam[np.argsort(-lam.real, kind="stable")]


def is_stable(mu, tol=TOL_MU):
    """Every multiplier inside the unit circle (|mu| < 1 + tol); False when any is not
    finite."""
    a = np.abs(np.asarray(mu))
    return bool(np.all(np.isfinite(a)) and np.max(a) < 1.0 + tol)


# ------------------------------------------------------------------------------ kernel
@njit(cache=True)
def _series(u, tau, kmax):
    """Value and d/dtau of a + sum_k a_k cos k tau + b_k sin k tau (coefficients u)."""
    c1, s1 = math.cos(tau), math.sin(tau)
    c, s = 1.0, 0.0
    val = u[0]
    der = 0.0
    for k in range(1, kmax + 1):
        c, s = c * c1 - s * s1, s * c1 + c * s1
        a, b = u[2 * k - 1], u[2 * k]
        val += a * c + b * s
        der += k * (b * c - a * s)
    return val, der


@njit(cache=True)
def _root(u, kmax, level, lo, hi, glo, want_der):
    """The root in [lo, hi] of g = u(tau) - level (or of g' with ``want_der``), bracketed
    (sign of g at lo is ``glo``'s), by Newton kept inside the bracket, else bisection."""
    x = 0.5 * (lo + hi)
    for _ in range(80):
        v, d = _series(u, x, kmax)
        if want_der:
            # g' and g'' by a central difference of the analytic derivative
            e = 1e-7
            _, dp = _series(u, x + e, kmax)
            _, dm = _series(u, x - e, kmax)
            g, gd = d, (dp - dm) / (2 * e)
        else:
            g, gd = v - level, d
        if g == 0.0:
            return x
        if (g > 0.0) == (glo > 0.0):
            lo = x
        else:
            hi = x
        xn = x - g / gd if gd != 0.0 else 0.5 * (lo + hi)
        if not (lo < xn < hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) < 1e-14 or hi - lo < 1e-14:
            return xn
        x = xn
    return x


@njit(cache=True)
def _crossings(u, kmax, level, ngrid, out, nout):
    """Append to ``out`` the phases in [0, 2 pi) where u(tau) crosses ``level``; returns the
    new count. Sign changes on ``ngrid`` samples, and a double crossing at an extremum
    between two samples (module docstring)."""
    dt = 2 * math.pi / ngrid
    v0, d0 = _series(u, 0.0, kmax)
    g0 = v0 - level
    for j in range(ngrid):
        t0, t1 = j * dt, (j + 1) * dt
        v1, d1 = _series(u, t1, kmax)
        g1 = v1 - level
        if (g0 > 0.0) != (g1 > 0.0):
            if nout < out.size:
                out[nout] = _root(u, kmax, level, t0, t1, g0, False)
                nout += 1
        elif (d0 > 0.0) != (d1 > 0.0):
            # an extremum inside: does it reach the level?
            te = _root(u, kmax, level, t0, t1, d0, True)
            ve, _ = _series(u, te, kmax)
            ge = ve - level
            if (ge > 0.0) != (g0 > 0.0) and nout + 1 < out.size:
                out[nout] = _root(u, kmax, level, t0, te, g0, False)
                out[nout + 1] = _root(u, kmax, level, te, t1, ge, False)
                nout += 2
        g0, d0 = g1, d1
    return nout


@njit(cache=True)
def _matmul(A, B, out):
    m, k = A.shape
    p = B.shape[1]
    for i in range(m):
        for j in range(p):
            out[i, j] = 0.0
        for q in range(k):
            a = A[i, q]
            if a != 0.0:
                for j in range(p):
                    out[i, j] += a * B[q, j]


@njit(cache=True)
def _solve_inplace(A, B):
    """B <- A^-1 B (Gaussian elimination with partial pivoting; A is overwritten)."""
    n = A.shape[0]
    p = B.shape[1]
    for c in range(n):
        piv = c
        big = abs(A[c, c])
        for r in range(c + 1, n):
            if abs(A[r, c]) > big:
                big, piv = abs(A[r, c]), r
        if piv != c:
            for j in range(n):
                A[c, j], A[piv, j] = A[piv, j], A[c, j]
            for j in range(p):
                B[c, j], B[piv, j] = B[piv, j], B[c, j]
        d = A[c, c]
        for r in range(c + 1, n):
            f = A[r, c] / d
            if f != 0.0:
                for j in range(c, n):
                    A[r, j] -= f * A[c, j]
                for j in range(p):
                    B[r, j] -= f * B[c, j]
    for c in range(n - 1, -1, -1):
        d = A[c, c]
        for j in range(p):
            s = B[c, j]
            for q in range(c + 1, n):
                s -= A[c, q] * B[q, j]
            B[c, j] = s / d


@njit(cache=True)
def _pade_part(A2, A4, A6, b, odd, w5, w6):
    """w6 <- A6 (c13 A6 + c11 A4 + c9 A2) + c7 A6 + c5 A4 + c3 A2 + c1 I with c_k = b[k]
    (``odd``) or b[k - 1] (the even part), the two halves of the Pade 13 polynomial."""
    n = A2.shape[0]
    for i in range(n):
        for j in range(n):
            w5[i, j] = b[12 + odd] * A6[i, j] + b[10 + odd] * A4[i, j] + b[8 + odd] * A2[i, j]
    _matmul(A6, w5, w6)
    for i in range(n):
        for j in range(n):
            w6[i, j] += b[6 + odd] * A6[i, j] + b[4 + odd] * A4[i, j] + b[2 + odd] * A2[i, j]
        w6[i, i] += b[odd]


@njit(cache=True)
def _expm(A, out, w1, w2, w3, w4, w5, w6):
    """out <- exp(A): Pade 13 with scaling and squaring (Higham 2005); w1..w6 work arrays."""
    n = A.shape[0]
    nrm = 0.0
    for j in range(n):
        s = 0.0
        for i in range(n):
            s += abs(A[i, j])
        nrm = max(nrm, s)
    if not nrm < 1e100:                      # not finite, or beyond any scaling: no result
        out[:, :] = np.nan
        return
    sq = 0
    if nrm > _THETA13:
        sq = int(math.ceil(math.log2(nrm / _THETA13)))
    sc = 0.5 ** sq
    b = _PADE13
    for i in range(n):                       # w1 = A scaled
        for j in range(n):
            w1[i, j] = A[i, j] * sc
    _matmul(w1, w1, w2)                      # A2
    _matmul(w2, w2, w3)                      # A4
    _matmul(w3, w2, w4)                      # A6
    _pade_part(w2, w3, w4, b, 1, w5, w6)     # the odd part's factor: U = A w6
    _matmul(w1, w6, out)
    _pade_part(w2, w3, w4, b, 0, w5, w6)     # the even part: V = w6
    for i in range(n):                       # (V - U) R = (V + U)
        for j in range(n):
            u, v = out[i, j], w6[i, j]
            w1[i, j] = v - u
            out[i, j] = v + u
    _solve_inplace(w1, out)
    for _ in range(sq):
        _matmul(out, out, w1)
        out[:, :] = w1


@njit(cache=True, nogil=True)
def _multipliers(U, Wb, kmax, n_steps, sa):
    """Kernel of :func:`multipliers`: ``U`` (H x n_el) the element series, ``Wb`` the base
    frequency (rad/s), ``n_steps`` the Magnus steps per base period, ``sa`` the
    :class:`~geardyn.engine.system.SystemArrays` record."""
    sa = SystemArrays(*sa)
    n = sa.M.shape[0]
    n_el = sa.W.shape[0]
    nn = 2 * n
    if not np.all(np.isfinite(U)):
        return np.full(nn, np.nan + 0j)
    # -- piece boundaries: the kink crossings of every element, on its series
    ngrid = max(64, 8 * kmax)
    n_lev = sa.kink_off[n_el]
    roots = np.empty(2 * ngrid * max(n_lev, 1) + 1)
    nr = 0
    ue = np.empty(U.shape[0])
    for e in range(n_el):
        for i in range(U.shape[0]):
            ue[i] = U[i, e]
        for q in range(sa.kink_off[e], sa.kink_off[e + 1]):
            nr = _crossings(ue, kmax, sa.kinks[q], ngrid, roots, nr)
    bounds = np.sort(roots[:nr])
    if nr == 0:
        bounds = np.zeros(1)
        nb = 1
    else:
        nb = nr
    # -- the steps: each piece [b_i, b_i+1] (cyclic) cut into steps of at most 2 pi / n_steps
    dmax = 2 * math.pi / n_steps
    total = 0
    for i in range(nb):
        lo = bounds[i]
        hi = bounds[i + 1] if i + 1 < nb else bounds[0] + 2 * math.pi
        total += max(1, int(math.ceil((hi - lo) / dmax - 1e-9)))
    t0 = np.empty(total)
    ht = np.empty(total)
    k = 0
    for i in range(nb):
        lo = bounds[i]
        hi = bounds[i + 1] if i + 1 < nb else bounds[0] + 2 * math.pi
        m = max(1, int(math.ceil((hi - lo) / dmax - 1e-9)))
        for j in range(m):
            t0[k] = lo + j * (hi - lo) / m
            ht[k] = (hi - lo) / m
            k += 1
    # -- the force-law derivatives at the two Gauss points of every step (one kernel call)
    g1 = 0.5 - math.sqrt(3.0) / 6.0
    g2 = 0.5 + math.sqrt(3.0) / 6.0
    ng = 2 * total
    uu = np.empty((n_el, ng))
    vv = np.empty((n_el, ng))
    for e in range(n_el):
        for i in range(U.shape[0]):
            ue[i] = U[i, e]
        for k in range(total):
            val, der = _series(ue, t0[k] + g1 * ht[k], kmax)
            uu[e, 2 * k], vv[e, 2 * k] = val, Wb * der
            val, der = _series(ue, t0[k] + g2 * ht[k], kmax)
            uu[e, 2 * k + 1], vv[e, 2 * k + 1] = val, Wb * der
    ff = np.empty((n_el, ng))
    fu = np.empty((n_el, ng))
    fv = np.empty((n_el, ng))
    # the laws with their kinks unrounded: inside a piece a gear's stiffness is exactly
    # 0 or k_g (a rounding of 1/sigma_g would otherwise leak into the Gauss samples next
    # to a slow crossing, at some step counts and not at others)
    forces.element_forces(sa.kinds, sa.offsets, sa.pars_sharp, uu, vv, ff, fu, fv)
    if not (np.all(np.isfinite(fu)) and np.all(np.isfinite(fv))):
        return np.full(nn, np.nan + 0j)
    # -- M^-1 K, M^-1 C, M^-1 w_e; the balancing scale s (largest stiffness of any sample)
    Minv = np.linalg.inv(sa.M)
    MK = Minv @ sa.K
    MC = Minv @ sa.C
    MW = np.empty((n_el, n))
    for e in range(n_el):
        for i in range(n):
            acc = 0.0
            for j in range(n):
                acc += Minv[i, j] * sa.W[e, j]
            MW[e, i] = acc
    P1 = np.empty((n, n))
    Q1 = np.empty((n, n))
    P2 = np.empty((n, n))
    Q2 = np.empty((n, n))
    fmax = np.zeros(n_el)
    for e in range(n_el):
        for g in range(ng):
            fmax[e] = max(fmax[e], fu[e, g])
    for i in range(n):
        for j in range(n):
            acc = MK[i, j]
            for e in range(n_el):
                acc += fmax[e] * MW[e, i] * sa.W[e, j]
            P1[i, j] = acc
    nrm = 0.0                 # ||M^-1 K_max||_inf >= its largest eigenvalue, s^2
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += abs(P1[i, j])
        nrm = max(nrm, acc)
    s = math.sqrt(max(nrm, 1e-300))
    # -- the Magnus steps
    Om = np.empty((nn, nn))
    Ex = np.empty((nn, nn))
    Phi = np.eye(nn)
    Tmp = np.empty((nn, nn))
    w1, w2, w3 = np.empty((nn, nn)), np.empty((nn, nn)), np.empty((nn, nn))
    w4, w5, w6 = np.empty((nn, nn)), np.empty((nn, nn)), np.empty((nn, nn))
    c3 = math.sqrt(3.0) / 12.0
    for k in range(total):
        h = ht[k] / Wb
        for i in range(n):
            for j in range(n):
                a1 = -MK[i, j]
                a2 = -MK[i, j]
                b1 = -MC[i, j]
                b2 = -MC[i, j]
                for e in range(n_el):
                    mw = MW[e, i] * sa.W[e, j]
                    a1 -= fu[e, 2 * k] * mw
                    a2 -= fu[e, 2 * k + 1] * mw
                    b1 -= fv[e, 2 * k] * mw
                    b2 -= fv[e, 2 * k + 1] * mw
                P1[i, j], P2[i, j] = a1 / s, a2 / s      # lower-left blocks, balanced
                Q1[i, j], Q2[i, j] = b1, b2
        # A_i = [[0, s I], [P_i, Q_i]];  [A2, A1] = [[s(P1-P2), s(Q1-Q2)],
        #                                            [Q2 P1 - Q1 P2, s(P2-P1) + Q2 Q1 - Q1 Q2]]
        hh = c3 * h * h
        for i in range(n):
            for j in range(n):
                q2p1 = 0.0
                q1p2 = 0.0
                q2q1 = 0.0
                q1q2 = 0.0
                for q in range(n):
                    q2p1 += Q2[i, q] * P1[q, j]
                    q1p2 += Q1[i, q] * P2[q, j]
                    q2q1 += Q2[i, q] * Q1[q, j]
                    q1q2 += Q1[i, q] * Q2[q, j]
                Om[i, j] = hh * s * (P1[i, j] - P2[i, j])
                Om[i, n + j] = hh * s * (Q1[i, j] - Q2[i, j]) + (0.5 * h * 2 * s if i == j else 0.0)
                Om[n + i, j] = 0.5 * h * (P1[i, j] + P2[i, j]) + hh * (q2p1 - q1p2)
                Om[n + i, n + j] = (0.5 * h * (Q1[i, j] + Q2[i, j])
                                    + hh * (s * (P2[i, j] - P1[i, j]) + q2q1 - q1q2))
        _expm(Om, Ex, w1, w2, w3, w4, w5, w6)
        _matmul(Ex, Phi, Tmp)
        Phi[:, :] = Tmp
    if not np.all(np.isfinite(Phi)):
        return np.full(nn, np.nan + 0j)
    # eigenvalues by LAPACK dgeev on the real Phi (conjugate pairs exact); the C-order
    # array is Phi^T in Fortran order, which has the same eigenvalues
    jobv = np.array([78], np.uint8)      # 'N'
    nv = np.array([nn], np.int32)
    one = np.array([1], np.int32)
    wr, wi = np.empty(nn), np.empty(nn)
    vl = np.empty(1)
    lw = np.array([8 * nn], np.int32)
    work = np.empty(8 * nn)
    info = np.zeros(1, np.int32)
    dgeev(jobv.ctypes, jobv.ctypes, nv.ctypes, Phi.ctypes, nv.ctypes, wr.ctypes, wi.ctypes,
          vl.ctypes, one.ctypes, vl.ctypes, one.ctypes, work.ctypes, lw.ctypes, info.ctypes)
    if info[0] != 0:
        return np.full(nn, np.nan + 0j)
    return wr + 1j * wi
