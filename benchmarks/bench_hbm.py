"""Benchmark: HBM continuation with its stability verdict, and HBM against NS on one grid.

Case IV, zeta = 0.013, w_bar 0.80 -> 1.00:
  1. harmonics up to 6 w (N_max = 6, eta = 2; docs/model.md section 12), the default
     verdict (Floquet, geardyn.engine.floquet) and Hill's side by side at every point:
     wall seconds (median of --repeat runs after a JIT warm-up), points, folds, completed?,
     and the one-period return check (hbm_response's verify) per point, median of 40
     points (target with Floquet: <= 0.5 s);
  2. the same up to 12 w (N_max = 12; target <= 5 s) and 24 w (N_max = 24, --repeat-24 runs;
     measured and reported);
  3. NS (geardyn.simulate_sweep, up and down) on the 41-point grid 0.80:0.005:1.00 against
     the N_max = 6 HBM continuation (median of --repeat runs right after the NS), both
     timed in this one run: the ratio NS / HBM (paper: 3 h / 89 s = 121x);
  4. for 1. and 2., where the time goes: the continuation alone (stability off, median of
     --repeat runs) and the Hill eigenproblems alone (each point's Hill problem re-solved
     serially on the traced branch: total CPU seconds and the median per point), hence the
     floor on 2 cores with Hill at every point, max(continuation, (Hill + continuation) / 2)
     (the tracer is serial; the Hill problems can share both cores with it).
Prints one line per figure and a JSON summary as its last line. Timings are wall seconds
on a shared 2-core machine: quote medians and the ratio, not single runs.

    python benchmarks/bench_hbm.py [--repeat 3] [--skip-ns] [--skip-24] [--repeat-24 1]
"""
import argparse
import json
import statistics
import sys
import time

import geardyn  # noqa: E402  (first: one BLAS thread before numpy; small dense problems)
import numpy as np  # noqa: E402
from geardyn.engine.continuation import solve_and_continue  # noqa: E402


def hbm_run(sys_, nmax, eta, w0=0.80, w1=1.00, stability="hill", **kw):
    t = time.perf_counter()
    br = solve_and_continue(sys_, w0, w1, nmax=nmax, eta=eta, stability=stability, **kw)
    return time.perf_counter() - t, br


def return_check_cost(br, n=40):
    """Median seconds of the one-period return check (shooting.return_residual, the
    tolerance hbm_response uses) over n points spread along the branch."""
    from geardyn.engine.shooting import return_residual
    times = []
    for i in np.linspace(0, len(br) - 1, min(n, len(br))).astype(int):
        t = time.perf_counter()
        return_residual(br, int(i))
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def verdict_cost(br, stability="hill"):
    """The stability verdict's problems alone on a traced branch (``stability``: "hill" or
    "floquet", the one the branch was traced with): each point's Jacobian is rebuilt and
    its verdict timed serially (one thread). Returns (total s, median s per point); checks
    that the exponents are the ones the continuation stored."""
    from geardyn.engine import hbm
    from geardyn.engine import stability as st
    verdict = st.choose(stability)
    Fhat = br.basis.forcing(br.system)
    times = []
    for i in range(len(br)):
        _, J, _, aux = hbm.residual(br.system, br.basis, br.X[i], br.w[i], Fhat)
        t = time.perf_counter()
        ex = verdict.exponents(br.system, br.basis, br.w[i], br.X[i], J, aux[1])
        times.append(time.perf_counter() - t)
        if br.exponents[i] is not None and not np.allclose(ex, br.exponents[i], rtol=1e-6,
                                                           atol=1e-9 * br.w[i], equal_nan=True):
            raise RuntimeError(f"verdict_cost: point {i} gives other {verdict.name} exponents "
                               f"than the branch")
    return float(np.sum(times)), float(np.median(times))


def two_core_floor(t_cont, t_hill):
    """Wall-time floor of a serial tracer with Hill problems sharing both cores with it."""
    return max(t_cont, (t_hill + t_cont) / 2)


