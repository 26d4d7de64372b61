"""Benchmark: how much of a branch Hill tracking could skip - the centroid selection along
the response branch.

The full Hill method (geardyn.engine.hill) keeps, of the 2 n H eigenvalues of the Hill
matrix, the 2 n whose eigenvectors have the smallest |centroid| kappa. A tracked method
follows the previous point's selected eigenpairs instead; it gives the full method's
exponents only where the full selection picks the continuations of the eigenpairs it
picked before, and it can only be sure of that where the selection has a margin. This
script measures both along the branch of bench_hbm.py (Case IV, zeta = 0.013, eta = 2,
w_bar 0.80 -> 1.00, harmonics up to 6 and 12 w), from the full method's own eigenvalues
and centroids (``floquet_exponents(..., return_all=True)``) at every point:

  * margin: the smallest |kappa| of an unselected eigenvalue (the conjugate partner that
    the period-doubling rule skips excluded) less the largest |kappa| selected; a tracker
    that tests its selection against the untracked eigenvalues needs margin > the drift;
  * drift: per step, the largest change of |kappa| of a selected eigenvalue, matched to the
    nearest eigenvalue of the previous point;
  * switches: steps at which a selected eigenvalue's nearest eigenvalue at the previous
    point was not selected (the selection moved to another eigenpair); how many of them
    involve the leading pair (the largest Re lambda: the one that decides stability);
  * jumps: steps at which some selected exponent has no selected exponent of the previous
    point within 10 % of max(|lambda|, W) (the selected set is not continuous there);
  * verdict changes (stable <-> unstable between two points) and how many of them fall on a
    switch of the leading pair: there the verdict changes because the rule picked another
    eigenpair, with max Re lambda / W jumping (printed before -> after), not because an
    exponent crossed the imaginary axis.

From the measured Hill time per point (serial, median) and the continuation alone, it
prints the floor of any tracked method that must solve the switch points in full (it
cannot know of a switch without the spectrum): max(continuation, (continuation + switches
x Hill per point) / 2) on 2 cores, tracked points counted free, against the target.

    python benchmarks/bench_hill_selection.py [--nmax 6 12]
"""
import argparse
import json
import statistics
import time

import geardyn  # noqa: E402  (first: one BLAS thread before numpy)
import numpy as np  # noqa: E402
from geardyn.engine import hbm, hill  # noqa: E402
from geardyn.engine.continuation import solve_and_continue  # noqa: E402
from bench_hbm import two_core_floor  # noqa: E402

TARGET = {6: 0.3, 12: 5.0}


def selection_along(br):
    """Per point: (lam, |kappa|, selected mask, partner mask, W, Hill seconds, selected
    exponents)."""
    sys_, basis = br.system, br.basis
    Fhat = basis.forcing(sys_)
    out = []
    for i in range(len(br)):
        w = br.w[i]
        _, J, _, aux = hbm.residual(sys_, basis, br.X[i], w, Fhat)
        t = time.perf_counter()
        sel, lam, kappa = hill.floquet_exponents(sys_, basis, w, J, aux[1], return_all=True)
        dt = time.perf_counter() - t
        Wb = w / basis.eta
        chosen = np.array([np.min(np.abs(lam[j] - sel)) == 0.0 for j in range(lam.size)])
        negative_real = hill.negative_real_multiplier(lam, 2 * np.pi / Wb)
        partner = np.array([(not chosen[j]) and negative_real[j]
                            and np.min(np.abs(lam[j] - np.conj(sel))) <= 1e-9 * (abs(lam[j]) + Wb)
                            for j in range(lam.size)])
        out.append((lam, kappa, chosen, partner, Wb, dt, sel))
    return out


