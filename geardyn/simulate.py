"""Time-domain simulation (the paper's NS, Section 3) and NS frequency sweeps (Figs. 3-5).

:func:`simulate` integrates the gauged 5-coordinate system of :mod:`geardyn.model`
(Eq. 2a with the rigid-body mode removed, INTERPRETATION 10) with the adaptive
Dormand-Prince 5(4) method of :mod:`geardyn.rk` under the engine torque of Eq. (9),
T_E(t) = T_m + T_p cos(w t + phi_p), and returns the time history sampled by dense output
on a uniform grid: q(t), the physical angles theta = T q and delta_4 = rho_u (Eq. 8).

:func:`simulate_sweep` follows the response over a list of frequencies w_bar = w/w_n,
up or down: the state reached at one frequency, taken at the stroboscopic instant
t = 0 (mod T) where the excitation phase is zero, starts the next (phase continuous).
At each frequency the steady state is *detected* on the Poincaré sequence P_k = y(k T):

    d_m(k) = RMS_i (P_k - P_{k-m})_i / s_i,   s = [x_scale, x_scale w]       (scaled)

A candidate steady state of period multiplicity m (1, 2, ... ``max_multiplicity``) is
the smallest m whose d_m stayed below ``ss_tol`` (default 100 x the integration
tolerance: the computed Poincaré state carries ~20 tol of noise from the
stability-limited steps) over the last max(m, ``confirm``) periods. A small d_m alone
does not prove convergence - a motion can linger near an unstable orbit, and the slow
7.6 Hz mode contracts by only ~1.3 % per period - so (``verify_stability=True``) the
candidate is accepted only when its orbit is stable: a shooting Newton
(:func:`geardyn.monodromy.periodic_orbit`) from the candidate must converge to an orbit
with all Floquet multipliers inside the unit circle; the integration then restarts on
that orbit and must again hold d_m < ss_tol for the confirmation window. (If shooting
fails, the monodromy along the candidate decides, with the remaining distance estimated
as d_m rho/(1 - rho), rho the largest multiplier modulus.)

Acceleration (``accelerate=True``): once some d_m < ``newton_start`` the same shooting is
tried before the candidate appears, which cuts the slow-mode transient (time constant
~90 periods) to a few periods; its orbit is used only if stable and within
``newton_max_jump`` (scaled RMS) of the current state, and is verified by integration as
above. Shooting is expensive for impacting orbits (tangent integrations), so its work
(right-hand-side evaluations, tangent ones weighted by their cost: a deterministic
count, not a clock) is held within ``shooting_budget`` x the integration work plus
``shooting_allowance`` per frequency. Same inputs, same numbers.

The reported delta_4 max/mean/min (mm) are taken over the last m*ceil(record_periods/m)
integrated periods (max/min located on the dense interpolant, the mean integrated
exactly); ``max_multiplier`` is the largest Floquet multiplier modulus of the accepted
orbit. A response that does not become periodic (impacting responses of this model can be
chaotic) is stopped, after at least ``irregular_min`` periods, once the delta_4
max/mean/min of two successive windows of ``irregular_window`` periods agree to
``irregular_tol`` x x_scale(d4) (b) and its Poincaré differences no longer shrink (median
of min_m d_m down by less than 30 % from one window to the next): it is returned with
``converged=False``,
``multiplicity=0``, statistics over the last two windows and a message starting
"not settled"; one that does not even do that within ``max_periods`` gets "not steady
within max_periods". Neither is ever passed off as a periodic steady state.

Default start (``x0=None``, ``"linear"``): the static equilibrium under the mean loads,
K x + W^T f(W x, 0) = F0, plus the steady harmonic response of the system linearised
there, (K_t - r^2 w^2 M + i r w C_t) X = Fc - i Fs, K_t = K + W^T diag(df/du) W,
C_t = C + W^T diag(df/dv) W; ``"static"``: the equilibrium at rest.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import pandas as pd
import scipy.optimize

from . import measures, rk
from .model import Driveline
from .monodromy import TANGENT_FACTOR, monodromy, periodic_orbit
from .parameters import Parameters
from .system import System


# ------------------------------------------------------------------------ inputs
def _resolve(params):
    """(system, driveline or None, backlash b or None) from Parameters or a System."""
    if isinstance(params, Parameters):
        dl = Driveline(params)
        return dl.system(), dl, params.b
    if isinstance(params, Driveline):
        return params.system(), params, params.params.b
    if isinstance(params, System):
        return params, None, None
    raise TypeError("params: expected geardyn.Parameters, a Driveline or a System, got "
                    f"{type(params).__name__}")


def _check_wbar(wbar):
    wbar = float(wbar)
    if not np.isfinite(wbar) or wbar <= 0:
        raise ValueError(f"wbar: normalised frequency must be positive and finite, got {wbar!r}")
    return wbar


def static_equilibrium(system: System) -> np.ndarray:
    """x with K x + W^T f(W x, 0) = F0 (mean loads, no excitation).

    Solved by least squares with the analytic Jacobian along a homotopy: each element
    law gets an added linear spring eps k_e (k_e its largest stiffness over +-3 element
    scales), eps = 1, 1e-2, 1e-4, 0, so that elements inside a dead zone (a gear in its
    backlash has zero stiffness there) cannot stall the start. Raises ValueError when no
    equilibrium is found.
    """
    n = system.n
    s = system.x_scale
    zero = np.zeros((n, 1))
    W = system.W
    # largest stiffness of each element law over +-3 of its characteristic size
    u_sc = np.abs(W) @ s
    grid = np.linspace(-3, 3, 601)[None, :] * u_sc[:, None]
    f_ = np.empty_like(grid)
    fu_ = np.empty_like(grid)
    fv_ = np.empty_like(grid)
    from .forces import element_forces
    element_forces(system.kinds, system.offsets, system.pars, np.ascontiguousarray(grid),
                   np.zeros_like(grid), f_, fu_, fv_)
    k_el = np.max(np.abs(fu_), axis=1)

    def res(z, eps):
        x = (z * s)[:, None]
        f, _, _ = system.nonlinear(x, zero)
        u = W @ x[:, 0]
        return system.K @ x[:, 0] + W.T @ (f[:, 0] + eps * k_el * u) - system.F0

    def jac(z, eps):
        x = (z * s)[:, None]
        _, fu, _ = system.nonlinear(x, zero)
        return (system.K + W.T @ ((fu[:, 0] + eps * k_el)[:, None] * W)) * s[None, :]

    fscale = max(np.max(np.abs(system.F0)), 1.0)
    z = np.zeros(n)
    for eps in (1.0, 1e-2, 1e-4, 0.0):
        sol = scipy.optimize.least_squares(res, z, jac=jac, args=(eps,), method="lm",
                                           xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=5000)
        z = sol.x
    r = np.max(np.abs(res(z, 0.0)))
    if r > 1e-8 * fscale:
        raise ValueError(f"x0: no static equilibrium found (residual {r:.3g}, {sol.message})")
    return z * s


def linear_start(system: System, w: float, static=False) -> np.ndarray:
    """Start state y(0) = [x, x'] at excitation phase 0 (see module docstring)."""
    n = system.n
    xs = static_equilibrium(system)
    y = np.concatenate([xs, np.zeros(n)])
    if static:
        return y
    f, fu, fv = system.nonlinear(xs[:, None], np.zeros((n, 1)))
    Kt = system.K + system.W.T @ (fu[:, 0][:, None] * system.W)
    Ct = system.C + system.W.T @ (fv[:, 0][:, None] * system.W)
    for r, fc, fs in zip(system.orders, system.Fc, system.Fs):
        Om = r * w
        X = np.linalg.solve(Kt - Om ** 2 * system.M + 1j * Om * Ct, fc - 1j * fs)
        # x = Re(X e^{i Om t}): at t = 0 position Re X, velocity Re(i Om X)
        y[:n] += X.real
        y[n:] += (1j * Om * X).real
    return y


def _start_state(system, w, x0):
    n = system.n
    if x0 is None or (isinstance(x0, str) and x0 == "linear"):
        return linear_start(system, w)
    if isinstance(x0, str):
        if x0 == "static":
            return linear_start(system, w, static=True)
        raise ValueError(f"x0: unknown start {x0!r}; use 'linear', 'static' or a state array")
    y = np.asarray(x0, dtype=float).ravel()
    if y.shape == (n,):
        y = np.concatenate([y, np.zeros(n)])
    if y.shape != (2 * n,) or not np.all(np.isfinite(y)):
        raise ValueError(f"x0: state must be {2 * n} finite numbers [x, x'] (or {n} "
                         f"positions), got shape {np.shape(x0)}")
    return y


# -------------------------------------------------------------------- simulate
@dataclasses.dataclass
class Simulation:
    """Time history of :func:`simulate`. Coordinates first: q (5, N), theta (6, N)."""
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    theta: np.ndarray | None
    d4: np.ndarray | None          # m
    y0: np.ndarray
    y_end: np.ndarray              # state at the end (t = periods T, phase 0)
    strobe: np.ndarray             # Poincaré states y(k T), k = 0..periods  (periods+1, 2n)
    wbar: float
    w: float
    tol: float
    n_steps: int
    n_rejected: int
    seconds: float

    def __getitem__(self, key):
        return getattr(self, key)

    def keys(self):
        return [f.name for f in dataclasses.fields(self)]


def simulate(params, wbar, periods, x0=None, samples_per_period=128, tol=1e-6,
             method="DP5", h=None) -> Simulation:
    """Integrate ``periods`` excitation periods at w_bar = w/omega_ref from x0.

    ``params``: :class:`geardyn.Parameters` (or a Driveline) - or a
    :class:`geardyn.system.System`, then ``wbar`` is w/system.omega_ref and ``theta`` is
    None. ``x0``: None/"linear" (default, see module doc), "static", or a state
    [x, x'] (2n) / positions (n). Samples on t = k T/samples_per_period (dense output).
    ``method``: "DP5" (adaptive, ``tol``) or "RK4" (fixed step ``h``).
    """
    t_start = time.perf_counter()
    system, dl, _ = _resolve(params)
    wbar = _check_wbar(wbar)
    if int(periods) != periods or periods < 1:
        raise ValueError(f"periods: must be a positive integer, got {periods!r}")
    periods = int(periods)
    if int(samples_per_period) != samples_per_period or samples_per_period < 1:
        raise ValueError(f"samples_per_period: must be a positive integer, got "
                         f"{samples_per_period!r}")
    spp = int(samples_per_period)
    w = wbar * system.omega_ref
    T = 2 * np.pi / w
    y0 = _start_state(system, w, x0)
    it = rk.Integrator(system, method=method, tol=tol)
    n = system.n
    t = np.arange(periods * spp + 1) * (T / spp)
    Y = np.empty((t.size, 2 * n))
    strobe = np.empty((periods + 1, 2 * n))
    strobe[0] = y0
    y = y0.copy()
    hh = h
    nst = nrej = 0
    for k in range(periods):
        sl = slice(k * spp, (k + 1) * spp + 1)
        tk = t[sl] - k * T
        tk[-1] = T
        r = it.run(w, 0.0, T, y, h=hh, t_eval=tk)
        if not r.success:
            raise RuntimeError(f"simulate: integration failed in period {k + 1} at "
                               f"wbar={wbar}: {r.message}")
        Y[sl] = r.y_eval
        y = r.y
        if it.tableau.adaptive:
            hh = r.h
        strobe[k + 1] = y
        nst += r.n_accepted
        nrej += r.n_rejected
    q = Y[:, :n].T.copy()
    qd = Y[:, n:].T.copy()
    theta = dl.to_physical(q) if dl is not None else None
    d4 = system.outputs["d4"] @ q if "d4" in system.outputs else None
    return Simulation(t, q, qd, theta, d4, y0, y.copy(), strobe, wbar, w, float(tol), nst,
                      nrej, time.perf_counter() - t_start)


# ---------------------------------------------------------------- steady state
@dataclasses.dataclass(frozen=True)
class SteadyOptions:
    """Settings of the steady-state detection (see module docstring)."""
    tol: float = 1e-5               # integration error tolerance (geardyn.rk)
    ss_tol: float | None = None     # steady when scaled d_m < ss_tol (None: 100 tol) ...
    confirm: int = 3                # ... over the last max(m, confirm) periods
    max_multiplicity: int = 4       # longest period recognised (in excitation periods)
    record_periods: int = 2         # statistics over m*ceil(record_periods/m) periods
    max_periods: int = 600          # per frequency
    verify_stability: bool = True   # a candidate steady state must have |mu| < 1
    accelerate: bool = True         # shooting Newton to skip slow transients
    newton_start: float = 0.1       # try Newton once d_m < newton_start
    newton_max_jump: float = 0.5    # accept its orbit only this close (scaled RMS)
    newton_retry: int = 25          # periods between Newton attempts
    newton_max_attempts: int = 3    # acceleration calls per frequency (verifications:
    #                                 limited by the shooting budget only)
    newton_tol: float = 1e-9
    newton_max_iter: int = 8        # Newton iterations per shooting call
    shooting_budget: float = 0.5    # shooting work <= budget * integration work + ...
    shooting_allowance: float = 2e5  # ... this (units: rhs evaluations, rk.Integrator.work)
    irregular_min: int = 150        # a non-periodic motion may be stopped after this many
    irregular_window: int = 50      # periods, when two successive windows of this length
    irregular_tol: float = 0.002    # agree in max/mean/min of d4 to irregular_tol * x_scale

    def __post_init__(self):
        if self.ss_tol is None:
            object.__setattr__(self, "ss_tol", 100.0 * float(self.tol))
        for name in ("tol", "ss_tol", "newton_start", "newton_max_jump", "newton_tol",
                     "irregular_tol", "shooting_budget", "shooting_allowance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        for name in ("confirm", "max_multiplicity", "record_periods", "max_periods",
                     "newton_retry", "irregular_min", "irregular_window", "newton_max_iter"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name}: must be a positive integer, got {v!r}")
        nma = self.newton_max_attempts
        if int(nma) != nma or nma < 0:
            raise ValueError("newton_max_attempts: must be a non-negative integer")


def _steady_multiplicity(dhist, opt):
    """Smallest m whose d_m stayed below ss_tol over the confirmation window, else 0."""
    k = len(dhist)
    for m in range(1, opt.max_multiplicity + 1):
        nc = max(m, opt.confirm)
        nrec = m * int(np.ceil(opt.record_periods / m))
        if k < m + nc - 1 or k < nrec:
            continue
        if all(dhist[j][m - 1] < opt.ss_tol for j in range(k - nc, k)):
            return m
    return 0


def _settle(it: rk.Integrator, w, y, h, opt: SteadyOptions, out_rows, out_scale):
    """Integrate period by period from y until steady (see module docstring).

    Returns a dict: converged, y (final Poincaré state), h, periods, multiplicity, stats
    (recorded periods: min, max, mean of output 0), orbit (PeriodicOrbit or None),
    multipliers (Floquet, of the accepted orbit), accelerated, message, steps, rejected.
    """
    T = 2 * np.pi / w
    s = rk.state_scale(it.system, w)
    mmax = opt.max_multiplicity
    hist = [y.copy()]            # Poincaré states since the last reset (Newton jump)
    dhist = []                   # dhist[j][m-1] = d_m after period j+1 since reset
    stats = []                   # per period since reset: (min, max, mean) of output 0
    n_total = 0
    n_accel = 0
    next_newton = 1
    orbit = None                 # stable orbit jumped to (verified afterwards)
    multipliers = None
    unstable = None              # largest |mu| of an unstable orbit found near the motion
    unstable_m = set()           # multiplicities of such orbits
    accelerated = False
    converged = False
    irregular = False
    mult = 0
    nst = nrej = 0

    t_shoot = [0.0]   # wall seconds in shooting (diagnostic only)
    w_shoot = [0.0]   # work in shooting (deterministic: decides whether to shoot)

    def newton(m):
        t0 = time.perf_counter()
        w0 = it.work
        po = periodic_orbit(it.system, w, y, n_periods=m, integrator=it, h=h,
                            newton_tol=opt.newton_tol, res_tol=0.1 * opt.ss_tol,
                            max_iter=opt.newton_max_iter, accurate_multipliers=False,
                            broyden=True)
        jump = np.sqrt(np.mean(((po.y0 - y) / s) ** 2))
        t_shoot[0] += time.perf_counter() - t0
        w_shoot[0] += it.work - w0
        return po, po.converged and jump <= opt.newton_max_jump

    w_int = 0.0

    def may_shoot(accel):
        return ((not accel or n_accel < opt.newton_max_attempts) and n_total >= next_newton
                and w_shoot[0] <= opt.shooting_budget * w_int + opt.shooting_allowance)

    while n_total < opt.max_periods:
        w0 = it.work
        r = it.run(w, 0.0, T, y, h=h, out_rows=out_rows)
        w_int += it.work - w0
        if not r.success:
            return dict(converged=False, y=y, h=h, periods=n_total, multiplicity=0,
                        stats=stats[-opt.record_periods:], orbit=orbit,
                        multipliers=multipliers, accelerated=accelerated,
                        message=f"integration failed: {r.message}", steps=nst,
                        rejected=nrej, shooting_seconds=t_shoot[0])
        n_total += 1
        nst += r.n_accepted
        nrej += r.n_rejected
        y = r.y
        h = r.h
        hist.append(y.copy())
        if len(hist) > mmax + 1:
            hist.pop(0)
        stats.append((r.out_min[0], r.out_max[0], r.out_int[0] / T))
        kk = len(hist) - 1
        d = np.full(mmax, np.inf)
        for m in range(1, min(mmax, kk) + 1):
            d[m - 1] = np.sqrt(np.mean(((hist[kk] - hist[kk - m]) / s) ** 2))
        dhist.append(d)
        m_ss = _steady_multiplicity(dhist, opt)
        if m_ss and (orbit is not None or not opt.verify_stability):
            converged, mult = True, m_ss
            break
        # a bounded motion that does not become periodic: stop once stationary
        W = opt.irregular_window
        if (not m_ss and n_total >= opt.irregular_min and len(stats) >= 2 * W
                and n_total % W == 0):
            A = np.array(stats[-2 * W:-W])
            B = np.array(stats[-W:])
            da = np.array([A[:, 0].min() - B[:, 0].min(), A[:, 1].max() - B[:, 1].max(),
                           A[:, 2].mean() - B[:, 2].mean()])
            # still converging (the Poincaré differences keep shrinking)? then go on
            dmin = np.array([np.min(dd) for dd in dhist[-2 * W:]])
            shrinking = np.median(dmin[W:]) < 0.7 * np.median(dmin[:W])
            if np.all(np.abs(da) < opt.irregular_tol * out_scale) and not shrinking:
                irregular = True
                break
        if m_ss and may_shoot(False):
            # candidate steady state: verify stability (and locate the orbit) by shooting
            next_newton = n_total + opt.newton_retry
            po, ok = newton(m_ss)
            if ok and po.stable:
                orbit, multipliers = po, po.multipliers
            elif ok:
                unstable = po.max_multiplier
                unstable_m.add(m_ss)
            else:
                # shooting failed (e.g. near grazing the map is not smooth): accept the
                # candidate only if the monodromy along it is contracting and the
                # distance to the orbit, estimated as d_m rho / (1 - rho), is below ss_tol
                t0, w0 = time.perf_counter(), it.work
                mono = monodromy(it.system, w, y, n_periods=m_ss, integrator=it, h=h)
                t_shoot[0] += time.perf_counter() - t0
                w_shoot[0] += it.work - w0
                mu = mono.multipliers
                rho = float(np.max(np.abs(mu)))
                if mono.success and rho < 1.0 and d[m_ss - 1] * rho / (1 - rho) < opt.ss_tol:
                    converged, mult, multipliers = True, m_ss, mu
                    break
                if rho >= 1.0:
                    unstable = rho
            if orbit is not None:
                accelerated = True
                y = orbit.y0.copy()
                hist, dhist, stats = [y.copy()], [], []
            continue
        if not m_ss and opt.accelerate and orbit is None and may_shoot(True):
            # candidate multiplicities, most promising first (d_m m: favour short periods),
            # skipping those whose orbit near the motion was found unstable
            cand = sorted((m for m in range(1, mmax + 1)
                           if d[m - 1] < opt.newton_start and m not in unstable_m),
                          key=lambda m: d[m - 1] * m)
            if cand:
                n_accel += 1
                next_newton = n_total + opt.newton_retry
                for m in cand[:2]:
                    po, ok = newton(m)
                    if ok and po.stable:
                        orbit, multipliers = po, po.multipliers
                        accelerated = True
                        y = po.y0.copy()
                        hist, dhist, stats = [y.copy()], [], []
                        break
                    if ok:
                        unstable = po.max_multiplier
                        unstable_m.add(m)
                continue
    if converged:
        nrec = mult * int(np.ceil(opt.record_periods / mult))
        msg = "steady"
    elif irregular:
        nrec = 2 * opt.irregular_window
        msg = (f"not settled: bounded motion with stationary delta_4 statistics over "
               f"{nrec} periods, no stable orbit of period <= {mmax} found")
        msg += f" (an orbit near the motion is unstable, |mu| = {unstable:.3g})" if unstable else ""
    else:
        nrec = min(len(stats), 2 * opt.irregular_window)
        msg = f"not steady within max_periods={opt.max_periods}"
        if unstable:
            msg += f" (nearest orbit unstable, |mu| = {unstable:.3g})"
    return dict(converged=converged, y=y, h=h, periods=n_total, multiplicity=mult,
                stats=stats[-nrec:] if nrec else [], orbit=orbit, multipliers=multipliers,
                accelerated=accelerated, message=msg, steps=nst, rejected=nrej,
                shooting_seconds=t_shoot[0])


def _row(wbar, res, b, seconds):
    st = np.array(res["stats"]) if res["stats"] else np.full((1, 3), np.nan)
    d4min, d4max, d4mean = st[:, 0].min(), st[:, 1].max(), st[:, 2].mean()
    regime = measures.classify_regime(d4min, b) if (b is not None and np.isfinite(d4min)) else None
    mu = res["multipliers"]
    return dict(wbar=wbar, d4_max=d4max * 1e3, d4_mean=d4mean * 1e3, d4_min=d4min * 1e3,
                regime=regime, periods=res["periods"], converged=bool(res["converged"]),
                multiplicity=int(res["multiplicity"]), seconds=seconds,
                shooting_seconds=res["shooting_seconds"],
                accelerated=bool(res["accelerated"]),
                max_multiplier=float(np.max(np.abs(mu))) if mu is not None else np.nan,
                recorded=len(res["stats"]), steps=res["steps"], rejected=res["rejected"],
                message=res["message"], state=res["y"].copy())


def _options(options) -> SteadyOptions:
    known = {f.name for f in dataclasses.fields(SteadyOptions)}
    bad = set(options) - known
    if bad:
        raise ValueError(f"{sorted(bad)[0]}: unknown option (known: {sorted(known)})")
    return SteadyOptions(**options)


def steady_state(params, wbar, x0=None, **options) -> dict:
    """The detected steady state at one frequency (a row of :func:`simulate_sweep` as a
    dict, with ``state`` the Poincaré state at phase 0 and ``orbit`` the shooting result
    when used)."""
    system, dl, b = _resolve(params)
    if b is None:
        b = _gear_backlash(system)
    wbar = _check_wbar(wbar)
    opt = _options(options)
    w = wbar * system.omega_ref
    it = rk.Integrator(system, tol=opt.tol, tangent_factor=TANGENT_FACTOR)
    y = _start_state(system, w, x0)
    t0 = time.perf_counter()
    res = _settle(it, w, y, None, opt, it.output_rows(["d4"]), _d4_scale(system))
    row = _row(wbar, res, b, time.perf_counter() - t0)
    row["orbit"] = res["orbit"]
    return row


def _d4_scale(system):
    """Characteristic size of output d4 (x_scale along its direction)."""
    return float(np.abs(system.output("d4")) @ system.x_scale)


def _gear_backlash(system):
    """b of the element acting on output d4 (for regime classification), else None."""
    if "d4" not in system.outputs:
        return None
    c = system.outputs["d4"]
    for e in range(system.n_el):
        if system.kinds[e] == 1 and np.allclose(system.W[e], c):
            return float(system.pars[system.offsets[e] + 1])
    return None


# -------------------------------------------------------------------- sweeps
def simulate_sweep(params, wbar, direction="up", x0=None, progress=True, **options):
    """NS frequency sweep: one row per frequency (see module docstring).

    ``wbar``: the frequencies (w/omega_ref), visited in increasing order for
    ``direction="up"`` and decreasing for ``"down"``. ``x0``: start state of the first
    frequency (None/"linear", "static", or a state such as ``df.attrs["final_state"]`` of
    another sweep). ``options``: fields of :class:`SteadyOptions` (``tol``, ``ss_tol``,
    ``max_periods``, ``accelerate``, ...). ``progress``: tqdm bar (False to disable).

    Columns: wbar, d4_max, d4_mean, d4_min (mm), regime, periods (integrated),
    converged, multiplicity (period in excitation periods, 0 if not steady), seconds,
    accelerated (shooting used), max_multiplier (Floquet, NaN when not computed), steps,
    rejected, message, state (Poincaré state [q, q'] at phase 0 that ends the frequency
    and starts the next). ``df.attrs``: ``final_state`` (list), ``direction``,
    ``options``.
    """
    if direction not in ("up", "down"):
        raise ValueError(f"direction: must be 'up' or 'down', got {direction!r}")
    system, dl, b = _resolve(params)
    if b is None:
        b = _gear_backlash(system)
    wb = np.atleast_1d(np.asarray(wbar, dtype=float)).ravel()
    if wb.size == 0 or not np.all(np.isfinite(wb)) or np.any(wb <= 0):
        raise ValueError("wbar: frequencies must be a non-empty list of positive numbers")
    wb = np.sort(wb) if direction == "up" else np.sort(wb)[::-1]
    opt = _options(options)
    it = rk.Integrator(system, tol=opt.tol, tangent_factor=TANGENT_FACTOR)
    rows_c = it.output_rows(["d4"])
    d4s = _d4_scale(system)
    y = _start_state(system, wb[0] * system.omega_ref, x0)
    h = None
    rows = []
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=wb.size, desc=f"NS sweep {direction}", leave=False)
    try:
        for wbar_i in wb:
            t0 = time.perf_counter()
            w = wbar_i * system.omega_ref
            res = _settle(it, w, y, h, opt, rows_c, d4s)
            rows.append(_row(float(wbar_i), res, b, time.perf_counter() - t0))
            y, h = res["y"], res["h"]
            if bar is not None:
                bar.update(1)
                bar.set_postfix(wbar=f"{wbar_i:.4f}", regime=rows[-1]["regime"])
    finally:
        if bar is not None:
            bar.close()
    df = pd.DataFrame(rows)
    df.attrs["final_state"] = [float(v) for v in y]
    df.attrs["direction"] = direction
    df.attrs["options"] = dataclasses.asdict(opt)
    return df


