"""Benchmark: geardyn's NS integrator against scipy.integrate's solvers.

The same driveline steady-state sweep - Case IV, zeta = 0.013, w_bar = 0.80 ... 1.00 in
steps of 0.01 (21 frequencies), swept up and then down - integrated by geardyn's
Dormand-Prince 5(4) kernel (``geardyn.simulate_sweep``) and by scipy's DOP853, Radau and
LSODA, side by side in one run: wall time, right-hand-side (and Jacobian) evaluations,
and the accuracy of the delta_4 extremes against a tight reference.

How the comparison is kept fair
-------------------------------
* **The same equations.** All sides integrate the reduced 5-coordinate System of
  ``geardyn.Driveline(paper_parameters("IV", zeta=0.013)).system()``. scipy gets the
  fastest honest right-hand side a user would write: a numba-compiled ``f(t, y)`` that
  calls geardyn's own kernel (``geardyn.engine.rk._rhs``, work arrays allocated inside,
  the system matrices frozen into the compiled code as constants, so a call costs ~2 us
  from Python), and for Radau and LSODA the analytic Jacobian ``[[0, I], [-M^-1 K_t,
  -M^-1 C_t]]`` (K_t, C_t with the element laws' df/du, df/dv, as in ``rk._rhs``'s
  tangent part), also compiled; it is checked against ``geardyn.engine.rk.rhs``'s
  tangent. The state carries one more component, the running integral of delta_4 (for
  the period mean; geardyn integrates its dense polynomial instead), left out of the
  error control (atol = 1e30); ``f`` evaluations, Jacobian evaluations and LU
  factorisations are counted by scipy's solver objects.
* **The same algorithm.** geardyn's sweep is run with the shooting acceleration and the
  stability verification OFF (``accelerate=False, verify_stability=False``), and with
  the two per-period extras of ``SteadyOptions`` that are not part of the criterion off
  too (``lyapunov=False``: no tangent vector carried from period ``lyapunov_start`` on -
  it would enter geardyn's step control and hold the irregular stop until the exponent
  converged; ``dense_samples=0``: no state samples for the impact measures): what is
  left of ``geardyn.engine.steady.settle`` (``_Settler``) is the stroboscopic criterion
  alone, reimplemented
  here (:class:`Criterion`) and driven by the scipy solvers: period by period, the
  scaled RMS Poincare distance d_m(k) = RMS_i (P_k - P_(k-m))_i / s_i, steady with
  multiplicity m when d_m < ss_tol over max(m, confirm) periods; the bounded
  non-periodic stop after irregular_min periods (two windows of irregular_window periods
  with the same delta_4 statistics, Poincare differences no longer shrinking);
  max_periods; statistics over the last m ceil(record_periods/m) periods (100 when not
  steady); the state at phase 0 and the step size carried to the next frequency. Every
  setting is geardyn's ``SteadyOptions()`` default, and ss_tol = 1e-3 (100 x geardyn's
  default tol) for every method and tolerance, so the criterion is the same everywhere
  and only the integrator changes. That the reimplementation is ``settle``'s is checked
  in the run: driven by geardyn's own integrator it must reproduce
  ``simulate_sweep(accelerate=False, verify_stability=False, lyapunov=False,
  dense_samples=0)`` row for row (periods,
  d4 max/min bit for bit). Extremes of delta_4 are located on each solver's dense output
  (geardyn: roots of dz/dtheta on every step's interpolant; scipy: a sign change of
  delta_4' = c . x' between step ends, then brentq on ``solver.dense_output()``, as
  ``solve_ivp``'s events do); the Poincare states y(kT) are read off the dense output
  (scipy's solver is stepped straight through the periods, never restarted, which
  spares LSODA an order ramp-up at every period; dense output is formed only for the
  steps that hold a period end or an extremum, which spares DOP853 its 3 extra stages on
  every other step).
  geardyn's default settings (with acceleration and stability verification, the Lyapunov
  estimate and the impact measures' dense samples: what a user gets) are timed too, on a
  separate, labelled line.
* **Equal accuracy.** The reference is geardyn's default algorithm at tol 1e-10 (ss_tol
  1e-7; shooting places it on the periodic orbit, verified stable): its delta_4 max/min
  per frequency, checked independently by scipy DOP853 at atol 1e-11 started on the
  reference's orbit state. A frequency is *periodic* when the reference converged there;
  the others (chaotic rattle, mainly w_bar 0.88-0.92 of the down-sweep) are reported
  apart, since no integrator can match a chaotic motion's extremes over a finite window.
  For each method and tolerance the table gives max over frequencies of |d4_max -
  reference| and |d4_min - reference| (mm). For each scipy method the loosest tolerance
  in the scan whose two errors over the periodic frequencies are both <= geardyn's at its
  default tol (1e-5) is its "equal accuracy" tolerance, and wall times are compared
  there. A second, integrator-only, accuracy figure ("orbit err"): the same extremes
  over m ceil(2/m) periods integrated from the reference's orbit state at each periodic
  frequency (no transient, no stopping criterion).
* **Tolerances.** geardyn's error norm is the RMS over the 10 state components of
  est_i / (tol s_i), s = [x_scale, x_scale w]: a purely absolute, per-coordinate scaled
  tolerance. scipy's is RMS (DOP853, Radau) or max (LSODA: ODEPACK's vmnorm) of est_i /
  (atol_i + rtol |y_i|). Matched here: atol_i = tol s_i with the same s and rtol =
  100 eps (scipy's floor, so the relative part is nil), i.e. the same norm for DOP853 and
  Radau up to the extra, uncontrolled component (sqrt(10/11) in the RMS), a stricter one
  for LSODA (max instead of RMS, up to sqrt(10)). Each method's own error estimator still
  differs (DOP853's 5th/3rd-order blend, Radau's filtered 3rd-order estimate, LSODA's
  BDF/Adams local error), which is why the tolerance is scanned and matched by the
  measured accuracy, not by its nominal value.

Timing: every sweep pair (up then down) is run in this process, one thread, after JIT
warm-ups; the timed repeats alternate the methods (geardyn, geardyn default, DOP853, Radau,
LSODA, then again) and the medians are compared. The tolerance scan runs once per setting.
A method whose sweep pair would take more than --max-sweep-min minutes (estimated from
its first frequencies) is run on every --subset-th frequency and its time extrapolated
per frequency (said so in the table).

    python benchmarks/bench_ns_scipy.py [--repeat 3] [--methods DOP853,Radau,LSODA]

Target: geardyn NS >= 50x faster than the best solve_ivp method at equal
accuracy. Last line: a JSON summary.
"""
import argparse
import dataclasses
import json
import os
import statistics
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # 11 x 11 LU in Radau/LSODA: threads hurt
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.integrate  # noqa: E402
import scipy.optimize  # noqa: E402
from numba import njit  # noqa: E402

