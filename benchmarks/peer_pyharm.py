"""pyHarm side of the peer benchmark: the clearance oscillator of peer_problem.

Run with the benchmark-only venv (pyHarm is never a geardyn dependency):

    bash benchmarks/setup_pyharm_env.sh
    benchmarks/.venv-pyharm/bin/python benchmarks/peer_pyharm.py --nt 256

The problem in pyHarm's terms: one substructure with M = 1, C = 0.02, K = 1 (1 DOF),
a ``CosinusForcing`` of amplitude 0.02 on harmonic 1, and a ``PenaltyBilateralGap``
(gap g = 0.1, stiffness k = 1) to ground. With one direction that element's force is
k (|x| - g) x / |x| for |x| >= g and 0 inside, i.e. exactly f_gap; pyHarm evaluates it
by AFT on ``nti`` samples per period (dense DFT matrices) and has an analytic Jacobian
for it (the only Jacobian option of that element). Harmonics 0..9 (``nh = 9``),
``puls_inf = 0.5`` to ``puls_sup = 2``, arc-length continuation with pyHarm's fold
detection (sign of det J flips the direction of the tangent predictor).

Settings: by default (auto mode) each of :data:`CANDIDATES` - the fastest settings
found by ``--search full`` and ``--search refine`` - is run once at the requested nt
and the fastest that traces both folds (checked against benchmarks/peer_reference.json
by :func:`peer_problem.check_both_folds`) is timed; ``--fixed`` runs exactly the
settings given on the command line. Whether a setting gets through the folds depends
erratically on ds and nt (README.md), hence the candidate list.

Timing: one warm-up run (numba compilation of pyHarm's kernels: about 13 s the first
time in a fresh venv, so it has its own timeout, ``WARMUP_TIMEOUT_S``, not a
candidate's 4 s), then ``--repeat`` timed runs of build (``Maestro(data)``) +
``operate()``; pyHarm's logging is disabled during the timed runs. A candidate that
fails (fold check, timeout, fewer than 3 points, an exception) is listed with the reason
under ``candidates`` and skipped. The last line printed is one JSON object with the
settings, the median wall seconds and the branch figures of
:func:`peer_problem.branch_figures` - or, when no candidate passes, ``error`` and
``candidates`` (exit status 3).
"""
import argparse
import json
import logging
import os
import statistics
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peer_problem as P  # noqa: E402

# Candidate settings (solver, predictor, corrector, ds0, ds_max, consecutive_accept), the
# fastest found by ``--search full`` then ``--search refine`` at nt = 256 and 512 that
# traced both folds (README.md). Whether a given setting passes changes with nt (and
# with ds), so the default auto mode runs each candidate once at the requested nt
# and times the fastest that passes the fold check.
CANDIDATES = [
    ("scipyroot", "tangent", "pseudo_arc_length", 0.15, 0.15, 1),
    ("scipyroot", "tangent", "pseudo_arc_length", 0.2, 0.2, 2),
    ("scipyroot", "tangent", "arc_length", 0.1, 0.1, 2),
    ("scipyroot", "tangent", "pseudo_arc_length", 0.02, 0.15, 1),
    ("scipyroot", "tangent", "pseudo_arc_length", 0.02, 0.12, 2),
    ("scipyroot", "tangent", "arc_length", 0.1, 0.1, 1),
    ("scipyroot", "tangent", "pseudo_arc_length", 0.1, 0.1, 1),
    ("scipyroot", "tangent", "pseudo_arc_length", 0.06, 0.06, 2),
]
BEST = dict(solver="scipyroot", predictor="tangent", corrector="pseudo_arc_length",
            ds0=0.15, ds_max=0.15, ds_min=1e-6, consecutive_accept=1, reductor="noreductor")


