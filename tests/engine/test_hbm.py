"""HBM residual of geardyn.engine.hbm: the analytic Jacobian against central finite differences,
the exact linear harmonic response, the alias-free edge of N_t, and the refusals.

Finite-difference error measure: for each column j of dR/dX (unknown j perturbed by
+-h_j) the relative error ||J_fd[:, j] - J[:, j]||_inf / ||J[:, j]||_inf, maximised over
the columns that are not identically zero. The check is made on the full residual and on
its nonlinear part alone (M = C = K = 0), where an error in the kernels' derivatives or in
the AFT projection cannot hide behind the large linear terms.
"""
import numpy as np
import pytest

import geardyn
from geardyn.engine import forces, hbm, hill
from geardyn.engine.continuation import solve_and_continue
from geardyn.engine.starts import static_equilibrium as static_solution

RNG_SEED = 20150


# ----------------------------------------------------------------------------- helpers
def duffing(c=0.05, gamma=0.7, F=0.4, order=1.0):
    return geardyn.make_system([[1.0]], [[c]], [[1.0]],
                               [([1.0], forces.KIND_CUBIC, [gamma])],
                               harmonics=[(order, [F], [0.0])])


def driveline_system(**overrides):
    return geardyn.Driveline(geardyn.paper_parameters(**overrides)).system()


def nonlinear_only(sys):
    """The same elements with no linear part: R = P f(E X ...) W - F_hat."""
    z = np.zeros_like(sys.M)
    return sys.replace(M=z, C=z, K=z)


def fd_errors(sys, basis, X, w, h_rel, hw_rel=1e-5):
    """(max column relative error of dR/dX, relative error of dR/dw, dR/dw) by central
    differences. Unknown (h, j) is stepped by h_rel * x_scale[j]; w by hw_rel * w (the
    w-dependence of the driveline's nonlinear part is weak against |R|: smaller steps
    are rounding-dominated).
    """
    X = np.asarray(X, float)
    R, J, Jw, _ = hbm.residual(sys, basis, X, w)
    x = X.reshape(-1)
    steps = h_rel * np.tile(sys.x_scale, basis.H)
    Jfd = np.empty_like(J)
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = steps[j]
        Rp = hbm.residual(sys, basis, (x + e).reshape(X.shape), w, jacobian=False)[0]
        Rm = hbm.residual(sys, basis, (x - e).reshape(X.shape), w, jacobian=False)[0]
        Jfd[:, j] = (Rp - Rm) / (2 * steps[j])
    colmax = np.max(np.abs(J), axis=0)
    used = colmax > 0
    assert np.all(np.max(np.abs(Jfd[:, ~used]), axis=0) <= 1e-12 * np.max(colmax)), \
        "finite differences see a dependence the analytic Jacobian says is zero"
    col_err = np.max(np.abs(Jfd - J), axis=0)[used] / colmax[used]
    hw = hw_rel * w
    Rp = hbm.residual(sys, basis, X, w + hw, jacobian=False)[0]
    Rm = hbm.residual(sys, basis, X, w - hw, jacobian=False)[0]
    Jw_fd = (Rp - Rm) / (2 * hw)
    w_err = np.max(np.abs(Jw_fd - Jw)) / max(np.max(np.abs(Jw)), 1e-300)
    return float(np.max(col_err)), float(w_err), Jw


def random_harmonics(basis, n, amp, rng, mean):
    """X with X[0] = mean and harmonics of coordinate j of size ~amp[j] (decaying in k)."""
    X = np.zeros((basis.H, n))
    X[0] = mean
    k = basis.harmonic_of_row[1:]
    X[1:] = rng.standard_normal((basis.H - 1, n)) * amp[None, :] / k[:, None] ** 1.5
    return X


def kink_margin(basis, X, coord, half_b):
    """Smallest distance of the samples of coordinate ``coord`` to the kinks +-b/2."""
    u = (basis.E @ X)[:, coord]
    return float(np.min(np.minimum(np.abs(u - half_b), np.abs(u + half_b))))


