"""Independent tasks on a dask.distributed cluster, cached, with progress and failures kept.

:func:`run_tasks` runs ``fn(**task)`` for a list of task dicts (for a rattle map: one
parameter value each, :mod:`geardyn.driveline.maps`) on a real distributed engine:

* **Where.** ``client=None``: a :class:`distributed.LocalCluster` sized to the machine
  (``n_workers`` = min(usable cores, tasks) worker *processes*, one thread each), started
  for the call and shut down when it returns, raises or is interrupted (no stray worker
  processes). ``client=`` a :class:`distributed.Client` (any existing cluster: it is
  used and left running) or a scheduler address such as ``"tcp://host:8786"`` (a client
  is opened on it and closed afterwards; the cluster is left running). No home-made
  pool. ``client`` and ``n_workers`` are checked (:func:`check_client`,
  :func:`check_n_workers`) before anything else: before the cache is read, a progress bar
  is drawn or a cluster is started.
* **Scripts.** The workers of a LocalCluster are new processes that import the main
  script again; a script that starts the cluster outside ``if __name__ == "__main__":``
  would have every worker start a cluster of its own. Such a worker exits quietly
  (:func:`_refuse_while_bootstrapping`), distributed's loggers are held back while the
  cluster starts, and the one error raised says where the script calls it and what to do
  (:func:`_start_failed`).
* **Threads.** geardyn's dense problems are small: each worker runs one task at a time
  with one BLAS/OpenMP thread (``OPENBLAS_NUM_THREADS=1`` ... in the workers'
  environment, as ``import geardyn`` sets it in this process), so that n workers use n
  cores. The tasks themselves keep their solvers single-threaded (the HBM tracer's Hill
  threads off, ``hill_workers=0``: the maps' default inside a worker).
* **Cache.** With ``cache`` (an object with ``get(name, inputs) -> (hit, value, meta)``
  and ``put(name, inputs, value, meta)``: the pipeline's result cache
  :class:`geardyn.pipeline.files.Cache`, keyed by the inputs and the engine and driveline
  code) every task is looked up *before* anything is submitted, and each finished task is
  stored *as soon as it completes* (in this process: the workers need no access to the
  cache's folder). An interrupted run (Ctrl-C, a killed kernel) therefore resumes where
  it stopped: a re-run computes only the tasks that had not finished. Failed tasks are
  never cached (they are retried by a re-run). A cache that also has
  ``record(name, inputs, hit, seconds, created)`` (the pipeline's has) is told of every
  task taken from it or computed and stored, with its compute seconds, so that it counts
  the map's tasks among its cached computations like its own calls.
* **Progress.** A tqdm bar over the tasks (cached ones counted at the start);
  ``on_result(index, result)`` is called as each one completes.
* **Failures.** A task that raises (or whose worker dies) is reported in its
  :class:`TaskResult` (``status="failed"``, ``reason`` = the exception, value None),
  never dropped; the other tasks go on.
"""
from __future__ import annotations

import ast
import contextlib
import dataclasses
import datetime as _dt
import logging
import multiprocessing
import numbers
import os
import sys
import time
import traceback

THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


@dataclasses.dataclass
class TaskResult:
    """The outcome of one task: ``value`` (None when failed), ``status`` ("ok" or
    "failed"), ``reason`` (the exception, "" when ok), ``seconds`` (compute seconds, also
    of a cached result: those of its original run), ``cached`` (taken from the cache)."""
    value: object
    status: str
    reason: str
    seconds: float
    cached: bool


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def worker_env() -> dict:
    """The environment given to the worker processes: one BLAS/OpenMP thread each
    (the values of this process, set by ``import geardyn``, or 1)."""
    return {v: os.environ.get(v, "1") for v in THREAD_VARS}


def _timed(fn, task):
    """fn(**task) and its wall seconds (run in the worker)."""
    t0 = time.perf_counter()
    value = fn(**task)
    return value, time.perf_counter() - t0


