"""Pseudo-arclength continuation (geardyn.engine.continuation) on problems with known answers.

* Duffing x'' + c x' + x + g x^3 = F cos wt with N_max = 1: the HB relation
  a^2 [(1 - w^2 + 3/4 g a^2)^2 + (c w)^2] = F^2 holds at every point, the folds are where
  the cubic in a^2 has a double root (discriminant zero), and Hill's unstable stretch is
  exactly the middle branch between them.
* More harmonics: the HBM orbit against the time-integration periodic orbit (shooting)
  converges as N_max grows.
* A forced asymmetric Duffing with a period doubling: the continuation's "pd" flags, the
  HBM/Hill PD frequencies and the NS multipliers crossing -1 at the same frequencies.
* continue_parameter: the forcing amplitude as parameter (folds in F against the
  discriminant) and the driveline's zeta against a direct fixed-parameter solve.
* The eta = 2 sub-harmonic-free reduction against the full eta = 2 computation.
"""
import dataclasses

import numpy as np
import pytest
import scipy.optimize

import geardyn
from geardyn.engine import forces, hbm, hill, rk, shooting
from geardyn.engine.continuation import continue_parameter, solve_and_continue
from geardyn.engine.newton import newton, tangent
from geardyn.engine.starts import linear_guess, static_equilibrium

C, G, F = 0.05, 0.3, 0.3


def duffing(c=C, g=G, F=F, F0=0.0):
    return geardyn.make_system([[1.0]], [[c]], [[1.0]], [([1.0], forces.KIND_CUBIC, [g])],
                               F0=[F0], harmonics=[(1.0, [F], [0.0])])


def cubic_coefficients(w, c=C, g=G, F=F):
    """a A^3 + b A^2 + k A + d = 0 for A = a^2 (one-harmonic HB of the Duffing)."""
    Om = w * w
    return 9 * g * g / 16, 1.5 * g * (1 - Om), (1 - Om) ** 2 + (c * w) ** 2, -F * F


def discriminant(a, b, k, d):
    return 18 * a * b * k * d - 4 * b ** 3 * d + b * b * k * k - 4 * a * k ** 3 - 27 * a * a * d * d


def analytic_frequency_folds(lo=0.5, hi=2.5):
    f = lambda w: discriminant(*cubic_coefficients(w))      # noqa: E731
    grid = np.linspace(lo, hi, 4001)
    v = f(grid)
    return [scipy.optimize.brentq(f, grid[i], grid[i + 1], xtol=1e-15, rtol=1e-15)
            for i in np.nonzero(np.sign(v[:-1]) != np.sign(v[1:]))[0]]


def analytic_force_folds(w, c=C, g=G):
    """Fold amplitudes F at fixed w: the discriminant is quadratic in d = -F^2."""
    a, b, k, _ = cubic_coefficients(w, c, g, 1.0)
    d = np.roots([-27 * a * a, 18 * a * b * k - 4 * b ** 3, b * b * k * k - 4 * a * k ** 3])
    return sorted(np.sqrt(-d[(d.imag == 0) & (d.real < 0)].real))


def hb_relation_error(br, F_of=None):
    X = np.array(br.X)
    a2 = X[:, 1, 0] ** 2 + X[:, 2, 0] ** 2
    w = np.array(br.w)
    Fp = np.full(w.shape, F) if F_of is None else F_of
    return np.max(np.abs(a2 * ((1 - w ** 2 + 0.75 * G * a2) ** 2 + (C * w) ** 2) - Fp ** 2) / Fp ** 2)


def extremum_fit(br, i, lam_scale):
    """lam at the vertex of the parabola through the 3 points around the lam-extremum
    next to fold flag i, over the scaled arclength of the branch."""
    lam = np.array(br.lam)
    z = np.array([np.concatenate([X.reshape(-1), [l / lam_scale]]) for X, l in zip(br.X, br.lam)])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(z, axis=0), axis=1))])
    sgn = np.sign(lam[i - 1] - lam[i - 2])
    k = i - 2 + int(np.argmax(sgn * lam[i - 2:i + 2]))
    p = np.polyfit(s[k - 1:k + 2] - s[k], lam[k - 1:k + 2], 2)
    return np.polyval(p, -p[1] / (2 * p[0]))


# ---------------------------------------------------------- Duffing, one harmonic
@pytest.fixture(scope="module")
def duffing_branch():
    # Hill's verdict: its change coincides with the fold of the truncated (HBM) system
    return solve_and_continue(duffing(), 0.5, 2.5, nmax=1, eta=1, lam_scale=1.0, ds_max=0.05,
                              tol=1e-10, stability="hill")


