"""Frequency responses of the driveline: HBM and NS side by side.

HBM (frequency domain). :func:`hbm_response` traces the HBM branch
(:mod:`geardyn.engine.continuation`) of the paper's driveline over w_bar and tabulates
what the paper plots, max / mean / min of delta_4 (mm), with the impact regime
(:mod:`geardyn.driveline.measures`) and the stability of every point by the chosen
verdict (:mod:`geardyn.engine.stability`: Floquet's by default, Hill's for the paper's
method), with the one-period return check that tells whether the point is a motion.
:func:`hbm_sweep` reconstructs a slow up- or down-sweep from that branch: it follows the
branch in the sweep direction while it is stable; where the branch folds back or loses
stability it jumps, at the same w_bar, to the next stable part of the branch that runs on
in the sweep direction (the jump of the paper's up/down curves). Points it skips are the
unstable or unreached parts; the landing point carries ``jump = True``.

NS (time domain, the paper's Section 3). :func:`simulate` integrates the gauged
5-coordinate system of :mod:`geardyn.driveline.model` (Eq. 2a with the rigid-body mode
removed, docs/model.md, section 10) with the adaptive Dormand-Prince 5(4) method of
:mod:`geardyn.engine.rk` under the engine torque of Eq. (9),
T_E(t) = T_m + T_p cos(w t + phi_p), and returns the time history sampled by dense output
on a uniform grid: q(t), the physical angles theta = T q and delta_4 = rho_u (Eq. 8).
:func:`simulate_sweep` follows the response over a list of frequencies w_bar = w/w_n,
up or down: the state reached at one frequency, taken at the stroboscopic instant
t = 0 (mod T) where the excitation phase is zero, starts the next (phase continuous).
At each frequency the steady state is detected by :func:`geardyn.engine.steady.settle`
(options :class:`~geardyn.engine.steady.SteadyOptions`; its docstring tells how a
periodic, an irregular and an unsettled motion are told apart); the row reports delta_4
max/mean/min (mm) over the recorded periods, the regime, the period multiplicity and the
largest Floquet multiplier of the accepted orbit. :func:`steady_state` is one such
frequency. Default start (``x0=None``, ``"linear"``): the linear response around the
static equilibrium (:mod:`geardyn.engine.starts`); ``"static"``: the equilibrium at rest.

The results are values (:mod:`geardyn.driveline.results`): :class:`Response`,
:class:`Sweep` and :class:`TimeSweep`, their rows by ``to_frame()``.
"""
from __future__ import annotations

import dataclasses
import math
import time
import warnings

import numpy as np
import pandas as pd

from .._checks import check_flag, check_integer, check_number, is_real as _is_real
from ..engine import lyapunov as lyap
from ..engine import rk
from ..engine import stability as _stability
from ..engine.continuation import TraceOptions, solve_and_continue, trace_options
from ..engine.forces import KIND_GEAR
from ..engine.locate import bisect
from ..engine.shooting import ORBIT_RESIDUAL, TANGENT_FACTOR, nearest_orbit, return_residual
from ..engine.starts import initial_state
from ..engine.steady import SteadyOptions, SteadyResult, settle, steady_options
from ..engine.system import System
from . import impacts as _impacts
from .measures import classify_regime
from .model import Driveline, as_model
from .parameters import Parameters
from .results import Response, Sweep, TimeSweep

COLUMNS = ("wbar", "d4_max", "d4_mean", "d4_min", "regime", "stable", "mu_max",
           "newton_iterations", "fold", "bifurcation") + _impacts.COLUMNS


# ---------------------------------------------------------------- argument checks
# The public entry points check their arguments before any work and name the argument the
# user typed (``wbar_start``, not the engine's ``w_start``): ValueError for a bad value,
# TypeError for a wrong ``params``.
def check_warn(warn) -> bool:
    """The ``warn`` argument of the tracing entry points (True or False, else a
    ValueError naming ``warn``)."""
    return check_flag("warn", warn)


# ------------------------------------------------------------- incomplete results
# A traced branch, diagram or family that does not cover the requested range is returned
# as far as it got (its result says so); the entry point also warns, unless ``warn=False``.
# One implementation for all of them: :func:`warn_incomplete`.
def format_value(v) -> str:
    """A parameter value (w_bar, ratio) as the incompleteness warnings print it."""
    return f"{float(v):.5g}"


def stopped_at(name, lam, start, end, what="the branch") -> str:
    """Where a trace from ``start`` towards ``end`` stopped, in words: the furthest
    ``lam`` it reached towards ``end`` of the requested range, and where it ended when
    that is elsewhere (a branch that turned back)."""
    lam = np.asarray(lam, float).ravel()
    req = f"{format_value(start)} -> {format_value(end)}"
    if not lam.size:
        return f"{what} has no point of the requested {name} {req}"
    far = float(lam.max() if end > start else lam.min())
    if lam[-1] == far:
        return f"{what} stopped at {name} = {format_value(far)} of the requested {req}"
    return (f"{what} reached {name} = {format_value(far)} of the requested {req} and ended "
            f"at {name} = {format_value(lam[-1])}")


def warn_incomplete(entry, where, why, stacklevel=2) -> None:
    """The warning of an incomplete result: a UserWarning ``"<entry>: <where>: <why>"``.

    ``entry`` names the public function, ``where`` says how far the result got (e.g.
    :func:`stopped_at`), ``why`` is the tracer's stop reason. ``stacklevel`` is counted
    from the function that calls this, as :func:`warnings.warn` counts it (2, for an entry
    point calling it directly: the user's line that called the entry point)."""
    warnings.warn(f"{entry}: {where}: {why} (the result holds what was traced; "
                  "warn=False silences this warning)", UserWarning, stacklevel=stacklevel + 1)


