"""reproduce.py end to end (quick mode, every notebook run) into a temporary folder:
interrupts (Ctrl-C, SIGINT, SIGTERM, SIGKILL) stop it promptly with no process left and
no complete output lost, the resumed run completes, every output exists, the report
parses and every claim was judged, a rerun is "up to date" and leaves a git checkout of
the outputs clean (also when every notebook is re-executed from the cache), and bad
options give one line, exit status 2 and write nothing.

The quick reproduction runs once per session (fixture ``quick_run``, ~2-4 min on 2
cores): it is interrupted four times on its way (each signal sent early, so the
interrupts cost seconds) and then completed; the other tests read its outputs.
"""
import hashlib
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pandas as pd
import pytest

from geardyn.pipeline import claims, plotting, report

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import reproduce  # noqa: E402

RUN_IDS = [r.id for r in reproduce.RUNS]
EXIT_WITHIN = 10.0     # s from the signal to reproduce.py's exit (a few s expected)
GONE_WITHIN = 10.0     # s from the signal until no process of the run is left


def _tagged(tag):
    """Living processes (not zombies) whose environment carries ``tag``: reproduce.py,
    its workers and their kernels all inherit it."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            if tag.encode() not in (d / "environ").read_bytes():
                continue
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue
        if state not in ("Z", "X"):
            pids.append(int(d.name))
    return pids


def _reproduce(out, *extra):
    return [sys.executable, str(ROOT / "reproduce.py"), "--quick", "--out", str(out),
            "--jobs", "2", *extra]


def _interrupt(out, sig, *extra, after="started", to_group=False):
    """Start reproduce.py, send ``sig`` once a stdout line contains ``after``; returns
    (return code, seconds to exit, seconds until no process of it was left, survivors,
    stdout, stderr)."""
    tag = uuid.uuid4().hex
    env = dict(os.environ, GEARDYN_TEST_TAG=tag)
    proc = subprocess.Popen(_reproduce(out, *extra), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env=env, cwd=ROOT)
    lines = []
    deadline = time.monotonic() + 900
    for line in proc.stdout:
        lines.append(line)
        if after in line or time.monotonic() > deadline:
            break
    assert any(after in x for x in lines), "".join(lines)
    t0 = time.monotonic()
    if to_group:
        os.killpg(proc.pid, sig)        # what the terminal does on Ctrl-C
    else:
        os.kill(proc.pid, sig)
    try:
        rest, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        rest, err = proc.communicate()
    t_exit = time.monotonic() - t0
    left = _tagged(tag)
    while left and time.monotonic() - t0 < GONE_WITHIN + 5:
        time.sleep(0.2)
        left = _tagged(tag)
    t_gone = time.monotonic() - t0
    for p in left:                       # do not leave them to the rest of the suite
        try:
            os.kill(p, signal.SIGKILL)
        except OSError:
            pass
    return proc.returncode, t_exit, t_gone, left, "".join(lines) + rest, err


def _digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _complete_runs(out):
    return sorted(r.id for r in reproduce.RUNS if reproduce.up_to_date(r, Path(out), True))


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_figures")
    interrupts = {}
    # 1. Ctrl-C (SIGINT to the process group) once the first run has finished
    interrupts["ctrl-c"] = _interrupt(out, signal.SIGINT, after="[1/", to_group=True)
    done = _complete_runs(out)
    snapshot = {f: _digest(out / f) for r in reproduce.RUNS if r.id in done
                for f in r.expected_outputs()}
    # 2. SIGTERM to the PID while a complete run is re-executed (--force): its outputs stay
    first = done[0] if done else "fig02"
    interrupts["sigterm"] = _interrupt(out, signal.SIGTERM, "--force", "--only", first)
    after_term = {f: _digest(out / f) for f in snapshot if (out / f).is_file()}
    # 3. SIGINT to the PID only, 4. SIGKILL: the workers notice their parent is gone
    interrupts["sigint"] = _interrupt(out, signal.SIGINT)
    interrupts["sigkill"] = _interrupt(out, signal.SIGKILL)
    # the resumed run completes
    proc = subprocess.run(_reproduce(out), capture_output=True, text=True, timeout=1500,
                          cwd=ROOT)
    return dict(out=out, proc=proc, interrupts=interrupts, done=done, snapshot=snapshot,
                after_term=after_term)


@pytest.mark.parametrize("kind, code", [("ctrl-c", 130), ("sigterm", 143),
                                        ("sigint", 130), ("sigkill", -signal.SIGKILL)])
def test_interrupt_stops_promptly_and_leaves_no_process(quick_run, kind, code):
    rc, t_exit, t_gone, left, stdout, stderr = quick_run["interrupts"][kind]
    assert rc == code, stdout + stderr
    assert t_exit < EXIT_WITHIN, (t_exit, stdout)
    assert not left and t_gone < GONE_WITHIN, (left, t_gone)
    assert "Traceback" not in stderr and "Traceback" not in stdout, stderr
    if kind != "sigkill":
        msg = [x for x in stdout.splitlines() if x.startswith("reproduce.py: interrupted")]
        assert len(msg) == 1 and "stopped" in msg[0] and "complete:" in msg[0], stdout
        assert msg[0] == stdout.strip().splitlines()[-1]
        # no run was started after the signal: those not started never said "started"
        queued = msg[0].split("; not started ")[1].split(";")[0].split(", ") \
            if "; not started " in msg[0] else []
        started = {x.split()[0] for x in stdout.splitlines() if x.endswith(".ipynb)")
                   and " started (" in x}
        assert not started & set(queued), stdout
        if kind == "ctrl-c":
            assert queued, stdout


def test_interrupt_keeps_complete_outputs_and_the_next_run_resumes(quick_run):
    out, done = quick_run["out"], quick_run["done"]
    assert done, "the first run should have completed before the Ctrl-C"
    assert quick_run["after_term"] == quick_run["snapshot"]   # nothing lost or altered
    stdout = quick_run["proc"].stdout
    assert "up to date (not re-run): " in stdout
    skipped = stdout.split("up to date (not re-run): ")[1].splitlines()[0].split(", ")
    assert set(done) <= set(skipped)
    assert not (out / ".staging").exists()
    assert not [p for p in out.rglob("*") if ".tmp" in p.name], "temporary files left"


def test_exit_status_and_progress(quick_run):
    out, proc = quick_run["out"], quick_run["proc"]
    assert proc.returncode == 0, proc.stdout[-5000:] + proc.stderr[-5000:]
    n = len(RUN_IDS) - len(quick_run["done"])
    assert f"[{n}/{n}]" in proc.stdout
    for rid in set(RUN_IDS) - set(quick_run["done"]):   # one started, one finished line
        assert sum(f" {rid:6s} started" in x for x in proc.stdout.splitlines()) == 1, rid
        assert sum(f"] {rid:6s} finished in " in x for x in proc.stdout.splitlines()) == 1
    assert "TCP" not in proc.stdout + proc.stderr and "Traceback" not in proc.stderr


def test_outputs_exist(quick_run):
    out = quick_run["out"]
    names = ["REPORT.md", "natural_frequencies.csv", "timing.json", "fig04.png", "fig04.pdf",
             "fig04.csv", "fig04.json", "fig05_convergence.csv"] + \
        [f"table{i}.{ext}" for i in (1, 2, 3, 4) for ext in ("csv", "md")]
    for rid in RUN_IDS:
        names += [f"{rid}.{e}" for e in ("png", "pdf", "csv", "json")]
        names += [f"notebooks/{rid}.ipynb", f"claims/{rid}.json"]
    for name in names:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not list(out.rglob("*.tmp*")), "temporary files left behind"
    # figure metadata: every parameter that produced it, embedded in the PNG too
    meta = json.loads((out / "fig02.json").read_text())
    assert meta["settings"]["parameters"]["k_C"] == [10.1, 61.8, 595.8, 1838.0]
    assert plotting.read_png_metadata(out / "fig02.png") == meta
    assert b"code_version" in (out / "fig02.pdf").read_bytes()
    for rid in RUN_IDS:
        assert plotting.read_png_metadata(out / f"{rid}.png")["settings"], rid
    # the notebook kernel ran on this interpreter (so a fresh venv needs nothing else):
    # its path is in the untracked companion, the tracked claims name only its version
    assert json.loads((out / "claims" / ".fig02.run.json").read_text())["python"] == \
        sys.executable
    assert json.loads((out / "claims" / "fig02.json").read_text())["python"] == \
        f"{platform.python_implementation()} {platform.python_version()}"
    t2 = pd.read_csv(out / "table2.csv")
    assert t2.loc[t2.symbol == "I_f", "value"].item() == pytest.approx(0.138)
    # every plotted series of a frequency response figure covers omega_bar, in mm
    d6 = pd.read_csv(out / "fig06.csv")
    assert set(d6["series"]) == {"Case I", "Case II", "Case III", "Case IV"}
    assert d6["x"].between(0.7, 1.1).all() and d6["d4_max"].abs().max() < 1.0
    # Fig. 4: HBM and NS on the same time samples, two panels (up, down)
    d4 = pd.read_csv(out / "fig04.csv")
    assert d4["panel"].nunique() == 2 and d4[["HBM d4 (mm)", "NS d4 (mm)"]].notna().all().all()
    # timing measured in this run, both computations positive
    t = json.loads((out / "timing.json").read_text())
    assert t["hbm_seconds"] > 0 and t["ns_seconds"] > 0 and t["quick"] is True
    conv = pd.read_csv(out / "fig05_convergence.csv")
    assert [(int(a), int(b)) for a, b in zip(conv["N_max"], conv["eta"])] == \
        [(1, 1), (3, 1), (6, 1), (6, 2)]


def test_report_parses(quick_run):
    out = quick_run["out"]
    rows = report.parse_report(out / "REPORT.md")
    table = claims.load_claims()
    assert list(rows["id"]) == list(table["id"])
    st = dict(zip(rows["id"], rows["status"]))
    for cid in ("freq_f1", "freq_f2", "freq_f3"):
        assert st[cid].endswith("reproduced") and "not" not in st[cid], st[cid]
    measured = dict(zip(rows["id"], rows["measured"]))
    assert abs(float(measured["freq_f2"]) - 60.6) < 0.02 * 60.6
    # every claim was measured and judged: none left "not run", none errored
    assert not [c for c, s in st.items() if s.endswith("not run") or s.endswith("error")], st
    assert all(s.endswith("reproduced") for s in st.values())
    text = (out / "REPORT.md").read_text()
    for rid in RUN_IDS:
        assert f"![{rid}]({rid}.png)" in text, rid
    assert "1 min 29 s" in text and "## Notes from the notebook runs" in text
    # the timing table holds numbers measured here, not placeholders
    timing = text[text.index("## Computation time"):].split("##")[1]
    assert "not run" not in timing


def _gitignore_for_outputs(out):
    """The repository's .gitignore rules for paper_figures/, rebased onto ``out``."""
    rules = [line[len("paper_figures/"):] for line in
             (ROOT / ".gitignore").read_text().splitlines() if line.startswith("paper_figures/")]
    (out / ".gitignore").write_text("\n".join(rules) + "\n")


