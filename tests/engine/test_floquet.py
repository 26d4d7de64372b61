"""The converged Floquet multipliers of an HBM solution's linearisation
(geardyn.engine.floquet: kink crossings as piece boundaries, fourth-order Magnus steps)
against exact multipliers, an exact piecewise oracle, a tight time integration, Hill's
method and the shooting orbit; its convergence in the step count on the paper's response.

1. A damped linear 3-DOF system (a zero cubic element, so the kernel runs its element
   path): constant coefficients, so the multipliers are exactly exp(lambda T_b) of the
   exact exponents, for eta = 1, 2, 3. Checks the exponential (Pade 13 with scaling and
   squaring), the balancing of the first-order form and the base period, to 1e-9.
2. An exact oracle for the piecewise part: one mass on a gear dead zone (sharp kinks, and
   sigma_g = 1e10 where sigma_g b >= 1e4) along a PRESCRIBED series u = a0 + a1 cos(tau -
   phi), not a solution (the linearisation along any series is defined). Its stiffness is
   k + k_g while |u| > b/2, k otherwise: piecewise constant with contact intervals in
   closed form (arccos), so the exact monodromy is a product of scipy expm over them.
   Single- and double-sided contact, eta = 1 and 2, and two grazing contacts (0.09 and
   0.009 rad long, between two of the kernel's grid samples: found only by its extremum
   check). Agreement to 1e-8 means the crossings are located to far better than any grid:
   the oracle itself moves by more than 10x that tolerance when its boundaries move by
   1e-7 rad (checked).
3. Smooth time variation: a 2-DOF system with a cubic element along u = a cos tau, a
   Mathieu-type equation. Reference: DOP853 (rtol = atol = 1e-12) on the 2n x 2n
   variational system. The Magnus method's observed order between steps s and 2s must
   exceed 3.5 (fourth order: error ratio 16), and at 1024 steps it agrees to 1e-8.
4. The paper's driveline (Case IV, zeta = 0.013), harmonics up to 6 w at w_bar = 0.83, far
   from contact: the multipliers agree with Hill's to 1e-4 and with those of the shooting
   orbit started on the HBM state to 1e-3; both call it stable.
5. The response 0.80 -> 1.00 (6 w, eta = 2): on impacting points (an element series crosses
   a kink, counted on a dense grid here) and non-impacting ones, |mu|max at the default 64
   steps is within 1e-3 of 512 steps, and the verdict at 64 steps equals that at 512 at every
   point of the branch. Where nothing impacts and Hill calls a point stable, Floquet agrees.
   Hill-stable impacting points whose converged |mu| exceeds 10 exist (docs/model.md,
   section 20): Hill's centroid selection calls strongly unstable linearisations stable.
6. Bad input is named: w <= 0 ("w:"), steps < 4 or a bool ("steps:").
7. A gear law with sigma_g = 1e10 (registered with sharp kinks) whose contact penetrates
   only 100 / sigma_g: the crossing is slow, and the Gauss samples next to it would fall
   inside the tanh rounding; the kernel samples the law unrounded between its kinks
   (``Law.sharp``), so the multipliers converge in the steps (they moved by 4e-4 between
   64 and 4096 steps when the rounded law was sampled).
"""
import math

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

import geardyn
from geardyn.engine import floquet, forces, hbm, hill, shooting
from geardyn.engine.continuation import solve_and_continue

from test_hill import exact_exponents, hbm_state, match_error, modal_linear_system


def rel_error(mu, ref):
    """match_error relative to the largest reference modulus."""
    return match_error(mu, ref) / np.max(np.abs(ref))


# ------------------------------------------------------------ 1. linear, exact exponents
@pytest.mark.parametrize("eta", [1, 2, 3])
def test_linear_system_exact_multipliers(eta):
    sys = modal_linear_system(zero_element=True)
    basis = hbm.HarmonicBasis(4, eta)
    w = 1.7
    Tb = 2 * np.pi * eta / w
    X = np.zeros((basis.H, sys.n))
    mu = floquet.multipliers(sys, basis, X, w)
    exact = np.exp(exact_exponents() * Tb)
    assert mu.shape == (2 * sys.n,)
    assert np.all(np.diff(np.abs(mu)) <= 1e-15)            # sorted by decreasing modulus
    assert rel_error(mu, exact) < 1e-9
    # exponents: the principal log over T_b, giving the multipliers back
    lam = floquet.exponents(sys, basis, X, w)
    assert np.all(np.diff(lam.real) <= 0)
    assert rel_error(np.exp(lam * Tb), exact) < 1e-9
    assert floquet.is_stable(mu)


