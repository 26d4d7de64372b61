"""Force laws of Eqs. (3)-(7): analytic partials against finite differences, the kernel
against an independent transcription of the printed equations, and the smoothed laws
against the exact piecewise-linear curves as the smoothing factors grow.
"""
import math

import numpy as np
import pytest

from geardyn import paper_parameters
from geardyn.driveline.model import clutch_pars
from geardyn.engine import forces

P = paper_parameters()
INF = math.inf


# --------------------------------------------------------------------------- helpers
def clutch_par(sC=P.sigma_C, sH=P.sigma_H, T1=0.0, T2=0.0, phPr=0.0, k=P.k_C, H=P.H,
               php=P.phi_p, phn=P.phi_n):
    return np.array([sC, sH, T1, T2, phPr, len(k), *k, *H, *php, *phn], dtype=float)


def gear_par(kg=P.k_g, b=P.b, sg=P.sigma_g):
    return np.array([kg, b, sg], dtype=float)


def clutch(par, d, dd):
    d, dd = np.broadcast_arrays(np.asarray(d, float), np.asarray(dd, float))
    return forces.evaluate(forces.KIND_CLUTCH, par, d.ravel(), dd.ravel())


def gear(par, rho):
    f, fu, _ = forces.evaluate(forces.KIND_GEAR, par, np.asarray(rho, float).ravel())
    return f, fu


def paper_clutch_reference(d, dd, sC, sH, T1, T2, phPr, k, H, php, phn):
    """Eqs. (3)-(6) as printed, term by term, with docs/model.md, section 4 (phi_n = magnitudes,
    transitions 1..N-1 used) and 5 (Eq. 6 as printed). 1-based stage index i as in the paper."""
    N = len(k)
    kC = lambda i: k[i - 1]          # noqa: E731  k_C(i)
    Hs = lambda i: H[i - 1]          # noqa: E731  H(i)
    ph_p = lambda i: php[i - 1]      # noqa: E731  phi_p(i)
    ph_n = lambda i: phn[i - 1]      # noqa: E731  phi_n(i) (magnitude)
    x = d - phPr                                                     # (4b)
    T_SPr = 0.5 * T1 * (np.tanh(sC * x) + 1) + 0.5 * T2 * (-np.tanh(sC * x) + 1)  # (4a)
    D_sp = lambda i: (x - ph_p(i)) * (np.tanh(sC * (x - ph_p(i))) + 1)  # noqa: E731 (5b)
    D_sn = lambda i: (x + ph_n(i)) * (np.tanh(sC * (x + ph_n(i))) - 1)  # noqa: E731 (5c)
    T_S = kC(1) * x + 0.5 * sum((kC(i) - kC(i - 1)) * (D_sp(i - 1) - D_sn(i - 1))
                                for i in range(2, N + 1))            # (5a)
    th = np.tanh(sH * dd)
    D_Hp = lambda i: np.tanh(sC * (x - ph_p(i))) * (1 + th)          # noqa: E731 (6b)
    D_Hn = lambda i: np.tanh(sC * (x + ph_n(i))) * (1 - th)          # noqa: E731 (6c)
    T_H = Hs(N) / 2 * th + sum((Hs(i) / 4 - Hs(i - 1) / 4) * (D_Hp(i - 1) + D_Hn(i - 1))
                               for i in range(2, N + 1))             # (6a)
    return T_SPr + T_S + T_H                                         # (3)


def transitions(phPr=0.0):
    """Every transition of the paper's clutch (positions of delta_1): preload at phi_Pr,
    +phi_p(1..3), -phi_n(1..3) shifted by phi_Pr."""
    return np.array([phPr, *(phPr + v for v in P.phi_p[:-1]), *(phPr - v for v in P.phi_n[:-1])])


OFFSETS = np.array([-8, -3, -1.5, -1, -0.6, -0.3, -0.1, -0.01, 0, 0.01, 0.1, 0.3, 0.6, 1, 1.5, 3, 8])


