"""The paper's 6-DOF driveline, Eqs. (1)-(2) and (7)-(9), in gauged relative coordinates.

Physical state theta = [theta_f, theta_h, theta_i, theta_ou, theta_o, theta_v] (Eq. 2):

    M theta'' + C theta' + K theta + f_n(theta, theta') = T_E(t)       (2a)

with M = diag(I_f, I_h, I_ie, I_ou, I_OG, I_VE2) (2b), K holding k_i and k_VE2 (2d), the
clutch torque T_C(delta_1, delta_1'), delta_1 = theta_f - theta_h, and the gear forces
F_g(rho_u), F_g(rho_e), rho_u = R_iu theta_i + R_ou theta_ou (= delta_4, Eq. 8),
rho_e = R_ie theta_i + R_oe theta_o (docs/model.md, section 3), plus the drag torques (2e).

Damping (docs/model.md, section 9): C = M Phi diag(2 zeta w_r) Phi^T M over the mass-normalised
elastic modes Phi of the linearised system (clutch at k_C4, both meshes at k_g); the
rigid-body mode r gets none.

Gauge (docs/model.md, section 10): K, C and f_n vanish on r = [1, 1, 1, -R_iu/R_ou, -R_ie/R_oe,
-R_ie/R_oe], so the motion splits into a rigid rotation and a vibration M-orthogonal to r.
Both solvers work on the vibration, in the five relative coordinates

    q = [delta_1 (rad), theta_h - theta_i (rad), rho_u (m), rho_e (m), theta_o - theta_v (rad)]

with theta = T q the unique state with D theta = q and r^T M theta = 0. The reduced
matrices T^T M T, T^T C T, T^T K T are regular for the HBM, and each nonlinear element
acts on one coordinate of q.
"""
from __future__ import annotations

import numpy as np
import scipy.linalg

from ..engine import forces
from ..engine.system import make_system
from .parameters import Parameters

Q_NAMES = ("delta_1", "theta_h-theta_i", "rho_u", "rho_e", "theta_o-theta_v")
# the nonlinear elements of Driveline.system(), in order: the clutch damper (on delta_1),
# the unloaded (rattling) mesh (rho_u = delta_4) and the engaged mesh (rho_e)
ELEMENT_NAMES = ("clutch", "mesh_u", "mesh_e")


def clutch_pars(params: Parameters):
    """The clutch law's parameter vector (:func:`geardyn.engine.forces.clutch_pars`,
    Table 3 and the smoothing factors and preloads of the text) of ``params``."""
    p = params
    return forces.clutch_pars(k_C=p.k_C, H=p.H, phi_p=p.phi_p, phi_n=p.phi_n,
                              sigma_C=p.sigma_C, sigma_H=p.sigma_H, T_Pr1=p.T_Pr1,
                              T_Pr2=p.T_Pr2, phi_Pr=p.phi_Pr)


def gear_pars(params: Parameters):
    """The gear mesh law's parameter vector (:func:`geardyn.engine.forces.gear_pars`) of
    ``params``: k_g, b, sigma_g."""
    return forces.gear_pars(k_g=params.k_g, b=params.b, sigma_g=params.sigma_g)


