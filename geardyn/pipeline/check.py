"""A fresh run's outputs against the committed ones, quantity by quantity, each within the
tolerance of its kind (``python reproduce.py --check``).

Why tolerances and not bytes: a periodic motion found by time integration (NS) is the same
orbit on every machine only to the integration's tolerance, and a chaotic motion is not
reproducible at all, only its statistics are (its max, mean and min of delta_4 over the
last periods, its Lyapunov exponent within its standard error); another CPU or libm
changes the rounding, so the trajectory, a sweep's later points, the row count of an
adaptive trace. HBM values, on the other hand, come from a converged Newton on a
deterministic algorithm and agree to far below the printed digits. A check that compares
bytes fails on every machine but the one that made the files; a check that compares
nothing says nothing. So every quantity is compared within the tolerance of its kind,
declared once here (:data:`TOLERANCES`), and the table says what agrees, what moved within
its tolerance and what moved beyond it.

A numeric quantity a (committed) against b (fresh) agrees within kind k when
``|a - b| <= rel_k * scale``: ``scale`` is the largest magnitude of the same column over
the same series in the committed file (a value near zero is not judged relative to
itself), or |a| for a single number. Text, flags, categories and claim statuses are
compared for equality. Rows of a traced branch whose row counts differ (adaptive steps)
are compared as curves: the largest distance of each point of one to the polyline of the
other, in coordinates scaled as above (symmetric). Wall times, their ratios, versions and
the interpreter are machine facts: listed as *not compared*. Figures (PNG, PDF), the
executed notebooks and REPORT.md are drawn or written from the compared data and claims.
"""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import tarfile
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd


@dataclasses.dataclass(frozen=True)
class Tolerance:
    """Relative tolerance of a kind of quantity (of its scale); ``None``: not compared."""

    rel: float | None
    why: str


# One place for every tolerance. The numbers follow from how each kind is computed:
TOLERANCES = {
    "exact": Tolerance(0.0, "text, flags, categories, counts and claim statuses: equal"),
    "hbm": Tolerance(1e-6, "HBM and located HBM events: a converged Newton (residual "
                     "<= 1e-10) on a deterministic algorithm; 1e-6 of the scale is far "
                     "above its rounding and far below a plotted difference"),
    "orbit": Tolerance(1e-4, "true periodic orbits (shooting): Newton on the return map of "
                       "an adaptive integration (tolerance 1e-5, residual <= 1e-8); the "
                       "adaptive trace's points differ, the curve does not"),
    "ns": Tolerance(2e-3, "NS of a periodic motion: steady once the scaled Poincare "
                    "distance is below ss_tol = 100 tol = 1e-3 (geardyn.engine.steady); "
                    "2e-3 of the scale covers two such states"),
    "chaotic": Tolerance(0.1, "statistics of a motion that may be chaotic (NS over its last "
                         "periods: max, mean and min of delta_4, rattle power to a 95 % "
                         "interval of 5 %): 10 % of the scale; a Lyapunov exponent "
                         "within 3 standard errors where they are given"),
    "located": Tolerance(2e-3, "an NS jump located by bisection (bracket 1e-4 in omega_bar) "
                         "or a threshold on an NS motion: 2e-3 of the value"),
    "timing": Tolerance(None, "wall times and their ratios: facts of the machine and its "
                        "load"),
    "provenance": Tolerance(None, "code version, package version, interpreter: facts of "
                            "the checkout and the installation"),
    "narrative": Tolerance(None, "notes and messages in words (their numbers are compared "
                           "where they are data)"),
}

# Claims whose value comes from NS or shooting (everything else is HBM). Pre-registered here
# with the claims table's measured_by text as the reason (geardyn/pipeline/data/claims.csv).
CLAIM_KINDS = {
    "fig03_ns_agreement": "chaotic",     # NS at 51 frequencies, chaotic ones included
    "fig03_ns_jump": "located",          # NS sweep, jump located by bisection
    "fig04_time_agreement": "chaotic",   # NS time histories at 0.93
    "fig04_coexistence": "chaotic",
    "fig04_superharmonics": "chaotic",
    "timing_speedup": "timing",          # a wall-time ratio
}
# the "physical" values beside the claims: by their source
PHYSICAL_KINDS = (("bisection", "located"), ("shooting", "orbit"), ("true", "orbit"),
                  ("NS", "chaotic"))