def test_duffing_one_harmonic_relation_and_stability(duffing_branch):
    br = duffing_branch
    assert br.completed, br.stop_reason
    assert hb_relation_error(br) < 1e-10
    assert np.max(np.abs(np.array(br.X)[:, 0, 0])) < 1e-12        # symmetric: no mean
    folds = [i for i, f in enumerate(br.fold) if f]
    assert len(folds) == 2
    changes = [i for i in range(1, len(br)) if br.stable[i] != br.stable[i - 1]]
    # Hill's stability changes exactly where the tangent turns (J singular at the fold)
    assert changes == folds
    st = np.array(br.stable)
    assert st[:folds[0]].all() and not st[folds[0]:folds[1]].any() and st[folds[1]:].all()
    # the middle branch lies between the folds in frequency; its critical exponent is real
    lo, hi = analytic_frequency_folds()
    mid = np.array(br.lam[folds[0]:folds[1]])
    assert np.all((mid > lo) & (mid < hi))
    for i in range(folds[0], folds[1]):
        ex = br.exponents[i]
        lead = ex[np.argmax(ex.real)]
        assert abs(lead.imag) < 1e-9 and lead.real > 0


def test_duffing_one_harmonic_folds_against_discriminant(duffing_branch):
    br = duffing_branch
    analytic = analytic_frequency_folds()
    assert len(analytic) == 2
    folds = [i for i, f in enumerate(br.fold) if f]
    # coarse: the flagged points are within their step of the fold
    for i, wf in zip(folds, sorted(analytic, reverse=True)):   # hardening: upper fold first
        assert min(abs(br.lam[i] - wf), abs(br.lam[i - 1] - wf)) < 0.02
    # fine: re-trace through each fold from two points before it with small steps
    found = []
    for i in folds:
        j = i - 2
        sgn = np.sign(br.lam[j + 1] - br.lam[j])
        fine = solve_and_continue(duffing(), br.lam[j], br.lam[j] + 0.05 * sgn, nmax=1, eta=1,
                                  X0=br.X[j], lam_scale=1.0, ds=2e-3, ds_max=2e-3, tol=1e-12)
        ff = [k for k, f in enumerate(fine.fold) if f]
        assert len(ff) == 1, fine.stop_reason
        found.append(extremum_fit(fine, ff[0], 1.0))
    err = np.abs(np.sort(found) - np.sort(analytic))
    assert np.all(err < 1e-6), (found, analytic, err)


# ------------------------------------------------------- Duffing, more harmonics
def hbm_at(sys, basis, X0, w, tol=1e-12):
    """Fixed-frequency HBM solution by Newton from X0: (X, exponents)."""
    s_x = np.tile(sys.x_scale, basis.H)
    s_r = np.max(np.abs(hbm.residual(sys, basis, X0, w)[1] * s_x[None, :]), axis=1)

    def fun(x):
        R, J, _, aux = hbm.residual(sys, basis, x.reshape(basis.H, sys.n), w)
        return R, J, aux
    res = newton(fun, np.asarray(X0).reshape(-1), s_x, s_r, tol_r=tol, tol_x=tol, max_iter=40)
    assert res.converged, res.reason
    return res.y.reshape(basis.H, sys.n), hill.floquet_exponents(sys, basis, w, res.J,
                                                                  res.extra[1])


def state0(basis, X, w):
    E0 = basis.synthesis(np.array([0.0]))
    return np.concatenate([(E0 @ X)[0], (w / basis.eta) * (E0 @ (basis.D @ X))[0]])


def ns_period(sys, w, y0, n=512):
    """x(t) on n points of one period of the NS orbit from y0."""
    T = 2 * np.pi / w
    it = rk.Integrator(sys, tol=1e-11)
    r = it.run(w, 0.0, T, y0, t_eval=np.arange(n) * T / n)
    assert r.success
    return r.y_eval[:, 0]


