"""Notebook runs in worker processes that ``reproduce.py`` owns, and how they stop.

Parent side (``reproduce.py``): :func:`start` launches one run as
``python -m geardyn.pipeline.runner SPEC`` in a new session (its own process group, so
a Ctrl-C in the terminal reaches only ``reproduce.py``, which decides what stops), with
its standard error (and that of its kernel) in a log file and a private pipe on which it
reports, one JSON line each, the cell it executes and its result. :class:`Worker` is
the parent's handle: progress, result, :meth:`Worker.stop` (SIGTERM, then after a grace
period SIGKILL to the worker and to every process it started).

Worker side (:func:`worker_main`):

* it dies with its parent: ``prctl(PR_SET_PDEATHSIG, SIGTERM)`` on Linux, and on every
  platform a thread that polls ``os.getppid()`` (twice a second);
* on SIGTERM, SIGINT or SIGHUP (or its parent's death) it stops its Jupyter kernel (the
  kernel runs in a session of its own: SIGTERM to its process group, SIGKILL after 2 s),
  removes the kernel's connection file and its staging folder, and exits (128 + signal).
  A kernel that dies before its first reply (a TCP port taken by a kernel started at the
  same moment) is started again, up to :data:`KERNEL_START_TRIES` times: no cell has run.
  A kernel whose worker died anyway (SIGKILL) exits by itself: ipykernel polls its
  parent (``JPY_PARENT_PID``) every second;
* the notebook writes into a staging folder ``<out>/.staging/<run>.<pid>/``; only when
  it ran to the end and wrote every expected output are the files moved into ``<out>``
  (one ``os.replace`` each, the claims last), and then the run's key is written. A
  failed or interrupted run therefore never deletes nor half-replaces the outputs of the
  previous complete run, and the next ``reproduce.py`` re-executes it (it is not up to
  date) while the complete runs are skipped;
* the executed notebook is cleaned of what changes from one execution to the next or
  names this machine (papermill's and nbclient's timestamps and durations, its input,
  output and working paths; the staging, output, cache, repository and interpreter
  paths in sources and outputs become relative), so that re-running with unchanged
  results rewrites it byte for byte. A failed run's executed copy is kept as
  ``notebooks/.<run>.failed.ipynb`` (not tracked).
"""
from __future__ import annotations

import contextlib
import json
import logging
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path

STOP_SIGNALS = tuple(s for s in (getattr(signal, "SIGTERM", None),
                                 getattr(signal, "SIGINT", None),
                                 getattr(signal, "SIGHUP", None)) if s is not None)
KERNEL_GRACE = 2.0     # s a kernel gets between SIGTERM and SIGKILL
KERNEL_START_TRIES = 3  # a kernel that dies before its first reply is started again (below)
PARENT_POLL = 0.5      # s between the worker's checks that its parent is alive
STAGING = ".staging"


# --------------------------------------------------------------------------- processes
def _proc_children(pid: int) -> list[int] | None:
    """Children of ``pid`` from /proc (Linux), or None when /proc cannot tell."""
    task = Path(f"/proc/{pid}/task")
    if not task.is_dir():
        return None if not Path("/proc/self").exists() else []
    kids = []
    try:
        for t in task.iterdir():
            with contextlib.suppress(OSError):
                kids += [int(x) for x in (t / "children").read_text().split()]
    except OSError:
        return []
    return kids


def _ps_table() -> dict[int, int]:
    out = subprocess.run(["ps", "-A", "-o", "pid=,ppid="], capture_output=True, text=True,
                         check=False).stdout
    table = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2:
            table[int(parts[0])] = int(parts[1])
    return table


def descendants(pid: int) -> list[int]:
    """Every living descendant of ``pid`` (children first)."""
    found, todo = [], [pid]
    table = None
    while todo:
        p = todo.pop(0)
        kids = _proc_children(p)
        if kids is None:  # no /proc: ps
            table = _ps_table() if table is None else table
            kids = [c for c, pp in table.items() if pp == p]
        for k in kids:
            if k not in found and k != pid:
                found.append(k)
                todo.append(k)
    return found


def alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except (OSError, IndexError):
        return True


