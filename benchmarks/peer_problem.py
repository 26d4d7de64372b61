"""The peer-benchmark problem: a 1-DOF clearance oscillator, and branch figures.

    x'' + c x' + k x + f_gap(x) = F cos(w t),   c = 0.02, k = 1, F = 0.02,
    f_gap(x) = k_g (|x| - g) sign(x) for |x| > g, 0 inside,   k_g = 1, g = 0.1,

traced in w from 0.5 to 2 through both folds of its hardening resonance. This module
only depends on numpy, so that every side of the benchmark (the geardyn driver, the
pyHarm subprocess in its own venv, the shooting reference) shares one definition of
the problem and one way of reading figures off a computed branch:

* amplitude of a periodic solution: max_t |x(t)| over one period;
* folds: the turning points of w along the branch (sign changes of dw), each refined by
  the vertex of the parabola w(s) through the three points around it, with s the
  cumulative arc length of the polyline (w, amplitude); chains of turning points
  closer than MICRO_FOLD in w (micro-folds of the sampled AFT equations) are merged;
* peak: the largest amplitude, refined the same way (parabola amplitude(s)).
"""
import numpy as np

C = 0.02        # viscous damping
K = 1.0         # linear stiffness
F = 0.02        # forcing amplitude, F cos(w t)
GAP = 0.1       # clearance half-width g (dead zone |x| <= g)
K_GAP = 1.0     # stiffness k_g of the contact spring outside the dead zone
W_START = 0.5
W_END = 2.0
NMAX = 9        # harmonics 0..9 of the base frequency w/eta
ETA = 1

# Agreement tolerance with the reference used to decide "traced through both folds":
# a fold missed by a continuation that jumps across it lands far outside this window.
FOLD_TOL = 0.01
# Chains of turning points closer than this in w are AFT micro-folds (see
# _merge_micro), not folds of the oscillator.
MICRO_FOLD = 2e-3


def f_gap(x):
    """Dead-zone spring force f_gap(x) and df/dx at one point (the problem's definition).

    This is the benchmark's statement of the law, used by the independent shooting
    reference and to check that geardyn's gear kernel with sigma = inf is this law.
    """
    if x > GAP:
        return K_GAP * (x - GAP), K_GAP
    if x < -GAP:
        return K_GAP * (x + GAP), K_GAP
    return 0.0, 0.0


def amplitude_from_harmonics(a0, ac, as_, n_samples=2048):
    """max_t |x(t)| of x = a0 + sum_k ac[k] cos(k tau) + as_[k] sin(k tau), k = 1..n."""
    ac = np.asarray(ac, dtype=float)
    as_ = np.asarray(as_, dtype=float)
    tau = 2.0 * np.pi * np.arange(n_samples) / n_samples
    k = np.arange(1, ac.size + 1)
    x = a0 + np.cos(np.outer(tau, k)) @ ac + np.sin(np.outer(tau, k)) @ as_
    return float(np.max(np.abs(x)))


def _vertex(s, y, i):
    """Vertex (s*, y*) of the parabola through points i-1, i, i+1; falls back to point i."""
    if i <= 0 or i >= len(s) - 1:
        return float(s[i]), float(y[i])
    ss, yy = s[i - 1:i + 2], y[i - 1:i + 2]
    try:
        p = np.polyfit(ss - ss[1], yy, 2)
    except (np.linalg.LinAlgError, ValueError):
        return float(s[i]), float(y[i])
    if p[0] == 0.0:
        return float(s[i]), float(y[i])
    sv = -p[1] / (2.0 * p[0])
    if not (ss[0] - ss[1] <= sv <= ss[2] - ss[1]):
        return float(s[i]), float(y[i])
    return float(sv + ss[1]), float(np.polyval(p, sv))


def _merge_micro(tps, micro):
    """Merge chains of turning points whose consecutive w differ by less than ``micro``.

    The AFT equations with a kinked force are only piecewise smooth at the scale of the
    time samples, so a continuation with small steps resolves micro-folds (w reversing
    by ~1e-5..1e-4 near the peak, shrinking as N_t grows) that the ODE does not have.
    A chain of such alternating turning points with an even count is a wiggle on a
    monotone stretch and is dropped; with an odd count it is one fold of the chain's
    first kind, at the chain's most extreme w of that kind. Returns the macro list.
    """
    out, i = [], 0
    while i < len(tps):
        j = i
        while j + 1 < len(tps) and abs(tps[j + 1]["w"] - tps[j]["w"]) < micro:
            j += 1
        chain = tps[i:j + 1]
        if len(chain) % 2 == 1:
            same = [t for t in chain if t["kind"] == chain[0]["kind"]]
            pick = max if chain[0]["kind"] == "max" else min
            out.append(pick(same, key=lambda t: t["w"]))
        i = j + 1
    return out