def test_duffing_harmonics_converge_to_time_integration():
    """Strongly nonlinear Duffing (g = 1, F = 1): sup-norm distance between the HBM orbit
    and the NS periodic orbit (shooting at tol 1e-10, started from the HBM state) at
    w = 0.6 (3:1 superharmonic range), 1.3 and 2.5 (upper resonant branch) for N_max =
    1, 3, 5, 7, 9, 13 (odd harmonics: the symmetric solution has no even ones)."""
    sys = duffing(g=1.0, F=1.0)
    X0 = np.zeros((3, 1))
    X0[1, 0] = 1.0 / (1 - 0.3 ** 2)
    br = solve_and_continue(sys, 0.3, 2.6, nmax=13, eta=1, X0=X0, lam_scale=1.0, ds_max=0.1)
    assert br.completed, br.stop_reason
    nmaxes = (1, 3, 5, 7, 9, 13)
    for wt in (0.6, 1.3, 2.5):
        i = int(np.argmin(np.abs(np.array(br.lam) - wt)))
        w = br.w[i]
        X13, ex13 = hbm_at(sys, br.basis, br.X[i], w)
        orb = shooting.periodic_orbit(sys, w, state0(br.basis, X13, w), tol=1e-10,
                                       raise_on_failure=True)
        x_ns = ns_period(sys, w, orb.y0)
        tau = 2 * np.pi * np.arange(512) / 512
        errs = []
        for nmax in nmaxes:
            basis = hbm.HarmonicBasis(nmax, 1)
            X, ex = hbm_at(sys, basis, X13[:basis.H], w)
            errs.append(np.max(np.abs(basis.synthesis(tau) @ X[:, 0] - x_ns)))
        errs = np.array(errs)
        amp = np.max(np.abs(x_ns))
        print(f"w={w:.4f} amp={amp:.3f} sup errors", " ".join(f"{e:.1e}" for e in errs))
        assert np.all(np.diff(errs) < 0), errs                  # monotone convergence
        assert errs[-1] < 1e-6 * amp                            # N = 13 is converged
        assert errs[0] > 1e3 * errs[-1]                         # and N = 1 is not
        # Hill of the converged HBM orbit = NS Floquet multipliers
        mu_h = hill.multipliers(ex13, w, 1)
        d = np.abs(mu_h[:, None] - orb.multipliers[None, :])
        assert np.max(np.min(d, axis=1)) < 1e-6


# --------------------------------------------------------- period doubling (Duffing)
def test_forced_duffing_period_doubling_against_time_integration():
    """x'' + 0.05 x' + x + x^3 = 1 + cos wt: the branch loses stability through -1 (PD)
    near w = 0.93 and regains it near 0.98. Hill's PD frequencies (|mu| = 1 with mu < 0)
    and the NS ones (periodic orbit by shooting, its multiplier through -1) agree."""
    sys = duffing(c=0.05, g=1.0, F=1.0, F0=1.0)
    br = solve_and_continue(sys, 0.3, 1.1, nmax=15, eta=1, lam_scale=1.0, ds_max=0.05)
    assert br.completed, br.stop_reason
    pd = [i for i, b in enumerate(br.bifurcation) if b == "pd"]
    assert len(pd) == 2, br.bifurcation
    basis = br.basis

    def lead(ex, w):
        mu = hill.multipliers(ex, w, 1)
        return mu[np.argmax(np.abs(mu))]

    def g_hill(wb, X0):
        X, ex = hbm_at(sys, basis, X0, wb)
        return abs(lead(ex, wb)) - 1.0

    def ns_mu(wb, X0):
        X, _ = hbm_at(sys, basis, X0, wb)
        orb = shooting.periodic_orbit(sys, wb, state0(basis, X, wb), tol=1e-10,
                                       raise_on_failure=True)
        return orb.multipliers[0]

    crossings = []
    for i in pd:
        a, b = br.lam[i - 1], br.lam[i]
        X0 = br.X[i]
        w_h = scipy.optimize.brentq(g_hill, a, b, args=(X0,), xtol=1e-12)
        _, ex = hbm_at(sys, basis, X0, w_h)
        mu = lead(ex, w_h)
        assert abs(mu + 1) < 1e-8                      # through -1, not +1
        # NS: the leading multiplier on either side of w_h, 1e-4 away, brackets -1 ...
        h = 1e-4
        m_lo, m_hi = ns_mu(w_h - h, X0), ns_mu(w_h + h, X0)
        assert abs(m_lo.imag) < 1e-9 and abs(m_hi.imag) < 1e-9 and m_lo.real < 0
        assert (abs(m_lo) - 1) * (abs(m_hi) - 1) < 0
        # ... and its crossing (integration tol 1e-10) is Hill's to 1e-9 (measured ~1e-11)
        w_ns = scipy.optimize.brentq(lambda wb: abs(ns_mu(wb, X0)) - 1, w_h - h, w_h + h,
                                     xtol=1e-12)
        crossings.append((w_h, w_ns))
        assert abs(w_ns - w_h) < 1e-9, (w_h, w_ns)
    print("PD frequencies Hill / NS:", crossings)
    # inside: both say unstable with a real multiplier < -1, and they agree
    wm = 0.5 * (crossings[0][0] + crossings[1][0])
    j = int(np.argmin(np.abs(np.array(br.lam) - wm)))
    X, ex = hbm_at(sys, basis, br.X[j], wm)
    m_ns = ns_mu(wm, br.X[j])
    assert lead(ex, wm).real < -1 and m_ns.real < -1
    assert abs(lead(ex, wm) - m_ns) < 1e-7


