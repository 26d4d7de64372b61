"""One figure style for every figure of the paper, saved with its data and settings.

Layout of Figs. 3 and 5-15: three stacked panels (a) delta_4(t)(max), (b) delta_4(t)(mean),
(c) delta_4(t)(min) in mm (delta_4 = rho_u, Eq. 8) against omega_bar = omega/omega_n
(docs/model.md, section 11) or a parameter ratio, with the marginal lines of the backlash at
+-b/2 (+-0.05 mm; the paper draws them red, here in a colour no data series uses,
:data:`BACKLASH_COLOR`). Frequency responses are drawn along the continuation branch
(which folds back): stable parts with the caption's line key, unstable parts thin,
dashed *and* faded in the same colour (so that stability is not told by line style alone
where the series differ by style; the legend names the method of the verdict, Hill for HBM
solutions, Floquet for orbits found by shooting), and HBM points that are not orbits of the
equations (column ``orbit`` False: the one-period shooting check fails, docs/model.md section 19)
on a light band beneath them (:func:`mark_not_orbit`, the one marking of every HBM figure,
curves and bifurcation diagrams alike: crosses over the points hid the curves where they
are dense, Fig. 5). A series that coincides with another is said to in the
legend and drawn with sparse open markers, so both show. Bifurcation diagrams use "●" for
stable and a red "+" for unstable values (caption of Figs. 11-15); NS results use the
markers of Fig. 3 ("○" up-sweep, "+" down-sweep), and NS points whose motion is not
periodic (column ``motion``) are drawn with the marker of their series in the colour of
their kind, chaotic in :data:`MOTION_COLORS` ``["chaotic"]`` (a positive largest Lyapunov
exponent), each with its own legend key. True periodic orbits (``line(orbits=True)``) are
drawn above the HBM curves and dots they are read against (:data:`ZORDER`).

Every legend key is built from the style of the artists it stands for (the key of the thin
dashed unstable parts stands for every series colour and says so), and a key is added only
when its artists are drawn.

:func:`save_figure` writes ``<name>.png``, ``<name>.pdf``, ``<name>.csv`` (every plotted
number) and ``<name>.json`` (every setting that produced the figure, plus the geardyn
code version); the same JSON is embedded in the PNG (text chunk "Description") and the
PDF (info "Subject"). All files are written atomically (:mod:`geardyn.pipeline.files`).
"""
from __future__ import annotations

import io as _io
import json
from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.lines import Line2D

from ..engine.result import Result, frame
from . import files

PANELS = (("d4_max", r"(a) $\delta_4(t)_{(\max)}$ (mm)"),
          ("d4_mean", r"(b) $\delta_4(t)_{(\mathrm{mean})}$ (mm)"),
          ("d4_min", r"(c) $\delta_4(t)_{(\min)}$ (mm)"))
WBAR_LABEL = r"$\bar\omega = \omega/\omega_n$"
RATIO_LABELS = {
    "T_Du": r"$T_{Du}/T_{Dun}$",
    "zeta": r"$\zeta/\zeta_n$",
    "k_C4": r"$k_{C4}/k_{C4n}$",
    "I_f": r"$I_f/I_{fn}$",
    "I_ou": r"$I_{ou}/I_{oun}$",
}
NOMINAL_LABELS = {
    "T_Du": r"$T_{Dun}$",
    "zeta": r"$\zeta_n$",
    "k_C4": r"$k_{C4n}$",
    "I_f": r"$I_{fn}$",
    "I_ou": r"$I_{oun}$",
}
UNITS = {"T_Du": "N m", "zeta": "", "k_C4": "N m/rad", "I_f": r"kg m$^2$",
         "I_ou": r"kg m$^2$"}
SYMBOLS = {"T_Du": r"$T_{Du}$", "zeta": r"$\zeta$", "k_C4": r"$k_{C4}$", "I_f": r"$I_f$",
           "I_ou": r"$I_{ou}$", "case": "drag case"}
# caption keys in order of appearance: "—", "---", "·····", "- · - ·"
LINE_KEYS = ("-", "--", ":", "-.")
COLORS = ("black", "tab:blue", "tab:red", "tab:green", "tab:purple", "tab:brown")
BACKLASH_COLOR = "tab:olive"      # no data series uses it
MOTION_COLORS = {"chaotic": "tab:orange", "quasi-periodic": "tab:cyan",
                 "not settled": "tab:gray"}
