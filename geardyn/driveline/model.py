"""A torsional driveline model: inertias joined by shafts, clutch dampers and gear meshes.

Physical state theta (one angle per inertia, in the description's order):

    M theta'' + C theta' + K theta + sum_e w_e f_e(w_e theta, w_e theta') = F(t)

M = diag(J), K = sum over shafts k w w^T, each connection acting on the relative
coordinate u = w theta: ``theta_a - theta_b`` for a shaft or a clutch damper between
inertias a and b, ``R_a theta_a + R_b theta_b`` for a gear mesh of radii R_a, R_b (the
mesh's relative displacement, m; the paper's rho_u = delta_4, Eq. 8). The clutch damper
is the multi-stage law of Eqs. (3)-(6) and the mesh the backlash law of Eq. (7a)
(:mod:`geardyn.engine.forces`). The paper's 6-DOF driveline (Eqs. 1-2, 7-9) is one such
model: :func:`paper_description` writes its :class:`~geardyn.driveline.parameters.Parameters`
in this form, and ``geardyn/driveline/data/paper.toml`` is the same driveline as a file
(:mod:`geardyn.driveline.description`, tested equal).

Damping (docs/model.md, section 9): ``zeta`` puts C = M Phi diag(2 zeta w_r) Phi^T M over
the mass-normalised elastic modes Phi of the linearised system (a clutch at its last
stage's stiffness, a mesh at its k), the rigid-body mode getting none; a connection's
viscous ``c`` adds c w w^T.

Gauge (docs/model.md, section 10): the connections must form a tree over the inertias
(n - 1 of them, every inertia reached), so K, C and f vanish on one rigid-body mode r
(D r = 0, r = 1 on the first inertia), and the motion splits into a rigid rotation and a
vibration M-orthogonal to r. The solvers work on the vibration, in the n - 1 relative
coordinates q = D theta (the rows of D are the connections' w, in the description's
order) with theta = T q the unique state with D theta = q and r^T M theta = 0. Static
torques: an inertia's ``torque`` (signed) less its ``drag``, which resists the rotation
the torques drive (its sign follows r, the driven side of a mesh turning the other way,
and the sense of sum_j r_j torque_j: :func:`static_loads`).

**The model seam.** Every driveline-level entry point (``hbm_response``, ``hbm_sweep``,
``simulate``, ``simulate_sweep``, ``bifurcation``, ``rattle_map``, ``orbit_response``,
``orbit_bifurcation``) takes a :class:`Driveline` - or the paper's ``Parameters``, made
one by :func:`as_model` - and asks it only for:

* :meth:`Driveline.system` - the reduced :class:`~geardyn.engine.system.System` in q;
* :attr:`Driveline.observable` - the output name of the observed contact (the mesh whose
  rattle the regimes, impacts and ``d4_*`` columns measure: ``"d4"`` in the paper's model),
  its backlash :attr:`Driveline.b` and equivalent mass :attr:`Driveline.mesh_mass`;
* :attr:`Driveline.omega_n` - the frequency that normalises w (w_bar = w / omega_n);
* :attr:`Driveline.parameters`, :meth:`Driveline.value` and :meth:`Driveline.at` - its
  named scalar parameters, their nominal values (the ratios' denominators) and a changed
  copy (damping rebuilt);
* :meth:`Driveline.describe` - a plain dict of what defines it, for results' settings.
"""
from __future__ import annotations

import copy
import math

import numpy as np
import scipy.linalg

from ..engine import forces
from ..engine.system import make_system
from .parameters import Parameters

# default characteristic sizes of a connection's coordinate (Newton and RK scaling)
DEFAULT_SCALE = {"clutch": 0.1, "shaft": 0.01}


def clutch_pars(params: Parameters):
    """The clutch law's parameter vector (:func:`geardyn.engine.forces.clutch_pars`,
    Table 3 and the smoothing factors and preloads of the text) of the paper's ``params``."""
    p = params
    return forces.clutch_pars(k_C=p.k_C, H=p.H, phi_p=p.phi_p, phi_n=p.phi_n,
                              sigma_C=p.sigma_C, sigma_H=p.sigma_H, T_Pr1=p.T_Pr1,
                              T_Pr2=p.T_Pr2, phi_Pr=p.phi_Pr, hysteresis=p.hysteresis)


