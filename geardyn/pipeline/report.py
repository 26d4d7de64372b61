"""``REPORT.md``: the claims recorded by the notebook runs, judged, with timing and figures.

:func:`write_report` collects ``<out>/claims/<run>.json`` (written by
:class:`geardyn.pipeline.claims.ClaimRecorder`), judges each claim of the claims table
(:func:`geardyn.pipeline.claims.status_of`), and writes the report: runs, claims with their
status, the timing table, notes and tables of the runs, figures, tables.
:func:`parse_report` reads the claims table back; :func:`exit_problems` lists what makes
``reproduce.py`` fail. A claim measured with other code than the present one is marked
stale (computation code: :func:`geardyn.pipeline.files.code_version`, pipeline code:
:func:`geardyn.pipeline.files.pipeline_version`).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from . import files
from .claims import STATUSES, format_value, load_claims, md_escape, status_of


def collect_results(out_dir) -> dict:
    """run -> content of ``claims/<run>.json`` for every run recorded in ``out_dir``."""
    out = {}
    for f in sorted((Path(out_dir) / "claims").glob("*.json")):
        if f.name.startswith("."):  # the untracked companions .<run>.run.json
            continue
        try:
            out[f.stem] = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            out[f.stem] = {"run": f.stem, "claims": [], "unreadable": repr(exc)}
    return out


def claims_status(out_dir, claims: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per claim: paper, measured, status and where it was measured."""
    claims = load_claims() if claims is None else claims
    results = collect_results(out_dir)
    version = (files.code_version(), files.pipeline_version())
    by_id = {}
    for run, data in results.items():
        for res in data.get("claims", []):
            by_id[res["id"]] = (run, data, res)
    rows = []
    for _, row in claims.iterrows():
        run, data, res = by_id.get(row["id"], (row["run"], None, None))
        st = status_of(row, res)
        where = ""
        if data is not None:
            where = run + (" quick" if data.get("quick") else "")
            if (data.get("code_version"), data.get("pipeline_version")) != version:
                where += " (stale: code changed since)"
        phys_text, phys_status = _beside(row, (res or {}).get("physical"), True)
        fl_text, fl_status = _beside(row, (res or {}).get("floquet"), False)
        rows.append({"id": row["id"], "figure": row["figure"], "claim": row["claim"],
                     "paper": row["paper_value"] + (f" {row['unit']}" if row["unit"] not in
                                                    ("", "-") and _is_number(row["paper_value"])
                                                    else ""),
                     "criterion": row["criterion"],
                     "measured": format_value(res["measured"]) if res else "—",
                     "status": st, "physical": phys_text, "physical_status": phys_status,
                     "floquet": fl_text, "floquet_status": fl_status,
                     "measured_in": where, "run": run,
                     "error": (res or {}).get("error")})
    return pd.DataFrame(rows)


def _beside(row, res, with_source):
    """(text, status) of a value measured beside the paper's method ("physical" or
    "floquet" of a claim's result), judged by the claim's own criterion."""
    if res is None:
        return "not measured", "not run"
    if res.get("error"):
        return f"error ({res['source']})", "error"
    status = status_of(row, {"measured": res["measured"], "error": None})
    text = format_value(res["measured"])
    return (f"{text} ({res['source']})" if with_source else text), status


def _is_number(s) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return False