# ------------------------------------------------------- 2. exact piecewise oracle (gear)
C1, K1, KG1 = 0.05, 1.0, 40.0          # y'' + c y' + (k + k_g [|u| > b/2]) y = 0
B1 = 0.4


def contact_intervals(a0, a1, phi, b, widen=0.0):
    """Phases (start, end) where |a0 + a1 cos(tau - phi)| > b/2 (a1 > 0), each widened by
    ``widen`` at both ends."""
    hb, out = 0.5 * b, []
    if a0 + a1 > hb:                                      # u > b/2 around tau = phi
        th = math.acos((hb - a0) / a1) + widen
        out.append((phi - th, phi + th))
    if a0 - a1 < -hb:                                     # u < -b/2 around tau = phi + pi
        th = math.acos((-hb - a0) / a1) - widen
        out.append((phi + th, phi + 2 * math.pi - th))
    return out


def dead_zone_monodromy(a0, a1, phi, b, W, widen=0.0):
    """Exact multipliers: the product of expm of the constant pieces over one base period
    2 pi / W, the pieces cut at the closed-form contact boundaries."""
    iv = contact_intervals(a0, a1, phi, b, widen)
    cuts = sorted({0.0, 2 * math.pi, *(t % (2 * math.pi) for ab in iv for t in ab)})
    Phi = np.eye(2)
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        mid = 0.5 * (lo + hi)
        inside = any(((mid - s) % (2 * math.pi)) < e - s for s, e in iv)
        A = np.array([[0.0, 1.0], [-(K1 + (KG1 if inside else 0.0)), -C1]])
        Phi = scipy.linalg.expm(A * (hi - lo) / W) @ Phi
    return np.linalg.eigvals(Phi)


CASES = {   # name: (a0, a1, phi, eta, sigma_g, expected number of contact intervals)
    "single-sided": (0.3, 0.4, 0.0, 1, math.inf, 1),
    "double-sided": (0.05, 0.5, 0.3, 1, math.inf, 2),
    "double-sided, eta=2": (0.05, 0.5, 0.3, 2, math.inf, 2),
    "double-sided, sigma_g=1e10": (0.05, 0.5, 0.3, 1, 1e10, 2),
    # peak at half a grid cell (pi/64): the contact lies between two of the 64 samples
    "grazing 0.09 rad": (0.1, 0.1001, math.pi / 64, 1, math.inf, 1),
    "grazing 0.009 rad": (0.1, 0.100001, math.pi / 64, 1, math.inf, 1),
}


@pytest.mark.parametrize("case", list(CASES))
def test_gear_dead_zone_against_exact_piecewise_monodromy(case):
    a0, a1, phi, eta, sigma, n_iv = CASES[case]
    par = forces.gear_pars(k_g=KG1, b=B1, sigma_g=sigma)
    sys = geardyn.make_system([[1.0]], [[C1]], [[K1]], [([1.0], forces.KIND_GEAR, par)])
    assert sys.arrays.kinks.size == 2                      # registered as sharp
    basis = hbm.HarmonicBasis(1, eta)
    X = np.zeros((basis.H, 1))
    X[0, 0] = a0
    X[1, 0], X[2, 0] = a1 * math.cos(phi), a1 * math.sin(phi)   # a1 cos(tau - phi)
    w = 0.7
    iv = contact_intervals(a0, a1, phi, B1)
    assert len(iv) == n_iv
    if case.startswith("grazing"):
        grid = 2 * math.pi / 64
        assert iv[0][0] > 0 and iv[0][1] < grid            # no grid sample in contact
    exact = dead_zone_monodromy(a0, a1, phi, B1, w / eta)
    mu = floquet.multipliers(sys, basis, X, w)
    assert mu.shape == (2,)
    assert rel_error(mu, exact) < 1e-8, (mu, exact)
    # Liouville: det Phi = exp(-c T_b)
    assert abs(np.prod(mu) - np.exp(-C1 * 2 * np.pi * eta / w)) < 1e-10
    # the oracle resolves boundary errors far below any grid
    moved = dead_zone_monodromy(a0, a1, phi, B1, w / eta, widen=1e-7)
    assert rel_error(moved, exact) > 10 * 1e-8


