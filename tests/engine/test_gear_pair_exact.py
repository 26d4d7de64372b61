"""HBM, NS and shooting on a second system with exact solutions: the single-mesh spur gear
pair with backlash of Kahraman & Singh (1990), "Non-linear dynamics of a spur gear pair",
J. Sound Vib. 142(1):49-75, in its dimensionless form

    x'' + 2 zeta x' + f(x) = F_m + F_a cos(Omega t),   f = dead zone of total width 2b = 2

(geardyn: M = 1, C = 2 zeta, K = 0, one gear element ``gear_pars(k_g=1, b=2)`` with the
default sigma_g = inf, the unrounded law; F0 = F_m, one harmonic of order 1, w = Omega),
built from the packaged driveline description ``gear_pair.toml`` (two gears and a mesh),
which reduces to exactly that form (checked).

The oracle (:mod:`gear_pair_exact`, beside this file) matches closed-form linear segments
at the contact switches; its multipliers are the product of the segments' 2x2
exponentials (saltation matrices are the identity: f is continuous, the vector field too).
It uses no HBM, no Runge-Kutta of the engine and no shooting. Three period-1 orbits at
zeta = 0.05, F_m = 0.1, Omega = 0.8 (all stable, a complex pair |mu| = e^{-zeta T}):

* ``no impact``  F_a = 0.02: always on the drive flank, 1.046 <= x <= 1.154 (a linear
  motion: HBM with one harmonic is exact);
* ``single-sided`` F_a = 0.1: leaves the drive flank into the dead zone, 0.549 <= x <= 1.384;
* ``double-sided`` F_a = 0.5: hits the back flank, -4.409 <= x <= 4.670.

Checks:

1. the oracle itself: matching residual <= 1e-13, closed-form segments against solve_ivp
   (DOP853, rtol 1e-12) to 1e-10, transversal switches, no segment crossing a kink between
   its ends (no missed grazing), Liouville's det, the closed-form exponential against expm,
   its Fourier coefficients against an FFT of its closed-form samples;
2. HBM (``newton.solve_fixed``) for nmax = 1, 3, 7, 15, 31, 63 with N_t = 8192 AFT samples
   (so that the truncation in the harmonics, not the AFT, is measured): exact to 1e-10 on
   the linear orbit; on the impacting ones the L2 error of x(t) falls algebraically, fitted
   H^-3.4 over nmax = 7 ... 63 (x is C^2 with jumps in x''' at the switches: Fourier
   coefficients ~ k^-4, an L2 tail ~ H^-3.5), max/min of x and the first-harmonic amplitude
   to < 1e-6 at nmax = 63; with the default N_t the AFT's sampling error is the floor
   (checked against a loose bound);
3. NS: the engine's DP5 from the oracle state returns to it, period after period, to
   <= 1e-6 relative (tol 1e-10), and its tracked extrema match; the steady-state search
   (``steady.settle``) from the static contact finds the orbit (its multiplicity: a strict
   xfail on the single-sided orbit, which it reports as period 2);
4. shooting (``shooting.periodic_orbit``) from the HBM state with three harmonics converges
   to the oracle's state to <= 1e-6 relative, its multipliers to <= 1e-6;
5. the Floquet kernel on the converged HBM solutions: exact on the linear orbit; on the
   impacting ones its error falls like H^-2.9 and equals, to 1 %, the error the kernel makes
   on the oracle's own Fourier series truncated to the same harmonics (it is the series'
   truncation, through the crossing times, that limits it: 6e-6 at nmax = 63).
"""
import math
import os
import sys

import numpy as np
import pytest
import scipy.linalg

import geardyn
from geardyn.engine import floquet, forces, hbm, rk, shooting, steady
from geardyn.engine.newton import solve_fixed

_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:       # tests/engine is not a package: the oracle module beside us
    sys.path.insert(0, _HERE)
from gear_pair_exact import GearPair, exact_orbit, orbit_residual, transition  # noqa: E402

