"""Figures of the rattle maps (:func:`geardyn.rattle_map`): regime map and rattle power.

:func:`map_figure` draws a map Dataset in two panels over (w_bar, ratio) - or (ratio2,
ratio) for a two-parameter map:

* (a) the **regime map**: each grid cell coloured by ``map_regime`` (the worst regime of
  the stable solutions: none / single / double, grey where the HBM has no stable
  solution) or "chaotic" for an NS motion with a positive Lyapunov exponent
  (``map_category``); hatched where solutions coexist (``coexistence``: two or more stable
  HBM solutions, or NS up- and down-sweeps on different motions); crosses
  (:data:`NOT_ORBIT_CELL_STYLE`: black with a white edge, visible on every colour) where
  the regime-defining HBM solution is not an orbit of the equations (its one-period
  return residual above the map's ``orbit_threshold``, docs/model.md section 19);
* (b) the **rattle power** ``rattle_power_max`` (W, log scale; cells without impacts in
  the colour of "no impact" of panel (a), cells without a stable solution in its grey),
  hatched and crossed alike: where the HBM solution is not an orbit its
  impact velocities come from a time reconstruction that is not a motion, and its rattle
  power can lie orders of magnitude below the time integration's (benchmarks/README.md,
  rattle maps). Its title and colour bar name the method of the map (HBM, NS, or auto:
  HBM where one of its solutions is a motion, NS elsewhere); on an auto map the NS cells
  carry a dot.

On both: the paper's Section 5 thresholds (dashed: no impact; dotted: single solution, as
ratios, with their side) with a marker at w_bar = 0.9 where the paper states them, the
vertical line w_bar = 0.9, and the thresholds read off the map at every w_bar
(:func:`geardyn.driveline.maps.map_thresholds`: white line with black edge, no impact).
The legend has a key for every element drawn, built from the style it is drawn with, and
none for an element not drawn; a statement of the paper with nothing to draw (a threshold
"never" reached, or outside the map) is the legend's title.

:func:`save_map_figure` saves it like every figure of the report
(:func:`geardyn.pipeline.plotting.save_figure`: PNG, PDF, CSV of every plotted cell,
JSON settings) plus the map itself as NetCDF (``<name>.nc``) and the thresholds per
w_bar (``<name>_thresholds.csv``).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib import patheffects
from matplotlib.colors import ListedColormap, LogNorm
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from ..driveline import maps
from . import files, plotting

REGIME_COLORS = {"none": "#e9f2e3", "single": "#f2b53a", "double": "#c9302c",
                 "chaotic": "#6a3d9a", "no stable solution": "#9e9e9e"}
REGIME_LABELS = {"none": "no impact", "single": "single-sided impacts",
                 "double": "double-sided impacts"}
PAPER_COLOR = "tab:cyan"
# not an orbit: a filled cross, black with a white edge, so that it shows on the light
# and the dark cells alike (grey crosses vanished on the dark rattle-power cells)
NOT_ORBIT_CELL_STYLE = dict(ls="none", marker="X", ms=3.2, mfc="black", mec="white", mew=0.35)
NS_CELL_STYLE = dict(ls="none", marker="o", ms=2.4, mfc="white", mec="k", mew=0.4)
THRESHOLD_STYLE = dict(color="white", lw=1.0,
                       path_effects=[patheffects.Stroke(linewidth=2.4, foreground="k"),
                                     patheffects.Normal()])
PAPER_MARKER = dict(marker="o", ms=5, mec="k", mew=0.6)
SECOND_LABELS = {"wbar": plotting.WBAR_LABEL}


def _edges(c):
    c = np.asarray(c, float)
    if c.size == 1:
        d = 0.01 * max(abs(c[0]), 1.0)
        return np.array([c[0] - d, c[0] + d])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])


def _second(ds):
    return "wbar" if "wbar" in ds.dims else "ratio2"


def map_table(ds) -> pd.DataFrame:
    """Every plotted cell: ratio, value, the second coordinate, the map variables, and the
    method that gave the cell (``cell_method``: hbm or ns; a map of one method says it for
    every cell), which also tells a check of a fresh run what kind of number each is."""
    x = _second(ds)
    cols = ["map_regime", "map_category", "coexistence", "n_solutions", "n_stable",
            "impact_energy_max", "rattle_power_max"]
    df = ds[cols].transpose("ratio", x).to_dataframe().reset_index()
    df["cell_method"] = (ds["cell_method"].transpose("ratio", x).values.ravel()
                         if "cell_method" in ds else ds.attrs.get("method", "hbm"))
    return df[["ratio", "value", x] + cols + ["cell_method"]]


def map_figure(ds, paper=None, thresholds=None, title=None, figsize=(11.5, 5.0)):
    """The two-panel figure of a map Dataset (module docstring); returns (fig, data).

    ``paper``: the paper's thresholds (``{"side", "no_impact", "single_solution"}``,
    :func:`geardyn.pipeline.claims.paper_thresholds`); ``thresholds``: the DataFrame of
    :func:`geardyn.driveline.maps.map_thresholds` (None: computed on ``paper``'s side).
    """
    plotting.apply_style()
    x = _second(ds)
    xs, ys = ds[x].values, ds["ratio"].values
    xe, ye = _edges(xs), _edges(ys)
    parameter = ds.attrs.get("parameter", "")
    regime = ds["map_regime"].transpose("ratio", x).values
    category = ds["map_category"].transpose("ratio", x).values
    coex = ds["coexistence"].transpose("ratio", x).values == 1
    power = ds["rattle_power_max"].transpose("ratio", x).values
    names = list(REGIME_COLORS)
    shown = np.where(category == "chaotic", "chaotic", regime)
    code = np.full(shown.shape, np.nan)
    for k, name in enumerate(names):
        code[shown == name] = k
    fig, axes = plt.subplots(1, 2, figsize=figsize, sharey=True, constrained_layout=True)
    ax = axes[0]
    ax.pcolormesh(xe, ye, np.ma.masked_invalid(code), cmap=ListedColormap(list(
        REGIME_COLORS.values())), vmin=-0.5, vmax=len(names) - 0.5, shading="flat")
    notorbit = category == "not an orbit"
    method = {"hbm": "HBM", "ns": "NS", "auto": "auto: HBM motions, NS elsewhere"}.get(
        ds.attrs.get("method"), "")
    ax = axes[1]
    # the cells without a rattle power in the colours panel (a) gives them: no impact,
    # no stable solution (so that one legend key stands for both panels)
    blank = np.full(power.shape, np.nan)
    blank[np.isfinite(power) & (power <= 0)] = names.index("none")
    none_stable = ~np.isfinite(power) & (shown == "no stable solution")
    blank[none_stable] = names.index("no stable solution")
    ax.pcolormesh(xe, ye, np.ma.masked_invalid(blank), cmap=ListedColormap(list(
        REGIME_COLORS.values())), vmin=-0.5, vmax=len(names) - 0.5, shading="flat")
    pos = power[np.isfinite(power) & (power > 0)]
    if pos.size:
        vmax = float(pos.max())
        norm = LogNorm(vmin=max(float(pos.min()), vmax * 1e-4), vmax=vmax)
        pm = ax.pcolormesh(xe, ye, np.ma.masked_where(~(power > 0), power), norm=norm,
                           cmap="magma_r", shading="flat")
        over = {"ns": "the up- and down-sweep (NS)",
                "auto": "the motions (HBM) / sweeps (NS)"}.get(
            ds.attrs.get("method"), "the stable HBM solutions")
        fig.colorbar(pm, ax=ax, label=f"rattle power (W), max over {over}", shrink=0.9)
    else:
        ax.text(0.5, 0.5, "no impacts anywhere", transform=ax.transAxes, ha="center")
    if thresholds is None and paper is not None and x == "wbar":
        thresholds = maps.map_thresholds(ds, paper["side"])
    drawn = set(shown[np.isfinite(code)]) | {names[int(k)] for k in
                                             np.unique(blank[np.isfinite(blank)])}
    handles = [Patch(facecolor=REGIME_COLORS[n], edgecolor="0.5", lw=0.4,
                     label=REGIME_LABELS.get(n, n)) for n in names if n in drawn]
    if coex.any():
        handles.append(Patch(facecolor="none", edgecolor="k", hatch="////", lw=0.0,
                             label="coexisting solutions (HBM: >= 2 stable; NS: up/down differ)"))
    if notorbit.any():
        handles.append(Line2D([], [], label="HBM solution not an orbit (return residual > "
                                            f"{ds.attrs.get('orbit_threshold', '')}): not a "
                                            "motion's rattle power",
                              **NOT_ORBIT_CELL_STYLE))
    ns_cells = (ds["cell_method"].transpose("ratio", x).values == "ns"
                if "cell_method" in ds else np.zeros(regime.shape, bool))
    if ns_cells.any():
        handles.append(Line2D([], [], label="cell by time integration (NS): no quiet HBM "
                                            "motion there, or an impacting solution",
                              **NS_CELL_STYLE))
    X, Y = np.meshgrid(xs, ys)
    at09 = x == "wbar" and xs.min() <= 0.9 <= xs.max()
    paper_lines, notes = [], []
    if paper is not None:
        side = ">" if paper["side"] == "above" else "<"
        for key, ls, words in (("no_impact", "--", "no impact"),
                               ("single_solution", ":", "single solution")):
            v = paper.get(key)
            if isinstance(v, float) and ye[0] <= v <= ye[-1]:
                paper_lines.append((v, ls, f"paper (w_bar = 0.9): {words} for ratio {side} {v:g}"))
            else:
                notes.append(f"paper (w_bar = 0.9): {words} "
                             + (f"for ratio {side} {v:g} (outside the map)"
                                if isinstance(v, float) else f"{v}"))
    t = (np.where(thresholds["no_impact_status"] == "threshold",
                  thresholds["no_impact"].to_numpy(float), np.nan)
         if thresholds is not None and len(thresholds) else np.zeros(0))
    has_thresholds = bool(np.isfinite(t).any())
    for k, ax in enumerate(axes):
        if ns_cells.any():
            ax.plot(X[ns_cells], Y[ns_cells], zorder=4, **NS_CELL_STYLE)
        if notorbit.any():   # on both panels: such a cell's rattle power is not a motion's
            ax.plot(X[notorbit], Y[notorbit], zorder=4, gid=plotting.NOT_ORBIT_GID,
                    **NOT_ORBIT_CELL_STYLE)
        if coex.any():
            ax.pcolor(xe, ye, np.ma.masked_where(~coex, np.ones(coex.shape)), hatch="////",
                      facecolor="none", edgecolor="k", lw=0.0, alpha=0.6)
        if at09:
            ax.axvline(0.9, color="k", ls="-.", lw=0.8)
        for v, ls, _ in paper_lines:
            ax.axhline(v, color=PAPER_COLOR, ls=ls, lw=1.3)
            if at09:
                ax.plot([0.9], [v], ls="none", color=PAPER_COLOR, zorder=6, **PAPER_MARKER)
        if has_thresholds:
            ax.step(thresholds[x], t, where="mid", zorder=5, **THRESHOLD_STYLE)
        ax.set_xlabel(SECOND_LABELS.get(x, plotting.RATIO_LABELS.get(
            ds.attrs.get("parameter2", ""), x)))
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
        ax.grid(False)
        ax.set_title([f"(a) impact regime ({method})", f"(b) rattle power ({method})"][k],
                     fontsize=9)
    axes[0].set_ylabel(plotting.RATIO_LABELS.get(parameter, parameter))
    if at09:
        handles.append(Line2D([], [], color="k", ls="-.", lw=0.8,
                              label=r"$\bar\omega$ = 0.9 (the paper's Section 5)"))
    for v, ls, label in paper_lines:
        handles.append(Line2D([], [], color=PAPER_COLOR, ls=ls, lw=1.3, label=label,
                              **(PAPER_MARKER if at09 else {})))
    if has_thresholds:
        handles.append(Line2D([], [], label="no-impact threshold read off the map at each "
                                            "w_bar (where there is one)", **THRESHOLD_STYLE))
    fig.legend(handles=handles, loc="outside lower center", ncols=2, frameon=False,
               fontsize=7.5, title="; ".join(notes) or None, title_fontsize=7.5)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig, map_table(ds)


def save_map_figure(ds, out_dir, name, settings, paper=None, thresholds=None,
                    title=None) -> dict:
    """Save the map figure (PNG, PDF, CSV, JSON: :func:`plotting.save_figure`), the map
    (``<name>.nc``) and the thresholds per w_bar (``<name>_thresholds.csv``)."""
    out_dir = Path(out_dir)
    if thresholds is None and paper is not None and _second(ds) == "wbar":
        thresholds = maps.map_thresholds(ds, paper["side"])
    fig, data = map_figure(ds, paper, thresholds, title)
    paths = plotting.save_figure(fig, out_dir, name, data, settings, title)
    paths["nc"] = maps.save_map(ds, out_dir / f"{name}.nc")
    if thresholds is not None:
        paths["thresholds"] = files.atomic_write_csv(out_dir / f"{name}_thresholds.csv",
                                                     thresholds)
    return paths