# ------------------------------------------------------------------ Duffing Jacobian
@pytest.mark.parametrize("nmax,eta", [(1, 1), (5, 1), (6, 2), (7, 3)])
def test_jacobian_duffing_fd(nmax, eta):
    sys = duffing()
    basis = hbm.HarmonicBasis(nmax, eta)
    rng = np.random.default_rng(RNG_SEED + nmax)
    X = random_harmonics(basis, 1, np.array([0.8]), rng, mean=0.1)
    w = 1.3
    err, w_err, _ = fd_errors(sys, basis, X, w, h_rel=1e-5)
    # cubic residual: central differences exact up to the h^2 term (3 k3 u h^2 / ...) and
    # rounding; measured ~1e-10
    assert err < 1e-8, err
    assert w_err < 1e-8, w_err
    err_nl, _, _ = fd_errors(nonlinear_only(sys), basis, X, w, h_rel=1e-5)
    assert err_nl < 1e-8, err_nl


# ---------------------------------------------------------------- driveline Jacobian
def driveline_state(sys, basis, rho_u_amp, seed):
    """A state around the static equilibrium; rho_u harmonics of total size ~rho_u_amp."""
    rng = np.random.default_rng(seed)
    xs = static_solution(sys)
    amp = np.array([0.05, 0.002, rho_u_amp, 2e-6, 0.01])
    return random_harmonics(basis, sys.n, amp, rng, mean=xs)


@pytest.mark.parametrize("eta,nmax", [(1, 4), (2, 6)])
@pytest.mark.parametrize("state", ["contact", "backlash"])
def test_jacobian_driveline_fd(eta, nmax, state):
    """Gear in contact over the whole period, or crossing the backlash to both flanks;
    the clutch at the paper's sigma_H (velocity-dependent hysteresis, df/dv != 0)."""
    sys = driveline_system(zeta=0.013)
    p = geardyn.paper_parameters()
    basis = hbm.HarmonicBasis(nmax, eta)
    w = 0.9 * sys.omega_ref
    amp = 2e-7 if state == "contact" else 1.2 * p.b
    X = driveline_state(sys, basis, amp, RNG_SEED + 7 * eta + (state == "backlash"))
    rho_u = (basis.E @ X)[:, 2]
    if state == "contact":
        assert rho_u.min() > 0.5 * p.b          # drive flank all the time
    else:
        assert rho_u.min() < -0.5 * p.b and rho_u.max() > 0.5 * p.b   # both flanks
    # the FD step of the mesh unknowns is 1e-7 b = 1e-11 m; no sample may come closer
    # than 100 steps to a kink (the law's smoothing width is 1/sigma_g = 1e-10 m)
    assert kink_margin(basis, X, 2, 0.5 * p.b) > 1e-9
    # the hysteresis really is velocity dependent along the period
    _, _, _, (fu, fv) = hbm.residual(sys, basis, X, w, jacobian=False)
    assert np.ptp(fv[0]) > 0.1 * np.max(np.abs(fv[0])) > 0
    err, w_err, _ = fd_errors(sys, basis, X, w, h_rel=1e-7)
    assert err < 1e-6, err
    assert w_err < 1e-6, w_err
    err_nl, w_err_nl, Jw_nl = fd_errors(nonlinear_only(sys), basis, X, w, h_rel=1e-7)
    assert err_nl < 1e-6, err_nl
    # dR/dw of the nonlinear part comes only from the clutch's df/dv
    assert np.max(np.abs(Jw_nl)) > 0
    assert w_err_nl < 1e-6, w_err_nl


def test_jacobian_driveline_grazing_sample():
    """A sample of rho_u inside the smoothed kink (within 1/sigma_g of b/2): the kernel's
    z sech^2 term is what the Jacobian must carry there (step 1e-13 m << 1/sigma_g)."""
    sys = driveline_system()
    p = geardyn.paper_parameters()
    basis = hbm.HarmonicBasis(3, 1, quadrature="point")
    X = driveline_state(sys, basis, 0.3 * p.b, RNG_SEED + 99)
    rho_u = (basis.E @ X)[:, 2]
    j = int(np.argmin(np.abs(rho_u - 0.5 * p.b)))
    X[0, 2] += 0.5 * p.b - rho_u[j] + 0.3 / p.sigma_g      # sample j at sigma_g a = 0.3
    _, _, _, (fu, _) = hbm.residual(sys, basis, X, 1.0 * sys.omega_ref, jacobian=False)
    assert 0.05 * p.k_g < fu[1, j] < 0.95 * p.k_g               # really inside the kink
    s = 1e-13 / p.b                                               # mesh step 1e-13 m
    err_nl, _, _ = fd_errors(nonlinear_only(sys), basis, X, sys.omega_ref, h_rel=s)
    assert err_nl < 1e-4, err_nl