import geardyn  # noqa: E402
# geardyn internals, in one place (the integrator kernel, its system arrays and error
# scale, the sweep's start state and settings):
from geardyn.engine import rk as _rk  # noqa: E402
from geardyn.engine import steady as _steady  # noqa: E402
from geardyn.engine.starts import linear_start as _linear_start  # noqa: E402
from geardyn.engine.steady import SteadyOptions as _SteadyOptions  # noqa: E402

WBAR = np.round(np.linspace(0.80, 1.00, 21), 6)
CASE, ZETA = "IV", 0.013
GEARDYN_TOL = _SteadyOptions().tol          # 1e-5
SS_TOL = _SteadyOptions().ss_tol            # 1e-3 = 100 x GEARDYN_TOL, for every method
# simulate_sweep reduced to the stroboscopic criterion that Criterion reimplements: no
# shooting, no stability verification, no Lyapunov tangent, no impact-measure samples
CRITERION_ONLY = dict(accelerate=False, verify_stability=False, lyapunov=False,
                      dense_samples=0)
CRITERION_TEXT = ", ".join(f"{k}={v}" for k, v in CRITERION_ONLY.items())
REF_TOL = 1e-10
REF_SS_TOL = 1e-7   # the reference's own criterion (geardyn's default would be 100 x 1e-10)
RTOL = 100 * np.finfo(float).eps            # scipy's floor for rtol: relative part nil
SCAN = {"DOP853": [1e-4, 1e-5, 3e-6, 1e-6], "Radau": [1e-3, 3e-4, 1e-4],
        "LSODA": [1e-4, 1e-5, 3e-6, 1e-6], "RK45": [1e-5]}
SOLVERS = {"DOP853": scipy.integrate.DOP853, "Radau": scipy.integrate.Radau,
           "LSODA": scipy.integrate.LSODA, "RK45": scipy.integrate.RK45,
           "BDF": scipy.integrate.BDF}
NEEDS_JAC = {"Radau", "LSODA", "BDF"}
GEARDYN_SCAN = [1e-4, 1e-6]   # geardyn at other tolerances too (context, not timed again)


# --------------------------------------------------------------------- the problem
def problem():
    params = geardyn.paper_parameters(CASE, zeta=ZETA)
    return params, geardyn.Driveline(params).system()


def compiled_functions(system):
    """numba f(w, t, y) and jac(w, t, y) for y = [x, x', integral of d4] (length 2n + 1).

    The system arrays are closure constants (frozen into the compiled code); f calls
    geardyn's kernel ``rk._rhs`` itself, its ``sd`` argument (an :class:`rk.RKSystem`
    record, unpacked positionally by the kernel) rebuilt inside f as a plain tuple of those
    constants in the record's field order; jac is the analytic Jacobian of the same field,
    the kernel's variational part evaluated on Phi = I.
    """
    rs = _rk.system_arrays(system)
    fields = ("Ax", "Av", "B", "W", "g0", "gc", "gs", "orders", "kinds", "offsets", "pars")
    if tuple(_rk.RKSystem._fields) != fields:
        raise RuntimeError(f"geardyn.engine.rk.RKSystem fields changed: {_rk.RKSystem._fields}")
    Ax, Av, B, W, g0, gc, gs, orders, kinds, offsets, pars = (getattr(rs, k) for k in fields)
    n = Ax.shape[0]
    ne = W.shape[0]
    n2 = 2 * n
    cz = np.ascontiguousarray(system.output("d4"), dtype=float)
    kern = _rk._rhs

    @njit
    def field(w, t, y, nvar, dy):
        """The kernel on the frozen system arrays, with its own work arrays."""
        sd = (Ax, Av, B, W, g0, gc, gs, orders, kinds, offsets, pars)
        u = np.empty((ne, 1))
        v = np.empty((ne, 1))
        ff = np.empty((ne, 1))
        fu = np.empty((ne, 1))
        fv = np.empty((ne, 1))
        kern(t, y, w, sd, nvar, u, v, ff, fu, fv, dy)

    @njit
    def f(w, t, y):
        dy = np.empty(n2 + 1)
        field(w, t, y, 0, dy)
        z = 0.0
        for j in range(n):
            z += cz[j] * y[j]
        dy[n2] = z
        return dy

    @njit
    def jac(w, t, y):
        # the kernel's own tangent: with Phi = I its variational part d(Phi)/dt = A(t, y) Phi
        # is the Jacobian A itself (one implementation of the field and its derivatives)
        ya = np.zeros(n2 + n2 * n2)
        ya[:n2] = y[:n2]
        for i in range(n2):
            ya[n2 + i * n2 + i] = 1.0
        dy = np.empty(n2 + n2 * n2)
        field(w, t, ya, n2, dy)
        J = np.zeros((n2 + 1, n2 + 1))
        J[:n2, :n2] = dy[n2:].reshape(n2, n2)
        for i in range(n):
            J[n2, i] = cz[i]
        return J

    return f, jac, cz


def check_functions(system, f, jac):
    """Max relative differences of f and jac against geardyn.engine.rk.rhs (and its
    tangent)."""
    n2 = 2 * system.n
    rng = np.random.default_rng(1)
    w = 0.9 * system.omega_ref
    y = np.concatenate([_linear_start(system, w), [0.0]])
    df = dj = 0.0
    for k in range(20):
        yy = y.copy()
        yy[:n2] += rng.normal(size=n2) * _rk.state_scale(system, w) * (0.1 + k)
        t = rng.uniform(0, 2 * np.pi / w)
        dy, JPhi = _rk.rhs(system, w, t, yy[:n2], tangent=np.eye(n2))
        a = f(w, t, yy)
        df = max(df, np.max(np.abs(a[:n2] - dy)) / np.max(np.abs(dy)))
        dj = max(dj, np.max(np.abs(jac(w, t, yy)[:n2, :n2] - JPhi)) / np.max(np.abs(JPhi)))
    return df, dj