def make_data(nt=256, nh=P.NMAX, solver="NewtonRaphson", predictor="tangent",
              corrector="arc_length", ds0=0.05, ds_max=0.1, ds_min=1e-6,
              consecutive_accept=5, solver_options=None, reductor="noreductor",
              max_solutions=5000, timeout_s=120):
    """pyHarm input dictionary of the clearance oscillator.

    The stopper is pyHarm's "bounds or number of solutions" with a cap of
    ``max_solutions`` points and a ``timeout_s`` wall-clock limit: a continuation that
    keeps reversing at a fold would otherwise run until pyHarm's default 1 h timeout.
    """
    hh, rem = divmod(int(timeout_s), 3600)
    mm, ss = divmod(rem, 60)
    return {
        "analysis": {
            "frf": {
                "study": "frf",
                "puls_inf": P.W_START, "puls_sup": P.W_END, "sign_ds": 1,
                "ds0": ds0, "ds_min": ds_min, "ds_max": ds_max,
                "solver": solver, "solver_options": dict(solver_options or {}),
                "predictor": predictor,
                "predictor_options": {"verbose": False, "bifurcation_detect": True},
                "corrector": corrector,
                "stepsizer": "acceptance",
                # pyHarm 1.2.2 reads the acceptance rule's option one level down
                # (StepSizeAcceptance looks for kwargs["stepsize_options"]).
                "stepsize_options": {"stepsize_options": {"consecutive_accept": consecutive_accept}},
                "stopper": "solnumber",
                "stopper_options": {"max_solutions": max_solutions,
                                    "timeout": {"status": True,
                                                "timeout": f"00:{hh:02d}:{mm:02d}:{ss:02d}"}},
                "reductors": [{"type": reductor}],
                "verbose": False,
            }
        },
        "system": {"type": "Base", "nh": nh, "nti": nt},
        "substructures": {
            "osc": {
                "ndofs": 1,
                "matrix": {"M": np.array([[1.0]]), "C": np.array([[P.C]]),
                           "K": np.array([[P.K]]), "G": np.zeros((1, 1))},
            }
        },
        "connectors": {
            "forcing": {"type": "CosinusForcing", "connect": {"osc": [0]}, "dirs": [0],
                        "amp": P.F},
            "gap": {"type": "PenaltyBilateralGap", "connect": {"osc": [0]}, "dirs": [0],
                    "g": P.GAP, "k": P.K_GAP},
        },
    }


def run_once(data):
    """Build and run; returns (seconds, Maestro)."""
    from pyHarm.Maestro import Maestro
    t0 = time.perf_counter()
    m = Maestro(data)
    m.operate()
    return time.perf_counter() - t0, m


def branch(m, nh):
    """Accepted points along the arc: w, amplitude max_t |x(t)|, Newton iterations."""
    sols = [s for s in m.nls["frf"].SolList if s.flag_accepted]
    w = np.array([s.x[-1] for s in sols])
    # pyHarm's dof vector for 1 DOF and harmonics 0..nh: [a0, c1, s1, c2, s2, ...]
    amp = np.array([P.amplitude_from_harmonics(s.x[0], s.x[1:-1:2][:nh], s.x[2:-1:2][:nh])
                    for s in sols])
    its = [getattr(s, "iter_numb", None) for s in sols]
    n_all = len(m.nls["frf"].SolList)
    return w, amp, its, n_all


def evaluate(settings, repeat, ref):
    """Warm-up + ``repeat`` timed runs of one setting: dict of figures (see module doc).

    A run that ends with fewer than 3 accepted points (cut by its timeout, or stopped by
    pyHarm) has no branch figures: it is returned with ``both_folds=False`` and the
    reason in ``check``, like any setting that does not trace the branch.
    """
    import pyHarm
    logging.disable(logging.WARNING)
    try:
        t_warm, m = run_once(make_data(**settings))
        times = []
        for _ in range(repeat):
            t, m = run_once(make_data(**settings))
            times.append(t)
    finally:
        logging.disable(logging.NOTSET)
    w, amp, its, n_all = branch(m, settings["nh"])
    base = dict(code="pyHarm", version=pyHarm.__version__, settings=settings,
                seconds_median=statistics.median(times) if times else t_warm,
                seconds_all=times, seconds_warmup=t_warm, n_points=int(w.size),
                n_solves=n_all, newton_iterations=int(sum(i for i in its if i is not None)),
                reference_used=ref is not None)
    if w.size < 3:
        timeout = settings.get("timeout_s")
        cut = timeout is not None and max([t_warm, *times]) >= timeout
        base.update(both_folds=False, folds=[], fold_w=[],
                    check=(f"only {w.size} accepted point(s) of {n_all} in {t_warm:.2f} s"
                           + (f" (cut by the {timeout} s timeout)" if cut else "")))
        return base, w, amp
    fig = P.branch_figures(w, amp)
    ok, why = P.check_both_folds(fig, ref)
    out = dict(base, amp_max=fig["amp_max"], amp_peak=fig["amp_peak"],
               w_at_amp_max=fig["w_at_amp_max"],
               fold_w=[f["w"] for f in fig["folds"][:10]], folds=fig["folds"][:10],
               n_turning_points_raw=fig["n_turning_points_raw"],
               backward_travel=fig["backward_travel"],
               n_decreasing=fig["n_decreasing"], w_first=fig["w_first"], w_last=fig["w_last"],
               both_folds=ok, check=why)
    return out, w, amp