def clutch_points(sC, sH, phPr=0.0):
    """delta_1 near every transition (offsets in units of 1/sigma_C) and on a coarse grid,
    each combined with rates around the hysteresis switch (units of 1/sigma_H)."""
    d = np.concatenate([(t + OFFSETS / sC) for t in transitions(phPr)]
                       + [np.linspace(-0.3, 0.5, 41) + phPr])
    v = np.array([-30.0, -3.0, -1.0, -0.4, -0.05, 0.0, 0.05, 0.4, 1.0, 3.0, 30.0]) / sH
    D, V = np.meshgrid(d, v)
    return D.ravel(), V.ravel()


# ------------------------------------------------------- kernel vs printed equations
@pytest.mark.parametrize("sC, sH, T1, T2, phPr", [
    (P.sigma_C, P.sigma_H, 0.0, 0.0, 0.0),      # the paper's setting
    (P.sigma_C, P.sigma_H, 4.0, -2.5, 0.013),   # preloads and preload phase active
    (30.0, 5.0, 1.0, -1.0, -0.02),
    (1e4, 100.0, 0.0, 0.0, 0.0),
])
def test_clutch_equals_transcription_of_eqs_3_to_6(sC, sH, T1, T2, phPr):
    d, v = clutch_points(sC, sH, phPr)
    par = clutch_par(sC, sH, T1, T2, phPr)
    T, _, _ = clutch(par, d, v)
    ref = paper_clutch_reference(d, v, sC, sH, T1, T2, phPr, P.k_C, P.H, P.phi_p, P.phi_n)
    # the kernel and the transcription are the same algebra: agreement to round-off
    np.testing.assert_allclose(T, ref, rtol=1e-12, atol=1e-11)
    assert np.ptp(ref) > 100.0  # the samples do cover the multi-stage curve


def test_clutch_pars_from_parameters_use_phi_n_magnitudes():
    par = clutch_pars(P)
    np.testing.assert_array_equal(par, clutch_par())
    assert P.phi_n == (0.04, 0.05, 0.09, 0.15)  # Table 3 positions -0.04 ... as magnitudes
    # the 4th transition angles are not used by Eqs. (5)-(6) (docs/model.md, section 4)
    d, v = clutch_points(P.sigma_C, P.sigma_H)
    T0, _, _ = clutch(par, d, v)
    T1, _, _ = clutch(clutch_par(php=(*P.phi_p[:-1], 7.0), phn=(*P.phi_n[:-1], 9.0)), d, v)
    np.testing.assert_array_equal(T0, T1)


# ------------------------------------------------- the symmetric reading of Eq. (6)
def symmetric_hysteresis_reference(d, dd, sC, sH, phPr, H, php, phn):
    """T_H of the symmetric reading (docs/model.md, section 5), transcribed: the bracket
    of Eq. (6a) with its rate-independent part sp + sn dropped, D_Hp + D_Hn -> th (sp - sn),
    i.e. the hysteresis of stage i is H(i)/2 th and there is no offset."""
    N = len(H)
    x = d - phPr
    th = np.tanh(sH * dd)
    out = H[-1] / 2 * th
    for i in range(2, N + 1):
        sp = np.tanh(sC * (x - php[i - 2]))
        sn = np.tanh(sC * (x + phn[i - 2]))
        out = out + (H[i - 1] / 4 - H[i - 2] / 4) * th * (sp - sn)
    return out


