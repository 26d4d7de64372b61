"""What the paper reads off a response: max/mean/min of delta_4 and the impact regime.

Regimes (docs/model.md, section 14), with one tolerance ``REGIME_TOL`` used everywhere:

* ``"none"``   - delta_4 stays on the drive flank: min delta_4 >= b/2 - REGIME_TOL;
* ``"single"`` - it leaves b/2 but does not reach the coast flank:
  -b/2 + REGIME_TOL < min delta_4 < b/2 - REGIME_TOL;
* ``"double"`` - it reaches the coast flank: min delta_4 <= -b/2 + REGIME_TOL.

REGIME_TOL = 0.1 um (0.2 % of b/2): far above the smoothing width of the mesh law
(1/sigma_g = 1e-4 um) and the HBM truncation ripple on a resting flank, far below the
static mesh compression under drag (T_Du/(R_ou k_g) = 0.75 um for Case IV).

Impacts (:func:`impacts`, :class:`Impacts`): per excitation period, the impacts on the
drive and the coast flank, the relative velocity delta_4' at each contact entry, the
vibro-impact energy (1/2 m_eq delta_4'^2 summed over the period's impacts, m_eq the pair's
equivalent mass, :attr:`geardyn.driveline.model.Driveline.mesh_mass`) and the rattle power.
One implementation, fed by the HBM's synthesis and the NS's dense output alike
(:mod:`geardyn.driveline.impacts`); its impact counts agree with the regimes: a free flight
counts only when it left the flank by more than ``REGIME_TOL``.
"""
import dataclasses

import numpy as np

REGIME_TOL = 1e-7  # m


def classify_regime(d4_min, b, tol=REGIME_TOL):
    """Impact regime from the minimum of delta_4 (metres) and the backlash b (metres)."""
    d4_min = float(d4_min)
    if not np.isfinite(d4_min):
        raise ValueError(f"d4_min: must be finite, got {d4_min!r}")
    if d4_min <= -0.5 * b + tol:
        return "double"
    if d4_min < 0.5 * b - tol:
        return "single"
    return "none"


# ----------------------------------------------------------------------------- impacts
@dataclasses.dataclass(frozen=True)
class Impacts:
    """The impacts of a sampled motion of the unloaded gear pair (:func:`impacts`).

    ``drive``, ``coast``: impacts per excitation period on each flank; ``times`` (s from
    the window start), ``velocities`` (delta_4' at each contact entry, m/s: > 0 on the
    drive flank, < 0 on the coast flank) and ``flanks`` (+1 drive, -1 coast) of every
    counted impact, in time order; ``energy``: the vibro-impact energy per excitation
    period, sum of 1/2 m_eq delta_4'^2 over the impacts of the window / ``periods`` (J);
    ``power``: the rattle power ``energy / T`` (W) = mean energy per impact x impacts per
    second; ``speed_max``: the largest entry speed |delta_4'| (m/s, 0 without impacts);
    ``periods``: excitation periods in the window; ``grazes``: contact entries not counted
    (the free flight before them stayed within ``tol`` of the flank).
    """
    drive: float
    coast: float
    times: np.ndarray
    velocities: np.ndarray
    flanks: np.ndarray
    energy: float
    power: float
    speed_max: float
    periods: int
    grazes: int


def _hermite_coefficients(p, m, h):
    """Cubic coefficients (a3, a2, a1, a0) in s in [0, 1] of the Hermite interpolant of the
    values p[j], p[j+1] with slopes m[j], m[j+1] (per unit time) on each interval."""
    p0, p1, m0, m1 = p[:-1], p[1:], h * m[:-1], h * m[1:]
    return (2 * p0 + m0 - 2 * p1 + m1, -3 * p0 - 2 * m0 + 3 * p1 - m1, m0, p0)


def _cubic(c, j, s):
    a3, a2, a1, a0 = c
    return ((a3[j] * s + a2[j]) * s + a1[j]) * s + a0[j]


def _cubic_slope(c, j, s):
    a3, a2, a1, _ = c
    return (3 * a3[j] * s + 2 * a2[j]) * s + a1[j]