# sub-trees of the claims files and figure settings that are machine facts or words
JSON_KINDS = {"code_version": "provenance", "pipeline_version": "provenance",
              "geardyn_version": "provenance", "python": "provenance", "cache": "timing",
              "timing": "timing", "seconds": "timing", "notes": "narrative",
              "message": "narrative", "beyond_the_paper": "chaotic",
              "true_orbits": "orbit", "cross_check": "chaotic", "ns_scan": "chaotic",
              "computed": "timing", "created": "timing", "stop_reasons": "narrative",
              "stop_reason": "narrative", "reason": "narrative",
              "markdown": "narrative"}     # a table rendered as text (its data: the outputs)
JSON_FILE_KINDS = {"timing.json": "timing"}     # whole files of machine facts
NOT_COMPARED_SUFFIXES = {".png": "figure drawn from the compared data",
                         ".pdf": "figure drawn from the compared data",
                         ".ipynb": "executed notebook (its numbers are the compared data)",
                         ".md": "written from the compared claims and tables"}
GROUP_COLUMNS = ("series", "kind", "branch", "piece", "panel", "start")
CSV_KINDS = {"message": "narrative", "lyapunov_stderr": "chaotic", "periods": "chaotic"}
OUTCOMES = ("equal", "within", "beyond")


@dataclasses.dataclass
class FileCheck:
    """What one file's comparison found: counts per (kind, outcome), the quantities beyond
    their tolerance (up to ``keep``), notes."""

    file: str
    counts: dict = dataclasses.field(default_factory=dict)
    beyond: list = dataclasses.field(default_factory=list)
    worst: dict = dataclasses.field(default_factory=dict)   # kind -> largest |a-b|/scale
    notes: list = dataclasses.field(default_factory=list)
    keep: int = 5

    def add(self, kind: str, outcome: str, where: str = "", ref=None, new=None,
            ratio: float = 0.0) -> None:
        self.counts[(kind, outcome)] = self.counts.get((kind, outcome), 0) + 1
        if outcome in ("within", "beyond") and np.isfinite(ratio):
            self.worst[kind] = max(self.worst.get(kind, 0.0), float(ratio))
        if outcome == "beyond" and len(self.beyond) < self.keep:
            self.beyond.append(f"{where}: {_short(ref)} -> {_short(new)} ({kind})")

    def n(self, outcome: str) -> int:
        return sum(v for (k, o), v in self.counts.items() if o == outcome)


def _named_kind(name: str, table: dict) -> str | None:
    """The kind a key or column name sets: from ``table``, or timing for any name that
    holds seconds (``seconds``, ``compute_seconds``, ``hbm_seconds`` ...)."""
    kind = table.get(name)
    if kind is None and "seconds" in name:
        kind = "timing"
    return kind