# The first run in a fresh venv compiles pyHarm's numba kernels (cache=True: later
# processes load them from its __pycache__): 13 s at nt = 512 on a loaded 2-core machine,
# more than a candidate's timeout. The warm-up therefore has its own, generous, limit.
WARMUP_TIMEOUT_S = 900


def warm_up(nt, nh, settings=None):
    """Compile pyHarm's kernels (first run in a fresh venv) before anything is timed.

    One full continuation of the first of ``settings`` (default :data:`CANDIDATES`) that
    runs without an exception, with a ``WARMUP_TIMEOUT_S`` limit. Its outcome does not
    matter - the setting need not trace the branch at this nt, the point is that every
    kernel gets compiled - and exceptions are reported, not raised. Returns a dict:
    seconds, n_points, setting (the one that ran, or None), error (the exceptions met).
    """
    t0 = time.perf_counter()
    errors = []
    for solver, pred, corr, ds0, ds, ca in settings or CANDIDATES:
        st = dict(nt=nt, nh=nh, solver=solver, predictor=pred, corrector=corr, ds0=ds0,
                  ds_max=ds, ds_min=1e-6, consecutive_accept=ca, solver_options={},
                  reductor="noreductor", max_solutions=1500, timeout_s=WARMUP_TIMEOUT_S)
        logging.disable(logging.WARNING)
        try:
            _, m = run_once(make_data(**st))
        except Exception as exc:  # reported by the caller; try the next setting
            errors.append(f"{solver}/{corr} ds={ds}: {type(exc).__name__}: {exc}")
            continue
        finally:
            logging.disable(logging.NOTSET)
        return dict(seconds=time.perf_counter() - t0, n_points=int(branch(m, nh)[0].size),
                    setting=[solver, pred, corr, ds0, ds, ca],
                    error="; ".join(errors) or None)
    return dict(seconds=time.perf_counter() - t0, n_points=0, setting=None,
                error="; ".join(errors) or "no setting to run")


def search_grid(stage):
    """Settings tried by ``--search STAGE``: (solver, predictor, corrector, ds0, ds_max, ca).

    * ``full``: every solver x predictor x corrector of pyHarm 1.2.2 with
      ds0 = ds_max in 0.01..0.1 and consecutive_accept 2 or 5 (192 settings; about
      30 min, since a setting that keeps reversing at a fold runs into the timeout).
    * ``refine``: the combinations that passed in ``full`` (tangent predictor with
      scipyroot or NewtonRaphson), with larger steps and a smaller first step.
    """
    import itertools
    if stage == "full":
        for solver, pred, corr, ds, ca in itertools.product(
                ["NewtonRaphson", "scipyroot", "MoorePenrose"], ["tangent", "secant"],
                ["arc_length", "pseudo_arc_length"],
                [0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07, 0.1], [2, 5]):
            yield solver, pred, corr, ds, ds, ca
    elif stage == "refine":
        for solver, corr, ds, first, ca in itertools.product(
                ["scipyroot", "NewtonRaphson"], ["pseudo_arc_length", "arc_length"],
                [0.06, 0.08, 0.1, 0.12, 0.15, 0.2, 0.3], ["same", 0.02], [1, 2]):
            yield solver, "tangent", corr, (ds if first == "same" else first), ds, ca
    else:
        raise ValueError(f"--search: unknown stage {stage!r} (full | refine)")


