"""The 6-DOF driveline of Eqs. (1)-(2), (8)-(9): linear analysis (natural frequencies, modes,
modal damping, docs/model.md, section 9), the rigid-body gauge (docs/model.md, section 10) and the reduced
system against the paper's equations written out term by term."""
import math

import numpy as np
import pytest
import scipy.linalg

from geardyn import Driveline, paper_parameters
from geardyn.driveline.model import clutch_pars, gear_pars
from geardyn.engine import forces

P = paper_parameters()
DL = Driveline(P)
PAPER_HZ = (7.5, 60.6, 273.0)


def eq1_static_terms(p, th, thd):
    """Eqs. (1a)-(1f) with every term except inertia, damping and T_E(t) - T_m, moved to the
    left: stiffness, clutch torque, mesh forces and drags, as printed (with
    docs/model.md, section 3 for rho_e). Returns the 6-vector of residuals."""
    f, h, i, ou, o, v = th
    T_C, _, _ = forces.evaluate(forces.KIND_CLUTCH, clutch_pars(p),
                                np.array([f - h]), np.array([thd[0] - thd[1]]))
    rho_u = p.R_iu * i + p.R_ou * ou                                   # Eq. (7b), (8)
    rho_e = p.R_ie * i + p.R_oe * o
    F = forces.evaluate(forces.KIND_GEAR, gear_pars(p), np.array([rho_u, rho_e]))[0]
    F_gu, F_ge = F
    T_C = T_C[0]
    return np.array([
        T_C - p.T_m,                                                           # (1a)
        p.k_i * h - p.k_i * i - T_C,                                           # (1b)
        -p.k_i * h + p.k_i * i + p.R_iu * F_gu + p.R_ie * F_ge + p.T_Di,       # (1c)
        p.R_ou * F_gu - p.T_Du,                                                # (1d)
        p.k_VE2 * o - p.k_VE2 * v + p.R_oe * F_ge - p.T_Do,                    # (1e)
        -p.k_VE2 * o + p.k_VE2 * v - p.T_DVE2,                                 # (1f)
    ])


def model_static_terms(dl, th, thd):
    """The same terms assembled from the Driveline's K, element directions and loads."""
    p = dl.params
    T_C = forces.evaluate(forces.KIND_CLUTCH, clutch_pars(p),
                          np.array([dl.w["clutch"] @ th]),
                          np.array([dl.w["clutch"] @ thd]))[0][0]
    F = forces.evaluate(forces.KIND_GEAR, gear_pars(p),
                        np.array([dl.w["mesh_u"] @ th, dl.w["mesh_e"] @ th]))[0]
    return (dl.K @ th + T_C * dl.w["clutch"] + F[0] * dl.w["mesh_u"] + F[1] * dl.w["mesh_e"]
            - dl.loads)


# ------------------------------------------------------------------ linear analysis
def test_natural_frequencies_match_paper_within_2_percent():
    f = DL.natural_frequencies()
    assert f.shape == (5,) and np.all(np.diff(f) > 0)
    np.testing.assert_allclose(f[:3], PAPER_HZ, rtol=0.02)
    # measured: 7.607, 60.618, 272.85 Hz (the other two are the gear-mesh modes, > 1 kHz)
    np.testing.assert_allclose(f[:3], [7.607, 60.618, 272.85], atol=5e-3)
    assert f[3] > 1000.0


def test_linearised_stiffness_from_eq_2d_and_the_force_laws():
    """K of Eq. (2d) typed from the paper; K_lin adds the slopes of the force laws in the
    engaged regime (clutch stage 4, both meshes on the drive flank)."""
    p = P
    K2d = np.zeros((6, 6))
    K2d[1, 1] = K2d[2, 2] = p.k_i
    K2d[1, 2] = K2d[2, 1] = -p.k_i
    K2d[4, 4] = K2d[5, 5] = p.k_VE2
    K2d[4, 5] = K2d[5, 4] = -p.k_VE2
    np.testing.assert_array_equal(DL.K, K2d)
    np.testing.assert_array_equal(DL.M, np.diag([p.I_f, p.I_h, p.I_ie, p.I_ou, p.I_OG, p.I_VE2]))
    # slopes from the kernels themselves (deep in stage 4 and on the drive flank)
    _, kc, _ = forces.evaluate(forces.KIND_CLUTCH, clutch_pars(p), np.array([0.6]))
    _, kg = forces.evaluate(forces.KIND_GEAR, gear_pars(p), np.array([p.b]))[:2]
    assert kc[0] == pytest.approx(p.k_C4, rel=1e-12) and kg[0] == pytest.approx(p.k_g, rel=1e-12)
    Kn = np.zeros((6, 6))
    Kn[np.ix_([0, 1], [0, 1])] += kc[0] * np.array([[1, -1], [-1, 1]])
    Kn[np.ix_([2, 3], [2, 3])] += kg[0] * np.outer([p.R_iu, p.R_ou], [p.R_iu, p.R_ou])
    Kn[np.ix_([2, 4], [2, 4])] += kg[0] * np.outer([p.R_ie, p.R_oe], [p.R_ie, p.R_oe])
    np.testing.assert_allclose(DL.K_lin, K2d + Kn, rtol=1e-12, atol=1e-9)