def _reap(pids) -> None:
    """Collect the exit status of those of ``pids`` that are our children (no zombies)."""
    for p in pids:
        with contextlib.suppress(ChildProcessError, OSError):
            os.waitpid(p, os.WNOHANG)


def signal_tree(pids, sig) -> None:
    """``sig`` to each pid's process group when it leads one, else to the pid."""
    for p in pids:
        try:
            if hasattr(os, "getpgid") and os.getpgid(p) == p:
                os.killpg(p, sig)
            else:
                os.kill(p, sig)
        except (ProcessLookupError, PermissionError, OSError):
            pass


def wait_gone(pids, timeout: float) -> list[int]:
    """Wait until none of ``pids`` is alive (reaping our children); the survivors."""
    deadline = time.monotonic() + timeout
    while True:
        _reap(pids)
        left = [p for p in pids if alive(p)]
        if not left or time.monotonic() >= deadline:
            return left
        time.sleep(0.05)


def _connection_files(pids) -> list[Path]:
    """The Jupyter connection files named on the command lines of ``pids`` (``-f FILE``)."""
    found = []
    for p in pids:
        try:
            argv = Path(f"/proc/{p}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        for a, b in zip(argv, argv[1:]):
            if a == b"-f" and b.endswith(b".json"):
                found.append(Path(os.fsdecode(b)))
    return found


def stop_processes(pids, grace: float) -> list[int]:
    """SIGTERM to ``pids`` (their groups), SIGKILL to what is left after ``grace`` s;
    removes kernel connection files; returns the pids that were still alive at the end."""
    pids = list(pids)
    conn = _connection_files(pids)
    signal_tree(pids, signal.SIGTERM)
    left = wait_gone(pids, grace)
    if left:
        signal_tree(left, getattr(signal, "SIGKILL", signal.SIGTERM))
        left = wait_gone(left, 2.0)
    for f in conn:
        with contextlib.suppress(OSError):
            f.unlink()
    return left


def set_parent_death_signal(sig=signal.SIGTERM) -> bool:
    """Linux: have the kernel send ``sig`` to this process when its parent dies."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(1, int(sig), 0, 0, 0) == 0  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        return False


# ------------------------------------------------------------------------ parent side
class Worker:
    """The parent's handle on one notebook run in a worker process (see module doc)."""

    def __init__(self, run_id: str, proc: subprocess.Popen, log: Path, staging: Path):
        self.run_id, self.proc, self.log, self.staging = run_id, proc, log, staging
        self.started = time.monotonic()
        self.cell = None          # (index, count) of the cell executing
        self.result = None        # the worker's result dict
        self.events: queue.Queue = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stdout:
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            self.events.put(ev)
        self.proc.stdout.close()

    def poll(self):
        """Consume the reported events; the return code once the worker has exited."""
        while True:
            try:
                ev = self.events.get_nowait()
            except queue.Empty:
                break
            if ev.get("event") == "cell":
                self.cell = (ev["index"], ev["count"])
            elif ev.get("event") == "result":
                self.result = ev["info"]
        rc = self.proc.poll()
        if rc is not None:
            self._reader.join(timeout=2.0)
            while not self.events.empty():
                ev = self.events.get_nowait()
                if ev.get("event") == "result":
                    self.result = ev["info"]
        return rc

    @property
    def seconds(self) -> float:
        return time.monotonic() - self.started

    def processes(self) -> list[int]:
        """The worker and every process it started (its kernel first among them)."""
        return [self.proc.pid] + descendants(self.proc.pid)

    def signal(self, sig) -> None:
        signal_tree([self.proc.pid], sig)


def start(spec: dict, log: Path) -> Worker:
    """Launch one notebook run (``spec``: see :func:`worker_main`) in a worker process."""
    log.parent.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with open(log, "wb") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "geardyn.pipeline.runner", json.dumps(spec)],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=err, text=True,
            start_new_session=True, env=env, cwd=spec.get("root"))
    return Worker(spec["run"], proc, log, Path(spec["staging"]))