@pytest.mark.parametrize("sC, sH, phPr", [(P.sigma_C, P.sigma_H, 0.0), (30.0, 5.0, -0.02)])
def test_symmetric_hysteresis_reading(sC, sH, phPr):
    """The symmetric reading differs from the printed Eq. (6) only in T_H: against a
    transcription to round-off; odd in the rate (T(x, v) + T(x, -v) = 2 T(x, 0)), which the
    printed law is not past a transition, where it carries the offset (H(i) - H(i-1))/2
    (measured at mid-stage 2 on the paper's clutch: (1.96 - 0.98)/2 = 0.49 N m); in the
    first stage both give the stage's hysteresis H(1)/2 (to the tanh tails, ~1e-3)."""
    d, v = clutch_points(sC, sH, phPr)
    printed, sym = clutch_par(sC, sH, 0.0, 0.0, phPr), np.append(clutch_par(sC, sH, 0.0,
                                                                            0.0, phPr), 1.0)
    Tp, _, _ = clutch(printed, d, v)
    Ts, _, _ = clutch(sym, d, v)
    # the printed law less its T_H is the stiffness and preload part; the reading adds its own
    T_S = paper_clutch_reference(d, 0 * v, sC, sH, 0.0, 0.0, phPr, P.k_C, [0.0] * 4,
                                 P.phi_p, P.phi_n)
    ref = T_S + symmetric_hysteresis_reference(d, v, sC, sH, phPr, P.H, P.phi_p, P.phi_n)
    np.testing.assert_allclose(Ts, ref, rtol=1e-12, atol=1e-11)
    odd = Ts + clutch(sym, d, -v)[0] - 2 * clutch(sym, d, 0 * v)[0]
    assert np.max(np.abs(odd)) < 1e-11
    if sC != P.sigma_C:
        return              # below: the paper's narrow transitions (1/sigma_C = 0.01 rad)
    mid2 = phPr + 0.5 * (P.phi_p[0] + P.phi_p[1])
    off = clutch(printed, [mid2], [0.0])[0][0] - clutch(sym, [mid2], [0.0])[0][0]
    assert off == pytest.approx(0.5 * (P.H[1] - P.H[0]), rel=1e-3)
    # in stage 1 the two differ by the tanh tails of the first transitions only:
    # (H(2) - H(1))/4 (1 - tanh(sigma_C 0.035)) ~ 2.2e-4, times the four tails' sum
    stage1 = np.abs(d - phPr) < 0.005
    tail = 0.25 * (P.H[1] - P.H[0]) * 2 * (1 - np.tanh(sC * (P.phi_n[0] - 0.005))) * 2
    np.testing.assert_allclose(Ts[stage1], Tp[stage1], rtol=0, atol=tail)
    assert np.max(np.abs(Ts[stage1] - Tp[stage1])) > 0.1 * tail   # the bound is not loose


def test_symmetric_hysteresis_partials_and_builders():
    """Its partials against central differences; clutch_pars, Parameters and the
    description carry the reading, the printed one stays the default (vector unchanged)."""
    from geardyn.driveline.model import clutch_pars as model_clutch_pars
    par = np.append(clutch_par(), 1.0)
    d, v = clutch_points(P.sigma_C, P.sigma_H)
    _, Td, Tv = clutch(par, d, v)
    fd_check(lambda x: clutch(par, x, v)[0], d, 1e-3 / P.sigma_C, Td, scale=P.k_C4, rtol=1e-5)
    fd_check(lambda y: clutch(par, d, y)[0], v, 1e-3 / P.sigma_H, Tv, scale=P.H[-1] * P.sigma_H,
             rtol=1e-5)
    np.testing.assert_array_equal(model_clutch_pars(P), clutch_par())
    np.testing.assert_array_equal(model_clutch_pars(P.replace(hysteresis="symmetric")), par)
    with pytest.raises(ValueError, match="^hysteresis: must be one of printed, symmetric"):
        forces.clutch_pars(k_C=[1.0], H=[0.0], phi_p=[0.1], phi_n=[0.1], sigma_C=1.0,
                           sigma_H=1.0, hysteresis="odd")
    with pytest.raises(ValueError, match="^hysteresis: the reading of Eq. \\(6\\)"):
        paper_parameters(hysteresis="odd")


# ------------------------------------------------------ derivatives vs central FD
def fd_check(fun, x, h, analytic, scale, rtol):
    fd = (fun(x + h) - fun(x - h)) / (2 * h)
    err = np.abs(fd - analytic)
    bound = rtol * (np.abs(analytic) + scale)
    worst = np.argmax(err / bound)
    assert np.all(err <= bound), (f"worst at x={x[worst]!r}: fd={fd[worst]!r}, "
                                  f"analytic={analytic[worst]!r}")
    return np.max(err / (np.abs(analytic) + scale))


