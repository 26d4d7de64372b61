"""Independent tasks on a dask.distributed cluster, cached, with progress and failures kept.

:func:`run_tasks` runs ``fn(**task)`` for a list of task dicts (for a rattle map: one
parameter value each, :mod:`geardyn.driveline.maps`) on a real distributed engine:

* **Where.** ``client=None``: a :class:`distributed.LocalCluster` sized to the machine
  (``n_workers`` = min(usable cores, tasks) worker *processes*, one thread each), started
  for the call and shut down when it returns, raises or is interrupted (no stray worker
  processes). ``client=`` a :class:`distributed.Client` (any existing cluster: it is
  used and left running) or a scheduler address such as ``"tcp://host:8786"`` (a client
  is opened on it and closed afterwards; the cluster is left running). No home-made
  pool.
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
  never cached (they are retried by a re-run).
* **Progress.** A tqdm bar over the tasks (cached ones counted at the start);
  ``on_result(index, result)`` is called as each one completes.
* **Failures.** A task that raises (or whose worker dies) is reported in its
  :class:`TaskResult` (``status="failed"``, ``reason`` = the exception, value None),
  never dropped; the other tasks go on.
"""
from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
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


@contextlib.contextmanager
def connect(client=None, n_workers=None, n_tasks=None):
    """A distributed Client for the duration of the block (module docstring): the given
    one, one on a scheduler address, or a LocalCluster of ``n_workers`` processes that is
    shut down on leaving the block (normally, on an exception or an interrupt)."""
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
    if client is not None:
        raise TypeError(f"client: expected a distributed.Client, a scheduler address or "
                        f"None, got {type(client).__name__}")
    n = usable_cores() if n_workers is None else int(n_workers)
    if n_tasks is not None:
        n = min(n, max(1, int(n_tasks)))
    if n < 1:
        raise ValueError(f"n_workers: must be at least 1, got {n_workers!r}")
    try:
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR,
                               env=worker_env())
    except Exception as exc:
        raise RuntimeError(_start_failed(n, exc)) from exc
    c = None
    try:
        c = Client(cluster)
        yield c
    finally:
        if c is not None:
            c.close()
        cluster.close()


def _start_failed(n, exc) -> str:
    """Why a LocalCluster did not start, and what to do (a failed start of its worker
    processes says only "Nanny failed to start")."""
    import sys
    why = (f"the local dask cluster of {n} worker process(es) did not start "
           f"({type(exc).__name__}: {exc}).")
    main = sys.modules.get("__main__")
    if getattr(main, "__file__", None) and not hasattr(sys, "ps1"):
        why += (" Its workers are new processes that import the main script again: in a "
                "script, call geardyn.rattle_map (or whatever starts the cluster) under "
                "`if __name__ == \"__main__\":`.")
    return why + " Or pass `client=` a running distributed.Client or a scheduler address."


def run_tasks(fn, tasks, name=None, client=None, n_workers=None, cache=None, progress=True,
              desc=None, on_result=None) -> list:
    """``fn(**task)`` for every dict in ``tasks`` on a dask cluster (module docstring).

    ``name`` keys the cache (default ``module.qualname`` of ``fn``); returns one
    :class:`TaskResult` per task, in the order of ``tasks``.
    """
    tasks = [dict(t) for t in tasks]
    name = name or f"{fn.__module__}.{fn.__qualname__}"
    results = [None] * len(tasks)
    todo = []
    for i, task in enumerate(tasks):
        if cache is not None:
            hit, value, meta = cache.get(name, task)
            if hit:
                results[i] = TaskResult(value, "ok", "", float(meta.get("seconds", float("nan"))),
                                        True)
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
                                cache.put(name, tasks[i], value, {"seconds": seconds})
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
