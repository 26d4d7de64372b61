"""Rattle maps on dask.distributed: wall seconds with 1 and 2 workers, the speed-up, the
cost of the stability threads inside a worker, HBM against NS per map point, and the auto
map (HBM, NS where no HBM solution is a motion) against the brute-force NS map.

Printed, not asserted. Run with the project's interpreter, one benchmark at a time:

    nice -n 5 python benchmarks/bench_maps.py                 # the 40 x 101 map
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
4. The auto map (``method="auto"``, the default) on the grid of the reproduction's NS map
   (``--auto-ratios`` x ``--auto-wbar``, 11 x 26), 2 workers, against the brute-force NS
   map of that grid (``--ns-map``; default ``benchmarks/data/fig_map_T_Du_ns.nc``, the NS
   map the reproduction computed until the auto map replaced it - commit f32224c, 909 s of
   task time; ``geardyn.rattle_map(params, method="ns", wbar=(0.80, 1.05, 26),
   ratios=(0.5, 2.0, 11))`` recomputes it; its own task time is read from it): the regime of every cell, and in every cell where NS impacts whether
   the auto rattle power lies inside its 95 % interval of the NS value or within 10 %;
   task time of both. Then a 40 x 101 auto map beside the HBM-only map (2 workers, wall).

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
    ap.add_argument("--auto-ratios", type=int, default=11)
    ap.add_argument("--auto-wbar", type=int, default=26)
    ap.add_argument("--ns-map", default="benchmarks/data/fig_map_T_Du_ns.nc")
    ap.add_argument("--skip", default="", help="comma list of parts to skip: 1,2,3,4,5")
    a = ap.parse_args(argv)
    skip = set(a.skip.split(",")) - {""}
    p = geardyn.paper_parameters("IV", zeta=0.013)
    grid = dict(wbar=(0.80, 1.05, a.wbar), parameter="T_Du", ratios=(0.5, 2.0, a.ratios),
                nmax=6, eta=2, method="hbm")
    print(f"cores usable: {cluster.usable_cores()}; {load()}", flush=True)
    # warm-up: numba caches on disk, imports
    timed_map(p, 1, wbar=(0.85, 0.95, 3), parameter="T_Du", ratios=[1.0], method="hbm")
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
        wall_h, dh, _ = timed_map(p, 2, nmax=6, eta=2, method="hbm", **coarse)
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
    if "4" not in skip:
        auto_against_ns(p, a)
    if "5" not in skip:
        print("\n5. a 40 x 101 T_Du map, 2 workers: auto against HBM only (wall)", flush=True)
        big = dict(wbar=(0.80, 1.05, 101), parameter="T_Du", ratios=(0.5, 2.0, 40))
        for m in ("hbm", "auto"):
            before = load()
            wall, ds, up = timed_map(p, 2, method=m, **big)
            extra = (f", NS in {int((ds.cell_method == 'ns').sum())} of "
                     f"{ds.cell_method.size} cells" if m == "auto" else "")
            print(f"   {m}: {wall:.1f} s wall (cluster start {up:.1f} s), task time "
                  f"{task_seconds(ds):.1f} s{extra}; {before} -> {load()}", flush=True)


def auto_against_ns(p, a):
    """Part 4 of the module docstring."""
    import numpy as np
    import xarray as xr
    ns = xr.open_dataset(a.ns_map).load()
    print(f"\n4. auto map {a.auto_ratios} x {a.auto_wbar} against the NS map {a.ns_map}",
          flush=True)
    before = load()
    wall, ds, up = timed_map(p, 2, wbar=(0.80, 1.05, a.auto_wbar), parameter="T_Du",
                             ratios=(0.5, 2.0, a.auto_ratios), method="auto")
    assert np.allclose(ds.wbar, ns.wbar) and np.allclose(ds.ratio, ns.ratio)
    n_cells = ds.cell_method.size
    n_ns = int((ds.cell_method == "ns").sum())
    t_auto, t_ns = task_seconds(ds), task_seconds(ns)
    ra, rn = ds.map_regime.values, ns.map_regime.values
    same = ra == rn
    imp = (rn != "none") & (rn != "")
    pa, pn = ds.rattle_power_max.values, ns.rattle_power_max.values
    hw = ds.rattle_power_hw_max.values
    ok = (np.abs(pa - pn) <= hw) | (np.abs(pa - pn) <= 0.1 * np.abs(pn))
    ns_part = float(ds.task_ns_seconds.sum())
    print(f"   auto: {wall:.1f} s wall, task time {t_auto:.1f} s (of it NS {ns_part:.1f} s, the floor "
          f"of any auto map that integrates these cells: {ns_part / t_ns:.0%} of the NS map); NS map task time {t_ns:.1f} s "
          f"(auto / NS {t_auto / t_ns:.0%}; target <= 30 %); NS in {n_ns} of {n_cells} cells; "
          f"{before} -> {load()}", flush=True)
    print(f"   same regime: {same.sum()} of {n_cells} cells ({same.mean():.1%}; target >= 98 %)")
    print(f"   rattle power where NS impacts: inside the auto interval or within 10 % at "
          f"{int(ok[imp].sum())} of {int(imp.sum())} ({ok[imp].mean():.1%}; target >= 95 %)")
    for i, j in zip(*np.nonzero(~same | (imp & ~ok))):
        print(f"     T_Du ratio {float(ds.ratio[i]):.2f}, w_bar {float(ds.wbar[j]):.2f}: "
              f"{ds.cell_method.values[i, j]}, regime auto {ra[i, j]!r} NS {rn[i, j]!r}, "
              f"rattle power auto {pa[i, j]:.4g} +- {hw[i, j]:.2g} W, NS {pn[i, j]:.4g} W",
              flush=True)


if __name__ == "__main__":
    main()
