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

``--quick``: coarse checks, same HBM results: NS at 7 frequencies (0.86-0.98) instead of
51 for Figs. 3/4, no N_max = 12 comparison and no true-orbit traces, Fig. 5 without
N_max = 12, no NS sweeps for Figs. 6-10, the bifurcation NS cross-checks at the nominal ratio only and no NS threshold scan, the
HBM rattle maps on 6 x 11 instead of 31 x 101 points and the NS one on 3 x 4 instead of 11 x 26;
statuses are then indicative only.

Each notebook run executes in a worker process of its own (``geardyn.pipeline.runner``)
into a staging folder; its outputs replace the previous ones only when it completed. One
"started" and one "finished" line per run, a "still running" line every minute. Ctrl-C,
SIGINT or SIGTERM: no further run starts, the runs in flight are stopped (kernels
included) within seconds, one line says what was stopped and what is complete, and the
next invocation resumes (complete runs are up to date). Workers exit when reproduce.py
dies, even by SIGKILL. Dates, wall times and cache hits go to ``<out>/run.log`` (not
tracked); the tracked outputs change only when the results do.

``--check``: the selected runs again, into a temporary folder (through the cache), compared
with the committed outputs quantity by quantity, each within the tolerance of its kind (HBM
values tight, NS periodic motions to the NS tolerance, chaotic motions by their statistics,
located points to their location tolerance, claim statuses equal; wall times not compared:
``geardyn/pipeline/check.py``). One table: what agrees, what moved within its tolerance,
what moved beyond it; exit status 1 only for the last. CSV outputs carry 8 significant
digits: their rounding stays a tenth of the tightest tolerance (HBM, 1e-6 of the scale).

Exit status: 0 when every notebook ran and every claim check could be evaluated, even if
some claims are *not reproduced*: that is a finding, reported as such in REPORT.md, not a
malfunction. 1 when a notebook failed to run (an exception) or a claim check errored.
With ``--strict`` a claim measured as not reproduced also gives exit status 1. 2 for a
bad option or output folder (one line; nothing is written). 130 / 143 when interrupted
by SIGINT / SIGTERM.

