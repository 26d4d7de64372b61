"""Monodromy matrix and shooting (geardyn.engine.shooting): exact Floquet multipliers of linear
damped oscillators, the exact periodic orbit of a forced linear oscillator, and the
variational monodromy of the driveline against central differences of the flow map.
"""
import numpy as np
import pytest
import scipy.linalg

import geardyn
from geardyn.engine import shooting as mo
from geardyn.engine import rk
from geardyn.driveline.response import steady_state
from geardyn.engine.starts import linear_start
from geardyn.engine.system import make_system


def linear_2dof():
    M = np.diag([1.0, 0.5])
    K = np.array([[300.0, -100.0], [-100.0, 100.0]])
    C = 0.01 * K + 0.05 * M
    return make_system(M, C, K, [], harmonics=[(1.0, [2.0, 0.0], [0.0, 1.0])],
                       x_scale=[1.0, 1.0])


def first_order_matrix(s):
    n = s.n
    Minv = np.linalg.inv(s.M)
    return np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ s.K, -Minv @ s.C]])


def test_multipliers_linear_damped_oscillators():
    """Multipliers = exp(lambda T), lambda the eigenvalues of the first-order system."""
    for s, w in ((make_system([[1.0]], [[0.2]], [[40.0]], [], harmonics=[(1.0, [1.0], [0.0])]),
                  3.0),
                 (linear_2dof(), 7.0)):
        T = 2 * np.pi / w
        A = first_order_matrix(s)
        exact = np.linalg.eigvals(scipy.linalg.expm(A * T))
        m = mo.monodromy(s, w, np.zeros(2 * s.n), tol=1e-10)
        assert m.success
        assert np.allclose(m.matrix, scipy.linalg.expm(A * T), rtol=0, atol=1e-8)
        mu = m.multipliers
        lam = np.linalg.eigvals(A)
        assert np.allclose(np.sort_complex(mu), np.sort_complex(np.exp(lam * T)), atol=1e-8)
        assert np.allclose(np.sort_complex(mu), np.sort_complex(exact), atol=1e-8)


def test_periodic_orbit_of_forced_linear_oscillator():
    s = linear_2dof()
    w = 7.0
    po = mo.periodic_orbit(s, w, np.array([1.0, -1.0, 0.5, 0.0]), tol=1e-10, res_tol=1e-9)
    assert po.converged and po.stable and po.iterations <= 3
    # exact: X = (K - w^2 M + i w C)^-1 (Fc - i Fs), y(0) = [Re X, Re(i w X)]
    X = np.linalg.solve(s.K - w ** 2 * s.M + 1j * w * s.C, s.Fc[0] - 1j * s.Fs[0])
    assert np.allclose(po.y0, np.r_[X.real, (1j * w * X).real], atol=1e-8)
    # n_periods = 2 finds the same orbit, multipliers squared
    po2 = mo.periodic_orbit(s, w, po.y0 + 0.01, n_periods=2, tol=1e-10, res_tol=1e-9)
    assert po2.converged and np.allclose(po2.y0, po.y0, atol=1e-8)
    assert np.allclose(np.sort(np.abs(po2.multipliers)), np.sort(np.abs(po.multipliers) ** 2),
                       atol=1e-8)


def _fd_monodromy(s, w, y, m, tol, eps=1e-5):
    it = rk.Integrator(s, tol=tol)
    sc = rk.state_scale(s, w)
    T = 2 * np.pi / w * m
    P = np.empty((y.size, y.size))
    for j in range(y.size):
        e = np.zeros(y.size)
        e[j] = eps * sc[j]
        P[:, j] = (it.run(w, 0, T, y + e).y - it.run(w, 0, T, y - e).y) / (2 * e[j])
    return P


@pytest.fixture(scope="module")
def driveline():
    p = geardyn.paper_parameters("IV", zeta=0.013)
    return p, geardyn.Driveline(p).system()