# ------------------------------------------------------------ the steady-state criterion
class Criterion:
    """geardyn.engine.steady.settle (``_Settler.run``) with accelerate=False,
    verify_stability=False, lyapunov=False (``CRITERION_ONLY``).

    Fed once per excitation period with the Poincare state (2n) and that period's
    (min, max, mean) of delta_4; ``feed`` returns None (go on) or the reason to stop:
    "steady", "irregular" or "max_periods". Then ``row`` gives the sweep row.
    """

    def __init__(self, opt, scale, out_scale, y0):
        if opt.lyapunov:
            raise ValueError("Criterion: reimplements settle with lyapunov=False only")
        self.opt, self.s, self.out_scale = opt, scale, out_scale
        self.hist = [np.array(y0[:scale.size], dtype=float)]
        self.dhist, self.stats = [], []
        self.n_total = 0
        self.mult = 0
        self.reason = None

    def _steady_multiplicity(self):
        return _steady._steady_multiplicity(self.dhist, self.opt)   # geardyn's own rule

    def feed(self, y, st):
        opt = self.opt
        mmax = opt.max_multiplicity
        self.n_total += 1
        self.hist.append(np.array(y[:self.s.size], dtype=float))
        if len(self.hist) > mmax + 1:
            self.hist.pop(0)
        self.stats.append(st)
        kk = len(self.hist) - 1
        d = np.full(mmax, np.inf)
        for m in range(1, min(mmax, kk) + 1):
            d[m - 1] = np.sqrt(np.mean(((self.hist[kk] - self.hist[kk - m]) / self.s) ** 2))
        self.dhist.append(d)
        m_ss = self._steady_multiplicity()
        if m_ss:
            self.mult, self.reason = m_ss, "steady"
            return self.reason
        W = opt.irregular_window
        if (self.n_total >= opt.irregular_min and len(self.stats) >= 2 * W
                and self.n_total % W == 0):
            A = np.array(self.stats[-2 * W:-W])
            B = np.array(self.stats[-W:])
            da = np.array([A[:, 0].min() - B[:, 0].min(), A[:, 1].max() - B[:, 1].max(),
                           A[:, 2].mean() - B[:, 2].mean()])
            dmin = np.array([np.min(dd) for dd in self.dhist[-2 * W:]])
            shrinking = np.median(dmin[W:]) < 0.7 * np.median(dmin[:W])
            if np.all(np.abs(da) < opt.irregular_tol * self.out_scale) and not shrinking:
                self.reason = "irregular"
                return self.reason
        if self.n_total >= opt.max_periods:
            self.reason = "max_periods"
            return self.reason
        return None

    def row(self, wbar):
        opt = self.opt
        if self.reason == "steady":
            nrec = self.mult * int(np.ceil(opt.record_periods / self.mult))
        elif self.reason == "irregular":
            nrec = 2 * opt.irregular_window
        else:
            nrec = min(len(self.stats), 2 * opt.irregular_window)
        st = np.array(self.stats[-nrec:]) if nrec else np.full((1, 3), np.nan)
        return dict(wbar=float(wbar), d4_max=float(st[:, 1].max() * 1e3),
                    d4_min=float(st[:, 0].min() * 1e3), d4_mean=float(st[:, 2].mean() * 1e3),
                    converged=self.reason == "steady", multiplicity=int(self.mult),
                    periods=self.n_total, reason=self.reason or "failed")


# ------------------------------------------------------------------- the integrators
class GeardynPeriods:
    """geardyn's integrator period by period (rk.Integrator.run over [0, T]), driven by
    :class:`Criterion`: checks the criterion against simulate_sweep (must be identical)."""
    name = "geardyn-criterion"

    def __init__(self, system, tol):
        self.system = system
        self.it = _rk.Integrator(system, tol=tol)
        self.rows_c = self.it.output_rows(["d4"])
        self.counts = dict(nfev=0, njev=0, nlu=0, steps=0)

    def settle(self, w, y, h, crit):
        T = 2 * np.pi / w
        while True:
            r = self.it.run(w, 0.0, T, y, h=h, out_rows=self.rows_c)
            if not r.success:
                crit.reason = f"failed: {r.message}"
                return y, h
            self.counts["nfev"] += r.n_fev
            self.counts["steps"] += r.n_accepted + r.n_rejected
            y, h = r.y, r.h
            if crit.feed(y, (r.out_min[0], r.out_max[0], r.out_int[0] / T)):
                return y, h