def _short_repr(value, limit=80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def _address_problem(address: str) -> str | None:
    """Why ``address`` is not a scheduler address distributed can connect to (None when
    it is one): ``host:port`` or ``scheme://host:port`` (tcp, tls, ws, wss, ucx: a port
    1-65535), or ``inproc://...``."""
    from distributed.comm import registry
    if not address.strip():
        return "the address is empty"
    if any(c.isspace() for c in address):
        return "an address cannot contain spaces"
    scheme, sep, location = address.partition("://")
    if not sep:
        scheme, location = "tcp", address
    elif scheme not in registry.backends:
        return f"unknown scheme {scheme!r}; known: {', '.join(sorted(registry.backends))}"
    if not location:
        return "no location after the scheme"
    if scheme == "inproc":
        return None
    host, colon, port = location.rpartition(":")
    if not colon:
        return "no port"
    if host.startswith("[") and host.endswith("]"):   # IPv6: [::1]:8786
        host = host[1:-1]
    if not host:
        return "no host"
    if not (port.isdigit() and port.isascii()) or not 1 <= int(port) <= 65535:
        return f"port {port!r} is not a whole number 1-65535"
    return None


def check_client(client):
    """``client`` as given when it is None, a :class:`distributed.Client` or a scheduler
    address (``"host:port"``, ``"tcp://host:port"``, ``"tls://..."``, ``"inproc://..."``);
    otherwise a TypeError (not a string) or ValueError naming ``client``."""
    if client is None:
        return None
    from distributed import Client
    if isinstance(client, Client):
        return client
    expected = "client: expected a distributed.Client or a scheduler address 'host:port'"
    if not isinstance(client, str):
        hint = (" (pass distributed.Client(cluster))"
                if hasattr(client, "scheduler_address") else "")
        raise TypeError(f"{expected}, got {type(client).__name__} "
                        f"{_short_repr(client)}{hint}")
    why = _address_problem(client)
    if why is not None:
        raise ValueError(f"{expected}, got {client!r} ({why})")
    return client


def check_n_workers(n_workers):
    """``n_workers`` as an int (None as None): a whole number >= 1, bools refused;
    otherwise a TypeError or ValueError naming ``n_workers``."""
    if n_workers is None:
        return None
    expected = "n_workers: expected a whole number of worker processes >= 1 or None"
    if isinstance(n_workers, bool) or not isinstance(n_workers, numbers.Integral):
        raise TypeError(f"{expected}, got {_short_repr(n_workers)}")
    if n_workers < 1:
        raise ValueError(f"{expected}, got {n_workers!r}")
    return int(n_workers)


def _bootstrapping() -> bool:
    """True while multiprocessing starts this process (a spawned worker importing the
    main script again): it cannot start processes then."""
    return bool(getattr(multiprocessing.current_process(), "_inheriting", False))


def _refuse_while_bootstrapping() -> None:
    """A worker process of a LocalCluster that is importing an unguarded main script
    again (module docstring, Scripts) exits here, quietly and before starting anything:
    the process that started the cluster raises the explanation."""
    if _bootstrapping():
        raise SystemExit(1)


_QUIET = logging.CRITICAL + 10


@contextlib.contextmanager
def _quiet_distributed():
    """distributed's loggers (scheduler, nanny, worker ...) silent for the block: a worker
    that fails to start logs its tracebacks, the exception raised says it all."""
    manager = logging.Logger.manager
    loggers = [logging.getLogger("distributed")] + [
        lg for name, lg in list(manager.loggerDict.items())
        if name.startswith("distributed.") and isinstance(lg, logging.Logger)]
    saved = [(lg, lg.level) for lg in loggers]
    for lg in loggers:
        lg.setLevel(_QUIET)
    try:
        yield
    finally:
        for lg, level in saved:
            lg.setLevel(level)


@contextlib.contextmanager
def connect(client=None, n_workers=None, n_tasks=None):
    """A distributed Client for the duration of the block (module docstring): the given
    one, one on a scheduler address, or a LocalCluster of ``n_workers`` processes that is
    shut down on leaving the block (normally, on an exception or an interrupt)."""
    client = check_client(client)
    n_workers = check_n_workers(n_workers)
    from distributed import Client, LocalCluster
    if isinstance(client, Client):
        yield client
        return
    if isinstance(client, str):
        c = Client(client)
        try:
            yield c
        finally:
            c.close()
        return
    _refuse_while_bootstrapping()
    n = usable_cores() if n_workers is None else n_workers
    if n_tasks is not None:
        n = min(n, max(1, int(n_tasks)))
    try:
        with _quiet_distributed():
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address=":0", silence_logs=logging.ERROR,
                                   env=worker_env())
    except Exception as exc:
        site = _unguarded_call_site()
        if site is not None:   # certain: the chained "Nanny failed to start" adds nothing
            raise RuntimeError(_start_failed(n, exc, site)) from None
        raise RuntimeError(_start_failed(n, exc)) from exc
    c = None
    try:
        c = Client(cluster)
        yield c
    finally:
        if c is not None:
            c.close()
        cluster.close()


GUARD = 'if __name__ == "__main__":'