def _git(out, *args):
    return subprocess.run(["git", "-C", str(out), "-c", "user.name=t", "-c", "user.email=t@t",
                           *args], capture_output=True, text=True, check=True).stdout


def test_rerun_is_up_to_date_and_git_clean(quick_run):
    """A rerun with unchanged results changes no tracked file: neither a plain rerun
    ("up to date", nothing re-executed) nor a forced one (every notebook re-executed,
    results from the cache)."""
    out = quick_run["out"]
    _gitignore_for_outputs(out)
    _git(out, "init", "-q")
    _git(out, "add", "-A")
    _git(out, "commit", "-q", "-m", "outputs")
    tracked = _git(out, "ls-files").split()
    assert "REPORT.md" in tracked and "notebooks/fig05.ipynb" in tracked
    assert not [f for f in tracked if f.endswith((".log", ".key", ".run.json")) or
                f.startswith((".cache/", ".staging/", ".logs/"))], tracked
    again = subprocess.run(_reproduce(out), capture_output=True, text=True, timeout=600,
                           cwd=ROOT)
    assert again.returncode == 0, again.stdout + again.stderr
    last = again.stdout.strip().splitlines()[-1]
    assert last.startswith("up to date: nothing re-run") and "claims measured" not in last
    assert _git(out, "status", "--porcelain") == ""
    forced = subprocess.run(_reproduce(out, "--force"), capture_output=True, text=True,
                            timeout=1500, cwd=ROOT)
    assert forced.returncode == 0, forced.stdout + forced.stderr
    assert _git(out, "status", "--porcelain") == "", _git(out, "diff")[:5000]
    # no machine path in any tracked file
    for f in tracked:
        text = (out / f).read_bytes()
        for p in (str(ROOT), sys.prefix, str(out)):
            assert p.encode() not in text or f.endswith(".ipynb") and str(out) == p, (f, p)


