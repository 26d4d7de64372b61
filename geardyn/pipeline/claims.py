"""The paper's claims: the claims table, measuring the claims and judging them.

Every quantitative claim of the paper is one row of ``geardyn/pipeline/data/claims.csv``: id,
figure, claim, paper value, unit, a machine-readable ``check``, the criterion in words,
how it is measured, and the notebook run that measures it. Notebooks measure (with the
helpers below and a :class:`ClaimRecorder`); :func:`evaluate` judges a measured value
against the row's check, the only place a tolerance is applied:

=====================  ===========================================================
check                  reproduced when
=====================  ===========================================================
``rel:X``              |measured - paper| <= X |paper|
``abs:X``              |measured - paper| <= X
``range:A:B``          A <= measured <= B
``le:X`` / ``lt:X``    measured <= X / measured < X
``ge:X`` / ``gt:X``    measured >= X / measured > X
``factor:X``           paper / X <= measured <= paper X
``equal``              str(measured) == paper value
``in:a|b``             str(measured) is one of a, b
``regimes:A:B``        list of regimes never gets worse (none < single < double),
                       starts at A and ends at B
``improves``           list of (regime rank, impact length) pairs never gets worse
                       (lexicographic) and the last is strictly better than the first
=====================  ===========================================================

A measured value of None (nothing to measure, e.g. no jump found) is "not reproduced";
an exception while measuring is "error" (a defect of the pipeline, not a result).

Measurement helpers work on the DataFrames of the public API (columns ``wbar`` or
``ratio``, ``d4_max``, ``d4_mean``, ``d4_min`` in mm, ``stable``, ``regime``, ``jump``,
``branch``) and contain no physics: they read off jumps, regimes and ranges from computed
results. The bifurcation thresholds are measured by
:func:`geardyn.driveline.diagrams.thresholds`; which side of the range each of the paper's
threshold claims speaks about, and the paper's values, are here
(:data:`THRESHOLD_CLAIMS`, :func:`paper_thresholds`, :func:`with_paper`).

The report built from the recorded claims is :mod:`geardyn.pipeline.report`.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import platform
import sys
import traceback
from pathlib import Path

import numpy as np
import pandas as pd

from ..driveline.diagrams import describe_thresholds
from ..driveline.results import Joined, Response
from ..engine.result import Result, frame
from . import files

CLAIMS_FILE = Path(__file__).with_name("data") / "claims.csv"
REGIME_RANK = {"none": 0, "single": 1, "double": 2}
STATUSES = ("reproduced", "not reproduced", "not run", "error")


# ------------------------------------------------------------------------- claims table
def load_claims(path=CLAIMS_FILE) -> pd.DataFrame:
    """The claims table as strings (no value is turned into NaN)."""
    df = pd.read_csv(path, dtype=str, keep_default_na=False)
    if df["id"].duplicated().any():
        raise ValueError(f"claims: duplicated ids {sorted(df.loc[df['id'].duplicated(), 'id'])}")
    return df


def _num(x, what):
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected a number, got {x!r}") from None
    return v


def evaluate(check: str, paper_value: str, measured) -> str:
    """'reproduced' or 'not reproduced' for ``measured`` under ``check`` (see module doc).

    Raises ValueError for a malformed check or a measured value of the wrong kind.
    """
    if measured is None:
        return "not reproduced"
    op, _, arg = check.partition(":")
    ok: bool
    if op in ("rel", "abs", "le", "lt", "ge", "gt", "range", "factor"):
        if isinstance(measured, str):  # e.g. a threshold 'never' / 'whole range'
            return "not reproduced"
        m = _num(measured, "measured")
        if not math.isfinite(m):
            return "not reproduced"
        if op == "rel":
            p = _num(paper_value, "paper_value")
            ok = abs(m - p) <= _num(arg, check) * abs(p)
        elif op == "abs":
            ok = abs(m - _num(paper_value, "paper_value")) <= _num(arg, check)
        elif op == "le":
            ok = m <= _num(arg, check)
        elif op == "lt":
            ok = m < _num(arg, check)
        elif op == "ge":
            ok = m >= _num(arg, check)
        elif op == "gt":
            ok = m > _num(arg, check)
        elif op == "range":
            lo, _, hi = arg.partition(":")
            ok = _num(lo, check) <= m <= _num(hi, check)
        else:  # factor
            p, f = _num(paper_value, "paper_value"), _num(arg, check)
            ok = p / f <= m <= p * f
    elif op == "equal":
        ok = str(measured) == str(paper_value)
    elif op == "in":
        ok = str(measured) in arg.split("|")
    elif op == "regimes":
        first, _, last = arg.partition(":")
        seq = list(measured)
        for r in seq + [first, last]:
            if r not in REGIME_RANK:
                raise ValueError(f"regimes: unknown regime {r!r}")
        ranks = [REGIME_RANK[r] for r in seq]
        ok = (len(seq) >= 2 and seq[0] == first and seq[-1] == last
              and all(b <= a for a, b in zip(ranks, ranks[1:])))
    elif op == "improves":
        seq = [tuple(float(v) for v in s) for s in measured]
        ok = (len(seq) >= 2 and all(b <= a for a, b in zip(seq, seq[1:]))
              and seq[-1] < seq[0])
    else:
        raise ValueError(f"check: unknown operation {check!r}")
    return "reproduced" if ok else "not reproduced"


# ----------------------------------------------------------------------------- recorder
class ClaimRecorder:
    """Collects a notebook run's measured claim values and writes ``claims/<run>.json``.

    ``rec.measure(claim_id, fn)`` calls ``fn()`` which returns the measured value or
    ``(value, details_dict)``; an exception is recorded (with its traceback) as an error
    and does not stop the notebook. ``rec.save()`` writes the JSON atomically.
    """

    def __init__(self, out_dir, run: str, quick: bool, notebook: str = "", cache=None,
                 claims: pd.DataFrame | None = None):
        self.out_dir = Path(out_dir)
        self.run = run
        self.quick = bool(quick)
        self.notebook = notebook
        self.cache = cache
        self.claims = load_claims() if claims is None else claims
        self.results: dict[str, dict] = {}
        self.extra: dict = {}
        self.execution: dict = {}  # facts of this execution only (untracked companion)

    def _row(self, claim_id):
        rows = self.claims[self.claims["id"] == claim_id]
        if rows.empty:
            raise ValueError(f"claim_id: {claim_id!r} is not in {CLAIMS_FILE.name}")
        return rows.iloc[0]

    def record(self, claim_id: str, value, details: dict | None = None):
        self._row(claim_id)
        self.results[claim_id] = {"id": claim_id, "measured": files.to_jsonable(value),
                                  "details": files.to_jsonable(details or {}), "error": None}

    def measure(self, claim_id: str, fn):
        """Record ``fn()``; exceptions are recorded as errors (and printed)."""
        self._row(claim_id)
        try:
            out = fn()
            value, details = out if isinstance(out, tuple) and len(out) == 2 \
                and isinstance(out[1], dict) else (out, {})
            self.record(claim_id, value, details)
        except Exception as exc:  # recorded, surfaced by reproduce.py's exit code
            tb = traceback.format_exc()
            print(f"claim {claim_id}: measuring failed: {exc!r}")
            self.results[claim_id] = {"id": claim_id, "measured": None, "details": {},
                                      "error": tb}
        return self.results[claim_id]

    def physical(self, claim_id: str, fn, source: str):
        """The same claim measured on the true motions instead of the paper's HBM
        solutions (the time integration, or the true orbits by shooting): ``fn()`` returns
        the value or ``(value, details)``, judged by the same criterion and shown beside
        the paper-method value in REPORT.md ("physical"); ``source`` says what it was
        measured on. Call after :meth:`measure`; an exception is recorded as an error of
        the physical value only."""
        return self._beside("physical", claim_id, fn, source)

    def floquet(self, claim_id: str, fn, source: str = "HBM, Floquet's verdict"):
        """The same claim measured on the same HBM solutions with Floquet's verdict in
        place of Hill's (:mod:`geardyn.engine.stability`): the third column of REPORT.md,
        judged by the same criterion; as :meth:`physical` otherwise."""
        return self._beside("floquet", claim_id, fn, source)

    def _beside(self, key, claim_id, fn, source):
        self._row(claim_id)
        res = self.results.setdefault(claim_id, {"id": claim_id, "measured": None,
                                                 "details": {}, "error": None})
        try:
            out = fn()
            value, details = out if isinstance(out, tuple) and len(out) == 2 \
                and isinstance(out[1], dict) else (out, {})
            res[key] = {"measured": files.to_jsonable(value), "source": str(source),
                        "details": files.to_jsonable(details), "error": None}
        except Exception:  # noqa: BLE001 - recorded, shown in the report
            res[key] = {"measured": None, "source": str(source), "details": {},
                        "error": traceback.format_exc()}
        return res[key]

    def note(self, text: str):
        """A finding in words, shown under "Notes from the notebook runs" in REPORT.md."""
        self.extra.setdefault("notes", []).append(str(text))

    def table(self, title: str, df: pd.DataFrame, floatfmt: str = ".4g"):
        """A small table, shown (as markdown) under the run's notes in REPORT.md."""
        self.extra.setdefault("tables", []).append(
            {"title": str(title), "markdown": dataframe_markdown(df, floatfmt)})

    def summary(self) -> pd.DataFrame:
        """Measured values beside the paper's, with the status each check gives."""
        rows = []
        for cid, res in self.results.items():
            row = self._row(cid)
            rows.append({"id": cid, "claim": row["claim"], "paper": row["paper_value"],
                         "criterion": row["criterion"], "measured": format_value(res["measured"]),
                         "status": status_of(row, res)})
        return pd.DataFrame(rows)

    def save(self) -> Path:
        """Write ``claims/<run>.json`` and its untracked companion ``claims/.<run>.run.json``.

        ``claims/<run>.json`` holds only what the results determine (claims, notes, code
        versions, the interpreter's version, the compute seconds of the cached results),
        so re-running with unchanged results rewrites it byte for byte. What belongs to
        this execution (its time, the interpreter's path, cache hits and misses, cache
        problems, and whatever the notebook put in ``execution``, e.g. a rattle map's
        wall time and cached tasks) goes to the companion file (git-ignored; collected into the run log by
        reproduce.py).
        """
        data = {
            "run": self.run, "notebook": self.notebook, "quick": self.quick,
            "code_version": files.code_version(),
            "pipeline_version": files.pipeline_version(),
            "python": f"{platform.python_implementation()} {platform.python_version()}",
            "cache": self.cache.results_summary() if self.cache is not None else None,
            "claims": list(self.results.values()),
            "extra": files.to_jsonable(self.extra),
        }
        run = {"run": self.run, "created": _dt.datetime.now().isoformat(timespec="seconds"),
               "python": sys.executable,
               "cache": self.cache.summary() if self.cache is not None else None,
               "execution": files.to_jsonable(self.execution)}
        files.atomic_write_json(self.out_dir / "claims" / f".{self.run}.run.json", run)
        return files.atomic_write_json(self.out_dir / "claims" / f"{self.run}.json", data)


