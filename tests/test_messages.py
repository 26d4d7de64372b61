"""What the user is told, and when: bad ``client``/``n_workers`` of a rattle map refused
before any work or output, a script without the main guard failing in a few lines,
reproduce.py's ``--jobs`` and ``--list``/``--only``, the derived parameter fields refused
as such, and REPORT.md's facts (the maps' cached computations and compute time counted,
the machine named as measured)."""
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import pytest

import geardyn
from geardyn.driveline import cluster
from geardyn.pipeline import claims, files, report

ROOT = Path(__file__).resolve().parents[1]
P = geardyn.paper_parameters()
SMALL_MAP = dict(wbar=(0.9, 0.9, 1), ratios=[1.0], method="hbm")


class UntouchedCache:
    """A cache that fails the test when it is looked at: the checks come first."""

    def get(self, name, inputs):
        raise AssertionError("the cache was read before the arguments were checked")

    def put(self, name, inputs, value, meta=None):
        raise AssertionError("the cache was written before the arguments were checked")


# ------------------------------------------------------------------ client, n_workers
@pytest.mark.parametrize("client, why", [
    ("localhost:notaport", "port 'notaport'"), ("localhost:0", "port '0'"),
    ("tcp://localhost:70000", "port '70000'"), ("localhost", "no port"),
    ("tcp://:8786", "no host"), ("foo://localhost:8786", "unknown scheme 'foo'"),
    ("", "empty"), ("local host:8786", "spaces")])
def test_bad_client_address_refused_before_any_work_or_output(capfd, client, why):
    with pytest.raises(ValueError) as err:
        geardyn.rattle_map(P, **SMALL_MAP, client=client, cache=UntouchedCache(),
                           progress=True)
    msg = str(err.value)
    assert msg.startswith("client: expected a distributed.Client or a scheduler address "
                          f"'host:port', got {client!r}"), msg
    assert why in msg, msg
    out = capfd.readouterr()
    assert out.out == "" and out.err == "", out     # no progress bar, no log line


@pytest.mark.parametrize("client", [8786, ("localhost", 8786), b"localhost:8786"])
def test_client_of_another_type_refused_naming_it(capfd, client):
    with pytest.raises(TypeError, match=r"^client: expected a distributed.Client or a "
                                        r"scheduler address 'host:port', got "):
        geardyn.rattle_map(P, **SMALL_MAP, client=client, cache=UntouchedCache(),
                           progress=True)
    assert capfd.readouterr().err == ""


@pytest.mark.parametrize("address", [
    "localhost:8786", "tcp://127.0.0.1:8786", "tls://scheduler.example:8786",
    "tcp://[::1]:8786", "ws://host:80", "inproc://10.0.0.1/123/1"])
def test_scheduler_addresses_distributed_accepts_are_accepted(address):
    assert cluster.check_client(address) == address
    assert cluster.check_client(None) is None


@pytest.mark.parametrize("n_workers, kind", [
    (0, ValueError), (-2, ValueError), (True, TypeError), (1.5, TypeError),
    (2.0, TypeError), ("2", TypeError)])
def test_bad_n_workers_refused_before_any_work_or_output(capfd, n_workers, kind):
    with pytest.raises(kind) as err:
        geardyn.rattle_map(P, **SMALL_MAP, n_workers=n_workers, cache=UntouchedCache(),
                           progress=True)
    assert str(err.value).startswith("n_workers: expected a whole number of worker "
                                     f"processes >= 1 or None, got {n_workers!r}"), err.value
    out = capfd.readouterr()
    assert out.out == "" and out.err == "", out


def test_n_workers_whole_numbers_accepted():
    import numpy as np
    assert cluster.check_n_workers(None) is None
    assert cluster.check_n_workers(3) == 3 and cluster.check_n_workers(np.int64(2)) == 2