ZETA, FM, OMEGA = 0.05, 0.1, 0.8
ORBITS = {"no impact": 0.02, "single-sided": 0.1, "double-sided": 0.5}   # regime: F_a
NMAX = (1, 3, 7, 15, 31, 63)
NT = 8192                 # AFT samples per period for the convergence study


def dimensionless_system(g: GearPair):
    """The gear pair as a geardyn System written directly in its dimensionless form."""
    return geardyn.make_system([[1.0]], [[2 * g.zeta]], [[0.0]],
                               [([1.0], forces.KIND_GEAR, forces.gear_pars(k_g=1.0, b=2.0))],
                               F0=[g.Fm], harmonics=[(1.0, [g.Fa], [0.0])], omega_ref=1.0)


def gear_system(g: GearPair):
    """The gear pair every check below runs on: the packaged description
    ``geardyn/driveline/data/gear_pair.toml`` (two gears J = 2, radii 1, so m_eq = 1; a
    torque T on the pinion gives the mesh T/2; c = 2 zeta) with this orbit's loads, reduced
    by the driveline model (:func:`test_described_pair_is_the_dimensionless_form`)."""
    m = geardyn.load_driveline("gear_pair")
    m = m.at("pinion.torque", 2 * g.Fm).at("load.amplitude", 2 * g.Fa).at("mesh.c",
                                                                         2 * g.zeta)
    return m.system()


def test_described_pair_is_the_dimensionless_form():
    """The description's reduction (gauge, relative coordinate, forcing) gives exactly
    M = 1, C = 2 zeta, K = 0, the dead zone of width 2 and F_m + F_a cos(Omega t)."""
    for Fa in ORBITS.values():
        g = GearPair(ZETA, FM, Fa, OMEGA)
        a, b = gear_system(g), dimensionless_system(g)
        for k in ("M", "C", "K", "W", "pars", "F0", "Fc", "Fs", "orders", "x_scale"):
            np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=1e-15, atol=0,
                                       err_msg=k)
        assert list(a.kinds) == list(b.kinds) and a.omega_ref == b.omega_ref == 1.0


def rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


def mu_error(mu, ref):
    """Largest distance from a multiplier to its nearest in the other set (both ways),
    relative to the largest reference modulus."""
    d = np.abs(np.asarray(mu)[:, None] - np.asarray(ref)[None, :])
    return float(max(np.max(np.min(d, axis=1)), np.max(np.min(d, axis=0)))
                 / np.max(np.abs(ref)))


def series_extrema(basis, X):
    """(min, max) of the trigonometric series X (one coordinate): a 4096-sample grid, then
    Newton on its derivative."""
    tau = np.linspace(0.0, 2 * np.pi, 4096, endpoint=False)
    x = (basis.synthesis(tau) @ X)[:, 0]
    out = []
    for j in (int(np.argmin(x)), int(np.argmax(x))):
        t = np.array([tau[j]])
        for _ in range(30):
            E = basis.synthesis(t)
            step = (E @ basis.D @ X)[0, 0] / (E @ basis.D2 @ X)[0, 0]
            t = t - step
            if abs(step) < 1e-15:
                break
        out.append(float((basis.synthesis(t) @ X)[0, 0]))
    return tuple(out)


def l2_error(X, ref):
    """RMS over the period of x_HBM(t) - x(t) (Parseval, the exact series' tail included)."""
    d = X - ref[:X.size]
    return float(math.sqrt(d[0] ** 2 + 0.5 * np.sum(d[1:] ** 2) + 0.5 * np.sum(ref[X.size:] ** 2)))


@pytest.fixture(scope="module")
def orbits():
    out = {}
    for regime, Fa in ORBITS.items():
        g = GearPair(ZETA, FM, Fa, OMEGA)
        o = exact_orbit(g)
        out[regime] = dict(g=g, orbit=o, sys=gear_system(g), X=o.fourier(255),
                           extrema=o.extrema())
    return out