WALL_TIME_COLUMNS = ("seconds", "shooting_seconds")


def without_wall_times(df):
    """``df`` (a table or a result, returned as the same kind) without the wall-time
    columns of uncached computations (NS rows: ``seconds``, ``shooting_seconds``): they
    change from one execution to the next while the results do not, so they stay out of
    the tracked outputs."""
    t = frame(df)
    t = t.drop(columns=[c for c in WALL_TIME_COLUMNS if c in t.columns])
    return df.replace(table=t) if isinstance(df, Result) else t


def dataframe_markdown(df: pd.DataFrame, floatfmt: str = ".4g") -> str:
    """A DataFrame (or a result's rows) as a markdown table (no extra dependency)."""
    df = frame(df)
    def cell(v):
        if isinstance(v, (float, np.floating)):
            return "—" if not math.isfinite(v) else format(float(v), floatfmt)
        return md_escape(v)
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(md_escape(c) for c in cols) + " |",
             "|" + "---|" * len(cols)]
    for row in df.itertuples(index=False):
        lines.append("| " + " | ".join(cell(v) for v in row) + " |")
    return "\n".join(lines)


def md_escape(s) -> str:
    """A value as one markdown table cell (pipes escaped, newlines joined)."""
    return str(s).replace("|", "\\|").replace("\n", " ")


