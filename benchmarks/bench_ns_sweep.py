"""Benchmark: NS frequency sweeps (geardyn.simulate_sweep), Case IV, zeta = 0.013.

41 frequencies w_bar = 0.80 ... 1.00 (step 0.005), swept up then down, at the default
integration tolerance. Prints

  * wall seconds for both sweeps: median of --repeat runs after a JIT warm-up (and the
    process CPU seconds beside it: the machine is shared, wall time depends on the load),
    one sweep after the other and, beside it, the two sweeps in two threads;
  * the largest deviation of d4_max / d4_min (um) from the same sweeps at a 100x tighter
    integration tolerance (ss_tol follows tol), over all rows and over the rows that are
    periodic (converged) in both, and the rows where the regime differs;
  * both sweeps at the default tolerance (regime, d4 max/min, periodicity).

The paper's NS needed 3 hours for its frequency response. Target here: <= 30 s for both
sweeps with deviation <= 0.5 um. Last line: a JSON summary.

    python benchmarks/bench_ns_sweep.py [--repeat 3] [--tol 1e-5]
"""
import argparse
import json
import statistics
import sys
import time
from concurrent.futures import ThreadPoolExecutor


import geardyn  # noqa: E402  (first: one BLAS thread before numpy loads)
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from geardyn.driveline.response import simulate_sweep  # noqa: E402
from geardyn.engine.steady import SteadyOptions  # noqa: E402

WBAR = np.round(np.linspace(0.80, 1.00, 41), 6)


def both(params, tol, threads=False):
    """Up- and down-sweep, one after the other or in two threads (the RK kernel releases
    the GIL). Returns wall s, process CPU s, up, down."""
    t, c = time.perf_counter(), time.process_time()
    if threads:
        with ThreadPoolExecutor(2) as ex:
            fu = ex.submit(simulate_sweep, params, WBAR, "up", tol=tol, progress=False)
            fd = ex.submit(simulate_sweep, params, WBAR, "down", tol=tol, progress=False)
            up, down = fu.result(), fd.result()
    else:
        up = simulate_sweep(params, WBAR, "up", tol=tol, progress=False)
        down = simulate_sweep(params, WBAR, "down", tol=tol, progress=False)
    return time.perf_counter() - t, time.process_time() - c, up, down


def deviation(a, b):
    """Per-row |d4_max| and |d4_min| differences (um) of two sweeps on the same grid."""
    a = a.to_frame().sort_values("wbar").reset_index(drop=True)
    b = b.to_frame().sort_values("wbar").reset_index(drop=True)
    dev = pd.DataFrame({"wbar": a.wbar,
                        "dmax_um": (a.d4_max - b.d4_max).abs() * 1e3,
                        "dmin_um": (a.d4_min - b.d4_min).abs() * 1e3,
                        "periodic": a.converged & b.converged,
                        "regime": a.regime, "regime_ref": b.regime})
    dev["dev_um"] = dev[["dmax_um", "dmin_um"]].max(axis=1)
    return dev


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--tol", type=float, default=SteadyOptions().tol)
    ap.add_argument("--no-threads", action="store_true", help="skip the 2-thread timing")
    args = ap.parse_args(argv)
    params = geardyn.paper_parameters("IV", zeta=0.013)

    # JIT warm-up (compile or load the cache) on two frequencies
    simulate_sweep(params, [0.8, 0.805], "up", tol=args.tol, progress=False)

    walls, cpus, pwalls = [], [], []
    for i in range(args.repeat):
        wall, cpu, up, down = both(params, args.tol)
        walls.append(wall)
        cpus.append(cpu)
        print(f"run {i + 1}: up then down {wall:.2f} s wall, {cpu:.2f} s CPU", flush=True)
        if not args.no_threads:
            pwall, pcpu, up_p, down_p = both(params, args.tol, threads=True)
            pwalls.append(pwall)
            same = all(np.array_equal(a[c].to_numpy(), b[c].to_numpy())
                       for a, b in ((up, up_p), (down, down_p))
                       for c in ("d4_max", "d4_min", "periods"))
            print(f"       up | down in 2 threads {pwall:.2f} s wall, {pcpu:.2f} s CPU "
                  f"(identical results: {same})", flush=True)
    wall_med, cpu_med = statistics.median(walls), statistics.median(cpus)
    print(f"both sweeps (41 + 41 frequencies), tol = {args.tol:g}: median {wall_med:.2f} s "
          f"wall ({cpu_med:.2f} s CPU) over {args.repeat} runs, one after the other")
    pwall_med = statistics.median(pwalls) if pwalls else None
    if pwalls:
        print(f"  in two threads: median {pwall_med:.2f} s wall")

    ref_wall, ref_cpu, up_ref, down_ref = both(params, args.tol / 100)
    print(f"reference sweeps at tol = {args.tol / 100:g}: {ref_wall:.1f} s wall")
    devs = []
    for name, a, b in (("up", up, up_ref), ("down", down, down_ref)):
        d = deviation(a, b)
        d["sweep"] = name
        devs.append(d)
    dev = pd.concat(devs, ignore_index=True)
    worst = dev.loc[dev.dev_um.idxmax()]
    per = dev[dev.periodic]
    worst_p = per.loc[per.dev_um.idxmax()] if len(per) else None
    print(f"largest deviation of d4_max/d4_min from the tol/100 sweeps: "
          f"{worst.dev_um:.3f} um (sweep {worst.sweep}, wbar {worst.wbar:.3f}, "
          f"{'periodic' if worst.periodic else 'not periodic'})")
    if worst_p is not None:
        print(f"  over the {len(per)} rows periodic in both: {worst_p.dev_um:.3f} um "
              f"(sweep {worst_p.sweep}, wbar {worst_p.wbar:.3f})")
    nonper = dev[~dev.periodic]
    if len(nonper):
        print(f"  over the {len(nonper)} rows not periodic in one of them: "
              f"max {nonper.dev_um.max():.3f} um, median {nonper.dev_um.median():.3f} um")
    mism = dev[dev.regime != dev.regime_ref]
    print(f"  regime differs from the reference in {len(mism)} of {len(dev)} rows"
          + (": " + ", ".join(f"{r.sweep} {r.wbar:.3f} ({r.regime} vs {r.regime_ref})"
                              for r in mism.itertuples()) if len(mism) else ""))

    cols = ["wbar", "d4_max", "d4_mean", "d4_min", "regime", "converged", "multiplicity",
            "periods", "seconds"]
    with pd.option_context("display.width", 200, "display.max_rows", 100,
                           "display.float_format", "{:.5f}".format):
        for name, df in (("up", up), ("down", down)):
            print(f"\n{name}-sweep (tol {args.tol:g}):")
            print(df[cols].to_string(index=False))

    summary = dict(benchmark="ns_sweep", case="IV", zeta=0.013, n_frequencies=int(WBAR.size),
                   tol=args.tol, repeat=args.repeat, wall_s=walls, wall_median_s=wall_med,
                   cpu_median_s=cpu_med, threads_wall_s=pwalls,
                   threads_wall_median_s=pwall_med, ref_tol=args.tol / 100, ref_wall_s=ref_wall,
                   max_dev_um=float(worst.dev_um),
                   max_dev_periodic_um=float(worst_p.dev_um) if worst_p is not None else None,
                   regime_mismatches=int(len(mism)),
                   target={"wall_s": 30.0, "dev_um": 0.5})
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