@pytest.fixture(scope="module")
def hbm_runs(orbits):
    """HBM at every nmax of NMAX (N_t = NT), per regime a list of (basis, X, newton
    result). Impacting orbits start from the oracle's Fourier coefficients (a guess within
    the truncation error, which Newton leaves for the HBM root; from the linear response
    it fails, the line search stalls); the no-impact orbit from the static contact
    x = 1 + F_m at rest, so that Newton finds the exact answer itself."""
    out = {}
    for regime, d in orbits.items():
        runs = []
        for nmax in NMAX:
            b = hbm.HarmonicBasis(nmax, nt=NT)
            if regime == "no impact":
                X0 = np.zeros((b.H, 1))
                X0[0, 0] = 1.0 + FM
            else:
                X0 = d["X"][:b.H].reshape(-1, 1)
            res = solve_fixed(d["sys"], b, X0, OMEGA, tol=1e-12)
            runs.append((b, res.y.reshape(b.H, 1), res))
        out[regime] = runs
    return out


# ------------------------------------------------------------------------ 1. the oracle
@pytest.mark.parametrize("regime", list(ORBITS))
def test_oracle_is_exact_and_self_consistent(orbits, regime):
    d = orbits[regime]
    o, g = d["orbit"], d["g"]
    assert o.regime == regime, o.regions
    assert o.stable                              # found by integration: it must be
    c = o.check()
    assert c["residual"] < 1e-13, c
    assert c["ivp"] < 1e-10, c                   # closed form vs DOP853 over each segment
    assert c["inside"] and c["side_margin"] > 0.04, c  # no missed grazing
    assert c["min_switch_speed"] > 0.1, c        # transversal: saltation = I holds
    assert c["det_error"] < 1e-13, c             # Liouville: det Phi = e^{-2 zeta T}
    # the closed-form exponential of each region against scipy's expm (Pade 13 with
    # scaling and squaring: measured 5e-14 apart over a period)
    for r in (1, 0, -1):
        for t in (0.3, 2.0, g.T):
            assert np.max(np.abs(transition(g, r, t) - scipy.linalg.expm(g.matrix(r) * t))) < 1e-12
    # the oracle's Fourier coefficients against an FFT of its closed-form samples
    n = 2 ** 14
    x = o.state(np.arange(n) * g.T / n)[:, 0]
    F = np.fft.rfft(x) / n
    ref = np.concatenate([[F[0].real], np.ravel(np.column_stack([2 * F[1:64].real,
                                                                 -2 * F[1:64].imag]))])
    assert np.max(np.abs(d["X"][:ref.size] - ref)) < 1e-10
    # the extrema located on the closed form bound the samples, and are reached
    lo, hi = d["extrema"]
    assert lo <= x.min() < lo + 1e-6 and hi - 1e-6 < x.max() <= hi
    # the regimes as declared
    if regime == "no impact":
        assert lo > 1.0
    elif regime == "single-sided":
        assert -1.0 < lo < 1.0 < hi
    else:
        assert lo < -1.0 and hi > 1.0


def test_oracle_orbit_equations_detect_wrong_times(orbits):
    """The matching equations are sensitive: moving one switching time by 1e-8 leaves a
    residual ~ |x'| 1e-8 far above the solved one."""
    o = orbits["double-sided"]["orbit"]
    z = np.concatenate([o.y0, o.times])
    assert np.max(np.abs(orbit_residual(o.sys, o.regions, z))) < 1e-13
    z[3] += 1e-8
    assert np.max(np.abs(orbit_residual(o.sys, o.regions, z))) > 1e-9


# ---------------------------------------------------------------- 2. HBM convergence in H
def test_hbm_exact_on_the_linear_orbit(orbits, hbm_runs):
    d = orbits["no impact"]
    lo, hi = d["extrema"]
    for b, X, res in hbm_runs["no impact"]:
        assert res.converged and res.iterations >= 1, (res.reason, res.iterations)
        assert np.max(np.abs(X[:, 0] - d["X"][:b.H])) < 1e-10, b.nmax
        mn, mx = series_extrema(b, X)
        assert abs(mn - lo) < 1e-10 and abs(mx - hi) < 1e-10
        mu = floquet.multipliers(d["sys"], b, X, OMEGA)
        assert mu_error(mu, d["orbit"].multipliers) < 1e-10