@pytest.mark.parametrize("wbar,regime", [(0.9, "none"), (0.93, "single")])
def test_driveline_monodromy_against_finite_differences(driveline, wbar, regime):
    """Variational monodromy vs central differences of the flow map, at the periodic
    orbit without impact (0.9) and with single-sided impacts (0.93)."""
    p, s = driveline
    w = wbar * s.omega_ref
    row = steady_state(p, wbar)
    assert row["converged"] and row["regime"] == regime
    po = mo.periodic_orbit(s, w, row["state"], tol=1e-9, res_tol=1e-8)
    assert po.converged and po.residual < 1e-8
    m = mo.monodromy(s, w, po.y0, tol=1e-9)
    # the reference integrates at 1e-12: at 1e-10 the central differences of this impacting
    # orbit vary by 1e-4 - 4e-3 of |P| under a 1e-11 shift of y0 (the adaptive step
    # sequence moves), at 1e-12 by 1e-5
    P = _fd_monodromy(s, w, po.y0, 1, tol=1e-12)
    sc = rk.state_scale(s, w)
    scaled = lambda A: A / sc[:, None] * sc[None, :]  # noqa: E731
    assert np.max(np.abs(scaled(m.matrix) - scaled(P))) < 1e-3 * np.max(np.abs(scaled(P)))
    mu_fd = np.sort(np.abs(np.linalg.eigvals(P)))[::-1]
    assert np.allclose(np.abs(m.multipliers[:4]), mu_fd[:4], rtol=1e-4)
    assert po.stable


def test_driveline_orbit_no_impact_slow_mode(driveline):
    """At w_bar = 0.9 the no-impact orbit is stable; its slowest multiplier belongs to
    the 7.6 Hz mode, |mu| close to exp(-zeta w_1 T) of the linear modal damping (the
    clutch hysteresis adds a little damping)."""
    p, s = driveline
    w = 0.9 * s.omega_ref
    po = mo.periodic_orbit(s, w, linear_start(s, w), tol=1e-8)
    assert po.converged and po.stable and po.accurate
    w1 = 2 * np.pi * geardyn.Driveline(p).natural_frequencies()[0]
    lin = np.exp(-p.zeta * w1 * 2 * np.pi / w)
    mu = np.abs(po.multipliers[0])
    assert lin - 0.005 < mu < lin, (mu, lin)
    # the integration from the orbit stays on it
    it = rk.Integrator(s, tol=1e-8)
    r = it.run(w, 0, 2 * np.pi / w, po.y0)
    assert np.sqrt(np.mean(((r.y - po.y0) / rk.state_scale(s, w)) ** 2)) < 1e-6


def test_failure_is_flagged(driveline):
    p, s = driveline
    w = 0.9 * s.omega_ref
    y = linear_start(s, w) * 1.5
    po = mo.periodic_orbit(s, w, y, tol=1e-6, max_iter=1, max_relax=0)
    assert not po.converged and not po.stable
    assert po.message.startswith(("no convergence in", "line search failed")), po.message
    assert po.residual > 1e-3
    with pytest.raises(RuntimeError, match="no periodic orbit"):
        mo.periodic_orbit(s, w, y, tol=1e-6, max_iter=1, max_relax=0, raise_on_failure=True)


def test_bad_input(driveline):
    _, s = driveline
    with pytest.raises(ValueError, match="n_periods"):
        mo.periodic_orbit(s, 300.0, np.zeros(10), n_periods=0)
    with pytest.raises(ValueError, match="y0"):
        mo.periodic_orbit(s, 300.0, np.zeros(3))
    with pytest.raises(ValueError, match="^w: "):
        mo.monodromy(s, -1.0, np.zeros(10))
    # the Newton's settings, named as they were typed (not as the Newton's options)
    for kw, name in ((dict(newton_tol=0.0), "newton_tol"), (dict(res_tol=-1.0), "res_tol"),
                     (dict(max_iter=0), "max_iter"), (dict(max_relax=-1), "max_relax"),
                     (dict(max_step=float("inf")), "max_step")):
        with pytest.raises(ValueError, match=f"^{name}: "):
            mo.periodic_orbit(s, 300.0, np.zeros(10), **kw)