def status_of(row, result) -> str:
    """Status of one recorded result (dict with measured/error) under its claims row."""
    if result is None:
        return "not run"
    if result.get("error"):
        return "error"
    try:
        return evaluate(row["check"], row["paper_value"], result["measured"])
    except ValueError:
        return "error"


def format_value(v) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)):
        return " → ".join(format_value(x) if not isinstance(x, (list, tuple))
                          else "(" + ", ".join(format_value(y) for y in x) + ")" for x in v)
    return str(v)


# --------------------------------------------------------------- measurement helpers
def _stable(df):
    return df[df["stable"].astype(bool)] if "stable" in df.columns else df


def worst_regime(df: pd.DataFrame, stable_only: bool = True):
    """The most severe impact regime among (stable) rows, or None if there are none."""
    df = frame(df)
    d = _stable(df) if stable_only else df
    if d.empty:
        return None
    return max(d["regime"], key=lambda r: REGIME_RANK[r])


def join_traces(up: Response, down: Response | None = None, x: str = "wbar") -> Joined:
    """The solutions of one response traced from both ends of its range, as one table.

    ``up`` is a :func:`geardyn.hbm_response` result traced from the start of the range,
    ``down`` (optional) one traced back from its end, used when ``up`` did not get there
    (it stopped, or turned back out of the range). Rows keep their branch order within
    each trace; column ``piece`` (0 = up, 1 = down) tells the traces apart, so that
    plots and the located read-outs (:mod:`geardyn.driveline.located`) never join points
    of different traces.

    Returns a :class:`~geardyn.driveline.results.Joined`: ``completed`` (one trace
    covered the whole range, which is what a claim on the whole response needs),
    ``covered`` (the traces together reach every ``x`` of the range, possibly missing
    solutions between their stopping points), ``gaps`` (x intervals no trace reached),
    ``stop_reason`` (both traces' reasons), ``seconds`` (sum), ``branch`` (of ``up``) and
    ``branches`` (both).
    """
    pieces = [up] + ([down] if down is not None else [])
    out = pd.concat([d.table.assign(piece=k) for k, d in enumerate(pieces)],
                    ignore_index=True)
    lo = min(float(up[x].iloc[0]) if len(up) else np.inf,
             float(down[x].iloc[0]) if down is not None and len(down) else np.inf)
    hi = max(float(up[x].iloc[0]) if len(up) else -np.inf,
             float(down[x].iloc[0]) if down is not None and len(down) else -np.inf)
    reach = sorted((float(d[x].min()), float(d[x].max())) for d in pieces if len(d))
    gaps, cur = [], lo
    for a, b in reach:
        if a > cur + 1e-12:
            gaps.append((cur, a))
        cur = max(cur, b)
    if down is None:
        end = up.settings.get("wbar_end")
        if end is not None:
            lo, hi = min(lo, end), max(hi, end)
    if cur < hi - 1e-12:
        gaps.append((cur, hi))
    completed = any(bool(d.completed) for d in pieces)
    return Joined(
        out, completed=completed, covered=completed or not gaps, gaps=gaps,
        stop_reason="; ".join(f"{name}: {d.stop_reason}"
                              for name, d in zip(("traced up", "traced down"), pieces)),
        seconds=float(sum(d.seconds for d in pieces)), branch=up.branch,
        branches=[d.branch for d in pieces], settings=up.settings, stability=up.stability)