def _unguarded_call_site():
    """(script, line) when this call comes from the module-level code of the main script
    outside an ``if __name__ ...`` block, so that the spawned workers, which import the
    script again, run it too; None when it does not or cannot be told."""
    import dask
    if dask.config.get("distributed.worker.multiprocessing-method", "spawn") != "spawn":
        return None
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if not path or hasattr(sys, "ps1"):
        return None
    frame = sys._getframe(1)
    while frame is not None and not (frame.f_code.co_name == "<module>"
                                     and frame.f_globals is vars(main)):
        frame = frame.f_back
    if frame is None:
        return None
    line = frame.f_lineno
    try:
        with open(path, encoding="utf-8") as fh:
            tree = ast.parse(fh.read(), path)
    except (OSError, SyntaxError, ValueError, UnicodeDecodeError):
        return None
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and any(isinstance(n, ast.Name) and n.id == "__name__"
                                            for n in ast.walk(node.test)):
            if node.lineno <= line <= (node.end_lineno or node.lineno):
                return None
    return path, line


def _start_failed(n, exc, site=None) -> str:
    """Why a LocalCluster did not start, and what to do (a failed start of its worker
    processes says only "Nanny failed to start"); ``site``: the unguarded call of the
    main script (:func:`_unguarded_call_site`) when that is the reason."""
    head = f"the local dask cluster of {n} worker process(es) did not start"
    if site is not None:
        return (f"{head}: the script {os.path.basename(site[0])} starts it at line {site[1]}, "
                f"outside `{GUARD}`. Its workers are new processes that import the main "
                "script again (and would start a cluster of their own): in a script, call "
                f"geardyn.rattle_map (or whatever starts the cluster) under `{GUARD}`. Or "
                "pass `client=` a running distributed.Client or a scheduler address.")
    why = f"{head} ({type(exc).__name__}: {exc})."
    main = sys.modules.get("__main__")
    if getattr(main, "__file__", None) and not hasattr(sys, "ps1"):
        why += (" Its workers are new processes that import the main script again: in a "
                "script, call geardyn.rattle_map (or whatever starts the cluster) under "
                f"`{GUARD}`.")
    return why + " Or pass `client=` a running distributed.Client or a scheduler address."


def run_tasks(fn, tasks, name=None, client=None, n_workers=None, cache=None, progress=True,
              desc=None, on_result=None) -> list:
    """``fn(**task)`` for every dict in ``tasks`` on a dask cluster (module docstring).

    ``name`` keys the cache (default ``module.qualname`` of ``fn``); returns one
    :class:`TaskResult` per task, in the order of ``tasks``. ``client`` and ``n_workers``
    are checked before anything is done (a TypeError or ValueError naming them).
    """
    client = check_client(client)
    n_workers = check_n_workers(n_workers)
    if client is None:
        _refuse_while_bootstrapping()
    tasks = [dict(t) for t in tasks]
    name = name or f"{fn.__module__}.{fn.__qualname__}"
    record = getattr(cache, "record", None) if cache is not None else None
    results = [None] * len(tasks)
    todo = []
    for i, task in enumerate(tasks):
        if cache is not None:
            hit, value, meta = cache.get(name, task)
            if hit:
                results[i] = TaskResult(value, "ok", "", float(meta.get("seconds", float("nan"))),
                                        True)
                if record is not None:
                    record(name, task, True, results[i].seconds, str(meta.get("created", "")))
                if on_result is not None:
                    on_result(i, results[i])
                continue
        todo.append(i)
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(tasks), initial=len(tasks) - len(todo), desc=desc or name,
                   unit="task")
    try:
        if todo:
            from distributed import as_completed
            with connect(client, n_workers, len(todo)) as c:
                futures = {c.submit(_timed, fn, tasks[i], pure=False): i for i in todo}
                try:
                    for fut in as_completed(futures):
                        i = futures[fut]
                        try:
                            value, seconds = fut.result()
                        except Exception as exc:          # the task raised or its worker died
                            reason = "".join(traceback.format_exception_only(type(exc), exc))
                            results[i] = TaskResult(None, "failed", reason.strip(),
                                                    float("nan"), False)
                        else:
                            if cache is not None:
                                created = _dt.datetime.now().isoformat(timespec="seconds")
                                cache.put(name, tasks[i], value,
                                          {"seconds": seconds, "created": created})
                                if record is not None:
                                    record(name, tasks[i], False, seconds, created)
                            results[i] = TaskResult(value, "ok", "", seconds, False)
                        fut.release()
                        if bar is not None:
                            bar.update(1)
                        if on_result is not None:
                            on_result(i, results[i])
                except BaseException:
                    for fut in futures:
                        fut.cancel()
                    raise
    finally:
        if bar is not None:
            bar.close()
    return results
