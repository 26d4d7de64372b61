"""Frequency responses of the driveline by HBM: the whole branch, and what a sweep follows.

:func:`hbm_response` traces the HBM branch (geardyn.continuation) of the paper's
driveline over w_bar and tabulates what the paper plots, max / mean / min of delta_4 (mm),
with the impact regime (geardyn.measures) and Hill stability of every point.

:func:`hbm_sweep` reconstructs a slow up- or down-sweep from that branch: it follows the
branch in the sweep direction while it is stable; where the branch folds back or loses
stability it jumps, at the same w_bar, to the next stable part of the branch that runs on
in the sweep direction (the jump of the paper's up/down curves). Points it skips are the
unstable or unreached parts; the landing point carries ``jump = True``.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .continuation import solve_and_continue
from .measures import classify_regime
from .model import Driveline
from .parameters import Parameters

COLUMNS = ("wbar", "d4_max", "d4_mean", "d4_min", "regime", "stable", "newton_iterations",
           "fold", "bifurcation")


def branch_table(br, b, param_col="wbar", n_samples=1024):
    """DataFrame of a :class:`~geardyn.continuation.Branch` (delta_4 in mm)."""
    st = br.stats("d4", n_samples) * 1e3 if len(br) else np.zeros((0, 3))
    df = pd.DataFrame({
        param_col: np.asarray(br.lam, float),
        "d4_max": st[:, 0], "d4_mean": st[:, 1], "d4_min": st[:, 2],
        "regime": [classify_regime(v * 1e-3, b) for v in st[:, 2]],
        "stable": [bool(v) if v is not None else None for v in br.stable],
        "newton_iterations": np.asarray(br.iterations, int),
        "fold": np.asarray(br.fold, bool) if br.fold else np.zeros(len(br), bool),
        "bifurcation": list(br.bifurcation) if br.bifurcation else [""] * len(br),
    })
    df.attrs["branch"] = br
    df.attrs["completed"] = br.completed
    df.attrs["stop_reason"] = br.stop_reason
    df.attrs["seconds"] = br.seconds
    return df


def hbm_response(params, wbar_start=0.8, wbar_end=1.05, nmax=6, eta=2, stability=True,
                 verify=False, **options):
    """HBM branch of the driveline from w_bar_start to w_bar_end: DataFrame (branch order).

    Columns ``wbar, d4_max, d4_mean, d4_min`` (mm), ``regime``, ``stable``,
    ``newton_iterations``, ``fold``, ``bifurcation`` ("pd", "bp", "ns" or ""). The Branch
    (harmonics, ``d4_time``) is in ``df.attrs["branch"]``; ``df.attrs["completed"]`` is
    False, with ``df.attrs["stop_reason"]``, if the range was not covered.

    ``verify=True`` adds ``return_residual``: at every point the shooting check
    :meth:`~geardyn.continuation.Branch.return_residual` (one base period integrated by
    geardyn.rk from the HBM state; a few ms per point). Hill's ``stable`` is a statement
    about the truncated HBM system: an HBM point whose time integration does not come back
    to it (residual far above the truncation level of its no-impact neighbours) is not an
    orbit of the equations, stable or not. No threshold is applied; the number is reported.
    """
    if not isinstance(params, Parameters):
        raise TypeError("params: expected geardyn.Parameters (see geardyn.paper_parameters())")
    sys = Driveline(params).system()
    br = solve_and_continue(sys, wbar_start, wbar_end, nmax=nmax, eta=eta,
                            stability=stability, **options)
    df = branch_table(br, params.b)
    if verify:
        df["return_residual"] = [br.return_residual(i) for i in range(len(br))]
    df.attrs["settings"] = dict(nmax=nmax, eta=eta, wbar_start=wbar_start, wbar_end=wbar_end,
                                verify=verify,
                                params=params.as_dict(), **{k: v for k, v in options.items()
                                                            if k != "progress"})
    return df


def sweep_path(lam, stable, direction):
    """Indices a slow sweep visits along a branch, and where it jumps.

    ``lam`` and ``stable`` are in branch order, the branch traced in the sweep direction.
    Returns ``(indices, jumps)``: jumps[k] is True where indices[k] was reached by a jump.
    """
    lam = np.asarray(lam, float) * direction
    stable = np.asarray(stable, bool)
    n = lam.size
    idx, jumps = [0], [False]
    i = 0
    while i < n - 1:
        if lam[i + 1] >= lam[i] and stable[i + 1]:
            i += 1
            idx.append(i)
            jumps.append(False)
            continue
        # jump: the next stable, forward-running crossing of the current w_bar
        target = lam[i]
        landing = None
        for j in range(i + 1, n - 1):
            if lam[j] <= target < lam[j + 1] or (lam[j] < target <= lam[j + 1]):
                cand = j + 1
                if stable[cand] and lam[cand] >= lam[cand - 1]:
                    landing = cand
                    break
        if landing is None:
            break
        i = landing
        idx.append(i)
        jumps.append(True)
    return np.asarray(idx, int), np.asarray(jumps, bool)


def hbm_sweep(params, wbar_start=0.8, wbar_end=1.05, direction="up", nmax=6, eta=2,
              response=None, **options):
    """What a slow frequency sweep follows, from the HBM branch (see module docstring).

    ``direction="up"`` sweeps from min(w_start, w_end) to the max, ``"down"`` the other way;
    ``response`` may pass a :func:`hbm_response` table traced in that direction to reuse it.
    Returns a DataFrame like :func:`hbm_response`, monotonic in w_bar, plus ``jump`` and
    ``branch_index`` (row of the response table).
    """
    if direction not in ("up", "down"):
        raise ValueError(f"direction: must be 'up' or 'down', got {direction!r}")
    lo, hi = sorted((wbar_start, wbar_end))
    start, end = (lo, hi) if direction == "up" else (hi, lo)
    if response is None:
        response = hbm_response(params, start, end, nmax=nmax, eta=eta, stability=True,
                                **options)
    df = response
    if df["stable"].isna().any():
        raise ValueError("response: a sweep needs Hill stability at every point")
    sgn = 1.0 if direction == "up" else -1.0
    idx, jumps = sweep_path(df["wbar"].to_numpy(), df["stable"].to_numpy(bool), sgn)
    out = df.iloc[idx].reset_index(drop=True).copy()
    out["jump"] = jumps
    out["branch_index"] = idx
    out.attrs.update(df.attrs)
    out.attrs["direction"] = direction
    last = int(idx[-1])
    if last == len(df) - 1:
        out.attrs["sweep_end"] = "reached the end of the branch"
    else:
        out.attrs["sweep_end"] = (
            f"the sweep stops at w_bar={df['wbar'].iloc[last]:.5f}: the branch loses stability "
            "there and no stable part of the traced branch continues the sweep (a period "
            "doubling or a branch not traced)")
    return out
