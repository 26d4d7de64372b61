"""Rattle maps on dask.distributed (issue 14): wall seconds with 1 and 2 workers, the
speed-up, the cost of the Hill threads inside a worker, and HBM against NS per map point.

Printed, not asserted. Run with the project's interpreter, one benchmark at a time:

    nice -n 5 python benchmarks/bench_maps.py                 # the issue's 40 x 101 map
    nice -n 5 python benchmarks/bench_maps.py --ratios 10 --repeat 3

1. An HBM map of T_Du/T_Dun (0.5-2) against w_bar (0.80-1.05): ``--ratios`` x ``--wbar``
   (default 40 x 101), N_max = 6, eta = 2 (harmonics up to 6 w), Hill at every refined
   solution, the return check on, no cache; with 1 and with 2 dask workers (each its own
   LocalCluster, started and shut down in the measurement), alternated, ``--repeat``
   times: medians, the speed-up, and the cluster start-up apart.
2. The same kind of map with Hill along the trace too (``trace_stability=True``) on
   ``--hill-ratios`` ratios, 2 workers, the tracer's Hill threads off (``hill_workers=0``,
   the maps' default in a worker) against 2 per worker.
3. The NS map (an up- and a down-sweep per ratio) on a coarse grid (``--ns-ratios`` x
   ``--ns-wbar``), 2 workers, against the HBM map of the same grid: seconds of task time
   per map point (a point: one (ratio, w_bar) cell; NS: both sweeps).

Machine load (``uptime``) is printed before and after every measurement.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import geardyn  # first: one BLAS thread

from geardyn.driveline import cluster


def load():
    return "load %.2f %.2f %.2f" % os.getloadavg()


def timed_map(params, n_workers, **kw):
    """(wall seconds of the map including the cluster, its Dataset, start-up seconds)."""
    t0 = time.perf_counter()
    with cluster.connect(n_workers=n_workers) as c:
        t_up = time.perf_counter() - t0
        ds = geardyn.rattle_map(params, client=c, progress=False, **kw)
    return time.perf_counter() - t0, ds, t_up


def task_seconds(ds):
    return float(ds.task_seconds.sum())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--ratios", type=int, default=40)
    ap.add_argument("--wbar", type=int, default=101)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--hill-ratios", type=int, default=8)
    ap.add_argument("--ns-ratios", type=int, default=4)
    ap.add_argument("--ns-wbar", type=int, default=6)
    ap.add_argument("--skip", default="", help="comma list of parts to skip: 1,2,3")
    a = ap.parse_args(argv)
    skip = set(a.skip.split(",")) - {""}
    p = geardyn.paper_parameters("IV", zeta=0.013)
    grid = dict(wbar=(0.80, 1.05, a.wbar), parameter="T_Du", ratios=(0.5, 2.0, a.ratios),
                nmax=6, eta=2)
    print(f"cores usable: {cluster.usable_cores()}; {load()}", flush=True)
    # warm-up: numba caches on disk, imports
    timed_map(p, 1, wbar=(0.85, 0.95, 3), parameter="T_Du", ratios=[1.0])
    if "1" not in skip:
        print(f"\n1. HBM map {a.ratios} x {a.wbar}, N_max = 6, eta = 2, Hill and return check "
              f"at every refined solution, no cache", flush=True)
        walls = {1: [], 2: []}
        ups = {1: [], 2: []}
        for k in range(a.repeat):
            for n in (1, 2):
                before = load()
                wall, ds, up = timed_map(p, n, **grid)
                walls[n].append(wall)
                ups[n].append(up)
                pts = int(ds.n_solutions.sum())
                print(f"   run {k + 1}, {n} worker(s): {wall:7.1f} s wall (cluster start "
                      f"{up:4.1f} s), task time {task_seconds(ds):7.1f} s, {pts} solutions, "
                      f"status {sorted(set(ds.task_status.values))}; {before} -> {load()}",
                      flush=True)
        m1, m2 = statistics.median(walls[1]), statistics.median(walls[2])
        print(f"   median wall: 1 worker {m1:.1f} s, 2 workers {m2:.1f} s; speed-up "
              f"{m1 / m2:.2f} (target >= 1.6); 2 workers {'<=' if m2 <= 60 else '>'} 60 s; "
              f"per-run speed-ups {[round(x / y, 2) for x, y in zip(walls[1], walls[2])]}",
              flush=True)
        hbm_point = task_seconds(ds) / (ds.sizes["ratio"] * ds.sizes["wbar"])
    else:
        hbm_point = None
    if "2" not in skip:
        print(f"\n2. Hill along the trace too (trace_stability=True), {a.hill_ratios} x {a.wbar}, "
              "2 workers: the tracer's Hill threads per worker", flush=True)
        kw = dict(grid, ratios=(0.5, 2.0, a.hill_ratios), trace_stability=True)
        res = {0: [], 2: []}
        for k in range(a.repeat):
            for hw in (0, 2):
                before = load()
                wall, ds, up = timed_map(p, 2, hill_workers=hw, **kw)
                res[hw].append(wall)
                print(f"   run {k + 1}, hill_workers = {hw}: {wall:6.1f} s wall, task time "
                      f"{task_seconds(ds):6.1f} s; {before} -> {load()}", flush=True)
        print(f"   median: hill_workers=0 {statistics.median(res[0]):.1f} s, hill_workers=2 "
              f"{statistics.median(res[2]):.1f} s (ratio "
              f"{statistics.median(res[2]) / statistics.median(res[0]):.2f})", flush=True)
    if "3" not in skip:
        coarse = dict(wbar=(0.80, 1.05, a.ns_wbar), parameter="T_Du",
                      ratios=(0.5, 2.0, a.ns_ratios))
        print(f"\n3. NS against HBM on a coarse grid {a.ns_ratios} x {a.ns_wbar} (2 workers)",
              flush=True)
        before = load()
        wall_h, dh, _ = timed_map(p, 2, nmax=6, eta=2, **coarse)
        before_ns = load()
        wall_n, dn, _ = timed_map(p, 2, method="ns", **coarse)
        cells = a.ns_ratios * a.ns_wbar
        th, tn = task_seconds(dh) / cells, task_seconds(dn) / cells
        print(f"   HBM: {wall_h:.1f} s wall, {th:.3f} s of task time per map point ({before})")
        print(f"   NS:  {wall_n:.1f} s wall, {tn:.2f} s of task time per map point (up + down "
              f"sweep; {before_ns} -> {load()}); motions "
              f"{dict(zip(*__import__('numpy').unique(dn.motion.values, return_counts=True)))}")
        print(f"   NS / HBM per map point: {tn / th:.0f}", flush=True)
        if hbm_point:
            print(f"   (HBM per point on the {a.ratios} x {a.wbar} grid: {hbm_point:.3f} s)")
        import numpy as np
        both = (dh.map_regime.values != "") & (dn.map_regime.values != "")
        agree = np.mean(dh.map_regime.values[both] == dn.map_regime.values[both])
        print(f"   regime map agreement HBM vs NS on the coarse grid: {agree:.0%} of "
              f"{int(both.sum())} points; impact energy max NS "
              f"{np.nanmax(dn.impact_energy_max.values):.3g} J, HBM "
              f"{np.nanmax(dh.impact_energy_max.values):.3g} J per period", flush=True)


if __name__ == "__main__":
    main()