def test_check_against_the_quick_outputs(quick_run, tmp_path):
    """``--check`` recomputes every run (through the cache) into a temporary folder and
    compares it with a reference, quantity by quantity: against a copy of the quick
    outputs with one HBM value moved by 1 % and a compute time doubled, exactly the HBM
    value is beyond its tolerance (exit 1), the time is not compared, every other file and
    claim status agrees, and the output folder is not touched."""
    out = quick_run["out"]
    ref = tmp_path / "ref"
    shutil.copytree(out, ref, ignore=shutil.ignore_patterns(".cache", ".git", ".staging"))
    d6 = pd.read_csv(ref / "fig06.csv")
    d6.loc[5, "d4_max"] *= 1.01
    d6.to_csv(ref / "fig06.csv", index=False)
    cl = json.loads((ref / "claims" / "fig03.json").read_text())
    cl["cache"]["seconds"] *= 2
    (ref / "claims" / "fig03.json").write_text(json.dumps(cl))
    before = {f: _digest(f) for f in out.rglob("*") if f.is_file() and ".cache" not in f.parts}
    proc = subprocess.run(_reproduce(out, "--check", "--against", str(ref), "--cache-dir",
                                     str(out / ".cache")),
                          capture_output=True, text=True, timeout=1500, cwd=ROOT)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    rows = {line.split("|")[1].strip(): [c.strip() for c in line.split("|")[2:6]]
            for line in proc.stdout.splitlines() if line.startswith("| ") and
            not line.startswith("| file")}
    assert set(rows) >= {f"{r}.csv" for r in RUN_IDS} | {f"claims/{r}.json" for r in RUN_IDS}
    assert rows["fig06.csv"][2] == "1", rows["fig06.csv"]
    assert {f: r for f, r in rows.items() if r[2] != "0"} == {"fig06.csv": rows["fig06.csv"]}
    assert int(rows["claims/fig03.json"][3]) > 0                     # times: not compared
    assert "claim statuses: 40 of 40 equal" in proc.stdout
    assert any(line.startswith("  fig06.csv: Case I") and "d4_max" in line
               for line in proc.stdout.splitlines()), proc.stdout
    kept = proc.stdout.split("the fresh outputs are kept in ")[1].split()[0]
    shutil.rmtree(kept)
    after = {f: _digest(f) for f in out.rglob("*") if f.is_file() and ".cache" not in f.parts}
    assert after == before