def gear_pars(params: Parameters):
    """The gear mesh law's parameter vector (:func:`geardyn.engine.forces.gear_pars`) of the
    paper's ``params``: k_g, b, sigma_g."""
    return forces.gear_pars(k_g=params.k_g, b=params.b, sigma_g=params.sigma_g)


def paper_description(params: Parameters) -> dict:
    """The paper's driveline (Eqs. 1-2, 7-9; Tables 2-4) with ``params``, as a description
    (:mod:`geardyn.driveline.description`): six inertias, the clutch damper, the input
    shaft, the unloaded (rattling) and the engaged mesh, and the drive shaft."""
    p = params
    if not isinstance(p, Parameters):
        raise TypeError("params: expected geardyn.Parameters (see paper_parameters()), got "
                        f"{type(p).__name__}")
    inertia = [dict(name="flywheel", J=p.I_f, torque=p.T_m, drag=0.0),
               dict(name="hub", J=p.I_h, torque=0.0, drag=0.0),
               dict(name="input_shaft", J=p.I_ie, torque=0.0, drag=p.T_Di),
               dict(name="unloaded_gear", J=p.I_ou, torque=0.0, drag=p.T_Du),
               dict(name="output_shaft", J=p.I_OG, torque=0.0, drag=p.T_Do),
               dict(name="vehicle", J=p.I_VE2, torque=0.0, drag=p.T_DVE2)]
    mesh = dict(type="mesh", k=p.k_g, b=p.b, sigma=p.sigma_g, c=0.0, scale=p.b)
    connection = [
        dict(type="clutch", name="clutch", between=("flywheel", "hub"), k=p.k_C, H=p.H,
             phi_p=p.phi_p, phi_n=p.phi_n, sigma_C=p.sigma_C, sigma_H=p.sigma_H,
             T_Pr1=p.T_Pr1, T_Pr2=p.T_Pr2, phi_Pr=p.phi_Pr, hysteresis=p.hysteresis,
             c=0.0, scale=0.1,
             coordinate="delta_1", output="delta_1"),
        dict(type="shaft", name="shaft_i", between=("hub", "input_shaft"), k=p.k_i,
             c=0.0, scale=0.01, coordinate="theta_h-theta_i", output=None),
        dict(mesh, name="mesh_u", between=("input_shaft", "unloaded_gear"),
             radii=(p.R_iu, p.R_ou), coordinate="rho_u", output="d4"),
        dict(mesh, name="mesh_e", between=("input_shaft", "output_shaft"),
             radii=(p.R_ie, p.R_oe), coordinate="rho_e", output="rho_e"),
        dict(type="shaft", name="shaft_VE2", between=("output_shaft", "vehicle"),
             k=p.k_VE2, c=0.0, scale=0.1, coordinate="theta_o-theta_v", output=None)]
    excitation = [dict(name="engine", on="flywheel", order=1.0, amplitude=p.T_p,
                       phase=p.phi_E)]
    excitation += [dict(name=f"engine_order_{k + 2}", on="flywheel", order=o, amplitude=a,
                        phase=ph) for k, (o, a, ph) in enumerate(p.engine_orders)]
    return dict(name="paper", omega_ref=p.omega_n, observe="mesh_u", balance=None,
                zeta=p.zeta, inertia=inertia, connection=connection, excitation=excitation)


def as_model(params, name="params") -> "Driveline":
    """The model of an entry point's ``params``: a :class:`Driveline` as it is, the paper's
    :class:`~geardyn.driveline.parameters.Parameters` as ``Driveline(params)``."""
    if isinstance(params, Driveline):
        return params
    if isinstance(params, Parameters):
        return Driveline(params)
    raise TypeError(f"{name}: expected geardyn.Parameters (paper_parameters()) or a "
                    f"Driveline (load_driveline(...)), got {type(params).__name__}")