def hbm_errors(d, runs):
    """Per nmax: L2 error of x(t), max(|d max x|, |d min x|), error of the first-harmonic
    amplitude, relative multiplier error (Floquet kernel)."""
    lo, hi = d["extrema"]
    a1 = math.hypot(d["X"][1], d["X"][2])
    rows = []
    for b, X, res in runs:
        assert res.converged, (b.nmax, res.reason)
        mn, mx = series_extrema(b, X)
        mu = floquet.multipliers(d["sys"], b, X, OMEGA)
        rows.append((l2_error(X[:, 0], d["X"]), max(abs(mn - lo), abs(mx - hi)),
                     abs(math.hypot(X[1, 0], X[2, 0]) - a1), mu_error(mu, d["orbit"].multipliers)))
    return np.array(rows)


@pytest.mark.parametrize("regime", ["single-sided", "double-sided"])
def test_hbm_converges_in_harmonics(orbits, hbm_runs, regime):
    """Measured (N_t = 8192), nmax = 1, 3, 7, 15, 31, 63:
    single-sided L2 3.1e-2 7.8e-4 6.3e-5 5.2e-6 4.5e-7 3.9e-8, extrema 4.0e-2 1.6e-3 6.9e-5
    5.3e-6 2.1e-7 2.8e-8, mu 7.7e-1 3.0e-2 3.3e-3 3.9e-4 4.8e-5 5.8e-6;
    double-sided L2 6.0e-2 9.8e-3 8.0e-4 8.2e-5 7.2e-6 5.0e-7, extrema 7.8e-2 1.4e-2 1.2e-3
    5.6e-5 5.9e-6 1.9e-7, mu 8.4e-2 2.2e-2 1.6e-3 2.9e-4 3.1e-5 3.2e-6; fitted rates over
    nmax >= 7: L2 -3.4, extrema -3.6 / -3.9, mu -2.9 / -2.8."""
    e = hbm_errors(orbits[regime], hbm_runs[regime])
    l2, ext, amp, mu = e.T
    # the L2 error falls at every refinement, at least 4x per step (measured 8 - 40x)
    assert np.all(l2[1:] < 0.25 * l2[:-1]), l2
    # algebraic rate (fitted over nmax >= 7; measured -3.36 both)
    H = np.array(NMAX, dtype=float)
    rate = np.polyfit(np.log(H[2:]), np.log(l2[2:]), 1)[0]
    assert -4.5 < rate < -3.0, rate
    # the finest: extrema and first harmonic to < 1e-6 (of the half backlash b = 1)
    assert ext[-1] < 1e-6 and amp[-1] < 1e-6, (ext, amp)
    assert ext[-1] < 1e-4 * ext[0] and amp[-1] < 1e-4 * amp[0]
    # Floquet kernel on the HBM solution: falls like H^-3, 1e-5 at nmax = 63
    assert np.all(mu[2:] < 0.5 * mu[1:-1]), mu
    mrate = np.polyfit(np.log(H[2:]), np.log(mu[2:]), 1)[0]
    assert -4.0 < mrate < -2.5, mrate
    assert mu[-1] < 1e-5, mu