def check_params(params, allow_system=False):
    """The model of ``params`` (:func:`geardyn.driveline.model.as_model`), or a System as
    it is when ``allow_system``; a TypeError naming ``params`` otherwise."""
    if allow_system and isinstance(params, System):
        return params
    return as_model(params)


def check_x0(x0, name="x0"):
    """A start named by string is checked by the engine; a state must be numbers."""
    if x0 is None or isinstance(x0, str):
        return
    try:
        y = np.asarray(x0, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{name}: must be 'linear', 'static' or a state array of finite "
                         f"numbers, got {x0!r}") from None
    if y.ndim > 2 or not np.all(np.isfinite(y)):
        raise ValueError(f"{name}: must be 'linear', 'static' or a state array of finite "
                         f"numbers, got {x0!r}")


# keywords of the HBM entry points that are not TraceOptions fields
_HBM_KEYWORDS = ("nt", "X0", "symmetry", "quadrature")


def check_trace_options(options: dict, extra=_HBM_KEYWORDS) -> None:
    """The tracer's keyword options (:class:`~geardyn.engine.continuation.TraceOptions`
    fields, or ``options=TraceOptions(...)``) and the HBM keywords ``extra``, checked
    before any work: an unknown or misspelt name is refused as a solver option by name."""
    rest = {k: v for k, v in options.items() if k not in extra}
    known = [f.name for f in dataclasses.fields(TraceOptions)]
    for k in rest:
        if k != "options" and k not in known:
            raise ValueError(f"{k}: unknown solver option (tracer options: "
                             f"{', '.join(known)}; also {', '.join(extra)})")
    trace_options(rest)
    if options.get("nt") is not None:
        check_integer("nt", options["nt"], 1)
    if "symmetry" in options:
        check_flag("symmetry", options["symmetry"])
    if "stability" in options:
        _stability.choose(options["stability"])
    if "quadrature" in options and options["quadrature"] not in ("cell", "point"):
        raise ValueError(f"quadrature: must be 'cell' or 'point', got {options['quadrature']!r}")
    if options.get("X0") is not None:
        try:
            X0 = np.asarray(options["X0"], dtype=float)
        except (TypeError, ValueError, OverflowError):
            X0 = None
        if X0 is None or X0.ndim != 2 or not np.all(np.isfinite(X0)):
            raise ValueError(f"X0: must be a 2-D array of finite harmonics (H x n), got "
                             f"{options['X0']!r}")


def check_steady_options(options: dict) -> SteadyOptions:
    """:class:`~geardyn.engine.steady.SteadyOptions` from keyword options, each value's type
    checked first (a misspelt name or a wrong type is a ValueError naming the option)."""
    fields = {f.name: f for f in dataclasses.fields(SteadyOptions)}
    for name, v in options.items():
        if name not in fields:
            raise ValueError(f"{name}: unknown solver option (steady-state options: "
                             f"{', '.join(fields)})")
        default = fields[name].default
        if isinstance(default, bool):
            check_flag(name, v)
        elif isinstance(default, int):
            check_integer(name, v, 0)
        elif v is not None or default is not None:
            check_number(name, v)
    return steady_options(options)


# ------------------------------------------------------------------------------- HBM
def branch_table(br, b, param_col="wbar", n_samples=1024, measures=True):
    """The :class:`~geardyn.driveline.results.Response` of a
    :class:`~geardyn.engine.continuation.Branch`: its rows (delta_4 in mm) with the impact
    and energy columns of :mod:`geardyn.driveline.impacts` (NaN with ``measures=False``)."""
    st = br.stats(br.system.observed, n_samples) * 1e3 if len(br) else np.zeros((0, 3))
    df = pd.DataFrame({
        param_col: np.asarray(br.lam, float),
        "d4_max": st[:, 0], "d4_mean": st[:, 1], "d4_min": st[:, 2],
        "regime": [classify_regime(v * 1e-3, b) for v in st[:, 2]],
        "stable": [bool(v) if v is not None else None for v in br.stable],
        "mu_max": [_mu_max(br, i) for i in range(len(br))],
        "newton_iterations": np.asarray(br.iterations, int),
        "fold": np.asarray(br.fold, bool) if br.fold else np.zeros(len(br), bool),
        "bifurcation": list(br.bifurcation) if br.bifurcation else [""] * len(br),
    })
    m = (_impacts.branch_measures(br, b) if measures and len(br)
         else {k: np.full(len(br), np.nan) for k in _impacts.COLUMNS})
    for k in _impacts.COLUMNS:
        df[k] = m[k]
    return Response(df, branch=br, stability=br.verdict.name if br.verdict is not None else "",
                    completed=br.completed, stop_reason=br.stop_reason, seconds=br.seconds)


def _mu_max(br, i):
    """The largest Floquet multiplier modulus of point i (NaN without stability)."""
    ex = br.exponents[i] if i < len(br.exponents) else None
    if ex is None:
        return np.nan
    return float(np.max(np.abs(_stability.Verdict.multipliers(ex, br.w[i], br.basis.eta))))


