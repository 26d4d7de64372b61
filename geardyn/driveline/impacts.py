"""Impact and energy measures of a steady motion of the driveline, HBM and NS alike.

The columns :data:`COLUMNS` of every frequency response, sweep and bifurcation table
(:mod:`geardyn.driveline.response`, :mod:`geardyn.driveline.diagrams`), per excitation
period T:

* ``impacts_drive``, ``impacts_coast`` - impacts on the drive and the coast flank of the
  unloaded pair (:func:`geardyn.driveline.measures.impacts`: contact entries located on
  the cubic Hermite interpolant, counted only after a free flight that left the flank by
  more than ``REGIME_TOL``, so a regime "none" has none);
* ``impact_energy`` (J) - the vibro-impact energy, sum over the period's impacts of
  1/2 m_eq delta_4'^2 at contact entry, m_eq = (R_iu^2/I_ie + R_ou^2/I_ou)^-1 the pair's
  equivalent mass (:attr:`geardyn.driveline.model.Driveline.mesh_mass`, Eqs. 1c-1d);
* ``rattle_power`` (W) - impact_energy / T: the mean energy per impact times the impacts
  per second; ``impact_speed_max`` (m/s) the largest entry speed |delta_4'|;
* ``energy_input`` (J) - the work of the engine torque (and the constant loads) on the
  motion, int F^T q' dt in the reduced coordinates (:mod:`geardyn.engine.energy`);
  ``dissipated_damping``, ``dissipated_clutch``, ``dissipated_mesh`` (J) - the energy
  dissipated by the modal damping (int q'^T C q' dt), the clutch hysteresis (int T_C
  delta_1' dt) and the two meshes (int F_g rho' dt, both meshes: elastic laws, so ~0 - a
  check); ``energy_residual`` - (input - dissipations - change of stored energy) /
  |input|, the closure of the balance (see below).

Where the samples come from (one implementation, :func:`motion_measures`, behind both):

* HBM (:func:`hbm_measures`): the harmonics synthesised with their first and second
  derivatives on ``IMPACT_SAMPLES`` samples per excitation period over the base period
  eta T (periodic window). Its energy residual measures the AFT's quadrature against the
  fine grid: a harmonic-balance solution satisfies the Galerkin-projected balance by
  construction (:mod:`geardyn.engine.energy`), so the truncation error of the point (how
  far it is from an orbit: ``return_residual``) does not show in the residual; it shows
  in the comparison with NS.
* NS (:func:`ns_measures`): the dense output of the integration on the same grid over the
  recorded periods (collected while the steady state is sought:
  ``SteadyOptions.dense_samples``, no period integrated twice), the accelerations from
  the equations of motion; a window that is not periodic (an irregular motion) keeps the
  change of stored energy in the balance. Its residual measures the integration and
  quadrature error.
"""
from __future__ import annotations

import numpy as np

from ..engine import forces, hbm
from ..engine.energy import accelerations, element_mass, energy_balance
from .measures import impacts

IMPACT_SAMPLES = 2048        # samples per excitation period of every impact/energy measure
COLUMNS = ("impacts_drive", "impacts_coast", "impact_energy", "rattle_power",
           "impact_speed_max", "energy_input", "dissipated_damping", "dissipated_clutch",
           "dissipated_mesh", "energy_residual")
NAN_ROW = dict.fromkeys(COLUMNS, np.nan)


def _element_columns(system, elements):
    """dissipated_clutch / dissipated_mesh from the element works (J), sorted by the
    elements' force laws (for the driveline, Driveline ELEMENT_NAMES: clutch, mesh_u,
    mesh_e); NaN for a column without an element of its law."""
    out = {"dissipated_clutch": np.nan, "dissipated_mesh": np.nan}
    for e, kind in enumerate(system.kinds):
        col = {forces.KIND_CLUTCH: "dissipated_clutch",
               forces.KIND_GEAR: "dissipated_mesh"}.get(int(kind))
        if col is not None:
            out[col] = float(elements[e]) + (0.0 if np.isnan(out[col]) else out[col])
    return out


def gear_element(system, output=None):
    """Index of the gear element acting on ``output`` (default: the system's observed
    output, the paper's unloaded mesh), or None."""
    c = system.outputs.get(output or system.observed)
    if c is None:
        return None
    for e in range(system.n_el):
        if np.allclose(system.W[e], c):
            return e
    return None