def search(nt, nh, repeat, stage="refine"):
    """Grid over pyHarm's continuation settings; the fastest that traces both folds wins.

    Every setting is run once (after the warm-up of its solver); those that pass
    :func:`peer_problem.check_both_folds` against the reference are re-timed with
    ``repeat`` runs. Prints one line per setting, and the best as the last JSON line.
    """
    ref = reference()
    if ref is None:
        raise RuntimeError("search: benchmarks/peer_reference.json is missing; run "
                           "peer_reference.py first (the fold check needs it)")
    jit = warm_up(nt, nh)
    print(f"warm-up (compiles pyHarm's kernels): {jit['seconds']:.2f} s, "
          f"{jit['n_points']} points" + (f", ERROR {jit['error']}" if jit["error"] else ""),
          flush=True)
    rows = []
    for solver, pred, corr, ds0, ds, ca in search_grid(stage):
        st = dict(nt=nt, nh=nh, solver=solver, predictor=pred, corrector=corr, ds0=ds0,
                  ds_max=ds, ds_min=1e-6, consecutive_accept=ca, solver_options={},
                  reductor="noreductor", max_solutions=1500, timeout_s=8)
        label = f"{solver:13s} {pred:7s} {corr:17s} ds0={ds0:<5} ds_max={ds:<5} ca={ca}"
        try:
            out, _, _ = evaluate(st, 1, ref)
        except Exception as exc:  # a setting that crashes pyHarm is a failed setting
            print(f"{label} ERROR {type(exc).__name__}: {exc}", flush=True)
            continue
        if out["both_folds"]:
            out, _, _ = evaluate(st, repeat, ref)
        rows.append(out)
        print(f"{label} {out['seconds_median']:7.3f} s {out['n_points']:4d} pts "
              f"folds={[round(f, 4) for f in out['fold_w'][:6]]} "
              f"{'OK' if out['both_folds'] else 'FAIL: ' + out['check'][:60]}", flush=True)
    good = [r for r in rows if r["both_folds"]]
    if not good:
        raise RuntimeError("search: no setting traced through both folds")
    best = min(good, key=lambda r: r["seconds_median"])
    print(json.dumps(best))
    return best


def auto(nt, nh, repeat, timeout_s=4):
    """Fastest of :data:`CANDIDATES` that traces both folds at this nt.

    One warm-up run (:func:`warm_up`: compiles pyHarm's kernels, with its own long
    timeout), then each candidate once (a candidate that keeps reversing at a fold is
    cut at ``timeout_s``); the passing ones are timed ``min(3, repeat)`` times, the
    fastest of them ``repeat`` times. Only the winner's time is reported; the outcome of
    every candidate is listed under ``candidates``. A candidate that fails - does not
    trace both folds, is cut by its timeout, or raises - is reported there and skipped.
    When none passes, the result is a dict with ``error`` and ``candidates`` (and no
    times) instead of an exception.
    """
    ref = reference()
    if ref is None:
        raise RuntimeError("auto: benchmarks/peer_reference.json is missing; run "
                           "peer_reference.py first (the fold check needs it)")

    def st(c):
        solver, pred, corr, ds0, ds, ca = c
        return dict(nt=nt, nh=nh, solver=solver, predictor=pred, corrector=corr, ds0=ds0,
                    ds_max=ds, ds_min=1e-6, consecutive_accept=ca, solver_options={},
                    reductor="noreductor", max_solutions=1500, timeout_s=timeout_s)

    jit = warm_up(nt, nh)
    tried, good = [], []
    for c in CANDIDATES:
        try:
            out, _, _ = evaluate(st(c), 0, ref)
        except Exception as exc:  # a candidate that crashes pyHarm is a failed candidate
            tried.append(dict(setting=list(c), seconds=None, n_points=0, both_folds=False,
                              check=f"ERROR {type(exc).__name__}: {exc}"[:200]))
            continue
        entry = dict(setting=list(c), seconds=out["seconds_warmup"],
                     n_points=out["n_points"], both_folds=out["both_folds"],
                     check=out["check"][:120])
        tried.append(entry)
        if out["both_folds"]:
            try:
                out, _, _ = evaluate(st(c), min(3, repeat), ref)
            except Exception as exc:
                entry.update(both_folds=False, check=f"ERROR when re-timed: {exc}"[:200])
                continue
            if out["both_folds"]:
                good.append((out["seconds_median"], c))
            else:
                entry.update(both_folds=False, check=f"re-timed: {out['check']}"[:120])
    result = None
    for _, c in sorted(good):
        try:
            out, w, amp = evaluate(st(c), repeat, ref)
        except Exception:  # noqa: BLE001 - then the next fastest
            continue
        if out["both_folds"]:
            result = (out, w, amp)
            break
    if result is None:
        err = (f"auto: no candidate setting traced both folds at nt={nt}"
               + (f" (warm-up error: {jit['error']})" if jit["error"] else ""))
        return dict(code="pyHarm", error=err, candidates=tried,
                    seconds_jit_warmup=jit["seconds"], warmup=jit), None, None
    out, w, amp = result
    out["candidates"] = tried
    out["seconds_jit_warmup"] = jit["seconds"]
    out["warmup"] = jit
    return out, w, amp