def hbm_response(params, wbar_start=0.8, wbar_end=1.05, nmax=6, eta=2, stability="floquet",
                 verify=True, measures=True, warn=True, **options):
    """HBM branch of the driveline from w_bar_start to w_bar_end, rows in branch order.

    Columns ``wbar, d4_max, d4_mean, d4_min`` (mm), ``regime``, ``stable`` (the verdict
    ``stability``), ``mu_max`` (its largest multiplier modulus), ``newton_iterations``,
    ``fold``, ``bifurcation`` ("pd", "bp", "ns" or ""), and the
    impact and energy measures of every point (:mod:`geardyn.driveline.impacts`:
    ``impacts_drive, impacts_coast`` per period, ``impact_energy`` J per period,
    ``rattle_power`` W, ``impact_speed_max`` m/s, ``energy_input``,
    ``dissipated_damping/clutch/mesh`` J per period, ``energy_residual``; NaN with
    ``measures=False``), as a :class:`~geardyn.driveline.results.Response`: the rows by
    ``to_frame()``, the Branch (harmonics, ``time(i, "d4")``) as ``.branch``;
    ``.completed`` is False, with ``.stop_reason``, if the range was not covered; the call
    then also warns (a UserWarning naming where the branch stopped and why) unless
    ``warn=False``.

    ``stability``: ``"floquet"`` (the default; True means it too) - the multipliers of the
    HBM solution's linearisation, converged in time (:mod:`geardyn.engine.floquet`) - or
    ``"hill"``, the paper's method (Hill's truncated problem, :mod:`geardyn.engine.hill`),
    or False; :mod:`geardyn.engine.stability` says why Floquet's is the default: where the
    gear impacts Hill calls stable solutions whose linearisation is strongly unstable.

    ``verify=True`` (the default) adds ``return_residual``: at every point the shooting check
    :func:`geardyn.engine.shooting.return_residual` (one base period integrated by
    geardyn.engine.rk from the HBM state; a few ms per point), and ``orbit``: False where
    it exceeds :data:`geardyn.engine.shooting.ORBIT_RESIDUAL` (0.03; its calibration is in
    its docstring and docs/model.md, section 19), and ``motion_ok``: an orbit and stable -
    the points that are motions. ``stable`` is a statement about the HBM solution's
    linearisation: a point that is not an orbit of the equations is no motion, stable or
    not. ``verify=False`` skips the check (its columns are then not added).
    ``verify="nearest"`` also runs Newton-shooting from every point
    (:func:`geardyn.engine.shooting.nearest_orbit`; ~0.1-1 s per point): ``orbit_distance``
    (mm), the largest difference in delta_4 max/mean/min between the point and the true
    orbit it converges to (NaN where none is found).
    """
    model = check_params(params)
    wbar_start = check_number("wbar_start", wbar_start, positive=True)
    wbar_end = check_number("wbar_end", wbar_end, positive=True)
    if wbar_start == wbar_end:
        raise ValueError(f"wbar_end: must differ from wbar_start ({wbar_start!r})")
    nmax, eta = check_integer("nmax", nmax), check_integer("eta", eta)
    stability = _stability.choose(stability)
    if isinstance(verify, np.bool_):
        verify = bool(verify)
    if not (isinstance(verify, bool) or (isinstance(verify, str) and verify == "nearest")):
        raise ValueError(f"verify: False, True or 'nearest', got {verify!r}")
    measures = check_flag("measures", measures)
    warn = check_warn(warn)
    check_trace_options(options)
    sys = model.system()
    br = solve_and_continue(sys, wbar_start, wbar_end, nmax=nmax, eta=eta,
                            stability=stability, **options)
    df = branch_table(br, model.b, measures=measures)
    if verify:
        check_orbits(df, nearest=verify == "nearest")
    df.settings = dict(nmax=nmax, eta=eta, wbar_start=wbar_start, wbar_end=wbar_end,
                                verify=verify, stability=stability.name if stability else False,
                                params=model.describe(), **{k: v for k, v in options.items()
                                                            if k != "progress"})
    if warn and not br.completed:
        warn_incomplete("hbm_response", stopped_at("w_bar", br.lam, wbar_start, wbar_end),
                        br.stop_reason)
    return df


def check_orbits(response, nearest=False):
    """Add the shooting check of :func:`hbm_response` (``verify``) to a
    :class:`~geardyn.driveline.results.Response`, in place: columns ``return_residual`` and
    ``orbit`` at every point, with ``nearest`` also ``orbit_distance`` (mm). Returns it."""
    br, df = response.branch, response.table
    df["return_residual"] = [return_residual(br, i) for i in range(len(br))]
    df["orbit"] = df["return_residual"] <= ORBIT_RESIDUAL
    df["motion_ok"] = df["orbit"] & (df["stable"] == True)  # noqa: E712 (None: not computed)
    if nearest:
        df["orbit_distance"] = [1e3 * nearest_orbit(br, i, br.system.observed)[1]
                                for i in range(len(br))]
    return response


def sweep_path(lam, stable, direction):
    """Indices a slow sweep visits along a branch, and where it jumps.

    ``lam`` and ``stable`` are in branch order, the branch traced in the sweep direction.
    Returns ``(indices, jumps)``: jumps[k] is True where indices[k] was reached by a jump.
    """
    lam = np.asarray(lam, float) * direction
    stable = np.asarray(stable, bool)
    n = lam.size
    idx, jumps = [0], [False]
    i = 0
    while i < n - 1:
        if lam[i + 1] >= lam[i] and stable[i + 1]:
            i += 1
            idx.append(i)
            jumps.append(False)
            continue
        # jump: the next stable, forward-running crossing of the current w_bar
        target = lam[i]
        landing = None
        for j in range(i + 1, n - 1):
            if lam[j] <= target < lam[j + 1] or (lam[j] < target <= lam[j + 1]):
                cand = j + 1
                if stable[cand] and lam[cand] >= lam[cand - 1]:
                    landing = cand
                    break
        if landing is None:
            break
        i = landing
        idx.append(i)
        jumps.append(True)
    return np.asarray(idx, int), np.asarray(jumps, bool)