# ------------------------------------------------------------- exact linear response
def linear_system(with_zero_element):
    M = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.1], [0.0, 0.1, 0.5]])
    K = np.array([[3.0, -1.0, 0.0], [-1.0, 2.5, -0.7], [0.0, -0.7, 40.0]])
    C = 0.02 * K + 0.05 * M
    els = [(np.array([1.0, -1.0, 0.0]), forces.KIND_CUBIC, [0.0])] if with_zero_element else []
    return geardyn.make_system(M, C, K, els, F0=[0.5, -0.2, 0.1],
                               harmonics=[(1.0, [1.0, 0.0, 0.3], [0.0, 0.4, 0.0]),
                                          (3.0, [0.0, 0.2, -0.1], [0.1, 0.0, 0.05])],
                               x_scale=[1.0, 1.0, 0.1])


def exact_linear(sys, basis, w):
    """Harmonics of the exact steady response (one complex solve per excitation order)."""
    X = np.zeros((basis.H, sys.n))
    X[0] = np.linalg.solve(sys.K, sys.F0)
    for r, fc, fs in zip(sys.orders, sys.Fc, sys.Fs):
        Om = r * w
        Z = sys.K - Om ** 2 * sys.M + 1j * Om * sys.C
        Xc = np.linalg.solve(Z, fc - 1j * fs)       # x = Re(Xc e^{i Om t})
        k = int(round(r * basis.eta))
        X[2 * k - 1] = Xc.real
        X[2 * k] = -Xc.imag
    return X


@pytest.mark.parametrize("with_zero_element", [False, True])
@pytest.mark.parametrize("nmax,eta", [(3, 1), (4, 1), (6, 2)])
def test_linear_system_exact(with_zero_element, nmax, eta):
    sys = linear_system(with_zero_element)
    basis = hbm.HarmonicBasis(nmax, eta)
    w = 1.1
    X = exact_linear(sys, basis, w)
    R, J, Jw, _ = hbm.residual(sys, basis, X, w)
    Fhat = basis.forcing(sys)
    assert np.max(np.abs(R)) < 1e-13 * np.max(np.abs(Fhat))
    # the linear residual is exactly affine: J X - F_hat = R
    assert np.allclose(J @ X.reshape(-1) - Fhat.reshape(-1), R, rtol=0, atol=1e-13)
    # continuation recovers the exact response at every point of a frequency range
    # (eta = 2: through the sub-harmonic-free reduction, read back in the eta = 2 layout)
    br = solve_and_continue(sys, 0.9, 1.4, nmax, eta, stability=False, tol=1e-12)
    assert br.completed, br.stop_reason
    assert br.reduced == (eta > 1)
    err = max(np.max(np.abs(br.harmonics(i) - exact_linear(sys, basis, br.w[i])))
              for i in range(len(br)))
    assert err < 1e-10, err


# --------------------------------------------------------------------------- aliasing
def test_nt_alias_free_edge_for_cubic():
    """N_t = 4 N + 1 (the smallest accepted) represents the cubic forces exactly: same
    residual and Jacobian as a heavily oversampled basis."""
    sys = duffing(gamma=2.0)
    rng = np.random.default_rng(RNG_SEED)
    for nmax, eta in [(3, 1), (5, 1), (4, 2)]:
        b_edge = hbm.HarmonicBasis(nmax, eta, nt=4 * nmax + 1)
        b_big = hbm.HarmonicBasis(nmax, eta, nt=1024)
        X = random_harmonics(b_big, 1, np.array([1.0]), rng, mean=0.2)
        R1, J1, Jw1, _ = hbm.residual(sys, b_edge, X, 1.7)
        R2, J2, Jw2, _ = hbm.residual(sys, b_big, X, 1.7)
        assert np.max(np.abs(R1 - R2)) < 1e-12 * np.max(np.abs(R2))
        assert np.max(np.abs(J1 - J2)) < 1e-12 * np.max(np.abs(J2))


@pytest.mark.parametrize("nmax,nt", [(6, 24), (6, 10), (3, 12), (1, 4)])
def test_aliasing_nt_refused(nmax, nt):
    with pytest.raises(ValueError, match="nt"):
        hbm.HarmonicBasis(nmax, 1, nt=nt)


def test_default_nt_oversamples():
    for nmax in (1, 6, 24, 60):
        nt = hbm.default_nt(nmax)
        assert nt >= 256 and nt >= 16 * (nmax + 1) and nt & (nt - 1) == 0
        hbm.HarmonicBasis(nmax, 1)        # accepted