# ----------------------------------------------- 3. smooth time variation: Magnus order
def test_cubic_mathieu_type_magnus_fourth_order():
    M = np.diag([1.0, 0.5])
    K = np.array([[1.5, -0.5], [-0.5, 0.5]])
    C = 0.02 * K + 0.01 * M
    k3, a, w = 2.0, 0.8, 1.1
    el = np.array([1.0, -1.0])
    sys = geardyn.make_system(M, C, K, [(el, forces.KIND_CUBIC, forces.cubic_pars(k3=k3))])
    basis = hbm.HarmonicBasis(1, 1)
    X = np.zeros((basis.H, 2))
    X[1] = [a, 0.0]                                        # u = w_e . x = a cos tau
    n = 2
    Minv = np.linalg.inv(M)
    ww = np.outer(el, el)

    def f(t, y):
        u = a * np.cos(w * t)
        A = np.block([[np.zeros((n, n)), np.eye(n)],
                      [-Minv @ (K + 3 * k3 * u * u * ww), -Minv @ C]])
        return (A @ y.reshape(2 * n, 2 * n)).ravel()
    s = solve_ivp(f, (0.0, 2 * np.pi / w), np.eye(2 * n).ravel(), method="DOP853",
                  rtol=1e-12, atol=1e-12)
    assert s.success
    ref = np.linalg.eigvals(s.y[:, -1].reshape(2 * n, 2 * n))
    err = {st: rel_error(floquet.multipliers(sys, basis, X, w, steps=st), ref)
           for st in (32, 64, 128, 1024)}
    for st in (32, 64):
        order = math.log2(err[st] / err[2 * st])
        assert order > 3.5, (st, err)
    assert err[32] > 1e-5                 # the error measured is the method's, not noise
    assert err[1024] < 1e-8, err


# ---------------------------------------------------------------- 4. paper's driveline
@pytest.fixture(scope="module")
def driveline():
    return geardyn.Driveline(geardyn.paper_parameters(case="IV", zeta=0.013)).system()


def by_modulus(mu):
    mu = np.asarray(mu)
    return mu[np.lexsort((mu.imag, -np.abs(mu)))]


def test_driveline_without_contact_against_hill_and_shooting(driveline):
    sys = driveline
    br = solve_and_continue(sys, 0.83, 0.831, nmax=6, eta=2, stability=False)
    basis, X, w = br.basis, br.X[0], br.w[0]
    _, J, _, (fu, fv) = hbm.residual(sys, basis, X, w)
    mu = floquet.multipliers(sys, basis, X, w)
    mu_h = by_modulus(hill.multipliers(hill.floquet_exponents(sys, basis, w, J, fv), w,
                                       basis.eta))
    orb = shooting.periodic_orbit(sys, w, hbm_state(basis, X, w), tol=1e-8, max_iter=30)
    assert orb.converged and orb.accurate, orb.message
    mu_o = by_modulus(orb.multipliers)
    assert match_error(mu[:4], mu_h[:4]) < 1e-4, (mu[:4], mu_h[:4])
    assert match_error(mu[:4], mu_o[:4]) < 1e-3, (mu[:4], mu_o[:4])
    assert floquet.is_stable(mu) and orb.stable