def hbm_sweep(params, wbar_start=0.8, wbar_end=1.05, direction="up", nmax=6, eta=2,
              response=None, warn=True, **options):
    """What a slow frequency sweep follows, from the HBM branch (see module docstring).

    ``direction="up"`` sweeps from min(w_start, w_end) to the max, ``"down"`` the other way;
    ``response`` may pass a :func:`hbm_response` result traced in that direction to reuse
    it. Returns a :class:`~geardyn.driveline.results.Sweep`: the rows of the response,
    monotonic in w_bar, plus ``jump`` and ``branch_index`` (row of the response), and the
    response's facts plus ``direction`` and ``sweep_end``. A sweep read off a branch that
    did not cover the range (``completed`` False, traced here or passed as ``response``)
    warns, as :func:`hbm_response` does, unless ``warn=False``; a sweep that ends because
    the branch loses stability (``sweep_end``) is a result, not a warning.
    """
    if not isinstance(direction, str) or direction not in ("up", "down"):
        raise ValueError(f"direction: must be 'up' or 'down', got {direction!r}")
    check_params(params)
    wbar_start = check_number("wbar_start", wbar_start, positive=True)
    wbar_end = check_number("wbar_end", wbar_end, positive=True)
    if wbar_start == wbar_end:
        raise ValueError(f"wbar_end: must differ from wbar_start ({wbar_start!r})")
    if response is not None and (type(response) is not Response
                                 or not {"wbar", "stable"} <= set(response.columns)):
        raise ValueError("response: must be a result of hbm_response() (traced in the sweep "
                         f"direction), got {type(response).__name__}")
    warn = check_warn(warn)
    lo, hi = sorted((wbar_start, wbar_end))
    start, end = (lo, hi) if direction == "up" else (hi, lo)
    if response is None:
        options.setdefault("stability", "floquet")
        if not _stability.choose(options["stability"]):
            raise ValueError("stability: a sweep needs a stability verdict at every point, "
                             "got False")
        # the sweep warns for its branch itself (below), once
        response = hbm_response(params, start, end, nmax=nmax, eta=eta, warn=False, **options)
    resp, df = response, response.table
    if not len(df):
        raise ValueError(f"wbar_start, wbar_end: the HBM branch of the sweep has no point "
                         f"({resp.stop_reason or 'no reason given'})")
    if df["stable"].isna().any():
        raise ValueError("response: a sweep needs the stability of every point")
    sgn = 1.0 if direction == "up" else -1.0
    idx, jumps = sweep_path(df["wbar"].to_numpy(), df["stable"].to_numpy(bool), sgn)
    out = df.iloc[idx].reset_index(drop=True).copy()
    out["jump"] = jumps
    out["branch_index"] = idx
    last = int(idx[-1])
    if last == len(df) - 1:
        sweep_end = "reached the end of the branch"
    else:
        sweep_end = (
            f"the sweep stops at w_bar={df['wbar'].iloc[last]:.5f}: the branch loses stability "
            "there and no stable part of the traced branch continues the sweep (a period "
            "doubling or a branch not traced)")
    if warn and not resp.completed:
        br = resp.branch
        lam = br.lam if br is not None else df["wbar"].to_numpy(float)
        warn_incomplete("hbm_sweep", stopped_at("w_bar", lam, start, end,
                                                "the HBM branch of the sweep"),
                        resp.stop_reason or "no reason given")
    return Sweep(out, **{k: v for k, v in resp.facts().items() if k in Response.fact_names()},
                 direction=direction, sweep_end=sweep_end)


# -------------------------------------------------------------------------------- NS
def _resolve(params):
    """(system, driveline or None, backlash b or None) from Parameters, a Driveline or a
    System."""
    if isinstance(params, System):
        return params, None, None
    if not isinstance(params, (Parameters, Driveline)):
        raise TypeError("params: expected geardyn.Parameters, a Driveline or a System, got "
                        f"{type(params).__name__}")
    dl = as_model(params)
    return dl.system(), dl, dl.b


def _check_wbar(wbar):
    if isinstance(wbar, np.ndarray) and wbar.ndim == 0:
        wbar = wbar[()]
    if not _is_real(wbar) or not math.isfinite(wbar) or wbar <= 0:
        raise ValueError(f"wbar: normalised frequency must be positive and finite, got {wbar!r}")
    return float(wbar)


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
    lyapunov: lyap.LyapunovEstimate = lyap.NOT_COMPUTED   # over the second half
    motion: str = "not settled"    # periodic / quasi-periodic / chaotic / not settled
    motion_period: int = 0         # excitation periods of a periodic motion

    def __getitem__(self, key):
        return getattr(self, key)

    def keys(self):
        return [f.name for f in dataclasses.fields(self)]


