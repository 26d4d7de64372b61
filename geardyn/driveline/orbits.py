"""Periodic orbits of the driveline by shooting continuation.

:func:`orbit_response` follows the periodic orbits of the paper's driveline (the gauged
5-coordinate :class:`~geardyn.engine.system.System` of :class:`~geardyn.Driveline`) over the
normalised excitation frequency w_bar = w / w_n, :func:`orbit_bifurcation` over a model
parameter at a fixed w_bar (one of T_Du, zeta, k_C4, I_f, I_ou as a ratio to its nominal
value, the System rebuilt at every value exactly as :func:`geardyn.driveline.diagrams.
system_of_ratio` does). Both run the generic engine :func:`geardyn.engine.orbits.
continue_orbits` on the stroboscopic map of the equations of motion
(:class:`~geardyn.engine.orbits.ShootingMap`: the force kernels of :mod:`geardyn.engine.forces`
and the Runge-Kutta integrator of :mod:`geardyn.engine.rk`, the monodromy matrix from the
variational equations): pseudo-arclength through folds, Floquet multipliers at every
point, folds / period doublings / Neimark-Sacker points located by the corrector, and
(``switch=True``) the period-doubling cascade followed from every located PD.

Unlike the HBM tables (:func:`geardyn.hbm_response`, :func:`geardyn.bifurcation`), every
row here is an orbit of the equations (the map returns to it to the integration
tolerance), with the stability of the orbit itself; what no HBM branch shows - the
period-2, 4 ... orbits born at the doublings - comes as further branches in the same
table.

Scaling. The state y = [q, q'] at excitation phase 0 is scaled per coordinate by
[x_scale, x_scale * max(w, w_c)], w_c = 2 pi f_4 (the lowest mesh mode, 1.85 kHz) for the
two mesh coordinates rho_u, rho_e and 0 for the others: when an impact falls near the
section instant the mesh velocity at the section changes at the mesh-mode rate, ~34x
faster than at the excitation rate, and with velocities scaled by b w the continuation
tangent would be dominated by that one component (hairpins in y at every such passage).

Defaults (validated; an unknown option raises ValueError naming it): map ``tol=1e-11``
(the integration tolerance that defines P: smooth to ~5e-10 scaled, so the corrector
converges to a scaled residual below 5e-9), ``tangent_tol=1e-8`` (the variational
equations; multipliers accurate to ~2e-7 against 1e-11), ``fd_step=1e-5`` (dP/dw_bar),
``locate_tol=1e-8`` (the bracket bound of a located point in w_bar or the ratio),
``ds=0.01`` (the first step: the impacting branches are dense with folds and doublings
0.0002 apart in w_bar),
``lam_scale=0.01`` (w_bar) or 0.01 max(|ratio|) (parameter), ``max_points=600`` per
branch, ``max_branches=16``, ``max_period=16``, ``cascade_spacing=1e-6``; the other
fields of :class:`geardyn.engine.orbits.OrbitOptions` pass through.

Start: by default the static equilibrium plus the linear response at the start value
(:func:`geardyn.engine.starts.linear_start`), refined by :func:`geardyn.engine.shooting.
periodic_orbit`; ``y0=`` gives another start state (e.g. a converged orbit), ``start=``
the value of w_bar (or the ratio) it belongs to (default: the range's first value); a
start strictly inside the range is followed both ways. ``period`` (default 1): the
period multiple of the start orbit; ``start_tol`` / ``start_max_iter``: the integration
tolerance and Newton iterations of that refinement (default 1e-10, 30). A start that does
not converge is reported (an empty result with its ``stop_reasons``), never used.
A frequency response also starts from the impacting HBM solutions
(``impacting_starts=True``, the default when no ``y0`` is given): the trace from the
range's end stays on the quiet family, while the impacting period-1 family near w_bar 0.9
(double-sided, multiplier ~ -1.7) is reached from neither end. One start per run of
impacting HBM solutions (N_max = 6, eta = 2, Floquet's verdict), at the solution nearest
the run's middle, refined by Newton-shooting and traced both ways for
``impacting_points`` points (default ``max_points``); each start, and where its trace
stopped, is in the result's ``impacting_starts``.

Numbers of this model (Case IV, zeta = 0.013; ``benchmarks/bench_orbits.py``; the
engine's module docstring has the conditioning, single shooting chosen). The double-sided
period-1 orbit at w_bar = 0.9 has delta_4 = 0.0553 / 0.0345 / -0.0551 mm and the
multiplier -1.6826; following it, the multiplier returns through -1 at the period
doublings w_bar = 0.8980770 (below) and 0.9013577 (above). The period-2 branch born at
0.9013577 is stable just below it (|mu| = 0.977) and doubles again at 0.9010160. The
impacting branches are dense with folds and doublings (tens within 0.001 of w_bar where
low-velocity contacts graze), so a trace over 0.80 -> 1.00 takes thousands of points.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import pandas as pd

from geardyn._checks import check_number
from geardyn.engine import shooting
from geardyn.driveline.diagrams import (_check_parameter, nominal_value, parameters_at,
                                        system_of_ratio)
from geardyn.engine import orbits
from geardyn.driveline.measures import classify_regime
from geardyn.driveline.model import as_model
from geardyn.driveline.parameters import Parameters
from geardyn.driveline.response import check_warn, format_value, warn_incomplete
from geardyn.driveline.results import Orbits
from geardyn.engine.starts import linear_start

MAP_OPTIONS = dict(tol=1e-11, tangent_tol=1e-8, fd_step=1e-5, method="DP5")
DRIVELINE_DEFAULTS = dict(ds=0.01, locate_tol=1e-8, max_points=600, max_branches=16,
                          max_period=16, cascade_spacing=1e-6)
START_OPTIONS = ("y0", "start", "period", "start_tol", "start_max_iter", "impacting_starts",
                 "impacting_points")
COLUMNS = ("d4_max", "d4_mean", "d4_min", "regime", "stable", "max_multiplier",
           "multipliers", "period", "bifurcation", "branch", "parent", "located",
           "newton_iterations", "residual", "cond_newton", "cond_bordered", "state")


# ------------------------------------------------------------------------ options
def _split_options(options, lam_scale_default):
    """(map options, engine options, start options) with defaults; unknown -> ValueError."""
    known = set(MAP_OPTIONS) | set(orbits.OPTION_NAMES) | set(START_OPTIONS)
    bad = sorted(set(options) - known)
    if bad:
        raise ValueError(f"{bad[0]}: unknown option (known: {sorted(known)})")
    mo = {k: options.get(k, v) for k, v in MAP_OPTIONS.items()}
    eng = dict(DRIVELINE_DEFAULTS)
    eng["lam_scale"] = lam_scale_default
    eng.update({k: v for k, v in options.items() if k in orbits.OPTION_NAMES})
    st = {k: options[k] for k in START_OPTIONS if k in options}
    orbits.orbit_options(**eng)          # validate now (ValueError naming the option)
    for name in ("tol", "tangent_tol", "fd_step"):
        v = mo[name]
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
                and v > 0):
            raise ValueError(f"{name}: must be a positive number, got {v!r}")
    for name, default in (("start_tol", 1e-10),):
        v = st.get(name, default)
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
                and v > 0):
            raise ValueError(f"{name}: must be a positive number, got {v!r}")
    for name, default in (("period", 1), ("start_max_iter", 30)):
        v = st.get(name, default)
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            raise ValueError(f"{name}: must be a positive integer, got {v!r}")
    if mo["method"] not in ("DP5", "RK45"):
        raise ValueError(f"method: shooting needs an adaptive method ('DP5'), got "
                         f"{mo['method']!r}")
    return mo, eng, st


def _start_state(system, w, st, n2):
    """The start orbit's state: (y, None) or (None, reason)."""
    y0 = st.get("y0")
    if y0 is None:
        y0 = linear_start(system, w)
    else:
        y0 = np.asarray(y0, dtype=float).ravel()
        if y0.shape != (n2,) or not np.all(np.isfinite(y0)):
            raise ValueError(f"y0: must be {n2} finite numbers [q, q'] at excitation phase "
                             f"0, got shape {np.shape(st.get('y0'))}")
    period = st.get("period", 1)
    max_iter = st.get("start_max_iter", 30)
    po = shooting.periodic_orbit(system, w, y0, n_periods=period,
                                  tol=st.get("start_tol", 1e-10), max_iter=int(max_iter),
                                  max_relax=min(2, int(max_iter) - 1))
    if not po.converged:
        return None, (f"no period-{period} orbit found from the start state: {po.message} "
                      f"(scaled residual {po.residual:.2e})")
    return po.y0, ""