# --------------------------------------------------------------- continue_parameter
def test_continue_parameter_forcing_amplitude_folds():
    """At fixed w = 1.6 the response against F is S-shaped; its two folds in F are the
    double roots of the cubic (discriminant quadratic in F^2): F = 0.2106, 1.5857."""
    w = 1.6
    br0 = solve_and_continue(duffing(F=0.05), 1.0, w, nmax=1, eta=1, lam_scale=1.0,
                             ds_max=0.05, stability=False)
    assert br0.completed
    # lower branch up to the upper F-fold, back along the middle one, up the upper one
    br = continue_parameter(lambda p: duffing(F=p), 0.05, 2.0, w, br0.X[-1], nmax=1, eta=1,
                            lam_scale=1.0, ds_max=0.02, tol=1e-12, param_name="F",
                            stability="hill")
    assert br.completed, br.stop_reason
    assert hb_relation_error(br, F_of=np.array(br.lam)) < 1e-10
    assert np.allclose(br.w, w, rtol=0, atol=0)
    folds = [i for i, f in enumerate(br.fold) if f]
    analytic = analytic_force_folds(w)
    assert len(folds) == 2 and len(analytic) == 2
    found = sorted(extremum_fit(br, i, 1.0) for i in folds)
    err = np.abs(np.array(found) - analytic)
    print("F folds", found, analytic, err)
    assert np.all(err < 1e-6)
    changes = [i for i in range(1, len(br)) if br.stable[i] != br.stable[i - 1]]
    assert changes == folds


def test_continue_parameter_driveline_against_direct_solve():
    """zeta 0.013 -> 0.03 at w_bar = 0.85 (a single solution there): every 10th point and
    the end point equal a direct fixed-zeta HBM solve started from the linear guess."""
    wbar, nmax, eta = 0.85, 6, 2

    def system_of(z):
        return geardyn.Driveline(geardyn.paper_parameters(zeta=z)).system()

    start = solve_and_continue(system_of(0.013), 0.8, wbar, nmax, eta, stability=False)
    assert start.completed
    br = continue_parameter(system_of, 0.013, 0.03, wbar, start.harmonics(len(start) - 1),
                            nmax, eta, param_name="zeta")
    assert br.completed, br.stop_reason
    assert br.reduced and br.param_name == "zeta"
    assert abs(br.lam[-1] - 0.03) < 1e-15
    s = np.tile(br.system.x_scale, br.basis.H)
    worst = 0.0
    for i in list(range(0, len(br), 10)) + [len(br) - 1]:
        direct = solve_and_continue(system_of(br.lam[i]), 0.8, wbar, nmax, eta)
        assert direct.completed
        d = np.max(np.abs((direct.X[-1] - br.X[i]).reshape(-1)) / s)
        worst = max(worst, d)
        # stability verdicts and exponents of the parameter branch = frequency branch's
        assert br.stable[i] == direct.stable[-1]
        assert np.max(np.abs(np.sort_complex(br.exponents[i])
                             - np.sort_complex(direct.exponents[-1]))) < 1e-6 * br.w[i]
    assert worst < 1e-5, worst