def branch_figures(w, amp, micro=MICRO_FOLD):
    """Figures of a branch given as arrays of w and amplitude along the arc, in order.

    Returns a dict: n_points, w_first, w_last, n_decreasing (steps with dw < 0),
    backward_travel (sum of the w decrements along the arc), amp_max (raw),
    w_at_amp_max, amp_peak (refined), folds: the macro turning points (list of
    {w_raw, w, amp, kind ("max" | "min")} in arc order, micro pairs merged, see
    :func:`_merge_micro`), n_turning_points_raw.
    """
    w = np.asarray(w, dtype=float)
    amp = np.asarray(amp, dtype=float)
    if w.shape != amp.shape or w.ndim != 1 or w.size < 3:
        raise ValueError("branch_figures: w and amp must be 1-D arrays of equal length >= 3")
    ds = np.hypot(np.diff(w), np.diff(amp))
    s = np.concatenate([[0.0], np.cumsum(ds)])
    dw = np.diff(w)
    sgn = np.sign(dw)
    # ignore exactly-zero steps when looking for sign changes
    nz = np.flatnonzero(sgn != 0)
    tps = []
    for a, b in zip(nz[:-1], nz[1:]):
        if sgn[a] != sgn[b]:
            # the turning point is the extreme of w among points a+1..b
            i = a + 1 + int(np.argmax(w[a + 1:b + 1] * sgn[a]))
            _, wv = _vertex(s, w, i)
            tps.append(dict(w_raw=float(w[i]), w=wv, amp=float(amp[i]),
                            kind="max" if sgn[a] > 0 else "min"))
    im = int(np.argmax(amp))
    _, apk = _vertex(s, amp, im)
    return dict(n_points=int(w.size), w_first=float(w[0]), w_last=float(w[-1]),
                n_decreasing=int(np.sum(dw < 0)),
                backward_travel=float(-np.sum(dw[dw < 0])), amp_max=float(amp[im]),
                w_at_amp_max=float(w[im]), amp_peak=apk, folds=_merge_micro(tps, micro),
                n_turning_points_raw=len(tps))


def check_both_folds(fig, ref=None, tol=FOLD_TOL):
    """Did the branch go through both folds? Returns (ok, reason).

    Requires: the branch spans [W_START, W_END]; its macro turning points are a maximum
    then a minimum of w; and, given a reference dict (fold_w_max, fold_w_min), both
    refined folds within ``tol`` of it (a continuation that jumps across a fold shows a
    spurious turning point far from the true one) and a backward travel of w within
    ``tol`` of fold_w_max - fold_w_min (a continuation that goes back and forth over a
    part of the branch travels more).
    """
    if fig["w_first"] > W_START + 1e-9 or fig["w_last"] < W_END - 1e-9:
        return False, f"branch spans [{fig['w_first']:.4g}, {fig['w_last']:.4g}], not [{W_START}, {W_END}]"
    kinds = [f["kind"] for f in fig["folds"]]
    if kinds != ["max", "min"] or fig["n_decreasing"] == 0:
        shown = kinds if len(kinds) <= 6 else kinds[:6] + [f"... ({len(kinds)})"]
        return False, f"turning points {shown} (need ['max', 'min']), {fig['n_decreasing']} decreasing steps"
    if ref is not None:
        for f, key in zip(fig["folds"], ("fold_w_max", "fold_w_min")):
            if abs(f["w"] - ref[key]) > tol:
                return False, (f"fold ({f['kind']}) at w = {f['w']:.5f}, reference {ref[key]:.5f} "
                               f"(|diff| > {tol}): the continuation jumped across the fold")
        span = ref["fold_w_max"] - ref["fold_w_min"]
        if abs(fig["backward_travel"] - span) > tol:
            return False, (f"w travels back {fig['backward_travel']:.4f} along the arc, "
                           f"the folds are {span:.4f} apart: the branch is retraced")
    return True, "traced through both folds"