def _breakpoints(c):
    """Per interval the breakpoints [0, e_1, e_2, 1] (n_intervals, 4), e_1 <= e_2 the
    roots in (0, 1) of the cubic's derivative (1.0 where there are none: zero-length
    pieces), so that the cubic is monotone between consecutive breakpoints."""
    a3, a2, a1, _ = c
    A, B, C = 3 * a3, 2 * a2, a1
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = B * B - 4 * A * C
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        q = -0.5 * (B + np.copysign(sq, B))      # stable roots of A s^2 + B s + C
        r1, r2 = q / A, C / q
        lin = np.abs(A) <= 1e-14 * (np.abs(B) + np.abs(C) + 1e-300)
        r1 = np.where(lin, -C / B, r1)
        r2 = np.where(lin, np.nan, r2)
    r1 = np.where(np.isfinite(r1) & (r1 > 0) & (r1 < 1), r1, 1.0)
    r2 = np.where(np.isfinite(r2) & (r2 > 0) & (r2 < 1), r2, 1.0)
    one = np.ones_like(a3)
    return np.column_stack([0 * one, np.minimum(r1, r2), np.maximum(r1, r2), one])


def _values(c, S):
    """The cubic of every interval at its breakpoints S (n_intervals, 4)."""
    a3, a2, a1, a0 = (v[:, None] for v in c)
    return ((a3 * S + a2) * S + a1) * S + a0


def _crossings(c, S, G, level):
    """Every crossing of ``level`` by the piecewise cubic: arrays (interval, s, upward).

    The cubic is monotone between the breakpoints ``S`` (values ``G``); a piece crosses
    when its ends lie on different sides (">= level" counts as above) and the crossing is
    located by bisection and Newton on it (all pieces at once). A crossing at an interval's start
    belongs to the interval before it (half-open pieces (s_a, s_b])."""
    above = G >= level
    j, k = np.nonzero(above[:, :-1] != above[:, 1:])
    if not j.size:
        return j, np.zeros(0), np.zeros(0, bool)
    lo, hi = S[j, k].copy(), S[j, k + 1].copy()
    up = G[j, k + 1] > G[j, k]
    for _ in range(12):                   # bisection to 2^-12 of the piece ...
        mid = 0.5 * (lo + hi)
        go_right = ((_cubic(c, j, mid) - level) < 0) == up      # the root lies above mid
        lo = np.where(go_right, mid, lo)
        hi = np.where(go_right, hi, mid)
    s = 0.5 * (lo + hi)
    for _ in range(4):                    # ... then Newton, kept in the bracket
        d = _cubic_slope(c, j, s)
        step = np.where(d != 0, (_cubic(c, j, s) - level) / np.where(d != 0, d, 1.0), 0.0)
        s = np.clip(s - step, lo, hi)
    return j, s, up