def stop_all(workers, grace: float = 5.0) -> list[int]:
    """Stop every worker and what it started: SIGTERM (the workers stop their kernels),
    SIGKILL after ``grace`` s to whatever is left. Returns the pids still alive (none
    expected)."""
    pids = []
    for w in workers:
        pids += [p for p in w.processes() if p not in pids]
    for w in workers:
        if w.proc.poll() is None:
            w.signal(signal.SIGTERM)
    deadline = time.monotonic() + grace
    while time.monotonic() < deadline and any(w.proc.poll() is None for w in workers):
        time.sleep(0.05)
    # the kernels: stopped by their workers, or now (and anything started meanwhile)
    for w in workers:
        pids += [p for p in descendants(w.proc.pid) if p not in pids]
    left = stop_processes([p for p in pids if alive(p)], grace=1.0)
    for w in workers:
        with contextlib.suppress(Exception):
            w.proc.wait(timeout=1.0)
        shutil.rmtree(w.staging, ignore_errors=True)
    return left


def clean_stale_staging(out: Path) -> None:
    """Remove staging folders of workers that no longer exist (a killed earlier run)."""
    d = Path(out) / STAGING
    if not d.is_dir():
        return
    for s in d.iterdir():
        pid = s.name.rsplit(".", 1)[-1]
        if not pid.isdigit() or not alive(int(pid)):
            shutil.rmtree(s, ignore_errors=True)
    with contextlib.suppress(OSError):
        d.rmdir()


# ------------------------------------------------------------------------ worker side
class _Stopper:
    """Stops this worker's kernel and exits, once (signal handler or parent watcher)."""

    def __init__(self, staging: Path, cache_dir: Path):
        self.staging, self.cache_dir = staging, cache_dir
        self.started = time.time()
        self.lock = threading.Lock()

    def __call__(self, signum, frame=None):
        if not self.lock.acquire(blocking=False):
            return
        try:
            stop_processes(descendants(os.getpid()), KERNEL_GRACE)
            shutil.rmtree(self.staging, ignore_errors=True)
            # cache entries the killed kernel was writing (files.atomic_open's temporaries;
            # the workers stop together, so whatever temporary is this recent is theirs)
            for f in self.cache_dir.glob("*/.*.tmp"):
                with contextlib.suppress(OSError):
                    if f.stat().st_mtime >= self.started - 1.0:
                        f.unlink()
        finally:
            os._exit(128 + int(signum))


def _watch_parent(parent: int, stopper: _Stopper):
    while True:
        time.sleep(PARENT_POLL)
        if os.getppid() != parent:
            stopper(signal.SIGTERM)


class _CellProgress(logging.Handler):
    """papermill's "Executing Cell N" log lines as progress events."""

    PATTERN = re.compile(r"Executing Cell (\d+)")

    def __init__(self, emit, count):
        super().__init__(logging.INFO)
        self._emit, self.count = emit, count

    def emit(self, record):
        m = self.PATTERN.match(str(record.msg))
        if m:
            self._emit({"event": "cell", "index": int(m.group(1)), "count": self.count})


def _replace_strings(obj, mapping):
    """``obj`` (JSON-like) with every occurrence of each ``mapping`` key replaced in its
    strings, images and other binary payloads excepted."""
    if isinstance(obj, str):
        for a, b in mapping:
            if a in obj:
                obj = obj.replace(a, b)
        return obj
    if isinstance(obj, list):
        return [_replace_strings(v, mapping) for v in obj]
    if isinstance(obj, dict):
        return {k: (v if k.startswith(("image/", "application/pdf"))
                    else _replace_strings(v, mapping)) for k, v in obj.items()}
    return obj


def clean_notebook(nb: dict, mapping) -> dict:
    """An executed notebook without what changes between executions or names this
    machine (module docstring)."""
    meta = nb.get("metadata", {})
    pm = meta.get("papermill")
    if isinstance(pm, dict):
        for k in ("start_time", "end_time", "duration", "input_path", "output_path", "cwd",
                  "environment_variables"):
            pm.pop(k, None)
    for i, cell in enumerate(nb.get("cells", [])):
        cm = cell.get("metadata", {})
        cm.pop("execution", None)
        if isinstance(cm.get("papermill"), dict):
            for k in ("start_time", "end_time", "duration"):
                cm["papermill"].pop(k, None)
        if "injected-parameters" in (cm.get("tags") or []):
            cell["id"] = "injected-parameters"     # papermill draws a random id
        if "outputs" in cell:
            cell["outputs"] = _coalesce_streams(cell["outputs"])
    return _replace_strings(nb, mapping)