def detect_jumps(df: pd.DataFrame, x: str = "wbar", fraction: float = 0.2) -> list[dict]:
    """Jumps of a sampled sweep without a jump flag (e.g. NS): steps of d4_max between
    consecutive points larger than ``fraction`` of the d4_max range, in sweep order."""
    df = frame(df)
    xs, y = df[x].to_numpy(float), df["d4_max"].to_numpy(float)
    if len(y) < 2:
        return []
    rng = float(np.nanmax(y) - np.nanmin(y))
    out = []
    for i in range(1, len(y)):
        if rng > 0 and abs(y[i] - y[i - 1]) > fraction * rng:
            out.append({"at": float(0.5 * (xs[i - 1] + xs[i])), "direction": "up" if y[i] > y[i - 1]
                        else "down", "from": float(xs[i - 1]), "to": float(xs[i]),
                        "d4_max_before": float(y[i - 1]), "d4_max_after": float(y[i])})
    return out


def sweep_difference(ns: pd.DataFrame, hbm: pd.DataFrame, exclude=(), window: float = 0.01,
                     x: str = "wbar", converged_only: bool = False):
    """Largest |NS - HBM| over max, mean, min at the NS frequencies (HBM sweep
    interpolated linearly, NS points within ``window`` of an ``exclude`` frequency left
    out; with ``converged_only`` also the NS points that never became periodic, whose
    statistics are those of their last periods). Returns (difference mm, number of
    points compared)."""
    ns, hbm = frame(ns), frame(hbm)
    h = hbm.sort_values(x)
    hx = h[x].to_numpy(float)
    keep = np.ones(len(ns), bool)
    if converged_only and "converged" in ns.columns:
        keep &= ns["converged"].to_numpy(bool)
    nx = ns[x].to_numpy(float)
    for e in exclude:
        keep &= np.abs(nx - e) > window
    keep &= (nx >= hx.min()) & (nx <= hx.max())
    if not keep.any():
        return float("nan"), 0
    diff = 0.0
    for col in ("d4_max", "d4_mean", "d4_min"):
        hv = np.interp(nx[keep], hx, h[col].to_numpy(float))
        diff = max(diff, float(np.max(np.abs(ns[col].to_numpy(float)[keep] - hv))))
    return diff, int(keep.sum())


