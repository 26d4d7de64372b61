"""The time-domain monodromy of an HBM solution's linearisation
(geardyn.engine.monodromy.linearised_multipliers) against exact multipliers, Hill's method
and the periodic orbit found by shooting; and where it disagrees with Hill.

1. A damped linear 3-DOF system (no contact): the multipliers are exp(lambda T_b) of its
   exact exponents, for several eta.
2. The paper's driveline (Case IV, zeta = 0.013), HBM with harmonics up to 6 w at
   w_bar = 0.83, far from any contact: the multipliers agree with Hill's and with those of
   the time-integration periodic orbit started on the HBM state (shooting).
3. On the impacting part of the same branch, some points that Hill's centroid selection
   calls stable have a linearisation with a multiplier of modulus > 10
   (docs/model.md, section 20; benchmarks/hill_vs_monodromy.py measured 76 such points of
   272, |mu| up to 4.5e4).
"""
import numpy as np
import pytest

import geardyn
from geardyn.engine import hbm, hill, monodromy, shooting
from geardyn.engine.continuation import solve_and_continue

from test_hill import exact_exponents, hbm_state, match_error, modal_linear_system


def by_modulus(mu):
    mu = np.asarray(mu)
    return mu[np.lexsort((mu.imag, -np.abs(mu)))]


@pytest.mark.parametrize("eta", [1, 2, 3])
def test_linear_system_exact_multipliers(eta):
    sys = modal_linear_system(zero_element=True)
    basis = hbm.HarmonicBasis(4, eta)
    w = 1.7
    _, _, _, (fu, fv) = hbm.residual(sys, basis, np.zeros((basis.H, sys.n)), w)
    mu = monodromy.linearised_multipliers(sys, basis, w, fu, fv)
    exact = np.exp(exact_exponents() * 2 * np.pi * eta / w)
    assert mu.shape == (2 * sys.n,)
    assert match_error(mu, exact) < 1e-9 * np.max(np.abs(exact))


@pytest.fixture(scope="module")
def driveline():
    return geardyn.Driveline(geardyn.paper_parameters(case="IV", zeta=0.013)).system()


def test_driveline_without_contact_against_hill_and_shooting(driveline):
    sys = driveline
    br = solve_and_continue(sys, 0.83, 0.831, nmax=6, eta=2)
    basis, X, w = br.basis, br.X[0], br.w[0]
    _, J, _, (fu, fv) = hbm.residual(sys, basis, X, w)
    mu = monodromy.linearised_multipliers(sys, basis, w, fu, fv)
    mu_h = by_modulus(hill.multipliers(hill.floquet_exponents(sys, basis, w, J, fv), w,
                                       basis.eta))
    orb = shooting.periodic_orbit(sys, w, hbm_state(basis, X, w), tol=1e-8, max_iter=30)
    assert orb.converged and orb.accurate, orb.message
    mu_o = by_modulus(orb.multipliers)
    assert match_error(mu[:4], mu_h[:4]) < 1e-4, (mu[:4], mu_h[:4])
    assert match_error(mu[:4], mu_o[:4]) < 1e-3, (mu[:4], mu_o[:4])
    assert monodromy.is_stable(mu) and orb.stable


def test_impacting_points_hill_calls_stable_whose_linearisation_is_not(driveline):
    br = solve_and_continue(driveline, 0.80, 1.00, nmax=6, eta=2)
    assert br.completed, br.stop_reason
    Fhat = br.basis.forcing(driveline)
    largest = []
    for i in np.flatnonzero(np.array(br.stable, dtype=bool)):
        _, _, _, (fu, fv) = hbm.residual(driveline, br.basis, br.X[i], br.w[i], Fhat,
                                         jacobian=False)
        mu = monodromy.linearised_multipliers(driveline, br.basis, br.w[i], fu, fv)
        largest.append(abs(mu[0]))
    largest = np.array(largest)
    assert np.sum(largest > 10.0) >= 10, np.sort(largest)[-12:]
    # ... while the rest of the Hill-stable points (no contact) agree with Hill
    assert np.sum(largest < 1.0) >= 30


def test_bad_input_is_named(driveline):
    basis = hbm.HarmonicBasis(3, 1)
    ok = np.zeros((driveline.n_el, basis.nt))
    with pytest.raises(ValueError, match="fu, fv"):
        monodromy.linearised_multipliers(driveline, basis, 300.0, ok, ok[:, :-1])
    with pytest.raises(ValueError, match="w:"):
        monodromy.linearised_multipliers(driveline, basis, -1.0, ok, ok)