# ------------------------------------------------------------- symmetry reduction
def test_eta2_reduction_matches_full_computation():
    """The eta = 2 branch computed in the sub-harmonic-free subspace (N_max = 3: the
    harmonics of w up to 3 w, i.e. the even ones of w/2) equals the full eta = 2
    computation: same harmonics (the full one keeps its sub-harmonics at zero), and Hill's
    multipliers over 2T are the squares of those over T."""
    p = geardyn.paper_parameters(zeta=0.013)
    sys = geardyn.Driveline(p).system()
    red = solve_and_continue(sys, 0.8, 0.86, 3, 2, stability="hill")
    full = solve_and_continue(sys, 0.8, 0.86, 3, 2, symmetry=False, stability="hill")
    assert red.reduced and not full.reduced
    assert (red.basis.nmax, red.basis.eta, red.basis.kmax) == (3, 1, 3)
    assert (full.basis.nmax, full.basis.eta, full.basis.kmax) == (3, 2, 6)
    assert red.basis.nt_period == full.basis.nt_period      # one time step for both
    assert red.completed and full.completed
    s = np.tile(sys.x_scale, full.basis.H)
    k = full.basis.harmonic_of_row
    for i in range(0, len(full), 5):
        Xf = full.X[i]
        assert np.max(np.abs(Xf[k % 2 == 1])) < 1e-12 * np.max(np.abs(Xf))
        j = int(np.argmin(np.abs(np.array(red.lam) - full.lam[i])))
        Xr, ex_r = hbm_at(sys, red.basis, red.X[j], full.w[i], tol=1e-10)
        d = np.max(np.abs((Xf - _expand(Xr, full.basis)).reshape(-1)) / s)
        assert d < 1e-7, d
        mu_f = hill.multipliers(full.exponents[i], full.w[i], 2)
        mu_r2 = hill.multipliers(ex_r, full.w[i], 1) ** 2
        lead_f = np.sort(np.abs(mu_f))[::-1][:4]
        lead_r = np.sort(np.abs(mu_r2))[::-1][:4]
        assert np.max(np.abs(lead_f - lead_r)) < 1e-6, (lead_f, lead_r)
        assert full.stable[i] == hill.is_stable(ex_r, full.w[i], 1)