def _short(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    s = str(v)
    return s if len(s) <= 40 else s[:37] + "..."


# ------------------------------------------------------------------------ single values
def _is_num(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def compare_value(fc: FileCheck, kind: str, where: str, a, b, scale: float | None = None,
                  stderr: float | None = None) -> None:
    """One quantity: equal, within its kind's tolerance or beyond (added to ``fc``)."""
    tol = TOLERANCES[kind].rel
    if tol is None:
        fc.add(kind, "not compared")
        return
    if _is_num(a) and _is_num(b):
        a, b = float(a), float(b)
        if a == b or (math.isnan(a) and math.isnan(b)):
            fc.add(kind, "equal")
            return
        if math.isnan(a) or math.isnan(b):
            fc.add(kind, "beyond", where, a, b, math.inf)
            return
        s = abs(a) if scale is None or not scale > 0 else float(scale)
        allowed = tol * s if s > 0 else 0.0
        if stderr is not None and np.isfinite(stderr):
            allowed = max(allowed, 3.0 * stderr)
        ratio = abs(a - b) / s if s > 0 else math.inf
        fc.add(kind, "within" if abs(a - b) <= allowed else "beyond", where, a, b, ratio)
        return
    same = (a == b) or (_missing(a) and _missing(b))
    if not same and kind != "exact" and _is_num(a) != _is_num(b):
        fc.add(kind, "beyond", where, a, b, math.inf)
        return
    fc.add("exact" if not _is_num(a) else kind, "equal" if same else "beyond", where, a, b,
           0.0 if same else math.inf)


def _missing(v) -> bool:
    return v is None or (isinstance(v, float) and math.isnan(v))


# ------------------------------------------------------------------------------- JSON
def _claim_kind(cid: str) -> str:
    return CLAIM_KINDS.get(cid, "hbm")


def _physical_kind(source: str) -> str:
    for word, kind in PHYSICAL_KINDS:
        if word in (source or ""):
            return kind
    return "chaotic"


def compare_json(fc: FileCheck, a, b, kind: str = "exact", where: str = "",
                 number_kind: str = "hbm") -> None:
    """Recursive comparison; keys of :data:`JSON_KINDS` set the kind of their sub-tree, a
    claim (a dict with ``id`` and ``measured``) sets it from :data:`CLAIM_KINDS`."""
    if isinstance(a, dict) and isinstance(b, dict):
        if "id" in a and "measured" in a:                       # a claim
            number_kind = _claim_kind(str(a["id"]))
        if "source" in a and "measured" in a and "id" not in a:  # a physical / floquet value
            src = str(a.get("source"))
            number_kind = "hbm" if "Floquet" in src or "HBM" in src else _physical_kind(src)
        for k in sorted(set(a) | set(b)):
            w = f"{where}.{k}" if where else str(k)
            sub = _named_kind(str(k), JSON_KINDS)
            nk = number_kind if sub is None else sub
            if k not in a or k not in b:
                if TOLERANCES[nk].rel is None:
                    fc.add(nk, "not compared")
                else:
                    fc.add("exact", "beyond", w, "(absent)" if k not in a else "present",
                           "(absent)" if k not in b else "present", math.inf)
                continue
            compare_json(fc, a[k], b[k], kind, w, nk)
        return
    if isinstance(a, list) and isinstance(b, list):
        if TOLERANCES[number_kind].rel is None:
            fc.add(number_kind, "not compared")
            return
        if len(a) != len(b):
            if all(_is_num(x) for x in a + b) and a and b:
                _compare_curve(fc, number_kind, where, np.arange(len(a)) / max(len(a) - 1, 1),
                               np.asarray(a, float), np.arange(len(b)) / max(len(b) - 1, 1),
                               np.asarray(b, float))
            else:
                fc.add(number_kind if number_kind != "hbm" else "exact", "beyond", where,
                       f"{len(a)} items", f"{len(b)} items", math.inf)
            return
        nums = [x for x in a if _is_num(x)]
        scale = max((abs(float(x)) for x in nums), default=None)
        ids = [x.get("id") if isinstance(x, dict) else None for x in a]
        for i, (x, y) in enumerate(zip(a, b)):
            w = f"{where}[{ids[i]}]" if ids[i] else f"{where}[{i}]"
            if _is_num(x) and _is_num(y):
                compare_value(fc, number_kind, w, x, y, scale)
            else:
                compare_json(fc, x, y, kind, w, number_kind)
        return
    if _is_num(a) and _is_num(b):
        compare_value(fc, number_kind, where, a, b)
    elif TOLERANCES[number_kind].rel is None:
        fc.add(number_kind, "not compared")
    else:
        compare_value(fc, "exact", where, a, b)


# -------------------------------------------------------------------------------- CSV
def _row_kinds(df: pd.DataFrame) -> np.ndarray:
    """The kind of each row's numbers: chaotic / ns by the NS motion it records, orbit for
    the true periodic orbits, hbm otherwise; a map's cells by the method that gave them
    (``cell_method``: an NS cell's rattle power is a statistic to its interval)."""
    n = len(df)
    kinds = np.full(n, "hbm", dtype=object)
    series = df["series"].astype(str) if "series" in df else pd.Series([""] * n)
    motion = df["motion"].astype(str) if "motion" in df else pd.Series([""] * n)
    ns = series.str.startswith("NS").to_numpy() | motion.isin(["periodic", "chaotic"]).to_numpy()
    kinds[ns] = "ns"
    orbit = series.str.contains("true periodic orbits").to_numpy()
    kinds[orbit] = "orbit"
    if "ns_d4_max" in df:                                     # cross-check / scan tables
        kinds[:] = "ns"
    chaotic = motion.isin(["chaotic"]).to_numpy() | ~df.get(
        "converged", pd.Series([True] * n)).fillna(True).astype(bool).to_numpy()
    kinds[chaotic & (kinds == "ns")] = "chaotic"
    if "cell_method" in df:                                   # a map: NS cells
        kinds[(df["cell_method"] == "ns").to_numpy()] = "chaotic"
    return kinds


def _scale(values: np.ndarray) -> float:
    v = np.abs(values[np.isfinite(values)])
    return float(v.max()) if v.size else 0.0


def _compare_curve(fc, kind, where, xa, ya, xb, yb) -> None:
    """Two traces of one branch with different point sets: the symmetric largest distance of
    a point of one to the polyline of the other, coordinates scaled by the committed
    trace's x range and y scale."""
    ok_a, ok_b = np.isfinite(xa) & np.isfinite(ya), np.isfinite(xb) & np.isfinite(yb)
    xa, ya, xb, yb = xa[ok_a], ya[ok_a], xb[ok_b], yb[ok_b]
    if not xa.size or not xb.size:
        fc.add(kind, "equal" if xa.size == xb.size else "beyond", where, xa.size, xb.size,
               0.0 if xa.size == xb.size else math.inf)
        return
    sx = float(np.ptp(xa)) or 1.0
    sy = _scale(ya) or 1.0
    pa = np.column_stack([xa / sx, ya / sy])
    pb = np.column_stack([xb / sx, yb / sy])
    d = max(_to_polyline(pa, pb), _to_polyline(pb, pa))
    tol = TOLERANCES[kind].rel
    fc.add(kind, "within" if d <= tol else "beyond", where + " (as a curve)",
           f"{len(xa)} points", f"{len(xb)} points, distance {d:.2g}", d)


def _to_polyline(p: np.ndarray, q: np.ndarray) -> float:
    """Largest distance from a point of p to the polyline through q (in order)."""
    if len(q) == 1:
        return float(np.max(np.hypot(*(p - q[0]).T)))
    a, b = q[:-1], q[1:]
    ab = b - a
    L2 = np.maximum((ab ** 2).sum(1), 1e-300)
    best = np.full(len(p), np.inf)
    for i in range(0, len(p), 256):                # chunks: memory len(p) x len(q)
        pp = p[i:i + 256, None, :]
        t = np.clip(((pp - a) * ab).sum(-1) / L2, 0.0, 1.0)
        d = np.hypot(*(pp - (a + t[..., None] * ab)).transpose(2, 0, 1))
        best[i:i + 256] = d.min(1)
    return float(best.max())


def compare_csv(fc: FileCheck, ra: pd.DataFrame, rb: pd.DataFrame) -> None:
    """Series by series (the group columns present); rows element-wise when both have the
    same rows, else each numeric column as a curve over ``x``; time histories (a ``t (s)``
    column) by their statistics per panel."""
    if list(ra.columns) != list(rb.columns):
        gone = [c for c in ra.columns if c not in rb.columns]
        added = [c for c in rb.columns if c not in ra.columns]
        fc.add("exact", "beyond", "columns", f"without {added}" if added else "in another order",
               f"without {gone}" if gone else "(reordered)" if not added else "", math.inf)
        return
    if "t (s)" in ra:
        return _compare_histories(fc, ra, rb)
    keys = [c for c in GROUP_COLUMNS if c in ra]
    ka, kb = _row_kinds(ra), _row_kinds(rb)
    ra, rb = ra.copy(), rb.copy()
    for c in keys:                       # group labels as text: NaN as "", 1.0 as "1"
        ra[c], rb[c] = ra[c].map(_label), rb[c].map(_label)
    ga = dict(tuple(ra.assign(_k=ka).groupby(keys, dropna=False, sort=False))) if keys \
        else {(): ra.assign(_k=ka)}
    gb = dict(tuple(rb.assign(_k=kb).groupby(keys, dropna=False, sort=False))) if keys \
        else {(): rb.assign(_k=kb)}
    for g in list(ga) + [g for g in gb if g not in ga]:
        name = " / ".join(x for x in (g if isinstance(g, tuple) else (g,)) if x) or "rows"
        if g not in ga or g not in gb:
            fc.add("exact", "beyond", name, "present" if g in ga else "(absent)",
                   "present" if g in gb else "(absent)", math.inf)
            continue
        a, b = ga[g].reset_index(drop=True), gb[g].reset_index(drop=True)
        same_rows = len(a) == len(b) and ("x" not in a or np.allclose(
            a["x"].to_numpy(float), b["x"].to_numpy(float), rtol=0, atol=1e-9, equal_nan=True))
        for c in ra.columns:
            if c in keys:
                continue
            ck = _named_kind(str(c), CSV_KINDS)
            if ck is not None and TOLERANCES[ck].rel is None:
                fc.add(ck, "not compared")
                continue
            numeric = pd.api.types.is_numeric_dtype(a[c]) and \
                not pd.api.types.is_bool_dtype(a[c])
            if not same_rows:
                if numeric and "x" in a and c != "x":
                    kind = _worst_kind(a["_k"])
                    _compare_curve(fc, kind, f"{name}: {c}", a["x"].to_numpy(float),
                                   a[c].to_numpy(float), b["x"].to_numpy(float),
                                   b[c].to_numpy(float))
                elif c == "x" or not numeric:
                    fc.add(_worst_kind(a["_k"]), "within", f"{name}: {c}")
                continue
            va, vb = a[c].to_numpy(), b[c].to_numpy()
            scale = _scale(va.astype(float)) if numeric else None
            se_a = a["lyapunov_stderr"].to_numpy(float) if c == "lyapunov" and \
                "lyapunov_stderr" in a else None
            se_b = b["lyapunov_stderr"].to_numpy(float) if se_a is not None else None
            for i in range(len(a)):
                kind = ck or a["_k"][i]
                x = a["x"][i] if "x" in a else i
                w = f"{name}: {c} at x = {_short(x)}" if "x" in a else f"{name}: {c}[{i}]"
                se = None
                if se_a is not None:
                    se = math.hypot(se_a[i], se_b[i]) if np.isfinite(se_a[i] + se_b[i]) \
                        else None
                ai, bi = va[i], vb[i]
                if numeric:
                    compare_value(fc, kind, w, float(ai), float(bi), scale, se)
                else:
                    k = kind if kind in ("chaotic",) and c in ("message",) else "exact"
                    compare_value(fc, k, w, _plain(ai), _plain(bi))
    if not keys and len(ra) != len(rb):
        fc.notes.append(f"{len(ra)} rows committed, {len(rb)} fresh")


def _label(v) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, (float, np.floating)) and float(v).is_integer():
        return str(int(v))
    return str(v)


def _plain(v):
    if isinstance(v, (np.bool_, bool)):
        return bool(v)
    if isinstance(v, float) and math.isnan(v):
        return None
    return v


_ORDER = ("exact", "hbm", "orbit", "ns", "located", "chaotic")


def _worst_kind(kinds) -> str:
    ks = set(kinds)
    return max(ks, key=lambda k: _ORDER.index(k) if k in _ORDER else 0) if ks else "hbm"


def _compare_histories(fc, ra, rb) -> None:
    """Time histories: HBM columns element-wise; NS columns (which may be chaotic) by
    their min, mean and max per panel."""
    for panel, a in ra.groupby("panel", sort=False):
        b = rb[rb["panel"] == panel]
        if b.empty:
            fc.add("exact", "beyond", str(panel), "present", "(absent)", math.inf)
            continue
        for c in ra.columns:
            if c in ("panel", "t (s)"):
                continue
            va, vb = a[c].to_numpy(float), b[c].to_numpy(float)
            scale = float(np.ptp(va)) or _scale(va)
            if c.startswith("NS"):
                for stat in (np.min, np.mean, np.max):
                    compare_value(fc, "chaotic", f"{panel}: {stat.__name__} of {c}",
                                  float(stat(va)), float(stat(vb)), scale)
            elif len(va) == len(vb):
                for x, y in zip(va, vb):
                    compare_value(fc, "hbm", f"{panel}: {c}", float(x), float(y), scale)
            else:
                fc.add("hbm", "beyond", f"{panel}: {c}", f"{len(va)} samples",
                       f"{len(vb)} samples", math.inf)


# -------------------------------------------------------------------------------- maps
def compare_dataset(fc: FileCheck, a_path: Path, b_path: Path) -> None:
    """A map (netCDF): every data variable element-wise, an NS cell's numbers (an auto map's
    ``cell_method == 'ns'``, every cell of an NS map) as chaotic statistics."""
    import xarray as xr

    with xr.open_dataset(a_path) as a, xr.open_dataset(b_path) as b:
        a, b = a.load(), b.load()
    if dict(a.sizes) != dict(b.sizes):
        fc.add("exact", "beyond", "dimensions", dict(a.sizes), dict(b.sizes), math.inf)
        return
    method = a.attrs.get("method", "hbm")
    ns_cells = (a["cell_method"] == "ns") if "cell_method" in a else None
    for k in sorted(set(a.attrs) | set(b.attrs)):
        kind = JSON_KINDS.get(k, "exact")
        compare_json(fc, a.attrs.get(k), b.attrs.get(k), kind, f"attrs.{k}", kind)
    for name in sorted(set(a.data_vars) | set(b.data_vars)):
        if name not in a or name not in b:
            fc.add("exact", "beyond", name, "present" if name in a else "(absent)",
                   "present" if name in b else "(absent)", math.inf)
            continue
        if "seconds" in name or name.startswith("task_") and "cached" in name:
            fc.add("timing", "not compared")
            continue
        va, vb = a[name], b[name]
        if va.dtype.kind in "fiu" and vb.dtype.kind in "fiu":
            kind = np.full(va.shape, "chaotic" if method == "ns" else "hbm", dtype=object)
            if ns_cells is not None and set(ns_cells.dims) <= set(va.dims):
                kind = np.where(ns_cells.broadcast_like(va).to_numpy(), "chaotic", "hbm")
            x, y = va.to_numpy().astype(float).ravel(), vb.to_numpy().astype(float).ravel()
            scale = _scale(x)
            for i, (p, q, k) in enumerate(zip(x, y, np.asarray(kind).ravel())):
                compare_value(fc, str(k), f"{name}[{i}]", p, q, scale)
        else:
            for i, (p, q) in enumerate(zip(va.to_numpy().ravel(), vb.to_numpy().ravel())):
                compare_value(fc, "exact", f"{name}[{i}]", _plain(p), _plain(q))


# ------------------------------------------------------------------------------ folders
def compare_file(ref: Path, new: Path, rel: str) -> FileCheck:
    fc = FileCheck(rel)
    suffix = Path(rel).suffix
    if suffix in NOT_COMPARED_SUFFIXES:
        fc.add("derived", "not compared")
        fc.notes.append(NOT_COMPARED_SUFFIXES[suffix])
        return fc
    if suffix == ".csv":
        compare_csv(fc, pd.read_csv(ref), pd.read_csv(new))
    elif suffix == ".json":
        kind = JSON_FILE_KINDS.get(Path(rel).name, "hbm")
        compare_json(fc, json.loads(ref.read_text(encoding="utf-8")),
                     json.loads(new.read_text(encoding="utf-8")), number_kind=kind)
    elif suffix == ".nc":
        compare_dataset(fc, ref, new)
    else:
        compare_value(fc, "exact", "bytes", ref.read_bytes(), new.read_bytes())
    return fc


def committed_outputs(root: Path, folder: str = "paper_figures") -> Path | None:
    """The committed ``folder`` (git HEAD) extracted into a temporary folder, or None when
    ``root`` is not a git checkout (or git is missing). The caller removes its parent."""
    try:
        blob = subprocess.run(["git", "-C", str(root), "archive", "HEAD", folder],
                              capture_output=True, check=True, timeout=120).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    dest = Path(tempfile.mkdtemp(prefix="geardyn-committed-"))
    import io
    with tarfile.open(fileobj=io.BytesIO(blob)) as tar:
        tar.extractall(dest, filter="data")
    return dest / folder


def _tracked_files(folder: Path) -> list[str]:
    """Files of an output folder that are results (not the cache, logs, keys, staging)."""
    out = []
    for f in sorted(folder.rglob("*")):
        rel = f.relative_to(folder).as_posix()
        if not f.is_file() or any(part.startswith(".") for part in Path(rel).parts) \
                or rel == "run.log":
            continue
        out.append(rel)
    return out


def compare_folders(ref: Path, new: Path, only_new: bool = False) -> tuple[list, pd.DataFrame]:
    """Every result file of ``ref`` against ``new`` (``only_new``: just the files the new
    run wrote, for a check of some runs); plus the claim statuses of both."""
    ref, new = Path(ref), Path(new)
    fr, fn = set(_tracked_files(ref)), set(_tracked_files(new))
    names = sorted(fn if only_new else fr | fn)
    checks = []
    for rel in names:
        if rel not in fr or rel not in fn:
            fc = FileCheck(rel)
            fc.add("exact", "beyond", "file", "present" if rel in fr else "(absent)",
                   "present" if rel in fn else "(absent)", math.inf)
            checks.append(fc)
            continue
        try:
            checks.append(compare_file(ref / rel, new / rel, rel))
        except Exception as exc:   # an unreadable file is a difference, said as such
            fc = FileCheck(rel)
            fc.add("exact", "beyond", "reading", "", f"{type(exc).__name__}: {exc}", math.inf)
            checks.append(fc)
    return checks, compare_statuses(ref, new, only_new)


def compare_statuses(ref: Path, new: Path, only_new: bool = False) -> pd.DataFrame:
    """The claims' three statuses (paper's method, HBM + Floquet, physical) in both."""
    from . import report
    a, b = report.claims_status(ref), report.claims_status(new)
    cols = ["status", "floquet_status", "physical_status"]
    m = a[["id", "run"] + cols].merge(b[["id"] + cols], on="id", suffixes=("", "_new"))
    if only_new:
        m = m[b.set_index("id").loc[m["id"], "status"].to_numpy() != "not run"]
    m["same"] = np.all([m[c] == m[c + "_new"] for c in cols], axis=0)
    return m


def table(checks: list, statuses: pd.DataFrame) -> str:
    """The one table ``--check`` prints, then the quantities beyond their tolerance, then
    the tolerances."""
    lines = ["| file | equal | within tolerance | beyond | not compared | largest move "
             "/ scale, by kind |", "|---|---|---|---|---|---|"]
    for fc in checks:
        worst = ", ".join(f"{k} {v:.2g}" for k, v in sorted(fc.worst.items())
                          if np.isfinite(v))
        lines.append(f"| {fc.file} | {fc.n('equal')} | {fc.n('within')} | "
                     f"{fc.n('beyond')} | {fc.n('not compared')} | {worst} |")
    bad = [fc for fc in checks if fc.n("beyond")]
    moved = statuses[~statuses["same"]]
    lines += ["", f"claim statuses: {int(statuses['same'].sum())} of {len(statuses)} equal "
              "(paper's method, HBM + Floquet, physical)"]
    for _, r in moved.iterrows():
        lines.append(f"  {r['id']}: " + "; ".join(
            f"{c} {r[c]} -> {r[c + '_new']}" for c in ("status", "floquet_status",
                                                       "physical_status")
            if r[c] != r[c + "_new"]))
    if bad:
        lines += ["", "beyond their tolerance:"]
        for fc in bad:
            more = fc.n("beyond") - len(fc.beyond)
            lines += [f"  {fc.file}: " + b for b in fc.beyond]
            if more > 0:
                lines.append(f"  {fc.file}: ... and {more} more")
    lines += ["", "tolerances (of the quantity's scale):"]
    for k, t in TOLERANCES.items():
        lines.append(f"  {k:10s} {'not compared' if t.rel is None else f'{t.rel:g}':>12s}  "
                     f"{t.why}")
    return "\n".join(lines)


def failed(checks: list, statuses: pd.DataFrame) -> bool:
    """True when a quantity moved beyond its tolerance or a claim status changed."""
    return any(fc.n("beyond") for fc in checks) or not bool(statuses["same"].all())