def simulate(params, wbar, periods, x0=None, samples_per_period=128, tol=1e-6,
             method="DP5", h=None, lyapunov=True) -> Simulation:
    """Integrate ``periods`` excitation periods at w_bar = w/omega_ref from x0.

    ``params``: :class:`geardyn.Parameters` (or a Driveline) - or a
    :class:`geardyn.engine.system.System`, then ``wbar`` is w/system.omega_ref and ``theta`` is
    None. ``x0``: None/"linear" (default, see module doc), "static", or a state
    [x, x'] (2n) / positions (n). Samples on t = k T/samples_per_period (dense output).
    ``method``: "DP5" (adaptive, ``tol``) or "RK4" (fixed step ``h``).

    What the simulated motion is: with ``lyapunov`` (default) the largest Lyapunov
    exponent is estimated over the second half of the periods (one tangent vector carried
    by the same steps, :mod:`geardyn.engine.lyapunov`) and ``motion`` says "periodic"
    (``motion_period`` m: the last Poincaré states repeat every m periods to 100 tol, m <=
    4, over at least 3 repetitions), or else "chaotic", "quasi-periodic" or "not settled"
    from the exponent. A run of a few periods is "not settled" unless periodic.
    """
    t_start = time.perf_counter()
    system, dl, _ = _resolve(params)
    wbar = _check_wbar(wbar)
    if not _is_real(periods) or not math.isfinite(periods) or int(periods) != periods \
            or periods < 1:
        raise ValueError(f"periods: must be a positive integer, got {periods!r}")
    periods = int(periods)
    if not _is_real(samples_per_period) or not math.isfinite(samples_per_period) \
            or int(samples_per_period) != samples_per_period or samples_per_period < 1:
        raise ValueError(f"samples_per_period: must be a positive integer, got "
                         f"{samples_per_period!r}")
    spp = int(samples_per_period)
    tol = check_number("tol", tol, positive=True)
    if h is not None:
        h = check_number("h", h, positive=True)
    if not isinstance(method, str):
        raise ValueError(f"method: must be a method name such as 'DP5' or 'RK4', got {method!r}")
    check_x0(x0)
    w = wbar * system.omega_ref
    T = 2 * np.pi / w
    y0 = initial_state(system, w, x0)
    it = rk.Integrator(system, method=method, tol=tol)
    n = system.n
    t = np.arange(periods * spp + 1) * (T / spp)
    Y = np.empty((t.size, 2 * n))
    strobe = np.empty((periods + 1, 2 * n))
    strobe[0] = y0
    y = y0.copy()
    hh = h
    nst = nrej = 0
    n2 = 2 * n
    first_tangent = periods // 2 if lyapunov else periods + 1
    s = rk.state_scale(system, w)
    v = lyap.unit_tangent(s)
    acc = lyap.LyapunovAccumulator(T, min_periods=lyap.BATCHES)
    for k in range(periods):
        sl = slice(k * spp, (k + 1) * spp + 1)
        tk = t[sl] - k * T
        tk[-1] = T
        carry = k >= first_tangent
        r = it.run(w, 0.0, T, y, h=hh, t_eval=tk, tangent=v[:, None] if carry else None,
                   tangent_factor=lyap.TANGENT_FACTOR)
        if not r.success:
            raise RuntimeError(f"simulate: integration failed in period {k + 1} at "
                               f"wbar={wbar}: {r.message}")
        Y[sl] = r.y_eval
        y = r.y[:n2].copy()
        if carry:
            g, v = lyap.renormalise(r.y[n2:], s)
            acc.add(g)
        if it.tableau.adaptive:
            hh = r.h
        strobe[k + 1] = y
        nst += r.n_accepted
        nrej += r.n_rejected
    q = Y[:, :n].T.copy()
    qd = Y[:, n:].T.copy()
    theta = dl.to_physical(q) if dl is not None else None
    d4 = system.outputs[system.observed] @ q if system.observed else None
    est = acc.estimate() if lyapunov else lyap.NOT_COMPUTED
    m = _strobe_period(strobe, s, 100 * float(tol))
    motion, mp = lyap.classify_motion(m > 0, m, est)
    return Simulation(t, q, qd, theta, d4, y0, y.copy(), strobe, wbar, w, float(tol), nst,
                      nrej, time.perf_counter() - t_start, est, motion, mp)


def _strobe_period(strobe, s, tol, max_m=4, repeats=3):
    """Smallest m <= max_m with |P_k - P_{k-m}|_s (RMS) < tol over the last m repeats
    Poincaré states, else 0."""
    for m in range(1, max_m + 1):
        k = np.arange(strobe.shape[0] - 1, strobe.shape[0] - 1 - m * repeats, -1)
        if k[-1] - m < 0:
            return 0
        d = np.sqrt(np.mean(((strobe[k] - strobe[k - m]) / s) ** 2, axis=1))
        if np.all(d < tol):
            return m
    return 0


# ---------------------------------------------------------------- steady state
def _row(wbar, res: SteadyResult, b, seconds, system=None):
    """One row of :func:`simulate_sweep` from a :class:`~geardyn.engine.steady.SteadyResult`
    (the impact and energy columns from its dense samples, NaN without them)."""
    d4min, d4max, d4mean = res.output_stats()
    regime = classify_regime(d4min, b) if (b is not None and np.isfinite(d4min)) else None
    meas = dict(_impacts.NAN_ROW)
    if res.samples is not None and system is not None and b is not None:
        meas = _impacts.ns_measures(system, wbar * system.omega_ref, res.samples,
                                    len(res.stats), b)
    return dict(wbar=wbar, d4_max=d4max * 1e3, d4_mean=d4mean * 1e3, d4_min=d4min * 1e3,
                regime=regime, periods=res.periods, converged=bool(res.converged),
                multiplicity=int(res.multiplicity), seconds=seconds,
                shooting_seconds=res.shooting_seconds, accelerated=bool(res.accelerated),
                max_multiplier=res.max_multiplier, motion=res.motion,
                motion_period=int(res.motion_period), lyapunov=res.lyapunov.value,
                lyapunov_stderr=res.lyapunov.stderr, lyapunov_periods=res.lyapunov.periods,
                recorded=len(res.stats), steps=res.steps, rejected=res.rejected,
                message=res.message, state=res.y.copy(), **meas)