``--jobs N`` above the CPU count (``os.cpu_count()``) is capped at it, with a one-line
note; ``--list`` lists the runs ``--only`` selects (all without it).
"""
from __future__ import annotations

if __name__ == "__main__":   # an interrupt before the runs start (imports): one line, no traceback
    import signal as _signal
    import sys as _sys

    def _early_stop(signum, frame):
        print(f"reproduce.py: interrupted by {_signal.Signals(signum).name} before any run "
              "started", file=_sys.stderr, flush=True)
        _sys.exit(128 + signum)
    for _s in (_signal.SIGINT, _signal.SIGTERM):
        _signal.signal(_s, _early_stop)

import argparse
import dataclasses
import os
import signal
import sys
import time
from pathlib import Path

import geardyn  # noqa: E402,F401  (first: sets one BLAS thread, inherited by the notebook kernels)

ROOT = Path(__file__).resolve().parent
NOTEBOOK_DIR = ROOT / "notebooks"

# --quick, described in these words here (--help), in the module docstring and the README
QUICK_HELP = ("coarse checks, same HBM results: NS at 7 frequencies (0.86-0.98) instead of "
              "51 for Figs. 3/4, no N_max = 12 comparison and no true-orbit traces, Fig. 5 "
              "without N_max = 12, no NS sweeps for Figs. 6-10, "
              "the bifurcation NS cross-checks at the nominal ratio only and no NS "
              "threshold scan, the HBM rattle maps on 6 x 11 instead of 31 x 101 points and "
              "the NS one on 3 x 4 instead of 11 x 26; "
              "statuses are then indicative only")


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
    # the same T_Du map on a coarser grid by the auto method, geardyn's default: HBM where a
    # solution is a quiet motion, NS (the physical rattle power) elsewhere - where the HBM
    # solutions are not motions (docs/model.md, sections 19-20); checked against the
    # brute-force NS map of the same grid by benchmarks/bench_maps.py
    Run("fig_map_T_Du_auto", RATTLE_MAPS, dict(figure="fig_map_T_Du_auto", parameter="T_Du",
                                               ratio_start=0.5, ratio_end=2.0, method="auto",
                                               map_options={"stability": "floquet"},
                                               n_ratios=11, n_wbar=26, quick_n_ratios=3,
                                               quick_n_wbar=4),
        ("fig_map_t_du_auto",), 14.0, ("fig_map_T_Du_auto.nc",
                                      "fig_map_T_Du_auto_thresholds.csv")),
)


def known_ids() -> dict:
    """Every id accepted by --only (in lower case: --only ignores case) -> its run."""
    return {c.lower(): r for r in RUNS for c in (r.id,) + r.covers}


def select_runs(only: str | None) -> list[Run]:
    """The runs named by ``--only`` (all when not given; ids in any case), in the order
    of ``RUNS``. Raises ValueError for an empty or unknown id (as given), with the known
    ones."""
    if only is None:
        return list(RUNS)
    known = known_ids()
    wanted = [w.strip() for w in only.split(",") if w.strip()]
    if not wanted:
        raise ValueError(f"--only: no run id given (known: {', '.join(sorted(known))})")
    bad = [w for w in wanted if w.lower() not in known]
    if bad:
        raise ValueError(f"--only: unknown id(s) {', '.join(bad)}; known: "
                         f"{', '.join(sorted(known))}")
    ids = {known[w.lower()].id for w in wanted}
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


# ------------------------------------------------------------------- checking --out
PSEUDO_FILESYSTEMS = {"proc", "sysfs", "devtmpfs", "devpts", "cgroup", "cgroup2", "debugfs",
                      "tracefs", "securityfs", "pstore", "bpf", "configfs", "fusectl",
                      "mqueue", "binfmt_misc", "autofs", "efivarfs", "nsfs", "rpc_pipefs"}


def _filesystem_type(path: Path) -> str | None:
    """Linux: the type of the file system holding ``path`` (from /proc/self/mountinfo)."""
    try:
        lines = Path("/proc/self/mountinfo").read_text().splitlines()
    except OSError:
        return None
    best, kind = "", None
    p = str(path)
    for line in lines:
        left, _, right = line.partition(" - ")
        fields = left.split()
        if len(fields) < 5 or not right:
            continue
        mount = fields[4].replace("\\040", " ")
        if (p == mount or p.startswith(mount.rstrip("/") + "/")) and len(mount) >= len(best):
            best, kind = mount, right.split()[0]
    return kind


def check_folder(option: str, value: str) -> Path:
    """``value`` as an absolute folder path that exists or can be created, without creating
    it; a ValueError naming ``option`` otherwise."""
    if not value or not value.strip():
        raise ValueError(f"{option}: empty path")
    path = Path(value).expanduser()
    path = Path(os.path.abspath(path))
    if path.exists() and not path.is_dir():
        raise ValueError(f"{option}: {value} exists and is not a folder")
    probe = path
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"{option}: {value} cannot be a folder ({probe} is not a folder)")
    kind = _filesystem_type(probe.resolve())
    if kind in PSEUDO_FILESYSTEMS:
        raise ValueError(f"{option}: {value} cannot be a folder ({probe} is on the {kind} "
                         "pseudo file system)")
    if not os.access(probe, os.W_OK | os.X_OK):
        what = "is not writable" if probe == path else f"cannot be created in {probe}"
        raise ValueError(f"{option}: {value} {what} (permission denied)")
    return path


# ------------------------------------------------------------------------- the runs
def _repr_path(path: Path) -> str:
    """How the notebooks are given (and the executed copies record) a path: relative to
    the notebooks' folder (their working directory) when inside the repository."""
    try:
        path.relative_to(ROOT)
    except ValueError:
        return str(path)
    return os.path.relpath(path, NOTEBOOK_DIR)