class ScipySolver:
    """A scipy.integrate OdeSolver (DOP853, Radau, LSODA, ...) stepped through the periods
    of one frequency, driven by :class:`Criterion` (see the module docstring)."""

    def __init__(self, system, method, tol, f, jac, cz):
        self.system, self.method, self.tol = system, method, float(tol)
        self.name = f"{method}"
        self.cls = SOLVERS[method]
        self.f, self.jac, self.cz = f, jac, cz
        self.n = system.n
        self.counts = dict(nfev=0, njev=0, nlu=0, steps=0)

    def make(self, w, y0, h0, t_bound):
        from functools import partial
        n2 = 2 * self.n
        s = _rk.state_scale(self.system, w)
        atol = np.concatenate([self.tol * s, [1e30]])
        kw = dict(rtol=RTOL, atol=atol)
        if h0 is not None:
            kw["first_step"] = min(h0, t_bound)
        if self.method in NEEDS_JAC:
            kw["jac"] = partial(self.jac, w)
        y = np.concatenate([np.asarray(y0[:n2], dtype=float), [0.0]])
        return self.cls(partial(self.f, w), 0.0, y, t_bound, **kw)

    def settle(self, w, y0, h0, crit, max_periods=None):
        n = self.n
        n2 = 2 * n
        cz = self.cz
        T = 2 * np.pi / w
        mp = crit.opt.max_periods if max_periods is None else max_periods
        sol_ = self.make(w, y0, h0, mp * T * (1 + 1e-12))
        k = 1
        tk = T
        z0 = float(cz @ y0[:n])
        zmin = zmax = z0
        q_prev = 0.0
        zp_old = float(cz @ y0[n:n2])
        y_last, h_last = np.asarray(y0, dtype=float)[:n2].copy(), h0
        steps = 0
        try:
            while True:
                msg = sol_.step()
                if sol_.status == "failed":
                    crit.reason = f"failed: {msg}"
                    return y_last, h_last
                steps += 1
                t_old, t = sol_.t_old, sol_.t
                y = sol_.y
                zp = float(cz @ y[n:n2])
                root = zp * zp_old < 0.0
                if not root and t < tk:
                    zv = float(cz @ y[:n])
                    if zv < zmin:
                        zmin = zv
                    elif zv > zmax:
                        zmax = zv
                    zp_old = zp
                    continue
                dense = sol_.dense_output()
                items = []
                if root:
                    def g(s_):
                        return float(cz @ dense(s_)[n:n2])
                    tr = scipy.optimize.brentq(g, t_old, t, xtol=1e-14 * max(1.0, t),
                                               rtol=4 * np.finfo(float).eps)
                    items.append((tr, float(cz @ dense(tr)[:n])))
                items.append((t, float(cz @ y[:n])))
                while tk <= t:
                    items.append((tk, None))
                    k += 1
                    tk = k * T
                items.sort(key=lambda it: it[0])
                for ti, zv in items:
                    if zv is None:
                        yk = dense(ti)
                        zk = float(cz @ yk[:n])
                        zmin = min(zmin, zk)
                        zmax = max(zmax, zk)
                        q = float(yk[n2])
                        stop = crit.feed(yk[:n2], (zmin, zmax, (q - q_prev) / T))
                        y_last, h_last = yk[:n2].copy(), sol_.step_size
                        if stop:
                            return y_last, h_last
                        q_prev = q
                        zmin = zmax = zk
                    else:
                        zmin = min(zmin, zv)
                        zmax = max(zmax, zv)
                zp_old = zp
        finally:
            self.counts["nfev"] += sol_.nfev
            self.counts["njev"] += sol_.njev
            self.counts["nlu"] += sol_.nlu
            self.counts["steps"] += steps


# ------------------------------------------------------------------------ sweeps
class TooSlow(Exception):
    """A sweep pair ran past its deadline (--max-sweep-min)."""


def run_sweeps(driver, system, wbar, opt, directions=("up", "down"), deadline=None):
    """Both sweeps with one driver: (rows per direction, wall s, counts, process CPU s).

    ``deadline`` (time.perf_counter() value): raise :class:`TooSlow` after the first
    frequency that ends past it.
    """
    d4s = float(np.abs(system.output("d4")) @ system.x_scale)
    for k in driver.counts:
        driver.counts[k] = 0
    out = {}
    t0, c0 = time.perf_counter(), time.process_time()
    done = 0
    for direction in directions:
        wb = np.sort(wbar) if direction == "up" else np.sort(wbar)[::-1]
        y = _linear_start(system, wb[0] * system.omega_ref)
        h = None
        rows = []
        for wb_i in wb:
            w = wb_i * system.omega_ref
            crit = Criterion(opt, _rk.state_scale(system, w), d4s, y)
            t1 = time.perf_counter()
            y, h = driver.settle(w, y, h, crit)
            row = crit.row(wb_i)
            row["seconds"] = time.perf_counter() - t1
            rows.append(row)
            done += 1
            if deadline is not None and time.perf_counter() > deadline:
                raise TooSlow(f"{done} of {len(directions) * len(wb)} frequencies in "
                              f"{time.perf_counter() - t0:.0f} s")
        out[direction] = rows
    return out, time.perf_counter() - t0, dict(driver.counts), time.process_time() - c0


def geardyn_sweeps(params, wbar, **options):
    """simulate_sweep up then down (public API): (rows per direction, wall s, CPU s)."""
    out = {}
    t0, c0 = time.perf_counter(), time.process_time()
    for direction in ("up", "down"):
        df = geardyn.simulate_sweep(params, wbar, direction, progress=False, **options)
        out[direction] = [dict(wbar=float(r.wbar), d4_max=float(r.d4_max),
                               d4_min=float(r.d4_min), d4_mean=float(r.d4_mean),
                               converged=bool(r.converged), multiplicity=int(r.multiplicity),
                               periods=int(r.periods), steps=int(r.steps + r.rejected),
                               seconds=float(r.seconds),
                               reason=("steady" if r.converged else
                                       "irregular" if str(r.message).startswith("not settled")
                                       else "max_periods"),
                               state=np.asarray(r.state, dtype=float))
                          for r in df.to_frame().itertuples()]
    return out, time.perf_counter() - t0, time.process_time() - c0


def errors(rows, ref, periodic):
    """max |d d4_max|, max |d d4_min| (mm) over the periodic rows and over all rows
    (rows matched to the reference by frequency: a subset of the grid is fine)."""
    res = {}
    for label, sel in (("periodic", True), ("all", False)):
        emax = emin = 0.0
        for direction in rows:
            rd = {rr["wbar"]: rr for rr in ref[direction]}
            for r in rows[direction]:
                rr = rd[r["wbar"]]
                if sel and not periodic[direction][rr["wbar"]]:
                    continue
                emax = max(emax, abs(r["d4_max"] - rr["d4_max"]))
                emin = max(emin, abs(r["d4_min"] - rr["d4_min"]))
        res[label] = (emax, emin)
    return res


