"""Wall time of the five bifurcation diagrams (Figs. 11-15) and their thresholds.

For each parameter (the ranges of reproduce.py) ``geardyn.bifurcation`` is run
``--repeats`` times at w_bar = 0.9, N_max = 6, eta = 2; printed: the median and all wall
times, points, branch pieces / curves, completeness, every stop reason, the thresholds
beside the paper's and, with ``--cross-check``, the NS cross-check at three ratios.

    python benchmarks/bench_bifurcation.py [--repeats 3] [--only T_Du,zeta] [--cross-check]
"""
import argparse
import statistics
import time

import geardyn  # first: one BLAS thread before numpy loads
import pandas as pd

from geardyn.driveline import diagrams as B  # noqa: E402
from geardyn.pipeline import claims  # noqa: E402

RANGES = {"T_Du": (0.5, 2.0), "zeta": (0.8, 1.6), "k_C4": (0.6, 1.2), "I_f": (0.9, 1.2),
          "I_ou": (0.5, 1.2)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--only", default="")
    ap.add_argument("--cross-check", action="store_true")
    args = ap.parse_args()
    names = [n for n in RANGES if not args.only or n in args.only.split(",")]
    p = geardyn.paper_parameters()
    geardyn.bifurcation(p, "T_Du", 0.99, 1.01)          # compile / warm up
    pd.set_option("display.width", 250)
    pd.set_option("display.max_columns", 30)
    summary = []
    for name in names:
        lo, hi = RANGES[name]
        times, df = [], None
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            df = geardyn.bifurcation(p, name, lo, hi)
            times.append(time.perf_counter() - t0)
        th = claims.with_paper(geardyn.thresholds(df, claims.paper_thresholds(name)["side"]))
        print(f"\n=== {name}/{name}_n in [{lo}, {hi}]: median {statistics.median(times):.1f} s "
              f"(runs: {', '.join(f'{t:.1f}' for t in times)}), {len(df)} points, "
              f"{df['branch'].nunique()} piece(s), {df['curve'].nunique()} curve(s), "
              f"complete {df.completed}")
        for s in df.starts:
            print("  start", {k: (round(v, 6) if isinstance(v, float) else v)
                              for k, v in s.items() if k != "X"})
        for r in df.stop_reasons:
            print("  stop:", r)
        print("  folds:", [round(f["ratio"], 5) for f in df.folds])
        print("  " + th["description"])
        print(f"  stable only: no impact {th['no_impact']['stable_only']['measured']}, "
              f"single solution {th['single_solution']['stable_only']['measured']}")
        row = dict(parameter=name, median_s=statistics.median(times), points=len(df),
                   curves=df["curve"].nunique(), complete=df.completed,
                   no_impact=th["no_impact"]["measured"], no_impact_paper=th["no_impact"]["paper"],
                   single=th["single_solution"]["measured"],
                   single_paper=th["single_solution"]["paper"], side=th["side"])
        if args.cross_check:
            t0 = time.perf_counter()
            cc = B.cross_check(df)
            row["cross_check_s"] = time.perf_counter() - t0
            print(cc[["ratio", "start", "start_from", "n_solutions", "n_stable", "ns_d4_max",
                      "ns_d4_mean", "ns_d4_min", "nearest", "landed", "expected",
                      "deviation_mm", "separation_mm", "ns_regime", "converged",
                      "seconds"]].to_string())
        summary.append(row)
    print("\n", pd.DataFrame(summary).to_string())


if __name__ == "__main__":
    main()