def reference():
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "peer_reference.json")
    if os.path.exists(path):
        with open(path) as fh:
            return json.load(fh)
    return None


def _scratch_cwd():
    """Work in benchmarks/.venv-pyharm/run: importing pyHarm writes ./.pyHarm/context.json
    (and reads ./.pyHarm/settings.json) in the current directory."""
    d = os.path.join(os.path.dirname(os.path.abspath(__file__)), ".venv-pyharm", "run")
    os.makedirs(d, exist_ok=True)
    os.chdir(d)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nt", type=int, default=256, help="time samples per period (nti)")
    ap.add_argument("--nh", type=int, default=P.NMAX, help="highest harmonic")
    ap.add_argument("--repeat", type=int, default=5, help="timed runs after the warm-up")
    ap.add_argument("--solver", default=BEST["solver"],
                    choices=["NewtonRaphson", "scipyroot", "MoorePenrose"])
    ap.add_argument("--predictor", default=BEST["predictor"], choices=["tangent", "secant"])
    ap.add_argument("--corrector", default=BEST["corrector"],
                    choices=["arc_length", "pseudo_arc_length"])
    ap.add_argument("--ds0", type=float, default=BEST["ds0"])
    ap.add_argument("--ds-max", type=float, default=BEST["ds_max"])
    ap.add_argument("--ds-min", type=float, default=BEST["ds_min"])
    ap.add_argument("--consecutive-accept", type=int, default=BEST["consecutive_accept"])
    ap.add_argument("--solver-options", default="{}", help="JSON dict passed to the solver")
    ap.add_argument("--reductor", default=BEST["reductor"],
                    choices=["noreductor", "KrackPreconditioner", "AllgowerPreconditioner"])
    ap.add_argument("--search", choices=["full", "refine"], default=None,
                    help="grid search of the settings (prints a table, then the best as JSON)")
    ap.add_argument("--branch", action="store_true", help="include w, amp arrays in the JSON")
    ap.add_argument("--fixed", action="store_true",
                    help="run exactly the settings given (default: auto choice among CANDIDATES)")
    a = ap.parse_args(argv)
    if a.nt < 2 * a.nh + 1:
        raise ValueError(f"--nt: {a.nt} samples cannot carry harmonics 0..{a.nh} (need >= {2 * a.nh + 1})")
    settings = dict(nt=a.nt, nh=a.nh, solver=a.solver, predictor=a.predictor,
                    corrector=a.corrector, ds0=a.ds0, ds_max=a.ds_max, ds_min=a.ds_min,
                    consecutive_accept=a.consecutive_accept,
                    solver_options=json.loads(a.solver_options), reductor=a.reductor)
    if a.search:
        warnings.filterwarnings("ignore")
        _scratch_cwd()
        return search(a.nt, a.nh, a.repeat, a.search)

    warnings.filterwarnings("ignore")  # numba performance warnings from pyHarm's kernels
    _scratch_cwd()
    if a.fixed:
        out, w, amp = evaluate(settings, a.repeat, reference())
    else:
        out, w, amp = auto(a.nt, a.nh, a.repeat)
    if a.branch and w is not None:
        out["branch"] = dict(w=w.tolist(), amp=amp.tolist())
    print(json.dumps(out))
    if "error" in out:
        sys.exit(3)  # no result; the JSON line says why (bench_peer.py reports it)
    return out


if __name__ == "__main__":
    main()