# ------------------------------------------------------------------- the main guard
def test_script_without_main_guard_fails_in_a_few_lines(tmp_path):
    """Its LocalCluster's workers import the script again: each would start a cluster of
    its own (hundreds of lines of worker tracebacks before); now the workers exit quietly
    and the one error says where and what to do."""
    script = tmp_path / "unguarded_map.py"
    script.write_text(
        "import geardyn\n"
        "geardyn.rattle_map(geardyn.paper_parameters(), wbar=(0.9, 0.9, 1), "
        "ratios=[1.0], method=\"hbm\", progress=False, n_workers=1)\n")
    t0 = time.perf_counter()
    run = subprocess.run([sys.executable, str(script)], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, timeout=120, cwd=tmp_path)
    seconds = time.perf_counter() - t0
    lines = run.stdout.strip().splitlines()
    assert run.returncode == 1, run.stdout
    assert lines[-1].startswith("RuntimeError: the local dask cluster of 1 worker "
                                "process(es) did not start"), lines[-1]
    assert 'under `if __name__ == "__main__":`' in lines[-1] and "client=" in lines[-1]
    assert len(lines) < 40, f"{len(lines)} lines:\n" + run.stdout
    assert run.stdout.count("Traceback") == 1 and "Nanny" not in run.stdout, run.stdout
    assert "the script unguarded_map.py starts it at line 2" in lines[-1], lines[-1]
    assert seconds < 60


# ---------------------------------------------------------------------- reproduce.py
def _reproduce(*args):
    return subprocess.run([sys.executable, str(ROOT / "reproduce.py"), *args],
                          capture_output=True, text=True, cwd=ROOT, timeout=120)


def _reproduce_module():
    sys.path.insert(0, str(ROOT))
    try:
        import reproduce
    finally:
        sys.path.remove(str(ROOT))
    return reproduce


def _listed(stdout: str) -> list[str]:
    return [line.split()[0] for line in stdout.strip().splitlines()[1:]]


def test_jobs_above_the_cpu_count_capped_with_a_one_line_note(tmp_path):
    cpus = os.cpu_count() or 1
    run = _reproduce("--jobs", str(cpus + 3), "--list")
    assert run.returncode == 0, run.stderr
    note = run.stderr.strip().splitlines()
    assert len(note) == 1 and f"--jobs {cpus + 3} capped at {cpus}" in note[0], run.stderr
    ok = _reproduce("--jobs", str(cpus), "--list")
    assert ok.returncode == 0 and ok.stderr == ""
    # the runs themselves get the capped value (parsed only: nothing is run or written)
    out = tmp_path / "never"
    assert _reproduce_module().parse_args(["--jobs", str(cpus + 3), "--out", str(out)]).jobs == cpus
    assert not out.exists()


@pytest.mark.parametrize("value", ["0", "-2"])
def test_jobs_zero_or_negative_is_a_bad_option(value):
    run = _reproduce(f"--jobs={value}", "--list")
    lines = run.stderr.strip().splitlines()
    assert run.returncode == 2 and run.stdout == ""
    assert len(lines) == 1 and "--jobs" in lines[0] and f"got {value}" in lines[0], lines


def test_list_shows_the_runs_only_selects_in_any_case():
    assert _listed(_reproduce("--only", "FIG05", "--list").stdout) == ["fig05"]
    both = _reproduce("--list", "--only", "fig_map_T_Du,Fig04")
    assert both.returncode == 0 and _listed(both.stdout) == ["fig03", "fig_map_T_Du"]
    assert _listed(_reproduce("--list").stdout) == [r.id for r in _reproduce_module().RUNS]
    bad = _reproduce("--only", "FIG99,fig05", "--list")
    lines = bad.stderr.strip().splitlines()
    assert bad.returncode == 2 and bad.stdout == "" and len(lines) == 1
    assert "--only: unknown id(s) FIG99;" in lines[0]        # as typed
    known = lines[0].split("known: ")[1].split(" (see")[0].split(", ")
    assert len(known) == len(set(known)) and "fig_map_t_du" in known   # each id once


def test_hysteresis_reading_reaches_every_run():
    """--hysteresis symmetric is a parameter of every run (so of its cache key and of the
    notebook's paper_parameters, docs/model.md section 5); a bad value names the option."""
    runs = _reproduce_module().RUNS
    out = _reproduce("--list", "--hysteresis", "symmetric").stdout.splitlines()[1:]
    assert len(out) == len(runs) and all("'hysteresis': 'symmetric'" in ln for ln in out)
    assert not any("hysteresis" in ln for ln in _reproduce("--list").stdout.splitlines())
    bad = _reproduce("--hysteresis", "odd", "--list")
    assert bad.returncode == 2 and "--hysteresis: invalid choice: 'odd'" in bad.stderr
    for r in runs:          # each notebook takes the parameter and passes it on
        src = (ROOT / "notebooks" / r.notebook).read_text(encoding="utf-8")
        assert 'hysteresis = \\"printed\\"' in src and "hysteresis=hysteresis" in src, r.id