@pytest.mark.parametrize("kw,name", [(dict(nmax=0), "nmax"), (dict(nmax=2.5), "nmax"),
                                     (dict(nmax=3, eta=0), "eta"),
                                     (dict(nmax=3, nt=100.0), "nt")])
def test_bad_basis_refused(kw, name):
    with pytest.raises(ValueError, match=name):
        hbm.HarmonicBasis(**kw)


@pytest.mark.parametrize("order,nmax,eta,name", [(2.0, 1, 1, "nmax"), (2.0, 1, 2, "nmax"),
                                                 (6.0, 5, 2, "nmax"), (1.5, 4, 1, "eta"),
                                                 (1.25, 4, 2, "eta")])
def test_excitation_the_basis_cannot_hold_refused(order, nmax, eta, name):
    """An order above nmax is refused naming nmax; one that is not a multiple of 1/eta (a
    half order with eta = 1) naming eta."""
    sys = duffing(order=order)
    basis = hbm.HarmonicBasis(nmax, eta)
    with pytest.raises(ValueError, match=f"^{name}: excitation order {order}"):
        basis.forcing(sys)
    with pytest.raises(ValueError, match=f"^{name}: excitation order {order}"):
        solve_and_continue(sys, 1.0, 1.2, nmax, eta, X0=np.zeros((basis.H, 1)))


def test_excitation_order_placement():
    """Order r lands on harmonic r*eta of w/eta (cos row 2k-1, sin row 2k); 1.5 works with
    eta = 2. N_max = 4, eta = 2 holds harmonics 0 ... 8 of w/2 (up to 4 w)."""
    sys = geardyn.make_system([[1.0]], [[0.1]], [[1.0]], [],
                              harmonics=[(1.0, [2.0], [3.0]), (1.5, [5.0], [7.0])])
    basis = hbm.HarmonicBasis(4, 2)
    assert (basis.kmax, basis.H) == (8, 17)
    F = basis.forcing(sys)
    expect = np.zeros((17, 1))
    expect[3], expect[4] = 2.0, 3.0       # k = 2
    expect[5], expect[6] = 5.0, 7.0       # k = 3
    assert np.array_equal(F, expect)


# ------------------------------------------------------------------ cell quadrature
def test_gear_force_mean_is_the_mean_of_the_law():
    """gear_force_mean = the average of Eq. (7a) (sigma_g = inf) over [rho - h, rho + h],
    by a 20001-point midpoint rule, and its partials = central differences."""
    kg, b = 2.7e8, 1e-4
    par = np.array([kg, b, np.inf])
    rho = np.array([-0.9, -0.55, -0.5, -0.45, 0.0, 0.3, 0.49, 0.5, 0.52, 0.8]) * b
    h = np.array([0.1, 0.2, 0.03, 0.07, 0.4, 0.25, 0.02, 0.3, 0.01, 0.2]) * b
    F, dF, dFh = np.empty_like(rho), np.empty_like(rho), np.empty_like(rho)
    forces.gear_force_mean(rho, h, par, F, dF, dFh)
    s = (np.arange(20001) + 0.5) / 20001 * 2 - 1
    for j in range(rho.size):
        f, _, _ = forces.evaluate(forces.KIND_GEAR, par, rho[j] + h[j] * s)
        assert abs(F[j] - f.mean()) <= 1e-7 * kg * b, j

    def mean(r, hh):
        out = np.empty(1)
        forces.gear_force_mean(np.array([r]), np.array([hh]), par, out, np.empty(1), np.empty(1))
        return out[0]
    e = 1e-9 * b
    for j in range(rho.size):
        assert abs((mean(rho[j] + e, h[j]) - mean(rho[j] - e, h[j])) / (2 * e) - dF[j]) <= 1e-5 * kg
        assert abs((mean(rho[j], h[j] + e) - mean(rho[j], h[j] - e)) / (2 * e) - dFh[j]) <= 1e-5 * kg
    # one-sided intervals: the sample itself
    f, fu, _ = forces.evaluate(forces.KIND_GEAR, par, rho[[0, 4, 9]])
    assert np.allclose(F[[0, 4, 9]], f, rtol=1e-14, atol=0) and np.allclose(dF[[0, 4, 9]], fu)