def _coalesce_streams(outputs: list) -> list:
    """Consecutive stream outputs of one name as one output: how the kernel's prints are
    cut into messages depends on timing, not on what was printed."""
    merged = []
    for o in outputs:
        if (o.get("output_type") == "stream" and merged
                and merged[-1].get("output_type") == "stream"
                and merged[-1].get("name") == o.get("name")):
            text = "".join(merged[-1]["text"]) + "".join(o["text"])
            merged[-1] = dict(merged[-1], text=text)
        else:
            if o.get("output_type") == "stream":
                o = dict(o, text="".join(o["text"]) if isinstance(o["text"], list)
                         else o["text"])
            merged.append(o)
    for o in merged:   # nbformat's on-disk form: a list of lines
        if o.get("output_type") == "stream" and isinstance(o["text"], str):
            o["text"] = o["text"].splitlines(keepends=True)
    return merged


def path_mapping(spec: dict) -> list[tuple[str, str]]:
    """(machine path, what the executed notebook says instead), longest first."""
    pairs = {}
    out_repr = spec["out_repr"]
    for s in (spec["staging"], spec["staging_param"]):
        pairs[s] = out_repr
        pairs[str(Path(s).resolve())] = out_repr
    pairs[spec["cache_dir"]] = spec["cache_repr"]
    pairs[str(Path(spec["cache_dir"]).resolve())] = spec["cache_repr"]
    pairs[spec["out"]] = out_repr
    root = spec["root"].rstrip("/") + "/"
    pairs[root] = ""
    for prefix, name in ((sys.prefix, "<sys.prefix>"), (sys.base_prefix, "<sys.base_prefix>"),
                         (str(Path.home()), "~")):
        if prefix and len(prefix) > 1:
            pairs.setdefault(prefix, name)
    return sorted(((a, b) for a, b in pairs.items() if a and a != b), key=lambda ab: -len(ab[0]))


def _move_outputs(staging: Path, out: Path, run_id: str) -> None:
    """Every file of ``staging`` into ``out`` (atomic per file), the claims last."""
    files = [f for f in staging.rglob("*") if f.is_file()]
    last = [staging / "claims" / f".{run_id}.run.json", staging / "claims" / f"{run_id}.json"]
    for f in [f for f in files if f not in last] + [f for f in last if f.is_file()]:
        dest = out / f.relative_to(staging)
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(f, dest)