def orbit_errors(driver, system, ref, periodic, opt):
    """Integrator-only accuracy: from the reference's orbit state at every periodic
    frequency, m ceil(record/m) periods; max |d d4_max|, |d d4_min| (mm) against it."""
    d4s = float(np.abs(system.output("d4")) @ system.x_scale)
    emax = emin = 0.0
    for direction in ref:
        for rr in ref[direction]:
            if not periodic[direction][rr["wbar"]]:
                continue
            m = rr["multiplicity"]
            nrec = m * int(np.ceil(opt.record_periods / m))
            w = rr["wbar"] * system.omega_ref
            # nrec periods, never steady earlier (confirm > nrec), no irregular stop
            o = dataclasses.replace(opt, max_periods=nrec, confirm=nrec + 5,
                                    irregular_min=10 ** 6)
            crit = Criterion(o, _rk.state_scale(system, w), d4s, rr["state"])
            driver.settle(w, rr["state"], None, crit)
            st = np.array(crit.stats[-nrec:])
            emax = max(emax, abs(st[:, 1].max() * 1e3 - rr["d4_max"]))
            emin = max(emin, abs(st[:, 0].min() * 1e3 - rr["d4_min"]))
    return emax, emin


def seconds_over(rows, periodic, only_periodic):
    """Sum of the per-frequency wall seconds (all rows, or the periodic ones)."""
    return sum(r["seconds"] for d in rows for r in rows[d]
               if not only_periodic or periodic[d][r["wbar"]])


def _fmt_tol(t):
    return f"{t:.0e}".replace("e-0", "e-")


def _load():
    a = os.getloadavg()
    return f"{a[0]:.2f} {a[1]:.2f} {a[2]:.2f}"


def reaches(r, g, slack):
    """Does entry r reach geardyn's (g) accuracy? Integrator-only (orbit) errors <= g's,
    and the sweep errors over the periodic frequencies <= slack x g's (see --slack)."""
    return (r["orbit"][0] <= g["orbit"][0] and r["orbit"][1] <= g["orbit"][1]
            and r["errors"]["periodic"][0] <= slack * g["errors"]["periodic"][0]
            and r["errors"]["periodic"][1] <= slack * g["errors"]["periodic"][1])


def reaches_strict(r, g):
    """The sweep errors alone, strictly: both <= geardyn's (periodic frequencies)."""
    return (r["errors"]["periodic"][0] <= g["errors"]["periodic"][0]
            and r["errors"]["periodic"][1] <= g["errors"]["periodic"][1])