# ------------------------------------------- 5. convergence along the impacting response
@pytest.fixture(scope="module")
def response(driveline):
    """The 6 w response with, per point: kink crossings of the element series (dense grid),
    Hill's verdict and largest |mu|, Floquet |mu|max at 64 and 512 steps."""
    sys = driveline
    br = solve_and_continue(sys, 0.80, 1.00, nmax=6, eta=2, stability=False)
    assert br.completed, br.stop_reason
    basis = br.basis
    Fhat = basis.forcing(sys)
    E = basis.synthesis(np.linspace(0.0, 2 * np.pi, 4096, endpoint=False))
    sa = sys.arrays
    out = {k: [] for k in ("crossings", "hill_stable", "hill_mu", "mu64", "mu512",
                           "stable64", "stable512")}
    for i in range(len(br)):
        u = E @ (br.X[i] @ sys.W.T)
        nc = 0
        for e in range(sys.n_el):
            for q in range(sa.kink_off[e], sa.kink_off[e + 1]):
                g = np.sign(u[:, e] - sa.kinks[q])
                nc += int(np.sum(g != np.roll(g, 1)))
        out["crossings"].append(nc)
        _, J, _, (fu, fv) = hbm.residual(sys, basis, br.X[i], br.w[i], Fhat)
        ex = hill.floquet_exponents(sys, basis, br.w[i], J, fv)
        out["hill_stable"].append(hill.is_stable(ex, br.w[i], basis.eta))
        out["hill_mu"].append(np.max(np.abs(hill.multipliers(ex, br.w[i], basis.eta))))
        for st in (64, 512):
            mu = floquet.multipliers(sys, basis, br.X[i], br.w[i], steps=st)
            out[f"mu{st}"].append(abs(mu[0]))
            out[f"stable{st}"].append(floquet.is_stable(mu))
    r = {k: np.array(v) for k, v in out.items()}
    r["lam"] = np.array(br.lam)
    r["impacting"] = r["crossings"] > 0
    return r


def test_default_steps_converged_on_impacting_and_free_points(response):
    r = response
    rel = np.abs(r["mu64"] / r["mu512"] - 1)
    impacting = np.flatnonzero(r["impacting"] & (r["lam"] > 0.88) & (r["lam"] < 0.92)
                               & (r["mu512"] > 10))
    free = np.flatnonzero(~r["impacting"])
    assert impacting.size >= 20 and free.size >= 20
    for pool in (impacting, free):
        pick = pool[np.linspace(0, pool.size - 1, 5).round().astype(int)]
        assert np.all(rel[pick] < 1e-3), (r["lam"][pick], r["mu512"][pick], rel[pick])
    # the free points include the unstable middle branch (a real multiplier > 1 past the fold)
    assert np.any(~r["stable512"][free]) and np.any(r["stable512"][free])
    # the verdict does not change with the steps anywhere on the branch
    assert np.array_equal(r["stable64"], r["stable512"])


def test_hill_stable_impacting_points_are_unstable(response):
    r = response
    hs, imp = r["hill_stable"], r["impacting"]
    # where nothing impacts, Hill and Floquet agree: verdict and leading |mu|
    free = hs & ~imp
    assert np.sum(free) >= 30
    assert np.all(r["stable512"][free])
    assert np.max(np.abs(r["hill_mu"][free] - r["mu512"][free])) < 1e-3
    # where the gear impacts, Hill calls points stable whose converged |mu| exceeds 10
    bad = hs & imp & (r["mu512"] > 10.0)
    assert np.sum(bad) >= 10, np.sort(r["mu512"][hs & imp])[-12:]
    assert np.all(np.abs(r["mu64"][bad] / r["mu512"][bad] - 1) < 1e-2)


# ------------------------------------------------------------------------- 6. bad input
def test_bad_input_is_named():
    sys = modal_linear_system(zero_element=True)
    basis = hbm.HarmonicBasis(2, 1)
    X = np.zeros((basis.H, sys.n))
    for w in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="w:"):
            floquet.multipliers(sys, basis, X, w)
    for st in (2, True, 64.0, 3):
        with pytest.raises(ValueError, match="steps:"):
            floquet.multipliers(sys, basis, X, 1.0, steps=st)
    assert floquet.multipliers(sys, basis, X, 1.0, steps=4).shape == (6,)


# ------------------------------------------------ 7. a slow crossing of a rounded kink
def test_finite_sigma_slow_crossing_converges_in_steps():
    b, kg, sigma = 1e-4, 1e4, 1e10                        # sigma_g b = 1e6: sharp kinks
    par = forces.gear_pars(k_g=kg, b=b, sigma_g=sigma)
    sys = geardyn.make_system([[1.0]], [[0.05]], [[1.0]], [([1.0], forces.KIND_GEAR, par)])
    assert sys.arrays.kinks.size == 2
    basis = hbm.HarmonicBasis(1, 1)
    X = np.zeros((basis.H, 1))
    X[1, 0] = 0.5 * b + 100.0 / sigma                     # u = (b/2 + 1e-8) cos tau
    mu = {st: floquet.multipliers(sys, basis, X, 1.0, steps=st) for st in (64, 4096)}
    assert rel_error(mu[64], mu[4096]) < 1e-6, mu
