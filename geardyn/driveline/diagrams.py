"""Bifurcation diagrams of the driveline at a fixed frequency (Section 5, Figs. 11-15).

At w_bar = 0.9 the HBM equations R(X; p) = 0 are continued in one model parameter p,
given as the ratio to its nominal value (the paper's T_Du/T_Dun, zeta/zeta_n, k_C4/k_C4n,
I_f/I_fn, I_ou/I_oun; any named parameter of a model, :mod:`geardyn.driveline.model`), by
the generic :func:`geardyn.engine.curves.parameter_diagram`. The System at each ratio is
rebuilt by the model's :meth:`~geardyn.driveline.model.Driveline.at`: the modal damping
C = M Phi diag(2 zeta w_r) Phi^T M follows the changed linearised system (docs/model.md,
section 9), and a changed T_Du re-closes the load balance through T_DVE2 (docs/model.md,
section 10). Stability is the chosen verdict (``stability``, Floquet's by default).

Starts (:func:`start_solutions`): every coexisting solution at the nominal parameters,
i.e. every crossing of w_bar by the frequency branch traced over ``freq_range`` (default
0.8 -> 1.05), refined by Newton at exactly w_bar; then (``end_starts``) the solutions
found the same way at the two ends of the ratio range, so that a curve part beyond a
corner where the tracer gave up, or a curve not reaching the nominal ratio, is traced
from the other side.

Counting (used by :func:`thresholds`): each piece (``branch``) is a polyline in the
ratio, rows in order; the number of solutions n(r) is the number of its segments
crossing r (plus vertices exactly at r), summed over the pieces. A solution impacts when
its (linearly interpolated) d4_min lies below b/2 - REGIME_TOL
(:mod:`geardyn.driveline.measures`). The thresholds are measured values only: the
paper's, and which side of the range each of its claims speaks about, belong to the
claims (:mod:`geardyn.pipeline.claims`), so every read-out here takes ``side``
explicitly.

The time-domain cross-checks (:func:`cross_check`, :func:`ns_impact_scan`) start the NS
(:func:`geardyn.driveline.response.steady_state`) on the diagram's solutions.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pandas as pd

from ..engine import hbm
from ..engine import stability as _stability
from ..engine.continuation import solve_and_continue
from ..engine.locate import bisect, root
from ..engine.curves import (bases, check_range, count_solutions, is_stable, output_stats,
                             parameter_diagram, polylines, same, solve_layout)
from ..engine.newton import solve_fixed
from . import impacts as _impacts
from .measures import REGIME_TOL, classify_regime
from .model import Driveline, as_model
from .parameters import Parameters
from .results import CrossCheck, Diagram, ImpactScan
from .._checks import check_flag, check_integer, check_number
from .response import (check_params, check_trace_options, check_warn, format_value,
                       steady_state, warn_incomplete)

# the paper's parameters of Figs. 12-15 and the maps (any named parameter of a model works)
PARAMETERS = ("T_Du", "zeta", "k_C4", "I_f", "I_ou")
SIDES = ("above", "below")

COLUMNS = ("ratio", "d4_max", "d4_mean", "d4_min", "stable", "regime", "branch", "curve",
           "fold", "value", "leg", "newton_iterations", "bifurcation") + _impacts.COLUMNS


# ----------------------------------------------------------------------------- inputs
def _check_parameter(params, parameter, name="parameter"):
    """``parameter`` must be a named scalar parameter of the model of ``params`` with a
    finite, non-zero nominal value (the denominator of the ratios)."""
    try:
        v = as_model(params).value(parameter)
    except ValueError as exc:
        raise ValueError(f"{name}: {str(exc).split(': ', 1)[1]}") from None
    if v == 0 or not math.isfinite(v):
        raise ValueError(f"{name}: {parameter!r} has the nominal value {v!r}: a ratio of it "
                         "cannot vary it (choose a parameter with a finite non-zero value)")


def _check_freq_range(freq_range):
    try:
        a, b = freq_range
    except (TypeError, ValueError):
        raise ValueError(f"freq_range: must be a pair (wbar_start, wbar_end), got "
                         f"{freq_range!r}") from None
    a = check_number("freq_range", a, positive=True)
    b = check_number("freq_range", b, positive=True)
    if a == b:
        raise ValueError(f"freq_range: the two ends must differ, got {freq_range!r}")
    return (a, b)


def _check_side(side):
    if not isinstance(side, str) or side not in SIDES:
        raise ValueError(f"side: must be 'above' or 'below' (the side of the ratio range the "
                         f"threshold is read on), got {side!r}")


def nominal_value(params, parameter: str) -> float:
    """The nominal value of ``parameter`` in the model of ``params`` (the ratio's
    denominator)."""
    return as_model(params).value(parameter)


def parameters_at(params, parameter: str, ratio: float) -> Driveline:
    """The model of ``params`` with ``parameter`` set to ``ratio`` times its nominal value."""
    model = as_model(params)
    return model.at(parameter, float(ratio) * model.value(parameter))


def system_of_ratio(params, parameter: str):
    """ratio -> reduced driveline System with the changed parameter (modal damping rebuilt)."""
    _check_parameter(params, parameter)

    def system_of(ratio):
        return parameters_at(params, parameter, ratio).system()
    return system_of


# -------------------------------------------------------------------- the driveline
def start_solutions(params: Parameters, wbar=0.9, nmax=6, eta=2, freq_range=(0.8, 1.05),
                    nt=None, stability="floquet", **options):
    """Every coexisting HBM solution at ``wbar`` for ``params`` (module docstring).

    Returns ``(starts, freq_branch)``: ``starts`` a list of dicts with ``X`` (harmonics in
    the (nmax, eta) layout), ``d4`` (max, mean, min in mm), ``stable``, ``crossing`` (the
    frequency-branch segment), sorted by d4 peak-to-peak; crossings whose Newton failed
    come last with ``X = None`` and ``failed`` (the reason).
    """
    sys = as_model(params).system()
    fb = solve_and_continue(sys, freq_range[0], freq_range[1], nmax=nmax, eta=eta, nt=nt,
                            stability=stability, **options)
    lam = np.asarray(fb.lam)
    w = wbar * sys.omega_ref
    ok, failed = [], []
    for i in range(len(lam) - 1):
        a, b = lam[i] - wbar, lam[i + 1] - wbar
        if not (a * b < 0 or a == 0):
            continue
        t = 0.0 if a == 0 else a / (a - b)
        res = solve_fixed(sys, fb.basis, (1 - t) * fb.X[i] + t * fb.X[i + 1], wbar)
        X = res.y.reshape(fb.basis.H, sys.n)
        if not res.converged:
            failed.append(dict(X=None, crossing=i, failed=res.reason))
            continue
        if any(same(sys, s["Xb"], X) for s in ok):
            continue     # two crossings that refine to one solution (next to a fold)
        st, _ = is_stable(sys, fb.basis, X, w, stability)
        ok.append(dict(Xb=X, X=hbm.to_full(X, fb.requested) if fb.reduced else X.copy(),
                       d4=output_stats(sys, fb.basis, X, sys.observed, 1e3), stable=bool(st),
                       crossing=i))
    ok.sort(key=lambda s: s["d4"][0] - s["d4"][2])
    return ok + failed, fb


def bifurcation(params: Parameters, parameter: str, ratio_start: float, ratio_end: float,
                wbar: float = 0.9, nmax: int = 6, eta: int = 2, freq_range=(0.8, 1.05),
                max_legs: int = 8, max_points: int = 3000, end_starts: bool = True,
                nt: int | None = None, stability="floquet", warn: bool = True,
                **options) -> Diagram:
    """Bifurcation diagram of delta_4 at fixed ``wbar`` against ``parameter``/nominal.

    ``params``: the paper's Parameters or any Driveline (:mod:`geardyn.driveline.model`);
    ``parameter`` any of its named scalar parameters (the paper's figures use T_Du, zeta,
    k_C4, I_f, I_ou; a described driveline's are ``"<entry>.<field>"``); its nominal
    value is the one in ``params`` (the paper's: 7.2 N m, 0.013, 1838 N m/rad, 0.138 and
    5.23e-4 kg m^2). [ratio_start, ratio_end] must contain 1. ``freq_range``: the
    frequency branch on which the nominal solutions are found. ``end_starts``: also take
    the solutions at ratio_start and ratio_end (found the same way) as starts, after the
    nominal ones; a start lying on a curve traced already costs one Newton solve, one that
    does not (a part a failed trace missed, or a curve not reaching the nominal ratio) is
    traced. ``max_legs``/``max_points``: legs and points per curve and direction; ``nt``:
    AFT samples per excitation period of every HBM solve (default: the basis' rule);
    ``stability``: the verdict of every point (:mod:`geardyn.engine.stability`:
    ``"floquet"``, the default, or ``"hill"``, the paper's method); ``options`` go to the
    tracer (``ds, ds_max, ds_min, lam_scale, tol, max_angle, ...``).

    Returns a :class:`~geardyn.driveline.results.Diagram`, rows in curve order: ``ratio, d4_max, d4_mean, d4_min`` (mm),
    ``stable`` (the verdict), ``regime``, ``branch`` (one polyline), ``curve`` (connected curve),
    ``fold`` (the tangent turns in ratio here), ``value`` (the parameter), ``leg``,
    ``newton_iterations``, ``bifurcation`` ("pd", "bp", "ns" or ""), and the impact and
    energy measures of every point (:mod:`geardyn.driveline.impacts`: ``impacts_drive``,
    ``impacts_coast``, ``impact_energy``, ``rattle_power``, ..., ``energy_residual``;
    :func:`diagram_measures`); its facts (the class): ``parameter, nominal, wbar, nmax,
    eta, ratio_range, b``, ``starts`` (ratio, crossing, d4 stats, stability, curve and
    note of each start), ``curves`` (legs with stop reasons; complete = left the range at
    both ends; covered = a failed end lies on another curve), ``completed`` (every curve
    complete or covered), ``stop_reasons``, ``folds`` (Hermite-refined ``ratio``),
    ``harmonics`` (rows x H x n, (nmax, eta) layout), ``frequency_branches`` (the
    frequency branches the starts came from, with stop reasons), ``params``,
    ``seconds``. An incomplete diagram (``completed`` False) also warns, naming each curve end that stopped inside the range
    and why (a UserWarning), unless ``warn=False``.
    """
    model = check_params(params)
    _check_parameter(model, parameter)
    check_range(ratio_start, ratio_end, 1.0, names=("ratio_start", "ratio_end"))
    if ratio_start <= 0:
        raise ValueError(f"ratio_start: must be a positive ratio, got {ratio_start!r}")
    wbar = check_number("wbar", wbar, positive=True)
    nmax, eta = check_integer("nmax", nmax), check_integer("eta", eta)
    freq_range = _check_freq_range(freq_range)
    max_legs, max_points = check_integer("max_legs", max_legs), \
        check_integer("max_points", max_points, 2)
    end_starts = check_flag("end_starts", end_starts)
    warn = check_warn(warn)
    check_trace_options(options, extra=("nt", "symmetry", "quadrature"))
    verdict = _stability.choose(stability)
    if verdict is None:
        raise ValueError("stability: a bifurcation diagram needs a verdict ('floquet' or "
                         "'hill'), got False")
    t0 = time.perf_counter()
    lo, hi = float(ratio_start), float(ratio_end)
    for name, r in (("ratio_start", lo), ("ratio_end", hi)):   # e.g. zeta must stay < 1
        try:
            parameters_at(params, parameter, r)
        except ValueError as exc:
            raise ValueError(f"{name}: {parameter} at ratio {r} is invalid: {exc}") from None
    starts, fb = start_solutions(params, wbar, nmax, eta, freq_range, nt=nt,
                                 stability=verdict)
    origin = [(1.0, s) for s in starts]
    freq_branches = [dict(ratio=1.0, completed=fb.completed, stop_reason=fb.stop_reason,
                          points=len(fb), seconds=fb.seconds,
                          solutions=sum(s["X"] is not None for s in starts))]
    if end_starts:
        for r in sorted({lo, hi} - {1.0}):
            s_r, fb_r = start_solutions(parameters_at(params, parameter, r), wbar, nmax, eta,
                                        freq_range, nt=nt, stability=verdict)
            origin += [(r, s) for s in s_r]
            freq_branches.append(dict(ratio=r, completed=fb_r.completed,
                                      stop_reason=fb_r.stop_reason, points=len(fb_r),
                                      seconds=fb_r.seconds,
                                      solutions=sum(s["X"] is not None for s in s_r)))
    ok = [(r, s) for r, s in origin if s["X"] is not None]
    d = parameter_diagram(system_of_ratio(params, parameter),
                          [s["X"] for r, s in ok if r == 1.0], 1.0, lo, hi, wbar, nmax, eta,
                          output=model.observable, scale=1e3, max_legs=max_legs,
                          max_points=max_points,
                          param_name="ratio", nt=nt,
                          more_starts=[(r, s["X"]) for r, s in ok if r != 1.0],
                          stability=verdict, **options)
    nominal = nominal_value(params, parameter)
    df = pd.DataFrame({
        "ratio": d["p"].to_numpy(float), "d4_max": d["max"].to_numpy(float),
        "d4_mean": d["mean"].to_numpy(float), "d4_min": d["min"].to_numpy(float),
        "stable": d["stable"].to_numpy(bool),
        "regime": [classify_regime(v * 1e-3, model.b) for v in d["min"].to_numpy(float)],
        "branch": d["branch"].to_numpy(int), "curve": d["curve"].to_numpy(int),
        "fold": d["fold"].to_numpy(bool), "value": d["p"].to_numpy(float) * nominal,
        "leg": d["leg"].to_numpy(object),
        "newton_iterations": d["newton_iterations"].to_numpy(int),
        "bifurcation": d["bifurcation"].to_numpy(object)}, columns=list(COLUMNS))
    a = d
    meas = diagram_measures(params, parameter, df["ratio"].to_numpy(float), a.harmonics,
                            wbar, nmax, eta, nt)
    for k in _impacts.COLUMNS:
        df[k] = meas[k]
    start_info = []
    for (r, s), info in zip(ok, a.starts):
        info = {k: v for k, v in info.items() if k not in ("max", "mean", "min", "p")}
        info.update(ratio=r, crossing=s["crossing"], d4_max=float(s["d4"][0]),
                    d4_mean=float(s["d4"][1]), d4_min=float(s["d4"][2]))
        start_info.append(info)
    start_info += [dict(index=None, ratio=r, crossing=s["crossing"], curve=None,
                        note=f"Newton at wbar failed: {s['failed']}")
                   for r, s in origin if s["X"] is None]
    folds = [dict(ratio=f["p"], vertex_ratio=f["vertex_p"], row=f["row"], branch=f["branch"],
                  curve=f["curve"], d4_max=f["max"], d4_mean=f["mean"], d4_min=f["min"])
             for f in a.folds]
    diagram = Diagram(
        df, parameter=parameter, nominal=nominal, wbar=float(wbar), nmax=int(nmax),
        eta=int(eta), nt=nt, stability=verdict.name, ratio_range=(lo, hi),
        b=float(model.b), starts=start_info,
        curves=a.curves, completed=a.completed, stop_reasons=a.stop_reasons,
        folds=folds, harmonics=a.harmonics, lam_scale=a.lam_scale,
        frequency_branches=freq_branches, params=params, seconds=time.perf_counter() - t0,
        options={k: v for k, v in options.items() if k != "progress"})
    if warn and not diagram.completed:
        warn_incomplete("bifurcation", *_incomplete_curves(diagram))
    return diagram


def _diagram(d, name="df"):
    """(the diagram, its rows) of a :func:`bifurcation` result; a TypeError naming the
    argument for anything else."""
    d = Diagram.expect(d, name)
    return d, d.table


def _incomplete_curves(df):
    """(where, why) of an incomplete diagram for :func:`warn_incomplete`: each curve end
    that stopped inside the ratio range and the stop reason of its last leg, or why no
    curve was traced."""
    a = df
    lo, hi = a.ratio_range
    where = (f"the {a.parameter} diagram at w_bar = {format_value(a.wbar)} is incomplete "
             f"over the requested ratio {format_value(lo)} -> {format_value(hi)}")
    if not a.curves:
        notes = [f"start at ratio {format_value(s['ratio'])}: {s['note']}"
                 for s in a.starts if s.get("note")]
        notes += [f"frequency branch at ratio {format_value(f['ratio'])}: {f['stop_reason']}"
                  for f in a.frequency_branches if not f["completed"]]
        return where, "no curve was traced (" + ("; ".join(notes) or "no start solution") + ")"
    why = []
    for i, m in enumerate(a.curves):
        if m["complete"] or m.get("covered"):
            continue
        name = f"curve {m['curve'] if m.get('curve') is not None else i}"
        for k, (direction, bound) in enumerate((("down", lo), ("up", hi))):
            legs = [g for g in m["legs"] if g["direction"] == direction]
            if not m[f"{direction}_failed"] or not legs:
                continue
            end = m["ends"][k]
            at = f" stopped at ratio = {format_value(end)}" if end is not None else \
                " has no point"
            why.append(f"{name} towards {format_value(bound)}{at}: {legs[-1]['stop_reason']}")
    return where, "; ".join(why)


def diagram_measures(params, parameter, ratios, harmonics, wbar, nmax, eta, nt=None) -> dict:
    """The impact and energy columns (:mod:`geardyn.driveline.impacts`) of the rows of a
    diagram: harmonics (rows x H x n, (nmax, eta) layout) at ``ratios``, each in the
    System of its ratio (its own m_eq and damping)."""
    full = bases(nmax, eta, nt)[1]
    rows = []
    for r, X in zip(ratios, harmonics):
        dl = parameters_at(params, parameter, r)
        rows.append(_impacts.full_layout_measures(dl.system(), full, X, wbar * dl.omega_n,
                                                  dl.b, dl.mesh_mass))
    return {k: np.array([row[k] for row in rows], float) for k in _impacts.COLUMNS}


# ----------------------------------------------------------------------- read-outs
def solutions_at(df: Diagram, ratio: float) -> list:
    """The solutions of the diagram at ``ratio``: one per segment crossing it.

    Returns dicts with ``branch``, ``row`` (label of the segment's first row), ``t``
    (position on the segment), ``d4_max, d4_mean, d4_min`` (linear interpolation, mm),
    ``stable`` (both ends stable) and ``regime`` (of the interpolated d4_min). A vertex at
    exactly ``ratio`` counts once (for the segment that starts there, or the last point).
    """
    r = float(ratio)
    d, df = _diagram(df)
    b = d.b
    out = []
    for bid, g in df.groupby("branch", sort=True):
        x = g["ratio"].to_numpy(float)
        st = g[["d4_max", "d4_mean", "d4_min"]].to_numpy(float)
        stab = g["stable"].to_numpy(bool)
        idx = g.index.to_numpy()
        for i in range(len(x)):
            last = i == len(x) - 1
            if x[i] == r and (last or x[i + 1] != r):
                j, t = i, 0.0
            elif not last and (x[i] - r) * (x[i + 1] - r) < 0:
                j, t = i, (r - x[i]) / (x[i + 1] - x[i])
            else:
                continue
            k = min(j + 1, len(x) - 1)
            d = (1 - t) * st[j] + t * st[k]
            out.append(dict(branch=int(bid), row=idx[j], t=float(t), d4_max=float(d[0]),
                            d4_mean=float(d[1]), d4_min=float(d[2]),
                            stable=bool(stab[j] and (t == 0.0 or stab[k])),
                            regime=classify_regime(d[2] * 1e-3, b) if b else None))
    return out


def _impact_intervals(df, limit_mm, stable_only=False):
    """Ratio intervals on which some solution has d4_min < limit (linear on segments)."""
    out = []
    for _, _, x, m, st in polylines(df, "ratio", "d4_min"):
        for i in range(len(x) - 1):
            if stable_only and not (st[i] and st[i + 1]):
                continue
            m0, m1 = m[i] - limit_mm, m[i + 1] - limit_mm
            if m0 >= 0 and m1 >= 0:
                continue
            if m0 < 0 and m1 < 0:
                u0, u1 = 0.0, 1.0
            else:
                u = m0 / (m0 - m1)
                u0, u1 = (0.0, u) if m0 < 0 else (u, 1.0)
            a, c = x[i] + u0 * (x[i + 1] - x[i]), x[i] + u1 * (x[i + 1] - x[i])
            out.append((min(a, c), max(a, c)))
        if len(x) == 1 and m[0] < limit_mm and (not stable_only or st[0]):
            out.append((x[0], x[0]))
    return out


def _locate_impact_end(df, r_lin, limit_mm):
    """The no-impact threshold located on the continuous curve: (ratio, how).

    ``r_lin`` is where d4_min, interpolated linearly between two rows of a curve, crosses
    ``limit_mm``; on the curve itself the crossing is the root of
    g(r) = min_t delta_4(t; X(r)) - limit, X(r) the HBM solution at ratio r (Newton at the
    fixed w_bar from the harmonics interpolated between the two rows, in the System of r),
    its minimum refined on the trigonometric polynomial
    (:func:`geardyn.driveline.located.refined_extreme`), found by :func:`geardyn.engine.locate.root` between
    the two rows. Read off the polyline the threshold moved by up to 1e-4 with the
    continuation step. Falls back to ``r_lin`` (how = "interpolated") where the two rows
    do not bracket a root of g or Newton fails (e.g. next to a fold in the ratio)."""
    from .located import refined_extreme
    a, df = df, df.table
    if (a.harmonics is None or a.params is None or not a.parameter
            or not np.isfinite(a.wbar) or a.nmax < 1 or a.eta < 1):
        return r_lin, "interpolated"
    pos = {label: i for i, label in enumerate(df.index)}
    seg = None
    for _, rows, x, m, _st in polylines(df, "ratio", "d4_min"):
        for i in range(len(x) - 1):
            m0, m1 = m[i] - limit_mm, m[i + 1] - limit_mm
            if m0 * m1 < 0:
                u = m0 / (m0 - m1)
                if abs(x[i] + u * (x[i + 1] - x[i]) - r_lin) < 1e-12:
                    seg = (pos[rows[i]], pos[rows[i + 1]], x[i], x[i + 1])
    if seg is None or seg[2] == seg[3]:
        return r_lin, "interpolated"
    j, k, xj, xk = seg
    H = np.asarray(a.harmonics, float)
    system_of = system_of_ratio(a.params, a.parameter)
    bs = bases(a.nmax, a.eta, a.nt)

    def g(r):
        t = (r - xj) / (xk - xj)
        try:
            sys = system_of(r)
            _, basis, Xb, res = solve_layout(sys, (1 - t) * H[j] + t * H[k], a.wbar, bs)
        except (np.linalg.LinAlgError, ValueError):
            return None
        if not res.converged:
            return None
        E = basis.synthesis(2 * np.pi * np.arange(1024) / 1024)
        return refined_extreme(1e3 * (Xb @ sys.output(sys.observed)), E, -1.0) - limit_mm

    lo, hi = min(xj, xk), max(xj, xk)
    g_lo, g_hi = g(lo), g(hi)
    if g_lo is None or g_hi is None or not g_lo * g_hi < 0:
        return r_lin, "interpolated"
    br = root(g, lo, hi, g_lo, g_hi, xtol=ROOT_XTOL)
    if br.failed or not br.converged:
        return r_lin, "interpolated"
    return float(br.best()), "located"


ROOT_XTOL = 2e-12    # the located no-impact threshold's bracket in the ratio


def _threshold_from_probes(grid, ok, side):
    """Vertex beyond which every probe is ok: (value or None, status)."""
    if side == "below":
        grid, ok = grid[::-1], ok[::-1]
    if ok.all():
        return float(grid[0]), "whole range"
    if not ok[-1]:
        return None, "never"
    j = int(np.flatnonzero(~ok)[-1])
    return float(grid[j + 1]), "threshold"


def thresholds(df: Diagram, side: str, parameter: str | None = None) -> dict:
    """Gear-rattle thresholds measured on a :func:`bifurcation` diagram.

    Definitions (on ``side`` "above": for ratios greater than the threshold; "below":
    smaller; which side a claim of the paper speaks about is the claims' business,
    :data:`geardyn.pipeline.claims.THRESHOLD_CLAIMS`):

    * **no impact**: the ratio r_i beyond which no solution impacts, i.e. the supremum
      (infimum for "below") of the ratios where some curve, linearly interpolated between
      its points, has d4_min < b/2 - REGIME_TOL (regime "single" or "double"); the
      boundary is then located on the continuous curve between the two rows where d4_min
      crosses (:func:`_locate_impact_end`; ``located`` says "located", or "interpolated"
      where it fell back to the polyline).
    * **single solution**: the ratio r_s beyond which n(r) = 1, n(r) the number of curve
      segments crossing r (module docstring) at the midpoints between consecutive distinct
      vertex ratios; n changes only at vertices, so r_s is the vertex where n becomes 1 for
      good, replaced by the Hermite-refined fold ratio when that vertex is a fold (the
      folds meet, or the last fold leaves the range).

    Each is reported as ``ratio`` (float), or the status ``"whole range"`` (holds at every
    probe of the range) or ``"never"`` (fails at the range end; ratio None). The same two
    are also given over the stable solutions only (what a physical sweep can show).
    ``complete`` is False, with ``warnings``, when a curve did not leave the range at both
    ends (a count there may miss solutions).
    """
    dg, df = _diagram(df)
    parameter = parameter or dg.parameter
    if not isinstance(parameter, str):
        raise ValueError(f"parameter: must name the diagram's parameter, got {parameter!r}")
    _check_side(side)
    if df.empty:
        raise ValueError("df: the diagram has no points")
    b = dg.b
    if not (isinstance(b, (int, float, np.floating)) and np.isfinite(b) and b > 0):
        raise ValueError(f"df: the diagram's backlash b must be a positive number, got {b!r} "
                         "(pass a bifurcation() result)")
    lo, hi = dg.ratio_range
    if not (np.isfinite(lo) and np.isfinite(hi)):
        lo, hi = df["ratio"].min(), df["ratio"].max()
    grid = np.unique(df["ratio"].to_numpy(float))
    grid = grid[(grid >= lo - 1e-12) & (grid <= hi + 1e-12)]
    probes = 0.5 * (grid[1:] + grid[:-1])
    limit = (0.5 * b - REGIME_TOL) * 1e3
    folds = dg.folds

    def single(stable_only):
        n = np.array([count_solutions(df, r, stable_only) for r in probes])
        val, status = _threshold_from_probes(grid, n == 1, side)
        fold = None
        if status == "threshold":
            near = [f for f in folds if abs(f["vertex_ratio"] - val) < 1e-12]
            if near:
                fold = near[0]
                val = fold["ratio"]
        return dict(ratio=val if status != "never" else None, status=status,
                    measured=val if status == "threshold" else status,
                    at_fold=fold is not None, counts=dict(min=int(n.min()), max=int(n.max())))

    def no_impact(stable_only):
        iv = _impact_intervals(df, limit, stable_only)
        located = None
        if not iv:
            r, status = (lo if side == "above" else hi), "whole range"
        else:
            r = max(v[1] for v in iv) if side == "above" else min(v[0] for v in iv)
            end = hi if side == "above" else lo
            status = "never" if abs(r - end) < 1e-12 else "threshold"
            if status == "threshold":
                r, located = _locate_impact_end(dg, r, limit)
        return dict(ratio=float(r) if status != "never" else None, status=status,
                    measured=float(r) if status == "threshold" else status, located=located)

    res = {"parameter": parameter, "side": side, "ratio_range": (float(lo), float(hi))}
    for key, fn in (("no_impact", no_impact), ("single_solution", single)):
        d = fn(False)
        d["stable_only"] = fn(True)
        res[key] = d
    res["no_impact_beyond"] = res["no_impact"]["ratio"]
    res["single_solution_beyond"] = res["single_solution"]["ratio"]
    res["complete"] = bool(dg.completed)
    res["warnings"] = []
    for i, m in enumerate(dg.curves):
        for direction in ("down", "up"):
            legs = [g for g in m["legs"] if g["direction"] == direction]
            if m[f"{direction}_failed"] and not m.get("covered"):
                res["warnings"].append(f"curve {i} {direction}: {legs[-1]['stop_reason']}")
    res["description"] = describe_thresholds(res)
    return res


def describe_thresholds(th: dict, paper: dict | None = None) -> str:
    """One line on the result of :func:`thresholds`; with ``paper`` (``{"no_impact": v,
    "single_solution": v}``) each measured value beside the paper's."""
    def fmt(v):
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    def item(key, words):
        text = f"{words} measured {fmt(th[key]['measured'])}"
        return text + (f" (paper {fmt(paper[key])})" if paper is not None else "")
    return (f"{th['parameter']}/{th['parameter']}_n {'>' if th['side'] == 'above' else '<'} "
            f"threshold: {item('no_impact', 'no impact')}; "
            f"{item('single_solution', 'single solution')}"
            + ("" if th["complete"] else "; INCOMPLETE curves: " + "; ".join(th["warnings"])))


# ------------------------------------------------------------------- time-domain check
def hbm_solutions_at(df: Diagram, ratio: float, params: Parameters | None = None) -> list:
    """The diagram's solutions at ``ratio``, each refined by Newton at exactly ``ratio``.

    Dicts with ``X`` (harmonics, (nmax, eta) layout), ``d4`` (max, mean, min, mm),
    ``stable`` (the diagram's verdict at the refined solution), ``branch``, ``converged``;
    duplicates
    (one Newton solution reached from two crossings) removed; sorted by peak-to-peak.
    """
    dg, df = _diagram(df)
    params = params if params is not None else dg.params
    parameter = dg.parameter
    sys = parameters_at(params, parameter, ratio).system()
    w = dg.wbar * sys.omega_ref
    bases_ = bases(dg.nmax, dg.eta, dg.nt)
    H = dg.harmonics
    pos = {lab: k for k, lab in enumerate(df.index)}
    out = []
    for s in solutions_at(dg, ratio):
        i = pos[s["row"]]
        j = i + 1 if s["t"] > 0 else i
        Xf, basis, X, res = solve_layout(sys, (1 - s["t"]) * H[i] + s["t"] * H[j],
                                         dg.wbar, bases_)
        if not res.converged:
            out.append(dict(branch=s["branch"], converged=False, reason=res.reason))
            continue
        if any(o["converged"] and same(sys, o["X"], Xf, 1e-5) for o in out):
            continue
        st, _ = is_stable(sys, basis, X, w, dg.stability)
        out.append(dict(branch=s["branch"], converged=True, X=Xf,
                        d4=output_stats(sys, basis, X, sys.observed, 1e3), stable=bool(st),
                        state=hbm.start_state(basis, X, w)))
    ok = sorted((o for o in out if o["converged"]), key=lambda o: o["d4"][0] - o["d4"][2])
    return ok + [o for o in out if not o["converged"]]


def default_check_ratios(df: Diagram) -> tuple:
    """Three ratios: 5 % of the range in from each end, and the nominal 1."""
    lo, hi = _diagram(df)[0].ratio_range
    return (round(lo + 0.05 * (hi - lo), 6), 1.0, round(hi - 0.05 * (hi - lo), 6))


LAND_TOL_MM = 1e-3   # NS within 1 um (1 % of b/2) of an HBM solution has landed on it


def cross_check(df: Diagram, ratios=None, params: Parameters | None = None,
                land_tol_mm: float = LAND_TOL_MM, **ns_options) -> CrossCheck:
    """Time integration against the diagram at a few ratios (Section 5 cross-check).

    At each ratio r the diagram's solutions are refined by Newton at r
    (:func:`hbm_solutions_at`); the *low* and *high* starts are the stable ones with the
    smallest and the largest delta_4 peak-to-peak at r. Where fewer than two stable
    solutions coexist at r, the starts are the low and high stable solutions of the
    nominal parameters (states on the two branches before they merged), so the check is
    whether both end on the single solution. From each start state [x(0), x'(0)] the
    time integration (:func:`geardyn.driveline.response.steady_state`, options ``ns_options``) runs
    until it detects a steady state; the NS (max, mean, min) of delta_4 is compared with
    every stable HBM solution at r: ``nearest`` is the closest, ``deviation_mm`` = max over
    (max, mean, min) of |NS - HBM| for it, ``separation_mm`` the same distance to the
    next-nearest (NaN if none). ``landed`` = ``nearest`` only if the integration reached a
    steady state (``converged``) within ``land_tol_mm`` of it and closer than half the
    separation, else None: a motion that does not settle, or settles on an orbit the HBM
    does not have, has landed on no HBM solution. ``expected``: the HBM solution the start was
    taken from when it lies at r. Labels: "low", "middle1", ..., "high" by peak-to-peak
    among the stable HBM solutions at r ("only" for one).
    Rows: ratio, start, start_from (ratio of the start state), n_solutions, n_stable,
    ns_d4_max/mean/min, hbm_d4_max/mean/min (nearest), nearest, landed, expected,
    deviation_mm, separation_mm, ns_regime, converged, multiplicity, motion (what the NS
    motion is: periodic / quasi-periodic / chaotic / not settled), lyapunov and
    lyapunov_stderr (its largest Lyapunov exponent, 1/s; :mod:`geardyn.engine.lyapunov`),
    periods, message, seconds.
    """
    dg, df = _diagram(df)
    params = params if params is not None else dg.params
    parameter = dg.parameter
    ratios = default_check_ratios(dg) if ratios is None else tuple(float(r) for r in ratios)
    lo, hi = dg.ratio_range
    for r in ratios:
        if not lo <= r <= hi:
            raise ValueError(f"ratios: {r} lies outside the diagram's range [{lo}, {hi}]")
    nominal = sorted((s for s in dg.starts if s.get("stable")),
                     key=lambda s: s["d4_max"] - s["d4_min"])
    full = bases(dg.nmax, dg.eta, dg.nt)[1]
    rows = []
    for r in ratios:
        p_r = parameters_at(params, parameter, r)
        w = dg.wbar * p_r.omega_n
        sols = hbm_solutions_at(dg, r, params)
        stable = [s for s in sols if s.get("converged") and s["stable"]]
        labels = {id(s): lab for s, lab in zip(stable, _labels(len(stable)))}
        if len(stable) >= 2:
            starts = [("low", r, stable[0]["state"], labels[id(stable[0])]),
                      ("high", r, stable[-1]["state"], labels[id(stable[-1])])]
        else:
            starts = [(lab, 1.0, hbm.start_state(full, s["X"], w), None)
                      for lab, s in zip(("low", "high"), (nominal[0], nominal[-1]))] \
                if nominal else []
            if len(nominal) == 1:
                starts = starts[:1]
        for name, r_from, y0, expected in starts:
            t0 = time.perf_counter()
            res = steady_state(p_r, dg.wbar, x0=y0, **ns_options)
            ns = np.array([res["d4_max"], res["d4_mean"], res["d4_min"]])
            dev = [float(np.max(np.abs(ns - np.asarray(s["d4"])))) for s in stable]
            order = np.argsort(dev) if dev else []
            near = stable[order[0]] if dev else None
            close = bool(dev) and dev[order[0]] <= land_tol_mm and (
                len(dev) < 2 or dev[order[0]] < 0.5 * dev[order[1]])
            land = near if (res["converged"] and close) else None
            rows.append(dict(
                ratio=r, start=name, start_from=r_from, n_solutions=len(sols),
                n_stable=len(stable), ns_d4_max=ns[0], ns_d4_mean=ns[1], ns_d4_min=ns[2],
                hbm_d4_max=near["d4"][0] if near else np.nan,
                hbm_d4_mean=near["d4"][1] if near else np.nan,
                hbm_d4_min=near["d4"][2] if near else np.nan,
                nearest=labels[id(near)] if near else None,
                landed=labels[id(land)] if land else None, expected=expected,
                deviation_mm=dev[order[0]] if dev else np.nan,
                separation_mm=dev[order[1]] if len(dev) > 1 else np.nan,
                ns_regime=res["regime"], converged=bool(res["converged"]),
                multiplicity=int(res["multiplicity"]), motion=res["motion"],
                lyapunov=res["lyapunov"], lyapunov_stderr=res["lyapunov_stderr"],
                periods=int(res["periods"]), message=res["message"],
                seconds=time.perf_counter() - t0))
    return CrossCheck(pd.DataFrame(rows), parameter=parameter, wbar=dg.wbar,
                      ns_options=dict(ns_options), land_tol_mm=land_tol_mm)


IRREGULAR = ("chaotic", "quasi-periodic")


def same_motion(a, b, land_tol_mm: float = LAND_TOL_MM) -> bool:
    """Whether two NS runs (rows of :func:`cross_check`) ended on the same motion.

    They did when their (max, mean, min) of delta_4 agree to ``land_tol_mm`` (the
    tolerance at which a motion has landed on an HBM solution), settled or not: a run that
    stopped at its period cap within 1 um of the other's orbit is a long transient arriving
    on it (one at zeta ratio 1.26 of Fig. 12 settles after 1072 periods). Beyond that, two
    irregular motions (``motion`` chaotic or quasi-periodic: bounded, stationary
    statistics, no stable orbit found) are told apart by their impact regime only, since
    the statistics of one chaotic motion over finitely many periods differ from run to run
    by sampling; otherwise, a run not settled (a transient stopped at its cap) included,
    they are different motions. A run without statistics (it failed) is an error, not a
    motion."""
    keys = ("ns_d4_max", "ns_d4_mean", "ns_d4_min")
    for row in (a, b):
        if not all(np.isfinite(float(row[k])) for k in keys):
            raise ValueError(f"same_motion: an NS run has no statistics of delta_4 "
                             f"({row.get('message', 'no message')!s})")
    d = max(abs(float(a[k]) - float(b[k])) for k in keys)
    if d <= land_tol_mm:
        return True
    if a.get("motion") in IRREGULAR and b.get("motion") in IRREGULAR:
        return a["ns_regime"] == b["ns_regime"]
    return False


def _coexisting(cc: pd.DataFrame, land_tol_mm: float) -> dict:
    """{ratio: whether NS from the low and the high start ended on different motions}
    over the ratios of a :func:`cross_check` table (False where it ran one start only)."""
    out = {}
    for r, g in cc.groupby("ratio", sort=False):
        low, high = g[g["start"] == "low"], g[g["start"] == "high"]
        out[float(r)] = bool(len(low) and len(high)) and not same_motion(
            low.iloc[-1], high.iloc[-1], land_tol_mm)
    return out


def _impacting(rows: pd.DataFrame):
    """Whether each NS run of ``rows`` (rows of :func:`cross_check`) impacts; a run without
    an impact regime (it failed, or recorded no period) is an error naming its ratio."""
    bad = [float(r) for r, g in zip(rows["ratio"], rows["ns_regime"])
           if g not in ("none", "single", "double")]
    if bad:
        raise ValueError(f"ns_impact_scan: the NS runs at ratio(s) {bad} have no impact regime")
    return (rows["ns_regime"] != "none").to_numpy(bool)


def _bracket(r, flags, before=None):
    """(last ratio where ``flags`` holds, next ratio) along ``r`` (ordered from the nominal
    outwards); (before, first) when it holds nowhere, (last, None) when it holds at the end."""
    flags = np.asarray(flags, bool)
    if not flags.any():
        return (before, float(r[0]))
    if flags[-1]:
        return (float(r[np.flatnonzero(flags)[-1]]), None)
    j = int(np.flatnonzero(flags)[-1])
    return (float(r[j]), float(r[j + 1]))


def ns_impact_scan(df: Diagram, side: str, ratios=None, n: int = 8,
                   params: Parameters | None = None, land_tol_mm: float = LAND_TOL_MM,
                   **ns_options) -> ImpactScan:
    """Impact regime of the time integration started on the high branch, over ratios, and
    whether the motions from the two branches still differ there.

    At each ratio NS starts from the low- and the high-branch states (:func:`cross_check`:
    the stable HBM solutions of smallest and largest delta_4 peak-to-peak there, or the
    nominal ones where the branches have merged). The rows are the high start's, with its
    regime over the recorded periods, settled or not, and ``coexisting``: the two runs
    ended on different motions (:func:`same_motion`). Default ratios: ``n`` evenly spaced
    from the nominal 1 (not included) to the range end on ``side`` ("above" or "below").

    Two thresholds of the true motion are bracketed on the scanned ratios:
    ``bracket`` (no impact: the last ratio where NS from the high branch impacts,
    next ratio; (None, first) when it impacts nowhere, (last, None) when it still impacts
    at the end) and ``single_bracket`` (one motion: the last ratio where the
    motions differ, next ratio; when they differ at none of the scanned ratios, NS is run
    from both nominal starts at ratio 1 too, ``coexisting_nominal``: (1, first)
    when the motions differ there, (None, first) when they do not or only one stable HBM
    solution starts them; (last, None) when they still differ at the end).
    :func:`locate_ns_threshold` locates either inside its bracket. A run without an impact
    regime (failed) is an error.
    """
    dg, _ = _diagram(df)
    parameter = dg.parameter
    _check_side(side)
    lo, hi = dg.ratio_range
    if ratios is None:
        end = hi if side == "above" else lo
        ratios = np.linspace(1.0, end, int(n) + 1)[1:]
    ratios = sorted((float(r) for r in ratios), reverse=(side == "below"))
    cc = cross_check(dg, ratios=ratios, params=params, land_tol_mm=land_tol_mm,
                     **ns_options).table
    coexisting = _coexisting(cc, land_tol_mm)
    high = cc[cc["start"] == "high"] if (cc["start"] == "high").any() else cc
    high = high.drop_duplicates("ratio", keep="last").reset_index(drop=True)
    high["coexisting"] = [coexisting[float(r)] for r in high["ratio"]]
    r = high["ratio"].to_numpy(float)
    nominal = None          # whether the NS motions differ at the nominal ratio itself
    if not high["coexisting"].any():
        # no scanned ratio has two motions: whether the nominal one has decides between
        # (1, first) and (None, first), measured by NS, not assumed from the HBM verdict
        two = sum(bool(s.get("stable")) for s in dg.starts if s.get("ratio", 1.0) == 1.0) >= 2
        nominal = bool(two) and all(_coexisting(
            cross_check(dg, ratios=[1.0], params=params, land_tol_mm=land_tol_mm,
                        **ns_options).table, land_tol_mm).values())
    return ImpactScan(high, side=side, parameter=parameter, land_tol_mm=land_tol_mm,
                      bracket=_bracket(r, _impacting(high)), coexisting_nominal=nominal,
                      single_bracket=_bracket(r, high["coexisting"], 1.0 if nominal else None))


NS_CONDITIONS = ("no_impact", "single_solution")


def locate_ns_threshold(df: Diagram, bracket, xtol: float = 0.01,
                        params: Parameters | None = None, condition: str = "no_impact",
                        land_tol_mm: float = LAND_TOL_MM, **ns_options) -> dict:
    """A threshold of the true motion inside a bracket of :func:`ns_impact_scan`, by
    bisection: at the middle of the bracket NS is started from the low- and high-branch
    states (:func:`cross_check`) and the bracket end of the same kind moves there, until
    its width is at most ``xtol``. ``condition`` "no_impact" (``bracket``): the
    end where NS from the high branch impacts (regime over the recorded periods not
    "none", settled or not, as the scan counts it) against the end where it does not;
    "single_solution" (``single_bracket``): the end where the two runs end on
    different motions (:func:`same_motion`) against the end where they end on one.
    Returns ``ratio`` (the middle of the final bracket), ``bracket``, ``evaluations``, and
    the rows of the evaluations (the high start's, with ``coexisting``)."""
    if condition not in NS_CONDITIONS:
        raise ValueError(f"condition: must be one of {NS_CONDITIONS}, got {condition!r}")
    a, b = bracket
    if a is None or b is None:
        raise ValueError(f"bracket: both ends needed, got {bracket!r}")
    xtol = float(xtol)
    if not (xtol > 0 and np.isfinite(xtol)):
        raise ValueError(f"xtol: must be a positive number, got {xtol!r}")
    rows = []

    def clean(mid):
        cc = cross_check(df, ratios=[mid], params=params, land_tol_mm=land_tol_mm,
                         **ns_options).table
        high = cc[cc["start"] == "high"] if (cc["start"] == "high").any() else cc
        row = high.iloc[-1].to_dict()
        (row["coexisting"],) = _coexisting(cc, land_tol_mm).values()
        rows.append(row)
        holds = bool(_impacting(high.iloc[[-1]])[0]) if condition == "no_impact" else row["coexisting"]
        return not holds
    holds_end, clean_end, _, _ = bisect(clean, float(a), float(b), xtol)
    lo, hi = sorted((holds_end, clean_end))
    return dict(ratio=0.5 * (lo + hi), bracket=(lo, hi), evaluations=len(rows), rows=rows)


def _labels(n):
    if n == 1:
        return ["only"]
    return ["low"] + [f"middle{k}" for k in range(1, n - 1)] + ["high"] if n > 1 else []
