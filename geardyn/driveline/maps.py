"""Rattle maps: how much, and where in the (frequency, parameter) plane, the gear rattles.

:func:`rattle_map` computes, for every value of one of the paper's parameters (T_Du,
zeta, k_C4, I_f, I_ou as the ratio to its Case IV value, Figs. 11-15) the steady motions
over a grid of w_bar and tabulates their impact regime, vibro-impact energy and rattle
power (:mod:`geardyn.driveline.impacts`), stability and motion type, as an
:class:`xarray.Dataset` with dims (ratio, wbar, branch) - HBM - or (ratio, wbar, sweep) -
NS - saved as NetCDF (:func:`save_map`, :func:`open_map`). With a fixed ``wbar`` and a
second parameter it maps two parameters against each other (dims (ratio, ratio2, ...)).

One task per parameter value, run on dask.distributed (:mod:`geardyn.driveline.cluster`:
a LocalCluster sized to the machine, or ``client=``), each task cached through the
``cache`` passed in (the pipeline's :class:`geardyn.pipeline.files.Cache`), so an
interrupted map resumes without recomputing finished tasks; a failed task leaves its
points NaN and its reason in ``task_reason``.

HBM (``method="hbm"``, :func:`frequency_task`). For each ratio the frequency response is
traced over the w_bar range by the continuation (default options, which complete every
paper configuration; when a trace stops, the rest is traced from the other end), the
branch polyline is cut at every grid w_bar (every crossing: all coexisting solutions,
through the folds), and each crossing is refined by Newton at exactly that w_bar
(:func:`geardyn.engine.newton.solve_fixed` from the interpolated harmonics), so that the
values do not depend on the continuation step. At each refined solution: its stability
(the verdict ``stability``, Floquet's by default),
the one-period return residual (shooting check, docs/model.md section 19, integrated at
``RETURN_TOL``; ``orbit`` = residual <= ``ORBIT_RESIDUAL``), delta_4 max/mean/min, regime and the impact/energy
measures. The solutions at a grid point are ordered by delta_4 peak-to-peak: that is the
``branch`` dim, padded with NaN. (The continuation itself runs without Hill: stability is
computed where the map needs it, at the refined points; ``trace_stability=True`` adds it
along the trace too.) A branch not connected to the traced one (an isola) is not found.

NS (``method="ns"``, :func:`ns_frequency_task`). For each ratio an up- and a down-sweep of
:func:`geardyn.driveline.response.simulate_sweep` over the grid (two tasks): the ``sweep``
dim. Their ``motion`` (periodic, quasi-periodic, chaotic, not settled, with the largest
Lyapunov exponent) is kept.

Two parameters at a fixed w_bar (``parameter2``, ``ratios2``): HBM - for each ratio of the
first parameter the bifurcation diagram in the second (:func:`geardyn.bifurcation`: every
curve through its folds from every coexisting solution), cut at the grid ratios and
refined there (:func:`geardyn.driveline.diagrams.hbm_solutions_at`); NS - an up- and a
down-sweep in the second parameter at the fixed w_bar, the state carried from one value to
the next.

Per grid point (``ratio`` x ``wbar``) the map variables: ``map_regime`` the worst regime
(none < single < double) over the stable solutions (HBM) or the two sweeps (NS), "no
stable solution" where the HBM has only unstable ones; ``map_category`` the same with
"chaotic" for an NS motion with a positive Lyapunov exponent and "not an orbit" where the
regime-defining HBM solution fails the return check; ``coexistence`` (HBM: two or more
stable solutions; NS: the up- and down-sweep land on different motions);
``impact_energy_max``, ``rattle_power_max`` over the stable solutions / sweeps.
:func:`map_thresholds` reads the Section 5 thresholds (no impact, single solution) off
the map at every w_bar.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from ..engine import curves, hbm
from ..engine import stability as _stability
from ..engine.continuation import Branch, solve_and_continue
from ..engine.newton import solve_fixed
from ..engine.shooting import ORBIT_RESIDUAL, return_residual
from . import impacts as _impacts
from .cluster import TaskResult, run_tasks
from .diagrams import (LAND_TOL_MM, _check_parameter, bifurcation, hbm_solutions_at,
                       nominal_value, parameters_at)
from .measures import classify_regime
from .model import as_model
from .response import simulate_sweep, steady_state

# The map's return check integrates at this tolerance: 3x faster than the 1e-8 of
# hbm_response(verify=True) on impacting points, the residuals the same to ~1e-3 (Case IV,
# T_Du/T_Dun = 0.5), far below ORBIT_RESIDUAL (the one threshold of
# geardyn.engine.shooting, calibrated there).
RETURN_TOL = 1e-6
REGIMES = ("none", "single", "double")
RANK = {"none": 0, "single": 1, "double": 2}
CATEGORIES = ("none", "single", "double", "chaotic", "not an orbit", "no stable solution")
POINT_FLOATS = ("d4_max", "d4_mean", "d4_min") + _impacts.COLUMNS
HBM_FLOATS = POINT_FLOATS + ("stable", "return_residual", "orbit")
NS_FLOATS = POINT_FLOATS + ("lyapunov", "converged", "multiplicity", "periods")
AUTO_NS_FLOATS = NS_FLOATS + ("rattle_power_hw", "impact_energy_hw", "ci_periods")
STRINGS = ("regime", "motion")
METHODS = ("auto", "hbm", "ns")
SWEEPS = ("up", "down")
AUTO_INTERVAL = 0.05      # NS cells of an auto map: rattle power to +-5 % (95 % interval)


# --------------------------------------------------------------------------- inputs
def grid(spec, name, positive=True) -> np.ndarray:
    """A grid from ``(lo, hi, n)`` (np.linspace, rounded to 12 decimals so that 0.9 is
    0.9) or the values themselves (sorted)."""
    if isinstance(spec, tuple) and len(spec) == 3 and float(spec[2]).is_integer():
        lo, hi, n = float(spec[0]), float(spec[1]), int(spec[2])
        if n < 1 or not (np.isfinite(lo) and np.isfinite(hi)) or (n > 1 and not hi > lo):
            raise ValueError(f"{name}: (lo, hi, n) needs lo < hi and n >= 1, got {spec!r}")
        g = np.round(np.linspace(lo, hi, n), 12) if n > 1 else np.array([lo])
    else:
        g = np.unique(np.asarray(spec, dtype=float).ravel())
    if g.size == 0 or not np.all(np.isfinite(g)) or (positive and np.any(g <= 0)):
        raise ValueError(f"{name}: need finite positive values, got {spec!r}")
    return g


# ----------------------------------------------------------------- HBM point values
def _point_values(sys, basis, X, wbar, b, m_eq, verify, stability="floquet"):
    """Every per-solution value of the map at one refined HBM solution."""
    w = wbar * sys.omega_ref
    st, _ = curves.is_stable(sys, basis, X, w, stability)
    d4 = curves.output_stats(sys, basis, X, sys.observed, 1e3)
    row = dict(d4_max=d4[0], d4_mean=d4[1], d4_min=d4[2],
               regime=classify_regime(d4[2] * 1e-3, b), stable=float(bool(st)))
    row.update(_impacts.hbm_measures(sys, basis, X, w, b, m_eq))
    if verify:
        rr = return_residual(Branch(sys, basis, lam=[wbar], w=[w], X=[X]), 0, tol=RETURN_TOL)
        row.update(return_residual=rr, orbit=float(rr <= ORBIT_RESIDUAL) if np.isfinite(rr)
                   else np.nan)
        row["motion"] = ("orbit" if rr <= ORBIT_RESIDUAL else "not an orbit") \
            if np.isfinite(rr) else "not checked"
    else:
        row.update(return_residual=np.nan, orbit=np.nan, motion="not checked")
    return row


def _table(rows_per_point, floats):
    """Per grid point lists of row dicts -> arrays (n_grid, n_max) padded NaN / ""."""
    n = len(rows_per_point)
    nb = max([len(r) for r in rows_per_point] + [1])
    out = {k: np.full((n, nb), np.nan) for k in floats}
    out.update({k: np.full((n, nb), "", dtype=object) for k in STRINGS})
    for i, rows in enumerate(rows_per_point):
        for j, r in enumerate(rows):
            for k in floats:
                out[k][i, j] = r.get(k, np.nan)
            for k in STRINGS:
                out[k][i, j] = r.get(k, "")
    return out


def _crossing_starts(traces, g):
    """(basis, X0, trace) of every crossing of w_bar = g by the traced polylines."""
    out = []
    for br in traces:
        lam = np.asarray(br.lam, float)
        for i in range(lam.size):
            if lam[i] == g:
                out.append((br, br.X[i]))
            elif i + 1 < lam.size and (lam[i] - g) * (lam[i + 1] - g) < 0:
                t = (g - lam[i]) / (lam[i + 1] - lam[i])
                out.append((br, (1 - t) * br.X[i] + t * br.X[i + 1]))
    return out


def frequency_task(params, parameter, ratio, wbar, nmax=6, eta=2, verify=True,
                   trace_stability=False, harmonics=False, stability="floquet",
                   **options) -> dict:
    """One HBM column of a map: the solutions at every grid ``wbar`` for ``parameter`` at
    ``ratio`` (module docstring). ``options``: the tracer's (``hill_workers`` defaults to
    0: one thread per task). Returns plain arrays (cacheable); with ``harmonics`` also
    ``X`` (n_grid, n_solutions, H, n) in the (nmax, eta) layout, NaN-padded."""
    t0 = time.perf_counter()
    dl = parameters_at(params, parameter, ratio) if parameter else as_model(params)
    sys = dl.system()
    g = grid(wbar, "wbar")
    opts = dict(options)
    opts.setdefault("hill_workers", 0)
    lo, hi = float(g[0]), float(g[-1])
    if lo == hi:
        lo, hi = lo - 1e-3, hi + 1e-3
    traces = [solve_and_continue(sys, lo, hi, nmax, eta, stability=trace_stability, **opts)]
    if not traces[0].completed:
        traces.append(solve_and_continue(sys, hi, lo, nmax, eta, stability=trace_stability,
                                         **opts))
    full = hbm.HarmonicBasis(nmax, eta, traces[0].basis.nt_period, traces[0].basis.quadrature)
    rows, failures = [], 0
    for gi in g:
        sols = []
        for br, X0 in _crossing_starts(traces, gi):
            res = solve_fixed(sys, br.basis, X0, gi)
            if not res.converged:
                failures += 1
                continue
            X = res.y.reshape(br.basis.H, sys.n)
            Xf = hbm.to_full(X, full) if br.basis.eta != full.eta else X
            if any(curves.same(sys, Xf, s[0]) for s in sols):
                continue
            sols.append((Xf, br.basis, X))
        pts = [dict(_point_values(sys, basis, X, gi, dl.b, dl.mesh_mass, verify, stability),
                    X=Xf)
               for Xf, basis, X in sols]
        pts.sort(key=lambda r: r["d4_max"] - r["d4_min"])
        rows.append(pts)
    completed = any(br.completed for br in traces) or (
        len(traces) == 2 and all(len(br) for br in traces)
        and min(traces[1].lam) <= max(traces[0].lam))
    reasons = [f"{'up' if k == 0 else 'down'} trace: {br.stop_reason}"
               for k, br in enumerate(traces)]
    if failures:
        reasons.append(f"{failures} crossing(s) where Newton at the grid w_bar failed")
    out = _table(rows, HBM_FLOATS)
    if harmonics:
        Xa = np.full(out["regime"].shape + (full.H, sys.n), np.nan)
        for i, pts in enumerate(rows):
            for j, r in enumerate(pts):
                Xa[i, j] = r["X"]
        out["X"] = Xa
    out.update(n_solutions=np.array([len(r) for r in rows], float),
               completed=bool(completed), reason="; ".join(reasons),
               points=int(sum(len(br) for br in traces)),
               seconds=time.perf_counter() - t0)
    return out


def parameter_task(params, parameter, ratio, parameter2, ratios2, wbar, nmax=6, eta=2,
                   verify=True, stability="floquet", **options) -> dict:
    """One HBM column of a two-parameter map at fixed ``wbar``: the bifurcation diagram in
    ``parameter2`` for ``parameter`` at ``ratio``, cut and refined at the grid ``ratios2``
    (which must bracket 1, the diagram's start)."""
    t0 = time.perf_counter()
    p1 = parameters_at(params, parameter, ratio)
    g = grid(ratios2, "ratios2")
    opts = dict(options)
    opts.setdefault("hill_workers", 0)
    # an incomplete diagram is the column's ``completed`` / ``reason`` (no warning in a task)
    bif = bifurcation(p1, parameter2, float(min(g[0], 1.0)), float(max(g[-1], 1.0)),
                      wbar=wbar, nmax=nmax, eta=eta, stability=stability, warn=False, **opts)
    full = hbm.HarmonicBasis(nmax, eta)
    rbasis = full.reduced()
    rows = []
    for r2 in g:
        p2 = dl = parameters_at(p1, parameter2, r2)
        sys = dl.system()
        pts = []
        for s in hbm_solutions_at(bif, r2, p1):
            if not s.get("converged"):
                continue
            X = s["X"]
            basis, Xb = (rbasis, hbm.to_reduced(X, full)) if hbm.is_T_periodic(X, full) \
                else (full, X)
            pts.append(_point_values(sys, basis, Xb, wbar, p2.b, dl.mesh_mass, verify,
                                     stability))
        pts.sort(key=lambda r: r["d4_max"] - r["d4_min"])
        rows.append(pts)
    out = _table(rows, HBM_FLOATS)
    out.update(n_solutions=np.array([len(r) for r in rows], float),
               completed=bool(bif.completed),
               reason="; ".join(bif.stop_reasons), points=len(bif),
               seconds=time.perf_counter() - t0)
    return out


# ----------------------------------------------------------------------------- auto
def _runs(mask):
    """(first, last) index of every run of True in ``mask``."""
    out, i, n = [], 0, mask.size
    while i < n:
        if mask[i]:
            j = i
            while j + 1 < n and mask[j + 1]:
                j += 1
            out.append((i, j))
            i = j + 1
        else:
            i += 1
    return out


def _start_state(col, full, i, w, motions_only, pick):
    """The phase-zero state of a solution at grid point i of an HBM column (``pick``:
    "low" or "high", the smallest or largest delta_4 peak-to-peak), among its motions when
    ``motions_only``; None when there is none."""
    ok = np.isfinite(col["d4_max"][i])
    if motions_only:
        ok &= (col["stable"][i] == 1.0) & (col["orbit"][i] == 1.0)
    cand = np.flatnonzero(ok)
    if not cand.size:
        return None
    p2p = col["d4_max"][i][cand] - col["d4_min"][i][cand]
    j = cand[np.argmin(p2p) if pick == "low" else np.argmax(p2p)]
    X = col["X"][i, j]
    if hbm.is_T_periodic(X, full):
        rb = full.reduced()
        return hbm.start_state(rb, hbm.to_reduced(X, full), w)
    return hbm.start_state(full, X, w)


def auto_frequency_task(params, parameter, ratio, wbar, nmax=6, eta=2, stability="floquet",
                        interval=AUTO_INTERVAL, max_interval_periods=1000, ns_options=None,
                        **options) -> dict:
    """One column of an auto map (``method="auto"``): the HBM column
    (:func:`frequency_task`, with the return check) and then time integration only in
    the cells that HBM cannot answer.

    HBM answers a cell when one of its solutions there is a motion (stable by
    ``stability`` and an orbit) that does not impact, and no solution there impacts. Every
    other cell - no motion, or an impacting solution - is integrated: an impacting HBM
    solution with harmonics up to 6 w gives impact speeds, and so a rattle power, 10-100 x
    below the motion's even where it returns as an orbit, and where one coexists with a
    quiet motion the rattling attractor is found only in time (docs/model.md, section 19;
    benchmarks/README.md, rattle maps). Each run of such cells is swept up by NS
    (:func:`~geardyn.driveline.response.simulate_sweep`, the state carried from one cell
    to the next) from the motion of the cell before it (the one of smallest delta_4
    peak-to-peak; else the HBM solution of the run's first cell, else the linear
    response), and also down from the cell after it (largest peak-to-peak) where HBM shows
    coexistence in or next to the run (two or more solutions at a cell). The rattle power
    of an irregular motion is integrated until its 95 % batch-means interval is within
    ``interval`` x its mean (or ``max_interval_periods``). Returns the HBM arrays, the NS
    ones as ``ns`` (n_grid x 2 sweeps, NaN where not run) and ``cell_method`` ("hbm" or
    "ns")."""
    t0 = time.perf_counter()
    col = frequency_task(params, parameter, ratio, wbar, nmax, eta, verify=True,
                         harmonics=True, stability=stability, **options)
    p = parameters_at(params, parameter, ratio) if parameter else params
    sys = as_model(p).system()
    g = grid(wbar, "wbar")
    full = hbm.HarmonicBasis(nmax, eta)
    motion = (col["stable"] == 1.0) & (col["orbit"] == 1.0)
    impacts = np.isin(col["regime"], ("single", "double"))
    trusted = (motion & ~impacts).any(axis=1) & ~impacts.any(axis=1)
    nsol = np.nan_to_num(col["n_solutions"])
    ns = {k: np.full((g.size, len(SWEEPS)), np.nan) for k in AUTO_NS_FLOATS}
    ns.update({k: np.full((g.size, len(SWEEPS)), "", dtype=object) for k in STRINGS})
    msgs = set()
    t_ns = time.perf_counter()
    answered = trusted.copy()         # the cells HBM answers before any sweep
    for i0, i1 in _runs(~trusted):
        coexist = bool((nsol[max(i0 - 1, 0):i1 + 2] >= 2).any())
        for k, d in enumerate(SWEEPS):
            if d == "down" and not coexist:
                continue
            idx = list(range(i0, i1 + 1)) if d == "up" else list(range(i1, i0 - 1, -1))
            nb = i0 - 1 if d == "up" else i1 + 1
            pick = "low" if d == "up" else "high"
            w0 = g[idx[0]] * sys.omega_ref
            x0 = _start_state(col, full, nb, w0, True, pick) if 0 <= nb < g.size else None
            if x0 is None:
                x0 = _start_state(col, full, idx[0], w0, False, pick)
            ns_kw = dict(progress=False, interval=interval,
                         max_interval_periods=max_interval_periods, **(ns_options or {}))
            rows = simulate_sweep(p, g[idx], direction=d, x0=x0,
                                  **ns_kw).table.to_dict(orient="records")
            # past the run the sweep goes on while its motion still impacts (a rattle
            # carried into cells whose HBM solutions are all quiet: hysteresis HBM cannot
            # see), until it lands on a quiet motion
            step = 1 if d == "up" else -1
            j = idx[-1] + step
            while 0 <= j < g.size and answered[j] and not np.isfinite(ns["d4_max"][j, k]) \
                    and rows[-1]["regime"] in ("single", "double"):
                rows += simulate_sweep(p, [g[j]], direction=d, x0=rows[-1]["state"],
                                       **ns_kw).table.to_dict(orient="records")
                trusted[j] = False
                j += step
            for row in rows:
                i = int(np.argmin(np.abs(g - row["wbar"])))
                r = _ns_row(row)
                for name in AUTO_NS_FLOATS:
                    ns[name][i, k] = float(row[name]) if name in row else r[name]
                for name in STRINGS:
                    ns[name][i, k] = r[name]
                if row["message"] != "steady":
                    msgs.add(row["message"].split(":")[0])
    col.pop("X", None)
    reason = col["reason"] + ("; NS: " + "; ".join(sorted(msgs)) if msgs else "")
    return dict(col, ns=ns, cell_method=np.where(trusted, "hbm", "ns").astype(object),
                reason=reason, ns_cells=int((~trusted).sum()),
                ns_seconds=time.perf_counter() - t_ns, seconds=time.perf_counter() - t0)


def _assemble_auto(results, ratios, second, params, parameter, attrs):
    """The auto map: the HBM variables (dim ``branch``), the NS ones prefixed ``ns_``
    (dim ``sweep``), ``cell_method`` and the map variables of each cell from the method
    that gave it (HBM: over its solutions that are motions; NS: over its sweeps)."""
    import xarray as xr
    meta = [(i, 0) for i in range(ratios.size)]
    h = _assemble("hbm", results, meta, ratios, second, "wbar", params, parameter, attrs)
    ns_results, ns_meta = [], []
    for i, res in enumerate(results):
        for k in range(len(SWEEPS)):
            v = None
            if res.value is not None:
                v = {name: res.value["ns"][name][:, k] for name in res.value["ns"]}
                v.update(completed=True, reason="")
            ns_results.append(TaskResult(v, res.status, res.reason, res.seconds, res.cached))
            ns_meta.append((i, k))
    n = _assemble("ns", ns_results, ns_meta, ratios, second, "wbar", params, parameter, attrs,
                  floats=AUTO_NS_FLOATS)
    # HBM cells: the map variables over the solutions that are motions
    trust = h.copy()
    trust["stable"] = trust["stable"] * (trust["orbit"] == 1.0)
    _map_variables(trust, "hbm")
    method = np.full((ratios.size, second.size), "", dtype=object)
    for i, res in enumerate(results):
        if res.value is not None:
            method[i] = res.value["cell_method"]
    is_ns = method == "ns"
    ds = h.drop_vars(["map_regime", "map_category", "coexistence", "n_stable",
                      "impact_energy_max", "rattle_power_max"])
    for name in list(n.data_vars):
        if "sweep" in n[name].dims:
            ds["ns_" + name] = n[name]
    for name in ("map_regime", "map_category", "coexistence", "n_stable",
                 "impact_energy_max", "rattle_power_max"):
        ds[name] = xr.where(xr.DataArray(is_ns, dims=("ratio", "wbar")), n[name], trust[name])
    hw = n["rattle_power_hw"].values
    pw = np.nan_to_num(n["rattle_power"].values, nan=-1.0)
    best = np.argmax(pw, axis=2)
    ds["rattle_power_hw_max"] = (("ratio", "wbar"), np.where(
        is_ns, np.take_along_axis(hw, best[..., None], 2)[..., 0], 0.0))
    ds["cell_method"] = (("ratio", "wbar"), method)
    ds["task_ns_seconds"] = (("ratio",), np.array(
        [res.value["ns_seconds"] if res.value is not None else np.nan for res in results]))
    ds["rattle_power_hw_max"].attrs.update(units="W", long_name=(
        "half-width of the 95 % interval of rattle_power_max (NS cells; 0 at HBM cells)"))
    ds["cell_method"].attrs.update(long_name="the method that gave the cell: hbm (a motion "
                                             "among its HBM solutions) or ns")
    return ds


# ------------------------------------------------------------------------------- NS
def _ns_row(row):
    out = {k: float(row.get(k, np.nan)) for k in POINT_FLOATS}
    out.update(lyapunov=float(row["lyapunov"]), converged=float(bool(row["converged"])),
               multiplicity=float(row["multiplicity"]), periods=float(row["periods"]),
               regime=row["regime"] or "", motion=row["motion"] or "")
    return out


def ns_frequency_task(params, parameter, ratio, wbar, direction, **ns_options) -> dict:
    """One NS sweep of a map: :func:`~geardyn.driveline.response.simulate_sweep` over the
    grid ``wbar`` in ``direction`` for ``parameter`` at ``ratio``."""
    t0 = time.perf_counter()
    p = parameters_at(params, parameter, ratio) if parameter else params
    g = grid(wbar, "wbar")
    df = simulate_sweep(p, g, direction=direction, progress=False, **ns_options).table
    df = df.sort_values("wbar").reset_index(drop=True)
    rows = [[_ns_row(r)] for r in df.to_dict(orient="records")]
    out = _table(rows, NS_FLOATS)
    return dict({k: v[:, 0] for k, v in out.items()}, completed=True,
                reason="; ".join(sorted(set(m for m in df["message"] if m != "steady"))),
                seconds=time.perf_counter() - t0)


def ns_parameter_task(params, parameter, ratio, parameter2, ratios2, wbar, direction,
                      **ns_options) -> dict:
    """One NS sweep in ``parameter2`` at fixed ``wbar`` (``direction`` "up": increasing
    ratio), the steady state of one value starting the next."""
    t0 = time.perf_counter()
    p1 = parameters_at(params, parameter, ratio)
    g = grid(ratios2, "ratios2")
    order = g if direction == "up" else g[::-1]
    state, rows, msgs = None, {}, set()
    for r2 in order:
        row = steady_state(parameters_at(p1, parameter2, r2), wbar, x0=state, **ns_options)
        state = row["state"]
        rows[float(r2)] = [_ns_row(row)]
        if row["message"] != "steady":
            msgs.add(row["message"])
    out = _table([rows[float(r2)] for r2 in g], NS_FLOATS)
    return dict({k: v[:, 0] for k, v in out.items()}, completed=True,
                reason="; ".join(sorted(msgs)), seconds=time.perf_counter() - t0)


# ---------------------------------------------------------------------- the Dataset
def _map_variables(ds, method):
    """map_regime, map_category, coexistence, n_stable, impact_energy_max,
    rattle_power_max per grid point (module docstring)."""
    import xarray as xr
    reg = ds["regime"].values
    other = "branch" if method == "hbm" else "sweep"
    ax = ds["regime"].dims.index(other)
    reg = np.moveaxis(reg, ax, -1)
    power = np.moveaxis(ds["rattle_power"].values, ax, -1)
    energy = np.moveaxis(ds["impact_energy"].values, ax, -1)
    if method == "hbm":
        stable = np.moveaxis(ds["stable"].values, ax, -1) == 1.0
        orbit = np.moveaxis(ds["orbit"].values, ax, -1)
        motion = None
    else:
        stable = reg != ""
        orbit = None
        motion = np.moveaxis(ds["motion"].values, ax, -1)
        d4 = np.stack([np.moveaxis(ds[k].values, ax, -1) for k in ("d4_max", "d4_mean",
                                                                   "d4_min")], -1)
    shape = reg.shape[:-1]
    map_regime = np.full(shape, "", dtype=object)
    category = np.full(shape, "", dtype=object)
    coexist = np.zeros(shape, np.int8)
    n_stable = np.zeros(shape)
    emax = np.full(shape, np.nan)
    pmax = np.full(shape, np.nan)
    for idx in np.ndindex(shape):
        r, s = reg[idx], stable[idx]
        present = r != ""
        n_stable[idx] = int(np.sum(s & present))
        if not present.any():
            continue
        if not (s & present).any():
            map_regime[idx] = category[idx] = "no stable solution"
            continue
        cand = np.flatnonzero(s & present)
        ranks = np.array([RANK.get(r[j], -1) for j in cand])
        worst = cand[ranks == ranks.max()]
        j = worst[np.nanargmax(np.nan_to_num(power[idx][worst], nan=-1.0))]
        map_regime[idx] = r[j]
        category[idx] = r[j]
        emax[idx] = np.nanmax(energy[idx][cand]) if np.isfinite(energy[idx][cand]).any() \
            else np.nan
        pmax[idx] = np.nanmax(power[idx][cand]) if np.isfinite(power[idx][cand]).any() \
            else np.nan
        if method == "hbm":
            coexist[idx] = int(cand.size >= 2)
            if orbit[idx][j] == 0.0:
                category[idx] = "not an orbit"
        else:
            if any(motion[idx][k] == "chaotic" for k in cand):
                category[idx] = "chaotic"
            if cand.size >= 2:
                a, b_ = cand[0], cand[1]
                differ = (r[a] != r[b_]) or motion[idx][a] != motion[idx][b_] or \
                    np.nanmax(np.abs(d4[idx][a] - d4[idx][b_])) > LAND_TOL_MM
                coexist[idx] = int(differ)
    dims = tuple(d for d in ds["regime"].dims if d != other)
    ds["map_regime"] = xr.DataArray(map_regime, dims=dims)
    ds["map_category"] = xr.DataArray(category, dims=dims)
    ds["coexistence"] = xr.DataArray(coexist, dims=dims)
    ds["n_stable"] = xr.DataArray(n_stable, dims=dims)
    ds["impact_energy_max"] = xr.DataArray(emax, dims=dims)
    ds["rattle_power_max"] = xr.DataArray(pmax, dims=dims)


VARIABLE_ATTRS = {
    "d4_max": ("mm", "max of delta_4 over the period"),
    "d4_mean": ("mm", "mean of delta_4"),
    "d4_min": ("mm", "min of delta_4"),
    "impacts_drive": ("1/period", "impacts on the drive flank per excitation period"),
    "impacts_coast": ("1/period", "impacts on the coast flank per excitation period"),
    "impact_energy": ("J", "vibro-impact energy per excitation period, sum of "
                           "1/2 m_eq delta_4'^2 at contact entries"),
    "rattle_power": ("W", "impact_energy / T"),
    "impact_speed_max": ("m/s", "largest contact-entry speed |delta_4'|"),
    "energy_input": ("J", "work of the engine torque per excitation period"),
    "dissipated_damping": ("J", "modal damping dissipation per excitation period"),
    "dissipated_clutch": ("J", "clutch hysteresis dissipation per excitation period"),
    "dissipated_mesh": ("J", "mesh dissipation per excitation period (elastic: ~0)"),
    "energy_residual": ("1", "(input - dissipations - stored change) / |input|"),
    "stable": ("1", "stability by the map's verdict, attrs['stability'] (1 stable, 0 unstable)"),
    "return_residual": ("1", "one-period return residual of the HBM state (scaled RMS)"),
    "orbit": ("1", "1 when return_residual <= orbit_threshold"),
    "lyapunov": ("1/s", "largest Lyapunov exponent of the NS motion"),
    "impact_energy_max": ("J", "max impact_energy over the stable solutions / sweeps"),
    "rattle_power_max": ("W", "max rattle_power over the stable solutions / sweeps"),
}


def _assemble(method, results, tasks_meta, ratios, second, second_name, params, parameter,
              attrs, floats=None):
    import xarray as xr
    other = "branch" if method == "hbm" else "sweep"
    floats = floats or (HBM_FLOATS if method == "hbm" else NS_FLOATS)
    n_r, n_g = ratios.size, second.size
    if method == "hbm":
        nb = max([r.value["regime"].shape[1] for r in results if r.value is not None] + [1])
        other_coord = np.arange(nb)
    else:
        nb = len(SWEEPS)
        other_coord = np.array(SWEEPS, dtype=object)
    data = {k: np.full((n_r, n_g, nb), np.nan) for k in floats}
    data.update({k: np.full((n_r, n_g, nb), "", dtype=object) for k in STRINGS})
    n_sol = np.full((n_r, n_g), np.nan)
    shape_t = (n_r,) if method == "hbm" else (n_r, nb)
    status = np.full(shape_t, "", dtype=object)
    reason = np.full(shape_t, "", dtype=object)
    seconds = np.full(shape_t, np.nan)
    cached = np.zeros(shape_t, np.int8)
    completed = np.zeros(shape_t, np.int8)
    for res, (ir, isw) in zip(results, tasks_meta):
        key = (ir,) if method == "hbm" else (ir, isw)
        status[key] = res.status if res.status != "ok" or res.value["completed"] \
            else "incomplete"
        seconds[key] = res.seconds
        cached[key] = int(res.cached)
        if res.value is None:
            reason[key] = res.reason
            continue
        v = res.value
        reason[key] = v["reason"]
        completed[key] = int(bool(v["completed"]))
        if method == "hbm":
            k = v["regime"].shape[1]
            for name in floats:
                data[name][ir, :, :k] = v[name]
            for name in STRINGS:
                data[name][ir, :, :k] = v[name]
            n_sol[ir] = v["n_solutions"]
        else:
            for name in floats:
                data[name][ir, :, isw] = v[name]
            for name in STRINGS:
                data[name][ir, :, isw] = v[name]
    if method == "ns":
        n_sol = np.sum(data["regime"] != "", axis=2).astype(float)
    dims = ("ratio", second_name, other)
    tdims = ("ratio",) if method == "hbm" else ("ratio", other)
    ds = xr.Dataset(
        {k: (dims, v) for k, v in data.items()},
        coords={"ratio": ratios, second_name: second, other: other_coord,
                "value": ("ratio", ratios * nominal_value(params, parameter))})
    ds["n_solutions"] = (("ratio", second_name), n_sol)
    ds["task_status"] = (tdims, status)
    ds["task_reason"] = (tdims, reason)
    ds["task_seconds"] = (tdims, seconds)
    ds["task_cached"] = (tdims, cached)
    ds["task_completed"] = (tdims, completed)
    _map_variables(ds, method)
    for k, (unit, long) in VARIABLE_ATTRS.items():
        if k in ds:
            ds[k].attrs.update(units=unit, long_name=long)
    ds.attrs.update(attrs)
    return ds


def rattle_map(params, wbar=(0.80, 1.05, 101), parameter="T_Du", ratios=(0.5, 2.0, 40),
               method="auto", parameter2=None, ratios2=None, client=None, n_workers=None,
               cache=None, progress=True, path=None, nmax=6, eta=2, verify=True,
               on_result=None, stability="floquet", **options):
    """A rattle map of ``params`` (the paper's Parameters or any Driveline, module docstring)
    as an :class:`xarray.Dataset`.

    ``wbar``: the frequency grid, ``(lo, hi, n)`` or values - or one w_bar for a
    two-parameter map; ``parameter`` and ``ratios`` (``(lo, hi, m)`` or values): the
    parameter and its ratios to the nominal (Case IV) value; ``parameter2``/``ratios2``:
    the second parameter of a two-parameter map at the fixed ``wbar`` (its grid must
    bracket 1 for the HBM). ``method``: "auto" (the default: HBM everywhere, then NS in
    the cells where no HBM solution is a motion, :func:`auto_frequency_task`; a map over
    w_bar only), "hbm" or "ns". ``nmax``/``eta`` the harmonics (N_max
    the highest harmonic of w, docs/model.md section 12), ``verify`` the return check of
    every HBM solution, ``stability`` the verdict of every HBM solution
    (:mod:`geardyn.engine.stability`: ``"floquet"``, the default, or ``"hill"``, the
    paper's method). ``options``: the tracer's (HBM; e.g. ``trace_stability``) or the
    steady-state detection's (NS). ``client``/``n_workers``: where the tasks run
    (:func:`geardyn.driveline.cluster.run_tasks`); ``cache``: a
    :class:`geardyn.pipeline.files.Cache` (resume after an interrupt); ``path``: also
    write the map as NetCDF there (:func:`save_map`).
    """
    model = as_model(params)
    if method not in METHODS:
        raise ValueError(f"method: must be one of {METHODS}, got {method!r}")
    verdict = _stability.choose(stability)
    if verdict is None:
        raise ValueError("stability: a map needs a verdict ('floquet' or 'hill'), got False")
    _check_parameter(model, parameter)
    r = grid(ratios, "ratios")
    two = parameter2 is not None
    if two:
        _check_parameter(model, parameter2, "parameter2")
        if parameter2 == parameter:
            raise ValueError("parameter2: must differ from parameter")
        if ratios2 is None:
            raise ValueError("ratios2: the grid of parameter2 is required")
        w0 = float(np.asarray(wbar, float).ravel()[0]) if np.ndim(wbar) else float(wbar)
        if np.size(wbar) != 1 or not (np.isfinite(w0) and w0 > 0):
            raise ValueError(f"wbar: a two-parameter map needs one positive w_bar, got {wbar!r}")
        second, second_name = grid(ratios2, "ratios2"), "ratio2"
        if method == "auto":
            raise ValueError("method: 'auto' maps a parameter against w_bar; a "
                             "two-parameter map takes 'hbm' or 'ns'")
        if method == "hbm" and not second[0] <= 1.0 <= second[-1]:
            raise ValueError("ratios2: the HBM two-parameter map starts from the nominal "
                             f"solutions, so the grid must bracket 1, got {second[0]}..{second[-1]}")
    else:
        if ratios2 is not None:
            raise ValueError("ratios2: given without parameter2")
        second, second_name = grid(wbar, "wbar"), "wbar"
    base = dict(params=params, parameter=parameter)
    if method == "auto":
        fn = auto_frequency_task
        tasks = [dict(base, ratio=float(x), wbar=second, nmax=nmax, eta=eta,
                      stability=verdict.name, **options) for x in r]
        meta = [(i, 0) for i in range(r.size)]
    elif method == "hbm":
        if two:
            fn = parameter_task
            tasks = [dict(base, ratio=float(x), parameter2=parameter2, ratios2=second,
                          wbar=w0, nmax=nmax, eta=eta, verify=verify,
                          stability=verdict.name, **options) for x in r]
        else:
            fn = frequency_task
            tasks = [dict(base, ratio=float(x), wbar=second, nmax=nmax, eta=eta,
                          verify=verify, stability=verdict.name, **options) for x in r]
        meta = [(i, 0) for i in range(r.size)]
    else:
        fn = ns_parameter_task if two else ns_frequency_task
        tasks, meta = [], []
        for i, x in enumerate(r):
            for k, d in enumerate(SWEEPS):
                t = dict(base, ratio=float(x), direction=d, **options)
                t.update(dict(parameter2=parameter2, ratios2=second, wbar=w0) if two
                         else dict(wbar=second))
                tasks.append(t)
                meta.append((i, k))
    t0 = time.perf_counter()
    results = run_tasks(fn, tasks, client=client, n_workers=n_workers, cache=cache,
                        progress=progress, on_result=on_result,
                        desc=f"rattle map {parameter}" + (f" x {parameter2}" if two else "")
                        + f" ({method})")
    from .._version import __version__
    attrs = dict(parameter=parameter, nominal=nominal_value(params, parameter),
                 method=method, nmax=int(nmax), eta=int(eta), verify=int(bool(verify)),
                 stability=verdict.name if method != "ns" else "",
                 orbit_threshold=ORBIT_RESIDUAL, b=float(model.b),
                 wall_seconds=time.perf_counter() - t0, geardyn_version=__version__,
                 settings=json.dumps(_jsonable(dict(options=options,
                                                     params=model.describe())),
                                     sort_keys=True))
    if two:
        attrs.update(parameter2=parameter2, nominal2=nominal_value(params, parameter2),
                     wbar=w0)
    if method == "auto":
        ds = _assemble_auto(results, r, second, params, parameter, attrs)
    else:
        ds = _assemble(method, results, meta, r, second, second_name, params, parameter,
                       attrs)
    if path is not None:
        save_map(ds, path)
    return ds


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else str(obj)
    if isinstance(obj, (np.integer, int, bool, str)) or obj is None:
        return obj.item() if isinstance(obj, np.generic) else obj
    return repr(obj)


# ------------------------------------------------------------------------- NetCDF
NETCDF_ENGINE = "netcdf4"


def save_map(ds, path) -> Path:
    """Write the map as NetCDF-4 (netCDF4 engine: variable-length strings for the regimes,
    motions and reasons, compressed variables), atomically (:mod:`geardyn._atomic`)."""
    path = Path(path)
    enc = {k: {"zlib": True, "complevel": 4} for k, v in ds.data_vars.items()
           if v.dtype.kind == "f"}
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine=NETCDF_ENGINE, format="NETCDF4", encoding=enc)
    return path


