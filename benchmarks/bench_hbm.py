"""Benchmark: HBM continuation with Hill stability, and HBM against NS on one grid.

Case IV, zeta = 0.013, w_bar 0.80 -> 1.00:
  1. N_max = 6, eta = 2, Hill at every point: wall seconds (median of --repeat runs after a
     JIT warm-up), points, folds, completed?
  2. the same for N_max = 24;
  3. NS (geardyn.simulate_sweep, up and down) on the 41-point grid 0.80:0.005:1.00 against
     the N_max = 6 HBM continuation (median of --repeat runs right after the NS), both
     timed in this one run: the ratio NS / HBM (paper: 3 h / 89 s = 121x).
Prints one line per figure and a JSON summary as its last line. Timings are wall seconds
on a shared 2-core machine: quote medians and the ratio, not single runs.

    python benchmarks/bench_hbm.py [--repeat 3] [--skip-ns] [--skip-24]
"""
import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small dense problems: threads only hurt

import numpy as np  # noqa: E402

import geardyn  # noqa: E402
from geardyn.continuation import solve_and_continue  # noqa: E402


def hbm_run(sys_, nmax, eta, w0=0.80, w1=1.00, **kw):
    t = time.perf_counter()
    br = solve_and_continue(sys_, w0, w1, nmax=nmax, eta=eta, stability=True, **kw)
    return time.perf_counter() - t, br


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-ns", action="store_true")
    ap.add_argument("--skip-24", action="store_true")
    ap.add_argument("--max-points-24", type=int, default=1500)
    a = ap.parse_args(argv)
    p = geardyn.paper_parameters(case="IV", zeta=0.013)
    sys_ = geardyn.Driveline(p).system()
    summary = {}
    hbm_run(sys_, 6, 2, 0.80, 0.81)  # JIT warm-up (force kernels)
    for nmax, extra in ((6, {}), (24, {"max_points": a.max_points_24})):
        if nmax == 24 and a.skip_24:
            continue
        times, br = [], None
        for _ in range(a.repeat):
            dt, br = hbm_run(sys_, nmax, 2, **extra)
            times.append(dt)
        med = statistics.median(times)
        summary[f"hbm_n{nmax}"] = dict(median_s=med, runs_s=times, points=len(br),
                                       folds=int(sum(br.fold)), completed=br.completed,
                                       stop_reason=br.stop_reason,
                                       corners=len(br.extra.get("corners", [])),
                                       reduced_to_eta1=br.reduced)
        print(f"HBM N_max={nmax} eta=2 Hill every point: median {med:.3f} s over {a.repeat} "
              f"(runs {', '.join(f'{t:.3f}' for t in times)}), {len(br)} points, "
              f"{sum(br.fold)} folds, completed={br.completed} ({br.stop_reason})", flush=True)
    if not a.skip_ns:
        grid = np.round(np.linspace(0.80, 1.00, 41), 6)
        t = time.perf_counter()
        up = geardyn.simulate_sweep(p, grid, "up", progress=False)
        dn = geardyn.simulate_sweep(p, grid[::-1], "down", progress=False)
        t_ns = time.perf_counter() - t
        runs = [hbm_run(sys_, 6, 2)[0] for _ in range(a.repeat)]
        t_hbm = statistics.median(runs)
        summary["hbm_vs_ns"] = dict(ns_s=t_ns, hbm_s=t_hbm, hbm_runs_s=runs, ratio=t_ns / t_hbm,
                                    ns_unconverged=int((~up.converged).sum() + (~dn.converged).sum()))
        print(f"NS up+down on 41 frequencies: {t_ns:.2f} s; HBM N_max=6 continuation right "
              f"after it: median {t_hbm:.3f} s of {a.repeat} (runs {', '.join(f'{x:.3f}' for x in runs)}); "
              f"NS/HBM = {t_ns / t_hbm:.0f}x (paper 121x)", flush=True)
    print(json.dumps(summary))


if __name__ == "__main__":
    sys.exit(main())
