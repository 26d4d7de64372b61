"""Steady-state detection in the time domain: integrate period by period until periodic.

A generic procedure on any :class:`~geardyn.engine.system.System` at excitation frequency
w, integrated by :mod:`geardyn.engine.rk` from a state at excitation phase zero.
:func:`settle` returns a :class:`SteadyResult`; the driveline's NS sweeps
(:mod:`geardyn.driveline.response`) build their rows from it.

At each frequency the steady state is *detected* on the Poincaré sequence P_k = y(k T):

    d_m(k) = RMS_i (P_k - P_{k-m})_i / s_i,   s = [x_scale, x_scale w]       (scaled)

A candidate steady state of period multiplicity m (1, 2, ... ``max_multiplicity``) is
the smallest m whose d_m stayed below ``ss_tol`` (default 100 x the integration
tolerance: the computed Poincaré state carries ~20 tol of noise from the
stability-limited steps) over the last max(m, ``confirm``) periods. A small d_m alone
does not prove convergence - a motion can linger near an unstable orbit, and the slow
7.6 Hz mode contracts by only ~1.3 % per period - so (``verify_stability=True``) the
candidate is accepted only when its orbit is stable: a shooting Newton
(:func:`geardyn.engine.shooting.periodic_orbit`) from the candidate must converge to an orbit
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

The recorded statistics (min, max, mean of output 0; for the driveline delta_4) are taken
over the last m*ceil(record_periods/m) integrated periods (max/min located on the dense
interpolant, the mean integrated exactly); with ``dense_samples`` > 0 the state on that
many uniform samples per period over the same recorded periods is kept too
(``SteadyResult.samples``, taken by dense output while the periods are integrated: no
period is integrated twice); ``max_multiplier`` is the largest Floquet
multiplier modulus of the accepted orbit. A response that does not become periodic
(impacting responses can be chaotic) is stopped, after at least ``irregular_min``
periods, once the output max/mean/min of two successive windows of ``irregular_window``
periods agree to ``irregular_tol`` x the output's scale (x_scale along it; for delta_4
the backlash b) and its Poincaré differences no longer shrink (median of min_m d_m down by
less than 30 % from one window to the next): it is returned with ``converged=False``,
``multiplicity=0``, statistics over the last two windows and a message starting
"not settled"; one that does not even do that within ``max_periods`` gets "not steady
within max_periods". Neither is ever passed off as a periodic steady state.

What the motion is (``lyapunov=True``, the default): from period ``lyapunov_start`` on, a
search that has not yet found its periodic orbit carries one tangent vector alongside the
state and estimates the largest Lyapunov exponent (:mod:`geardyn.engine.lyapunov`); an
irregular motion is only declared once that estimate has converged (or max_periods is
reached). The result's ``motion`` is "periodic" (with ``motion_period`` m), "chaotic",
"quasi-periodic" or "not settled" (:func:`geardyn.engine.lyapunov.classify_motion`), and
``lyapunov`` the estimate (for a periodic orbit: ln|mu_max| / (m T) from its Floquet
multipliers). Searches that settle before ``lyapunov_start`` (most periodic ones, with
the shooting acceleration) cost nothing extra; the tangent costs the others ~25 %.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from . import lyapunov as lyap
from . import rk
from .shooting import PeriodicOrbit, monodromy, periodic_orbit


# ------------------------------------------------------------------------------ options
@dataclasses.dataclass(frozen=True)
class SteadyOptions:
    """Settings of the steady-state detection (see module docstring)."""
    tol: float = 1e-5               # integration error tolerance (geardyn.engine.rk)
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
    irregular_tol: float = 0.002    # agree in max/mean/min of output 0 to irregular_tol x scale
    lyapunov: bool = True           # estimate the largest Lyapunov exponent (module docstring)
    lyapunov_start: int = 50        # ... carrying the tangent from this period on
    lyapunov_rtol: float = 0.25     # its convergence test: stderr <= max(atol, rtol |lambda T|)
    lyapunov_atol: float = 0.01     # (per excitation period)
    dense_samples: int = 0          # > 0: keep the state on this many uniform samples per
    #                                 period over the recorded periods (SteadyResult.samples)

    def __post_init__(self):
        if self.ss_tol is None:
            object.__setattr__(self, "ss_tol", 100.0 * float(self.tol))
        for name in ("tol", "ss_tol", "newton_start", "newton_max_jump", "newton_tol",
                     "irregular_tol", "shooting_budget", "shooting_allowance",
                     "lyapunov_rtol", "lyapunov_atol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        for name in ("confirm", "max_multiplicity", "record_periods", "max_periods",
                     "newton_retry", "irregular_min", "irregular_window", "newton_max_iter"):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"{name}: must be a positive integer, got {v!r}")
        for name in ("newton_max_attempts", "lyapunov_start", "dense_samples"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < 0:
                raise ValueError(f"{name}: must be a non-negative integer, got {v!r}")
        if not isinstance(self.lyapunov, bool):
            raise ValueError(f"lyapunov: must be True or False, got {self.lyapunov!r}")


def steady_options(options: dict) -> SteadyOptions:
    """:class:`SteadyOptions` from keyword options; an unknown name is refused by name."""
    known = {f.name for f in dataclasses.fields(SteadyOptions)}
    bad = set(options) - known
    if bad:
        raise ValueError(f"{sorted(bad)[0]}: unknown option (known: {sorted(known)})")
    return SteadyOptions(**options)


# ------------------------------------------------------------------------------- result
@dataclasses.dataclass
class SteadyResult:
    """What :func:`settle` found at one frequency."""
    converged: bool                 # a (verified) periodic steady state
    y: np.ndarray                   # final Poincaré state (phase 0): starts the next frequency
    h: float                        # the integrator's step to continue with
    periods: int                    # excitation periods integrated
    multiplicity: int               # period in excitation periods (0: not steady)
    stats: list                     # recorded periods: (min, max, mean) of output 0
    orbit: PeriodicOrbit | None     # the shooting orbit jumped to (or None)
    multipliers: np.ndarray | None  # Floquet multipliers of the accepted orbit
    accelerated: bool               # shooting was used to skip the transient
    message: str
    steps: int                      # accepted RK steps
    rejected: int                   # rejected RK steps
    shooting_seconds: float         # wall seconds in shooting (diagnostic only)
    lyapunov: lyap.LyapunovEstimate = lyap.NOT_COMPUTED   # largest Lyapunov exponent
    motion: str = "not settled"     # periodic / quasi-periodic / chaotic / not settled
    motion_period: int = 0          # period of a periodic motion (excitation periods)
    samples: np.ndarray | None = None   # dense_samples > 0: [x, x'] on the recorded periods,
    #                                     uniform, both ends ((len(stats) spp + 1) x 2n)

    @property
    def max_multiplier(self) -> float:
        """Largest Floquet multiplier modulus (NaN when none was computed)."""
        mu = self.multipliers
        return float(np.max(np.abs(mu))) if mu is not None else np.nan

    def output_stats(self):
        """(min, max, mean) of output 0 over the recorded periods (NaN if none)."""
        st = np.array(self.stats) if self.stats else np.full((1, 3), np.nan)
        return st[:, 0].min(), st[:, 1].max(), st[:, 2].mean()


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


# ---------------------------------------------------------------------------- the search
class _Settler:
    """The state of one steady-state search (module docstring): Poincaré history since
    the last jump, the orbit found, the work counters that bound shooting."""

    def __init__(self, it: rk.Integrator, w, y, h, opt: SteadyOptions, out_rows, out_scale):
        self.it, self.w, self.opt = it, w, opt
        self.out_rows, self.out_scale = out_rows, out_scale
        self.T = 2 * np.pi / w
        self.s = rk.state_scale(it.system, w)
        self.y, self.h = y, h
        self._restart()
        self.n_total = 0            # periods integrated
        self.n_accel = 0            # acceleration attempts
        self.next_newton = 1        # no shooting before this period
        self.orbit = None           # stable orbit jumped to (verified afterwards)
        self.multipliers = None
        self.multipliers_periods = 1   # the map the multipliers are of: P_k, k periods
        self.unstable = None        # largest |mu| of an unstable orbit found near the motion
        self.unstable_m = set()     # multiplicities of such orbits
        self.accelerated = False
        self.steps = self.rejected = 0
        self.shooting_seconds = 0.0   # wall seconds in shooting (diagnostic only)
        self.shooting_work = 0.0      # work in shooting (deterministic: decides whether to shoot)
        self.integration_work = 0.0
        self.lyap = lyap.LyapunovAccumulator(self.T, opt.lyapunov_rtol, opt.lyapunov_atol,
                                             min_periods=max(lyap.BATCHES, 50))
        self.v = lyap.unit_tangent(self.s)     # the tangent vector (carried when estimating)
        # dense samples of the periods that may end up recorded (at most 2 irregular windows)
        spp = opt.dense_samples
        self.t_dense = np.arange(spp + 1) * (self.T / spp) if spp else None
        if self.t_dense is not None:
            self.t_dense[-1] = self.T
        self.keep_dense = max(2 * opt.irregular_window,
                              opt.max_multiplicity * int(np.ceil(opt.record_periods)))

    def _restart(self):
        self.hist = [self.y.copy()]   # Poincaré states since the last reset (jump)
        self.dhist = []               # dhist[j][m-1] = d_m after period j+1 since reset
        self.stats = []               # per period since reset: (min, max, mean) of output 0
        self.dense = []               # dense_samples: the last periods' samples since reset
        if hasattr(self, "lyap"):
            self.lyap.reset()         # a jump starts another trajectory

    # -- one period
    def _period(self):
        """Integrate one period; the failure message, or None."""
        it, opt = self.it, self.opt
        w0 = it.work
        tangent = opt.lyapunov and self.orbit is None and self.n_total >= opt.lyapunov_start
        r = it.run(self.w, 0.0, self.T, self.y, h=self.h, out_rows=self.out_rows,
                   tangent=self.v[:, None] if tangent else None,
                   tangent_factor=lyap.TANGENT_FACTOR if tangent else None,
                   t_eval=self.t_dense)
        self.integration_work += it.work - w0
        if not r.success:
            return r.message
        self.n_total += 1
        self.steps += r.n_accepted
        self.rejected += r.n_rejected
        n2 = self.s.size
        self.y = r.y[:n2].copy()
        self.h = r.h
        if tangent:
            g, self.v = lyap.renormalise(r.y[n2:], self.s)
            self.lyap.add(g)
        self.hist.append(self.y.copy())
        if len(self.hist) > self.opt.max_multiplicity + 1:
            self.hist.pop(0)
        self.stats.append((r.out_min[0], r.out_max[0], r.out_int[0] / self.T))
        if self.t_dense is not None:
            self.dense.append(r.y_eval)
            if len(self.dense) > self.keep_dense:
                self.dense.pop(0)
        return None

    def _distances(self):
        """d_m of the newest Poincaré state for m = 1 .. max_multiplicity (inf: too few)."""
        mmax = self.opt.max_multiplicity
        hist, kk = self.hist, len(self.hist) - 1
        d = np.full(mmax, np.inf)
        for m in range(1, min(mmax, kk) + 1):
            d[m - 1] = np.sqrt(np.mean(((hist[kk] - hist[kk - m]) / self.s) ** 2))
        self.dhist.append(d)
        return d

    def _stationary(self):
        """A bounded motion that does not become periodic: its statistics over two
        successive windows agree and its Poincaré differences no longer shrink."""
        opt, stats, W = self.opt, self.stats, self.opt.irregular_window
        if not (self.n_total >= opt.irregular_min and len(stats) >= 2 * W
                and self.n_total % W == 0):
            return False
        A = np.array(stats[-2 * W:-W])
        B = np.array(stats[-W:])
        da = np.array([A[:, 0].min() - B[:, 0].min(), A[:, 1].max() - B[:, 1].max(),
                       A[:, 2].mean() - B[:, 2].mean()])
        # still converging (the Poincaré differences keep shrinking)? then go on
        dmin = np.array([np.min(dd) for dd in self.dhist[-2 * W:]])
        shrinking = np.median(dmin[W:]) < 0.7 * np.median(dmin[:W])
        return bool(np.all(np.abs(da) < opt.irregular_tol * self.out_scale) and not shrinking)

    # -- shooting
    def _may_shoot(self, accel):
        opt = self.opt
        return ((not accel or self.n_accel < opt.newton_max_attempts)
                and self.n_total >= self.next_newton
                and self.shooting_work <= opt.shooting_budget * self.integration_work
                + opt.shooting_allowance)

    def _timed(self, fn, *args, **kw):
        """fn(...) with its wall time and work booked as shooting."""
        t0, w0 = time.perf_counter(), self.it.work
        out = fn(*args, **kw)
        self.shooting_seconds += time.perf_counter() - t0
        self.shooting_work += self.it.work - w0
        return out

    def _shoot(self, m):
        """Shooting Newton from the current state for period m: (orbit, usable), usable =
        converged within newton_max_jump of the state."""
        opt = self.opt
        po = self._timed(periodic_orbit, self.it.system, self.w, self.y, n_periods=m,
                         integrator=self.it, h=self.h, newton_tol=opt.newton_tol,
                         res_tol=0.1 * opt.ss_tol, max_iter=opt.newton_max_iter,
                         accurate_multipliers=False, broyden=True)
        jump = np.sqrt(np.mean(((po.y0 - self.y) / self.s) ** 2))
        return po, po.converged and jump <= opt.newton_max_jump

    def _jump_to(self, po):
        """Continue on the stable orbit ``po`` (verified by integration afterwards)."""
        self.orbit, self.multipliers = po, po.multipliers
        self.multipliers_periods = int(po.n_periods)
        self.accelerated = True
        self.y = po.y0.copy()
        self._restart()

    def _verify(self, m_ss, d):
        """A candidate steady state of period m_ss: its orbit by shooting (jumped to when
        stable). Returns m_ss when the monodromy along the candidate accepts it instead
        (shooting failed), else 0."""
        self.next_newton = self.n_total + self.opt.newton_retry
        po, ok = self._shoot(m_ss)
        if ok and po.stable:
            self._jump_to(po)
            return 0
        if ok:
            self.unstable = po.max_multiplier
            self.unstable_m.add(m_ss)
            return 0
        # shooting failed (e.g. near grazing the map is not smooth): accept the candidate
        # only if the monodromy along it is contracting and the distance to the orbit,
        # estimated as d_m rho / (1 - rho), is below ss_tol
        mono = self._timed(monodromy, self.it.system, self.w, self.y, n_periods=m_ss,
                           integrator=self.it, h=self.h)
        mu = mono.multipliers
        rho = float(np.max(np.abs(mu)))
        if mono.success and rho < 1.0 and d[m_ss - 1] * rho / (1 - rho) < self.opt.ss_tol:
            self.multipliers, self.multipliers_periods = mu, m_ss
            return m_ss
        if rho >= 1.0:
            self.unstable = rho
        return 0

    def _accelerate(self, d):
        """Shooting before a candidate appears, from the most promising multiplicities
        (d_m m: favour short periods), skipping those found unstable near the motion."""
        opt = self.opt
        cand = sorted((m for m in range(1, opt.max_multiplicity + 1)
                       if d[m - 1] < opt.newton_start and m not in self.unstable_m),
                      key=lambda m: d[m - 1] * m)
        if not cand:
            return
        self.n_accel += 1
        self.next_newton = self.n_total + opt.newton_retry
        for m in cand[:2]:
            po, ok = self._shoot(m)
            if ok and po.stable:
                self._jump_to(po)
                return
            if ok:
                self.unstable = po.max_multiplier
                self.unstable_m.add(m)

    # -- the search and its result
    def run(self) -> SteadyResult:
        opt = self.opt
        while self.n_total < opt.max_periods:
            failed = self._period()
            if failed is not None:
                return self._result(False, 0, f"integration failed: {failed}",
                                    self.stats[-opt.record_periods:])
            d = self._distances()
            m_ss = _steady_multiplicity(self.dhist, opt)
            if m_ss and (self.orbit is not None or not opt.verify_stability):
                return self._steady(m_ss)
            if not m_ss and self._stationary() and self._exponent_settled():
                return self._irregular()
            if m_ss and self._may_shoot(False):
                accepted = self._verify(m_ss, d)
                if accepted:
                    return self._steady(accepted)
                continue
            if not m_ss and opt.accelerate and self.orbit is None and self._may_shoot(True):
                self._accelerate(d)
        nrec = min(len(self.stats), 2 * opt.irregular_window)
        msg = f"not steady within max_periods={opt.max_periods}"
        if self.unstable:
            msg += f" (nearest orbit unstable, |mu| = {self.unstable:.3g})"
        return self._result(False, 0, msg, self.stats[-nrec:] if nrec else [])

    def _exponent_settled(self):
        """The Lyapunov estimate (when asked for) has converged."""
        return not self.opt.lyapunov or self.lyap.estimate().converged

    def _steady(self, mult):
        nrec = mult * int(np.ceil(self.opt.record_periods / mult))
        return self._result(True, mult, "steady", self.stats[-nrec:])

    def _irregular(self):
        nrec = 2 * self.opt.irregular_window
        msg = (f"not settled: bounded motion with stationary output statistics over "
               f"{nrec} periods, no stable orbit of period <= {self.opt.max_multiplicity} "
               f"found")
        if self.unstable:
            msg += f" (an orbit near the motion is unstable, |mu| = {self.unstable:.3g})"
        return self._result(False, 0, msg, self.stats[-nrec:])

    def _result(self, converged, mult, message, stats):
        if not self.opt.lyapunov:
            est = lyap.NOT_COMPUTED
        elif converged and self.multipliers is not None:
            # over the periods of the map the multipliers are of (the shooting's period for
            # an orbit jumped to), which need not be the detected multiplicity: a period-1
            # orbit shot as a fixed point of P_2 and detected as period 1 has P_2's
            # multipliers, mu^2 of P_1's
            est = lyap.floquet_estimate(self.multipliers, self.T, self.multipliers_periods)
        else:
            est = self.lyap.estimate()
        motion, period = lyap.classify_motion(converged, mult, est)
        samples = None
        if self.t_dense is not None and stats and len(self.dense) >= len(stats):
            last = self.dense[-len(stats):]
            samples = np.concatenate([last[0]] + [d[1:] for d in last[1:]])
        return SteadyResult(converged, self.y, self.h, self.n_total, mult, stats, self.orbit,
                            self.multipliers, self.accelerated, message, self.steps,
                            self.rejected, self.shooting_seconds, est, motion, period,
                            samples)


def settle(it: rk.Integrator, w, y, h, opt: SteadyOptions, out_rows, out_scale) -> SteadyResult:
    """Integrate period by period from the Poincaré state y (phase 0) at excitation
    frequency w until steady (module docstring). ``h``: the first step (None: default);
    ``out_rows``: linear output rows (:meth:`~geardyn.engine.rk.Integrator.output_rows`),
    output 0 is recorded and judged against ``out_scale``."""
    return _Settler(it, w, y, h, opt, out_rows, out_scale).run()