@pytest.mark.parametrize("sC, sH, T1, T2, phPr", [
    (P.sigma_C, P.sigma_H, 0.0, 0.0, 0.0),      # paper: width 1/sigma_C = 0.01 rad
    (P.sigma_C, P.sigma_H, 4.0, -2.5, 0.013),
    (10.0, 1.0, 3.0, -1.0, 0.0),                # transitions wide, well resolved
    (1e4, 50.0, 0.0, 0.0, 0.0),                 # sharp transitions
])
def test_clutch_partials_vs_central_differences(sC, sH, T1, T2, phPr):
    par = clutch_par(sC, sH, T1, T2, phPr)
    d, v = clutch_points(sC, sH, phPr)
    _, Td, Tv = clutch(par, d, v)
    # step 1e-3 of the smoothing width: truncation ~1e-6 relative, round-off ~1e-9
    hd, hv = 1e-3 / sC, 1e-3 / sH
    fd_check(lambda x: clutch(par, x, v)[0], d, hd, Td, scale=P.k_C4, rtol=1e-5)
    fd_check(lambda y: clutch(par, d, y)[0], v, hv, Tv, scale=P.H[-1] * sH, rtol=1e-5)
    # the derivative is really exercised: large slopes near the transitions
    assert Td.max() > P.k_C4 * 0.99 and Tv.max() > 0.4 * P.H[-1] * sH


def test_clutch_partials_resolved_by_fd_with_coarse_step():
    """With small sigma the transitions are wide enough that an ordinary step (1e-5 rad)
    resolves them; the FD error shrinks by ~4 per halving of h (second order)."""
    sC, sH = 10.0, 1.0
    par = clutch_par(sC, sH, 2.0, -1.0, 0.0)
    d, v = clutch_points(sC, sH)
    _, Td, Tv = clutch(par, d, v)
    errs = []
    for h in (4e-4, 2e-4, 1e-4):
        fd = (clutch(par, d + h, v)[0] - clutch(par, d - h, v)[0]) / (2 * h)
        errs.append(np.max(np.abs(fd - Td)))
    assert errs[2] < 1e-4 * P.k_C4
    assert 3.5 < errs[0] / errs[1] < 4.5 and 3.5 < errs[1] / errs[2] < 4.5


@pytest.mark.parametrize("sg", [P.sigma_g, 1e8, 1e6])
def test_gear_partial_vs_central_differences(sg):
    b = P.b
    rho = np.concatenate([c + OFFSETS / sg for c in (-b / 2, b / 2)]
                         + [np.linspace(-2 * b, 2 * b, 81)])
    par = gear_par(sg=sg)
    _, dF = gear(par, rho)
    fd_check(lambda x: gear(par, x)[0], rho, 1e-3 / sg, dF, scale=P.k_g, rtol=1e-5)
    # near the flanks the slope takes intermediate values (the transition is sampled)
    assert np.any((dF > 0.1 * P.k_g) & (dF < 0.9 * P.k_g))
    if sg == 1e6:  # the transition width 1 um is resolved by an ordinary step
        h = 1e-9
        fd = (gear(par, rho + h)[0] - gear(par, rho - h)[0]) / (2 * h)
        np.testing.assert_allclose(fd, dF, rtol=0, atol=1e-5 * P.k_g)