def steady_state(params, wbar, x0=None, **options) -> dict:
    """The detected steady state at one frequency (a row of :func:`simulate_sweep` as a
    dict, with ``state`` the Poincaré state at phase 0 and ``orbit`` the shooting result
    when used)."""
    system, dl, b = _resolve(params)
    if b is None:
        b = _gear_backlash(system)
    wbar = _check_wbar(wbar)
    check_x0(x0)
    opt = check_steady_options(_with_dense(options, b))
    w = wbar * system.omega_ref
    it = rk.Integrator(system, tol=opt.tol, tangent_factor=TANGENT_FACTOR)
    y = initial_state(system, w, x0)
    t0 = time.perf_counter()
    res = settle(it, w, y, None, opt, it.output_rows([system.observed]), _d4_scale(system))
    row = _row(wbar, res, b, time.perf_counter() - t0, system)
    row["orbit"] = res.orbit
    return row


def _with_dense(options, b):
    """The steady-state options with the dense samples the impact measures need
    (:data:`geardyn.driveline.impacts.IMPACT_SAMPLES` per period) unless given, when the
    system has a mesh on d4 (``b`` known)."""
    options = dict(options)
    if b is not None:
        options.setdefault("dense_samples", _impacts.IMPACT_SAMPLES)
    return options


def _d4_scale(system):
    """Characteristic size of the observed output (x_scale along its direction)."""
    return float(np.abs(system.output(system.observed)) @ system.x_scale)


def _gear_backlash(system):
    """b of the element acting on the observed output (for regime classification), else
    None."""
    if not system.observed:
        return None
    c = system.outputs[system.observed]
    for e in range(system.n_el):
        if system.kinds[e] == KIND_GEAR and np.allclose(system.W[e], c):
            return float(system.pars[system.offsets[e] + 1])
    return None


# -------------------------------------------------------------------- sweeps
CI_BATCH = 10          # periods per batch of the batch-means confidence interval


def _batch_interval(values):
    """(mean, half-width of its 95 % interval) of batch means ``values`` (Student's t)."""
    import scipy.stats
    v = np.asarray(values, float)
    if v.size < 2:
        return float(np.mean(v)) if v.size else np.nan, np.inf
    return float(v.mean()), float(scipy.stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1)
                                  / np.sqrt(v.size))