def test_mode_shapes_mass_normalised_and_orthogonal():
    Phi, w = DL.mode_shapes(), 2 * np.pi * DL.natural_frequencies()
    assert Phi.shape == (6, 5)
    np.testing.assert_allclose(Phi.T @ DL.M @ Phi, np.eye(5), atol=1e-10)
    np.testing.assert_allclose(Phi.T @ DL.K_lin @ Phi, np.diag(w ** 2), rtol=1e-9,
                               atol=1e-6 * w[-1] ** 2)
    # M-orthogonal to the rigid mode (round-off relative to |Phi| |M r| ~ 2e2)
    np.testing.assert_allclose(Phi.T @ DL.M @ DL.r, 0.0, atol=1e-10)


@pytest.mark.parametrize("zeta", [0.013, 0.02])
def test_modal_damping_gives_zeta_in_every_elastic_mode(zeta):
    dl = Driveline(P.replace(zeta=zeta))
    w = 2 * np.pi * dl.natural_frequencies()
    r = dl.r / np.sqrt(dl.r @ dl.M @ dl.r)
    Phi = np.column_stack([r, dl.mode_shapes()])
    modal = Phi.T @ dl.C @ Phi
    expect = np.diag(np.concatenate([[0.0], 2 * zeta * w]))
    np.testing.assert_allclose(modal, expect, atol=1e-9 * 2 * zeta * w[-1])
    np.testing.assert_allclose(np.diag(modal)[1:] / (2 * w), zeta, rtol=1e-10)
    np.testing.assert_allclose(dl.C, dl.C.T, atol=1e-12 * np.abs(dl.C).max())
    # C scales with zeta
    np.testing.assert_allclose(dl.C, DL.C * zeta / 0.013, rtol=1e-10,
                               atol=1e-12 * np.abs(dl.C).max())


def test_rigid_body_mode_is_free():
    r = DL.r
    np.testing.assert_allclose(r, [1, 1, 1, -P.R_iu / P.R_ou, -P.R_ie / P.R_oe,
                                   -P.R_ie / P.R_oe], rtol=1e-15)
    assert np.abs(DL.K @ r).max() < 1e-14 * np.abs(DL.K).max()
    assert np.abs(DL.K_lin @ r).max() < 1e-9 * np.abs(DL.K_lin).max()
    # zero to round-off of the eigensolution (measured 5e-12 relative)
    assert np.abs(DL.C @ r).max() < 1e-10 * np.abs(DL.C).max()
    for w in (DL.w["clutch"], DL.w["mesh_u"], DL.w["mesh_e"]):   # element stretches vanish on r
        assert abs(w @ r) < 1e-16
    assert abs(DL.loads @ r) < 1e-12               # balanced mean loads do no work


def test_gauge_maps_q_back():
    D, T, M, r = DL.D, DL.T, DL.M, DL.r
    np.testing.assert_allclose(D @ T, np.eye(5), atol=1e-12)
    np.testing.assert_allclose(r @ M @ T, 0.0, atol=1e-14)
    rng = np.random.default_rng(0)
    th = rng.normal(size=6)
    th_vib = th - r * (r @ M @ th) / (r @ M @ r)   # the part M-orthogonal to r
    np.testing.assert_allclose(T @ (D @ th), th_vib, atol=1e-12)
    np.testing.assert_allclose(DL.to_physical(D @ th), th_vib, atol=1e-12)
    # q = [delta_1, theta_h - theta_i, rho_u, rho_e, theta_o - theta_v]
    f, h, i, ou, o, v = th
    np.testing.assert_allclose(D @ th, [f - h, h - i, P.R_iu * i + P.R_ou * ou,
                                        P.R_ie * i + P.R_oe * o, o - v], rtol=1e-14)