def test_dispatcher_combines_laws_and_zero_rate_partials():
    rng = np.random.default_rng(1)
    n_s = 64
    cp, gp, kp = clutch_par(), gear_par(), np.array([3.5e4])
    pars = np.concatenate([cp, gp, gp, kp])
    offsets = np.cumsum([0, cp.size, gp.size, gp.size, kp.size]).astype(np.int64)
    kinds = np.array([forces.KIND_CLUTCH, forces.KIND_GEAR, forces.KIND_GEAR,
                      forces.KIND_CUBIC], dtype=np.int64)
    u = np.vstack([rng.uniform(-0.2, 0.4, n_s), rng.uniform(-P.b, P.b, n_s),
                   rng.uniform(-P.b, P.b, n_s), rng.uniform(-1, 1, n_s)])
    v = rng.normal(0, 20, (4, n_s))
    f, fu, fv = (np.full_like(u, np.nan) for _ in range(3))
    forces.element_forces(kinds, offsets, pars, u, v, f, fu, fv)
    T, Td, Tv = clutch(cp, u[0], v[0])
    np.testing.assert_array_equal(f[0], T)
    np.testing.assert_array_equal(fu[0], Td)
    np.testing.assert_array_equal(fv[0], Tv)
    for e in (1, 2):
        F, dF = gear(gp, u[e])
        np.testing.assert_array_equal(f[e], F)
        np.testing.assert_array_equal(fu[e], dF)
        np.testing.assert_array_equal(fv[e], 0.0)
    np.testing.assert_allclose(f[3], 3.5e4 * u[3] ** 3, rtol=1e-15)
    np.testing.assert_allclose(fu[3], 3 * 3.5e4 * u[3] ** 2, rtol=1e-15)
    np.testing.assert_array_equal(fv[3], 0.0)


# -------------------------------------------------- exact (piecewise-linear) limits
def gear_exact(rho, kg=P.k_g, b=P.b):
    """Fig. 2b: F = k_g (rho - b/2) above b/2, 0 inside the backlash, k_g (rho + b/2) below."""
    return np.where(rho > b / 2, kg * (rho - b / 2), np.where(rho < -b / 2, kg * (rho + b / 2), 0.0))


def stiffness_exact(x, k=P.k_C, php=P.phi_p, phn=P.phi_n):
    """Piecewise-linear multi-stage spring: slope k_C(s) in stage s, stage 1 on
    (-phi_n(1), phi_p(1)), stage s on (phi_p(s-1), phi_p(s)) and (-phi_n(s), -phi_n(s-1)),
    the last stage beyond the (N-1)-th transitions; T_S(0) = 0. Built by integrating the slope."""
    x = np.asarray(x, float)
    N = len(k)
    bp = [0.0, *php[:N - 1], np.inf]
    bn = [0.0, *phn[:N - 1], np.inf]
    T = np.zeros_like(x)
    for s in range(N):
        T += k[s] * (np.clip(x, bp[s], bp[s + 1]) - bp[s])
        T += k[s] * (np.clip(x, -bn[s + 1], -bn[s]) + bn[s])
    return T


def stage_of(x, php=P.phi_p, phn=P.phi_n):
    """1-based stage of the clutch at delta_1pr = x (side given by sign(x))."""
    x = np.asarray(x, float)
    sp = 1 + np.searchsorted(np.asarray(php[:-1]), x)
    sn = 1 + np.searchsorted(np.asarray(phn[:-1]), -x)
    return np.where(x >= 0, sp, sn)


def hysteresis_exact(x, v, H=P.H):
    """Exact-limit levels of Eq. (6) as printed (docs/model.md, section 5), derived by hand:
    T_H = H(s)/2 sign(v) + sign(x) (H(s) - H(1))/2 in stage s."""
    Hs = np.asarray(H)[stage_of(x) - 1]
    return Hs / 2 * np.sign(v) + np.sign(x) * (Hs - H[0]) / 2


def test_stiffness_exact_reference_has_table3_slopes():
    # guards the reference itself: slopes k_C1..k_C4 between the transitions, continuity
    mids = [0.0, 0.1, 0.2, 0.35, 0.6, -0.045, -0.07, -0.12, -0.5]
    stages = [1, 2, 3, 4, 4, 2, 3, 4, 4]
    h = 1e-6
    for m, s in zip(mids, stages):
        slope = (stiffness_exact(m + h) - stiffness_exact(m - h)) / (2 * h)
        assert slope == pytest.approx(P.k_C[s - 1], rel=1e-6)
        assert stage_of(m) == s
    for t in (*P.phi_p[:-1], *(-v for v in P.phi_n[:-1])):
        assert abs(stiffness_exact(t + 1e-12) - stiffness_exact(t - 1e-12)) < 1e-8