@pytest.mark.parametrize("regime", ["single-sided", "double-sided"])
def test_floquet_error_is_the_series_truncation(orbits, hbm_runs, regime):
    """The kernel's multipliers on the HBM solution are as far from the oracle's as those
    it gives for the oracle's exact Fourier series truncated to the same harmonics (within
    1 % at nmax >= 15; allowed 10 %): the limit is the crossing times of a truncated
    series, not the HBM."""
    d = orbits[regime]
    ref = d["orbit"].multipliers
    for b, X, _ in hbm_runs[regime][3:]:
        exact_series = d["X"][:b.H].reshape(-1, 1)
        e_series = mu_error(floquet.multipliers(d["sys"], b, exact_series, OMEGA), ref)
        e_hbm = mu_error(floquet.multipliers(d["sys"], b, X, OMEGA), ref)
        assert e_hbm < 1.1 * e_series, (b.nmax, e_hbm, e_series)
        # Liouville holds for the kernel's product too
        assert abs(np.prod(floquet.multipliers(d["sys"], b, X, OMEGA))
                   - math.exp(-2 * ZETA * d["g"].T)) < 1e-12


@pytest.mark.parametrize("regime", ["single-sided", "double-sided"])
def test_hbm_default_samples(orbits, regime):
    """With the default N_t (512 at nmax = 31) the AFT's sampling error is the floor:
    measured L2 1.6e-6 (single-sided) and 2.0e-5 (double-sided) against 4.5e-7 and 7.2e-6
    at N_t = 8192; nmax = 23 (also 512 samples) gives nearly the same, 2.1e-6 and 2.2e-5.
    Bounded here."""
    d = orbits[regime]
    b = hbm.HarmonicBasis(31)
    res = solve_fixed(d["sys"], b, d["X"][:b.H].reshape(-1, 1), OMEGA, tol=1e-12)
    assert res.converged, res.reason
    X = res.y.reshape(b.H, 1)
    assert l2_error(X[:, 0], d["X"]) < 1e-4
    mn, mx = series_extrema(b, X)
    lo, hi = d["extrema"]
    assert max(abs(mn - lo), abs(mx - hi)) < 1e-4


# ------------------------------------------------------------------------------- 3. NS
@pytest.mark.parametrize("regime", list(ORBITS))
def test_ns_returns_to_the_exact_orbit(orbits, regime):
    """DP5 at tol 1e-10 from the oracle state over 5 periods: back on it at every period
    to <= 1e-6 relative (measured <= 2e-8; 1e-10 without impacts: DP5 has no event
    location, its error at the kinks is ~100 tol), extrema of x to 1e-6."""
    d = orbits[regime]
    o, s, T = d["orbit"], d["sys"], d["g"].T
    it = rk.Integrator(s, tol=1e-10)
    r = it.run(OMEGA, 0.0, 5 * T, o.y0, t_eval=T * np.arange(1, 6), out_rows=np.array([[1.0, 0.0]]))
    assert r.success, r.message
    errs = [rel(y, o.y0) for y in r.y_eval]
    assert max(errs) <= 1e-6, errs
    # the state in the middle of a period too (dense output against the closed form)
    r2 = it.run(OMEGA, 0.0, T, o.y0, t_eval=np.linspace(0, T, 9)[1:-1])
    assert max(rel(y, yo) for y, yo in zip(r2.y_eval, o.state(np.linspace(0, T, 9)[1:-1]))) < 1e-6
    lo, hi = d["extrema"]
    assert abs(r.out_min[0] - lo) < 1e-6 and abs(r.out_max[0] - hi) < 1e-6


@pytest.fixture(scope="module")
def settled(orbits):
    """steady.settle (tol 1e-10) from the static contact (x = 1 + F_m at rest), per regime."""
    out = {}
    for regime, d in orbits.items():
        it = rk.Integrator(d["sys"], tol=1e-10)
        out[regime] = steady.settle(it, OMEGA, np.array([1.0 + FM, 0.0]), None,
                                    steady.SteadyOptions(tol=1e-10), np.array([[1.0, 0.0]]), 1.0)
    return out


@pytest.mark.parametrize("regime", list(ORBITS))
def test_steady_state_search_finds_the_exact_orbit(orbits, settled, regime):
    """The state, the recorded max/min of x (to 1e-6) and the multipliers of the map over
    the reported multiplicity m (to 1e-5: settle's are a loose monodromy's)."""
    d, res = orbits[regime], settled[regime]
    o = d["orbit"]
    assert res.converged and res.motion == "periodic", res.message
    assert rel(res.y, o.y0) < 1e-6
    mn, mx, _ = res.output_stats()
    lo, hi = d["extrema"]
    assert abs(mn - lo) < 1e-6 and abs(mx - hi) < 1e-6
    m = res.multiplicity
    assert mu_error(res.multipliers, o.multipliers ** m) < 1e-5


