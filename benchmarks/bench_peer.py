"""Peer benchmark: geardyn against pyHarm on the 1-DOF clearance oscillator.

    x'' + 0.02 x' + x + f_gap(x) = 0.02 cos(w t),  f_gap = dead zone of half-width 0.1,

w from 0.5 to 2, harmonics 0..9 (eta = 1), the same N_t time samples per period in both
codes, continued through both folds. In one run this script

1. checks that geardyn's gear law with k = 1, b = 0.2, sigma = inf is exactly f_gap
   (:func:`geardyn.engine.forces.evaluate` against :func:`peer_problem.f_gap`);
2. loads the exact shooting reference (benchmarks/peer_reference.json; computed by
   peer_reference.py if missing, about a minute);
3. times geardyn.solve_and_continue (warm-up, then the median of ``--repeat`` runs,
   with the stability verdict ``--stability`` at every point: Floquet's, geardyn's
   default, or Hill's), when that function exists, else says it is skipped, with two
   step settings (``SETTINGS``: geardyn's default step control, and larger steps), and
   splits the time: the continuation alone, the verdict's problems alone (serially);
4. runs the pyHarm side as a subprocess of the benchmark-only venv
   (benchmarks/.venv-pyharm, made by setup_pyharm_env.sh) with its best settings;
5. prints both times, the ratio pyHarm / geardyn, and the agreement of the two branches
   (peak amplitude, fold w) with each other and with the reference; the last line is
   one JSON object with all figures.

    python benchmarks/bench_peer.py --nt 256 [--stability hill]
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import time

# one BLAS thread for both codes (the pyHarm subprocess inherits it): their dense problems
# are tiny, and OpenBLAS threads on a 2-core machine shared with Hill's worker threads made
# geardyn 1.5x slower at N_t = 512; pyHarm was no faster with them (0.098 s against 0.089 s)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import peer_problem as P  # noqa: E402
import peer_reference  # noqa: E402

PYHARM_PY = os.path.join(HERE, ".venv-pyharm", "bin", "python")


def check_gear_law():
    """Max |difference| between geardyn's gear law (sigma = inf) and f_gap, force and slope.

    The slope is compared away from x = +-g exactly, where f_gap has a kink and the two
    one-sided slopes are 0 and 1 (geardyn returns their mean, 0.5, there).
    """
    import geardyn.engine.forces as gf
    x = np.concatenate([np.linspace(-1.0, 1.0, 200001),
                        [P.GAP, -P.GAP, np.nextafter(P.GAP, 1), np.nextafter(-P.GAP, -1),
                         np.nextafter(P.GAP, 0), np.nextafter(-P.GAP, 0)]])
    f, fu, fv = gf.evaluate(gf.KIND_GEAR, [P.K_GAP, 2.0 * P.GAP, float("inf")], x)
    ref = np.array([P.f_gap(v) for v in x])
    smooth = np.abs(np.abs(x) - P.GAP) > 0.0
    return dict(force=float(np.max(np.abs(f - ref[:, 0]))),
                slope=float(np.max(np.abs(fu[smooth] - ref[smooth, 1]))),
                rate=float(np.max(np.abs(fv))))


def make_geardyn_system():
    import geardyn
    import geardyn.engine.forces as gf
    return geardyn.make_system(M=[[1.0]], C=[[P.C]], K=[[P.K]],
                               elements=[([1.0], gf.KIND_GEAR,
                                          [P.K_GAP, 2.0 * P.GAP, float("inf")])],
                               harmonics=[(1.0, [P.F], [0.0])])


def _field(res, names):
    for n in names:
        if isinstance(res, dict) and n in res:
            return res[n]
        if hasattr(res, "columns") and n in res.columns:
            return res[n].to_numpy()
        if hasattr(res, n):
            return getattr(res, n)
    return None


def geardyn_branch(res):
    """(w, amplitude, stable) along geardyn's branch, from its result object.

    Accepts a DataFrame / dict / object with a frequency column ``w`` (or ``omega``,
    ``wbar``; omega_ref = 1 here) and either an amplitude ``amp`` / ``x_absmax`` or
    ``x_max`` and ``x_min`` (1 DOF); ``stable`` if present. A result wrapping a table
    in ``.table`` / ``.df`` / ``.frame`` / ``.points`` is unwrapped first.
    """
    if hasattr(res, "X") and hasattr(res, "basis") and hasattr(res, "w"):
        # geardyn.engine.continuation.Branch: harmonics X[i] (H, n) = [a0, c1, s1, c2, s2, ...]
        if not getattr(res, "completed", True):
            raise RuntimeError(f"geardyn branch did not reach w_end: {res.stop_reason}")
        amp = np.array([P.amplitude_from_harmonics(X[0, 0], X[1::2, 0], X[2::2, 0])
                        for X in (np.asarray(x) for x in res.X)])
        st = getattr(res, "stable", None)
        st = None if st is None or len(st) == 0 else np.asarray(st, dtype=bool)
        return np.asarray(res.w, dtype=float), amp, st
    for inner in ("table", "df", "frame", "points"):
        t = getattr(res, inner, None)
        if t is not None and hasattr(t, "columns"):
            res = t
            break
    w = _field(res, ("w", "omega", "wbar"))
    amp = _field(res, ("amp", "x_absmax", "amplitude"))
    if amp is None:
        xmax, xmin = _field(res, ("x_max",)), _field(res, ("x_min",))
        if xmax is not None and xmin is not None:
            amp = np.maximum(np.abs(np.asarray(xmax, float)), np.abs(np.asarray(xmin, float)))
    if w is None or amp is None:
        have = list(res.columns) if hasattr(res, "columns") else (
            list(res) if isinstance(res, dict) else [a for a in dir(res) if not a.startswith("_")])
        raise ValueError("geardyn_branch: cannot find the frequency and amplitude in the "
                         f"result of solve_and_continue; it has {have}. Adapt geardyn_branch.")
    w = np.asarray(w, dtype=float).reshape(-1)
    amp = np.asarray(amp, dtype=float).reshape(len(w), -1).max(axis=1)
    st = _field(res, ("stable",))
    return w, amp, (None if st is None else np.asarray(st, dtype=bool).reshape(-1))


# geardyn's settings for this problem, as pyHarm gets its best ones: the frequency scale of
# the arclength (lam_scale) is the problem's (O(1) in w here; geardyn's default 0.01 is tuned
# to the driveline's w_bar range). "default" keeps geardyn's step control with ds_max = 0.2;
# "large" takes larger steps (fewer points, more Newton iterations each).
SETTINGS = {"default": dict(lam_scale=1.0, ds_max=0.2),
            "large": dict(lam_scale=1.0, ds_max=1.0, max_angle=0.8, target_iter=6)}


def run_geardyn(nt, repeat, settings="default", verdict="floquet"):
    import geardyn
    if not hasattr(geardyn, "solve_and_continue"):
        return None, "geardyn.solve_and_continue does not exist yet: geardyn side skipped"

    def once(stability=verdict):
        t0 = time.perf_counter()
        system = make_geardyn_system()
        res = geardyn.solve_and_continue(system, P.W_START, P.W_END, nmax=P.NMAX, eta=P.ETA,
                                         nt=nt, stability=stability, **SETTINGS[settings])
        return time.perf_counter() - t0, res

    t_warm, res = once()
    if not getattr(res, "completed", True):
        w = np.asarray(res.w, dtype=float)
        return None, (f"geardyn FAILED to trace the branch (warm-up run, {t_warm:.2f} s, "
                      f"{len(w)} points, reached w = {w[-1]:.5f}, max w = {w.max():.5f}): "
                      f"{res.stop_reason}")
    times = []
    for _ in range(repeat):
        t, res = once()
        times.append(t)
    # where the time goes: the continuation alone, and the verdict's problems alone (serially)
    t_cont = statistics.median(once(stability=False)[0] for _ in range(repeat))
    from bench_hbm import verdict_cost
    t_verdict, verdict_pp = verdict_cost(res, verdict)
    w, amp, stable = geardyn_branch(res)
    fig = P.branch_figures(w, amp)
    # geardyn's own fold location: cubic Hermite interpolation between the two points whose
    # tangents' w-components differ in sign (geardyn.engine.curves.fold_points), all folds
    from geardyn.engine.curves import fold_points
    refined = [d["p"] for d in fold_points(res, 1.0)]
    out = dict(code="geardyn", settings=dict(name=settings, **SETTINGS[settings]), stability=verdict,
               continuation_alone_s=t_cont, verdict_alone_cpu_s=t_verdict,
               verdict_ms_per_point=verdict_pp * 1e3,
               version=geardyn.__version__, seconds_median=statistics.median(times),
               seconds_all=times, seconds_warmup=t_warm, n_points=fig["n_points"],
               amp_max=fig["amp_max"], amp_peak=fig["amp_peak"], w_at_amp_max=fig["w_at_amp_max"],
               fold_w=[f["w"] for f in fig["folds"]], folds=fig["folds"],
               n_decreasing=fig["n_decreasing"], w_first=fig["w_first"], w_last=fig["w_last"],
               n_turning_points_raw=fig["n_turning_points_raw"],
               backward_travel=fig["backward_travel"],
               n_unstable=None if stable is None else int(np.sum(~stable)),
               folds_refined=refined)
    return out, "ok"


def run_pyharm(nt, repeat, extra=()):
    if not os.path.exists(PYHARM_PY):
        return None, (f"{PYHARM_PY} missing: run `bash benchmarks/setup_pyharm_env.sh` "
                      "first; pyHarm side skipped")
    env = dict(os.environ)
    # pyHarm writes ~/.pyHarm/settings.json at import: keep it inside the venv
    env["HOME"] = os.path.join(HERE, ".venv-pyharm", "home")
    os.makedirs(env["HOME"], exist_ok=True)
    cmd = [PYHARM_PY, os.path.join(HERE, "peer_pyharm.py"), "--nt", str(nt),
           "--repeat", str(repeat), *extra]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env)
    lines = [ln for ln in p.stdout.splitlines() if ln.strip()]
    out = None
    if lines:
        try:
            out = json.loads(lines[-1])
        except json.JSONDecodeError:
            out = None
    if isinstance(out, dict) and "error" in out:
        # peer_pyharm ran but no candidate setting passed: its own report, never fatal here
        return None, f"pyHarm: {out['error']}\n" + _candidates_text(out)
    if p.returncode != 0 or not isinstance(out, dict):
        tail = (p.stderr or p.stdout)[-2000:]
        return None, f"pyHarm subprocess failed (exit {p.returncode}):\n{tail}"
    return out, "ok"


def _candidates_text(out):
    """One line per candidate setting that peer_pyharm's auto mode tried."""
    rows = []
    jit = out.get("warmup")
    if jit:
        rows.append(f"{'':8s} warm-up (compiles pyHarm's kernels): {jit['seconds']:.2f} s, "
                    f"{jit['n_points']} points" + (f", ERROR {jit['error']}" if jit.get("error") else ""))
    for c in out.get("candidates", []):
        sec = "   -   " if c.get("seconds") is None else f"{c['seconds']:7.3f}"
        rows.append(f"{'':8s} candidate {c['setting']}: {sec} s {c['n_points']:4d} pts "
                    f"{'OK' if c['both_folds'] else 'skipped: ' + c['check']}")
    return "\n".join(rows)