# ------------------------------------------------------------------------ parameters
@pytest.mark.parametrize("name, value", [("T_DVE2_given", True), ("T_DVE2_table", 143.2)])
def test_derived_fields_refused_saying_why(name, value):
    for call in (lambda: geardyn.paper_parameters(**{name: value}),
                 lambda: P.replace(**{name: value})):
        with pytest.raises(ValueError) as err:
            call()
        msg = str(err.value)
        assert msg.startswith(f"{name}: cannot be set, it is derived"), msg
        assert "unknown" not in msg and "give T_DVE2 (N m)" in msg, msg
    # what the message says to do works: the vehicle drag given explicitly
    q = geardyn.paper_parameters(T_DVE2=143.15)
    assert q.T_DVE2 == 143.15 and q.T_DVE2_given


def test_unknown_name_lists_only_what_can_be_set():
    with pytest.raises(ValueError, match=r"^T_DVE2_giv: unknown parameter name") as err:
        geardyn.paper_parameters(T_DVE2_giv=True)
    known = str(err.value)
    assert "'T_DVE2'" in known and "'k_C4'" in known
    assert "T_DVE2_given" not in known and "T_DVE2_table" not in known


# ------------------------------------------------------------------ REPORT.md facts
def slow_square(x):
    time.sleep(0.05)
    return x * x


def _run_table_row(report_md: Path, run: str) -> dict:
    lines = report_md.read_text(encoding="utf-8").splitlines()
    start = lines.index("## Notebook runs")
    header = [c.strip() for c in lines[start + 2].strip("|").split("|")]
    for line in lines[start + 4:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] == run:
            return dict(zip(header, cells))
    raise AssertionError(f"no row for {run}")


def test_map_tasks_count_as_cached_computations_in_the_report(tmp_path, inproc):
    """A map's tasks go through the cache by get/put on the cluster: they count among the
    run's cached computations with their compute time, computed now or loaded."""
    tasks = [dict(x=i) for i in range(4)]
    cache = files.Cache(tmp_path / "cache")
    res = cluster.run_tasks(slow_square, tasks, client=inproc, cache=cache, progress=False)
    assert [r.value for r in res] == [0, 1, 4, 9] and not any(r.cached for r in res)
    first = cache.results_summary()
    assert first["calls"] == 4 and first["seconds"] >= 4 * 0.05
    assert first["seconds"] == pytest.approx(sum(r.seconds for r in res))
    assert cache.summary()["misses"] == 4 and cache.summary()["hits"] == 0
    # a re-run loads them: the same count and the seconds of their computation
    again = files.Cache(tmp_path / "cache")
    res = cluster.run_tasks(slow_square, tasks, client=inproc, cache=again, progress=False)
    assert all(r.cached for r in res)
    assert again.results_summary() == first and again.summary()["hits"] == 4
    # the run table of REPORT.md
    out = tmp_path / "out"
    rec = claims.ClaimRecorder(out, "fig_map_T_Du", quick=True,
                               notebook="06_rattle_maps.ipynb", cache=again)
    rec.save()
    row = _run_table_row(report.write_report(out), "fig_map_T_Du")
    assert row["cached computations"] == "4", row
    assert row["their compute time"] == report._fmt_seconds(first["seconds"]) != "0.0 s", row


def test_cpu_model_from_cpuinfo(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\nvendor_id\t: GenuineIntel\n"
                    "model name\t: Intel(R) Xeon(R)   CPU @ 2.20GHz\n\nprocessor\t: 1\n"
                    "model name\t: Intel(R) Xeon(R) CPU @ 2.20GHz\n")
    assert files.cpu_model(info) == "Intel(R) Xeon(R) CPU @ 2.20GHz"
    n = os.cpu_count()
    assert files.machine_description().startswith(f"{n} CPU{'s' if n != 1 else ''}, ")


def test_timing_note_names_the_measured_machine_not_a_fixed_one():
    nb = nbformat.read(ROOT / "notebooks" / "02_fig03_fig04_hbm_vs_ns.ipynb", as_version=4)
    code = "\n".join(c.source for c in nb.cells if c.cell_type == "code")
    assert not re.search(r"\d+ cores", code), "a fixed core count in the timing note"
    note = [c.source for c in nb.cells if "Wall seconds on this machine" in c.source]
    assert len(note) == 1 and "files.machine_description()" in note[0]
