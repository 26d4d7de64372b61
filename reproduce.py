#!/usr/bin/env python
"""Regenerate every table and figure of Yoon & Kim (2015) and check the paper's claims.

Runs the notebooks in ``notebooks/`` through papermill (executed copies kept in
``<out>/notebooks/``), each writing its figures (PNG, PDF, CSV data, JSON settings) and
its measured claim values into ``<out>/`` (default ``paper_figures/``), then writes
``<out>/REPORT.md``: every claim of ``geardyn/pipeline/data/claims.csv`` with the paper's value,
the measured value and its status, the timing table, and the figures.

Computed results are cached in ``<out>/.cache/`` keyed by (function, inputs, the version
of the code they run: geardyn's engine and driveline layers), so a second run recomputes
only what changed, and a change of the pipeline (report, claims, plotting) recomputes
nothing; a notebook run whose notebook, parameters, mode and geardyn code (pipeline
included) are all unchanged (and whose outputs exist) is not even re-executed (``--force`` re-executes it, still using the cache). Every file
is written atomically (temporary file, then rename).

Exit status: 0 when every notebook ran and every claim check could be evaluated, even if
some claims are *not reproduced*: that is a finding, reported as such in REPORT.md, not a
malfunction. 1 when a notebook failed to run (an exception) or a claim check errored.
With ``--strict`` a claim measured as not reproduced also gives exit status 1.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import dataclasses
import os
import sys
import time
import traceback
from pathlib import Path

import geardyn  # noqa: E402,F401  (first: sets one BLAS thread, inherited by the notebook kernels)

ROOT = Path(__file__).resolve().parent
NOTEBOOK_DIR = ROOT / "notebooks"


@dataclasses.dataclass(frozen=True)
class Run:
    """One notebook run: id (the figure it is named after), notebook, parameters."""

    id: str
    notebook: str
    params: dict
    covers: tuple  # ids accepted by --only for this run
    cost: float = 1.0  # rough relative cost, to start the expensive runs first
    outputs: tuple = ()  # files (besides its figure) that must exist for it to be up to date

    def expected_outputs(self) -> tuple:
        return (f"{self.id}.png", f"notebooks/{self.id}.ipynb",
                f"claims/{self.id}.json") + self.outputs


PARAM_STUDY = "04_parametric_study.ipynb"
BIFURCATION = "05_bifurcation.ipynb"
RATTLE_MAPS = "06_rattle_maps.ipynb"

# The paper's figure settings (captions; docs/model.md, section 13: zeta = 0.02 for Fig. 6,
# zeta = 0.013 for Figs. 7-15, drag torques of Case IV unless varied).
RUNS = (
    Run("fig02", "01_model_tables_fig02.ipynb", {},
        ("fig02", "tables", "table1", "table2", "table3", "table4", "frequencies"), 0.1,
        tuple(f"table{i}.{e}" for i in (1, 2, 3, 4) for e in ("csv", "md"))
        + ("natural_frequencies.csv",)),
    Run("fig03", "02_fig03_fig04_hbm_vs_ns.ipynb", {}, ("fig03", "fig04", "timing"), 4.0,
        ("fig04.png", "timing.json")),
    Run("fig05", "03_fig05_harmonics.ipynb", {}, ("fig05",), 4.0, ("fig05_convergence.csv",)),
    Run("fig06", PARAM_STUDY, dict(
        figure="fig06", study="case", values=["I", "II", "III", "IV"],
        labels=["Case I", "Case II", "Case III", "Case IV"], zeta=0.02, case="IV"),
        ("fig06",), 2.0),
    Run("fig07", PARAM_STUDY, dict(
        figure="fig07", study="zeta", values=[0.013, 0.015, 0.02],
        labels=[r"$\zeta$ = 0.013", r"$\zeta$ = 0.015", r"$\zeta$ = 0.02"], zeta=0.013,
        case="IV"), ("fig07",), 1.5),
    Run("fig08", PARAM_STUDY, dict(
        figure="fig08", study="k_C4", values=[1838.0, 1562.3, 1279.2],
        labels=[r"$k_{C4}$ = 1838 Nm/rad", r"$k_{C4}$ = 1562.3 Nm/rad",
                r"$k_{C4}$ = 1279.2 Nm/rad"], zeta=0.013, case="IV"), ("fig08",), 1.5),
    Run("fig09", PARAM_STUDY, dict(
        figure="fig09", study="I_f", values=[0.1376, 0.1433, 0.1434],
        labels=[r"$I_f$ = 0.1376 kg m$^2$", r"$I_f$ = 0.1433 kg m$^2$",
                r"$I_f$ = 0.1434 kg m$^2$"], zeta=0.013, case="IV"), ("fig09",), 1.5),
    Run("fig10", PARAM_STUDY, dict(
        figure="fig10", study="I_ou", values=[5.23e-4, 4.97e-4, 4.61e-4],
        labels=[r"$I_{ou}$ = 5.23e-4 kg m$^2$", r"$I_{ou}$ = 4.97e-4 kg m$^2$",
                r"$I_{ou}$ = 4.61e-4 kg m$^2$"], zeta=0.013, case="IV"), ("fig10",), 1.5),
    Run("fig11", BIFURCATION, dict(figure="fig11", parameter="T_Du", ratio_start=0.5,
                                   ratio_end=2.0), ("fig11",), 2.0),
    Run("fig12", BIFURCATION, dict(figure="fig12", parameter="zeta", ratio_start=0.8,
                                   ratio_end=1.6), ("fig12",), 2.0),
    Run("fig13", BIFURCATION, dict(figure="fig13", parameter="k_C4", ratio_start=0.6,
                                   ratio_end=1.2), ("fig13",), 2.0),
    Run("fig14", BIFURCATION, dict(figure="fig14", parameter="I_f", ratio_start=0.9,
                                   ratio_end=1.2), ("fig14",), 2.0),
    Run("fig15", BIFURCATION, dict(figure="fig15", parameter="I_ou", ratio_start=0.5,
                                   ratio_end=1.2), ("fig15",), 2.0),
    # beyond the paper: rattle maps (regime, rattle power) against omega_bar over the ratio
    # ranges of Figs. 11 and 13
    Run("fig_map_T_Du", RATTLE_MAPS, dict(figure="fig_map_T_Du", parameter="T_Du",
                                          ratio_start=0.5, ratio_end=2.0),
        ("fig_map_t_du",), 3.0, ("fig_map_T_Du.nc", "fig_map_T_Du_thresholds.csv")),
    Run("fig_map_k_C4", RATTLE_MAPS, dict(figure="fig_map_k_C4", parameter="k_C4",
                                          ratio_start=0.6, ratio_end=1.2),
        ("fig_map_k_c4",), 3.0, ("fig_map_k_C4.nc", "fig_map_k_C4_thresholds.csv")),
)


def select_runs(only: str | None) -> list[Run]:
    if not only:
        return list(RUNS)
    wanted = [w.strip().lower() for w in only.split(",") if w.strip()]
    known = {c: r for r in RUNS for c in (r.id,) + r.covers}
    bad = [w for w in wanted if w not in known]
    if bad:
        raise SystemExit(f"--only: unknown id(s) {', '.join(bad)}; known: "
                         f"{', '.join(sorted(known))}")
    ids = {known[w].id for w in wanted}
    return [r for r in RUNS if r.id in ids]


def run_key(run: Run, quick: bool) -> str:
    """Hash of what determines a run's outputs: notebook, parameters, mode, geardyn code
    (the computation and the pipeline)."""
    import hashlib
    import json

    from geardyn.pipeline import files

    blob = json.dumps({"notebook": (NOTEBOOK_DIR / run.notebook).read_text(encoding="utf-8"),
                       "params": run.params, "quick": bool(quick),
                       "code": files.code_version(), "pipeline": files.pipeline_version()},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def up_to_date(run: Run, out: Path, quick: bool) -> bool:
    """True when the last successful execution had the same key and left every output."""
    keyfile = out / "notebooks" / f".{run.id}.key"
    try:
        ok = keyfile.read_text().strip() == run_key(run, quick)
    except OSError:
        return False
    return ok and all((out / f).is_file() for f in run.expected_outputs())


def execute(run: Run, out_dir: str, quick: bool, cache_dir: str, use_cache: bool,
            force: bool = False) -> dict:
    """Execute one notebook run with papermill; keeps the executed copy (also on failure).

    A run whose notebook, parameters, mode and geardyn code are unchanged since its last
    successful execution, with all its outputs present, is not re-executed (status
    'up to date') unless ``force``.
    """
    out = Path(out_dir)
    if not force and up_to_date(run, out, quick):
        return {"run": run.id, "notebook": run.notebook, "status": "up to date",
                "seconds": 0.0, "error": None, "output": str(out / "notebooks" / f"{run.id}.ipynb"),
                "output_rel": f"notebooks/{run.id}.ipynb"}
    import papermill as pm

    from geardyn.pipeline import files
    nb_out = out / "notebooks" / f"{run.id}.ipynb"
    nb_out.parent.mkdir(parents=True, exist_ok=True)
    tmp = nb_out.with_name(f".{run.id}.{os.getpid()}.tmp.ipynb")
    claims_json = out / "claims" / f"{run.id}.json"
    if claims_json.exists():  # a failed run must not leave the previous run's claims
        claims_json.unlink()
    params = dict(run.params, quick=bool(quick), out_dir=str(out), cache_dir=str(cache_dir),
                  use_cache=bool(use_cache), run_id=run.id)
    info = {"run": run.id, "notebook": run.notebook, "output": str(nb_out),
            "output_rel": f"notebooks/{run.id}.ipynb", "status": "ok", "error": None}
    t0 = time.perf_counter()
    try:
        # kernel "python3" is launched with sys.executable of this process (jupyter_client
        # replaces the kernelspec's "python"), so the notebooks see this environment.
        pm.execute_notebook(str(NOTEBOOK_DIR / run.notebook), str(tmp), parameters=params,
                            kernel_name="python3", cwd=str(NOTEBOOK_DIR), progress_bar=False,
                            log_output=False)
    except KeyboardInterrupt:
        tmp.unlink(missing_ok=True)
        raise
    except Exception as exc:  # papermill.PapermillExecutionError or kernel trouble
        info["status"] = "failed"
        ename = getattr(exc, "ename", type(exc).__name__)
        evalue = getattr(exc, "evalue", str(exc))
        info["error"] = f"{ename}: {evalue}\n" + "".join(
            traceback.format_exception_only(type(exc), exc))[-4000:]
    info["seconds"] = time.perf_counter() - t0
    if tmp.exists():
        os.replace(tmp, nb_out)
    keyfile = out / "notebooks" / f".{run.id}.key"
    if info["status"] == "ok":
        files.atomic_write_text(keyfile, run_key(run, quick) + "\n")
    else:
        keyfile.unlink(missing_ok=True)
    return info


def parse_args(argv=None):
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        epilog="Exit status: 0 if every selected notebook ran and every claim check could "
               "be evaluated (claims that are not reproduced are reported in REPORT.md, "
               "they are results, not failures); 1 if a notebook failed to run or a claim "
               "check errored; with --strict also 1 if a claim measured in this run is "
               "not reproduced.",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="coarse grids (minutes instead of the full run; statuses indicative)")
    ap.add_argument("--only", metavar="IDS",
                    help="comma-separated figure ids, e.g. fig05,fig11 (see --list)")
    ap.add_argument("--jobs", "-j", type=int, default=min(4, os.cpu_count() or 1),
                    help="notebook runs in parallel processes (default: %(default)s)")
    ap.add_argument("--list", action="store_true", help="list the notebook runs and exit")
    ap.add_argument("--out", default=str(ROOT / "paper_figures"),
                    help="output folder (default: paper_figures/)")
    ap.add_argument("--cache-dir", default=None,
                    help="result cache folder (default: OUT/.cache)")
    ap.add_argument("--no-cache", action="store_true",
                    help="recompute everything (implies --force)")
    ap.add_argument("--force", action="store_true",
                    help="re-execute notebooks even when up to date (results still come "
                         "from the cache unless --no-cache)")
    ap.add_argument("--strict", action="store_true",
                    help="also exit 1 when a claim measured in this run is not reproduced")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error("--jobs: must be at least 1")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.list:
        print(f"{'run':7s} {'notebook':34s} {'--only ids':40s} parameters")
        for r in RUNS:
            print(f"{r.id:7s} {r.notebook:34s} {','.join(r.covers):40s} "
                  f"{ {k: v for k, v in r.params.items() if k != 'labels'} }")
        return 0
    runs = select_runs(args.only)
    out = Path(args.out).resolve()
    cache_dir = Path(args.cache_dir).resolve() if args.cache_dir else out / ".cache"
    out.mkdir(parents=True, exist_ok=True)
    from tqdm import tqdm

    from geardyn.pipeline import report

    order = sorted(runs, key=lambda r: -r.cost)
    mode = "quick" if args.quick else "full"
    print(f"reproduce.py: {len(runs)} notebook run(s), {mode} mode, {args.jobs} job(s), "
          f"output {out}, cache {'off' if args.no_cache else cache_dir}", flush=True)
    t_start = time.perf_counter()
    results = []
    bar = tqdm(total=len(runs), unit="nb", disable=not sys.stderr.isatty())

    def done(info):
        results.append(info)
        bar.update(1)
        msg = (f"[{len(results)}/{len(runs)}] {info['run']:6s} {info['status']:10s} "
               f"{info['seconds']:7.1f} s  -> {info['output_rel']}")
        if info["status"] == "failed":
            msg += "\n    " + ((info["error"] or "").splitlines() or ["(no message)"])[0]
        tqdm.write(msg) if not bar.disable else print(msg, flush=True)

    call = dict(out_dir=str(out), quick=args.quick, cache_dir=str(cache_dir),
                use_cache=not args.no_cache, force=args.force or args.no_cache)
    if args.jobs == 1 or len(runs) == 1:
        for r in order:
            print(f"       {r.id:6s} started ({r.notebook})", flush=True)
            done(execute(r, **call))
    else:
        with cf.ProcessPoolExecutor(max_workers=min(args.jobs, len(runs))) as pool:
            futs = {pool.submit(execute, r, **call): r for r in order}
            try:
                for f in cf.as_completed(futs):
                    try:
                        info = f.result()
                    except Exception as exc:  # the worker process itself died
                        r = futs[f]
                        info = {"run": r.id, "notebook": r.notebook, "status": "failed",
                                "seconds": float("nan"), "error": repr(exc),
                                "output": "", "output_rel": f"notebooks/{r.id}.ipynb"}
                    done(info)
            except KeyboardInterrupt:
                for f in futs:
                    f.cancel()
                raise
    bar.close()
    results.sort(key=lambda i: [r.id for r in RUNS].index(i["run"]))
    path = report.write_report(out, results)
    st = report.claims_status(out)
    ran = {i["run"] for i in results if i["status"] in ("ok", "up to date")}
    mine = st[st["run"].isin(ran)]
    counts = mine["status"].value_counts().to_dict()
    print(f"claims measured in this run: " + ", ".join(
        f"{counts.get(s, 0)} {s}" for s in report.STATUSES if s != "not run")
          + f"; report: {path}; total {time.perf_counter() - t_start:.1f} s", flush=True)
    problems = report.exit_problems(out, results)
    if args.strict:
        problems += [f"claim {c} not reproduced (--strict)"
                     for c in mine.loc[mine["status"] == "not reproduced", "id"]]
    for p in problems:
        print(f"FAILED: {p}", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