def _fmt_seconds(s):
    if s is None or not isinstance(s, (int, float)) or not math.isfinite(s):
        return "—"
    if s < 60:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{int(s // 60)} min {s % 60:.0f} s"
    return f"{s / 3600:.2f} h"


FIGURE_CAPTIONS = {
    "fig02": "Fig. 2: (a) clutch torque T_C against delta_1pr with its hysteresis loop; "
             "(b) gear mesh force against rho with +-b/2",
    "fig03": "Fig. 3: HBM (N_max = 6, eta = 2: harmonics up to 6 omega) against NS up/down "
             "sweeps, Case IV, zeta = 0.013; NS points coloured by motion (chaotic: orange)",
    "fig04": "Fig. 4: HBM against NS time histories of delta_4 at omega_bar = 0.93",
    "fig03_harmonics": "Beyond Fig. 3: the same NS sweeps against HBM with N_max = 12, "
                       "eta = 2 (harmonics up to 12 omega; full mode only)",
    "fig03_orbits": "Beyond Fig. 3: true periodic orbits by shooting continuation (purple; "
                    "stable by their Floquet multipliers) beside the HBM curve and NS, traced "
                    "60 points from each end of the range (full mode only)",
    "fig05": "Fig. 5: HBM with N_max = 1, 3, 6 (eta = 1) and N_max = 6, eta = 2 (the same "
             "branch as 6, 1: no sub-harmonics), Case IV, zeta = 0.013 (full mode: also "
             "N_max = 12, eta = 2)",
    "fig06": "Fig. 6: drag torque Cases I-IV (zeta = 0.02; N_max = 6, eta = 2)",
    "fig07": "Fig. 7: damping ratio zeta = 0.013, 0.015, 0.02 (Case IV; N_max = 6, eta = 2)",
    "fig08": "Fig. 8: clutch stiffness k_C4 = 1838, 1562.3, 1279.2 N m/rad (Case IV, "
             "zeta = 0.013; N_max = 6, eta = 2)",
    "fig09": "Fig. 9: flywheel inertia I_f = 0.1376, 0.1433, 0.1434 kg m^2 (Case IV, "
             "zeta = 0.013; N_max = 6, eta = 2)",
    "fig10": "Fig. 10: unloaded-gear inertia I_ou = 5.23e-4, 4.97e-4, 4.61e-4 kg m^2 (Case IV, "
             "zeta = 0.013; N_max = 6, eta = 2)",
    "fig11": "Fig. 11: bifurcation diagram in T_Du/T_Dun (T_Dun = 7.2 N m) at omega_bar = 0.9, "
             "Case IV, zeta = 0.013, N_max = 6, eta = 2",
    "fig12": "Fig. 12: bifurcation diagram in zeta/zeta_n (zeta_n = 0.013) at omega_bar = 0.9, "
             "Case IV, N_max = 6, eta = 2",
    "fig13": "Fig. 13: bifurcation diagram in k_C4/k_C4n (k_C4n = 1838 N m/rad) at "
             "omega_bar = 0.9, Case IV, zeta = 0.013, N_max = 6, eta = 2",
    "fig14": "Fig. 14: bifurcation diagram in I_f/I_fn (I_fn = 0.138 kg m^2) at omega_bar = 0.9, "
             "Case IV, zeta = 0.013, N_max = 6, eta = 2",
    "fig15": "Fig. 15: bifurcation diagram in I_ou/I_oun (I_oun = 5.23e-4 kg m^2) at "
             "omega_bar = 0.9, Case IV, zeta = 0.013, N_max = 6, eta = 2",
    "fig_map_T_Du": "Beyond the paper: rattle map of T_Du/T_Dun (0.5-2) against omega_bar "
                    "(0.80-1.05), HBM N_max = 6, eta = 2, Case IV, zeta = 0.013: (a) impact "
                    "regime (coexistence hatched, not-an-orbit crosses), (b) rattle power (W); "
                    "the paper's Section 5 thresholds at omega_bar = 0.9 in cyan",
    "fig_map_k_C4": "Beyond the paper: rattle map of k_C4/k_C4n (0.6-1.2) against omega_bar "
                    "(0.80-1.05), HBM N_max = 6, eta = 2, Case IV, zeta = 0.013: (a) impact "
                    "regime, (b) rattle power (W); the paper's thresholds in cyan",
    "fig_map_T_Du_auto": "Beyond the paper: the rattle map of T_Du/T_Dun (0.5-2) against "
                         "omega_bar (0.80-1.05) by the auto method (11 ratios x 26 "
                         "frequencies): HBM (Floquet's verdict) where a solution is a quiet "
                         "motion, NS elsewhere (dotted cells), Case IV, zeta = 0.013: (a) "
                         "impact regime of the motions (chaotic in purple), (b) rattle power "
                         "(W) of the motions themselves, with its 95 % interval where chaotic",
}

PAPER_HBM_SECONDS = 89.0
PAPER_NS_SECONDS = 3 * 3600.0


def timing_table(out_dir) -> str:
    """Markdown timing table from ``timing.json`` (written by notebook 02)."""
    f = Path(out_dir) / "timing.json"
    lines = ["| | paper (Yoon & Kim 2015) | geardyn, this machine |", "|---|---|---|"]
    if not f.exists():
        lines += [f"| HBM frequency response | {_fmt_seconds(PAPER_HBM_SECONDS)} | not run |",
                  f"| NS frequency response | {_fmt_seconds(PAPER_NS_SECONDS)} | not run |",
                  f"| NS / HBM | {PAPER_NS_SECONDS / PAPER_HBM_SECONDS:.0f} | not run |"]
        return "\n".join(lines) + "\n"
    t = json.loads(f.read_text(encoding="utf-8"))
    h, n = t.get("hbm_seconds"), t.get("ns_seconds")
    ratio = n / h if isinstance(h, (int, float)) and isinstance(n, (int, float)) and h > 0 \
        else None
    lines += [f"| HBM frequency response | {_fmt_seconds(PAPER_HBM_SECONDS)} | "
              f"{_fmt_seconds(h)} |",
              f"| NS frequency response | {_fmt_seconds(PAPER_NS_SECONDS)} | {_fmt_seconds(n)} |",
              f"| NS / HBM | {PAPER_NS_SECONDS / PAPER_HBM_SECONDS:.0f} | "
              f"{format_value(ratio) if ratio is not None else '—'} |"]
    notes = t.get("notes", "")
    return "\n".join(lines) + "\n\n" + (notes + "\n" if notes else "")


def write_report(out_dir, runs: list[dict] | None = None) -> Path:
    """Write ``<out_dir>/REPORT.md``: runs, claims with status, timing, figures, tables.

    ``runs`` (from reproduce.py) describes the notebook runs of this invocation:
    dicts with run, notebook, status ('ok', 'failed', 'up to date'), seconds, error.

    The report depends only on the recorded results (and on which runs failed in this
    invocation): no dates, wall times or cache hit counts, so that a rerun with unchanged
    results rewrites it byte for byte (those are in reproduce.py's untracked ``run.log``).
    """
    from .._version import __version__
    out_dir = Path(out_dir)
    st = claims_status(out_dir)
    counts = st["status"].value_counts().to_dict()
    results = collect_results(out_dir)
    L = ["# Reproduction report: Yoon & Kim, Energies 2015", ""]
    L.append(f"Generated by `reproduce.py`, geardyn {__version__}, code version "
             f"`{files.code_version()[:12]}` (dates and wall times of the runs: "
             "`run.log`, not tracked).")
    L.append("")
    L.append("Status per claim of the paper (`geardyn/pipeline/data/claims.csv`): **reproduced** = the "
             "measured value meets the stated criterion; **not reproduced** = it was measured "
             "and does not; **not run** = its notebook was not run (or failed before "
             "measuring); **error** = measuring raised an exception. Criteria are fixed in "
             "the claims table and were not adjusted to results. Runs marked *quick* use "
             "coarse grids: their statuses are indicative only.")
    L.append("")
    L.append("**Summary:** " + ", ".join(f"{counts.get(s, 0)} {s}" for s in STATUSES)
             + f" (of {len(st)} claims).")
    for col, words in (("floquet", "HBM with Floquet's verdict"),
                       ("physical", "physical (the true motions)")):
        c = st[f"{col}_status"].value_counts().to_dict()
        L.append("")
        L.append(f"**{words[0].upper() + words[1:]}:** " + ", ".join(
            f"{c.get(s, 0)} {s}" for s in STATUSES if s != "not run")
            + f", {c.get('not run', 0)} not measured (of {len(st)} claims).")
    L.append("")
    failed = {r["run"]: r for r in (runs or []) if r["status"] == "failed"}
    names = sorted(set(results) | set(failed))
    if names:
        L += ["## Notebook runs", "",
              "| run | notebook | mode | status | cached computations | their compute time "
              "| executed copy |", "|---|---|---|---|---|---|---|"]
        for name in names:
            data = results.get(name) or {}
            cache = data.get("cache") or {}
            if name in failed:
                status = "failed in the last invocation (previous outputs kept)" if data \
                    else "failed"
            else:
                status = "ok"
            L.append(f"| {name} | {data.get('notebook') or failed.get(name, {}).get('notebook', '')} "
                     f"| {'quick' if data.get('quick') else ('full' if data else '—')} "
                     f"| {status} | {cache.get('calls', '—')} "
                     f"| {_fmt_seconds(cache.get('seconds'))} "
                     f"| [{name}.ipynb](notebooks/{name}.ipynb) |")
        for name, r in failed.items():
            L += ["", f"**{name} failed:**", "", "```", str(r.get("error", ""))[-3000:],
                  "```"]
        L.append("")
    L += ["## Claims", "", "*measured* and *status*: the paper's method (HBM, Hill) as the paper "
          "states it; *HBM + Floquet*: the same claim on the same HBM solutions with Floquet's "
          "verdict (the multipliers of each solution's own linearisation, geardyn's default) in "
          "place of Hill's, where the claim reads stability; *physical*: the same claim on the "
          "true motions - the time integration (NS) or the true periodic orbits (shooting) - "
          "where geardyn measures it. Each judged by the same criterion.", "",
          "| id | figure | claim | paper | criterion | measured | status | HBM + Floquet | "
          "Floquet status | physical | physical status | measured in |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    badge = {"reproduced": "✅ reproduced", "not reproduced": "❌ not reproduced",
             "not run": "⏸ not run", "error": "⚠️ error"}
    pbadge = dict(badge, **{"not run": "—"})
    for _, r in st.iterrows():
        L.append("| " + " | ".join(md_escape(v) for v in (
            r["id"], r["figure"], r["claim"], r["paper"], r["criterion"], r["measured"],
            badge[r["status"]], r["floquet"], pbadge[r["floquet_status"]], r["physical"],
            pbadge[r["physical_status"]],
            r["measured_in"])) + " |")
    errs = st[st["status"] == "error"]
    for _, r in errs.iterrows():
        if r["error"]:
            L += ["", f"**{r['id']}** error:", "", "```", str(r["error"])[-2000:], "```"]
    L += earlier_reading_section(st)
    L += ["", "## Computation time", "", timing_table(out_dir)]
    notes = [(run, data) for run, data in results.items()
             if (data.get("extra") or {}).get("notes") or (data.get("extra") or {}).get("tables")]
    if notes:
        L += ["## Notes from the notebook runs", ""]
        for run, data in notes:
            ex = data["extra"]
            L += [f"### {run}" + (" (quick)" if data.get("quick") else ""), ""]
            L += [f"- {md_escape(n)}" for n in ex.get("notes", [])]
            L.append("")
            for t in ex.get("tables", []):
                L += [f"**{md_escape(t['title'])}**", "", t["markdown"], ""]
    L += ["## Figures", ""]
    for fig, cap in FIGURE_CAPTIONS.items():
        png = out_dir / f"{fig}.png"
        if png.exists():
            L += [f"### {cap}", "", f"![{fig}]({fig}.png)", "",
                  f"Files: [{fig}.pdf]({fig}.pdf), data [{fig}.csv]({fig}.csv), settings "
                  f"[{fig}.json]({fig}.json).", ""]
        else:
            L += [f"### {cap}", "", "*not generated yet*", ""]
    tabs = sorted(out_dir.glob("table*.md"))
    if tabs:
        L += ["## Tables", ""]
        for t in tabs:
            L += [t.read_text(encoding="utf-8"), ""]
    return files.atomic_write_text(out_dir / "REPORT.md", "\n".join(L) + "\n")


EARLIER_FILE = Path(__file__).with_name("data") / "claims_earlier_reading.csv"
SYMMETRIC_FILE = Path(__file__).with_name("data") / "claims_symmetric_eq6.csv"
# the recorded readings REPORT.md shows beside the claims: (file, title, text, column)
READINGS = (
    (EARLIER_FILE, "The same claims under the earlier reading of N_max",
     "geardyn read N_max as the number of harmonics of omega/eta until this version (the "
     "paper's N_max = 6, eta = 2 was then computed with harmonics up to 3 omega); it now "
     "reads N_max as the highest harmonic of omega (up to 6 omega), docs/model.md "
     "section 12. The values under the earlier reading were measured by geardyn at commit "
     "677e9ad and are recorded, not recomputed; the earlier reading is reached today as "
     "N_max/eta (e.g. nmax=3, eta=2).", "under the earlier reading"),
    (SYMMETRIC_FILE, "The same claims under the symmetric reading of Eq. (6)",
     "Eq. (6) as printed leaves a rate-independent torque +-(H(i) - H(1))/2 in the outer "
     "clutch stages; the symmetric reading drops it (T_H odd in the rate, docs/model.md "
     "section 5). The values under the symmetric reading were measured by a full "
     "`python reproduce.py --hysteresis symmetric` and are recorded, not recomputed "
     "(the commit and date are in the file); the measured column above is Eq. (6) as "
     "printed, the default.", "under the symmetric reading"),
)


def earlier_reading_section(st: pd.DataFrame) -> list[str]:
    """Lines of the sections comparing every claim's value with its value under another
    reading (:data:`READINGS`: the earlier harmonic basis, docs/model.md section 12; the
    symmetric Eq. (6), section 5), recorded values from ``geardyn/pipeline/data/``."""
    L = []
    for path, title, text, column in READINGS:
        L += _reading_section(st, path, title, text, column)
    return L


def _reading_section(st, path, title, text, column) -> list[str]:
    try:
        old = pd.read_csv(path, comment="#", dtype=str, keep_default_na=False)
    except OSError:
        return []
    old = old.set_index("id")
    L = ["", f"## {title}", "", text, "",
         f"| id | measured now | status now | {column} | its status |",
         "|---|---|---|---|---|"]
    for _, r in st.iterrows():
        o = old.loc[r["id"]] if r["id"] in old.index else None
        L.append("| " + " | ".join(md_escape(v) for v in (
            r["id"], r["measured"], r["status"], o["measured"] if o is not None else "—",
            o["status"] if o is not None else "—")) + " |")
    moved = [r["id"] for _, r in st.iterrows()
             if r["id"] in old.index and old.loc[r["id"], "status"] != r["status"]]
    L += ["", f"Statuses that moved with the reading: {', '.join(moved) if moved else 'none'}."]
    return L


def parse_report(path) -> pd.DataFrame:
    """Read the claims table back from a REPORT.md (used by the tests and CI)."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    start = lines.index("## Claims")
    rows, header = [], None
    for line in lines[start + 1:]:
        if line.startswith("## "):
            break
        if not line.startswith("|"):
            continue
        cells = [c.strip() for c in _split_row(line)]
        if header is None:
            header = cells
        elif set(line) <= set("|-"):
            continue
        else:
            rows.append(dict(zip(header, cells)))
    return pd.DataFrame(rows)


def _split_row(line: str):
    cells, cur, esc = [], "", False
    for ch in line.strip()[1:-1]:
        if esc:
            cur += ch
            esc = False
        elif ch == "\\":
            esc = True
        elif ch == "|":
            cells.append(cur)
            cur = ""
        else:
            cur += ch
    cells.append(cur)
    return cells


def exit_problems(out_dir, runs) -> list[str]:
    """Problems that make reproduce.py exit non-zero: failed runs, claim checks in error."""
    problems = [f"notebook run {r['run']} failed" for r in runs if r["status"] == "failed"]
    st = claims_status(out_dir)
    ran = {r["run"] for r in runs}
    for _, r in st[(st["status"] == "error") & st["run"].isin(ran)].iterrows():
        problems.append(f"claim {r['id']}: check errored")
    return problems
