"""Converged Floquet multipliers (geardyn.engine.floquet) against Hill's method along the
HBM response: cost, convergence in the step count, and the two stability verdicts
(docs/model.md, section 20).

Case IV, zeta = 0.013, eta = 2, w_bar 0.80 -> 1.00, harmonics up to 6 w (the paper's
N_max = 6) and 12 w, traced by solve_and_continue with stability off; then, at every point:

* the cost of :func:`geardyn.engine.floquet.multipliers` at 16, 32, 64 (the default) and
  128 Magnus steps per excitation period, and of Hill's method - the residual that gives its
  J and fv (:func:`geardyn.engine.hbm.residual`) timed apart from Hill itself
  (:func:`geardyn.engine.hill.floquet_exponents`); medians over the points, ms;
* the relative error of |mu|max at each step count against 512 steps (max and median); the
  points where 512 steps is itself not converged (|mu|max differs from 2048 steps by more
  than 1e-4) and the max error over the others; the point of largest error at 64 steps
  with |mu|max as the steps grow to 4096, for the law (sigma_g = 1e10) and for the same
  series with a sharp gear law (sigma_g = inf);
* the verdicts, Hill's against Floquet's at the default steps: both stable, both unstable,
  Hill stable / Floquet unstable, Hill unstable / Floquet stable, the w_bar range of each
  disagreement, the median and max Floquet |mu|max where only Hill says stable, and at how
  many points the Floquet verdict at 64 steps differs from that at 512.

Prints markdown tables.

    python benchmarks/floquet_vs_hill.py [--nmax 6 12]
"""
import argparse
import dataclasses
import math
import time

import geardyn  # noqa: E402  (first: one BLAS thread before numpy)
import numpy as np  # noqa: E402
from geardyn.engine import floquet, hbm, hill  # noqa: E402
from geardyn.engine.continuation import solve_and_continue  # noqa: E402

STEPS = (16, 32, 64, 128)
REF = 512
CHECK = 2048       # the reference counts as converged where it agrees with this to 1e-4
WORST = (16, 32, 64, 128, 256, 512, 1024, 2048, 4096)


def timed(f, *a, **k):
    t = time.perf_counter()
    r = f(*a, **k)
    return r, time.perf_counter() - t


def compare(sys_, nmax, sharp):
    t0 = time.perf_counter()
    br = solve_and_continue(sys_, 0.80, 1.00, nmax=nmax, eta=2, stability=False,
                            max_points=1500)
    t_trace = time.perf_counter() - t0
    basis = br.basis
    Fhat = basis.forcing(sys_)
    # warm-up (compiled kernels load from the cache)
    floquet.multipliers(sys_, basis, br.X[0], br.w[0])
    _, J, _, (fu, fv) = hbm.residual(sys_, basis, br.X[0], br.w[0], Fhat)
    hill.floquet_exponents(sys_, basis, br.w[0], J, fv)
    n = len(br)
    cost = {s: np.empty(n) for s in STEPS + (REF,)}
    amax = {s: np.empty(n) for s in STEPS + (REF,)}
    fstable = {s: np.empty(n, dtype=bool) for s in STEPS + (REF,)}
    t_res, t_hill = np.empty(n), np.empty(n)
    hstable = np.empty(n, dtype=bool)
    hmu = np.empty(n)
    for i in range(n):
        X, w = br.X[i], br.w[i]
        for s in STEPS + (REF,):
            mu, cost[s][i] = timed(floquet.multipliers, sys_, basis, X, w, steps=s)
            amax[s][i] = abs(mu[0])
            fstable[s][i] = floquet.is_stable(mu)
        (_, J, _, (fu, fv)), t_res[i] = timed(hbm.residual, sys_, basis, X, w, Fhat)
        ex, t_hill[i] = timed(hill.floquet_exponents, sys_, basis, w, J, fv)
        hstable[i] = hill.is_stable(ex, w, basis.eta)
        hmu[i] = np.max(np.abs(hill.multipliers(ex, w, basis.eta)))
    wbar = np.array(br.lam)
    rel = {s: np.abs(amax[s] / amax[REF] - 1) for s in STEPS}
    check = np.array([abs(floquet.multipliers(sys_, basis, br.X[i], br.w[i], steps=CHECK)[0])
                      for i in range(n)])
    ok = np.abs(check / amax[REF] - 1) < 1e-4
    j = int(np.argmax(rel[64]))
    worst = [(s, float(abs(floquet.multipliers(sys_, basis, br.X[j], br.w[j],
                                                steps=s)[0])),
              float(abs(floquet.multipliers(sharp, basis, br.X[j], br.w[j], steps=s)[0])))
             for s in WORST]
    fs = fstable[64]
    groups = {"both stable": hstable & fs, "both unstable": ~hstable & ~fs,
              "Hill stable, Floquet unstable": hstable & ~fs,
              "Hill unstable, Floquet stable": ~hstable & fs}
    return dict(nmax=nmax, points=n, trace_s=t_trace, completed=br.completed,
                cost={s: 1e3 * float(np.median(cost[s])) for s in STEPS + (REF,)},
                residual_ms=1e3 * float(np.median(t_res)),
                hill_ms=1e3 * float(np.median(t_hill)),
                rel={s: (float(rel[s].max()), float(np.median(rel[s]))) for s in STEPS},
                rel_ok={s: float(rel[s][ok].max()) for s in STEPS},
                n_bad_ref=int(np.sum(~ok)),
                worst=dict(wbar=float(wbar[j]), index=j, mu=worst),
                groups={k: (int(v.sum()),
                            (float(wbar[v].min()), float(wbar[v].max())) if v.any() else None)
                        for k, v in groups.items()},
                only_hill_mu=(float(np.median(amax[REF][hstable & ~fs])),
                              float(amax[REF][hstable & ~fs].max()))
                if np.any(hstable & ~fs) else None,
                verdict_64_vs_512=int(np.sum(fstable[64] != fstable[REF])),
                both_stable_lead=float(np.max(np.abs(hmu - amax[REF])[hstable & fs]))
                if np.any(hstable & fs) else None)