def test_reduced_linearisation_keeps_frequencies_and_damping():
    sysq = DL.system()
    T = DL.T
    Mq, Kq_lin = T.T @ DL.M @ T, T.T @ DL.K_lin @ T
    np.testing.assert_allclose(sysq.M, Mq, rtol=1e-14)
    lam = scipy.linalg.eigh(Kq_lin, Mq, eigvals_only=True)
    w = 2 * np.pi * DL.natural_frequencies()
    np.testing.assert_allclose(np.sqrt(lam), w, rtol=1e-9)
    # damped eigenvalues of the reduced system: -zeta w +- i w sqrt(1 - zeta^2)
    n = 5
    A = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-np.linalg.solve(Mq, Kq_lin), -np.linalg.solve(Mq, sysq.C)]])
    ev = np.linalg.eigvals(A)
    ev = ev[ev.imag > 0]
    ev = ev[np.argsort(np.abs(ev))]
    np.testing.assert_allclose(np.abs(ev), w, rtol=1e-8)
    np.testing.assert_allclose(-ev.real / np.abs(ev), P.zeta, rtol=1e-7)


def test_reduced_system_jacobian_at_engaged_state_is_K_lin():
    """The System's own linearisation (K + W^T diag(df/du) W) in the engaged regime."""
    sysq = DL.system()
    q = np.array([0.6, 0.01, P.b, P.b, 0.1])[:, None]
    _, fu, _ = sysq.nonlinear(q, np.zeros_like(q))
    J = sysq.K + sysq.W.T @ np.diag(fu[:, 0]) @ sysq.W
    np.testing.assert_allclose(J, DL.T.T @ DL.K_lin @ DL.T, rtol=1e-9,
                               atol=1e-12 * np.abs(J).max())
    np.testing.assert_array_equal(sysq.W, np.eye(5)[[0, 2, 3]])
    np.testing.assert_array_equal(sysq.output("d4"), np.eye(5)[2])
    assert sysq.omega_ref == pytest.approx(2 * np.pi * 60.6)


