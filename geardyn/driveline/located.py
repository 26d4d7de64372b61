"""Read-outs of an HBM frequency response located on the continuous branch.

The claims of the paper are read off a response: where a sweep jumps, over which range of
w_bar the gear impacts, where the resonance peak lies, how far delta_4 leaves the drive
flank. Read off the traced points, each of these moves with the continuation step (a jump
"at the midpoint of the two sweep points around it", an impact range "the union of
segments whose ends impact"). Here each is located on the branch between its points by
:class:`geardyn.engine.locate.Locator` (corrected Hermite points; bisection for yes/no
properties, bounded minimisation for extrema, the fold as the extremum of w_bar):

* :func:`sweep_jumps` - a sweep leaves its branch at a fold (the located turning point
  of w_bar) or where the branch loses stability (the located change of Hill's verdict);
* :func:`intervals` / :func:`impact_length` - the w_bar intervals on which stable
  solutions impact (regime single or double, :mod:`geardyn.driveline.measures`), their
  ends located where the regime or the stability changes and at the folds;
* :func:`stable_extreme`, :func:`peak_location`, :func:`excursions` - the largest
  d4_max and smallest d4_min over the stable solutions, located inside a stable run or
  at its located end.

They take :func:`~geardyn.driveline.response.hbm_response` results (the Branch in
``.branch``), also joined ones (:class:`~geardyn.driveline.results.Joined`: ``.branches``,
column ``piece``) and sweeps of :func:`~geardyn.driveline.response.hbm_sweep`. Values are exact to the
corrector's tolerance; ``tests/driveline/test_located.py`` checks that halving the step
leaves them unchanged.
"""
from __future__ import annotations

import numpy as np

from ..engine.locate import Locator, stability_margin
from ..engine.result import frame
from .measures import REGIME_TOL
from .results import Response

N_SAMPLES = 1024    # samples per base period of the delta_4 statistics (as Branch.stats)


def _branches(df, name="df"):
    """[(piece id, Branch, row offset in df)] of a response; a TypeError naming the
    argument for anything else (a table's ``branch`` column is no Branch)."""
    Response.expect(df, name)
    if "piece" in df.columns and getattr(df, "branches", None):
        out, start = [], 0
        for k, br in enumerate(df.branches):
            n = int((df["piece"] == k).sum())
            if br is not None and n:
                out.append((k, br, start))
            start += n
        return out
    return [(0, df.branch, 0)]


def refined_extreme(c, E, sign=1.0) -> float:
    """sign * max_t (sign * y(t)) of the trigonometric polynomial with coefficients ``c``
    ([a_0, a_1, b_1, ..., a_K, b_K] of cos / sin (k tau)) sampled by ``E`` (its synthesis
    matrix): the sample extremum refined by Newton on the polynomial, so that the value is
    smooth in the solution - a sampled maximum is a staircase in w_bar or in a parameter,
    and the location of a flat resonance peak read off it moved by 1e-4 with the step."""
    samples = E @ c
    i = int(np.argmax(sign * samples))
    a, b = c[1::2], c[2::2]
    k = np.arange(1, a.size + 1)
    tau = 2 * np.pi * i / E.shape[0]
    for _ in range(8):
        ck, sk = np.cos(k * tau), np.sin(k * tau)
        d1 = np.sum(k * (b * ck - a * sk))
        d2 = -np.sum(k * k * (a * ck + b * sk))
        if sign * d2 >= 0:                       # not at a strict extremum: keep the sample
            return float(samples[i])
        step = d1 / d2
        tau -= step
        if abs(step) < 1e-13:
            break
    v = c[0] + np.sum(a * np.cos(k * tau) + b * np.sin(k * tau))
    return float(v) if sign * v >= sign * samples[i] else float(samples[i])


