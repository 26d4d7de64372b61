"""HBM against NS on one frequency grid, for N_max = 6, 12, 24 (eta = 2).

Where NS settles on a T-periodic response (converged, multiplicity 1), the HBM solution it
is compared with is, of the stable HBM solutions at that w_bar (branch segments bracketing
the grid frequency, interpolated linearly), the one nearest in (d4_max, d4_min): where
stable solutions coexist, the one NS is on. Prints the
largest and median deviation of d4_max and d4_min (um) per N_max, the number of grid points
compared, and a JSON summary last. Case IV, zeta = 0.013, w_bar 0.80 ... 1.00.

Second part (``--orbits K``, default 5): NS started from the state of K stable HBM
solutions that leave the drive flank (min d4 < b/2 - 1 um), spread along each branch (and
along the branch traced from 1.00 down when the one from 0.80 stops):
d4 max/min of the HBM orbit, of the first NS period and of the last 5 of 300 periods. A true
stable periodic orbit keeps NS on it from the first period on.

    python benchmarks/hbm_vs_ns.py [--n 41] [--nmax 6 12 24] [--orbits 5]
"""
import argparse
import json
import sys


import geardyn  # noqa: E402  (first: one BLAS thread before numpy loads)
import numpy as np  # noqa: E402

from geardyn.engine.shooting import return_residual  # noqa: E402


def stable_points_at(df, w):
    """(d4_max, d4_min) of stable branch points interpolated at w_bar = w."""
    lam = df["wbar"].to_numpy()
    st = df["stable"].to_numpy(bool)
    mx, mn = df["d4_max"].to_numpy(), df["d4_min"].to_numpy()
    out = []
    for i in range(len(lam) - 1):
        a, b = lam[i], lam[i + 1]
        if (a - w) * (b - w) <= 0 and a != b and st[i] and st[i + 1]:
            t = (w - a) / (b - a)
            out.append((mx[i] + t * (mx[i + 1] - mx[i]), mn[i] + t * (mn[i + 1] - mn[i])))
    return out


def orbit_check(p, df, k, periods=300, spp=256):
    """NS from k stable impacting HBM solutions of the branch in df (module docstring)."""
    br = df.branch
    idx = np.flatnonzero(df["stable"].to_numpy(bool)
                         & (df["d4_min"].to_numpy() < 0.5 * p.b * 1e3 - 1e-3))
    out = []
    for i in idx[np.unique(np.linspace(0, len(idx) - 1, min(k, len(idx))).round().astype(int))]:
        sim = geardyn.simulate(p, br.lam[i], periods, x0=br.state(i), samples_per_period=spp)
        d4 = sim.d4 * 1e3
        r = dict(wbar=float(br.lam[i]), hbm=[float(df["d4_max"].iloc[i]), float(df["d4_min"].iloc[i])],
                 ns_first=[float(d4[:spp].max()), float(d4[:spp].min())],
                 ns_last=[float(d4[-5 * spp:].max()), float(d4[-5 * spp:].min())],
                 return_residual=return_residual(br, i))
        out.append(r)
        print(f"  NS from the stable HBM orbit at w_bar={r['wbar']:.5f}: HBM max/min "
              f"{r['hbm'][0]:.5f}/{r['hbm'][1]:.5f}, NS 1st period {r['ns_first'][0]:.5f}/"
              f"{r['ns_first'][1]:.5f}, last 5 of {periods} {r['ns_last'][0]:.5f}/{r['ns_last'][1]:.5f} mm; "
              f"return residual {r['return_residual']:.2e}",
              flush=True)
    if not len(idx):
        print("  no stable HBM solution leaves the drive flank")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=41)
    ap.add_argument("--nmax", type=int, nargs="+", default=[6, 12, 24])
    ap.add_argument("--max-points", type=int, default=1500)
    ap.add_argument("--orbits", type=int, default=5)
    a = ap.parse_args(argv)
    p = geardyn.paper_parameters(case="IV", zeta=0.013)
    grid = np.round(np.linspace(0.80, 1.00, a.n), 6)
    ns = [geardyn.simulate_sweep(p, grid, "up", progress=False),
          geardyn.simulate_sweep(p, grid[::-1], "down", progress=False)]
    summary = {}
    for nmax in a.nmax:
        df = geardyn.hbm_response(p, 0.80, 1.00, nmax=nmax, eta=2, max_points=a.max_points)
        dmax, dmin, worst = [], [], []
        for sweep in ns:
            for _, row in sweep.to_frame().iterrows():
                if not row["converged"] or row.get("multiplicity", 1) != 1:
                    continue
                cands = stable_points_at(df, row["wbar"])
                if not cands:
                    continue
                dist = [np.hypot(c[0] - row["d4_max"], c[1] - row["d4_min"]) for c in cands]
                j = int(np.argmin(dist))
                dmax.append(abs(cands[j][0] - row["d4_max"]) * 1e3)
                dmin.append(abs(cands[j][1] - row["d4_min"]) * 1e3)
                worst.append((max(dmax[-1], dmin[-1]), row["wbar"], row["d4_max"], row["d4_min"],
                              len(cands), cands[j]))
        br = df.branch
        summary[nmax] = dict(points_compared=len(dmax),
                             d4_max_dev_um_max=float(np.max(dmax)) if dmax else None,
                             d4_max_dev_um_median=float(np.median(dmax)) if dmax else None,
                             d4_min_dev_um_max=float(np.max(dmin)) if dmin else None,
                             d4_min_dev_um_median=float(np.median(dmin)) if dmin else None,
                             branch_completed=br.completed, stop_reason=br.stop_reason)
        s = summary[nmax]
        print(f"N_max={nmax}: {len(dmax)} NS-periodic grid points; |d4_max| dev max "
              f"{s['d4_max_dev_um_max']} um (median {s['d4_max_dev_um_median']}), |d4_min| dev max "
              f"{s['d4_min_dev_um_max']} um (median {s['d4_min_dev_um_median']}); branch "
              f"completed={br.completed}", flush=True)
        if worst:
            w = max(worst)
            print(f"  largest: {w[0]:.3f} um at w_bar={w[1]:.4f}, NS (max, min) = ({w[2]:.5f}, "
                  f"{w[3]:.5f}) mm, HBM ({w[5][0]:.5f}, {w[5][1]:.5f}) of {w[4]} stable candidates")
        s["orbits"] = orbit_check(p, df, a.orbits)
        if not br.completed:
            print(f"  the branch traced from 0.80 stopped; from 1.00 down:")
            s["orbits_from_1.00"] = orbit_check(
                p, geardyn.hbm_response(p, 1.00, 0.80, nmax=nmax, eta=2, max_points=a.max_points), a.orbits)
    print(json.dumps(summary))


if __name__ == "__main__":
    sys.exit(main())