def worker_spec(run: Run, out: Path, cache_dir: Path, quick: bool, use_cache: bool) -> dict:
    from geardyn.pipeline import runner
    staging = out / runner.STAGING / run.id   # + ".<n>.<pid of reproduce.py>" at launch
    return {"run": run.id, "notebook": run.notebook,
            "notebook_path": str(NOTEBOOK_DIR / run.notebook), "out": str(out),
            "staging": str(staging), "out_repr": _repr_path(out),
            "cache_dir": str(cache_dir), "cache_repr": _repr_path(cache_dir),
            "cwd": str(NOTEBOOK_DIR), "root": str(ROOT), "key": run_key(run, quick),
            "expected": list(run.expected_outputs()), "parent": os.getpid(),
            "quick": bool(quick), "use_cache": bool(use_cache), "params": dict(run.params)}


def _launch(spec: dict, out: Path, n: int):
    from geardyn.pipeline import runner
    staging = Path(spec["staging"] + f".{n}.{os.getpid()}")   # unique; a stale one: dead pid
    spec = dict(spec, staging=str(staging), staging_param=_repr_path(staging))
    spec["params"] = dict(spec["params"], quick=spec["quick"], out_dir=spec["staging_param"],
                          cache_dir=spec["cache_repr"], use_cache=spec["use_cache"],
                          run_id=spec["run"])
    return runner.start(spec, out / ".logs" / f"{spec['run']}.log")


class Interrupted(Exception):
    pass


def _fmt(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds >= 10 else f"{seconds:.1f} s"


def execute_all(runs: list[Run], out: Path, cache_dir: Path, quick: bool, use_cache: bool,
                jobs: int, progress_every: float, say) -> tuple[list, dict | None]:
    """Run ``runs`` (most expensive first) in at most ``jobs`` workers. Returns (infos,
    interruption): interruption is None, or what was stopped when a SIGINT/SIGTERM/SIGHUP
    arrived (no run is started after it; the runs in flight are stopped)."""
    from geardyn.pipeline import runner

    pending = sorted(runs, key=lambda r: -r.cost)
    running: dict[str, tuple] = {}
    infos, caught = [], []
    total = len(runs)

    def on_signal(signum, frame):
        caught.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in runner.STOP_SIGNALS}
    try:
        n = 0
        while (pending or running) and not caught:
            while pending and len(running) < jobs and not caught:
                r = pending.pop(0)
                n += 1
                w = _launch(worker_spec(r, out, cache_dir, quick, use_cache), out, n)
                running[r.id] = (r, w, w.started)
                say(f"       {r.id:6s} started ({r.notebook})")
            time.sleep(0.1)
            for rid, (r, w, last) in list(running.items()):
                rc = w.poll()
                if rc is None:
                    if time.monotonic() - last >= progress_every:
                        cell = f", cell {w.cell[0]}/{w.cell[1]}" if w.cell else ""
                        say(f"       {rid:6s} still running, {w.seconds:.0f} s{cell}")
                        running[rid] = (r, w, time.monotonic())
                    continue
                del running[rid]
                info = w.result or {
                    "run": rid, "notebook": r.notebook, "status": "failed", "problems": [],
                    "seconds": w.seconds, "output": "", "output_rel": "(no executed copy)",
                    "error": f"the worker process exited with status {rc} without a result"}
                info["seconds"] = w.seconds
                info["log"] = str(w.log)
                infos.append(info)
                for p in info.get("problems") or []:
                    say(f"       {rid:6s} {p}")
                msg = (f"[{len(infos)}/{total}] {rid:6s} finished in {_fmt(info['seconds'])}: "
                       f"{info['status']}  -> {info['output_rel']}")
                if info["status"] == "failed":
                    msg += "\n    " + ((info["error"] or "").splitlines() or ["(no message)"])[0]
                    msg += f"\n    (log: {_repr_path(Path(w.log))})"
                say(msg)
        if not caught:
            return infos, None
        stopped = sorted(running)
        left = runner.stop_all([w for _, w, _ in running.values()])
        return infos, {"signal": caught[0], "stopped": stopped,
                       "not_started": [r.id for r in pending], "survivors": left}
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def _remove_temporaries(folders, since: float) -> None:
    """Temporary files of atomic writes cut short by the interruption (our workers are
    gone: whatever is left newer than the invocation is theirs)."""
    for d in folders:
        if not d.is_dir():
            continue
        for f in d.rglob(".*.tmp*"):
            try:
                if f.is_file() and f.stat().st_mtime >= since:
                    f.unlink()
            except OSError:
                pass