def execute(spec: dict, emit) -> dict:
    """Run the notebook of ``spec`` into its staging folder; on success move the outputs
    into ``out`` and write the run's key. Returns the run's info dict."""
    import nbformat
    import papermill as pm

    from . import files

    out, staging = Path(spec["out"]), Path(spec["staging"])
    run_id = spec["run"]
    nb_in = Path(spec["notebook_path"])
    nb_tmp = staging / "notebooks" / f"{run_id}.ipynb"
    nb_tmp.parent.mkdir(parents=True, exist_ok=True)
    info = {"run": run_id, "notebook": spec["notebook"], "status": "ok", "error": None,
            "output": str(out / "notebooks" / f"{run_id}.ipynb"),
            "output_rel": f"notebooks/{run_id}.ipynb", "problems": []}
    count = len(nbformat.read(str(nb_in), as_version=4).cells) + 1  # + injected parameters
    log = logging.getLogger("papermill")
    log.handlers[:] = [_CellProgress(emit, count)]
    log.setLevel(logging.INFO)
    log.propagate = False
    t0 = time.perf_counter()
    try:
        for attempt in range(1, KERNEL_START_TRIES + 1):
            try:
                pm.execute_notebook(str(nb_in), str(nb_tmp), parameters=spec["params"],
                                    kernel_name="python3", cwd=spec["cwd"],
                                    progress_bar=False, log_output=True)
                break
            except RuntimeError as exc:
                # Two kernels started at once can be given the same free TCP port by
                # jupyter_client (it finds ports by binding and releasing them): the
                # second dies on "Address already in use" before it answers, and no cell
                # has run. Only that failure is retried, after a short pause.
                if "before replying to kernel_info" not in str(exc) or \
                        attempt == KERNEL_START_TRIES:
                    raise
                print(f"runner: the kernel died at start ({exc}); starting it again "
                      f"({attempt + 1} of {KERNEL_START_TRIES})", file=sys.stderr, flush=True)
                time.sleep(0.5 * attempt)
        missing = [f for f in spec["expected"] if f not in ("notebooks/" + nb_tmp.name,)
                   and not (staging / f).is_file()]
        if missing:
            raise RuntimeError(f"the notebook did not write {', '.join(missing)}")
    except Exception as exc:  # papermill.PapermillExecutionError, kernel trouble, outputs
        info["status"] = "failed"
        ename = getattr(exc, "ename", type(exc).__name__)
        evalue = getattr(exc, "evalue", str(exc))
        info["error"] = f"{ename}: {evalue}\n" + "".join(
            traceback.format_exception_only(type(exc), exc))[-4000:]
    info["seconds"] = time.perf_counter() - t0
    mapping = path_mapping(spec)
    info["error"] = _replace_strings(info["error"], mapping)
    if nb_tmp.exists():
        nb = clean_notebook(json.loads(nb_tmp.read_text(encoding="utf-8")), mapping)
        files.atomic_write_text(nb_tmp, json.dumps(nb, indent=1, ensure_ascii=False,
                                                   sort_keys=True) + "\n")
    companion = staging / "claims" / f".{run_id}.run.json"
    with contextlib.suppress(OSError, ValueError):
        info["problems"] = (json.loads(companion.read_text()).get("cache") or {}).get(
            "problems", [])
        info["cache"] = {k: v for k, v in (json.loads(companion.read_text()).get("cache")
                                           or {}).items() if k in ("hits", "misses",
                                                                   "computed_seconds")}
        info["execution"] = json.loads(companion.read_text()).get("execution") or {}
    keyfile = out / "notebooks" / f".{run_id}.key"
    if info["status"] == "ok":
        _move_outputs(staging, out, run_id)
        files.atomic_write_text(keyfile, spec["key"] + "\n")
        (out / "notebooks" / f".{run_id}.failed.ipynb").unlink(missing_ok=True)
    else:
        keyfile.unlink(missing_ok=True)
        if nb_tmp.exists():
            failed = out / "notebooks" / f".{run_id}.failed.ipynb"
            failed.parent.mkdir(parents=True, exist_ok=True)
            os.replace(nb_tmp, failed)
            info["output"] = str(failed)
            info["output_rel"] = f"notebooks/{failed.name}"
    shutil.rmtree(staging, ignore_errors=True)
    return info


def worker_main(spec: dict) -> int:
    """The worker process: one notebook run (module docstring). ``spec``: run, notebook,
    notebook_path, params (the notebook's, with out_dir = the staging folder), out,
    staging, staging_param, out_repr, cache_dir, cache_repr, cwd, root, key, expected,
    parent (pid)."""
    # the channel to the parent: a private copy of stdout; fd 1 then goes to the log
    # (fd 2), so that nothing else (nor the kernel, which inherits 1 and 2) writes on it
    chan = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)
    lock = threading.Lock()

    def emit(ev):
        with lock, contextlib.suppress(OSError, ValueError):
            chan.write(json.dumps(ev) + "\n")
            chan.flush()

    staging = Path(spec["staging"])
    stopper = _Stopper(staging, Path(spec["cache_dir"]))
    for s in STOP_SIGNALS:
        signal.signal(s, stopper)
    parent = int(spec["parent"])
    set_parent_death_signal(signal.SIGTERM)
    if os.getppid() != parent:   # the parent died before the death signal was set
        stopper(signal.SIGTERM)
    threading.Thread(target=_watch_parent, args=(parent, stopper), daemon=True).start()
    try:
        info = execute(spec, emit)
    except BaseException as exc:  # a defect of the runner itself: reported as a failure
        info = {"run": spec["run"], "notebook": spec["notebook"], "status": "failed",
                "seconds": float("nan"), "output": "", "problems": [],
                "output_rel": f"notebooks/{spec['run']}.ipynb",
                "error": f"{type(exc).__name__}: {exc}\n{traceback.format_exc()[-3000:]}"}
        shutil.rmtree(staging, ignore_errors=True)
    emit({"event": "result", "info": info})
    return 0


if __name__ == "__main__":
    sys.exit(worker_main(json.loads(sys.argv[1])))