# --------------------------------------------------------- equations of motion
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_model_matches_eq1_term_by_term(seed):
    rng = np.random.default_rng(seed)
    th = rng.normal(0, 0.2, 6)
    th[3] = (rng.uniform(-1.5, 1.5) * P.b - P.R_iu * th[2]) / P.R_ou   # rho_u around +-b/2
    th[4] = (rng.uniform(-1.5, 1.5) * P.b - P.R_ie * th[2]) / P.R_oe   # rho_e likewise
    thd = rng.normal(0, 10, 6)
    np.testing.assert_allclose(model_static_terms(DL, th, thd), eq1_static_terms(P, th, thd),
                               rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_reduced_dynamics_equal_full_dynamics(seed):
    """For theta = T q + r alpha (any alpha), the full Eq. (2a) acceleration mapped by D
    equals the reduced system's acceleration: the gauge removes the rigid mode exactly."""
    rng = np.random.default_rng(seed)
    sysq = DL.system()
    w = 0.9 * P.omega_n
    q = np.array([0.3, 0.01, 0.6 * P.b, 0.8 * P.b, 0.05]) + rng.normal(0, 1, 5) * sysq.x_scale
    qd = rng.normal(0, 1, 5) * sysq.x_scale * w
    alpha, alphad = rng.normal(0, 3), rng.normal(0, 100)
    th, thd = DL.T @ q + DL.r * alpha, DL.T @ qd + DL.r * alphad
    for t in (0.0, 0.0123, 0.05):
        T_E = P.T_m + P.T_p * math.cos(w * t + P.phi_E)
        rhs = (T_E - P.T_m) * np.eye(6)[0] - DL.C @ thd - eq1_static_terms(P, th, thd)
        thdd = np.linalg.solve(DL.M, rhs)
        f, _, _ = sysq.nonlinear(q[:, None], qd[:, None])
        rq = sysq.forcing(t, w)[0] - sysq.C @ qd - sysq.K @ q - sysq.W.T @ f[:, 0]
        qdd = np.linalg.solve(sysq.M, rq)
        np.testing.assert_allclose(DL.D @ thdd, qdd, rtol=1e-8,
                                   atol=1e-10 * np.abs(qdd).max())


def test_static_equilibrium_loads_both_drive_flanks():
    """Mean loads only: Newton on the reduced static equations. Eq. (1) then requires
    T_C = T_m, k_i (theta_h - theta_i) = T_m, F_gu = T_Du / R_ou, F_ge = (T_m - T_Di -
    R_iu F_gu) / R_ie, k_VE2 (theta_o - theta_v) = -T_DVE2: both meshes on the drive flank."""
    sysq = DL.system()
    q = np.array([0.33, 0.01, P.b, P.b, 0.0])
    for _ in range(50):
        f, fu, _ = sysq.nonlinear(q[:, None], np.zeros((5, 1)))
        res = sysq.K @ q + sysq.W.T @ f[:, 0] - sysq.F0
        J = sysq.K + sysq.W.T @ np.diag(fu[:, 0]) @ sysq.W
        dq = np.linalg.solve(J, -res)
        q = q + dq
        if np.all(np.abs(dq) < 1e-14 * sysq.x_scale):
            break
    T_C = forces.evaluate(forces.KIND_CLUTCH, clutch_pars(P), q[:1])[0][0]
    F_gu = P.T_Du / P.R_ou
    F_ge = (P.T_m - P.T_Di - P.R_iu * F_gu) / P.R_ie
    assert T_C == pytest.approx(P.T_m, rel=1e-10)
    assert q[1] == pytest.approx(P.T_m / P.k_i, rel=1e-10)
    assert q[2] == pytest.approx(P.b / 2 + F_gu / P.k_g, rel=1e-9)
    assert q[3] == pytest.approx(P.b / 2 + F_ge / P.k_g, rel=1e-9)
    assert q[4] == pytest.approx(-P.T_DVE2 / P.k_VE2, rel=1e-10)
    assert P.R_oe * F_ge == pytest.approx(P.T_Do + P.T_DVE2, rel=1e-12)
    assert q[0] > P.phi_p[2]  # the clutch works in its 4th stage (linear model, Section 2)


# ------------------------------------------------------------------ engine torque
def test_engine_torque_eq9_and_system_forcing():
    p = P.replace(engine_orders=[(2.0, 40.0, 0.7), (0.5, 12.0, -0.3)])
    dl = Driveline(p)
    sysq = dl.system()
    w = 0.93 * p.omega_n
    t = np.linspace(0, 4 * np.pi / w, 37)
    T_E = (168.9 + 251.5 * np.cos(w * t - 1.93) + 40.0 * np.cos(2 * w * t + 0.7)
           + 12.0 * np.cos(0.5 * w * t - 0.3))
    np.testing.assert_allclose(dl.engine_torque(t, w), T_E, rtol=1e-13)
    # the engine drives the flywheel (Eq. 1a, 2f); the drags enter as in Eqs. (1c)-(1f)
    loads = np.array([0.0, 0.0, -p.T_Di, p.T_Du, p.T_Do, p.T_DVE2])
    full = np.outer(T_E, np.eye(6)[0]) + loads
    np.testing.assert_allclose(sysq.forcing(t, w), full @ dl.T, rtol=1e-12,
                               atol=1e-12 * np.abs(full @ dl.T).max())
    np.testing.assert_allclose(DL.system().forcing(t, w),
                               np.outer(251.5 * np.cos(w * t - 1.93), np.eye(6)[0]) @ DL.T
                               + DL.loads @ DL.T, rtol=1e-12, atol=1e-9)
    assert DL.loads[0] == P.T_m  # T_m is the mean of T_E on the flywheel


# ---------------------------------------------------------- parameter studies
@pytest.mark.parametrize("change", [dict(k_C4=1562.3), dict(k_C4=1279.2), dict(I_f=0.1434),
                                    dict(I_ou=4.61e-4), dict(zeta=0.015)])
def test_changed_parameters_rebuild_modes_and_damping(change):
    dl = Driveline(P.replace(**change))
    w = 2 * np.pi * dl.natural_frequencies()
    Phi = dl.mode_shapes()
    np.testing.assert_allclose(Phi.T @ dl.C @ Phi, np.diag(2 * dl.params.zeta * w),
                               atol=1e-9 * w[-1])
    lam = scipy.linalg.eigh(dl.K_lin, dl.M, eigvals_only=True)
    np.testing.assert_allclose(np.sqrt(lam[1:]), w, rtol=1e-9)
    f, f0 = dl.natural_frequencies(), DL.natural_frequencies()
    if "k_C4" in change or "I_f" in change:
        assert abs(f[1] / f0[1] - 1) > 1e-3      # these move the main resonance f_2
    if "zeta" in change:
        np.testing.assert_array_equal(f, f0)


def test_driveline_rejects_non_parameters():
    with pytest.raises(TypeError, match="params"):
        Driveline({"I_f": 0.138})