def write_run_log(out: Path, started: str, args, results: list, interruption, total: float):
    """``<out>/run.log`` (not tracked): what this invocation did, with its times."""
    from geardyn.pipeline import files
    lines = [f"reproduce.py started {started}, {'quick' if args.quick else 'full'} mode, "
             f"{args.jobs} job(s), python {sys.executable}, total {total:.1f} s", ""]
    lines.append(f"{'run':7s} {'status':11s} {'wall s':>8s} {'hits':>5s} {'misses':>6s} "
                 f"{'computed s':>10s}  executed copy / error")
    for i in results:
        c = i.get("cache") or {}
        lines.append(f"{i['run']:7s} {i['status']:11s} {i.get('seconds', 0.0):8.1f} "
                     f"{c.get('hits', ''):>5} {c.get('misses', ''):>6} "
                     f"{c.get('computed_seconds', float('nan')):10.1f}  {i['output_rel']}")
        for p in i.get("problems") or []:
            lines.append(f"        {p}")
        if i.get("execution"):
            lines.append("        " + ", ".join(f"{k} {v}" for k, v in i["execution"].items()))
        if i["status"] == "failed":
            lines += ["        " + e for e in (i.get("error") or "").splitlines()[:20]]
            lines.append(f"        log: {i.get('log', '')}")
    if interruption:
        lines += ["", f"interrupted by {signal.Signals(interruption['signal']).name}: stopped "
                  f"{', '.join(interruption['stopped']) or 'none'}; not started "
                  f"{', '.join(interruption['not_started']) or 'none'}"]
    files.atomic_write_text(out / "run.log", "\n".join(lines) + "\n")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def parse_args(argv=None):
    ap = _Parser(
        prog="reproduce.py",
        description=__doc__.split("\n\n")[0],
        epilog="Exit status: 0 if every selected notebook ran and every claim check could "
               "be evaluated (claims that are not reproduced are reported in REPORT.md, "
               "they are results, not failures); 1 if a notebook failed to run or a claim "
               "check errored; with --strict also 1 if a claim measured in this run is "
               "not reproduced; 2 for a bad option (nothing is written); 130 / 143 when "
               "interrupted by SIGINT (Ctrl-C) / SIGTERM (the runs in flight are stopped, "
               "the outputs of complete runs kept; run again to resume).",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help=QUICK_HELP)
    ap.add_argument("--only", metavar="IDS",
                    help="comma-separated figure ids, e.g. fig05,fig11 (see --list)")
    ap.add_argument("--jobs", "-j", type=int, default=min(4, os.cpu_count() or 1),
                    help="notebook runs in parallel processes, at most the CPUs of this "
                         f"machine ({os.cpu_count() or 1}; default: %(default)s)")
    ap.add_argument("--list", action="store_true",
                    help="list the notebook runs (those of --only when given) and exit")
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
    ap.add_argument("--check", action="store_true",
                    help="recompute the selected runs (through the cache) into a temporary "
                         "folder and compare them with the committed outputs (git HEAD's "
                         "paper_figures/, or --against) quantity by quantity, each within "
                         "the tolerance of its kind (geardyn/pipeline/check.py); prints one "
                         "table; exit 1 when something moved beyond its tolerance; the "
                         "output folder is not touched")
    ap.add_argument("--against", metavar="DIR", default=None,
                    help="with --check: the folder to compare with (default: the committed "
                         "paper_figures/; required with --quick, whose outputs are not "
                         "committed)")
    ap.add_argument("--hysteresis", choices=("printed", "symmetric"), default="printed",
                    help="the reading of Eq. (6) every run uses: 'printed' (the paper's "
                         "equation, the default) or 'symmetric' (its rate-independent "
                         "offsets dropped; docs/model.md, section 5) - for a comparison "
                         "into another --out folder")
    ap.add_argument("--progress-every", type=float, default=60.0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error(f"--jobs: must be at least 1, got {args.jobs}")
    if not args.progress_every > 0:
        ap.error("--progress-every: must be positive")
    try:
        args.runs = select_runs(args.only)
    except ValueError as exc:
        ap.error(str(exc))
    if args.hysteresis != "printed":      # a parameter of every run (and of its cache key)
        args.runs = [dataclasses.replace(r, params=dict(r.params, hysteresis=args.hysteresis))
                     for r in args.runs]
    if args.against is not None and not args.check:
        ap.error("--against: only with --check")
    if args.check and args.quick and args.against is None:
        ap.error("--check --quick: the committed outputs are a full run; give --against "
                 "the folder of a quick run")
    if args.against is not None and not Path(args.against).is_dir():
        ap.error(f"--against: {args.against} is not a folder")
    if not args.list:
        try:
            args.out = check_folder("--out", args.out)
            args.cache_dir = check_folder("--cache-dir", args.cache_dir) if args.cache_dir \
                else args.out / ".cache"
        except ValueError as exc:
            ap.error(str(exc))
    cpus = os.cpu_count() or 1
    if args.jobs > cpus:   # more notebook runs at once than CPUs only slows each down
        print(f"reproduce.py: note: --jobs {args.jobs} capped at {cpus}, the number of CPUs "
              "of this machine", file=sys.stderr, flush=True)
        args.jobs = cpus
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.list:
        w = max(7, *(len(r.id) for r in args.runs))
        print(f"{'run':{w}s} {'notebook':34s} {'--only ids':40s} parameters")
        for r in args.runs:
            print(f"{r.id:{w}s} {r.notebook:34s} {','.join(r.covers):40s} "
                  f"{ {k: v for k, v in r.params.items() if k != 'labels'} }")
        return 0
    import datetime as _dt

    from geardyn.pipeline import report, runner

    def say(msg):
        print(msg, flush=True)

    if args.check:
        return check(args, say)

    runs, out, cache_dir = args.runs, args.out, args.cache_dir
    t_start, wall_start = time.perf_counter(), time.time()
    started = _dt.datetime.now().isoformat(timespec="seconds")
    out.mkdir(parents=True, exist_ok=True)
    runner.clean_stale_staging(out)
    mode = "quick" if args.quick else "full"
    force = args.force or args.no_cache
    fresh = [r for r in runs if not force and up_to_date(r, out, args.quick)]
    todo = [r for r in runs if r not in fresh]
    say(f"reproduce.py: {len(runs)} notebook run(s), {mode} mode, {args.jobs} job(s), "
        f"output {out}, cache {'off' if args.no_cache else cache_dir}")
    if fresh:
        say(f"       up to date (not re-run): {', '.join(r.id for r in fresh)}")
    results, interruption = execute_all(todo, out, cache_dir, args.quick, not args.no_cache,
                                        args.jobs, args.progress_every, say)
    results += [{"run": r.id, "notebook": r.notebook, "status": "up to date",
                 "seconds": 0.0, "error": None, "output_rel": f"notebooks/{r.id}.ipynb",
                 "output": str(out / "notebooks" / f"{r.id}.ipynb")} for r in fresh]
    results.sort(key=lambda i: [r.id for r in RUNS].index(i["run"]))
    runner.clean_stale_staging(out)
    if interruption:
        _remove_temporaries([out, cache_dir], wall_start - 1.0)
        write_run_log(out, started, args, results, interruption,
                      time.perf_counter() - t_start)
        name = signal.Signals(interruption["signal"]).name
        done = [i["run"] for i in results if i["status"] in ("ok", "up to date")]
        say(f"reproduce.py: interrupted by {name} after {time.perf_counter() - t_start:.0f} s: "
            f"stopped {', '.join(interruption['stopped']) or 'nothing in flight'}"
            f"{'; not started ' + ', '.join(interruption['not_started']) if interruption['not_started'] else ''}"
            f"; complete: {', '.join(done) or 'none'} (outputs of complete runs kept; run "
            "again to resume)"
            + (f"; WARNING: processes {interruption['survivors']} did not stop"
               if interruption["survivors"] else ""))
        return 128 + int(interruption["signal"])
    # an interrupt from here on (report, summary): the runs are complete, one line, no traceback
    def _late_stop(signum, frame):
        print(f"reproduce.py: interrupted by {signal.Signals(signum).name} while writing the "
              "report (every run is complete: run again to write it)", file=sys.stderr,
              flush=True)
        sys.exit(128 + signum)
    for s in runner.STOP_SIGNALS:
        signal.signal(s, _late_stop)
    path = report.write_report(out, results)
    st = report.claims_status(out)
    counts = st["status"].value_counts().to_dict()
    overall = ", ".join(f"{counts.get(s, 0)} {s}" for s in report.STATUSES)
    ran = {i["run"] for i in results if i["status"] == "ok"}
    selected = {i["run"] for i in results if i["status"] in ("ok", "up to date")}
    total = time.perf_counter() - t_start
    write_run_log(out, started, args, results, None, total)
    if not todo:
        say(f"up to date: nothing re-run ({len(fresh)} run(s) unchanged); claims: {overall}; "
            f"report: {path}; total {total:.1f} s")
    else:
        mine = st[st["run"].isin(ran)]["status"].value_counts().to_dict()
        say(f"claims measured in this run ({len(ran)} of {len(runs)} run(s) re-run): "
            + ", ".join(f"{mine.get(s, 0)} {s}" for s in report.STATUSES if s != "not run")
            + f"; all claims: {overall}; report: {path}; total {total:.1f} s")
    problems = report.exit_problems(out, results)
    if args.strict:
        mine = st[st["run"].isin(selected)]
        problems += [f"claim {c} not reproduced (--strict)"
                     for c in mine.loc[mine["status"] == "not reproduced", "id"]]
    for p in problems:
        print(f"FAILED: {p}", file=sys.stderr)
    return 1 if problems else 0


def check(args, say) -> int:
    """``--check``: the selected runs into a temporary folder (results through the cache, so
    a check right after a full run recomputes nothing), then every result file and claim
    status against the committed outputs, within the tolerances of
    :mod:`geardyn.pipeline.check`. The fresh outputs are kept (and named) when something
    moved beyond its tolerance, removed otherwise."""
    import shutil
    import tempfile

    from geardyn.pipeline import check as chk
    from geardyn.pipeline import report

    extracted = None
    if args.against is not None:
        ref = Path(args.against).resolve()
    else:
        ref = chk.committed_outputs(ROOT)
        if ref is None:
            say("reproduce.py --check: not a git checkout; comparing with "
                f"{_repr_path(args.out)} as it is")
            ref = args.out
        else:
            extracted = ref.parent
    fresh = Path(tempfile.mkdtemp(prefix="geardyn-check-"))
    keep = False
    try:
        say(f"reproduce.py --check: {len(args.runs)} notebook run(s) into {fresh}, "
            f"cache {'off' if args.no_cache else args.cache_dir}, against "
            f"{'the committed outputs (git HEAD)' if extracted else ref}")
        t0 = time.perf_counter()
        results, interruption = execute_all(args.runs, fresh, args.cache_dir, args.quick,
                                            not args.no_cache, args.jobs,
                                            args.progress_every, say)
        if interruption:
            say(f"reproduce.py --check: interrupted by "
                f"{signal.Signals(interruption['signal']).name}; nothing compared")
            return 128 + int(interruption["signal"])
        report.write_report(fresh, results)
        checks, statuses = chk.compare_folders(ref, fresh, only_new=args.only is not None)
        say(chk.table(checks, statuses))
        broken = [i["run"] for i in results if i["status"] != "ok"]
        bad = chk.failed(checks, statuses) or bool(broken)
        n = {o: sum(fc.n(o) for fc in checks) for o in ("equal", "within", "beyond")}
        say(f"reproduce.py --check: {n['equal']} quantities equal, {n['within']} moved "
            f"within their tolerance, {n['beyond']} beyond"
            + (f"; runs that failed: {', '.join(broken)}" if broken else "")
            + f"; {time.perf_counter() - t0:.0f} s")
        keep = bad
        if bad:
            say(f"reproduce.py --check: the fresh outputs are kept in {fresh}")
        return 1 if bad else 0
    finally:
        if not keep:
            shutil.rmtree(fresh, ignore_errors=True)
        if extracted is not None:
            shutil.rmtree(extracted, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