def open_map(path):
    """A map written by :func:`save_map`, loaded into memory (the file is closed)."""
    import xarray as xr
    with xr.open_dataset(path, engine=NETCDF_ENGINE) as ds:
        return ds.load()


# ------------------------------------------------------------------------ read-outs
def map_thresholds(ds, side, stable_only=False):
    """The Section 5 thresholds read off a frequency map at every w_bar (docs/model.md,
    section 17, on the grid): per w_bar the ratio beyond which (``side`` "above": at all
    larger ratios; "below": smaller) no solution impacts, and the ratio beyond which a
    single solution remains (HBM: one solution; NS: the up- and down-sweep agree). Each is
    the midpoint between the last grid ratio where the condition fails and the next one
    (uncertainty half a grid step), the first ratio of that side when it holds everywhere
    ("whole range"), NaN when it fails at the end ("never"). ``stable_only``: over the
    stable HBM solutions only. An auto map reads its cells' answers (``map_regime``,
    ``coexistence``: the motions, HBM or NS). Returns a pandas DataFrame (one row per
    w_bar)."""
    import pandas as pd
    if side not in ("above", "below"):
        raise ValueError(f"side: must be 'above' or 'below', got {side!r}")
    second = "wbar" if "wbar" in ds.dims else "ratio2"
    method = ds.attrs.get("method", "hbm")
    other = "branch" if method == "hbm" else "sweep"
    if method == "auto":
        cell = ds["map_regime"].transpose("ratio", second).values
        impact = np.isin(cell, ("single", "double"))
        single = (ds["coexistence"].transpose("ratio", second).values == 0) & (cell != "")
    else:
        reg = ds["regime"].transpose("ratio", second, other).values
        present = reg != ""
        if method == "hbm" and stable_only:
            present &= ds["stable"].transpose("ratio", second, other).values == 1.0
        impact = np.any(present & (reg != "none"), axis=2)
        if method == "hbm":
            single = np.sum(present, axis=2) == 1
        else:
            single = ds["coexistence"].transpose("ratio", second).values == 0
            single &= np.sum(present, axis=2) >= 1
    r = ds["ratio"].values
    half = 0.5 * np.min(np.diff(r)) if r.size > 1 else np.nan
    rows = []
    for k, x in enumerate(ds[second].values):
        row = {second: float(x)}
        for name, ok in (("no_impact", ~impact[:, k]), ("single_solution", single[:, k])):
            o, rr = (ok, r) if side == "above" else (ok[::-1], r[::-1])
            if o.all():
                val, status = float(rr[0]), "whole range"
            elif not o[-1]:
                val, status = np.nan, "never"
            else:
                j = int(np.flatnonzero(~o)[-1])
                val, status = 0.5 * float(rr[j] + rr[j + 1]), "threshold"
            row[name] = val
            row[f"{name}_status"] = status
        row["uncertainty"] = half
        rows.append(row)
    return pd.DataFrame(rows)
