"""Hill's stability verdict against the time-domain monodromy of the same linearisation,
along the HBM response (docs/model.md, section 20).

Case IV, zeta = 0.013, eta = 2, w_bar 0.80 -> 1.00, harmonics up to 6 w (the paper's
N_max = 6) and 12 w. At every point of the branch: Hill's verdict (the continuation's,
centroid selection) and that of the 2 n multipliers of the linearisation along the HBM
solution integrated over the base period with the AFT's derivative samples held constant
on each cell (:func:`geardyn.engine.monodromy.linearised_multipliers`). Prints, per
branch: the 2 x 2 table of verdicts, where they disagree (w_bar range, |mu| there), how
closely the leading multipliers agree where both call the point stable, and, at the
disagreeing point of largest |mu|, the monodromy's |mu| as the AFT's nt grows (1, 2, 4, 8 x
the default, the same harmonics), so that the verdict is not an artefact of the sampling.

    python benchmarks/hill_vs_monodromy.py [--nmax 6 12]
"""
import argparse
import json
import time

import geardyn  # noqa: E402  (first: one BLAS thread before numpy)
import numpy as np  # noqa: E402
from geardyn.engine import hbm, hill, monodromy  # noqa: E402
from geardyn.engine.continuation import solve_and_continue  # noqa: E402


def compare(sys_, nmax):
    br = solve_and_continue(sys_, 0.80, 1.00, nmax=nmax, eta=2, stability=True,
                            max_points=1500)
    basis = br.basis
    Fhat = basis.forcing(sys_)
    mono, lead_d, seconds = [], [], []
    for i in range(len(br)):
        _, _, _, (fu, fv) = hbm.residual(sys_, basis, br.X[i], br.w[i], Fhat, jacobian=False)
        t = time.perf_counter()
        mu = monodromy.linearised_multipliers(sys_, basis, br.w[i], fu, fv)
        seconds.append(time.perf_counter() - t)
        mono.append(mu)
        muh = hill.multipliers(br.exponents[i], br.w[i], basis.eta)
        muh = muh[np.argsort(-np.abs(muh), kind="stable")]
        lead_d.append(abs(abs(muh[0]) - abs(mu[0])))
    hs = np.array(br.stable, dtype=bool)
    ms = np.array([monodromy.is_stable(mu) for mu in mono])
    amax = np.array([abs(mu[0]) for mu in mono])
    wbar = np.array(br.lam)
    out = dict(points=len(br), both_stable=int(np.sum(hs & ms)),
               hill_stable_monodromy_unstable=int(np.sum(hs & ~ms)),
               hill_unstable_monodromy_stable=int(np.sum(~hs & ms)),
               both_unstable=int(np.sum(~hs & ~ms)),
               monodromy_ms_per_point=1e3 * float(np.median(seconds)),
               lead_modulus_diff_where_both_stable=float(np.max(np.array(lead_d)[hs & ms]))
               if np.any(hs & ms) else None)
    bad = np.flatnonzero(hs & ~ms)
    if bad.size:
        out.update(disagree_wbar=[float(wbar[bad].min()), float(wbar[bad].max())],
                   disagree_mu_median=float(np.median(amax[bad])),
                   disagree_mu_max=float(amax[bad].max()))
        j = int(bad[np.argmax(amax[bad])])
        conv = []
        for f in (1, 2, 4, 8):
            b = hbm.HarmonicBasis(basis.nmax, basis.eta, basis.nt * f)
            _, _, _, (fu, fv) = hbm.residual(sys_, b, br.X[j], br.w[j], b.forcing(sys_),
                                             jacobian=False)
            conv.append((b.nt, float(abs(monodromy.linearised_multipliers(
                sys_, b, br.w[j], fu, fv)[0]))))
        out.update(worst_point=dict(index=j, wbar=float(wbar[j]), nt_mu=conv))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nmax", type=int, nargs="+", default=[6, 12])
    a = ap.parse_args(argv)
    sys_ = geardyn.Driveline(geardyn.paper_parameters(case="IV", zeta=0.013)).system()
    summary = {}
    for nmax in a.nmax:
        r = compare(sys_, nmax)
        summary[f"nmax{nmax}"] = r
        print(f"harmonics up to {nmax} w, {r['points']} points: both stable {r['both_stable']}, "
              f"Hill stable but monodromy unstable {r['hill_stable_monodromy_unstable']}, Hill "
              f"unstable but monodromy stable {r['hill_unstable_monodromy_stable']}, both unstable "
              f"{r['both_unstable']} (monodromy {r['monodromy_ms_per_point']:.1f} ms per point)",
              flush=True)
        if r["lead_modulus_diff_where_both_stable"] is not None:
            print(f"  where both call it stable, the leading |mu| differ by at most "
                  f"{r['lead_modulus_diff_where_both_stable']:.2e}", flush=True)
        if "disagree_wbar" in r:
            w = r["worst_point"]
            print(f"  Hill-stable, monodromy-unstable at w_bar {r['disagree_wbar'][0]:.4f}-"
                  f"{r['disagree_wbar'][1]:.4f}: largest |mu| median "
                  f"{r['disagree_mu_median']:.3g}, "
                  f"max {r['disagree_mu_max']:.3g}; at the max (w_bar {w['wbar']:.5f}) as nt "
                  f"grows: " + ", ".join(f"nt={nt}: {m:.3g}" for nt, m in w["nt_mu"]), flush=True)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