def motion_measures(system, t, w, x, xd, b, m_eq=None, periods=1, periodic=True, xdd=None,
                    output=None) -> dict:
    """The :data:`COLUMNS` of a sampled motion (per excitation period; module docstring).

    ``t`` (N,) uniform times over ``periods`` excitation periods of 2 pi / ``w``;
    ``x``, ``xd`` (and ``xdd``) (N, n) in the System's coordinates; ``periodic`` as in
    :func:`geardyn.engine.energy.energy_balance`. ``b`` the backlash (m) and ``m_eq`` the
    equivalent mass (kg; default 1 / (W_e M^-1 W_e^T) of the gear element on ``output``,
    which for the driveline is :attr:`~geardyn.driveline.model.Driveline.mesh_mass`).
    The element works are sorted by law: clutch -> ``dissipated_clutch``, gear meshes ->
    ``dissipated_mesh``.
    """
    output = output or system.observed
    c = system.output(output)
    if m_eq is None:
        e = gear_element(system, output)
        m_eq = element_mass(system, e) if e is not None else np.nan
    T = 2 * np.pi / w
    imp = impacts(x @ c, xd @ c, b, m_eq if np.isfinite(m_eq) else 1.0, T, periods,
                  rhoddot=None if xdd is None else xdd @ c, periodic=periodic)
    eb = energy_balance(system, t, w, x, xd, periodic=periodic).per(periods)
    energy = imp.energy if np.isfinite(m_eq) else np.nan
    row = dict(impacts_drive=imp.drive, impacts_coast=imp.coast, impact_energy=energy,
               rattle_power=energy / T, impact_speed_max=imp.speed_max,
               energy_input=eb.work_in, dissipated_damping=eb.damping,
               energy_residual=eb.residual)
    row.update(_element_columns(system, eb.elements))
    return {k: row[k] for k in COLUMNS}


def hbm_samples(basis, X, w, samples=IMPACT_SAMPLES):
    """(t, x, x', x'') of the harmonics X (``basis`` layout) at excitation frequency w on
    ``samples`` points per excitation period over the base period eta T."""
    N = basis.eta * int(samples)
    cache = basis.__dict__.setdefault("_impact_synthesis", {})
    if N not in cache:
        tau = 2 * np.pi * np.arange(N) / N
        E = basis.synthesis(tau)
        cache.clear()
        cache[N] = (tau, E, E @ basis.D, E @ basis.D2)
    tau, E, ED, ED2 = cache[N]
    X = np.asarray(X, float).reshape(basis.H, -1)
    W = w / basis.eta
    return tau / W, E @ X, W * (ED @ X), W * W * (ED2 @ X)


def hbm_measures(system, basis, X, w, b, m_eq=None, samples=IMPACT_SAMPLES, **kw) -> dict:
    """:data:`COLUMNS` of the HBM solution X (``basis`` layout) at w (rad/s): the time
    reconstruction (:func:`hbm_samples`), a periodic window of eta excitation periods."""
    t, x, xd, xdd = hbm_samples(basis, X, w, samples)
    return motion_measures(system, t, w, x, xd, b, m_eq, basis.eta, True, xdd, **kw)


def full_layout_measures(system, full, X, w, b, m_eq=None, samples=IMPACT_SAMPLES) -> dict:
    """:func:`hbm_measures` of harmonics in the (nmax, eta) layout of ``full``, synthesised
    in its sub-harmonic-free subspace when X has no sub-harmonics (one period, not eta)."""
    X = np.asarray(X, float).reshape(full.H, -1)
    if full.eta > 1 and hbm.is_T_periodic(X, full):
        return hbm_measures(system, full.reduced(), hbm.to_reduced(X, full), w, b, m_eq,
                            samples)
    return hbm_measures(system, full, X, w, b, m_eq, samples)


def branch_measures(br, b, m_eq=None, samples=IMPACT_SAMPLES, systems=None) -> dict:
    """:data:`COLUMNS` (arrays, one value per point) of every point of a
    :class:`~geardyn.engine.continuation.Branch`; ``systems`` (one per point) for a branch
    in a model parameter, whose points have different Systems."""
    rows = [hbm_measures(br.system if systems is None else systems[i], br.basis, br.X[i],
                         br.w[i], b, m_eq, samples) for i in range(len(br))]
    return {k: np.array([r[k] for r in rows], float) for k in COLUMNS}


def ns_measures(system, w, y, periods, b, m_eq=None) -> dict:
    """:data:`COLUMNS` of an integrated window: ``y`` (N + 1, 2n) dense samples [x, x']
    uniform over ``periods`` excitation periods at w, both ends included (the recorded
    periods of a steady-state search, :attr:`geardyn.engine.steady.SteadyResult.samples`).
    The accelerations come from the equations of motion; the window is not assumed
    periodic (the change of stored energy stays in the balance)."""
    y = np.asarray(y, float)
    n = system.n
    if y.ndim != 2 or y.shape[1] != 2 * n or y.shape[0] < 3:
        return dict(NAN_ROW)
    T = 2 * np.pi / w
    t = np.arange(y.shape[0]) * (periods * T / (y.shape[0] - 1))
    x, xd = y[:, :n], y[:, n:]
    xdd = accelerations(system, t, w, x, xd)
    return motion_measures(system, t, w, x, xd, b, m_eq, periods, False, xdd)