def test_exact_option_equals_piecewise_curves():
    """sigma = inf: gear dead zone, multi-stage stiffness, preload step and H-levels exactly."""
    b = P.b
    rho = np.concatenate([np.linspace(-3 * b, 3 * b, 601), [b / 2, -b / 2]])
    F, dF = gear(gear_par(sg=INF), rho)
    np.testing.assert_allclose(F, gear_exact(rho), rtol=1e-14, atol=1e-30)
    off = np.abs(np.abs(rho) - b / 2) > 1e-12
    np.testing.assert_array_equal(dF[off], np.where(np.abs(rho[off]) > b / 2, P.k_g, 0.0))

    x = np.linspace(-0.6, 0.6, 1201)
    x = x[np.min(np.abs(x[:, None] - transitions()[None, :]), axis=1) > 1e-9]
    zero_H = (0.0,) * 4
    T, Td, Tv = clutch(clutch_par(INF, INF, H=zero_H), x, 0.0)
    np.testing.assert_allclose(T, stiffness_exact(x), rtol=1e-13, atol=1e-12)
    np.testing.assert_array_equal(Td, np.asarray(P.k_C)[stage_of(x) - 1])
    np.testing.assert_array_equal(Tv, 0.0)
    # preload (Eq. 4): T_Pr1 above phi_Pr, T_Pr2 below
    phPr = 0.01
    T, _, _ = clutch(clutch_par(INF, INF, 5.0, -3.0, phPr, H=zero_H), x + phPr, 0.0)
    np.testing.assert_allclose(T - stiffness_exact(x), np.where(x > 0, 5.0, -3.0), atol=1e-12)
    # hysteresis levels
    for vel in (-2.0, 2.0):
        T, _, Tv = clutch(clutch_par(INF, INF), x, vel)
        np.testing.assert_allclose(T - stiffness_exact(x), hysteresis_exact(x, vel),
                                   rtol=1e-13, atol=1e-12)
        np.testing.assert_array_equal(Tv, 0.0)
    # the loop height in stage s is H(s) (distance between loading and unloading branches)
    up, _, _ = clutch(clutch_par(INF, INF), x, 1.0)
    dn, _, _ = clutch(clutch_par(INF, INF), x, -1.0)
    np.testing.assert_allclose(up - dn, np.asarray(P.H)[stage_of(x) - 1], atol=1e-12)


def sup_u_one_minus_tanh():
    """max_u u (1 - tanh u), the shape constant of the smoothing error at one kink."""
    u = np.linspace(0, 5, 500001)
    return np.max(u * (1 - np.tanh(u)))


@pytest.mark.parametrize("sg", [1e7, 1e8, 1e9, 1e10, 1e11])
def test_gear_smoothing_error_is_first_order_in_width(sg):
    """sup |F_sigma - F_exact| = (k_g/2) m / sigma_g with m = max u(1 - tanh u): error -> 0
    like the smoothing width 1/sigma_g."""
    b = P.b
    u = np.linspace(-12, 12, 24001)
    rho = np.concatenate([b / 2 + u / sg, -b / 2 + u / sg])
    F, _ = gear(gear_par(sg=sg), rho)
    err = np.max(np.abs(F - gear_exact(rho)))
    assert err * sg / (0.5 * P.k_g * sup_u_one_minus_tanh()) == pytest.approx(1.0, abs=2e-3)


def test_gear_error_away_from_flanks_decays_monotonically():
    """At a fixed distance d from the flank the error decays like k_g d exp(-2 sigma d)."""
    d = 1e-6
    rho = np.array([P.b / 2 + d, P.b / 2 - d, -P.b / 2 + d, -P.b / 2 - d])
    errs = []
    for sg in (2e5, 5e5, 1e6, 2e6, 4e6, 8e6):
        F, _ = gear(gear_par(sg=sg), rho)
        e = np.abs(F - gear_exact(rho))
        errs.append(e)
        if sg * d >= 2:
            np.testing.assert_allclose(e / (P.k_g * d * np.exp(-2 * sg * d)), 1.0, rtol=0.05)
    errs = np.array(errs)
    assert np.all(np.diff(errs, axis=0) < 0)