# ------------------------------------------------------------------------- tables
def _observed(extra):
    """The (min, max, mean) the shooting map recorded: it records one output, the model's
    observed contact (delta_4 in the paper's model)."""
    return next(iter(extra.values()), None) if extra else None


def _table(fam, b, lam_col, value_of=None):
    rows = []
    for br in fam.branches:
        for q in br.points:
            d4 = _observed(q.extra) or (np.nan, np.nan, np.nan)
            row = {lam_col: float(q.lam)}
            if value_of is not None:
                row["value"] = value_of(q.lam)
            row.update(
                d4_max=d4[1] * 1e3, d4_mean=d4[2] * 1e3, d4_min=d4[0] * 1e3,
                regime=classify_regime(d4[0], b) if np.isfinite(d4[0]) else None,
                stable=bool(q.stable), max_multiplier=q.max_multiplier,
                multipliers=[complex(m) for m in q.multipliers], period=int(br.period),
                bifurcation=q.flag, branch=int(br.id),
                parent=-1 if br.parent is None else int(br.parent), located=bool(q.located),
                newton_iterations=int(q.iterations), residual=float(q.residual),
                cond_newton=float(q.cond_newton), cond_bordered=float(q.cond_bordered),
                state=[float(v) for v in q.y])
            rows.append(row)
    cols = [lam_col] + (["value"] if value_of is not None else []) + list(COLUMNS)
    return pd.DataFrame(rows, columns=cols)