def impacts(rho, rhodot, b, m_eq, period, periods=1, rhoddot=None, periodic=True,
            tol=REGIME_TOL) -> Impacts:
    """Impacts of the gear pair from uniform samples of delta_4 = rho (m) and its rate.

    The one implementation behind every impact column (HBM: the synthesis of the
    harmonics and of their derivatives; NS: the dense output of the integration).
    ``rho``, ``rhodot`` (and optionally ``rhoddot``, m/s^2) are samples on a uniform grid
    covering ``periods`` whole excitation periods of length ``period`` (s):
    ``periodic=True`` - N samples t_j = j periods T / N of a periodic motion (the window
    wraps, the end sample not repeated); ``periodic=False`` - N + 1 samples including both
    ends of the window [0, periods T].

    Contact entries are located between the samples on the cubic Hermite interpolant of
    rho with the slopes rho': a **drive-flank entry** is rho crossing +b/2 upwards, a
    **coast-flank entry** rho crossing -b/2 downwards (exits: the opposite crossings). The
    entry velocity is the derivative of that cubic at the crossing, averaged, when
    ``rhoddot`` is given, with the Hermite interpolant of rho' with the slopes rho''.
    Accuracy: the contact force switches on at the entry, so the third derivative of rho
    jumps there (by -omega_c^2 v for a contact spring of frequency omega_c) and the
    interval holding the entry is not smooth: the entry time is located to
    O(omega_c^2 h^3) and each velocity estimate alone to O((omega_c h)^2) relative, their
    leading errors being equal and opposite, so that the average is O(h^4) (measured on
    the free mass in a clearance, tests/driveline/test_impacts.py: relative entry-velocity
    error <= 5.8e-4 for either estimate and 6e-6 for the average at omega_c h = 0.25, the
    driveline's value at the default 2048 samples per period; 2.3e-6 and 9e-11 at
    omega_c h = 0.016). An entry counts as an impact only when the
    free flight before it (since the previous exit, or the window start) left the flank it
    ends on by more than ``tol`` (:data:`REGIME_TOL`: min rho < b/2 - tol before a drive
    impact, max rho > -b/2 + tol before a coast impact; a flight from the other flank
    always does), so that micro-separations within the tolerance (an HBM ripple on a
    resting flank) are not impacts and a response of regime "none" has none.

    Energies: each impact carries the kinetic energy of the relative motion at contact
    entry, 1/2 m_eq delta_4'^2, with ``m_eq`` the pair's equivalent mass (kg; for the
    driveline :attr:`geardyn.driveline.model.Driveline.mesh_mass`). Returns
    :class:`Impacts` (per excitation period).
    """
    rho = np.asarray(rho, dtype=float).ravel()
    rhodot = np.asarray(rhodot, dtype=float).ravel()
    if rho.shape != rhodot.shape or rho.size < 2 + (not periodic):
        raise ValueError(f"rho, rhodot: equal-length sample arrays expected, got {rho.shape} "
                         f"and {rhodot.shape}")
    if rhoddot is not None:
        rhoddot = np.asarray(rhoddot, dtype=float).ravel()
        if rhoddot.shape != rho.shape:
            raise ValueError("rhoddot: must have the shape of rho")
    for name, v in (("b", b), ("m_eq", m_eq), ("period", period)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be a positive number, got {v!r}")
    periods = int(periods)
    if periods < 1:
        raise ValueError(f"periods: must be a positive integer, got {periods!r}")
    if periodic:                                  # close the loop: interval N-1 -> 0
        rho = np.append(rho, rho[0])
        rhodot = np.append(rhodot, rhodot[0])
        if rhoddot is not None:
            rhoddot = np.append(rhoddot, rhoddot[0])
    n_int = rho.size - 1
    h = periods * float(period) / n_int
    c = _hermite_coefficients(rho, rhodot, h)
    S = _breakpoints(c)
    G = _values(c, S)
    cmin, cmax = G.min(axis=1), G.max(axis=1)      # of the cubic on each interval
    hb = 0.5 * float(b)
    events = []            # (time, interval, s, kind): kind +1 drive entry, -1 coast entry,
    for level, kinds in ((hb, (1, 2)), (-hb, (-2, -1))):     # +2 drive exit, -2 coast exit
        js, ss, ups = _crossings(c, S, G, level)
        events += [((j + s) * h, int(j), float(s), kinds[0] if up else kinds[1])
                   for j, s, up in zip(js, ss, ups)]
    events.sort()
    if rhoddot is not None:
        cv = _hermite_coefficients(rhodot, rhoddot, h)
    times, vels, flanks = [], [], []
    grazes = 0
    for k, (t_e, j, s, kind) in enumerate(events):
        if kind not in (1, -1):
            continue
        if k > 0:
            j0 = events[k - 1][1]
            span = np.arange(j0, j + 1)
        elif periodic and len(events) > 1:
            j0 = events[-1][1]                       # the flight wraps round the window
            span = np.concatenate([np.arange(j0, n_int), np.arange(0, j + 1)])
        else:
            span = np.arange(0, j + 1)               # from the window start (or the whole
            if periodic:                             # loop: a single event)
                span = np.arange(n_int)
        if kind == 1:
            departure = hb - float(cmin[span].min())
        else:
            departure = float(cmax[span].max()) + hb
        if not departure > tol:
            grazes += 1
            continue
        v = float(_cubic_slope(c, j, s)) / h
        if rhoddot is not None:
            v = 0.5 * (v + float(_cubic(cv, j, s)))
        times.append(t_e)
        vels.append(v)
        flanks.append(kind)
    vels = np.asarray(vels, float)
    flanks = np.asarray(flanks, int)
    energy = 0.5 * float(m_eq) * float(np.sum(vels ** 2)) / periods
    return Impacts(drive=float(np.sum(flanks == 1)) / periods,
                   coast=float(np.sum(flanks == -1)) / periods,
                   times=np.asarray(times, float), velocities=vels, flanks=flanks,
                   energy=energy, power=energy / float(period),
                   speed_max=float(np.abs(vels).max()) if vels.size else 0.0,
                   periods=periods, grazes=grazes)