@pytest.mark.parametrize("state", ["contact", "backlash"])
def test_cell_quadrature_jacobian_fd(state):
    """The cell means' neighbour terms in dR/dX against finite differences."""
    sys = driveline_system(zeta=0.013)
    p = geardyn.paper_parameters()
    basis = hbm.HarmonicBasis(6, 2, quadrature="cell")
    amp = 2e-7 if state == "contact" else 1.2 * p.b
    X = driveline_state(sys, basis, amp, RNG_SEED + 31 + (state == "backlash"))
    err, w_err, _ = fd_errors(nonlinear_only(sys), basis, X, 0.9 * sys.omega_ref, h_rel=1e-7)
    assert err < 1e-6, err
    assert w_err < 1e-6, w_err


def test_cell_quadrature_equals_point_away_from_kinks():
    """Gear in contact all period (no cell straddles a kink): both quadratures agree."""
    sys = driveline_system(zeta=0.013)
    cell, point = hbm.HarmonicBasis(6, 1, quadrature="cell"), hbm.HarmonicBasis(6, 1, quadrature="point")
    X = driveline_state(sys, cell, 2e-7, RNG_SEED + 5)
    assert (cell.E @ X)[:, 2].min() > 0.5 * geardyn.paper_parameters().b
    w = 0.93 * sys.omega_ref
    Rc, Jc, _, _ = hbm.residual(sys, cell, X, w)
    Rp, Jp, _, _ = hbm.residual(sys, point, X, w)
    assert np.max(np.abs(Rc - Rp)) <= 1e-12 * np.max(np.abs(Rp))
    assert np.max(np.abs(Jc - Jp)) <= 1e-12 * np.max(np.abs(Jp))


def test_cell_quadrature_is_C1_across_a_kink():
    """Slide the mean of rho_u so that one sample crosses b/2: the point quadrature's
    Jacobian jumps by about k_g / N_t there, the cell quadrature's changes in proportion
    to the slide (C^1): the change over the 4 nm slide across the kink against the change
    over the 2 nm slide before it (for the point quadrature that one is zero)."""
    sys = driveline_system(zeta=0.013)
    p = geardyn.paper_parameters(zeta=0.013)
    jumps = {}
    for q in ("point", "cell"):
        basis = hbm.HarmonicBasis(3, 1, quadrature=q)
        X = driveline_state(sys, basis, 0.3 * p.b, RNG_SEED + 99)
        rho_u = (basis.E @ X)[:, 2]
        j = int(np.argmin(np.abs(rho_u - 0.5 * p.b)))
        X[0, 2] += 0.5 * p.b - rho_u[j] + 20 / p.sigma_g   # sample j 2 nm past the kink
        out = []
        for d in (-6e-9, -4e-9, 0.0):              # at -4, -2 and +2 nm from the kink
            Xd = X.copy()
            Xd[0, 2] += d
            out.append(hbm.residual(sys, basis, Xd, sys.omega_ref)[1])
        smooth_change = np.max(np.abs(out[1] - out[0]))
        jumps[q] = np.max(np.abs(out[2] - out[1])) / max(smooth_change, 1e-300)
    assert jumps["point"] > 1e3          # a jump against the smooth change
    assert jumps["cell"] < 10            # the same order as the smooth change (2x the slide)


def test_cell_quadrature_completes_nmax12_branch():
    """N_max = 6, eta = 2 (harmonics up to 6 w), Case IV, zeta = 0.013 over 0.80-1.00: with the point quadrature
    the branch stops in the grazing corners near 0.90; the cell quadrature traces it
    without a corner rescue and finds the double-sided impact region."""
    sys = driveline_system(case="IV", zeta=0.013)
    br = solve_and_continue(sys, 0.80, 1.00, nmax=6, eta=2, stability=False)
    assert br.completed, br.stop_reason
    assert not br.corners
    assert br.stats("d4")[:, 2].min() < -0.5 * geardyn.paper_parameters().b


def test_cell_quadrature_leaves_a_rounded_law_sampled():
    """sigma_g b < 1e4 (a law rounded over more than 1e-4 b): no cell means, the two
    quadratures give the same residual even with samples crossing the kinks."""
    sys = geardyn.Driveline(geardyn.paper_parameters(zeta=0.013, sigma_g=1e6)).system()
    cell, point = hbm.HarmonicBasis(3, 1, quadrature="cell"), hbm.HarmonicBasis(3, 1, quadrature="point")
    X = driveline_state(sys, cell, 1.2 * geardyn.paper_parameters().b, RNG_SEED + 8)
    Rc, Jc, _, _ = hbm.residual(sys, cell, X, sys.omega_ref)
    Rp, Jp, _, _ = hbm.residual(sys, point, X, sys.omega_ref)
    assert np.array_equal(Rc, Rp) and np.array_equal(Jc, Jp)
    # and the paper's law (sigma_g b = 1e6) does get them
    sys2 = driveline_system(zeta=0.013)
    assert not np.array_equal(hbm.residual(sys2, cell, X, sys.omega_ref)[0],
                              hbm.residual(sys2, point, X, sys.omega_ref)[0])


