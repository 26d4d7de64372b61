"""Period-doubling branch switching of HBM branches (geardyn.engine.switching).

The two-well Duffing oscillator x'' + 0.3 x' - x + x^3 = gamma cos(1.2 t), the classic
example of a period-doubling cascade as the forcing grows (Guckenheimer & Holmes,
Nonlinear Oscillations, Dynamical Systems, and Bifurcations of Vector Fields, Springer
1983, section 2.2; the orbit in the right well has period 1 at gamma = 0.20, period 2 at
0.28, period 4 at 0.29, chaos at 0.37). Checked against the time integration:

* the HBM (harmonics up to 9 w, eta = 2) continued in gamma flags "pd" between 0.20 and
  0.28; the located doubling agrees with the one of the shooting orbit (the monodromy
  multiplier through -1, by bisection in gamma) to the HBM truncation;
* the switched branch has genuine sub-harmonics, and at gamma = 0.28 its solution is the
  period-2 orbit of the time integration: Newton-shooting over 2T from its state
  converges next to it, and a settled simulation returns to the same statistics;
* that branch flags its own doubling (to period 4) between 0.28 and 0.29... 0.30.
"""
import numpy as np
import pytest

from geardyn.engine import hbm, rk, shooting
from geardyn.engine.continuation import continue_parameter
from geardyn.engine.forces import KIND_CUBIC
from geardyn.engine.switching import switch_period_doubling
from geardyn.engine.system import make_system

W = 1.2
NMAX = 9


def duffing(gamma):
    return make_system([[1.0]], [[0.3]], [[-1.0]], elements=[([1.0], KIND_CUBIC, [1.0])],
                       harmonics=[(1.0, [gamma], [0.0])], x_scale=[1.0],
                       outputs={"x": np.array([1.0])}, omega_ref=W)


@pytest.fixture(scope="module")
def period_one():
    X0 = np.zeros((2 * 2 * NMAX + 1, 1))
    X0[0] = 1.0                                  # the right well
    br = continue_parameter(duffing, 0.15, 0.40, 1.0, X0, NMAX, eta=2, param_name="gamma",
                            lam_scale=0.01)
    assert br.completed and br.reduced, br.stop_reason
    return br


def shooting_pd(lo, hi, tol=1e-7):
    """gamma where the period-1 orbit's multiplier passes -1, by bisection."""
    y = None
    def lead(g):
        nonlocal y
        sys_ = duffing(g)
        start = y if y is not None else np.array([1.0, 0.0])
        orb = shooting.periodic_orbit(sys_, W, start, tol=1e-10)
        assert orb.converged and orb.accurate
        y = orb.y0
        mu = orb.multipliers
        real = mu[np.abs(mu.imag) < 1e-9]
        return real.real.min() if real.size else 0.0
    a, b = lo, hi
    assert lead(a) > -1.0 > lead(b)
    while b - a > tol:
        m = 0.5 * (a + b)
        if lead(m) > -1.0:
            a = m
        else:
            b = m
    return 0.5 * (a + b)


def test_pd_located_and_against_shooting(period_one):
    br = period_one
    pds = [i for i, f in enumerate(br.bifurcation) if f == "pd"]
    assert len(pds) == 1
    i = pds[0]
    assert 0.20 < br.lam[i] < 0.28
    nb, info = switch_period_doubling(br, i, system_of=duffing, wbar=1.0)
    assert info["exact"] and 0.20 < info["lam"] < 0.28
    g_ns = shooting_pd(0.26, 0.27, tol=1e-6)
    print(f"HBM doubling {info['lam']:.7f}, shooting {g_ns:.7f}")
    # the HBM truncation (harmonics up to 9 w) shifts the doubling by < 1e-4
    assert abs(info["lam"] - g_ns) < 1e-4, (info["lam"], g_ns)


def test_switched_branch_is_the_period_two_orbit(period_one):
    br = period_one
    i = next(i for i, f in enumerate(br.bifurcation) if f == "pd")
    nb, info = switch_period_doubling(br, i, system_of=duffing, wbar=1.0)
    assert nb.completed, nb.stop_reason
    assert not nb.reduced and nb.basis.eta == 2 and info["side"] == "above"
    assert info["subharmonic_share"] > 1e-3
    # the new branch has sub-harmonics all along
    k = nb.basis.harmonic_of_row
    assert all(np.abs(X[k % 2 == 1]).max() > 1e-4 for X in nb.X[1:])
    # at gamma = 0.28: the period-2 orbit of the time integration
    j = int(np.argmin(np.abs(np.array(nb.lam) - 0.28)))
    g = nb.lam[j]
    sys_ = duffing(g)
    orb = shooting.periodic_orbit(sys_, W, hbm.start_state(nb.basis, nb.X[j], W), n_periods=2,
                                  tol=1e-10)
    assert orb.converged
    d = np.sqrt(np.mean((orb.y0 - hbm.start_state(nb.basis, nb.X[j], W)) ** 2))
    assert d < 1e-3, d
    assert nb.stable[j] == orb.stable
    # a period-1 orbit at the same gamma is 2T-periodic too, but far from this one
    p1 = hbm.start_state(br.basis, br.X[int(np.argmin(np.abs(np.array(br.lam) - g)))], W)
    assert np.sqrt(np.mean((orb.y0 - p1) ** 2)) > 10 * d
    # a simulation from it stays on it: period 2 and the same extremes of x
    it = rk.Integrator(sys_, tol=1e-9)
    y = orb.y0.copy()
    for _ in range(40):
        y = it.run(W, 0.0, 2 * np.pi / W, y).y
    r2 = it.run(W, 0.0, 4 * np.pi / W, y, out_rows=it.output_rows(["x"]))
    x = nb.time(j, "x")
    assert abs(r2.out_max[0] - x.max()) < 1e-3 and abs(r2.out_min[0] - x.min()) < 1e-3
    # and the period-2 branch doubles again (to period 4) just above
    pd2 = [nb.lam[j] for j, f in enumerate(nb.bifurcation) if f == "pd"]
    assert pd2 and 0.28 < pd2[0] < 0.30