@pytest.mark.parametrize("option, value", [
    ("--out", "/proc/geardyn_x"), ("--out", "/dev/null/x"), ("--out", "FILE"),
    ("--out", ""), ("--only", ""), ("--only", ","), ("--only", "fig99"),
    ("--cache-dir", "/dev/null/c"), ("--jobs", "0"), ("--jobs", "x")])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, option, value):
    afile = tmp_path / "a_file"
    afile.write_text("x")
    value = str(afile) if value == "FILE" else value
    out = tmp_path / "never"
    args = [sys.executable, str(ROOT / "reproduce.py"), option, value]
    if option != "--out":
        args += ["--out", str(out)]
    bad = subprocess.run(args, capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert bad.returncode == 2, bad.stdout + bad.stderr
    lines = bad.stderr.strip().splitlines()
    assert len(lines) == 1 and option.lstrip("-").split("-")[0] in lines[0], bad.stderr
    assert bad.stdout == ""
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]
    if option == "--only" and value != "fig99":
        assert "known: fig02" in lines[0]


def test_list_and_bad_only():
    lst = subprocess.run([sys.executable, str(ROOT / "reproduce.py"), "--list"],
                         capture_output=True, text=True, cwd=ROOT)
    assert lst.returncode == 0
    for i in ["fig02", "fig03", "fig05"] + [f"fig{i:02d}" for i in range(6, 16)]:
        assert i in lst.stdout
    bad = subprocess.run([sys.executable, str(ROOT / "reproduce.py"), "--only", "fig99"],
                         capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode != 0 and "fig99" in bad.stderr
