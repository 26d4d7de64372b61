"""Shooting continuation of periodic orbits: figures, no assertions.

    python benchmarks/bench_orbits.py              # the full run (about an hour here)
    python benchmarks/bench_orbits.py --quick      # 120 points per branch (~20 min)
    python benchmarks/bench_orbits.py --tracer --max-points 60 --max-period 4   # A, B, E

Prints, in one run:

A. the engine on the Hénon map (b = 0.3) and the quadratic map (b = 0): the located
   period doublings per period and the measured Feigenbaum ratios;
B. the driveline's period-1 branch w_bar 0.80 -> 1.00 (Case IV, zeta = 0.013) from the
   linear start at 0.80, multipliers at every point: wall seconds, points, stop reason,
   the located folds / PDs / NS points;
C. beside it the HBM response over the same range with harmonics up to 6 w
   (``geardyn.hbm_response(p, 0.8, 1.0, nmax=6, eta=1)``, Hill at every point): wall
   seconds, points, its folds and flags;
D. the branch through the double-sided period-1 orbit at w_bar = 0.9, traced
   both ways over [0.80, 1.00];
E. the period-doubling cascade from that orbit (each switched branch followed to its
   first doubling): PD w_bar per period, spacings, Feigenbaum ratios; and the PD at 0.9014
   located with the map 10x looser (repeatability);
F. conditioning: the condition numbers of the scaled Newton matrix Phi - I and of the
   bordered arclength matrix along B and D, and multiple shooting with m = 1, 2, 4, 8
   segments at three orbits.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

import geardyn
from geardyn.engine import rk, shooting
from geardyn.driveline.orbits import orbit_response
from geardyn.engine import orbits as ob
from geardyn.driveline.response import simulate_sweep


def line(title):
    print("\n" + "=" * 88 + f"\n{title}\n" + "=" * 88, flush=True)


def events_summary(df, col="wbar"):
    bif = df.bifurcations
    out = {}
    for b in bif:
        out.setdefault((b["type"], b["period"]), []).append((b[col], b.get("smooth", True)))
    for (kind, period), vals in sorted(out.items()):
        vals = sorted(vals)
        rough = sum(not sm for _, sm in vals)
        print(f"  {kind:4s} period {period:2d}: {len(vals):3d} located"
              + (f" ({rough} not smooth, marked *)" if rough else "") + "  "
              + ", ".join(f"{v:.7f}" + ("" if sm else "*") for v, sm in vals[:60])
              + (" ..." if len(vals) > 60 else ""))
    if bif:
        bounds = [b["lam_error_bound"] for b in bif]
        print(f"  bracket bounds: max {max(bounds):.1e}, median {np.median(bounds):.1e}")
    return out


def table_summary(name, df, seconds):
    t = df.to_frame()
    n_branch = t.branch.nunique() if len(t) else 0
    print(f"{name}: {seconds:.1f} s wall, {len(t)} points on {n_branch} branch(es), "
          f"completed={df.completed}")
    for r in df.stop_reasons:
        print("  stop:", r)
    if len(t):
        print(f"  w_bar covered {t.wbar.min():.5f} .. {t.wbar.max():.5f}; stable points "
              f"{int(t.stable.sum())}; regimes {t.regime.value_counts().to_dict()}")
        print(f"  evaluations {df.evaluations}")


def henon_section():
    line("A. engine on the Henon / quadratic map: period-doubling cascade")
    for b, a_end, pmax in ((0.3, 1.08, 256), (0.0, 1.5, 64)):
        H = ob.henon(b)
        a0 = 0.2
        x = (-(1 - b) + np.sqrt((1 - b) ** 2 + 4 * a0)) / (2 * a0)
        t0 = time.perf_counter()
        fam = ob.continue_orbits(H, [x, b * x], a0, a_end, lam_scale=0.1, children="first_pd",
                                 max_period=pmax, locate_tol=1e-12)
        dt = time.perf_counter() - t0
        (c,) = fam.cascades
        print(f"b = {b}: {dt:.2f} s, {sum(len(br) for br in fam.branches)} points on "
              f"{len(fam.branches)} branches")
        for p, v in zip(c["periods"], c["lam"]):
            print(f"  PD of period {p:4d} at a = {v:.12f}")
        print("  Feigenbaum ratios delta_k:", ", ".join(f"{r:.5f}" for r in c["ratios"]),
              "(4.669202)")
        if b == 0.3:
            print(f"  exact: a_1 = 3(1-b)^2/4 = {3 * (1 - b) ** 2 / 4:.12f}, a_2 = (1-b)^2 + "
                  f"(1+b)^2/4 = {(1 - b) ** 2 + (1 + b) ** 2 / 4:.12f}")


def conditioning_rows(name, df):
    if not len(df):
        return
    c, cb = df["cond_newton"].to_numpy(float), df["cond_bordered"].to_numpy(float)
    fold = (df["bifurcation"] == "fold").to_numpy()
    print(f"{name}: cond(Phi - I) median {np.median(c):.2e}, 90 % {np.quantile(c, 0.9):.2e}, "
          f"max {c.max():.2e}; bordered median {np.median(cb):.2e}, 90 % "
          f"{np.quantile(cb, 0.9):.2e}, max {cb.max():.2e}")
    if fold.any():
        print(f"  at the located folds: cond(Phi - I) median {np.median(c[fold]):.2e}, "
              f"bordered median {np.median(cb[fold]):.2e}")


def multiple_shooting(M, y, lam, label):
    s = M.scale(lam)
    print(f"{label} (w_bar = {lam:.5f}):")
    for m in (1, 2, 4, 8):
        Phis = M.monodromy_segments(y, lam, 1, m)
        sc = [P / s[:, None] * s[None, :] for P in Phis]
        A = ob.multiple_shooting_matrix(sc)
        growth = max(np.linalg.norm(P, 2) for P in sc)
        print(f"  m = {m}: size {A.shape[0]:3d}, cond {np.linalg.cond(A):.3e}, "
              f"max_k |Phi_k| = {growth:.3e}")
    Phi = M.monodromy_segments(y, lam, 1, 1)[0]
    mu = np.linalg.eigvals(Phi)
    print(f"  |mu| range {np.abs(mu).min():.2e} .. {np.abs(mu).max():.3f}; "
          f"|Phi| (scaled) {np.linalg.norm(Phi / s[:, None] * s[None, :], 2):.3e}")


def section_c(p, tB, dfB):
    line("C. HBM over the same range, harmonics up to 6 w (nmax=6, eta=1), Hill at every "
         "point")
    geardyn.hbm_response(p, 0.80, 0.81, nmax=6, eta=1)        # compile outside the timing
    t0 = time.perf_counter()
    dfC = geardyn.hbm_response(p, 0.80, 1.00, nmax=6, eta=1)
    tC = time.perf_counter() - t0
    rows = dfC.to_frame()
    print(f"HBM: {tC:.3f} s wall, {len(dfC)} points, completed={dfC.completed}, "
          f"folds at " + ", ".join(f"{v:.5f}" for v in rows.wbar[rows.fold]))
    flags = rows[rows.bifurcation != ""]
    print("  Hill flags:", ", ".join(f"{b} {w:.5f}" for b, w in zip(flags.bifurcation,
                                                                   flags.wbar)) or "none")
    print(f"  shooting / HBM wall time: {tB / tC:.0f}x for {len(dfB)} / {len(dfC)} points")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--max-points", type=int, default=None,
                    help="points per branch (default 600; --quick 120)")
    ap.add_argument("--max-period", type=int, default=None,
                    help="deepest period followed in E (default 32; --quick 4)")
    ap.add_argument("--tracer", action="store_true",
                    help="only the continuation's own sections A, B and E (E's start "
                         "without D's trace), their wall seconds on the last line: the "
                         "before/after figure of a change to the tracer")
    args = ap.parse_args()
    npts = args.max_points or (120 if args.quick else 600)
    pmax = args.max_period or (4 if args.quick else 32)
    p = geardyn.paper_parameters("IV", zeta=0.013)
    dl = geardyn.Driveline(p)
    S = dl.system()
    print(f"Case IV, zeta = 0.013; max_points per branch {npts}; natural frequencies "
          f"{np.round(dl.natural_frequencies(), 1)} Hz; excitation at w_bar = 0.9: "
          f"{0.9 * S.omega_ref / 2 / np.pi:.1f} Hz")

    t0 = time.perf_counter()
    henon_section()
    tA = time.perf_counter() - t0

    line("B. driveline, period-1 branch w_bar 0.80 -> 1.00 from the linear start "
         "(multipliers at every point)")
    t0 = time.perf_counter()
    dfB = orbit_response(p, 0.80, 1.00, switch=False, max_points=npts, impacting_starts=False)
    tB = time.perf_counter() - t0
    table_summary("shooting", dfB, tB)
    events_summary(dfB)

    if not args.tracer:
        section_c(p, tB, dfB)

    line("D. the branch through the double-sided period-1 orbit at w_bar = 0.9, both ways")
    t0 = time.perf_counter()
    down = simulate_sweep(p, [0.93, 0.915, 0.90], "down", progress=False)
    po = shooting.periodic_orbit(S, 0.9 * S.omega_ref, down["state"].iloc[-1], tol=1e-10)
    print(f"start: NS down-sweep state -> periodic_orbit ({time.perf_counter() - t0:.1f} s): "
          f"converged={po.converged}, multiplier {po.multipliers[0]:.4f}")
    if not args.tracer:
        t0 = time.perf_counter()
        dfD = orbit_response(p, 0.80, 1.00, y0=po.y0, start=0.9, switch=False, max_points=npts)
        tD = time.perf_counter() - t0
        table_summary("shooting", dfD, tD)
        rowsD = dfD.to_frame()
        r0 = rowsD.iloc[(rowsD.wbar - 0.9).abs().argmin()]
        print(f"  at w_bar = {r0.wbar}: d4 {r0.d4_max:.4f} / {r0.d4_mean:.4f} / "
              f"{r0.d4_min:.4f} mm, multiplier {r0.multipliers[0]:.4f}")
        events_summary(dfD)

    line("E. period-doubling cascade from the double-sided orbit (children to their first "
         f"PD, max_period {pmax})")
    t0 = time.perf_counter()
    dfE = orbit_response(p, 0.899, 0.9016, y0=po.y0, start=0.9, children="first_pd",
                         max_period=pmax, max_points=npts, max_branches=12)
    tE = time.perf_counter() - t0
    table_summary("cascade", dfE, tE)
    for br in dfE.branches:
        print(f"  branch {br['branch']}: period {br['period']}, parent {br['parent']}, "
              f"{br['points']} points, {br['lam_first']:.7f} -> {br['lam_last']:.7f}: "
              f"{br['stop_reason']}")
    for c in dfE.cascades:
        print("  chain: " + "; ".join(f"period {q} -> {2 * q} at {v:.8f}"
                                      for q, v in zip(c["periods"], c["wbar"])))
        print("  spacings:", ", ".join(f"{s:.3e}" for s in c["spacings"]))
        print("  Feigenbaum ratios:", ", ".join(f"{r:.4f}" for r in c["feigenbaum_ratios"])
              or "(fewer than 3 doublings)")
    unswitched = [b for b in dfE.bifurcations if b["type"] == "pd"
                  and not b.get("switched")]
    for b in unswitched:
        print(f"  PD at {b['wbar']:.8f} (period {b['period']}) {b.get('switch_note', '')}")
    if args.tracer:
        print(f"tracer sections (wall s): A {tA:.2f}, B {tB:.2f}, E {tE:.2f}, sum "
              f"{tA + tB + tE:.2f}; points B {len(dfB)}, E {len(dfE)}")
        return
    t0 = time.perf_counter()
    r1 = orbit_response(p, 0.9013, 0.9014, y0=po.y0, switch=False)
    r2 = orbit_response(p, 0.9013, 0.9014, y0=po.y0, switch=False, tol=1e-10,
                        tangent_tol=1e-7)
    v1 = [b["wbar"] for b in r1.bifurcations if b["type"] == "pd"]
    v2 = [b["wbar"] for b in r2.bifurcations if b["type"] == "pd"]
    print(f"  repeatability of the PD near 0.9014 ({time.perf_counter() - t0:.1f} s): map tol "
          f"1e-11 / tangent 1e-8: {v1}; map tol 1e-10 / tangent 1e-7: {v2}"
          + (f"; difference {abs(v1[0] - v2[0]):.1e}" if v1 and v2 else ""))

    line("F. conditioning: single against multiple shooting")
    conditioning_rows("B (0.80 -> 1.00 from the linear start)", dfB)
    conditioning_rows("D (through the double-sided orbit)", dfD)
    conditioning_rows("E (cascade)", dfE)
    M = ob.ShootingMap(S, rate_frequencies=dl.rate_frequencies())
    rowsB = dfB.to_frame()
    pick = [("no impact", rowsB.iloc[(rowsB.wbar - 0.85).abs().argmin()]),
            ("double-sided", r0)]
    single = rowsB[(rowsB.regime == "single")]
    if len(single):
        pick.append(("single-sided (middle branch)", single.iloc[len(single) // 2]))
    for label, r in pick:
        multiple_shooting(M, np.array(r.state), float(r.wbar), label)


if __name__ == "__main__":
    main()