def _with_interval(it, w, res, row, b, system, rel, max_periods, rows_c):
    """Extend an irregular motion (``res`` of :func:`settle` did not find a periodic orbit)
    until the 95 % batch-means interval of its rattle power is within ``rel`` of the mean,
    or ``max_periods`` recorded periods: the impact and energy columns of ``row`` become
    the means over every recorded period, with ``rattle_power_hw`` /
    ``impact_energy_hw`` the half-widths and ``ci_periods`` the periods they cover.
    Returns the state and step at the end (the sweep continues from there)."""
    spp = (res.samples.shape[0] - 1) // max(len(res.stats), 1)
    T = 2 * np.pi / w
    t_eval = np.arange(spp + 1) * (T / spp)
    t_eval[-1] = T
    n0 = (len(res.stats) // CI_BATCH) * CI_BATCH
    s0 = res.samples[res.samples.shape[0] - 1 - n0 * spp:]
    batches = []

    def add(samples):
        batches.append(_impacts.ns_measures(system, w, samples, CI_BATCH, b))

    for j in range(n0 // CI_BATCH):
        add(s0[j * CI_BATCH * spp:(j + 1) * CI_BATCH * spp + 1])
    y, h = res.y, res.h
    while True:
        mean, hw = _batch_interval([m["rattle_power"] for m in batches])
        done = (np.isfinite(hw) and hw <= rel * abs(mean)) or mean == 0.0
        if done or len(batches) * CI_BATCH >= max_periods:
            break
        chunk = []
        for _ in range(CI_BATCH):
            r = it.run(w, 0.0, T, y, h=h, out_rows=rows_c, t_eval=t_eval)
            if not r.success:
                row["message"] = f"{row['message']}; interval stopped: {r.message}"
                break
            y, h = r.y[:y.size].copy(), r.h
            chunk.append(r.y_eval if not chunk else r.y_eval[1:])
        else:
            add(np.concatenate(chunk))
            continue
        break
    for k in _impacts.COLUMNS:
        row[k] = float(np.mean([m[k] for m in batches])) if batches else np.nan
    row["rattle_power_hw"] = hw
    row["impact_energy_hw"] = _batch_interval([m["impact_energy"] for m in batches])[1]
    row["ci_periods"] = len(batches) * CI_BATCH
    row["state"] = np.asarray(y, float).copy()
    return y, h


def simulate_sweep(params, wbar, direction="up", x0=None, progress=True, interval=None,
                   max_interval_periods=1000, **options):
    """NS frequency sweep: one row per frequency (see module docstring).

    ``wbar``: the frequencies (w/omega_ref), visited in increasing order for
    ``direction="up"`` and decreasing for ``"down"``. ``x0``: start state of the first
    frequency (None/"linear", "static", or a state such as the ``final_state`` of
    another sweep). ``options``: fields of :class:`~geardyn.engine.steady.SteadyOptions`
    (``tol``, ``ss_tol``,
    ``max_periods``, ``accelerate``, ...). ``progress``: tqdm bar (False to disable).

    Columns: wbar, d4_max, d4_mean, d4_min (mm), regime, periods (integrated),
    converged, multiplicity (period in excitation periods, 0 if not steady), seconds,
    accelerated (shooting used), max_multiplier (Floquet, NaN when not computed),
    ``motion`` ("periodic", "quasi-periodic", "chaotic" or "not settled"),
    ``motion_period`` (excitation periods of a periodic motion, else 0), ``lyapunov`` (the
    largest Lyapunov exponent, 1/s; NaN with ``lyapunov=False``), ``lyapunov_stderr``
    (1/s; 0 when it comes from the Floquet multipliers), ``lyapunov_periods`` (periods it
    was estimated over; :mod:`geardyn.engine.lyapunov`), steps, rejected, message, state
    (Poincaré state [q, q'] at phase 0 that ends the frequency and starts the next), and
    the impact and energy measures over the recorded periods
    (:mod:`geardyn.driveline.impacts`, from the integration's dense output on
    ``dense_samples`` = :data:`~geardyn.driveline.impacts.IMPACT_SAMPLES` per period, an
    option like the others; 0 switches them off, NaN).
    ``interval`` (e.g. 0.05): a motion that does not settle on a periodic orbit (chaotic
    rattle) is integrated on until the 95 % batch-means confidence interval of its rattle
    power (batches of :data:`CI_BATCH` periods) is within ``interval`` x its mean, or
    ``max_interval_periods`` recorded periods (then the interval says how far it got):
    columns ``rattle_power_hw``, ``impact_energy_hw`` (half-widths; 0 for a periodic
    motion, whose recorded periods repeat exactly) and ``ci_periods``; the impact and
    energy columns are then the means over those periods.
    Returns a :class:`~geardyn.driveline.results.TimeSweep` (also ``final_state``,
    ``direction``, ``options``).
    """
    if not isinstance(direction, str) or direction not in ("up", "down"):
        raise ValueError(f"direction: must be 'up' or 'down', got {direction!r}")
    system, dl, b = _resolve(params)
    if b is None:
        b = _gear_backlash(system)
    items = wbar.ravel().tolist() if isinstance(wbar, np.ndarray) else \
        (list(wbar) if isinstance(wbar, (list, tuple, pd.Series)) else [wbar])
    if not items or not all(_is_real(v) and math.isfinite(v) and v > 0 for v in items):
        raise ValueError(f"wbar: frequencies must be a non-empty list of positive finite "
                         f"numbers, got {wbar!r}")
    wb = np.asarray(items, dtype=float)
    wb = np.sort(wb) if direction == "up" else np.sort(wb)[::-1]
    check_flag("progress", progress)
    check_x0(x0)
    if interval is not None:
        interval = check_number("interval", interval, positive=True)
        max_interval_periods = check_integer("max_interval_periods", max_interval_periods,
                                             2 * CI_BATCH)
        if b is None:
            raise ValueError("interval: needs the gear on output d4 (the rattle power)")
    opt = check_steady_options(_with_dense(options, b))
    if interval is not None and not opt.dense_samples:
        raise ValueError("interval: needs dense_samples > 0 (the impact measures)")
    it = rk.Integrator(system, tol=opt.tol, tangent_factor=TANGENT_FACTOR)
    rows_c = it.output_rows([system.observed])
    d4s = _d4_scale(system)
    y = initial_state(system, wb[0] * system.omega_ref, x0)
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
            res = settle(it, w, y, h, opt, rows_c, d4s)
            row = _row(float(wbar_i), res, b, 0.0, system)
            y, h = res.y, res.h
            if interval is not None:
                row.update(rattle_power_hw=0.0, impact_energy_hw=0.0,
                           ci_periods=len(res.stats))
                if not res.converged and res.samples is not None:
                    y, h = _with_interval(it, w, res, row, b, system, interval,
                                          max_interval_periods, rows_c)
            row["seconds"] = time.perf_counter() - t0
            rows.append(row)
            if bar is not None:
                bar.update(1)
                bar.set_postfix(wbar=f"{wbar_i:.4f}", regime=rows[-1]["regime"])
    finally:
        if bar is not None:
            bar.close()
    return TimeSweep(pd.DataFrame(rows), final_state=[float(v) for v in y],
                     direction=direction, options=dataclasses.asdict(opt))


def locate_sweep_switch(params, wbar_before, wbar_after, state, switched, xtol=1e-4,
                        **options) -> dict:
    """Where an NS sweep switches between two of its frequencies, located by bisection.

    A sweep row is the steady motion reached *from the previous frequency's state*, so
    whatever changes between two rows of a slow sweep (a jump, the impact regime) changes
    somewhere between them; read off the grid it moves with the grid. Here the bracket
    [wbar_before, wbar_after] (the two rows' frequencies, and the Poincaré ``state`` the
    sweep had at wbar_before) is halved: at its middle the motion is settled
    (:func:`steady_state`, the same ``options``) from the state of the un-switched side,
    and ``switched(row)`` (the row as a dict) says whether it has switched; the bracket
    moves accordingly, the state carried along the un-switched side as a slow sweep would.
    Returns ``at`` (the middle of the final bracket, width <= ``xtol``), ``bracket``,
    ``evaluations``.
    """
    xtol = float(xtol)
    if not (xtol > 0 and np.isfinite(xtol)):
        raise ValueError(f"xtol: must be a positive number, got {xtol!r}")
    if not callable(switched):
        raise ValueError(f"switched: must be a function of a row, got {switched!r}")
    a, b = _check_wbar(wbar_before), _check_wbar(wbar_after)
    if a == b:
        raise ValueError("wbar_after: must differ from wbar_before")
    carried = [np.asarray(state, float)]

    def has_switched(mid):
        row = steady_state(params, mid, x0=carried[0], **options)
        if switched(row):
            return True
        carried[0] = np.asarray(row["state"], float)
        return False
    a, b, n, _ = bisect(has_switched, a, b, xtol)
    return dict(at=0.5 * (a + b), bracket=(min(a, b), max(a, b)), evaluations=n)


def locate_sweep_jump(params, wbar_before, wbar_after, state, d4_max_before, d4_max_after,
                      xtol=1e-4, **options) -> dict:
    """Where an NS sweep jumps between two of its frequencies (:func:`locate_sweep_switch`):
    the motion has jumped when its d4_max (mm) lies nearer to ``d4_max_after`` than to
    ``d4_max_before``. Returns ``at``, ``bracket``, ``evaluations``, ``d4_max_before``,
    ``d4_max_after``.
    """
    before, after = float(d4_max_before), float(d4_max_after)
    loc = locate_sweep_switch(
        params, wbar_before, wbar_after, state,
        lambda row: abs(row["d4_max"] - after) < abs(row["d4_max"] - before), xtol, **options)
    return dict(loc, d4_max_before=before, d4_max_after=after)


def _union(intervals):
    """The union of closed intervals (lo, hi), sorted and merged."""
    out = []
    for lo, hi in sorted(intervals):
        if out and lo <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], hi))
        else:
            out.append((lo, hi))
    return out