class Driveline:
    """A driveline model (module docstring): its linear part, modes, gauge and reduced
    :class:`~geardyn.engine.system.System`.

    ``Driveline(params)`` is the paper's driveline for :class:`Parameters` (``.params``
    keeps them, and its named parameters are theirs: ``T_Du``, ``zeta``, ``k_C4`` ...);
    :func:`geardyn.load_driveline` builds one from a description file, whose named
    parameters are ``"<entry>.<field>"`` (``"mesh.b"``, ``"clutch.k[-1]"``,
    ``"zeta"``).
    """

    def __init__(self, params, *, _spec=None, _raw=None, _source=None):
        if _spec is None:
            _spec = paper_description(params)
            self.params = params
        else:
            self.params = None
        self.spec, self.raw = _spec, _raw
        self.source = _source or _spec["name"]
        s = _spec
        names = [i["name"] for i in s["inertia"]]
        index = {n: k for k, n in enumerate(names)}
        n = len(names)
        self.inertia_names = tuple(names)
        self.M = np.diag([float(i["J"]) for i in s["inertia"]])
        self.w = {}
        for c in s["connection"]:
            a, b = (index[x] for x in c["between"])
            w = np.zeros(n)
            if c["type"] == "mesh":
                w[a], w[b] = c["radii"]
            else:
                w[a], w[b] = 1.0, -1.0
            self.w[c["name"]] = w
        conns = s["connection"]
        self.K = np.zeros((n, n))
        for c in conns:
            if c["type"] == "shaft":
                self.K += c["k"] * np.outer(self.w[c["name"]], self.w[c["name"]])
        self.K_lin = self.K
        for c in conns:
            if c["type"] != "shaft":
                k_lin = c["k"][-1] if c["type"] == "clutch" else c["k"]
                self.K_lin = self.K_lin + k_lin * np.outer(self.w[c["name"]], self.w[c["name"]])
        self.r = _rigid_mode(n, [(index[c["between"][0]], index[c["between"][1]],
                                  self.w[c["name"]]) for c in conns])
        lam, Phi = scipy.linalg.eigh(self.K_lin, self.M)
        order = np.argsort(lam)
        lam, Phi = lam[order], Phi[:, order]
        # the rigid-body mode is the one closest to r (lam ~ 0); keep the n - 1 elastic ones
        self._omega = np.sqrt(np.clip(lam[1:], 0.0, None))
        self._Phi = Phi[:, 1:]
        self.C = np.zeros((n, n))
        if s["zeta"]:
            self.C = self.M @ self._Phi @ np.diag(2 * s["zeta"] * self._omega) @ self._Phi.T \
                @ self.M
        for c in conns:
            if c.get("c"):
                self.C = self.C + c["c"] * np.outer(self.w[c["name"]], self.w[c["name"]])
        # relative coordinates q = D theta and the gauge r^T M theta = 0
        self.D = np.vstack([self.w[c["name"]] for c in conns])
        A = np.vstack([self.D, self.r @ self.M])
        self.T = np.linalg.solve(A, np.vstack([np.eye(n - 1), np.zeros((1, n - 1))]))
        self.loads = static_loads(s["inertia"], self.r)

    # ------------------------------------------------------------------- the seam
    @property
    def name(self) -> str:
        return self.spec["name"]

    @property
    def observed(self) -> dict:
        """The description entry of the observed contact (a mesh)."""
        return next(c for c in self.spec["connection"] if c["name"] == self.spec["observe"])

    @property
    def observable(self) -> str:
        """The output name of the observed contact's relative displacement (``"d4"``)."""
        c = self.observed
        return c.get("output") or c["name"]

    @property
    def b(self) -> float:
        """The observed contact's backlash (total, m)."""
        return float(self.observed["b"])

    @property
    def omega_n(self) -> float:
        """The frequency (rad/s) that normalises w: w_bar = w / omega_n."""
        return float(self.spec["omega_ref"])

    @property
    def mesh_mass(self) -> float:
        """The equivalent mass m_eq (kg) of the observed mesh, from the equations of its two
        inertias (Eqs. 1c-1d for the paper's unloaded pair).

        The mesh force F(rho) acts on inertia a through -R_a F and on b through -R_b F, so
        rho = R_a theta_a + R_b theta_b accelerates as

            rho'' = -(R_a^2 / J_a + R_b^2 / J_b) F + (the other torques),

        like a mass m_eq = (R_a^2 / J_a + R_b^2 / J_b)^-1 on the mesh spring. The kinetic
        energy of the relative motion at a contact entry is 1/2 m_eq rho'^2 (the
        vibro-impact energy of :func:`geardyn.driveline.measures.impacts`). The paper's
        Case IV: 0.346 kg (the free gear's own R_ou^2/I_ou dominates: I_ou/R_ou^2 = 0.413 kg).
        """
        c = self.observed
        J = {i["name"]: i["J"] for i in self.spec["inertia"]}
        (Ra, Rb), (a, b) = c["radii"], c["between"]
        return 1.0 / (Ra ** 2 / J[a] + Rb ** 2 / J[b])

    @property
    def parameters(self) -> tuple:
        """The names :meth:`value` and :meth:`at` accept."""
        if self.params is not None:
            return _paper_parameter_names()
        from .description import parameter_names
        return parameter_names(self.spec)

    def value(self, parameter: str) -> float:
        """The value of the named scalar parameter ``parameter``."""
        if self.params is not None:
            _check_paper_parameter(parameter)
            return float(self.params.k_C4 if parameter == "k_C4" else
                         self.params.H[-1] if parameter == "H4" else
                         getattr(self.params, parameter))
        from .description import get_value
        return get_value(self.spec, parameter)

    def at(self, parameter: str, value: float) -> "Driveline":
        """This driveline with ``parameter`` set to ``value`` (validated; damping rebuilt)."""
        if self.params is not None:
            _check_paper_parameter(parameter)
            return Driveline(self.params.replace(**{parameter: float(value)}))
        from .description import build, set_value
        return build(set_value(self.raw, parameter, value, self.source), self.source)

    def describe(self) -> dict:
        """What defines this model, as plain JSON-able values (results' settings)."""
        if self.params is not None:
            return self.params.as_dict()
        return _plain(self.spec)

    # ---------------------------------------------------------------- linear analysis
    def natural_frequencies(self) -> np.ndarray:
        """Elastic natural frequencies of the linearised system, Hz, ascending."""
        return self._omega / (2 * np.pi)

    def mode_shapes(self) -> np.ndarray:
        """Mass-normalised elastic mode shapes (n x n-1), columns match natural_frequencies()."""
        return self._Phi.copy()

    def rate_frequencies(self) -> np.ndarray:
        """A characteristic rate (rad/s) per coordinate q, for the true-orbit tracer's
        scaling: for every mesh coordinate the lowest of the mesh modes (the elastic modes
        that move some mesh most, mass-normalised: the paper's 4th mode), 0 (the excitation
        frequency) for the others."""
        meshes = [k for k, c in enumerate(self.spec["connection"]) if c["type"] == "mesh"]
        out = np.zeros(len(self.spec["connection"]))
        if meshes:
            modal = np.abs(self.D @ self._Phi)       # the coordinates' moves per mode
            out[meshes] = min(self._omega[int(np.argmax(modal[k]))] for k in meshes)
        return out

    def engine_torque(self, t, omega):
        """The excited inertias' torque (static torque and every excitation entry on the
        first excited inertia; the paper's T_E(t) of Eq. 9, docs/model.md, section 6) at
        excitation frequency omega."""
        ex = self.spec["excitation"]
        on = ex[0]["on"] if ex else self.spec["inertia"][0]["name"]
        t = np.asarray(t, dtype=float)
        T = next(i["torque"] for i in self.spec["inertia"] if i["name"] == on) + 0.0 * t
        for e in ex:
            if e["on"] == on:
                T = T + e["amplitude"] * np.cos(e["order"] * omega * t + e["phase"])
        return T

    def to_physical(self, q):
        """theta = T q for q of shape (n-1,) or (n-1, n_s)."""
        return self.T @ np.asarray(q)

    # --------------------------------------------------------------- reduced system
    def system(self):
        """The reduced :class:`~geardyn.engine.system.System` in coordinates q (module doc)."""
        s, T = self.spec, self.T
        conns = s["connection"]
        Mq, Cq, Kq = T.T @ self.M @ T, T.T @ self.C @ T, T.T @ self.K @ T
        e = np.eye(len(conns))
        elements, outputs, x_scale = [], {}, []
        for k, c in enumerate(conns):
            if c["type"] == "clutch":
                elements.append((e[k], forces.KIND_CLUTCH, forces.clutch_pars(
                    k_C=c["k"], H=c["H"], phi_p=c["phi_p"], phi_n=c["phi_n"],
                    sigma_C=c["sigma_C"], sigma_H=c["sigma_H"], T_Pr1=c["T_Pr1"],
                    T_Pr2=c["T_Pr2"], phi_Pr=c["phi_Pr"], hysteresis=c["hysteresis"])))
            elif c["type"] == "mesh":
                elements.append((e[k], forces.KIND_GEAR,
                                 forces.gear_pars(k_g=c["k"], b=c["b"], sigma_g=c["sigma"])))
            if c.get("output") or c["type"] != "shaft":
                outputs[c.get("output") or c["name"]] = e[k]
            x_scale.append(c.get("scale") or (c["b"] if c["type"] == "mesh"
                                              else DEFAULT_SCALE[c["type"]]))
        index = {i["name"]: k for k, i in enumerate(s["inertia"])}
        harmonics = []
        for x in s["excitation"]:
            f = T.T @ np.eye(len(s["inertia"]))[index[x["on"]]]
            a, ph = x["amplitude"], x["phase"]
            harmonics.append((x["order"], a * np.cos(ph) * f, -a * np.sin(ph) * f))
        names = tuple(c.get("coordinate") or c["name"] for c in conns)
        return make_system(Mq, Cq, Kq, elements, F0=T.T @ self.loads, harmonics=harmonics,
                           x_scale=np.array(x_scale), names=names, outputs=outputs,
                           omega_ref=self.omega_n, observed=self.observable)