def harmonic_guess(params, wbar, state, basis, tol=1e-8) -> np.ndarray:
    """Fourier coefficients X (basis.H x n, layout of :mod:`geardyn.hbm`) of the NS motion
    started from the Poincaré ``state`` (phase 0) over one base period eta T: an HBM
    initial guess from an NS steady state (e.g. a row's ``state`` of a sweep).

    The motion is sampled by dense output at the basis' nt phases tau_j = 2 pi j / nt
    (t_j = eta T j / nt) and projected with the basis' least-squares DFT P.
    """
    system, _, _ = _resolve(params)
    wbar = _check_wbar(wbar)
    w = wbar * system.omega_ref
    y0 = _start_state(system, w, state)
    Tb = 2 * np.pi / w * basis.eta
    t = Tb * np.arange(basis.nt) / basis.nt
    r = rk.Integrator(system, tol=tol).run(w, 0.0, Tb, y0, t_eval=t)
    if not r.success:
        raise RuntimeError(f"harmonic_guess: integration failed ({r.message})")
    return basis.P @ r.y_eval[:, :system.n]


def sweep_states(df) -> np.ndarray:
    """The per-frequency end states of a sweep as an array (rows x 2n)."""
    return np.vstack([np.asarray(s, dtype=float) for s in df["state"]])