def test_make_system_refuses_non_symmetric_matrices():
    el = [([1.0, -1.0], forces.KIND_CUBIC, [1.0])]
    M, K = np.eye(2), np.array([[2.0, -1.0], [-1.0, 2.0]])
    for name in ("M", "C", "K"):
        mats = {"M": M, "C": 0.01 * K, "K": K}
        mats[name] = mats[name] + np.array([[0.0, 1e-3], [0.0, 0.0]])
        with pytest.raises(ValueError, match=f"{name}: must be symmetric"):
            geardyn.make_system(mats["M"], mats["C"], mats["K"], el)


def test_hill_of_a_non_finite_jacobian_is_nan_not_stable():
    sys = geardyn.make_system([[1.0]], [[0.1]], [[1.0]], [([1.0], forces.KIND_CUBIC, [0.5])],
                              harmonics=[(1.0, [0.1], [0.0])])
    basis = hbm.HarmonicBasis(3, 1)
    _, J, _, (fu, fv) = hbm.residual(sys, basis, np.zeros((basis.H, 1)), 1.0)
    assert hill.is_stable(hill.floquet_exponents(sys, basis, 1.0, J, fv), 1.0, 1)
    for bad in (np.inf, np.nan):
        Jb = J.copy()
        Jb[0, 0] = bad
        ex = hill.floquet_exponents(sys, basis, 1.0, Jb, fv)
        assert ex.shape == (2,) and np.all(np.isnan(ex))
        assert not hill.is_stable(ex, 1.0, 1)
        fb = fv.copy()
        fb[0, 1] = bad                     # a non-finite force-rate sample: the same
        assert np.all(np.isnan(hill.floquet_exponents(sys, basis, 1.0, J, fb)))


def test_hill_refuses_a_singular_mass_matrix():
    """make_system refuses a singular M; a System edited to one (M = 0, as the Jacobian
    tests' nonlinear-only part) still has a residual, and Hill says what it lacks."""
    sys = geardyn.make_system([[1.0]], [[0.1]], [[1.0]], [([1.0], forces.KIND_CUBIC, [0.5])],
                              harmonics=[(1.0, [0.1], [0.0])]).replace(M=np.zeros((1, 1)))
    basis = hbm.HarmonicBasis(3, 1)
    R, J, _, (fu, fv) = hbm.residual(sys, basis, np.zeros((basis.H, 1)), 1.0)
    assert np.all(np.isfinite(R)) and np.all(np.isfinite(J))
    with pytest.raises(np.linalg.LinAlgError, match="sys.M: singular"):
        hill.floquet_exponents(sys, basis, 1.0, J, fv)


@pytest.mark.parametrize("nmax,nt", [(1, 5), (3, 13), (6, 128), (12, 256), (9, 1024)])
def test_gram_blocks_are_the_dft_products(nmax, nt):
    """The Jacobian blocks G(c) = P diag(c) E filled from 2 N_max harmonics of c (hbm.gram)
    equal the matrix products, down to the smallest N_t the basis accepts (4 N_max + 1); the
    one-sample rotations S_-+1 reproduce E shifted by one sample."""
    basis = hbm.HarmonicBasis(nmax, 1, nt=nt)
    rng = np.random.default_rng(nmax * 1000 + nt)
    for c in (rng.standard_normal(nt), np.where(rng.random(nt) < 0.3, 1e3, 0.0)):
        G = hbm.gram(c, basis.E2, basis.H)
        ref = basis.P @ (c[:, None] * basis.E)
        assert np.max(np.abs(G - ref)) < 1e-13 * np.max(np.abs(c)) * nt ** 0.5
    assert np.max(np.abs(basis.E @ basis.Sm - np.roll(basis.E, 1, axis=0))) < 1e-12
    assert np.max(np.abs(basis.E @ basis.Sp - np.roll(basis.E, -1, axis=0))) < 1e-12