def statistics_of(rows):
    margin, drift, switch, jump, lead = [], [], 0, 0, 0
    verdicts, by_switch, examples = 0, 0, []
    for i, (lam, kappa, chosen, partner, Wb, _, sel) in enumerate(rows):
        rest = ~chosen & ~partner
        margin.append(kappa[rest].min() - kappa[chosen].max())
        if i == 0:
            continue
        plam, pkappa, pchosen = rows[i - 1][0], rows[i - 1][1], rows[i - 1][2]
        d, sw, jp = 0.0, False, False
        psel = plam[pchosen]
        top = np.sort(lam[chosen].real)[-2]           # the leading (conjugate) pair
        ld = False
        for j in np.flatnonzero(chosen):
            k = int(np.argmin(np.abs(plam - lam[j])))
            d = max(d, abs(pkappa[k] - kappa[j]))
            sw |= not pchosen[k]
            ld |= (not pchosen[k]) and lam[j].real >= top
            jp |= np.min(np.abs(psel - lam[j])) > 0.1 * max(abs(lam[j]), Wb)
        psel_ex, pW = rows[i - 1][6], rows[i - 1][4]
        if hill.is_stable(sel, Wb, 1) != hill.is_stable(psel_ex, pW, 1):
            verdicts += 1
            if ld:
                by_switch += 1
                examples.append((i, float(np.max(psel_ex.real) / pW), float(np.max(sel.real) / Wb)))
        drift.append(d)
        switch += sw
        jump += jp
        lead += ld
    margin, drift = np.array(margin), np.array(drift)
    return dict(points=len(rows), margin_median=float(np.median(margin)),
                margin_below_0p05=int(np.sum(margin < 0.05)),
                margin_below_0p1=int(np.sum(margin < 0.1)),
                drift_median=float(np.median(drift)), drift_p90=float(np.percentile(drift, 90)),
                margin_below_drift=int(np.sum(margin[1:] < drift)),
                switches=int(switch), switches_leading=int(lead), jumps=int(jump),
                verdict_changes=verdicts, verdict_changes_at_leading_switch=by_switch,
                verdict_examples=examples[:5],
                hill_ms_per_point=1e3 * statistics.median(r[5] for r in rows))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nmax", type=int, nargs="+", default=[6, 12])
    ap.add_argument("--repeat", type=int, default=3, help="runs of the continuation alone")
    a = ap.parse_args(argv)
    sys_ = geardyn.Driveline(geardyn.paper_parameters(case="IV", zeta=0.013)).system()
    solve_and_continue(sys_, 0.80, 0.81, nmax=3, eta=2)       # JIT warm-up
    summary = {}
    for nmax in a.nmax:
        cont = []
        for _ in range(a.repeat):
            t = time.perf_counter()
            br = solve_and_continue(sys_, 0.80, 1.00, nmax=nmax, eta=2, stability=False,
                                    max_points=1500)
            cont.append(time.perf_counter() - t)
        st = statistics_of(selection_along(br))
        t_cont = statistics.median(cont)
        floor = two_core_floor(t_cont, st["switches"] * st["hill_ms_per_point"] / 1e3)
        st.update(continuation_s=t_cont, floor_switches_full_s=floor, target_s=TARGET.get(nmax))
        summary[f"nmax{nmax}"] = st
        n1 = st["points"] - 1
        print(f"harmonics up to {nmax} w: {st['points']} points; selection margin median "
              f"{st['margin_median']:.3f} (< 0.05 at {st['margin_below_0p05']}, < 0.1 at "
              f"{st['margin_below_0p1']} points); |kappa| drift per step median "
              f"{st['drift_median']:.3f}, 90th percentile {st['drift_p90']:.3f}; margin below "
              f"the step's drift at {st['margin_below_drift']} of {n1} steps", flush=True)
        print(f"  the selection switches to another eigenpair at {st['switches']} of {n1} "
              f"steps ({st['switches_leading']} of them in the leading pair, the one that decides "
              f"stability); the selected set jumps (> 10 %) at {st['jumps']}; Hill "
              f"{st['hill_ms_per_point']:.2f} ms per point, continuation alone {t_cont:.3f} s: "
              f"floor with the switch points solved in full and every other point free "
              f"{floor:.2f} s (target {TARGET.get(nmax)} s)", flush=True)
        ex = ", ".join(f"step {i}: {a:.3g} -> {b:.3g}" for i, a, b in st["verdict_examples"])
        print(f"  stability verdict changes: {st['verdict_changes']}, of them at a switch of the "
              f"leading pair {st['verdict_changes_at_leading_switch']} (max Re lambda / W "
              f"before -> after: {ex})", flush=True)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