def floor_line(label, t_cont, t_hill, per_point, points, t_full):
    """One printed line (and dict) of the time split of a continuation with Hill."""
    floor = two_core_floor(t_cont, t_hill)
    print(f"  {label}: continuation alone {t_cont:.3f} s; Hill alone {t_hill:.3f} s CPU "
          f"({points} points, median {per_point * 1e3:.2f} ms each); floor on 2 cores "
          f"{floor:.3f} s against {t_full:.3f} s measured", flush=True)
    return dict(continuation_s=t_cont, hill_cpu_s=t_hill, hill_ms_per_point=per_point * 1e3,
                floor_2_cores_s=floor)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-ns", action="store_true")
    ap.add_argument("--skip-24", action="store_true")
    ap.add_argument("--max-points", type=int, default=1500, help="cap of the 12 w trace")
    ap.add_argument("--max-points-24", type=int, default=4000)
    ap.add_argument("--repeat-24", type=int, default=1)
    a = ap.parse_args(argv)
    p = geardyn.paper_parameters(case="IV", zeta=0.013)
    sys_ = geardyn.Driveline(p).system()
    summary = {}
    hbm_run(sys_, 6, 2, 0.80, 0.81)  # JIT warm-up (force kernels)
    hbm_run(sys_, 6, 2, 0.80, 0.81, stability="floquet")
    for nmax, extra in ((6, {}), (12, {"max_points": a.max_points}),
                        (24, {"max_points": a.max_points_24})):
        if nmax == 24 and a.skip_24:
            continue
        times, br = [], None
        repeat = a.repeat_24 if nmax == 24 else a.repeat
        for _ in range(repeat):
            dt, br = hbm_run(sys_, nmax, 2, **extra)
            times.append(dt)
        med = statistics.median(times)
        fl = [hbm_run(sys_, nmax, 2, stability="floquet", **extra) for _ in range(repeat)]
        med_fl = statistics.median(t for t, _ in fl)
        br_fl = fl[-1][1]
        rc = return_check_cost(br_fl)
        print(f"HBM up to {nmax} w, Floquet every point (the default verdict): median "
              f"{med_fl:.3f} s over {repeat} (runs {', '.join(f'{t:.3f}' for t, _ in fl)}), "
              f"{len(br_fl)} points, {sum(br_fl.stable)} stable; return check "
              f"{rc * 1e3:.1f} ms per point (x {len(br_fl)} = {rc * len(br_fl):.2f} s)",
              flush=True)
        summary[f"hbm_n{nmax}_floquet"] = dict(median_s=med_fl, points=len(br_fl),
                                               stable=int(sum(br_fl.stable)),
                                               return_check_ms_per_point=rc * 1e3)
        summary[f"hbm_n{nmax}"] = dict(median_s=med, runs_s=times, points=len(br),
                                       folds=int(sum(br.fold)), completed=br.completed,
                                       stop_reason=br.stop_reason,
                                       corners=len(br.corners),
                                       reduced_to_eta1=br.reduced)
        print(f"HBM up to {nmax} w (N_max={nmax}, eta=2), Hill every point: median {med:.3f} s over {repeat} "
              f"(runs {', '.join(f'{t:.3f}' for t in times)}), {len(br)} points, "
              f"{sum(br.fold)} folds, completed={br.completed} ({br.stop_reason})", flush=True)
        cont = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            solve_and_continue(sys_, 0.80, 1.00, nmax=nmax, eta=2, stability=False, **extra)
            cont.append(time.perf_counter() - t0)
        t_hill, per = verdict_cost(br, "hill")
        summary[f"hbm_n{nmax}"].update(floor_line(f"N_max={nmax}", statistics.median(cont),
                                                  t_hill, per, len(br), med))
    if not a.skip_ns:
        grid = np.round(np.linspace(0.80, 1.00, 41), 6)
        t = time.perf_counter()
        up = geardyn.simulate_sweep(p, grid, "up", progress=False)
        dn = geardyn.simulate_sweep(p, grid[::-1], "down", progress=False)
        t_ns = time.perf_counter() - t
        runs = [hbm_run(sys_, 6, 2)[0] for _ in range(a.repeat)]
        t_hbm = statistics.median(runs)
        summary["hbm_vs_ns"] = dict(ns_s=t_ns, hbm_s=t_hbm, hbm_runs_s=runs, ratio=t_ns / t_hbm,
                                    ns_unconverged=int((~up["converged"]).sum() + (~dn["converged"]).sum()))
        print(f"NS up+down on 41 frequencies: {t_ns:.2f} s; HBM N_max=6 continuation right "
              f"after it: median {t_hbm:.3f} s of {a.repeat} (runs {', '.join(f'{x:.3f}' for x in runs)}); "
              f"NS/HBM = {t_ns / t_hbm:.0f}x (paper 121x)", flush=True)
    print(json.dumps(summary))


if __name__ == "__main__":
    sys.exit(main())