def _event_record(ev, lam_col, value_of=None):
    d = {lam_col: float(ev["lam"])}
    if value_of is not None:
        d["value"] = value_of(ev["lam"])
    d.update(type=ev["type"], period=int(ev["period"]), branch=int(ev["branch"]),
             located=bool(ev.get("located", False)),
             lam_error_bound=float(ev.get("lam_error_bound", np.nan)),
             note=ev.get("note", ""))
    if "multiplier" in ev:
        d["multiplier"] = complex(ev["multiplier"])
    if "multipliers" in ev:
        d["multipliers"] = [complex(m) for m in ev["multipliers"]]
    if _observed(ev.get("extra")) is not None:
        mn, mx, mean = _observed(ev["extra"])
        d.update(d4_max=mx * 1e3, d4_mean=mean * 1e3, d4_min=mn * 1e3)
    for k in ("smooth", "jump", "defect", "switched", "child", "switch_note", "joined",
              "angle", "modulus"):
        if k in ev:
            d[k] = ev[k]
    return d


def _finish(df, fam, lam_col, value_of, t0, extra):
    bif = [_event_record(ev, lam_col, value_of) for ev in fam.events
           if ev["type"] in orbits.EVENT_KINDS and ev.get("located")]
    other = [_event_record(ev, lam_col, value_of) for ev in fam.events
             if not (ev["type"] in orbits.EVENT_KINDS and ev.get("located"))]
    cascades = [dict(periods=c["periods"], **{lam_col: [float(v) for v in c["lam"]]},
                     feigenbaum_ratios=[float(r) for r in c["ratios"]],
                     spacings=[float(s) for s in c["spacings"]]) for c in fam.cascades]
    cond = df["cond_newton"].to_numpy(float) if len(df) else np.zeros(0)
    condb = df["cond_bordered"].to_numpy(float) if len(df) else np.zeros(0)
    return Orbits(
        df, bifurcations=bif, unlocated_or_other=other, cascades=cascades,
        branches=[br.summary() for br in fam.branches],
        stop_reasons=[f"branch {br.id} (period {br.period}): {br.stop_reason}"
                      for br in fam.branches],
        completed=bool(fam.completed), seconds=time.perf_counter() - t0,
        evaluations=dict(fam.evaluations), family=fam,
        conditioning=dict(
            newton_median=float(np.median(cond)) if cond.size else np.nan,
            newton_max=float(np.max(cond)) if cond.size else np.nan,
            bordered_median=float(np.median(condb)) if condb.size else np.nan,
            bordered_max=float(np.max(condb)) if condb.size else np.nan),
        **extra)