def report(rs):
    cols = " | ".join(f"{r['nmax']} w ({r['points']} points)" for r in rs)
    sep = " | ".join("---" for _ in rs)
    print(f"\n### Cost per point (median over the points, ms)\n\n| | {cols} |\n| --- | {sep} |")
    for s in STEPS + (REF,):
        print(f"| Floquet, {s} steps | " + " | ".join(f"{r['cost'][s]:.2f}" for r in rs)
              + " |")
    print("| Hill (floquet_exponents only) | " + " | ".join(f"{r['hill_ms']:.2f}" for r in rs)
          + " |")
    print("| residual for Hill's J, fv | " + " | ".join(f"{r['residual_ms']:.3f}" for r in rs)
          + " |")
    print("| trace alone (s, whole branch) | " + " | ".join(f"{r['trace_s']:.2f}" for r in rs)
          + " |")
    print(f"\n### Relative error of the Floquet \\|mu\\|max against {REF} steps: max / median"
          f"\n\n| steps | {cols} |\n| --- | {sep} |")
    for s in STEPS:
        print(f"| {s} | " + " | ".join(f"{r['rel'][s][0]:.2e} / {r['rel'][s][1]:.2e}"
                                       for r in rs) + " |")
    print(f"| points where {REF} and {CHECK} steps differ by > 1e-4 | " + " | ".join(
        str(r["n_bad_ref"]) for r in rs) + " |")
    for s in STEPS:
        print(f"| {s}: max over the other points | " + " | ".join(
            f"{r['rel_ok'][s]:.2e}" for r in rs) + " |")
    print("| largest error at 64 steps: w_bar | " + " | ".join(
        f"{r['worst']['wbar']:.5f} (point {r['worst']['index']})" for r in rs) + " |")
    for k, s in enumerate(WORST):
        print(f"| ... there \\|mu\\|max at {s} steps: the law / sigma_g = inf | " + " | ".join(
            f"{r['worst']['mu'][k][1]:.6g} / {r['worst']['mu'][k][2]:.6g}" for r in rs) + " |")
    print(f"\n### Verdicts: Hill against Floquet at 64 steps\n\n| | {cols} |\n| --- | {sep} |")
    for k in rs[0]["groups"]:
        cells = []
        for r in rs:
            cnt, rng = r["groups"][k]
            cells.append(f"{cnt}" + (f" (w_bar {rng[0]:.4f}-{rng[1]:.4f})"
                                     if rng and "," in k else ""))
        print(f"| {k} | " + " | ".join(cells) + " |")
    print("| Floquet \\|mu\\|max where only Hill says stable: median / max | " + " | ".join(
        f"{r['only_hill_mu'][0]:.3g} / {r['only_hill_mu'][1]:.3g}" if r["only_hill_mu"]
        else "-" for r in rs) + " |")
    print("| leading \\|mu\\| difference Hill - Floquet where both say stable (max) | "
          + " | ".join(f"{r['both_stable_lead']:.2e}" if r["both_stable_lead"] is not None
                       else "-" for r in rs) + " |")
    print(f"| points where the Floquet verdict at 64 steps differs from {REF} | "
          + " | ".join(str(r["verdict_64_vs_512"]) for r in rs) + " |")
    print("| branch completed | " + " | ".join(str(r["completed"]) for r in rs) + " |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nmax", type=int, nargs="+", default=[6, 12])
    a = ap.parse_args(argv)
    p = geardyn.paper_parameters(case="IV", zeta=0.013)
    sys_ = geardyn.Driveline(p).system()
    sharp = geardyn.Driveline(dataclasses.replace(p, sigma_g=math.inf)).system()
    t = time.perf_counter()
    rs = [compare(sys_, nmax, sharp) for nmax in a.nmax]
    report(rs)
    print(f"\n(one run, {time.perf_counter() - t:.0f} s)")


if __name__ == "__main__":
    main()
