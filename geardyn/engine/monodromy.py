"""Floquet multipliers of an HBM solution's linearisation, in the time domain.

A perturbation y of the HBM solution x(t) obeys the linear periodic system that Hill's
method (:mod:`geardyn.engine.hill`) solves in the harmonic basis,

    M y'' + (C + sum_e w_e w_e^T df_e/dv(t)) y' + (K + sum_e w_e w_e^T df_e/du(t)) y = 0.

Here it is integrated over one base period T_b = 2 pi eta / w, with the force-law
derivatives that the AFT samples on its nt cells (cell means at the contact kinks,
:mod:`geardyn.engine.hbm`) held constant on each cell:

    Phi = prod_j exp(A_j T_b / nt),   A_j = [[0, I], [-M^-1 K_j, -M^-1 C_j]],

with matrix exponentials, so with no step-size error. The multipliers are the 2 n
eigenvalues of Phi. Unlike Hill's method this needs no selection among copies: Phi has
exactly 2 n eigenvalues. The multipliers do not depend on where the product starts (a
cyclic shift of the factors is a similarity transform).

Why both: where the coefficients are smooth (no contact, or a contact held over the whole
period), Hill's truncated problem converges fast and the two agree (tests/engine/
test_monodromy.py). Where the mesh stiffness switches on and off within a period (an
impacting solution), the coefficients have a wide spectrum that a few harmonics cannot
resolve. Hill's verdict there can then differ from this one by orders of magnitude in
|mu| (docs/model.md, section 20; benchmarks/hill_vs_monodromy.py).
"""
from __future__ import annotations

import numpy as np
import scipy.linalg


def linearised_multipliers(sys, basis, w, fu, fv):
    """The 2 n Floquet multipliers of the linearisation along an HBM solution over its base
    period (module docstring), sorted by decreasing modulus.

    ``fu``, ``fv`` (n_el x nt) are the force-law derivative samples of the solution, as
    :func:`geardyn.engine.hbm.residual` returns them in ``aux``; ``w`` the excitation
    frequency (rad/s) of the solution."""
    fu = np.asarray(fu, dtype=float)
    fv = np.asarray(fv, dtype=float)
    n = sys.n
    if fu.shape != fv.shape or fu.ndim != 2 or fu.shape[0] != sys.n_el:
        raise ValueError(f"fu, fv: need two arrays of shape (n_el={sys.n_el}, nt), got "
                         f"{fu.shape} and {fv.shape}")
    if not (np.isfinite(w) and w > 0):
        raise ValueError(f"w: must be a positive finite frequency, got {w!r}")
    nt = fu.shape[1]
    dt = 2 * np.pi * basis.eta / w / nt
    Minv = np.linalg.inv(np.asarray(sys.M, dtype=float))
    W = np.asarray(sys.W, dtype=float)
    ww = np.einsum("ea,eb->eab", W, W)                 # w_e w_e^T
    Kt = np.asarray(sys.K, dtype=float)[None] + np.einsum("ej,eab->jab", fu, ww)
    Ct = np.asarray(sys.C, dtype=float)[None] + np.einsum("ej,eab->jab", fv, ww)
    A = np.zeros((nt, 2 * n, 2 * n))
    A[:, :n, n:] = np.eye(n)
    A[:, n:, :n] = -Minv @ Kt
    A[:, n:, n:] = -Minv @ Ct
    steps = scipy.linalg.expm(A * dt)                  # (nt, 2n, 2n), one per cell
    Phi = np.eye(2 * n)
    for S in steps:
        Phi = S @ Phi
    mu = np.linalg.eigvals(Phi)
    return mu[np.argsort(-np.abs(mu), kind="stable")]


def is_stable(mu, tol=1e-6):
    """Every multiplier inside the unit circle (|mu| < 1 + tol); False when any is not
    finite."""
    a = np.abs(np.asarray(mu))
    return bool(np.all(np.isfinite(a)) and np.max(a) < 1.0 + tol)