def _failed(lam_col, value, reason, t0, extra):
    cols = [lam_col] + (["value"] if value else []) + list(COLUMNS)
    return Orbits(pd.DataFrame(columns=cols), stop_reasons=[reason], completed=False,
                  seconds=time.perf_counter() - t0, **extra)


MAX_LISTED = 4     # incomplete branches a warning lists by name (the rest: stop_reasons)


def _warned(df, entry, lam_col, requested, warn):
    """``df``, after the warning of :func:`~geardyn.driveline.response.warn_incomplete`
    when its family is incomplete (``warn``): every branch that stopped inside the
    requested range (``lam_col`` from ... to ..., its stop reason), or why none was traced."""
    if not warn or df.completed:
        return df
    start, end = requested
    name = "w_bar" if lam_col == "wbar" else lam_col
    req = f"the requested {name} {format_value(start)} -> {format_value(end)}"
    fam = df.family
    if fam is None or not fam.branches:
        warn_incomplete(entry, f"no orbit was traced over {req}",
                        "; ".join(df.stop_reasons), stacklevel=3)
        return df
    stopped = [br for br in fam.branches if not br.completed]
    why = []
    for br in stopped[:MAX_LISTED]:
        lam = br.lam
        span = (f"{name} {format_value(lam.min())} -> {format_value(lam.max())}" if lam.size
                else "no point")
        why.append(f"branch {br.id} (period {br.period}, {span}): {br.stop_reason}")
    if len(stopped) > MAX_LISTED:
        why.append(f"and {len(stopped) - MAX_LISTED} more (stop_reasons)")
    warn_incomplete(entry, f"{len(stopped)} of {len(fam.branches)} branches stopped inside "
                    f"{req}", "; ".join(why), stacklevel=3)
    return df