def ns_impact_intervals(params, wbar, directions=("up", "down"), xtol=1e-3, x0=None,
                        **options) -> dict:
    """The w_bar intervals where the NS motions of slow sweeps impact, their edges located.

    Runs :func:`simulate_sweep` over the frequencies ``wbar`` in each of ``directions``
    (from ``x0``, with the steady-state ``options``). Between two consecutive rows of a
    sweep where the motion starts or stops impacting (regime ``"none"`` against
    ``"single"``/``"double"``) the switch is located by :func:`locate_sweep_switch` to
    ``xtol`` (the same options), so the intervals are the motion's, not the grid's; an
    interval reaching the first or last row ends there (the range swept). A switch there
    and back between two rows is not seen: the grid must be finer than the narrowest impact
    or gap. Returns ``sweeps`` ({direction: table}), ``intervals`` (the union over the
    sweeps, sorted), ``length`` (their total), ``edges`` ({direction: the located switches,
    dicts of :func:`locate_sweep_switch` with ``impacts_after``}) and ``evaluations``
    (steady states settled to locate them).
    """
    dirs = [directions] if isinstance(directions, str) else list(directions)
    if not dirs or any(d not in ("up", "down") for d in dirs) or len(set(dirs)) < len(dirs):
        raise ValueError(f"directions: 'up', 'down' or both, got {directions!r}")
    xtol = check_number("xtol", xtol, positive=True)
    for k in ("direction", "progress", "interval", "max_interval_periods"):
        if k in options:
            raise ValueError(f"{k}: not an option of ns_impact_intervals (its options are "
                             "the steady state's, shared by the sweeps and the bisections)")
    check_steady_options(dict(options))

    def impacts(row, where):
        """Whether a motion impacts; one without a regime (failed, no period recorded)
        is an error, never counted either way."""
        if row["regime"] not in ("none", "single", "double"):
            raise ValueError(f"ns_impact_intervals: the NS motion at w_bar = {row['wbar']} "
                             f"({where}) has no impact regime: {row.get('message', '')}")
        return row["regime"] != "none"

    found, edges, sweeps, n = [], {}, {}, 0
    for d in dirs:
        sw = simulate_sweep(params, wbar, direction=d, x0=x0, progress=False, **options)
        sweeps[d] = sw
        wb = sw["wbar"].to_numpy(float)
        hit = np.array([impacts(row, f"{d}-sweep") for _, row in sw.table.iterrows()], bool)
        start, own = wb[0], []
        for i in range(1, wb.size):
            if hit[i] == hit[i - 1]:
                continue
            loc = locate_sweep_switch(
                params, wb[i - 1], wb[i], sw["state"].iloc[i - 1],
                lambda row, h=bool(hit[i]): impacts(row, "bisection") == h, xtol, **options)
            n += loc["evaluations"]
            own.append(dict(loc, impacts_after=bool(hit[i])))
            if hit[i - 1]:
                found.append((min(start, loc["at"]), max(start, loc["at"])))
            start = loc["at"]
        if hit[-1]:
            found.append((min(start, wb[-1]), max(start, wb[-1])))
        edges[d] = own
    union = _union(found)
    return dict(sweeps=sweeps, intervals=union, length=float(sum(hi - lo for lo, hi in union)),
                edges=edges, evaluations=n)


def harmonic_guess(params, wbar, state, basis, tol=1e-8) -> np.ndarray:
    """Fourier coefficients X (basis.H x n, layout of :mod:`geardyn.engine.hbm`) of the NS motion
    started from the Poincaré ``state`` (phase 0) over one base period eta T: an HBM
    initial guess from an NS steady state (e.g. a row's ``state`` of a sweep).

    The motion is sampled by dense output at the basis' nt phases tau_j = 2 pi j / nt
    (t_j = eta T j / nt) and projected with the basis' least-squares DFT P.
    """
    system, _, _ = _resolve(params)
    wbar = _check_wbar(wbar)
    w = wbar * system.omega_ref
    y0 = initial_state(system, w, state)
    Tb = 2 * np.pi / w * basis.eta
    t = Tb * np.arange(basis.nt) / basis.nt
    r = rk.Integrator(system, tol=tol).run(w, 0.0, Tb, y0, t_eval=t)
    if not r.success:
        raise RuntimeError(f"harmonic_guess: integration failed ({r.message})")
    return basis.P @ r.y_eval[:, :system.n]