# HBM points that are not orbits: a light band along the curve beneath every series (a
# disc where such a point stands alone)
NOT_ORBIT_STYLE = dict(ls="-", lw=7.0, marker="o", ms=7.0, mew=0.0, color="0.83",
                       solid_capstyle="round", solid_joinstyle="round")
NOT_ORBIT_LABEL = "HBM point that is not an orbit (shooting check)"
NOT_ORBIT_GID = "not an orbit"
# drawing order: the not-an-orbit band below everything (below the +-b/2 lines and the
# grid, so it hides nothing), the true orbits above the HBM series they are read against
ZORDER = {"not_orbit": 0.8, "backlash": 1.0, "unstable": 2.0, "hbm": 3.0,
          "hbm_unstable_marker": 3.5, "orbit": 4.5, "ns": 5.0, "coincides": 6.0}
UNSTABLE_LW = 0.8
UNSTABLE_ALPHA = 0.55
STABLE_LW = 1.5

STYLE = {
    "font.family": "serif",
    "font.size": 9,
    "axes.labelsize": 9,
    "legend.fontsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": STABLE_LW,
    "savefig.dpi": 200,
    "pdf.fonttype": 42,
}


def apply_style():
    """Set the shared rcParams (called by every figure constructor)."""
    matplotlib.rcParams.update(STYLE)