# ------------------------------------------------------------------ entry points
def orbit_response(params: Parameters, wbar_start: float, wbar_end: float, warn: bool = True,
                   **options) -> Orbits:
    """Periodic orbits of the driveline from w_bar = ``wbar_start`` to ``wbar_end`` by
    shooting continuation (module docstring), the period-doubling cascade included.

    Returns a :class:`~geardyn.driveline.results.Orbits`, rows shaped like
    :func:`geardyn.hbm_response`'s (rows in branch order,
    the start branch first, then each switched branch): ``wbar, d4_max, d4_mean, d4_min``
    (mm; extrema over the orbit located on the integrator's dense interpolant, the mean
    its exact integral), ``regime``, ``stable`` (all Floquet multipliers inside the unit
    circle), ``max_multiplier`` (largest modulus), ``multipliers`` (list, decreasing
    modulus), ``period`` (in excitation periods), ``bifurcation`` ("fold", "pd", "ns" at a
    located point, else ""), ``branch`` (id), ``parent`` (the branch it was switched from,
    -1), ``located``, ``newton_iterations``, ``residual`` (scaled return residual),
    ``cond_newton`` / ``cond_bordered`` (condition numbers of the scaled Phi - I and of the
    bordered arclength matrix), ``state`` ([q, q'] at excitation phase 0).

    Its facts: ``bifurcations`` (located points: wbar, type, multiplier, branch, period,
    lam_error_bound, d4 stats, switched/child), ``cascades`` (PD w_bar per period, measured
    Feigenbaum ratios), ``branches`` (period, parent, points, stop reason), ``stop_reasons``,
    ``completed``, ``seconds``, ``conditioning``, ``evaluations``, ``family`` (the engine's
    :class:`~geardyn.engine.orbits.OrbitFamily`), ``settings``, ``impacting_starts`` (each
    start taken from an impacting HBM solution: w_bar, its delta_4, whether traced, the
    branch and the stop reasons, or why not; module docstring).

    ``completed`` is False when some branch stopped before leaving the range (at
    ``max_points``, below ``ds_min``, ...) or no orbit was traced; the call then also warns
    (a UserWarning naming each such branch, where it got to and why), unless
    ``warn=False``.
    """
    t0 = time.perf_counter()
    dl = as_model(params)
    warn = check_warn(warn)
    if "impacting_starts" in options and not isinstance(options["impacting_starts"],
                                                        (bool, np.bool_)):
        raise ValueError(f"impacting_starts: must be True or False, got "
                         f"{options['impacting_starts']!r}")
    if "impacting_points" in options:
        v = options["impacting_points"]
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 0:
            raise ValueError(f"impacting_points: must be an integer >= 0, got {v!r}")
    lo_hi = (check_number("wbar_start", wbar_start, positive=True),
             check_number("wbar_end", wbar_end, positive=True))
    if lo_hi[0] == lo_hi[1]:
        raise ValueError("wbar_end: must differ from wbar_start")
    mo, eng, st = _split_options(options, 0.01)
    lo, hi = sorted(lo_hi)
    start = check_number("start", st.get("start", lo_hi[0]), positive=True)
    if not lo <= start <= hi:
        raise ValueError(f"start: {start} lies outside the range [{lo}, {hi}]")
    period = st.get("period", 1)
    system = dl.system()
    settings = dict(wbar_start=float(wbar_start), wbar_end=float(wbar_end), start=start,
                    impacting_starts=bool(st.get("impacting_starts", True)) and "y0" not in st,
                    map=mo, options={k: v for k, v in eng.items() if k != "progress"},
                    params=dl.describe())
    extra = dict(settings=settings, b=float(dl.b))
    y_start, why = _start_state(system, start * system.omega_ref, st, 2 * system.n)
    if y_start is None:
        return _warned(_failed("wbar", False, why, t0, extra), "orbit_response", "wbar",
                       lo_hi, warn)
    M = orbits.ShootingMap(system, tol=mo["tol"], tangent_tol=mo["tangent_tol"],
                           fd_step=mo["fd_step"], method=mo["method"],
                           outputs=(system.observed,), rate_frequencies=dl.rate_frequencies(),
                           lam_name="wbar")
    end = lo_hi[1] if start != lo_hi[1] else lo_hi[0]
    fam = orbits.continue_orbits(M, y_start, start, end, period=period, lam_range=(lo, hi),
                                 **eng)
    starts = []
    if st.get("impacting_starts", True) and "y0" not in st:
        fam, starts = _impacting_families(dl, system, M, fam, lo, hi, eng,
                                          st.get("impacting_points", eng["max_points"]))
    extra["impacting_starts"] = starts
    df = _table(fam, dl.b, "wbar")
    return _warned(_finish(df, fam, "wbar", None, t0, extra), "orbit_response", "wbar", lo_hi,
                   warn)