@pytest.mark.parametrize("regime", [
    "no impact",
    pytest.param("single-sided", marks=pytest.mark.xfail(
        strict=True, reason="steady.settle reports multiplicity 2 for this period-1 orbit "
        "(mu = -0.52 +- 0.43i): its acceleration shoots with m = 2 first (smallest d_m m), "
        "lands on the period-1 orbit and never reduces m; after the jump d_1 stays at "
        "1-1.6e-8, just above ss_tol = 100 tol (DP5 across the kinks without event "
        "location), while d_2 is below"))])
def test_steady_state_search_period_one(settled, regime):
    """The multiplicity of a period-1 orbit is 1. (The double-sided orbit is left out: it
    gets 1 here, but 2 with the backlash changed by 1e-5 - the same defect, by chance
    hidden at these numbers.)"""
    res = settled[regime]
    assert res.converged and res.multiplicity == 1, (res.multiplicity, res.message)


def test_steady_state_exponent_is_over_the_multipliers_own_period():
    """The single-sided orbit at Omega = 1.4 (period 1): settle's acceleration shoots it as
    a fixed point of P_1 but, DP5's noise across the kinks being near ss_tol there, detects
    multiplicity 4 (the defect of the strict xfail above). Its Lyapunov exponent is
    ln|mu| / T all the same - the multipliers are P_1's - against the oracle's to 1e-4
    (it was divided by 4 T)."""
    W = np.arange(1.2, 2.6, 0.1)[2]              # 1.4000000000000001, where it was seen
    g = GearPair(ZETA, FM, 0.1, W)
    o = exact_orbit(g)
    it = rk.Integrator(gear_system(g), tol=1e-10)
    res = steady.settle(it, W, np.array([1.0 + FM, 0.0]), None,
                        steady.SteadyOptions(tol=1e-10), np.array([[1.0, 0.0]]), 1.0)
    assert res.converged and res.orbit is not None and res.orbit.n_periods == 1
    exact = math.log(np.max(np.abs(o.multipliers))) / g.T
    assert res.lyapunov.source == "floquet" and res.lyapunov.periods == 1
    assert abs(res.lyapunov.value - exact) < 1e-4 * abs(exact), (res.lyapunov, exact,
                                                                 res.multiplicity)


# ------------------------------------------------------------------------- 4. shooting
@pytest.mark.parametrize("regime", list(ORBITS))
def test_shooting_converges_to_the_exact_orbit(orbits, regime):
    """periodic_orbit (tol 1e-10) from the HBM state with three harmonics (N_t default;
    moved by 0.01 on the linear orbit, where it is exact):
    state and multipliers to <= 1e-6 relative (measured <= 6e-10 and <= 4e-8)."""
    d = orbits[regime]
    o, s = d["orbit"], d["sys"]
    b = hbm.HarmonicBasis(3)
    res = solve_fixed(s, b, d["X"][:b.H].reshape(-1, 1), OMEGA, tol=1e-12)
    assert res.converged, res.reason
    y_start = hbm.start_state(b, res.y.reshape(b.H, 1), OMEGA)
    if regime == "no impact":
        y_start = y_start + 0.01                # HBM is exact there: start off the orbit
    assert rel(y_start, o.y0) > 1e-4            # a real start, not the answer
    po = shooting.periodic_orbit(s, OMEGA, y_start, tol=1e-10)
    assert po.converged and po.accurate, po.message
    assert rel(po.y0, o.y0) <= 1e-6, rel(po.y0, o.y0)
    assert mu_error(po.multipliers, o.multipliers) <= 1e-6, (po.multipliers, o.multipliers)
    assert po.stable == o.stable