class _D4:
    """delta_4 (mm) statistics and stability of located points of one branch."""

    def __init__(self, br):
        self.loc = Locator(br)
        self.vec = br.system.output(br.system.observed)
        self.E = br.basis.synthesis(2 * np.pi * np.arange(N_SAMPLES) / N_SAMPLES)
        self._stable = {}

    def d4(self, pt):
        return 1e3 * (self.E @ (pt.X @ self.vec))

    def _extreme(self, pt, sign):
        return refined_extreme(1e3 * (pt.X @ self.vec), self.E, sign)

    def d4_max(self, pt):
        return self._extreme(pt, 1.0)

    def d4_min(self, pt):
        return self._extreme(pt, -1.0)

    def stable(self, pt):
        key = id(pt)
        if key not in self._stable:
            self._stable[key] = bool(stability_margin(self.loc, pt) < 0)
        return self._stable[key]


_CACHE = {}


def _d4_of(br):
    """One :class:`_D4` per branch (its located points are reused across read-outs)."""
    hit = _CACHE.get(id(br))
    if hit is not None and hit[0] is br:
        return hit[1]
    if len(_CACHE) > 16:
        _CACHE.clear()
    d = _D4(br)
    _CACHE[id(br)] = (br, d)
    return d


def _fold_between(br, i):
    """The branch turns in w_bar between points i-1 and i."""
    return np.sign(br.tangent[i][-1]) != np.sign(br.tangent[i - 1][-1])


def fold_location(br, i):
    """The located fold (extremum of w_bar) on the segments around point i: (w_bar, Point)."""
    d = _d4_of(br)
    j = i if abs(br.tangent[i][-1]) < abs(br.tangent[i - 1][-1]) else i - 1
    j = max(j, 1) if j < len(br) - 1 else j
    sign = 1.0 if br.tangent[i - 1][-1] > 0 else -1.0     # a maximum of w_bar when rising
    pt = d.loc.extremum(j, lambda q: q.lam, sign=sign)
    return pt.lam, pt


# -------------------------------------------------------------------------------- jumps
def sweep_jumps(sweep, response=None):
    """The jumps of an :func:`hbm_sweep`, located: list of dicts ``at`` (w_bar where the
    sweep leaves its branch), ``kind`` ("fold" or "stability"), ``direction`` ("up" when
    d4_max increases), ``from``/``to`` (the sweep rows around it), ``d4_max_before``,
    ``d4_max_after``, ``exact`` (False where a located property did not change at the
    corrected ends: then the segment's middle)."""
    _branches(sweep, "sweep")
    if "jump" not in sweep.columns or "branch_index" not in sweep.columns:
        raise ValueError("sweep: not an hbm_sweep table (columns jump, branch_index)")
    if response is not None:
        _branches(response, "response")
    br = (response if response is not None else sweep).branch
    d = _d4_of(br)
    xs, y = sweep["wbar"].to_numpy(float), sweep["d4_max"].to_numpy(float)
    idx = sweep["branch_index"].to_numpy(int)
    out = []
    for k in np.flatnonzero(sweep["jump"].to_numpy(bool)):
        if k == 0:
            continue
        i = int(idx[k - 1]) + 1          # the segment i-1 -> i the sweep could not follow
        if i >= len(br):
            continue
        if _fold_between(br, i) or (i + 1 < len(br) and _fold_between(br, i + 1)):
            at, _ = fold_location(br, i if _fold_between(br, i) else i + 1)
            kind, exact = "fold", True
        else:
            pt, exact = d.loc.boundary(i, d.stable)
            at, kind = pt.lam, "stability"
        out.append({"at": float(at), "kind": kind, "exact": bool(exact),
                    "direction": "up" if y[k] > y[k - 1] else "down",
                    "from": float(xs[k - 1]), "to": float(xs[k]),
                    "d4_max_before": float(y[k - 1]), "d4_max_after": float(y[k])})
    return out