def _impacting_families(params, system, M, fam, lo, hi, eng, points):
    """The impacting period-1 families of the response that the trace from the range's end
    did not reach: one start per run of impacting HBM solutions (N_max = 6, eta = 2, over
    [lo, hi]), at the solution nearest the run's middle, refined by Newton-shooting; each
    traced both ways for ``points`` points (the folds and doublings of an impacting branch
    lie 1e-4 apart: it goes as far as that budget lets it, its stop reason says where it
    stopped). A start whose orbit the traced branches already hold is skipped. Returns the
    merged family and a record of every start."""
    from .response import hbm_response
    points = int(points)
    if points < 2:
        return fam, []
    # the HBM branch over the paper's range at least: a narrow range traced on its own
    # would stay on the branch it starts on and miss the impacting part across the folds
    # (only a source of starts: how far it got shows in the starts found, no warning)
    hb = hbm_response(params, min(lo, 0.8), max(hi, 1.05), nmax=6, eta=2,
                      stability="floquet", verify=False, measures=False, warn=False)
    br = hb.branch
    lam = np.asarray(br.lam)
    imp = ((hb["regime"] != "none").to_numpy()) & (lam >= lo) & (lam <= hi)
    out, branches, events, cascades = [], list(fam.branches), list(fam.events), \
        list(fam.cascades)
    i = 0
    while i < imp.size:
        if not imp[i]:
            i += 1
            continue
        j = i
        while j + 1 < imp.size and imp[j + 1]:
            j += 1
        run, i = (i, j), j + 1
        k, wbar, po, why = _impacting_orbit(system, br, hb, run, params.b)
        rec = dict(wbar=wbar, d4_max=float(hb["d4_max"].iloc[k]),
                   d4_min=float(hb["d4_min"].iloc[k]), regime=str(hb["regime"].iloc[k]),
                   run=[float(br.lam[run[0]]), float(br.lam[run[1]])])
        if po is None:
            out.append(dict(rec, traced=False, reason=why))
            continue
        if _held(branches, po.y0, wbar, M):
            out.append(dict(rec, traced=False, reason="its orbit lies on a traced branch"))
            continue
        end = hi if wbar < hi else lo
        sub = orbits.continue_orbits(M, po.y0, wbar, end, period=1, lam_range=(lo, hi),
                                     both_ways=True, **dict(eng, max_points=points))
        off = len(branches)
        for b in sub.branches:
            branches.append(dataclasses.replace(b, id=b.id + off, parent=None if b.parent is None
                                                else b.parent + off))
        for ev in sub.events:
            events.append(dict(ev, branch=ev["branch"] + off,
                               **({"child": ev["child"] + off} if isinstance(ev.get("child"), int)
                                  else {})))
        cascades += sub.cascades
        out.append(dict(rec, traced=True, branch=off, points=len(sub.branches[0]),
                        reason=sub.stop_reason))
    merged = orbits.OrbitFamily(branches, events, cascades, fam.lam_range,
                                all(b.completed for b in branches), fam.seconds,
                                fam.evaluations, fam.lam_name,
                                "; ".join(f"branch {b.id} (period {b.period}): {b.stop_reason}"
                                          for b in branches))
    return merged, out