@pytest.mark.parametrize("sC", [1e3, 1e4, 1e5, 1e6])
def test_clutch_stiffness_smoothing_error_is_first_order(sC):
    """T_S (no hysteresis, no preload) against the multi-stage piecewise curve: the largest
    error sits at the kink with the largest stiffness step, 1/2 (k_C4 - k_C3) m / sigma_C."""
    u = np.linspace(-12, 12, 4801)
    x = np.concatenate([t + u / sC for t in transitions()])
    T, _, _ = clutch(clutch_par(sC, INF, H=(0.0,) * 4), x, 0.0)
    err = np.max(np.abs(T - stiffness_exact(x)))
    dk = max(np.diff(P.k_C))
    assert err * sC / (0.5 * dk * sup_u_one_minus_tanh()) == pytest.approx(1.0, abs=2e-3)


def test_clutch_converges_away_from_kinks_as_sigma_grows():
    """Full T_C (stiffness + hysteresis) at points >= 5 mrad from every transition and at
    rates |v| >= 0.5 rad/s: the error against the exact curve shrinks monotonically in
    sigma_C and sigma_H and vanishes in the limit."""
    x = np.array([-0.3, -0.1, -0.07, -0.045, -0.02, 0.02, 0.1, 0.2, 0.35, 0.6])
    X, V = np.meshgrid(x, [-5.0, -0.5, 0.5, 5.0])
    X, V = X.ravel(), V.ravel()
    exact = stiffness_exact(X) + hysteresis_exact(X, V)
    prev = None
    for s in (1e2, 3e2, 1e3, 3e3, 1e4):
        T, _, _ = clutch(clutch_par(s, s / 100.0), X, V)
        e = np.abs(T - exact)
        if prev is not None:
            assert np.all((e < prev) | (e < 1e-12))
        prev = e
    assert np.max(prev) < 1e-9


# ------------------------------------------------------------------ the registry of laws
def test_registry_is_the_one_place_a_law_is_known(monkeypatch):
    """make_system, the kernels' system record and the HBM read the laws' properties from
    forces.LAWS only: registering a kind there is all the rest of the engine needs."""
    from geardyn.engine.system import make_system
    assert {k: (law.name, law.rate, law.cell_width is not None)
            for k, law in forces.LAWS.items()} == {
        forces.KIND_CLUTCH: ("clutch", True, False), forces.KIND_GEAR: ("gear", False, True),
        forces.KIND_CUBIC: ("cubic", False, False)}
    with pytest.raises(ValueError, match=r"elements\[0\]: unknown force-law kind 7 "
                                         r"\(registered: 0 clutch, 1 gear, 2 cubic\)"):
        make_system([[1.0]], [[0.1]], [[1.0]], [([1.0], 7, [1.0])])
    new = forces.Law(7, "test", rate=True, cell_width=lambda par: 0.5 * par[0],
                     pars=lambda **kw: np.array([kw["a"]]))
    monkeypatch.setitem(forces.LAWS, 7, new)
    s = make_system([[1.0, 0.0], [0.0, 1.0]], np.eye(2) * 0.1, np.eye(2),
                    [([1.0, 0.0], 7, new.pars(a=2.0)),
                     ([0.0, 1.0], forces.KIND_GEAR, forces.gear_pars(k_g=1.0, b=1e-3))])
    a = s.arrays
    assert a.rate.tolist() == [True, False]
    assert a.cell_h0.tolist() == [1.0, pytest.approx(1e-12)]   # gear: sigma_g = inf
    # a visibly rounded gear law (sigma_g b < SMOOTH_LAW) is sampled, not cell-averaged
    g = forces.gear_pars(k_g=1.0, b=1e-3, sigma_g=1e6)
    assert forces.LAWS[forces.KIND_GEAR].cell_width(g) == 0.0
    assert forces.LAWS[forces.KIND_GEAR].cell_width(forces.gear_pars(k_g=1.0, b=1e-4, sigma_g=1e10)) == 1e-10


def test_builders_match_the_driveline_vectors():
    from geardyn.driveline.model import clutch_pars, gear_pars
    assert np.array_equal(clutch_pars(P), clutch_par())
    assert np.array_equal(gear_pars(P), gear_par())