# --------------------------------------------------------------------------- intervals
def intervals(df, b, stable_only=True):
    """The w_bar intervals on which (stable) solutions impact, their ends located: sorted,
    merged list of (lo, hi)."""
    limit = (0.5 * b - REGIME_TOL) * 1e3

    def holds(d, pt):
        return d.d4_min(pt) < limit and (not stable_only or d.stable(pt))
    raw = []
    for k, br, off in _branches(df):
        d = _d4_of(br)
        rows = frame(df).iloc[off:off + len(br)]
        imp = (rows["d4_min"].to_numpy(float) < limit)
        if stable_only:
            imp &= rows["stable"].to_numpy(bool)
        lam = np.asarray(br.lam, float)
        cur = lam[0] if imp[0] else None
        for i in range(1, len(br)):
            if imp[i - 1] and imp[i]:
                if _fold_between(br, i):           # the fold tip lies beyond both points
                    tip, _ = fold_location(br, i)
                    raw.append((min(cur, tip), max(cur, tip)))
                    cur = tip
                continue
            if imp[i - 1] != imp[i]:
                pt, _ = d.loc.boundary(i, lambda q: holds(d, q))
                if imp[i - 1]:
                    raw.append((min(cur, pt.lam), max(cur, pt.lam)))
                    cur = None
                else:
                    cur = pt.lam
        if cur is not None:
            raw.append((min(cur, lam[-1]), max(cur, lam[-1])))
    raw.sort()
    merged = []
    for a, c in raw:
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], c))
        else:
            merged.append((a, c))
    return merged


def impact_length(df, b, stable_only=True) -> float:
    """Total w_bar length of :func:`intervals`."""
    return float(sum(c - a for a, c in intervals(df, b, stable_only)))


# ---------------------------------------------------------------------------- extremes
def stable_extreme(df, column="d4_max"):
    """(w_bar, value) of the largest ``d4_max`` (or smallest ``d4_min``) over the stable
    solutions, located: inside a stable run by a bounded maximisation over the two
    segments around the best point, at a run's end on the located loss of stability (or
    the fold); None when no point is stable."""
    if column not in ("d4_max", "d4_min"):
        raise ValueError(f"column: 'd4_max' or 'd4_min', got {column!r}")
    sign = 1.0 if column == "d4_max" else -1.0
    best = None
    for k, br, off in _branches(df):
        rows = frame(df).iloc[off:off + len(br)]
        st = rows["stable"].to_numpy(bool)
        v = sign * rows[column].to_numpy(float)
        if not st.any():
            continue
        i = int(np.flatnonzero(st)[np.argmax(v[st])])
        d = _d4_of(br)
        g = d.d4_max if column == "d4_max" else d.d4_min
        cands = [(v[i], float(br.lam[i]))]
        for j in (i, i + 1):               # the segments i-1 -> i and i -> i+1
            if not 1 <= j < len(br):
                continue
            if st[j - 1] and st[j]:        # inside a stable run (a fold tip included)
                pt = d.loc.extremum(j, g, sign=sign, segments=(j,))
            elif st[j - 1] != st[j]:       # the run ends: its located end
                pt, _ = d.loc.boundary(j, d.stable)
            else:
                continue
            if pt.converged:
                cands.append((sign * g(pt), pt.lam))
        c = max(cands)
        if best is None or c[0] > best[0]:
            best = c
    if best is None:
        return None
    return float(best[1]), float(sign * best[0])


def peak_location(df) -> float:
    """w_bar of the largest d4_max over stable solutions (:func:`stable_extreme`)."""
    ex = stable_extreme(df, "d4_max")
    if ex is None:
        raise ValueError("peak_location: no stable solution")
    return ex[0]


def excursions(df, b_mm):
    """(max d4_max - b/2, b/2 - min d4_min) in mm over stable solutions, located."""
    hi, lo = stable_extreme(df, "d4_max"), stable_extreme(df, "d4_min")
    if hi is None or lo is None:
        raise ValueError("excursions: no stable solution")
    return float(hi[1] - 0.5 * b_mm), float(0.5 * b_mm - lo[1])