def superharmonic_share(y, periods: int) -> float:
    """RMS share of the harmonics above the excitation frequency in samples ``y`` that
    span exactly ``periods`` excitation periods (uniform sampling, no end point)."""
    y = np.asarray(y, float)
    if periods < 1 or y.size < 4 * periods:
        raise ValueError("superharmonic_share: need whole periods and enough samples")
    A = np.abs(np.fft.rfft(y - y.mean())) ** 2
    k = np.arange(A.size)
    total = A[1:].sum()
    return float(np.sqrt(A[k > periods].sum() / total)) if total > 0 else 0.0


def hbm_periods(branch, i: int, periods: int, samples: int) -> np.ndarray:
    """delta_4 (mm) of point ``i`` of a Branch over ``periods`` excitation periods from
    excitation phase 0, ``samples`` per excitation period (no end point).

    The branch's base period holds ``basis.eta`` excitation periods (1 for a branch
    computed in the sub-harmonic-free subspace); it is repeated as needed.
    """
    if int(periods) != periods or periods < 1 or int(samples) != samples or samples < 4:
        raise ValueError(f"hbm_periods: periods ({periods!r}) must be >= 1 and samples "
                         f"({samples!r}) >= 4, integers")
    per_base = int(branch.basis.eta)
    base = np.asarray(branch.time(i, "d4", samples * per_base), float) * 1e3
    reps = -(-int(periods) // per_base)
    return np.tile(base, reps)[: int(periods) * int(samples)]


def periodic_difference(a, b, shifts: int = 1) -> float:
    """min over circular shifts by multiples of len/shifts of max|a - b| (same sampling)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        raise ValueError(f"periodic_difference: shapes differ {a.shape} vs {b.shape}")
    n = a.size
    return float(min(np.max(np.abs(np.roll(a, s * n // shifts) - b)) for s in range(shifts)))


# ------------------------------------------------------------- bifurcation thresholds
@dataclasses.dataclass(frozen=True)
class ThresholdClaims:
    """The two threshold claims of one bifurcation figure of Section 5: the side of the
    ratio range they speak about ("above": ratios greater than the threshold) and their ids
    in the claims table."""
    figure: str
    side: str
    no_impact: str
    single_solution: str


THRESHOLD_CLAIMS = {
    "T_Du": ThresholdClaims("fig11", "above", "fig11_no_impact", "fig11_bifurcation_everywhere"),
    "zeta": ThresholdClaims("fig12", "above", "fig12_no_impact", "fig12_bifurcation_gone"),
    "k_C4": ThresholdClaims("fig13", "below", "fig13_no_impact", "fig13_bifurcation_gone"),
    "I_f": ThresholdClaims("fig14", "above", "fig14_no_impact", "fig14_bifurcation_gone"),
    "I_ou": ThresholdClaims("fig15", "below", "fig15_no_impact", "fig15_bifurcation_gone"),
}
THRESHOLD_CONDITIONS = ("no_impact", "single_solution")


def paper_thresholds(parameter: str, claims: pd.DataFrame | None = None) -> dict:
    """The paper's thresholds for a bifurcation parameter, from the claims table:
    ``{"side": ..., "no_impact": value, "single_solution": value}``, each value a float
    ratio or the string of the claim (e.g. "never")."""
    try:
        tc = THRESHOLD_CLAIMS[parameter]
    except KeyError:
        raise ValueError(f"parameter: no threshold claims for {parameter!r} (known: "
                         f"{sorted(THRESHOLD_CLAIMS)})") from None
    claims = load_claims() if claims is None else claims
    out = {"side": tc.side}
    for key in THRESHOLD_CONDITIONS:
        v = claims.loc[claims["id"] == getattr(tc, key), "paper_value"].iloc[0]
        try:
            out[key] = float(v)
        except ValueError:
            out[key] = v
    return out


def with_paper(th: dict, claims: pd.DataFrame | None = None) -> dict:
    """A :func:`geardyn.driveline.diagrams.thresholds` result with the paper's value beside
    each measured one (``th[condition]["paper"]``) and a description naming both."""
    paper = paper_thresholds(th["parameter"], claims)
    out = dict(th)
    for key in THRESHOLD_CONDITIONS:
        out[key] = dict(th[key], paper=paper[key])
    out["description"] = describe_thresholds(out, {k: paper[k] for k in THRESHOLD_CONDITIONS})
    return out


__all__ = ["load_claims", "evaluate", "ClaimRecorder", "worst_regime", "join_traces",
           "detect_jumps",
           "sweep_difference", "superharmonic_share", "periodic_difference", "hbm_periods",
           "dataframe_markdown", "status_of", "format_value", "THRESHOLD_CLAIMS",
           "paper_thresholds", "with_paper"]