def _impacting_orbit(system, br, hb, run, b, tries=9):
    """An impacting true orbit near a run (first, last index) of impacting HBM solutions:
    Newton-shooting from the run's middle solution, then from solutions spread along the
    run, until one converges to an orbit that impacts (a period of it integrated: delta_4
    leaves the drive flank). Returns (index, wbar, orbit or None, why not)."""
    from geardyn.engine import rk
    i, j = run
    order = sorted(range(i, j + 1), key=lambda k: abs(k - (i + j) // 2))
    step = max(1, (j - i + 1) // tries)
    cand = [k for k in order if (k - i) % step == 0][:tries] or [order[0]]
    it = rk.Integrator(system, tol=1e-8)
    rows = it.output_rows([system.observed])
    why = []
    for k in cand:
        wbar = float(br.lam[k])
        w = wbar * system.omega_ref
        po = shooting.periodic_orbit(system, w, br.state(k), tol=1e-10, max_iter=30,
                                     max_relax=2)
        if not po.converged:
            why.append(f"w_bar {wbar:.5f}: {po.message}")
            continue
        r = it.run(w, 0.0, 2 * np.pi / w, po.y0, out_rows=rows)
        if r.success and classify_regime(r.out_min[0], b) != "none":
            return k, wbar, po, ""
        why.append(f"w_bar {wbar:.5f}: converged to a quiet orbit")
    return cand[0], float(br.lam[cand[0]]), None, "no impacting orbit from the HBM states (" \
        + "; ".join(why) + ")"


def _held(branches, y, wbar, M, tol=1e-6):
    """A traced period-1 branch holds the orbit y at wbar (a point within 1e-4 of wbar
    whose scaled state is within ``tol`` x 100)."""
    s = np.asarray(M.scale(wbar), float)
    for b in branches:
        if b.period != 1:
            continue
        for q in b.points:
            if abs(q.lam - wbar) < 1e-4 and np.sqrt(np.mean(((q.y - y) / s) ** 2)) < 100 * tol:
                return True
    return False


def orbit_bifurcation(params: Parameters, parameter: str, ratio_start: float,
                      ratio_end: float, wbar: float = 0.9, warn: bool = True,
                      **options) -> Orbits:
    """Periodic orbits at fixed ``wbar`` while ``parameter`` / nominal runs from
    ``ratio_start`` to ``ratio_end`` (module docstring); ``parameter`` any named parameter
    of the model (the paper's figures: T_Du, zeta, k_C4, I_f, I_ou), the System rebuilt at
    every ratio (modal damping follows, a changed
    T_Du re-closes the load balance), w = wbar * w_n of the changed parameters.

    Columns as :func:`orbit_response` with ``ratio`` and ``value`` (the parameter) in place
    of ``wbar``; the facts likewise (located points by ``ratio`` and ``value``) plus
    ``parameter, nominal, fixed_wbar``. An incomplete family warns as in :func:`orbit_response`
    unless ``warn=False``.
    """
    t0 = time.perf_counter()
    model = as_model(params)
    warn = check_warn(warn)
    _check_parameter(model, parameter)
    r0 = check_number("ratio_start", ratio_start, positive=True)
    r1 = check_number("ratio_end", ratio_end, positive=True)
    if r0 == r1:
        raise ValueError("ratio_end: must differ from ratio_start")
    wbar = check_number("wbar", wbar, positive=True)
    lo, hi = sorted((r0, r1))
    for name, r in (("ratio_start", r0), ("ratio_end", r1)):
        try:
            parameters_at(params, parameter, r)
        except ValueError as exc:
            raise ValueError(f"{name}: {parameter} at ratio {r} is invalid: {exc}") from None
    mo, eng, st = _split_options(options, 0.01 * max(abs(lo), abs(hi)))
    start = check_number("start", st.get("start", r0), positive=True)
    if not lo <= start <= hi:
        raise ValueError(f"start: {start} lies outside the range [{lo}, {hi}]")
    nominal = nominal_value(params, parameter)
    system_of = system_of_ratio(params, parameter)
    sys0 = system_of(start)
    settings = dict(parameter=parameter, ratio_start=r0, ratio_end=r1, wbar=wbar,
                    start=start, map=mo,
                    options={k: v for k, v in eng.items() if k != "progress"},
                    params=model.describe())
    extra = dict(settings=settings, b=float(model.b), parameter=parameter,
                 nominal=nominal, fixed_wbar=wbar)
    y_start, why = _start_state(sys0, wbar * sys0.omega_ref, st, 2 * sys0.n)
    if y_start is None:
        return _warned(_failed("ratio", True, why, t0, extra), "orbit_bifurcation", "ratio",
                       (r0, r1), warn)
    M = orbits.ShootingMap(system_of=system_of, wbar=wbar, tol=mo["tol"],
                           tangent_tol=mo["tangent_tol"], fd_step=mo["fd_step"],
                           method=mo["method"], outputs=(sys0.observed,), lam_name="ratio",
                           rate_frequencies=parameters_at(params, parameter,
                                                          start).rate_frequencies())
    end = r1 if start != r1 else r0
    fam = orbits.continue_orbits(M, y_start, start, end, period=st.get("period", 1),
                                 lam_range=(lo, hi), **eng)

    def value_of(r):
        return float(r) * nominal
    df = _table(fam, model.b, "ratio", value_of)
    return _warned(_finish(df, fam, "ratio", value_of, t0, extra), "orbit_bifurcation",
                   "ratio", (r0, r1), warn)