def _expand(Xr, full_basis):
    """Harmonics j of the eta = 1 basis as harmonics 2 j of the eta = 2 basis."""
    out = np.zeros((full_basis.H, Xr.shape[1]))
    out[0] = Xr[0]
    for j in range(1, (Xr.shape[0] - 1) // 2 + 1):
        out[4 * j - 1] = Xr[2 * j - 1]
        out[4 * j] = Xr[2 * j]
    return out


# --------------------------------------------------------------------- bad input
@pytest.mark.parametrize("a,b,name", [(-1.0, 1.0, "w_start"), (1.0, np.nan, "w_end"),
                                      (1.0, 1.0, "w_end")])
def test_solve_and_continue_bad_range(a, b, name):
    with pytest.raises(ValueError, match=name):
        solve_and_continue(duffing(), a, b, nmax=1)


def test_continue_parameter_bad_range():
    with pytest.raises(ValueError, match="p_end"):
        continue_parameter(lambda p: duffing(F=p), 0.1, 0.1, 1.0, np.zeros((3, 1)), 1)
    with pytest.raises(ValueError, match="wbar"):
        continue_parameter(lambda p: duffing(F=p), 0.1, 0.2, np.inf, np.zeros((3, 1)), 1)


def test_failures_are_reported():
    """A branch cut short says so: not completed, with the reason."""
    br = solve_and_continue(duffing(), 0.5, 2.5, nmax=1, lam_scale=1.0, ds_max=0.05,
                            max_points=5)
    assert not br.completed and len(br) == 5 and "max_points" in br.stop_reason
    # a start guess far from any solution with no iterations left
    br = solve_and_continue(duffing(g=1.0, F=1.0), 1.0, 1.2, nmax=3, X0=np.full((7, 1), 50.0),
                            max_iter=1)
    assert not br.completed and len(br) == 0
    assert "no HBM solution at the start" in br.stop_reason


def test_hill_in_worker_thread_is_the_inline_result():
    """Hill computed in the tracer's worker threads (default) and inline give the same
    exponents, stability and flags at every point (driveline through both folds)."""
    sys = geardyn.Driveline(geardyn.paper_parameters(case="IV", zeta=0.013)).system()
    a = solve_and_continue(sys, 0.86, 0.95, nmax=2, eta=2)                  # 2 workers
    b = solve_and_continue(sys, 0.86, 0.95, nmax=2, eta=2, hill_workers=0)  # inline
    assert a.completed and len(a) == len(b) and sum(a.fold) >= 2
    assert all(np.array_equal(x, y) for x, y in zip(a.exponents, b.exponents))
    assert a.stable == b.stable and a.bifurcation == b.bifurcation
    assert not hasattr(a, "extra") and not any(k.startswith("_") for k in vars(a))


def test_hill_workers_refused():
    sys = geardyn.Driveline(geardyn.paper_parameters(case="IV", zeta=0.013)).system()
    with pytest.raises(ValueError, match="hill_workers"):
        solve_and_continue(sys, 0.86, 0.87, nmax=2, eta=1, hill_workers=-1)


def test_return_residual_tells_true_orbits_from_spurious_ones():
    """shooting.return_residual (one base period of geardyn.engine.rk from the HBM state):
    Duffing with 9 harmonics and the driveline off contact loss come back to within the
    truncation error; the Hill-stable double-sided points of the N_max = 6, eta = 2 driveline
    branch (harmonics up to 6 w; Case IV, zeta = 0.013) do not - they are not orbits of
    the equations."""
    duff = duffing()
    br = solve_and_continue(duff, 0.5, 0.6, nmax=9, eta=1, stability=False, lam_scale=1.0)
    assert br.completed and shooting.return_residual(br, len(br) - 1) < 1e-6
    sys = geardyn.Driveline(geardyn.paper_parameters(case="IV", zeta=0.013)).system()
    br = solve_and_continue(sys, 0.80, 1.00, nmax=6, eta=2, stability="hill")
    lam = np.array(br.lam)
    st = br.stats("d4")
    assert shooting.return_residual(br, int(np.argmin(np.abs(lam - 0.85)))) < 1e-3
    half_b = 0.5 * geardyn.paper_parameters().b
    double = [i for i in range(len(br)) if br.stable[i] and st[i, 2] < -half_b + 1e-6]
    assert len(double) >= 3
    assert min(shooting.return_residual(br, i) for i in double[::max(1, len(double) // 4)]) > 0.05


def test_return_residual_on_a_parameter_branch_needs_its_system():
    """A branch in the forcing amplitude: the check integrates the System at that point's
    parameter value, which the caller passes; without it the call is refused."""
    w = 0.6
    br0 = solve_and_continue(duffing(F=0.4), 0.5, w, nmax=9, eta=1, lam_scale=1.0, stability=False)
    br = continue_parameter(lambda p: duffing(F=p), 0.4, 0.8, w, br0.X[-1], nmax=9, eta=1,
                            stability=False, param_name="F")
    assert br.completed, br.stop_reason
    i = len(br) - 1
    with pytest.raises(ValueError, match="system"):
        shooting.return_residual(br, i)
    assert shooting.return_residual(br, i, system=duffing(F=br.lam[i])) < 1e-6
    assert shooting.return_residual(br, i, system=duffing(F=0.4)) > 1e-2     # the wrong system shows


def test_continue_parameter_from_the_edge_of_its_valid_range():
    """The damping c may not be negative; a continuation starting at c = 0 uses a one-sided
    dR/dp there instead of failing at the start, and backs off from c < 0 iterates."""
    def system_of(c):
        if c < 0:
            raise ValueError(f"c: must be >= 0, got {c}")
        return duffing(c=c)
    w = 1.3
    br0 = solve_and_continue(duffing(c=0.0), 1.6, w, nmax=3, eta=1, lam_scale=1.0, stability=False)
    assert br0.completed
    br = continue_parameter(system_of, 0.0, 0.2, w, br0.X[-1], nmax=3, eta=1, lam_scale=0.1,
                            stability=False, param_name="c")
    assert br.completed, br.stop_reason
    assert min(br.lam) >= 0.0


# ------------------------------------------------------------------ compiled Newton, orientation
def _driveline_problem(nmax=6, eta=1):
    from geardyn.engine import continuation as cn
    sys = geardyn.Driveline(geardyn.paper_parameters(zeta=0.013)).system()
    basis = hbm.HarmonicBasis(nmax, eta)
    return cn, sys, basis, cn.FrequencyProblem(sys, basis), cn.scales(sys, basis, 0.01)


def test_newton_kernel_is_the_generic_newton():
    """newton_hbm (numba) against newton() on hbm.residual: the same iterates, iteration
    counts and reasons, at fixed w_bar and with the arclength condition."""
    from geardyn.engine.newton import newton_hbm
    cn, sys, basis, prob, s = _driveline_problem()
    m = prob.m
    lam = 0.9
    X0 = linear_guess(sys, basis, lam * sys.omega_ref, static_equilibrium(sys)).reshape(-1)
    s_r = np.max(np.abs(prob.eval(np.r_[X0, lam])[1][:, :m] * s[None, :m]), axis=1)

    def fixed(x):
        R, Jf, aux = prob.eval(np.r_[x, lam])
        return R, Jf[:, :m], (Jf, aux)
    a = newton(fixed, X0, s[:m], s_r, tol_r=1e-9, tol_x=1e-9, max_iter=30)
    b = newton_hbm(sys, basis, prob.Fhat, X0, s[:m], s_r, p=lam, tol_r=1e-9, tol_x=1e-9,
                   max_iter=30)
    assert a.converged and b.converged
    assert (a.iterations, a.reason) == (b.iterations, b.reason)
    assert np.max(np.abs((a.y - b.y) / s[:m])) < 1e-9
    assert np.allclose(b.J, a.extra[0], rtol=1e-10, atol=1e-12 * np.abs(a.extra[0]).max())

    # arclength: from the solution, a step along the tangent
    y = np.r_[b.y, lam]
    t, _ = tangent((b.J / s_r[:, None]) * s[None, :], np.r_[np.zeros(m), 1.0])
    yp = y + 0.05 * t * s
    s_ra = np.r_[s_r, 1.0]

    def arc(yv):
        R, Jf, aux = prob.eval(yv)
        return np.r_[R, t @ ((yv - yp) / s)], np.vstack([Jf, t / s]), (Jf, aux)
    a = newton(arc, yp, s, s_ra, tol_r=1e-9, tol_x=1e-9, max_iter=30)
    b = newton_hbm(sys, basis, prob.Fhat, yp, s, s_ra, zt=t, yp=yp, tol_r=1e-9, tol_x=1e-9,
                   max_iter=30)
    assert a.converged and b.converged
    assert (a.iterations, a.reason) == (b.iterations, b.reason)
    assert np.max(np.abs((a.y - b.y) / s)) < 1e-9
    assert abs(b.y[-1] - lam) > 1e-4             # it moved along the branch

    # failures are reported, with the generic reasons
    c = newton_hbm(sys, basis, prob.Fhat, X0, s[:m], s_r, p=lam, max_iter=1)
    assert not c.converged and c.reason.startswith("no convergence in 1 iterations")
    bad = X0.copy()
    bad[3] = np.nan
    c = newton_hbm(sys, basis, prob.Fhat, bad, s[:m], s_r, p=lam)
    assert not c.converged and c.reason == "evaluation failed at the start: non-finite residual"


def test_tangent_orientation_is_the_determinant_sign():
    from geardyn.engine.newton import tangent
    rng = np.random.default_rng(7)
    for _ in range(300):
        m = int(rng.integers(1, 10))
        J = rng.standard_normal((m, m + 1))
        tp = rng.standard_normal(m + 1)
        t, o = tangent(J, tp / np.linalg.norm(tp))
        assert abs(np.linalg.norm(J @ t)) < 1e-10 * np.abs(J).max() and t @ tp > 0
        assert o == np.linalg.slogdet(np.vstack([J, t]))[0]


def test_tangent_kernel_on_scaled_and_singular_jacobians():
    """geardyn.engine.newton.tangent (one LAPACK LU in numba): a null vector and the determinant
    sign on rows scaled over 1e-5..1e5 and m up to 130; a singular [J; t_prev] gives NaN
    and sign 0 (the corrector then retries shorter) instead of a vector."""
    from geardyn.engine.newton import tangent
    rng = np.random.default_rng(11)
    for m in (1, 2, 19, 64, 130):
        J = rng.standard_normal((m, m + 1)) * np.exp(rng.uniform(-11.5, 11.5, (m, 1)))
        tp = rng.standard_normal(m + 1)
        t, o = tangent(J, tp / np.linalg.norm(tp))
        assert abs(np.linalg.norm(t) - 1) < 1e-12 and t @ tp > 0
        rows = np.abs(J).max(axis=1)
        assert np.max(np.abs(J @ t) / rows) < 1e-9
        assert o == np.linalg.slogdet(np.vstack([J, t]))[0]
    t, o = tangent(np.zeros((3, 4)), np.array([0.0, 0.0, 0.0, 1.0]))
    assert np.all(np.isnan(t)) and o == 0.0
    J = np.array([[1.0, 2.0, 0.0], [2.0, 4.0, 0.0]])   # rank 1: no unique null vector
    t, o = tangent(J, np.array([0.0, 0.0, 1.0]))
    assert np.all(np.isnan(t)) and o == 0.0


def test_12w_traces_through_its_tight_folds_with_one_orientation():
    """N_max = 12 (harmonics up to 12 w, eta = 2) from 0.80 to 1.00: folds that turn
    through ~2 rad within 1e-4
    of arclength. Before the orientation check a step landed on the far leg of such a fold
    and the tracer went back down the branch (out of the range at 0.799). Now: complete,
    and det [J_s; t] has one sign at every point (checked here independently)."""
    cn, sys, _, _, _ = _driveline_problem()
    br = solve_and_continue(sys, 0.80, 1.00, nmax=12, eta=2, stability=False)
    assert br.completed, br.stop_reason
    assert sum(br.fold) >= 20
    prob = cn.FrequencyProblem(sys, br.basis)
    s = cn.scales(sys, br.basis, 0.01)
    m = prob.m
    J0 = prob.eval(np.r_[br.X[0].reshape(-1), br.lam[0]])[1]
    s_r = np.max(np.abs(J0[:, :m] * s[None, :m]), axis=1)
    signs = set()
    for i in range(0, len(br)):
        Jf = prob.eval(np.r_[br.X[i].reshape(-1), br.lam[i]])[1]
        signs.add(np.linalg.slogdet(np.vstack([(Jf / s_r[:, None]) * s[None, :],
                                               br.tangent[i]]))[0])
    assert len(signs) == 1


# ------------------------------------------------------------------------ tracer options
def test_trace_options_are_validated_by_name():
    """TraceOptions is an immutable, validated record; the entry points build it from
    their keyword options, and a misspelt option is named as such."""
    from geardyn.engine.continuation import TraceOptions
    sys_ = duffing()
    bad = [(dict(ds=-0.05), r"ds: must be a positive finite number, got -0.05"),
           (dict(ds_min=0.1, ds_max=0.01),
            r"ds_min, ds_max: need ds_min <= ds_max, got ds_min=0.1 > ds_max=0.01"),
           (dict(ds=0.9), r"ds: the first step must lie in \[ds_min, ds_max\] = "
                          r"\[1e-06, 0.5\], got 0.9"),
           (dict(tol=0.0), r"tol: must be a positive finite number, got 0.0"),
           (dict(lam_scale=float("nan")), r"lam_scale: must be a positive finite number"),
           (dict(max_points=10.5), r"max_points: must be an integer >= 1, got 10.5"),
           (dict(max_iter=0), r"max_iter: must be an integer >= 1, got 0"),
           (dict(hill_workers=-1), r"hill_workers: must be an integer >= 0, got -1"),
           (dict(max_angle=4.0), r"max_angle: a turn in rad within \(0, pi\], got 4.0"),
           (dict(progress=3), r"progress: must be a callable"),
           (dict(ds_maxx=0.1), r"ds_maxx: unknown tracer option \(known: ds, ds_min, ds_max, "
                               r"lam_scale, max_points, max_iter, target_iter, "
                               r"max_angle, max_rewinds, rewind_points, progress, tol, "
                               r"hill_workers\)"),
           (dict(max_rewinds=-1), r"max_rewinds: must be an integer >= 0, got -1")]
    for options, message in bad:
        with pytest.raises(ValueError, match=message):
            solve_and_continue(sys_, 0.5, 0.6, nmax=1, **options)
        with pytest.raises(ValueError, match=message):
            TraceOptions.from_options(options)
    opts = TraceOptions(ds_max=0.02)
    assert opts.first_step == 0.02 and TraceOptions().first_step == 0.05
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.tol = 1.0
    # an options record and keywords give the same branch; mixing them is refused
    a = solve_and_continue(sys_, 0.5, 0.8, nmax=1, stability=False, ds_max=0.1)
    b = solve_and_continue(sys_, 0.5, 0.8, nmax=1, stability=False,
                           options=TraceOptions(ds_max=0.1))
    assert a.lam == b.lam
    with pytest.raises(ValueError, match="tol: give tracer options as keywords or as"):
        solve_and_continue(sys_, 0.5, 0.8, nmax=1, options=TraceOptions(), tol=1e-8)
    # continue_parameter and the bifurcation diagram take the same options
    with pytest.raises(ValueError, match="dsmax: unknown tracer option"):
        continue_parameter(lambda F: duffing(F=F), 0.1, 0.2, 0.5, a.X[0], nmax=1, dsmax=0.1)


def test_a_start_at_the_end_of_its_range_is_the_whole_branch():
    """A branch started on the end of its range (a doubling there, switching.py) is that
    one point, completed: the loop does not land on the end a second time."""
    from geardyn.engine.continuation import Branch, FrequencyProblem, TraceOptions, Tracer
    sys_ = duffing()
    basis = hbm.HarmonicBasis(1, 1)
    X0 = linear_guess(sys_, basis, 0.5 * sys_.omega_ref)
    br = Tracer(FrequencyProblem(sys_, basis), Branch(sys_, basis), TraceOptions(),
                stability=False).run(X0, 0.5, 0.5)
    assert len(br) == 1 and br.completed and br.stop_reason == "reached wbar=0.5"