def mark_not_orbit(ax, x, y, run=None):
    """Mark HBM points that are not orbits of the equations on ``ax`` (:data:`NOT_ORBIT_STYLE`
    beneath every other artist, gid :data:`NOT_ORBIT_GID`): the one marking of every HBM
    figure, so that a reader learns it once; beneath, so that the curves stay readable.
    ``run``: a label per point; the band joins consecutive points of the same label only
    (one trace, one stretch of such points), so that it follows the curve."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if run is not None and x.size:
        cut = np.flatnonzero(np.asarray(run)[1:] != np.asarray(run)[:-1]) + 1
        x, y = np.insert(x, cut, np.nan), np.insert(y, cut, np.nan)
    return ax.plot(x, y, zorder=ZORDER["not_orbit"], gid=NOT_ORBIT_GID, **NOT_ORBIT_STYLE)


def _runs(mask):
    """(start, stop) index pairs of maximal runs of equal values in a boolean array."""
    mask = np.asarray(mask, dtype=bool)
    if mask.size == 0:
        return []
    edges = np.flatnonzero(np.diff(mask.astype(np.int8))) + 1
    starts = np.concatenate([[0], edges])
    stops = np.concatenate([edges, [mask.size]])
    return list(zip(starts, stops))


def stacked(traces) -> pd.DataFrame:
    """Several traces as one table for :meth:`PaperFigure.line`, numbered in column ``piece``
    (drawn trace by trace, and branch by branch where a trace holds several: the ``branch``
    column of :func:`geardyn.orbit_response`), results or tables."""
    parts, n = [], 0
    for t in traces:
        t = frame(t).copy()
        if "branch" in t.columns and len(t):
            b = t["branch"].to_numpy(int)
            new = np.r_[True, b[1:] != b[:-1]]
            parts.append(t.assign(piece=n + np.cumsum(new) - 1))
            n += int(new.sum())
        else:
            parts.append(t.assign(piece=n))
            n += 1
    return pd.concat(parts, ignore_index=True)


class PaperFigure:
    """Three stacked panels (max, mean, min of delta_4 in mm) in the paper's layout.

    ``b`` is the backlash in metres (``params.b``); ``xlabel`` is :data:`WBAR_LABEL` or
    a ratio label from :data:`RATIO_LABELS`. Add series with :meth:`line`,
    :meth:`points` and :meth:`bifurcation`, then :meth:`save`.
    """

    def __init__(self, name: str, xlabel: str = WBAR_LABEL, b: float = 1e-4,
                 title: str | None = None, xlim=None, figsize=(6.0, 8.4)):
        apply_style()
        self.name = name
        self.title = title
        self.b_mm = float(b) * 1e3
        self.fig, self.axes = plt.subplots(3, 1, sharex=True, figsize=figsize,
                                           constrained_layout=True)
        self._series: list[pd.DataFrame] = []
        self._handles: list = []
        self._tag_rows: dict = {}           # vlines' tag -> its row above the top panel
        self._unstable_by = set()       # the methods of the drawn "unstable" verdicts
        self._not_orbit_drawn = False
        self._n_lines = 0
        for ax, (_, ylabel) in zip(self.axes, PANELS):
            ax.set_ylabel(ylabel)
            for s in (+1, -1):
                ax.axhline(0.5 * s * self.b_mm, color=BACKLASH_COLOR, lw=0.8,
                           zorder=ZORDER["backlash"])
        self.axes[-1].set_xlabel(xlabel)
        if xlim is not None:
            self.axes[-1].set_xlim(*xlim)
        if title:
            self.fig.suptitle(title, fontsize=9, wrap=True)   # a long title in two lines
        self._handles.append(Line2D([], [], color=BACKLASH_COLOR, lw=0.8,
                                    label=rf"$\pm b/2$ ($\pm${0.5 * self.b_mm:g} mm)"))

    # ------------------------------------------------------------------------ series
    def _record(self, df, label, kind, x):
        cols = [c for c in (x, "d4_max", "d4_mean", "d4_min", "stable", "regime", "branch",
                            "piece", "converged", "motion", "lyapunov", "orbit",
                            "return_residual", "jump", "fold", "pd") if c in df.columns]
        d = df[cols].copy()
        d = d.rename(columns={x: "x"})
        d.insert(0, "x_name", x)
        d.insert(0, "kind", kind)
        d.insert(0, "series", label)
        self._series.append(d.reset_index(drop=True))

    def _not_orbits(self, df, xs):
        """:func:`mark_not_orbit` at the rows with ``orbit == False`` (None: not checked),
        the band unbroken along consecutive such rows of one trace (``piece``, ``branch``)."""
        if "orbit" not in df.columns:
            return
        bad = (df["orbit"] == False).to_numpy(bool)        # noqa: E712 (None: unchecked)
        if bad.any():
            run = np.cumsum(np.r_[True, ~bad[1:] | ~bad[:-1]])
            for col in ("piece", "branch"):
                if col in df.columns:
                    v = df[col].to_numpy()
                    run = run + np.cumsum(np.r_[False, v[1:] != v[:-1]]) * len(df)
            for ax, (col, _) in zip(self.axes, PANELS):
                mark_not_orbit(ax, xs[bad], df[col].to_numpy(float)[bad], run[bad])
            self._not_orbit_drawn = True

    def line(self, df: pd.DataFrame, label: str, x: str = "wbar", ls: str = "-",
             color: str | None = None, stable: str = "stable", coincides: str | None = None,
             stability: str = "Hill", orbits: bool = False):
        """A response curve in the row order of ``df`` (branch order: folds allowed).

        Stable parts get line key ``ls``; unstable parts (``df[stable] == False``) are thin,
        dashed and faded in the same colour; ``stability`` names the method of the verdicts
        in the legend ("Hill": HBM exponents, "Floquet": multipliers of orbits by shooting).
        Without a ``stable`` column everything is solid. Rows with ``orbit == False`` are
        marked by :func:`mark_not_orbit`. ``orbits``: the curve is of true periodic orbits
        (shooting), drawn above the HBM series it is compared with. With
        ``coincides`` (the label of a series drawn before) the legend says so and the
        curve is drawn with sparse open markers on top.
        """
        df = frame(df)
        if stability not in ("Hill", "Floquet"):
            raise ValueError(f"stability: must be 'Hill' or 'Floquet', got {stability!r}")
        if color is None:
            color = COLORS[self._n_lines % len(COLORS)]
        self._n_lines += 1
        z_stable, z_unstable = ((ZORDER["orbit"], ZORDER["orbit"]) if orbits
                                else (ZORDER["hbm"], ZORDER["unstable"]))
        xs = df[x].to_numpy(float)
        st = df[stable].to_numpy(bool) if stable in df.columns else np.ones(len(df), bool)
        # a table that joins several traces (column "piece") is drawn trace by trace
        pieces = df["piece"].to_numpy() if "piece" in df.columns else np.zeros(len(df))
        runs = []
        new_piece = np.r_[False, pieces[1:] != pieces[:-1]] if len(df) else np.zeros(0, bool)
        for pa, pz in _runs(new_piece.cumsum() % 2 == 1):
            runs += [(pa + a, pa + z, pz) for a, z in _runs(st[pa:pz])]
        stable_kw = dict(ls=ls, color=color, lw=STABLE_LW)
        unstable_kw = dict(ls=(0, (3, 2)), color=color, lw=UNSTABLE_LW, alpha=UNSTABLE_ALPHA)
        for ax, (col, _) in zip(self.axes, PANELS):
            y = df[col].to_numpy(float)
            for a, z, end in runs:
                # extend each run by one point (within its trace) so consecutive runs join up
                sl = slice(a, min(z + 1, end))
                if st[a]:
                    ax.plot(xs[sl], y[sl], zorder=z_stable, **stable_kw)
                else:
                    ax.plot(xs[sl], y[sl], zorder=z_unstable, **unstable_kw)
                    self._unstable_by.add(stability)
        self._not_orbits(df, xs)
        # the key of the style drawn: the stable one, or the unstable one if nothing is stable
        key = stable_kw if st.any() or not len(df) else unstable_kw
        if coincides is not None:
            every = max(1, len(df) // 25)
            marks = dict(ls="none", marker="o", ms=4.0, mfc="none", mew=0.8, color=color)
            for ax, (col, _) in zip(self.axes, PANELS):
                ax.plot(xs[::every], df[col].to_numpy(float)[::every],
                        zorder=ZORDER["coincides"], **marks)
            label = f"{label} (coincides with {coincides})"
            key = dict(key, **{k: v for k, v in marks.items() if k != "ls"})
        self._handles.append(Line2D([], [], label=label, **key))
        self._record(df, label, "line", x)
        return self

    def points(self, df: pd.DataFrame, label: str, x: str = "wbar", marker: str = "o",
               color: str = "black", size: float = 4.0):
        """Markers, e.g. NS results: ``"o"`` (open circle) up-sweep, ``"+"`` down-sweep.

        Points whose ``motion`` is not "periodic" keep the marker of the series, filled in
        the colour of their kind (:data:`MOTION_COLORS`), each kind with its own legend key."""
        df = frame(df)
        open_marker = marker in ("o", "s", "^", "D")
        kw = dict(ls="none", marker=marker, ms=size, color=color, mew=0.9)
        if open_marker:
            kw["mfc"] = "none"
        motion = (df["motion"].to_numpy(object) if "motion" in df.columns
                  else np.full(len(df), "periodic", object))
        xs = df[x].to_numpy(float)
        kinds = [("periodic", kw, label)] + [
            (kind, dict(kw, color=c, mfc=c),
             f"{label}: {kind}" + (r" ($\lambda_1 > 0$)" if kind == "chaotic" else ""))
            for kind, c in MOTION_COLORS.items()]
        for kind, style, key in kinds:
            sel = motion == kind
            if not sel.any():
                continue
            for ax, (col, _) in zip(self.axes, PANELS):
                ax.plot(xs[sel], df[col].to_numpy(float)[sel], zorder=ZORDER["ns"], **style)
            self._handles.append(Line2D([], [], label=key, **style))
        self._record(df, label, "points", x)
        return self

    def bifurcation(self, df: pd.DataFrame, x: str = "ratio", stable: str = "stable",
                    label: str = "", size: float = 3.0):
        """Bifurcation diagram: "●" stable, red "+" unstable (Figs. 11-15); rows with
        ``orbit == False`` marked by :func:`mark_not_orbit` as on every HBM curve."""
        by = str(getattr(df, "stability", "hill") if isinstance(df, Result)
                 else "hill").capitalize()
        df = frame(df)
        st = df[stable].to_numpy(bool)
        pre = f"{label}: " if label else "HBM "
        styles = ((st, dict(ls="none", marker="o", ms=size, color="black"), ZORDER["hbm"],
                   f"{pre}stable value ({by})"),
                  (~st, dict(ls="none", marker="+", ms=size + 2, color="red", mew=0.9),
                   ZORDER["hbm_unstable_marker"], f"{pre}unstable value ({by})"))
        xs = df[x].to_numpy(float)
        for sel, style, z, key in styles:
            if not sel.any():
                continue
            for ax, (col, _) in zip(self.axes, PANELS):
                ax.plot(xs[sel], df[col].to_numpy(float)[sel], zorder=z, **style)
            self._handles.append(Line2D([], [], label=key, **style))
        self._not_orbits(df, xs)
        self._record(df, label or "bifurcation", "bifurcation", x)
        return self

    def vlines(self, xs, label: str, ls=(0, (1, 2)), color: str = "0.45", tag: str = ""):
        """Vertical lines at ``xs`` on every panel (e.g. the jumps of a sweep), with one legend
        key ``label`` that names what they mark (labels written into the panels ran over the
        curves). ``tag``: a short name written above the top panel at each line and in
        front of its legend key, so that lines of several sources are told apart without
        their colours (one row of tags per source, above the frame, clear of the curves)."""
        kw = dict(color=color, lw=0.7, ls=ls)
        for ax in self.axes:
            for x in xs:
                ax.axvline(x, zorder=ZORDER["backlash"], **kw)
        if tag and len(xs):
            row = self._tag_rows.setdefault(tag, len(self._tag_rows))
            top = self.axes[0]
            lo, hi = top.get_xlim()
            placed = [t.get_position()[0] for t in top.texts if t.get_text() == tag]
            for x in xs:
                if any(abs(x - p) < 0.04 * (hi - lo) for p in placed):
                    continue          # one tag for a source's lines closer than it is wide
                placed.append(x)
                top.text(x, 1.02 + 0.09 * row, tag, transform=top.get_xaxis_transform(),
                         ha="center", va="bottom", fontsize=6.5, color=color, clip_on=False)
        if len(xs):
            self._handles.append(Line2D([], [], label=f"[{tag}] {label}" if tag else label,
                                        **kw))
        return self

    # -------------------------------------------------------------------------- output
    @property
    def data(self) -> pd.DataFrame:
        """Every plotted number, one row per point, with a ``series`` column."""
        return pd.concat(self._series, ignore_index=True) if self._series else pd.DataFrame()

    def _limits(self):
        """y-limits from the plotted data: panels (a) and (b) include +b/2 (the drive
        flank every response starts from), panel (c) both +-b/2 (where the impact regime
        is read); 6 % margins. Small excursions beyond b/2 stay visible this way."""
        data = self.data
        if data.empty:
            return
        for k, (ax, (col, _)) in enumerate(zip(self.axes, PANELS)):
            y = data[col].to_numpy(float)
            y = y[np.isfinite(y)]
            if y.size == 0:
                continue
            marks = [0.5 * self.b_mm] + ([-0.5 * self.b_mm] if k == len(PANELS) - 1 else [])
            lo, hi = min(y.min(), *marks), max(y.max(), *marks)
            pad = 0.06 * (hi - lo) if hi > lo else 0.1 * self.b_mm
            ax.set_ylim(lo - pad, hi + 2 * pad)        # headroom above the data

    def finish(self):
        self._limits()
        handles = list(self._handles)
        if self._unstable_by:
            by = " or ".join(m for m in ("Hill", "Floquet") if m in self._unstable_by)
            handles.append(Line2D([], [], ls=(0, (3, 2)), color="gray", lw=UNSTABLE_LW,
                                  alpha=UNSTABLE_ALPHA,
                                  label=f"unstable ({by}): thin dashed, in the curve's colour"))
        if self._not_orbit_drawn:
            handles.append(Line2D([], [], label=NOT_ORBIT_LABEL, **NOT_ORBIT_STYLE))
        # below the panels (keys as in the captions), so that no curve is hidden
        longest = max((len(h.get_label()) for h in handles), default=0)
        self.fig.legend(handles=handles, loc="outside lower center",
                        ncols=2 if longest <= 40 else 1, frameon=False)
        return self.fig

    def save(self, out_dir, settings: dict) -> dict:
        """PNG, PDF, CSV and JSON of this figure into ``out_dir`` (see :func:`save_figure`)."""
        self.finish()
        return save_figure(self.fig, out_dir, self.name, self.data, settings, self.title)


def time_history_figure(panels, b: float = 1e-4, hbm_markers: int = 48):
    """Fig. 4 layout: one panel per dict of ``panels`` (keys ``title``, ``t`` in s, ``ns``
    and ``hbm`` delta_4 in mm on the same samples), NS as a line (—), HBM as open circles
    (○, about ``hbm_markers`` per panel), the +b/2 line (and -b/2 when delta_4 goes
    below zero) within the y-limits. Returns (figure, data DataFrame).
    """
    apply_style()
    b_mm = float(b) * 1e3
    fig, axes = plt.subplots(len(panels), 1, figsize=(6.0, 2.8 * len(panels)),
                             constrained_layout=True, squeeze=False)
    rows = []
    for ax, p in zip(axes[:, 0], panels):
        t = np.asarray(p["t"], float)
        ns, hb = np.asarray(p["ns"], float), np.asarray(p["hbm"], float)
        if not (t.shape == ns.shape == hb.shape):
            raise ValueError(f"panels: t, ns and hbm must have the same length, got "
                             f"{t.shape}, {ns.shape}, {hb.shape}")
        ax.plot(t, ns, "-", color="black", lw=1.0, label="NS", zorder=3)
        every = max(1, len(t) // hbm_markers)
        ax.plot(t[::every], hb[::every], "o", mfc="none", color="black", ms=4, mew=0.9,
                label="HBM", zorder=4)
        for s in (+1, -1):
            ax.axhline(0.5 * s * b_mm, color=BACKLASH_COLOR, lw=0.8, zorder=1)
        ax.set_title(p.get("title", ""), fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(r"$\delta_4(t)$ (mm)")
        ax.set_xlim(t[0], t[-1])
        # y-limits: the data and the drive flank +b/2; -b/2 only when delta_4 goes below 0
        y = np.concatenate([ns, hb])
        y = y[np.isfinite(y)]
        if y.size:
            marks = [0.5 * b_mm] + ([-0.5 * b_mm] if y.min() < 0 else [])
            lo, hi = min(y.min(), *marks), max(y.max(), *marks)
            pad = 0.08 * (hi - lo) if hi > lo else 0.1 * b_mm
            ax.set_ylim(lo - pad, hi + pad)
        ax.legend(loc="upper right", framealpha=0.85)
        rows.append(pd.DataFrame({"panel": p.get("title", ""), "t (s)": t, "NS d4 (mm)": ns,
                                  "HBM d4 (mm)": hb}))
    return fig, pd.concat(rows, ignore_index=True)


def figure_metadata(name: str, settings: dict, title: str | None = None,
                    data_columns=None) -> dict:
    """The metadata record of a figure: name, title, geardyn code version, settings (no
    date: a figure redrawn from unchanged results is the same file)."""
    from .._version import __version__
    return {
        "figure": name,
        "title": title,
        "geardyn_version": __version__,
        "code_version": files.code_version(),
        "data_columns": list(data_columns) if data_columns is not None else None,
        "settings": files.to_jsonable(settings),
    }


def save_figure(fig, out_dir, name: str, data: pd.DataFrame, settings: dict,
                title: str | None = None) -> dict:
    """Save ``fig`` as PNG + PDF, ``data`` as CSV, the settings as JSON, all atomically.

    The JSON metadata (see :func:`figure_metadata`) is also embedded in the PNG ("Description"
    text chunk) and the PDF (document info "Subject"). Returns name -> path.
    """
    if not isinstance(settings, dict) or not settings:
        raise ValueError("settings: a non-empty dict of every parameter that produced the "
                         f"figure {name!r} is required")
    out_dir = Path(out_dir)
    meta = figure_metadata(name, settings, title,
                           data.columns if isinstance(data, pd.DataFrame) else None)
    text = json.dumps(meta, sort_keys=True, allow_nan=False)
    paths = {}
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", metadata={"Title": title or name, "Description": text,
                                             "Software": "geardyn"})
    paths["png"] = files.atomic_write_bytes(out_dir / f"{name}.png", buf.getvalue())
    buf = _io.BytesIO()
    fig.savefig(buf, format="pdf", metadata={"Title": title or name, "Subject": text,
                                             "Creator": "geardyn", "CreationDate": None,
                                             "Keywords": f"code_version={meta['code_version']}"})
    paths["pdf"] = files.atomic_write_bytes(out_dir / f"{name}.pdf", buf.getvalue())
    paths["csv"] = files.atomic_write_csv(out_dir / f"{name}.csv", data)
    paths["json"] = files.atomic_write_json(out_dir / f"{name}.json", meta)
    return paths


def read_png_metadata(path) -> dict:
    """The figure metadata embedded in a PNG written by :func:`save_figure`."""
    from PIL import Image
    with Image.open(path) as im:
        return json.loads(im.text["Description"])


def series_settings(params, **options) -> dict:
    """Settings of one computed series: every parameter value plus the solver options."""
    return {"parameters": params.as_dict(), "options": options}