# --------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="timed repeats (alternating)")
    ap.add_argument("--methods", default="DOP853,Radau,LSODA,RK45",
                    help="scipy methods (RK45 is geardyn's own Dormand-Prince 5(4) tableau)")
    ap.add_argument("--scan", default=None,
                    help="tolerances scanned: '1e-4,1e-5' for every method, or per "
                         "method 'DOP853=1e-5;LSODA=3e-6' (default: SCAN in this file)")
    ap.add_argument("--slack", type=float, default=2.0,
                    help="equal accuracy: sweep errors within this factor of geardyn's "
                         "(they are dominated by the shared criterion's stopping residue)")
    ap.add_argument("--max-sweep-min", type=float, default=15.0,
                    help="a sweep pair past this many minutes is stopped and run on every "
                         "--subset-th frequency instead, its time extrapolated")
    ap.add_argument("--subset", type=int, default=4)
    ap.add_argument("--repeat-max-min", type=float, default=6.0,
                    help="an equal-accuracy setting whose scan run took longer is not "
                         "repeated (n = 1); the other scan settings are run once anyway")
    ap.add_argument("--quick", action="store_true",
                    help="smoke test: 5 frequencies, tolerance 1e-5 only, 1 repeat")
    ap.add_argument("--json", default=None, help="also write the JSON summary to this file")
    args = ap.parse_args(argv)
    methods = [m for m in args.methods.split(",") if m]
    for m in methods:
        if m not in SOLVERS:
            ap.error(f"--methods: unknown method {m!r} (choose from {sorted(SOLVERS)})")
    wbar = WBAR[::5] if args.quick else WBAR
    repeat = 1 if args.quick else args.repeat
    ref_tol, ref_ss = (1e-8, 1e-5) if args.quick else (REF_TOL, REF_SS_TOL)
    scan = {m: [GEARDYN_TOL] if args.quick else SCAN.get(m, [GEARDYN_TOL]) for m in methods}
    if args.scan:   # "1e-4,1e-5" for every method, or "DOP853=1e-5;LSODA=3e-6,1e-6"
        if "=" in args.scan:
            for part in args.scan.split(";"):
                m, _, tols = part.partition("=")
                if m.strip() not in scan:
                    ap.error(f"--scan: {m!r} is not among --methods")
                scan[m.strip()] = [float(x) for x in tols.split(",")]
        else:
            scan = {m: [float(x) for x in args.scan.split(",")] for m in methods}

    params, system = problem()
    opt = _SteadyOptions(ss_tol=SS_TOL, **CRITERION_ONLY)
    load_start = _load()
    print(f"geardyn {geardyn.__version__}, scipy {scipy.__version__}, numpy {np.__version__}; "
          f"load average at the start {load_start} on {os.cpu_count()} CPUs", flush=True)
    print(f"Case {CASE}, zeta = {ZETA}: w_bar {wbar[0]:.2f} ... {wbar[-1]:.2f} "
          f"({wbar.size} frequencies) up, then down; criterion ss_tol = {opt.ss_tol:g}, "
          f"confirm {opt.confirm}, max_periods {opt.max_periods}, irregular stop after "
          f"{opt.irregular_min} periods (windows of {opt.irregular_window})", flush=True)

    # ---- the functions scipy gets, checked against geardyn's; JIT warm-ups
    t0 = time.perf_counter()
    f, jac, cz = compiled_functions(system)
    df, dj = check_functions(system, f, jac)
    print(f"scipy's f and jac (numba, compiled in {time.perf_counter() - t0:.1f} s) against "
          f"geardyn.engine.rk.rhs: max rel. difference {df:.1e} (f), {dj:.1e} (Jacobian)",
          flush=True)
    geardyn_sweeps(params, wbar[:2], **CRITERION_ONLY)
    geardyn_sweeps(params, wbar[:2])
    for m in methods:
        run_sweeps(ScipySolver(system, m, GEARDYN_TOL, f, jac, cz), system, wbar[:2], opt,
                   directions=("up",))

    # ---- the criterion: driven by geardyn's integrator it must be simulate_sweep's
    g_rows, g_wall, g_cpu = geardyn_sweeps(params, wbar, **CRITERION_ONLY)
    c_rows, c_wall, c_counts, _ = run_sweeps(GeardynPeriods(system, GEARDYN_TOL), system, wbar,
                                             opt)
    same = sum(a["periods"] == b["periods"] and a["d4_max"] == b["d4_max"]
               and a["d4_min"] == b["d4_min"] and a["converged"] == b["converged"]
               for d in g_rows for a, b in zip(c_rows[d], g_rows[d]))
    n_rows = sum(len(v) for v in g_rows.values())
    print(f"criterion check: this script's criterion driven by geardyn's integrator "
          f"reproduces simulate_sweep({CRITERION_TEXT}) in "
          f"{same} of {n_rows} rows (periods, converged, d4 max/min identical); "
          f"{g_wall:.1f} s and {c_wall:.1f} s", flush=True)
    if same != n_rows:
        print("  WARNING: the reimplemented criterion differs from geardyn's")

    # ---- reference: geardyn's default algorithm, tight (both sweeps in two threads;
    # dense_samples=0: the impact measures' samples are not needed, they change no number)
    from concurrent.futures import ThreadPoolExecutor
    t0 = time.perf_counter()
    with ThreadPoolExecutor(2) as ex:
        fut = {d: ex.submit(geardyn.simulate_sweep, params, wbar, d, progress=False,
                            tol=ref_tol, ss_tol=ref_ss, dense_samples=0)
               for d in ("up", "down")}
        ref = {d: [dict(wbar=float(r.wbar), d4_max=float(r.d4_max), d4_min=float(r.d4_min),
                        converged=bool(r.converged), multiplicity=int(r.multiplicity),
                        periods=int(r.periods), message=str(r.message),
                        state=np.asarray(r.state, dtype=float))
                   for r in fut[d].result().to_frame().itertuples()] for d in ("up", "down")}
    periodic = {d: {r["wbar"]: r["converged"] for r in ref[d]} for d in ref}
    nonper = {d: [r["wbar"] for r in ref[d] if not r["converged"]] for d in ref}
    n_per = sum(v for d in periodic for v in periodic[d].values())
    print(f"reference: geardyn's default algorithm at tol {ref_tol:g} (ss_tol {ref_ss:g}), "
          f"{time.perf_counter() - t0:.0f} s; periodic (converged on a stable orbit) at "
          f"{n_per} of {n_rows} frequencies; not periodic: up "
          f"{[f'{w:.2f}' for w in nonper['up']]}, down {[f'{w:.2f}' for w in nonper['down']]}",
          flush=True)
    e_chk = orbit_errors(ScipySolver(system, "DOP853", ref_tol / 10, f, jac, cz), system, ref,
                         periodic, opt)
    print(f"reference check: scipy DOP853 at tol {ref_tol / 10:g} from the reference's orbit "
          f"states: max |d d4_max| = {e_chk[0]:.1e} mm, max |d d4_min| = {e_chk[1]:.1e} mm",
          flush=True)

    # ---- results: (label, tol) -> entry
    results = {}

    def add(label, tol, rows, wall, cpu, counts, orbit, extrapolated=None, factor=1.0,
            untimed=False):
        """Record one run; ``untimed``: a first run that is not part of the alternation
        (scan, criterion check): left out of the medians once repeats exist."""
        key = (label, tol)
        r = results.get(key)
        if r is None:
            r = results[key] = dict(method=label, tol=tol, walls=[], cpus=[],
                                    walls_periodic=[], rows=rows, counts=counts, orbit=orbit,
                                    extrapolated=extrapolated, first_untimed=untimed,
                                    errors=errors(rows, ref, periodic), paired=[],
                                    paired_cpu=[])
        r["walls"].append(wall * factor)
        r["cpus"].append(cpu * factor)
        total = max(seconds_over(rows, periodic, False), 1e-12)
        r["walls_periodic"].append(seconds_over(rows, periodic, True) / total * wall * factor)
        return r

    def scan_line(r, note=""):
        e, o = r["errors"], r["orbit"]
        return (f"  {r['method']:8s} tol {_fmt_tol(r['tol']):>5s}: {r['walls'][-1]:7.1f} s "
                f"({r['cpus'][-1]:6.1f} s CPU), "
                f"max|d d4_max| {e['periodic'][0]:.1e} / {e['all'][0]:.1e} mm, "
                f"max|d d4_min| {e['periodic'][1]:.1e} / {e['all'][1]:.1e} mm "
                f"(periodic / all); orbit err {o[0]:.1e} / {o[1]:.1e} mm (d4_max / d4_min)"
                + (f"  [{note}]" if note else "")
                + (f"  [{r['extrapolated']}]" if r["extrapolated"] else ""))

    print("\ntolerance scan (one run per setting; the same sweeps and criterion):", flush=True)
    g_key, gd_key = ("geardyn", GEARDYN_TOL), ("geardyn default", GEARDYN_TOL)
    add("geardyn", GEARDYN_TOL, g_rows, g_wall, g_cpu, c_counts,
        orbit_errors(GeardynPeriods(system, GEARDYN_TOL), system, ref, periodic, opt),
        untimed=True)
    print(scan_line(results[g_key], "simulate_sweep without acceleration"), flush=True)
    for tol in ([] if args.quick else GEARDYN_SCAN):
        drv = GeardynPeriods(system, tol)
        rows, wall, counts, cpu = run_sweeps(drv, system, wbar, opt)
        r = add("geardyn", tol, rows, wall, cpu, counts,
                orbit_errors(drv, system, ref, periodic, opt), untimed=True)
        print(scan_line(r, "rk.Integrator with this script's criterion"), flush=True)
    for m in methods:
        for tol in scan[m]:
            drv = ScipySolver(system, m, tol, f, jac, cz)
            try:
                rows, wall, counts, cpu = run_sweeps(
                    drv, system, wbar, opt,
                    deadline=time.perf_counter() + 60 * args.max_sweep_min)
                extrap, factor = None, 1.0
            except TooSlow as exc:
                wsub = wbar[::args.subset]
                rows, wall, counts, cpu = run_sweeps(drv, system, wsub, opt)
                factor = wbar.size / wsub.size
                counts = {k: int(v * factor) for k, v in counts.items()}
                extrap = (f"stopped past {args.max_sweep_min:g} min ({exc}): run on "
                          f"{wsub.size} + {wsub.size} frequencies, time and counts x "
                          f"{factor:.2f} (per frequency)")
            r = add(m, tol, rows, wall, cpu, counts,
                    orbit_errors(drv, system, ref, periodic, opt), extrap, factor, untimed=True)
            print(scan_line(r), flush=True)

    # ---- equal accuracy
    g = results[g_key]
    chosen, strict = {}, {}
    for m in methods:
        ok = [t for t in scan[m] if reaches(results[(m, t)], g, args.slack)]
        chosen[m] = max(ok) if ok else None
        ok = [t for t in scan[m] if reaches_strict(results[(m, t)], g)]
        strict[m] = max(ok) if ok else None
    print(f"\nequal accuracy = orbit errors <= geardyn's ({g['orbit'][0]:.2e} / "
          f"{g['orbit'][1]:.2e} mm) and sweep errors over the periodic frequencies <= "
          f"{args.slack:g} x geardyn's ({g['errors']['periodic'][0]:.2e} / "
          f"{g['errors']['periodic'][1]:.2e} mm): loosest such tolerance "
          + ", ".join(f"{m} {_fmt_tol(t) if t else 'none scanned'}" for m, t in chosen.items()),
          flush=True)
    print("  (the sweep errors alone, strictly <= geardyn's, would pick: "
          + ", ".join(f"{m} {_fmt_tol(t) if t else 'none scanned'}" for m, t in strict.items())
          + ")", flush=True)

    # ---- timed repeats: geardyn between every other setting (paired ratios)
    others = [gd_key]
    single = []
    for m in methods:
        t = chosen[m]
        if t is None:
            continue
        r = results[(m, t)]
        if r["extrapolated"] or r["walls"][0] > 60 * args.repeat_max_min:
            single.append((m, t))
        else:
            others.append((m, t))
    print(f"\ntimed runs: {repeat} rounds of geardyn, then each of "
          f"{', '.join(f'{k[0]}@{_fmt_tol(k[1])}' for k in others)} followed by geardyn "
          "again (each run's ratio is taken against the mean of the geardyn runs just "
          "before and after it)"
          + (f"; not repeated (scan run only, over {args.repeat_max_min:g} min or "
             f"extrapolated): {', '.join(f'{k[0]}@{_fmt_tol(k[1])}' for k in single)}"
             if single else ""), flush=True)

    def timed(label, tol):
        if label == "geardyn":
            rows, wall, cpu = geardyn_sweeps(params, wbar, **CRITERION_ONLY)
            add(label, tol, rows, wall, cpu, None, None)
        elif label == "geardyn default":
            rows, wall, cpu = geardyn_sweeps(params, wbar)
            add(label, tol, rows, wall, cpu, dict(nfev=-1), (float("nan"), float("nan")))
        else:
            rows, wall, counts, cpu = run_sweeps(ScipySolver(system, label, tol, f, jac, cz),
                                                 system, wbar, opt)
            add(label, tol, rows, wall, cpu, counts, None)
        print(f"  {label:15s} tol {_fmt_tol(tol):>5s} {wall:8.1f} s ({cpu:7.1f} s CPU; "
              f"load {_load()})", flush=True)
        return wall, cpu

    for k in range(repeat):
        print(f" round {k + 1}:", flush=True)
        g_prev = timed(*g_key)
        for key in others[k % len(others):] + others[:k % len(others)]:
            x = timed(*key)
            g_next = timed(*g_key)
            results[key]["paired"].append(x[0] / (0.5 * (g_prev[0] + g_next[0])))
            results[key]["paired_cpu"].append(x[1] / (0.5 * (g_prev[1] + g_next[1])))
            g_prev = g_next
    load_end = _load()

    # ---- the table
    def med(r, key="walls"):
        v = r[key][1:] if (r["first_untimed"] and len(r[key]) > 1) else r[key]
        return statistics.median(v), len(v)

    g_med, g_cpu = med(g)[0], med(g, "cpus")[0]
    g_med_p = med(g, "walls_periodic")[0]

    def ratios(r):
        """(wall ratio, CPU ratio): median of the paired ratios, else against geardyn's
        median (scan-only settings)."""
        if r["paired"]:
            return statistics.median(r["paired"]), statistics.median(r["paired_cpu"]), True
        return med(r)[0] / g_med, med(r, "cpus")[0] / g_cpu, False

    print(f"\nNS sweeps up and down, {wbar.size} + {wbar.size} frequencies w_bar "
          f"{wbar[0]:.2f}-{wbar[-1]:.2f} (Case {CASE}, zeta {ZETA}); load average "
          f"{load_start} at the start, {load_end} at the end ({os.cpu_count()} CPUs). "
          f"wall / CPU s: medians of n runs; ratio = wall (CPU) over geardyn's, the median of "
          f"the paired ratios for the repeated settings (p), else over geardyn's median; "
          f"'per.' = wall over the periodic frequencies only. Errors (mm) against the "
          f"reference (tol {ref_tol:g}), over the periodic / all frequencies")
    hdr = (f"{'method':16s} {'tol':>5s} {'wall s':>7s} {'CPU s':>7s} {'n':>2s} "
           f"{'ratio':>7s} {'CPU':>6s} {'per. s':>7s} {'ratio':>6s} {'RHS evals':>10s} "
           f"{'jac / LU':>15s} {'periods':>7s} {'max|dd4_max| per./all':>21s} "
           f"{'max|dd4_min| per./all':>21s} {'orbit err max/min':>17s}")
    print(hdr)
    print("-" * len(hdr))
    table = []
    order = [g_key, gd_key] + sorted(
        (k for k in results if k not in (g_key, gd_key)),
        key=lambda k: ((["geardyn"] + methods).index(k[0]), -k[1]))
    for key in order:
        r = results[key]
        wall, nw = med(r)
        cpu = med(r, "cpus")[0]
        wall_p = med(r, "walls_periodic")[0]
        rw, rc, paired = (1.0, 1.0, False) if key == g_key else ratios(r)
        e, o, c = r["errors"], r["orbit"], r["counts"]
        periods = sum(x["periods"] for d in r["rows"] for x in r["rows"][d])
        jl = f"{c['njev']} / {c['nlu']}" if key[0] in NEEDS_JAC else "-"
        rhs = c.get("nfev", -1)
        mark = ("*" if chosen.get(key[0]) == key[1] else "") + \
               ("s" if strict.get(key[0]) == key[1] else "")
        print(f"{key[0] + mark:16s} {_fmt_tol(key[1]):>5s} {wall:7.1f} {cpu:7.1f} {nw:2d} "
              f"{rw:5.1f}x{'p' if paired else ' '} {rc:5.1f}x {wall_p:7.1f} "
              f"{wall_p / g_med_p:5.1f}x {rhs if rhs >= 0 else '-':>10} {jl:>15s} "
              f"{periods:7d} {e['periodic'][0]:9.1e} /{e['all'][0]:8.1e}  "
              f"{e['periodic'][1]:9.1e} /{e['all'][1]:8.1e}  {o[0]:8.1e}/{o[1]:8.1e}"
              + (f"  [{r['extrapolated']}]" if r["extrapolated"] else ""))
        table.append(dict(method=key[0], tol=key[1], wall_median_s=wall, cpu_median_s=cpu,
                          n_runs=nw, walls_s=r["walls"], cpus_s=r["cpus"], ratio_wall=rw,
                          ratio_cpu=rc, paired=paired, paired_ratios=r["paired"],
                          wall_periodic_s=wall_p, ratio_periodic=wall_p / g_med_p,
                          rhs_evals=int(rhs), jac_evals=int(c.get("njev", 0)),
                          lu=int(c.get("nlu", 0)), periods=int(periods),
                          err_d4max_periodic_mm=e["periodic"][0], err_d4max_all_mm=e["all"][0],
                          err_d4min_periodic_mm=e["periodic"][1], err_d4min_all_mm=e["all"][1],
                          orbit_err_d4max_mm=o[0], orbit_err_d4min_mm=o[1],
                          extrapolated=r["extrapolated"],
                          equal_accuracy=chosen.get(key[0]) == key[1],
                          equal_accuracy_strict_sweep=strict.get(key[0]) == key[1]))
    print(f"geardyn = simulate_sweep({CRITERION_TEXT}), the criterion "
          "every other line uses (geardyn at other tolerances: rk.Integrator driven by this "
          "script's criterion, one run); geardyn default = simulate_sweep with its defaults "
          "(shooting acceleration, stability verification, Lyapunov estimate, impact-measure "
          "samples: what a user gets; its RHS count, "
          "tangent evaluations included, is not exposed). n = runs in the median (the scan "
          "run is left out when repeats exist). * = equal accuracy (orbit errors <= "
          f"geardyn's, sweep errors <= {args.slack:g} x); s = sweep errors alone <= geardyn's")

    # ---- frequencies where the motion is not periodic
    print("\nfrequencies where the reference is not periodic: periods integrated and how "
          "the criterion ended (steady / irregular = bounded, not settled / max_periods):")
    for d in ("up", "down"):
        for rr in ref[d]:
            if rr["converged"]:
                continue
            cells = []
            for key in order:
                x = [x for x in results[key]["rows"][d] if x["wbar"] == rr["wbar"]]
                if x:
                    x = x[0]
                    how = x.get("reason") or ("steady" if x["converged"] else "not steady")
                    cells.append(f"{key[0]}@{_fmt_tol(key[1])} {x['periods']} {how}")
            print(f"  {d:4s} {rr['wbar']:.2f}: reference {rr['periods']} periods "
                  f"({rr['message'][:30]}...); " + "; ".join(cells))

    summary = dict(benchmark="ns_scipy", case=CASE, zeta=ZETA, wbar=[float(x) for x in wbar],
                   geardyn_tol=GEARDYN_TOL, ss_tol=opt.ss_tol, ref_tol=ref_tol,
                   ref_ss_tol=ref_ss, load_start=load_start, load_end=load_end,
                   repeat=repeat, criterion_rows_identical=f"{same}/{n_rows}",
                   reference_check_mm=list(e_chk), non_periodic=nonper, slack=args.slack,
                   chosen_tol=chosen, chosen_tol_strict_sweep=strict, table=table,
                   target_ratio=50.0)
    gdef = results[gd_key]
    rdw, rdc, _ = ratios(gdef)
    for name, pick in (("equal accuracy", chosen), ("sweep errors alone", strict)):
        cands = [(ratios(results[(m, t)])[0], m, t) for m, t in pick.items() if t is not None]
        if not cands:
            print(f"\n{name}: no scipy method reached geardyn's accuracy in the scan")
            continue
        rw, m, t = min(cands)
        rb = results[(m, t)]
        _, rc, paired = ratios(rb)
        ratio_p = med(rb, "walls_periodic")[0] / g_med_p
        print(f"\nbest scipy method at {name}: {m} tol {_fmt_tol(t)} ({med(rb)[0]:.1f} s "
              f"wall, {med(rb, 'cpus')[0]:.1f} s CPU; geardyn {g_med:.1f} s, {g_cpu:.1f} s "
              f"CPU): geardyn NS is {rw:.1f}x faster in wall time "
              f"({'paired' if paired else 'medians'}), {rc:.1f}x in CPU time, "
              f"{ratio_p:.1f}x over the periodic frequencies; target >= 50x "
              f"{'met' if rw >= 50 else 'NOT met'}. Against geardyn's defaults (acceleration "
              f"on, {med(gdef)[0]:.1f} s): {rw / rdw:.1f}x wall, {rc / rdc:.1f}x CPU")
        summary[("best" if pick is chosen else "best_strict_sweep")] = dict(
            method=m, tol=t, ratio_wall=rw, ratio_cpu=rc, ratio_periodic=ratio_p,
            ratio_vs_geardyn_default_wall=rw / rdw, ratio_vs_geardyn_default_cpu=rc / rdc)
    print(json.dumps(summary))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(summary, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