def _fold(out, kind):
    for f in out["folds"]:
        if f["kind"] == kind:
            return f["w"]
    return float("nan")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nt", type=int, default=256, help="time samples per period, both codes")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs after a warm-up")
    ap.add_argument("--recompute-reference", action="store_true")
    ap.add_argument("--pyharm-args", default="", help="extra arguments for peer_pyharm.py")
    ap.add_argument("--stability", choices=("floquet", "hill"), default="floquet",
                    help="geardyn's verdict at every point (default: floquet, geardyn's default)")
    a = ap.parse_args(argv)

    law = check_gear_law()
    print(f"gear law (k=1, b=0.2, sigma=inf) vs f_gap: max|df| = {law['force']:.1e}, "
          f"max|d slope| (off x=+-g) = {law['slope']:.1e}, max|df/dv| = {law['rate']:.1e}")
    ref = peer_reference.load_or_compute(recompute=a.recompute_reference)
    print(f"reference (shooting): folds w = {ref['fold_w_max']:.5f} (amp {ref['fold_amp_max']:.4f}), "
          f"{ref['fold_w_min']:.5f} (amp {ref['fold_amp_min']:.4f}); peak amp {ref['amp_peak']:.5f} "
          f"at w = {ref['w_at_peak']:.5f}")

    gd, gd_msg = run_geardyn(a.nt, a.repeat, verdict=a.stability)
    gl, gl_msg = run_geardyn(a.nt, a.repeat, "large", verdict=a.stability)
    ph, ph_msg = run_pyharm(a.nt, a.repeat, a.pyharm_args.split())
    rows = []
    for name, out, msg in (("geardyn", gd, gd_msg), ("gd-large", gl, gl_msg),
                           ("pyHarm", ph, ph_msg)):
        if out is None:
            print(f"{name}: {msg}")
            continue
        ok, why = P.check_both_folds(out, ref)
        out["both_folds"], out["check"] = ok, why
        rows.append((name, out))
        if "candidates" in out:
            print(_candidates_text(out))
        print(f"{name:8s} {out['seconds_median']:8.4f} s (median of {len(out['seconds_all'])}; "
              f"first run {out.get('seconds_jit_warmup', out['seconds_warmup']):.2f} s)  "
              f"{out['n_points']:4d} points  "
              f"peak amp {out['amp_peak']:.5f}  folds w = {_fold(out, 'max'):.5f}, "
              f"{_fold(out, 'min'):.5f}  [{why}]")
        print(f"{'':8s} vs reference: d(peak amp) = {out['amp_peak'] - ref['amp_peak']:+.2e}, "
              f"d(fold max) = {_fold(out, 'max') - ref['fold_w_max']:+.2e}, "
              f"d(fold min) = {_fold(out, 'min') - ref['fold_w_min']:+.2e}")
        if "verdict_alone_cpu_s" in out:
            print(f"{'':8s} settings {out['settings']}: continuation alone "
                  f"{out['continuation_alone_s']:.4f} s, {out['stability']} alone {out['verdict_alone_cpu_s']:.4f} s "
                  f"CPU ({out['verdict_ms_per_point']:.2f} ms per point); folds refined by "
                  f"geardyn.engine.curves.fold_points (Hermite): "
                  + ", ".join(f"{f:.6f}" for f in out["folds_refined"])
                  + f"; reference {ref['fold_w_max']:.6f}, {ref['fold_w_min']:.6f}")
    summary = dict(nt=a.nt, nmax=P.NMAX, gear_law=law, stability=a.stability,
                   reference={k: ref[k] for k in ("fold_w_max", "fold_w_min", "amp_peak")},
                   geardyn=gd if gd is not None else gd_msg,
                   geardyn_large=gl if gl is not None else gl_msg,
                   pyharm=ph if ph is not None else ph_msg)
    if gd is not None and ph is not None:
        ratio = ph["seconds_median"] / gd["seconds_median"]
        agree = dict(amp_peak=gd["amp_peak"] - ph["amp_peak"],
                     fold_max=_fold(gd, "max") - _fold(ph, "max"),
                     fold_min=_fold(gd, "min") - _fold(ph, "min"))
        print(f"ratio pyHarm / geardyn = {ratio:.1f}x (target >= 5x, geardyn with {a.stability}'s verdict)")
        print(f"geardyn - pyHarm: peak amp {agree['amp_peak']:+.2e}, fold w {agree['fold_max']:+.2e}, "
              f"{agree['fold_min']:+.2e}")
        summary.update(ratio=ratio, geardyn_minus_pyharm=agree)
        if gl is not None:
            ratio_l = ph["seconds_median"] / gl["seconds_median"]
            # with the verdict at every point of geardyn's branch, pyHarm's time over the
            # verdict's time alone bounds the ratio on one core
            bound = ph["seconds_median"] / min(gd["verdict_alone_cpu_s"], gl["verdict_alone_cpu_s"])
            print(f"ratio pyHarm / geardyn (large steps) = {ratio_l:.1f}x; pyHarm over geardyn's "
                  f"{a.stability} problems alone (fewest points) = {bound:.1f}x")
            summary.update(ratio_large=ratio_l, ratio_bound_verdict_one_core=bound)
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