class Driveline:
    """The linear part, modes, gauge and reduced :class:`geardyn.engine.system.System`."""

    def __init__(self, params: Parameters):
        if not isinstance(params, Parameters):
            raise TypeError("params: expected geardyn.Parameters (see paper_parameters())")
        p = self.params = params
        self.M = np.diag([p.I_f, p.I_h, p.I_ie, p.I_ou, p.I_OG, p.I_VE2])
        self.K = np.zeros((6, 6))
        self.w_clutch = np.array([1.0, -1.0, 0, 0, 0, 0])
        self.w_shaft = np.array([0, 1.0, -1.0, 0, 0, 0])
        self.w_gu = np.array([0, 0, p.R_iu, p.R_ou, 0, 0])
        self.w_ge = np.array([0, 0, p.R_ie, 0, p.R_oe, 0])
        self.w_axle = np.array([0, 0, 0, 0, 1.0, -1.0])
        self.K += p.k_i * np.outer(self.w_shaft, self.w_shaft)
        self.K += p.k_VE2 * np.outer(self.w_axle, self.w_axle)
        self.K_lin = (self.K + p.k_C4 * np.outer(self.w_clutch, self.w_clutch)
                      + p.k_g * (np.outer(self.w_gu, self.w_gu) + np.outer(self.w_ge, self.w_ge)))
        self.r = np.array([1, 1, 1, -p.R_iu / p.R_ou, -p.R_ie / p.R_oe, -p.R_ie / p.R_oe])
        lam, Phi = scipy.linalg.eigh(self.K_lin, self.M)
        order = np.argsort(lam)
        lam, Phi = lam[order], Phi[:, order]
        # the rigid-body mode is the one closest to r (lam ~ 0); keep the 5 elastic modes
        self._omega = np.sqrt(np.clip(lam[1:], 0.0, None))
        self._Phi = Phi[:, 1:]
        self.C = self.M @ self._Phi @ np.diag(2 * p.zeta * self._omega) @ self._Phi.T @ self.M
        # relative coordinates q = D theta and the gauge r^T M theta = 0
        self.D = np.vstack([self.w_clutch, self.w_shaft, self.w_gu, self.w_ge, self.w_axle])
        A = np.vstack([self.D, self.r @ self.M])
        self.T = np.linalg.solve(A, np.vstack([np.eye(5), np.zeros((1, 5))]))
        self.loads = np.array([p.T_m, 0.0, -p.T_Di, p.T_Du, p.T_Do, p.T_DVE2])

    # ---------------------------------------------------------------- linear analysis
    def natural_frequencies(self) -> np.ndarray:
        """Elastic natural frequencies of the linearised system, Hz, ascending."""
        return self._omega / (2 * np.pi)

    def mode_shapes(self) -> np.ndarray:
        """Mass-normalised elastic mode shapes (6 x 5), columns match natural_frequencies()."""
        return self._Phi.copy()

    @property
    def omega_n(self) -> float:
        return self.params.omega_n

    @property
    def mesh_mass(self) -> float:
        """The equivalent mass m_eq (kg) of the unloaded gear pair, from Eqs. (1c)-(1d).

        The mesh force F_gu(rho_u) of the unloaded pair acts on the input shaft through
        -R_iu F_gu (Eq. 1c, inertia I_ie) and on the unloaded gear through -R_ou F_gu
        (Eq. 1d, inertia I_ou), so its relative coordinate rho_u = R_iu theta_i +
        R_ou theta_ou (= delta_4, Eq. 8) accelerates as

            rho_u'' = -(R_iu^2 / I_ie + R_ou^2 / I_ou) F_gu + (the other torques),

        i.e. like a mass m_eq = (R_iu^2 / I_ie + R_ou^2 / I_ou)^-1 on the mesh spring. The
        kinetic energy of the relative motion at a contact entry is 1/2 m_eq delta_4'^2
        (the vibro-impact energy of :func:`geardyn.driveline.measures.impacts`). Case IV:
        0.346 kg (the free gear's own R_ou^2/I_ou dominates: I_ou/R_ou^2 = 0.413 kg).
        """
        p = self.params
        return 1.0 / (p.R_iu ** 2 / p.I_ie + p.R_ou ** 2 / p.I_ou)

    def engine_torque(self, t, omega):
        """T_E(t) of Eq. (9) (docs/model.md, section 6) at excitation (firing) frequency omega."""
        p = self.params
        t = np.asarray(t, dtype=float)
        T = p.T_m + p.T_p * np.cos(omega * t + p.phi_E)
        for order, amp, ph in p.engine_orders:
            T = T + amp * np.cos(order * omega * t + ph)
        return T

    def to_physical(self, q):
        """theta = T q for q of shape (5,) or (5, n_s)."""
        return self.T @ np.asarray(q)

    # --------------------------------------------------------------- reduced system
    def system(self):
        """The reduced :class:`~geardyn.engine.system.System` in coordinates q (see module doc)."""
        p = self.params
        T = self.T
        Mq, Cq, Kq = T.T @ self.M @ T, T.T @ self.C @ T, T.T @ self.K @ T
        e = np.eye(5)
        elements = [(e[0], forces.KIND_CLUTCH, clutch_pars(p)),
                    (e[2], forces.KIND_GEAR, gear_pars(p)),
                    (e[3], forces.KIND_GEAR, gear_pars(p))]
        f_eng = T.T @ np.array([1.0, 0, 0, 0, 0, 0])
        harmonics = [(1.0, p.T_p * np.cos(p.phi_E) * f_eng, -p.T_p * np.sin(p.phi_E) * f_eng)]
        for order, amp, ph in p.engine_orders:
            harmonics.append((order, amp * np.cos(ph) * f_eng, -amp * np.sin(ph) * f_eng))
        x_scale = np.array([0.1, 0.01, p.b, p.b, 0.1])
        return make_system(Mq, Cq, Kq, elements, F0=T.T @ self.loads, harmonics=harmonics,
                           x_scale=x_scale, names=Q_NAMES,
                           outputs={"d4": e[2], "rho_e": e[3], "delta_1": e[0]},
                           omega_ref=p.omega_n)