def drag_direction(inertia, r) -> float:
    """+1 or -1: the sense of the rigid rotation the static torques drive (the sign of
    sum_j r_j torque_j; +1 when they do none), which every drag resists."""
    drive = sum(rj * i["torque"] for i, rj in zip(inertia, r))
    return -1.0 if drive < 0 else 1.0


def static_loads(inertia, r) -> np.ndarray:
    """The static torque on each inertia: its ``torque`` less its ``drag``, which resists
    the rotation (module docstring): -drag * s * sign(r_j), s = :func:`drag_direction`."""
    s = drag_direction(inertia, r)
    return np.array([i["torque"] - i["drag"] * (s * math.copysign(1.0, rj))
                     for i, rj in zip(inertia, r)])


def _rigid_mode(n, edges):
    """The rigid-body mode r of a tree of connections (D r = 0, r = 1 on inertia 0): each
    connection fixes one inertia's r from the other's (w_a r_a + w_b r_b = 0)."""
    r = np.full(n, np.nan)
    r[0] = 1.0
    todo = list(edges)
    while todo:
        rest = []
        for a, b, w in todo:
            if not math.isnan(r[a]) and math.isnan(r[b]):
                r[b] = -(w[a] / w[b]) * r[a]
            elif not math.isnan(r[b]) and math.isnan(r[a]):
                r[a] = -(w[b] / w[a]) * r[b]
            elif math.isnan(r[a]) and math.isnan(r[b]):
                rest.append((a, b, w))
        if len(rest) == len(todo):
            break
        todo = rest
    return r


_PAPER_SCALARS = None


def _paper_parameter_names() -> tuple:
    global _PAPER_SCALARS
    if _PAPER_SCALARS is None:
        import dataclasses
        from .parameters import DERIVED
        _PAPER_SCALARS = tuple(
            f.name for f in dataclasses.fields(Parameters)
            if f.type in ("float", float) and f.name not in DERIVED) + ("k_C4", "H4")
    return _PAPER_SCALARS


def _check_paper_parameter(parameter):
    names = _paper_parameter_names()
    if not isinstance(parameter, str) or parameter not in names:
        raise ValueError(f"parameter: {parameter!r} is not a scalar parameter of the paper's "
                         f"driveline (one of {', '.join(names)})")


def _plain(v):
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return copy.copy(v)
