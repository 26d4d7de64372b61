"""Bifurcation diagrams at a fixed excitation frequency (Section 5, Figs. 11-15).

At w_bar = 0.9 the HBM equations R(X; p) = 0 of :mod:`geardyn.hbm` are continued in one
model parameter p, given as the ratio to its nominal value (T_Du/T_Dun, zeta/zeta_n,
k_C4/k_C4n, I_f/I_fn, I_ou/I_oun), by pseudo-arclength (:func:`geardyn.continue_parameter`)
so that S-shaped curves are traced through their folds with the unstable middle branch.
The System at each ratio is rebuilt from the changed :class:`~geardyn.Parameters` by
:class:`~geardyn.Driveline`: the modal damping C = M Phi diag(2 zeta w_r) Phi^T M follows
the changed linearised system (INTERPRETATION 9), and a changed T_Du re-closes the load
balance through T_DVE2 (INTERPRETATION 10). Stability is Hill's (geardyn.hill).

Starts (:func:`start_solutions`): every coexisting solution at the nominal parameters,
i.e. every crossing of w_bar by the frequency branch traced over ``freq_range`` (default
0.8 -> 1.05), refined by Newton at exactly w_bar; then (``end_starts``) the solutions
found the same way at the two ends of the ratio range, so that a curve part beyond a
corner where the tracer gave up, or a curve not reaching the nominal ratio, is traced
from the other side.

Curves (:func:`parameter_diagram`, generic in the System): from each start not lying on
a curve traced already, the curve is followed both ways. The tracer ends a leg when the
curve turns back over the leg's own start value (``"branch turned back out of the
range"``); the leg is then restarted from its last point towards the other end, so one
curve is followed through any number of folds until it leaves [p_start, p_end] at both
ends, closes onto itself, or the tracer fails (stop reason kept). A start is on a traced
curve when Newton at p0 from that curve's crossing of p0 reproduces it (to ``SAME_TOL``);
it is then not traced again. A curve whose trace failed may still overlap a curve traced
from another start: its points lying on a kept curve (:class:`_OnCurve`) are dropped, the
rest kept as pieces; its failed end is *covered* when it lies on another curve.

Counting (used by :func:`thresholds`): each piece (``branch``) is a polyline in the
parameter, rows in order; the number of solutions n(r) is the number of its segments
crossing r (plus vertices exactly at r), summed over the pieces. A solution impacts when
its (linearly interpolated) d4_min lies below b/2 - REGIME_TOL (geardyn.measures).
"""
from __future__ import annotations

import time

import numpy as np
import pandas as pd

from . import hbm, hill
from .continuation import continue_parameter, solve_and_continue
from .continuation import _is_T_periodic, _to_full, _subharmonic_free as _to_reduced
from .measures import REGIME_TOL, classify_regime
from .model import Driveline
from .newton import newton
from .parameters import Parameters

PARAMETERS = ("T_Du", "zeta", "k_C4", "I_f", "I_ou")

# Section 5 of the paper: the side of the range each claim speaks about and the value
# (None: "the bifurcation remains over the whole range", i.e. never a single solution).
PAPER_THRESHOLDS = {
    "T_Du": dict(side="above", no_impact=1.35, single_solution=None, figure="fig11"),
    "zeta": dict(side="above", no_impact=1.18, single_solution=1.18, figure="fig12"),
    "k_C4": dict(side="below", no_impact=0.8, single_solution=0.9, figure="fig13"),
    "I_f": dict(side="above", no_impact=1.05, single_solution=1.05, figure="fig14"),
    "I_ou": dict(side="below", no_impact=0.66, single_solution=0.66, figure="fig15"),
}

SAME_TOL = 1e-6      # two Newton solutions are one when max |dX / x_scale| < SAME_TOL
TURNED_BACK = "branch turned back out of the range"
LOOP = "the branch closes onto itself"

COLUMNS = ("ratio", "d4_max", "d4_mean", "d4_min", "stable", "regime", "branch", "curve",
           "fold", "value", "leg", "newton_iterations", "bifurcation")


# ----------------------------------------------------------------------------- inputs
def _check_parameter(parameter):
    if parameter not in PARAMETERS:
        raise ValueError(f"parameter: {parameter!r} is not one of {PARAMETERS}")


def nominal_value(params: Parameters, parameter: str) -> float:
    """The nominal value of ``parameter`` in ``params`` (the ratio's denominator)."""
    _check_parameter(parameter)
    return float(params.k_C4 if parameter == "k_C4" else getattr(params, parameter))


def parameters_at(params: Parameters, parameter: str, ratio: float) -> Parameters:
    """``params`` with ``parameter`` set to ``ratio`` times its nominal value."""
    return params.replace(**{parameter: float(ratio) * nominal_value(params, parameter)})


def system_of_ratio(params: Parameters, parameter: str):
    """ratio -> reduced driveline System with the changed parameter (modal damping rebuilt)."""
    _check_parameter(parameter)

    def system_of(ratio):
        return Driveline(parameters_at(params, parameter, ratio)).system()
    return system_of


def _check_range(p_start, p_end, p0, names=("ratio_start", "ratio_end")):
    for name, v in zip(names, (p_start, p_end)):
        if not isinstance(v, (int, float, np.floating, np.integer)) or isinstance(v, bool) \
                or not np.isfinite(v):
            raise ValueError(f"{name}: must be a finite number, got {v!r}")
    if not p_start < p_end:
        raise ValueError(f"{names[1]}: must exceed {names[0]} ({p_start!r}), got {p_end!r}")
    if not p_start <= p0 <= p_end:
        raise ValueError(f"{names[0]}, {names[1]}: the range [{p_start}, {p_end}] must contain "
                         f"the start value {p0} (the diagram starts from the solutions there)")


# ------------------------------------------------------------------- HBM at fixed (w, p)
def _solve_fixed(sys, basis, X0, w, tol=1e-9, max_iter=60):
    """Newton on R(X) = 0 at fixed w: (X, NewtonResult)."""
    s = np.tile(sys.x_scale, basis.H)
    Fhat = basis.forcing(sys)

    def fun(x):
        R, J, _, aux = hbm.residual(sys, basis, x, w, Fhat)
        return R, J, aux
    x0 = np.asarray(X0, float).reshape(-1)
    s_r = np.max(np.abs(fun(x0)[1] * s[None, :]), axis=1) + 1e-300
    res = newton(fun, x0, s, s_r, tol_r=tol, tol_x=tol, max_iter=max_iter)
    return res.y.reshape(basis.H, sys.n), res


def _bases(nmax, eta):
    """(reduced, full): the sub-harmonic-free (eta = 1) basis the engine uses for
    T-periodic solutions, and the requested (nmax, eta) basis."""
    full = hbm.HarmonicBasis(nmax, eta)
    nr = nmax // eta
    return hbm.HarmonicBasis(nr, 1, max(full.nt // eta, 4 * nr + 1)), full


def _solve_layout(sys, X, w, bases):
    """Newton at w from X ((nmax, eta) layout), in the reduced basis when X has no
    sub-harmonics: (X full layout, basis used, X in that basis, NewtonResult)."""
    rbasis, full = bases
    if _is_T_periodic(X, full):
        Xr, res = _solve_fixed(sys, rbasis, _to_reduced(X, full), w)
        return _to_full(Xr, full), rbasis, Xr, res
    Xf, res = _solve_fixed(sys, full, X, w)
    return Xf, full, Xf, res


def _stats(sys, basis, X, output, scale, n_samples=1024):
    """(max, mean, min) of an output times ``scale``, harmonics X in ``basis``."""
    y = hbm.time_samples(basis, X, n_samples) @ sys.output(output)
    return scale * y.max(), scale * (X[0] @ sys.output(output)), scale * y.min()


def _stability(sys, basis, X, w):
    R, J, _, aux = hbm.residual(sys, basis, X, w)
    ex = hill.floquet_exponents(sys, basis, w, J, aux[1])
    return hill.is_stable(ex, w, basis.eta), ex


def _same(sys, X1, X2, tol=SAME_TOL):
    return bool(np.max(np.abs((X1 - X2) / sys.x_scale[None, :])) < tol)


# ----------------------------------------------------------------------- one curve
class _Curve:
    """A connected curve: its legs (Branch objects) traced down and up from one start."""

    def __init__(self, start_index):
        self.start = start_index
        self.down, self.up = [], []
        self.joined = []          # start indices found to lie on this curve

    def legs(self):
        return list(reversed(self.down)) + self.up


def trace_curve(system_of, X0, p0, lo, hi, wbar, nmax, eta, max_legs=8, max_points=3000,
                param_name="p", **options):
    """One connected curve through the solution X0 at p0: (down legs, up legs).

    Each leg is a :class:`~geardyn.continuation.Branch`; a leg that turns back over its
    start value is continued from its last point towards the other end of [lo, hi], at
    most ``max_legs`` legs and ``max_points`` points per direction.
    """
    out = {}
    for name, first_end in (("up", hi), ("down", lo)):
        legs = []
        budget = int(max_points)
        X, p, target = X0, float(p0), first_end
        while p != target and len(legs) < max_legs and budget > 1:
            br = continue_parameter(system_of, p, target, wbar, X, nmax, eta,
                                    param_name=param_name, max_points=budget, **options)
            budget -= len(br)
            legs.append(br)
            if br.completed or not br.stop_reason.startswith(TURNED_BACK) or len(br) < 2:
                break
            X, p = br.harmonics(len(br) - 1), float(br.lam[-1])
            target = lo if target == hi else hi
        out[name] = legs
    return out["down"], out["up"]


def _curve_rows(c, output, scale, lam_scale):
    """Rows of one curve in curve order, its harmonics, and its refined folds."""
    rows, Xs, folds = [], [], []
    legs_down = list(reversed(c.down))
    order = []
    for k, br in enumerate(legs_down):
        idx = list(range(len(br) - 1, -1, -1))
        # leg j >= 1 starts where leg j-1 ended: reversed, that first point comes last
        # and duplicates the first row of the (reversed) inner leg
        if k < len(legs_down) - 1:
            idx = idx[:-1]
        order.append((f"down{len(legs_down) - 1 - k}", br, idx))
    for k, br in enumerate(c.up):
        idx = list(range(len(br)))
        if k > 0 or legs_down:
            idx = idx[1:]     # joint with the previous leg (or the start, shared with down)
        order.append((f"up{k}", br, idx))
    for label, br, idx in order:
        if not idx:
            continue
        st = br.stats(output) * scale
        fold = br.fold if br.fold else [False] * len(br)
        bif = br.bifurcation if br.bifurcation else [""] * len(br)
        row_of = {}
        for i in idx:
            row_of[i] = len(rows)
            rows.append(dict(p=float(br.lam[i]), max=st[i, 0], mean=st[i, 1], min=st[i, 2],
                             stable=None if br.stable[i] is None else bool(br.stable[i]),
                             fold=bool(fold[i]), leg=label,
                             newton_iterations=int(br.iterations[i]), bifurcation=bif[i]))
            Xs.append(br.harmonics(i))
        for f in fold_points(br, lam_scale, st):
            v = f.pop("vertex_point")
            if v not in row_of:
                v = f["point"] if f["point"] in row_of else f["point"] - 1
            if v not in row_of:
                continue
            f.update(leg=label, curve_row=row_of[v])
            folds.append(f)
    cols = ["p", "max", "mean", "min", "stable", "fold", "leg", "newton_iterations",
            "bifurcation"]
    X = np.array(Xs) if Xs else np.zeros((0, 1, 1))
    return pd.DataFrame(rows, columns=cols), X, folds


def fold_points(br, lam_scale, stats=None):
    """Folds of a Branch, the parameter refined by cubic Hermite interpolation.

    Between the points i-1, i whose tangents' p-components differ in sign (``br.fold``),
    with z = y / scales (x_scale per harmonic, ``lam_scale`` for p; the tracer's scaling),
    chord length L and unit tangents t: p(u) is the cubic with p(0) = p_{i-1},
    p(1) = p_i, p'(0) = t_{i-1,p} lam_scale L, p'(1) = t_{i,p} lam_scale L; the fold is
    at its root of p'(u) in [0, 1]. Returns dicts ``p`` (refined), ``vertex_p`` (the
    nearer vertex), ``point`` (i), ``vertex_point`` and, with ``stats`` (len x 3),
    ``max, mean, min`` interpolated linearly in u.
    """
    out = []
    fold = br.fold or []
    sx = np.concatenate([np.tile(br.system.x_scale, br.basis.H), [lam_scale]])
    for i, f in enumerate(fold):
        if not f or i == 0:
            continue
        z0 = np.concatenate([br.X[i - 1].reshape(-1), [br.lam[i - 1]]]) / sx
        z1 = np.concatenate([br.X[i].reshape(-1), [br.lam[i]]]) / sx
        L = float(np.linalg.norm(z1 - z0))
        p0, p1 = br.lam[i - 1], br.lam[i]
        m0, m1 = br.tangent[i - 1][-1] * lam_scale * L, br.tangent[i][-1] * lam_scale * L
        # p(u) = h00 p0 + h10 m0 + h01 p1 + h11 m1; dp/du = a u^2 + b u + c
        a = 6 * p0 + 3 * m0 - 6 * p1 + 3 * m1
        b = -6 * p0 - 4 * m0 + 6 * p1 - 2 * m1
        c = m0
        roots = np.roots([a, b, c]) if abs(a) > 1e-300 else np.array([-c / b])
        roots = [u.real for u in np.atleast_1d(roots)
                 if abs(u.imag) < 1e-12 and -0.01 <= u.real <= 1.01]
        if roots:
            u = min(roots, key=lambda v: abs(v - 0.5))
            p = (2 * u ** 3 - 3 * u ** 2 + 1) * p0 + (u ** 3 - 2 * u ** 2 + u) * m0 \
                + (-2 * u ** 3 + 3 * u ** 2) * p1 + (u ** 3 - u ** 2) * m1
        else:   # no interior extremum: the extreme vertex
            u = 0.0 if abs(m0) < abs(m1) else 1.0
            p = p0 if u == 0.0 else p1
        near0 = abs(p0 - p) < abs(p1 - p)
        d = dict(p=float(p), vertex_p=float(p0 if near0 else p1),
                 vertex_point=i - 1 if near0 else i, point=i)
        if stats is not None:
            s = (1 - u) * stats[i - 1] + u * stats[i]
            d.update(max=float(s[0]), mean=float(s[1]), min=float(s[2]))
        out.append(d)
    return out


def _curve_meta(c):
    """Legs of a curve with their stop reasons; complete = both directions reached their
    end of the range (or the curve closed onto itself)."""
    def leg(direction, k, br):
        return dict(direction=direction, leg=k, points=len(br), completed=br.completed,
                    stop_reason=br.stop_reason, seconds=round(br.seconds, 3),
                    corners=len(br.extra.get("corners", [])),
                    p_first=float(br.lam[0]) if len(br) else None,
                    p_last=float(br.lam[-1]) if len(br) else None)
    legs = [leg("down", k, br) for k, br in enumerate(c.down)]
    legs += [leg("up", k, br) for k, br in enumerate(c.up)]

    def failed(legs_):
        if not legs_:
            return False
        last = legs_[-1]
        return not (last.completed or last.stop_reason.startswith(LOOP))
    down_failed, up_failed = failed(c.down), failed(c.up)
    ends = [float(L[-1].lam[-1]) if L and len(L[-1]) else None for L in (c.down, c.up)]
    return dict(start=c.start, joined=list(c.joined), legs=legs,
                complete=not (down_failed or up_failed), down_failed=down_failed,
                up_failed=up_failed, ends=ends)


class _OnCurve:
    """Does a traced point (p, X) lie on a curve table? Geometry, then Newton at p.

    In scaled coordinates z = [X / x_scale, p / lam_scale] (the tracer's) the point of the
    curve's polyline nearest to z on each segment is a candidate when closer than
    ``prefilter``. At a fold or a grazing corner Newton at fixed p is singular or jumps
    between nearby sub-branches, so a candidate closer than ``geo_tol`` means "on the
    curve" directly: distinct solutions of the driveline at the nominal parameters differ
    by 0.46 ... 0.85 in this norm, two traces of one curve near a corner by < 0.006.
    Otherwise the candidate's harmonics are refined by Newton at exactly p, and the point
    is on the curve when the refined solution is within ``tol`` of X (the tracer
    converges to ~1e-6).
    """

    def __init__(self, system_of, wbar, bases, lam_scale, prefilter=0.5, tol=1e-4,
                 geo_tol=0.01):
        self.system_of, self.wbar, self.bases = system_of, wbar, bases
        self.lam_scale, self.prefilter, self.tol, self.geo_tol = lam_scale, prefilter, tol, geo_tol

    def __call__(self, p, X, ps, Xs):
        if len(ps) < 1:
            return False
        sys = self.system_of(p)
        xs = sys.x_scale[None, :]
        Z = np.column_stack([(Xs / xs).reshape(len(ps), -1), np.asarray(ps) / self.lam_scale])
        z = np.concatenate([(X / xs).reshape(-1), [p / self.lam_scale]])
        if len(ps) == 1:
            cand = [(float(np.linalg.norm(Z[0] - z)), 0, 0.0)]
        else:
            A, AB = Z[:-1], Z[1:] - Z[:-1]
            t = np.clip(np.einsum("ij,ij->i", z - A, AB) / np.maximum(
                np.einsum("ij,ij->i", AB, AB), 1e-300), 0.0, 1.0)
            d = np.linalg.norm(A + t[:, None] * AB - z, axis=1)
            cand = sorted((d[i], i, t[i]) for i in np.flatnonzero(d < self.prefilter))[:4]
        if cand and cand[0][0] < self.geo_tol:
            return True
        w = self.wbar * sys.omega_ref
        for _, i, t in cand:
            j = min(i + 1, len(ps) - 1)
            Xr, _, _, res = _solve_layout(sys, (1 - t) * Xs[i] + t * Xs[j], w, self.bases)
            if res.converged and np.max(np.abs(Xr - X) / xs) < self.tol:
                return True
        return False


def _merge_overlaps(tables, on):
    """Pieces of the curves without duplicated parts (see module docstring).

    Complete curves come first and are kept whole; an incomplete curve is checked point
    by point against the pieces kept so far: points lying on them are dropped (the same
    curve, traced from another start), the rest kept as contiguous pieces. A failed end
    lying on another curve marks the curve ``covered``.
    """
    for t in tables:
        m = t["meta"]
        m["covered"], m["merged_into"] = False, []
        ends = ([0] if m["down_failed"] else []) + ([len(t["df"]) - 1] if m["up_failed"] else [])
        if ends and len(t["df"]):
            m["covered"] = all(any(on(t["df"]["p"].iat[i], t["X"][i], o["df"]["p"].to_numpy(),
                                      o["X"]) for o in tables if o is not t) for i in ends)
    kept = []
    for t in sorted(tables, key=lambda t: (not t["meta"]["complete"], t["curve"])):
        n = len(t["df"])
        mask = np.zeros(n, bool)
        if not t["meta"]["complete"]:
            for pc in list(kept):
                ps, Xp = pc["df"]["p"].to_numpy(), pc["X"]
                hit = np.array([on(t["df"]["p"].iat[i], t["X"][i], ps, Xp) for i in range(n)],
                               dtype=bool)
                if hit.any() and pc["curve"] not in t["meta"]["merged_into"]:
                    t["meta"]["merged_into"].append(int(pc["curve"]))
                mask |= hit
        curve = t["meta"]["merged_into"][0] if t["meta"]["merged_into"] else t["curve"]
        i = 0
        while i < n:
            if mask[i]:
                i += 1
                continue
            j = i
            while j + 1 < n and not mask[j + 1]:
                j += 1
            fl = []
            for f in t["folds"]:
                if i <= f["curve_row"] <= j:
                    f = dict(f, piece_row=f["curve_row"] - i)
                    del f["curve_row"]
                    fl.append(f)
            kept.append(dict(curve=curve, df=t["df"].iloc[i:j + 1].reset_index(drop=True),
                             X=t["X"][i:j + 1], folds=fl))
            i = j + 1
    return kept


def _on_traced(curves, X, p0, sys0, w, bases):
    """Index of a traced curve through the solution X at p0 (Newton from its crossings)."""
    for cid, c in enumerate(curves):
        for br in c.legs():
            lam = np.asarray(br.lam)
            for i in range(len(lam) - 1):
                a, b = lam[i] - p0, lam[i + 1] - p0
                if a * b > 0 or (a == 0 and b == 0):
                    continue
                t = 0.0 if a == 0 else a / (a - b)
                Xg = (1 - t) * br.harmonics(i) + t * br.harmonics(i + 1)
                Xr, _, _, res = _solve_layout(sys0, Xg, w, bases)
                if res.converged and _same(sys0, Xr, X):
                    return cid
    return None


def parameter_diagram(system_of, starts, p0, p_start, p_end, wbar, nmax=6, eta=2,
                      output="d4", scale=1.0, max_legs=8, max_points=3000, param_name="p",
                      more_starts=(), **options):
    """Every solution curve through the ``starts`` at p0, over [p_start, p_end].

    ``system_of(p)`` builds the System at parameter p; ``starts``: harmonics (guesses are
    refined by Newton at p0; (nmax, eta) layout, the sub-harmonic-free one with
    2 (nmax // eta) + 1 rows, or fewer rows padded with zeros) of the
    solutions at p0 at the fixed frequency ``wbar`` (w / omega_ref); ``more_starts``:
    further (p, harmonics) pairs, used after them (e.g. the solutions at the range ends,
    to reach curve parts a failed trace left out). ``output`` is the
    System output whose (max, mean, min) times ``scale`` is tabulated; ``param_name``
    names p in the stop reasons. ``options`` go to the tracer; ``lam_scale`` defaults to
    0.01 max(|p_start|, |p_end|).

    Returns a DataFrame in curve order with ``p, max, mean, min, stable, fold, leg,
    newton_iterations, bifurcation, branch`` (piece id: one polyline) and ``curve``
    (connected-curve id), and ``attrs``: ``starts`` (each with its curve and note),
    ``curves`` (legs with stop reasons, complete/covered), ``complete``, ``stop_reasons``,
    ``folds`` (refined, :func:`fold_points`, with their ``row``), ``harmonics`` (rows x H x
    n, (nmax, eta) layout), ``lam_scale``.
    """
    _check_range(p_start, p_end, p0, names=("p_start", "p_end"))
    lo, hi = float(p_start), float(p_end)
    options = dict(options)
    options.setdefault("lam_scale", 0.01 * max(abs(lo), abs(hi)))
    lam_scale = options["lam_scale"]
    bases = _bases(nmax, eta)
    rbasis, full = bases
    sys0 = system_of(p0)

    start_info = []
    systems = {}
    for k, (p, X) in enumerate([(float(p0), X) for X in starts]
                               + [(float(p), X) for p, X in more_starts]):
        if not lo <= p <= hi:
            raise ValueError(f"more_starts: start value {p} lies outside [{lo}, {hi}]")
        sys_p = systems.setdefault(p, system_of(p))
        X = np.atleast_2d(np.asarray(X, float))
        if X.shape[1] != sys_p.n or X.shape[0] > full.H:
            raise ValueError(f"starts[{k}]: expected harmonics of shape (<= {full.H}, "
                             f"{sys_p.n}), got {X.shape}")
        if X.shape[0] == rbasis.H and full.H != rbasis.H:
            X = _to_full(X, full)          # the sub-harmonic-free layout
        elif X.shape[0] < full.H:
            X = np.vstack([X, np.zeros((full.H - X.shape[0], sys_p.n))])
        w_p = wbar * sys_p.omega_ref
        Xf, basis, Xb, res = _solve_layout(sys_p, X, w_p, bases)
        info = dict(index=k, p=p)
        if not res.converged:
            info.update(curve=None, note=f"Newton at the start failed: {res.reason}")
        elif any(o.get("X") is not None and o["p"] == p and _same(sys_p, Xf, o["X"])
                 for o in start_info):
            info.update(curve=None, note="duplicate of an earlier start")
        else:
            st, _ = _stability(sys_p, basis, Xb, w_p)
            mx, mean, mn = _stats(sys_p, basis, Xb, output, scale)
            info.update(max=float(mx), mean=float(mean), min=float(mn), stable=bool(st), X=Xf)
        start_info.append(info)

    curves = []
    for info in start_info:
        if info.get("X") is None:
            continue
        p, sys_p = info["p"], systems[info["p"]]
        on = _on_traced(curves, info["X"], p, sys_p, wbar * sys_p.omega_ref, bases)
        if on is not None:
            curves[on].joined.append(info["index"])
            info.update(curve=on, note="lies on a curve traced already")
            continue
        c = _Curve(info["index"])
        c.down, c.up = trace_curve(system_of, info["X"], p, lo, hi, wbar, nmax, eta,
                                   max_legs=max_legs, max_points=max_points,
                                   param_name=param_name, **options)
        curves.append(c)
        info.update(curve=len(curves) - 1, note="traced")

    tables = []
    for cid, c in enumerate(curves):
        d, X, f = _curve_rows(c, output, scale, lam_scale)
        tables.append(dict(curve=cid, df=d, X=X, folds=f, meta=_curve_meta(c)))
    pieces = _merge_overlaps(tables, _OnCurve(system_of, wbar, bases, lam_scale))
    # curve ids as they appear among the pieces: 0, 1, ...
    renum = {}
    for pc in pieces:
        renum.setdefault(pc["curve"], len(renum))
    for info in start_info:
        if info.get("curve") is not None:
            info["curve"] = renum.get(tables[info["curve"]]["meta"]["merged_into"][0]
                                      if tables[info["curve"]]["meta"]["merged_into"]
                                      else info["curve"])
    frames, harm, folds = [], [], []
    for bid, pc in enumerate(pieces):
        d = pc["df"].copy()
        d["branch"] = bid
        d["curve"] = renum[pc["curve"]]
        frames.append(d)
        harm.append(pc["X"])
        folds += [dict(f, branch=bid, curve=renum[pc["curve"]]) for f in pc["folds"]]
    if frames:
        df = pd.concat(frames, ignore_index=True)
    else:
        df = pd.DataFrame(columns=["p", "max", "mean", "min", "stable", "fold", "leg",
                                   "newton_iterations", "bifurcation", "branch", "curve"])
    first_row = {bid: int(np.flatnonzero((df["branch"] == bid).to_numpy())[0])
                 for bid in range(len(pieces))}
    for f in folds:
        f["row"] = first_row[f["branch"]] + f.pop("piece_row")
    metas = [t["meta"] for t in tables]
    for t, m in zip(tables, metas):
        m["curve"] = renum.get(m["merged_into"][0] if m["merged_into"] else t["curve"])
    df.attrs.update(
        starts=start_info, curves=metas,
        complete=bool(metas) and all(m["complete"] or m["covered"] for m in metas),
        stop_reasons=[f"curve {m['curve']} (start {m['start']}) {g['direction']} leg "
                      f"{g['leg']}: {g['stop_reason']}" for m in metas for g in m["legs"]],
        folds=folds, lam_scale=lam_scale, p_range=(lo, hi), p0=float(p0),
        harmonics=np.concatenate(harm) if harm else np.zeros((0, full.H, sys0.n)))
    return df


# -------------------------------------------------------------------- the driveline
def start_solutions(params: Parameters, wbar=0.9, nmax=6, eta=2, freq_range=(0.8, 1.05),
                    **options):
    """Every coexisting HBM solution at ``wbar`` for ``params`` (module docstring).

    Returns ``(starts, freq_branch)``: ``starts`` a list of dicts with ``X`` (harmonics in
    the (nmax, eta) layout), ``d4`` (max, mean, min in mm), ``stable``, ``crossing`` (the
    frequency-branch segment), sorted by d4 peak-to-peak; crossings whose Newton failed
    come last with ``X = None`` and ``failed`` (the reason).
    """
    sys = Driveline(params).system()
    fb = solve_and_continue(sys, freq_range[0], freq_range[1], nmax=nmax, eta=eta, **options)
    lam = np.asarray(fb.lam)
    w = wbar * sys.omega_ref
    ok, failed = [], []
    for i in range(len(lam) - 1):
        a, b = lam[i] - wbar, lam[i + 1] - wbar
        if not (a * b < 0 or a == 0):
            continue
        t = 0.0 if a == 0 else a / (a - b)
        X, res = _solve_fixed(sys, fb.basis, (1 - t) * fb.X[i] + t * fb.X[i + 1], w)
        if not res.converged:
            failed.append(dict(X=None, crossing=i, failed=res.reason))
            continue
        if any(_same(sys, s["Xb"], X) for s in ok):
            continue     # two crossings that refine to one solution (next to a fold)
        st, _ = _stability(sys, fb.basis, X, w)
        ok.append(dict(Xb=X, X=_to_full(X, fb.requested) if fb.reduced else X.copy(),
                       d4=_stats(sys, fb.basis, X, "d4", 1e3), stable=bool(st), crossing=i))
    ok.sort(key=lambda s: s["d4"][0] - s["d4"][2])
    return ok + failed, fb


def bifurcation(params: Parameters, parameter: str, ratio_start: float, ratio_end: float,
                wbar: float = 0.9, nmax: int = 6, eta: int = 2, freq_range=(0.8, 1.05),
                max_legs: int = 8, max_points: int = 3000, end_starts: bool = True,
                **options) -> pd.DataFrame:
    """Bifurcation diagram of delta_4 at fixed ``wbar`` against ``parameter``/nominal.

    ``parameter`` is one of ``PARAMETERS`` (T_Du, zeta, k_C4, I_f, I_ou); its nominal
    value is the one in ``params`` (the paper's: 7.2 N m, 0.013, 1838 N m/rad, 0.138 and
    5.23e-4 kg m^2). [ratio_start, ratio_end] must contain 1. ``freq_range``: the
    frequency branch on which the nominal solutions are found. ``end_starts``: also take
    the solutions at ratio_start and ratio_end (found the same way) as starts, after the
    nominal ones; a start lying on a curve traced already costs one Newton solve, one that
    does not (a part a failed trace missed, or a curve not reaching the nominal ratio) is
    traced. ``max_legs``/``max_points``: legs and points per curve and direction;
    ``options`` go to the tracer (``ds, ds_max, ds_min, lam_scale, tol, max_angle, ...``).

    Returns a DataFrame in curve order: ``ratio, d4_max, d4_mean, d4_min`` (mm),
    ``stable`` (Hill), ``regime``, ``branch`` (one polyline), ``curve`` (connected curve),
    ``fold`` (the tangent turns in ratio here), ``value`` (the parameter), ``leg``,
    ``newton_iterations``, ``bifurcation`` ("pd", "bp", "ns" or ""). ``df.attrs``:
    ``parameter, nominal, wbar, nmax, eta, ratio_range, b``, ``starts`` (ratio, crossing,
    d4 stats, stability, curve and note of each start), ``curves`` (legs with stop
    reasons; complete = left the range at both ends; covered = a failed end lies on
    another curve), ``complete`` (every curve complete or covered), ``stop_reasons``, ``folds`` (Hermite-refined ``ratio``),
    ``harmonics`` (rows x H x n, (nmax, eta) layout), ``frequency_branches`` (the
    frequency branches the starts came from, with stop reasons), ``params``, ``seconds``.
    """
    if not isinstance(params, Parameters):
        raise TypeError("params: expected geardyn.Parameters (see geardyn.paper_parameters())")
    _check_parameter(parameter)
    _check_range(ratio_start, ratio_end, 1.0)
    if ratio_start <= 0:
        raise ValueError(f"ratio_start: must be a positive ratio, got {ratio_start!r}")
    if not isinstance(wbar, (int, float, np.floating)) or not np.isfinite(wbar) or wbar <= 0:
        raise ValueError(f"wbar: must be a positive finite normalised frequency, got {wbar!r}")
    t0 = time.perf_counter()
    lo, hi = float(ratio_start), float(ratio_end)
    for name, r in (("ratio_start", lo), ("ratio_end", hi)):   # e.g. zeta must stay < 1
        try:
            parameters_at(params, parameter, r)
        except ValueError as exc:
            raise ValueError(f"{name}: {parameter} at ratio {r} is invalid: {exc}") from None
    starts, fb = start_solutions(params, wbar, nmax, eta, freq_range)
    origin = [(1.0, s) for s in starts]
    freq_branches = [dict(ratio=1.0, completed=fb.completed, stop_reason=fb.stop_reason,
                          points=len(fb), seconds=fb.seconds,
                          solutions=sum(s["X"] is not None for s in starts))]
    if end_starts:
        for r in sorted({lo, hi} - {1.0}):
            s_r, fb_r = start_solutions(parameters_at(params, parameter, r), wbar, nmax, eta,
                                        freq_range)
            origin += [(r, s) for s in s_r]
            freq_branches.append(dict(ratio=r, completed=fb_r.completed,
                                      stop_reason=fb_r.stop_reason, points=len(fb_r),
                                      seconds=fb_r.seconds,
                                      solutions=sum(s["X"] is not None for s in s_r)))
    ok = [(r, s) for r, s in origin if s["X"] is not None]
    d = parameter_diagram(system_of_ratio(params, parameter),
                          [s["X"] for r, s in ok if r == 1.0], 1.0, lo, hi, wbar, nmax, eta,
                          output="d4", scale=1e3, max_legs=max_legs, max_points=max_points,
                          param_name="ratio",
                          more_starts=[(r, s["X"]) for r, s in ok if r != 1.0], **options)
    nominal = nominal_value(params, parameter)
    df = pd.DataFrame({
        "ratio": d["p"].to_numpy(float), "d4_max": d["max"].to_numpy(float),
        "d4_mean": d["mean"].to_numpy(float), "d4_min": d["min"].to_numpy(float),
        "stable": d["stable"].to_numpy(bool),
        "regime": [classify_regime(v * 1e-3, params.b) for v in d["min"].to_numpy(float)],
        "branch": d["branch"].to_numpy(int), "curve": d["curve"].to_numpy(int),
        "fold": d["fold"].to_numpy(bool), "value": d["p"].to_numpy(float) * nominal,
        "leg": d["leg"].to_numpy(object),
        "newton_iterations": d["newton_iterations"].to_numpy(int),
        "bifurcation": d["bifurcation"].to_numpy(object)}, columns=list(COLUMNS))
    a = d.attrs
    start_info = []
    for (r, s), info in zip(ok, a["starts"]):
        info = {k: v for k, v in info.items() if k not in ("max", "mean", "min", "p")}
        info.update(ratio=r, crossing=s["crossing"], d4_max=float(s["d4"][0]),
                    d4_mean=float(s["d4"][1]), d4_min=float(s["d4"][2]))
        start_info.append(info)
    start_info += [dict(index=None, ratio=r, crossing=s["crossing"], curve=None,
                        note=f"Newton at wbar failed: {s['failed']}")
                   for r, s in origin if s["X"] is None]
    folds = [dict(ratio=f["p"], vertex_ratio=f["vertex_p"], row=f["row"], branch=f["branch"],
                  curve=f["curve"], d4_max=f["max"], d4_mean=f["mean"], d4_min=f["min"])
             for f in a["folds"]]
    df.attrs.update(
        parameter=parameter, nominal=nominal, wbar=float(wbar), nmax=int(nmax),
        eta=int(eta), ratio_range=(lo, hi), b=float(params.b), starts=start_info,
        curves=a["curves"], complete=a["complete"], stop_reasons=a["stop_reasons"],
        folds=folds, harmonics=a["harmonics"], lam_scale=a["lam_scale"],
        frequency_branches=freq_branches, params=params, seconds=time.perf_counter() - t0,
        options={k: v for k, v in options.items() if k != "progress"})
    return df


# ----------------------------------------------------------------------- read-outs
def _segments(df, x="ratio", y="d4_min"):
    """Per piece: (branch id, row labels, x, y, stable) arrays in curve order."""
    for bid, g in df.groupby("branch", sort=True):
        yield (bid, g.index.to_numpy(), g[x].to_numpy(float),
               g[y].to_numpy(float) if y in g else None, g["stable"].to_numpy(bool))


def solutions_at(df: pd.DataFrame, ratio: float) -> list:
    """The solutions of the diagram at ``ratio``: one per segment crossing it.

    Returns dicts with ``branch``, ``row`` (label of the segment's first row), ``t``
    (position on the segment), ``d4_max, d4_mean, d4_min`` (linear interpolation, mm),
    ``stable`` (both ends stable) and ``regime`` (of the interpolated d4_min). A vertex at
    exactly ``ratio`` counts once (for the segment that starts there, or the last point).
    """
    r = float(ratio)
    b = df.attrs.get("b")
    out = []
    for bid, g in df.groupby("branch", sort=True):
        x = g["ratio"].to_numpy(float)
        st = g[["d4_max", "d4_mean", "d4_min"]].to_numpy(float)
        stab = g["stable"].to_numpy(bool)
        idx = g.index.to_numpy()
        for i in range(len(x)):
            last = i == len(x) - 1
            if x[i] == r and (last or x[i + 1] != r):
                j, t = i, 0.0
            elif not last and (x[i] - r) * (x[i + 1] - r) < 0:
                j, t = i, (r - x[i]) / (x[i + 1] - x[i])
            else:
                continue
            k = min(j + 1, len(x) - 1)
            d = (1 - t) * st[j] + t * st[k]
            out.append(dict(branch=int(bid), row=idx[j], t=float(t), d4_max=float(d[0]),
                            d4_mean=float(d[1]), d4_min=float(d[2]),
                            stable=bool(stab[j] and (t == 0.0 or stab[k])),
                            regime=classify_regime(d[2] * 1e-3, b) if b else None))
    return out


def count_solutions(df: pd.DataFrame, ratio: float, stable_only: bool = False,
                    x: str = "ratio") -> int:
    """n(ratio): the number of curve segments crossing ``ratio`` (see module docstring),
    plus vertices exactly at ``ratio``; with ``stable_only`` only segments whose two ends
    (vertices that) are stable."""
    n = 0
    r = float(ratio)
    for _, _, xs, _, st in _segments(df, x, None):
        c = (xs[:-1] - r) * (xs[1:] - r) < 0
        v = xs == r                       # a vertex exactly at r counts once
        if stable_only:
            c &= st[:-1] & st[1:]
            v &= st
        n += int(c.sum()) + int(v.sum())
    return n


def _impact_intervals(df, limit_mm, stable_only=False):
    """Ratio intervals on which some solution has d4_min < limit (linear on segments)."""
    out = []
    for _, _, x, m, st in _segments(df):
        for i in range(len(x) - 1):
            if stable_only and not (st[i] and st[i + 1]):
                continue
            m0, m1 = m[i] - limit_mm, m[i + 1] - limit_mm
            if m0 >= 0 and m1 >= 0:
                continue
            if m0 < 0 and m1 < 0:
                u0, u1 = 0.0, 1.0
            else:
                u = m0 / (m0 - m1)
                u0, u1 = (0.0, u) if m0 < 0 else (u, 1.0)
            a, c = x[i] + u0 * (x[i + 1] - x[i]), x[i] + u1 * (x[i + 1] - x[i])
            out.append((min(a, c), max(a, c)))
        if len(x) == 1 and m[0] < limit_mm and (not stable_only or st[0]):
            out.append((x[0], x[0]))
    return out


def _threshold_from_probes(grid, ok, side):
    """Vertex beyond which every probe is ok: (value or None, status)."""
    if side == "below":
        grid, ok = grid[::-1], ok[::-1]
    if ok.all():
        return float(grid[0]), "whole range"
    if not ok[-1]:
        return None, "never"
    j = int(np.flatnonzero(~ok)[-1])
    return float(grid[j + 1]), "threshold"


def thresholds(df: pd.DataFrame, parameter: str | None = None, side: str | None = None) -> dict:
    """Gear-rattle thresholds of a :func:`bifurcation` diagram, beside the paper's.

    Definitions (on ``side`` "above": for ratios greater than the threshold; "below":
    smaller; default the side the paper's claim speaks about):

    * **no impact**: the ratio r_i beyond which no solution impacts, i.e. the supremum
      (infimum for "below") of the ratios where some curve, linearly interpolated between
      its points, has d4_min < b/2 - REGIME_TOL (regime "single" or "double"). Exact on
      the polyline (the boundary is interpolated on the segment where d4_min crosses).
    * **single solution**: the ratio r_s beyond which n(r) = 1, n(r) the number of curve
      segments crossing r (module docstring) at the midpoints between consecutive distinct
      vertex ratios; n changes only at vertices, so r_s is the vertex where n becomes 1 for
      good, replaced by the Hermite-refined fold ratio when that vertex is a fold (the
      folds meet, or the last fold leaves the range).

    Each is reported as ``ratio`` (float), or the status ``"whole range"`` (holds at every
    probe of the range) or ``"never"`` (fails at the range end; ratio None). The same two
    are also given over the stable solutions only (what a physical sweep can show).
    ``complete`` is False, with ``warnings``, when a curve did not leave the range at both
    ends (a count there may miss solutions).
    """
    parameter = parameter or df.attrs.get("parameter")
    _check_parameter(parameter)
    paper = PAPER_THRESHOLDS[parameter]
    side = side or paper["side"]
    if side not in ("above", "below"):
        raise ValueError(f"side: must be 'above' or 'below', got {side!r}")
    if df.empty:
        raise ValueError("df: the diagram has no points")
    b = df.attrs.get("b")
    if b is None:
        raise ValueError("df: attrs['b'] (backlash) missing; pass a bifurcation() table")
    lo, hi = df.attrs.get("ratio_range", (df["ratio"].min(), df["ratio"].max()))
    grid = np.unique(df["ratio"].to_numpy(float))
    grid = grid[(grid >= lo - 1e-12) & (grid <= hi + 1e-12)]
    probes = 0.5 * (grid[1:] + grid[:-1])
    limit = (0.5 * b - REGIME_TOL) * 1e3
    folds = df.attrs.get("folds", [])

    def single(stable_only):
        n = np.array([count_solutions(df, r, stable_only) for r in probes])
        val, status = _threshold_from_probes(grid, n == 1, side)
        fold = None
        if status == "threshold":
            near = [f for f in folds if abs(f["vertex_ratio"] - val) < 1e-12]
            if near:
                fold = near[0]
                val = fold["ratio"]
        return dict(ratio=val if status != "never" else None, status=status,
                    measured=val if status == "threshold" else status,
                    at_fold=fold is not None, counts=dict(min=int(n.min()), max=int(n.max())))

    def no_impact(stable_only):
        iv = _impact_intervals(df, limit, stable_only)
        if not iv:
            r, status = (lo if side == "above" else hi), "whole range"
        else:
            r = max(v[1] for v in iv) if side == "above" else min(v[0] for v in iv)
            end = hi if side == "above" else lo
            status = "never" if abs(r - end) < 1e-12 else "threshold"
        return dict(ratio=float(r) if status != "never" else None, status=status,
                    measured=float(r) if status == "threshold" else status)

    res = {"parameter": parameter, "side": side, "ratio_range": (float(lo), float(hi))}
    for key, fn in (("no_impact", no_impact), ("single_solution", single)):
        d = fn(False)
        d["paper"] = paper[key] if paper[key] is not None else "never"
        d["stable_only"] = fn(True)
        res[key] = d
    res["no_impact_beyond"] = res["no_impact"]["ratio"]
    res["single_solution_beyond"] = res["single_solution"]["ratio"]
    res["complete"] = bool(df.attrs.get("complete", True))
    res["warnings"] = []
    for i, m in enumerate(df.attrs.get("curves", [])):
        for direction in ("down", "up"):
            legs = [g for g in m["legs"] if g["direction"] == direction]
            if m[f"{direction}_failed"] and not m.get("covered"):
                res["warnings"].append(f"curve {i} {direction}: {legs[-1]['stop_reason']}")
    res["description"] = (
        f"{parameter}/{parameter}_n {'>' if side == 'above' else '<'} threshold: "
        f"no impact measured {_fmt(res['no_impact']['measured'])} (paper "
        f"{_fmt(res['no_impact']['paper'])}); single solution measured "
        f"{_fmt(res['single_solution']['measured'])} (paper "
        f"{_fmt(res['single_solution']['paper'])})"
        + ("" if res["complete"] else "; INCOMPLETE curves: " + "; ".join(res["warnings"])))
    return res


def _fmt(v):
    return f"{v:.4g}" if isinstance(v, float) else str(v)


# ------------------------------------------------------------------- time-domain check
def hbm_solutions_at(df: pd.DataFrame, ratio: float, params: Parameters | None = None) -> list:
    """The diagram's solutions at ``ratio``, each refined by Newton at exactly ``ratio``.

    Dicts with ``X`` (harmonics, (nmax, eta) layout), ``d4`` (max, mean, min, mm),
    ``stable`` (Hill at the refined solution), ``branch``, ``converged``; duplicates
    (one Newton solution reached from two crossings) removed; sorted by peak-to-peak.
    """
    params = params if params is not None else df.attrs["params"]
    parameter = df.attrs["parameter"]
    sys = Driveline(parameters_at(params, parameter, ratio)).system()
    w = df.attrs["wbar"] * sys.omega_ref
    bases = _bases(df.attrs["nmax"], df.attrs["eta"])
    H = df.attrs["harmonics"]
    pos = {lab: k for k, lab in enumerate(df.index)}
    out = []
    for s in solutions_at(df, ratio):
        i = pos[s["row"]]
        j = i + 1 if s["t"] > 0 else i
        Xf, basis, X, res = _solve_layout(sys, (1 - s["t"]) * H[i] + s["t"] * H[j], w, bases)
        if not res.converged:
            out.append(dict(branch=s["branch"], converged=False, reason=res.reason))
            continue
        if any(o["converged"] and _same(sys, o["X"], Xf, 1e-5) for o in out):
            continue
        st, _ = _stability(sys, basis, X, w)
        out.append(dict(branch=s["branch"], converged=True, X=Xf,
                        d4=_stats(sys, basis, X, "d4", 1e3), stable=bool(st),
                        state=hbm.start_state(basis, X, w)))
    ok = sorted((o for o in out if o["converged"]), key=lambda o: o["d4"][0] - o["d4"][2])
    return ok + [o for o in out if not o["converged"]]


def default_check_ratios(df: pd.DataFrame) -> tuple:
    """Three ratios: 5 % of the range in from each end, and the nominal 1."""
    lo, hi = df.attrs["ratio_range"]
    return (round(lo + 0.05 * (hi - lo), 6), 1.0, round(hi - 0.05 * (hi - lo), 6))


LAND_TOL_MM = 1e-3   # NS within 1 um (1 % of b/2) of an HBM solution has landed on it


def cross_check(df: pd.DataFrame, ratios=None, params: Parameters | None = None,
                land_tol_mm: float = LAND_TOL_MM, **ns_options) -> pd.DataFrame:
    """Time integration against the diagram at a few ratios (Section 5 cross-check).

    At each ratio r the diagram's solutions are refined by Newton at r
    (:func:`hbm_solutions_at`); the *low* and *high* starts are the stable ones with the
    smallest and the largest delta_4 peak-to-peak at r. Where fewer than two stable
    solutions coexist at r, the starts are the low and high stable solutions of the
    nominal parameters (states on the two branches before they merged), so the check is
    whether both end on the single solution. From each start state [x(0), x'(0)] the
    time integration (:func:`geardyn.simulate.steady_state`, options ``ns_options``) runs
    until it detects a steady state; the NS (max, mean, min) of delta_4 is compared with
    every stable HBM solution at r: ``nearest`` is the closest, ``deviation_mm`` = max over
    (max, mean, min) of |NS - HBM| for it, ``separation_mm`` the same distance to the
    next-nearest (NaN if none). ``landed`` = ``nearest`` only if the integration reached a
    steady state (``converged``) within ``land_tol_mm`` of it and closer than half the
    separation, else None: a motion that does not settle, or settles on an orbit the HBM
    does not have, has landed on no HBM solution. ``expected``: the HBM solution the start was
    taken from when it lies at r. Labels: "low", "middle1", ..., "high" by peak-to-peak
    among the stable HBM solutions at r ("only" for one).
    Rows: ratio, start, start_from (ratio of the start state), n_solutions, n_stable,
    ns_d4_max/mean/min, hbm_d4_max/mean/min (nearest), nearest, landed, expected,
    deviation_mm, separation_mm, ns_regime, converged, multiplicity, periods, message,
    seconds.
    """
    from .simulate import steady_state
    params = params if params is not None else df.attrs["params"]
    parameter = df.attrs["parameter"]
    ratios = default_check_ratios(df) if ratios is None else tuple(float(r) for r in ratios)
    lo, hi = df.attrs["ratio_range"]
    for r in ratios:
        if not lo <= r <= hi:
            raise ValueError(f"ratios: {r} lies outside the diagram's range [{lo}, {hi}]")
    nominal = sorted((s for s in df.attrs["starts"] if s.get("stable")),
                     key=lambda s: s["d4_max"] - s["d4_min"])
    full = _bases(df.attrs["nmax"], df.attrs["eta"])[1]
    rows = []
    for r in ratios:
        p_r = parameters_at(params, parameter, r)
        w = df.attrs["wbar"] * p_r.omega_n
        sols = hbm_solutions_at(df, r, params)
        stable = [s for s in sols if s.get("converged") and s["stable"]]
        labels = {id(s): lab for s, lab in zip(stable, _labels(len(stable)))}
        if len(stable) >= 2:
            starts = [("low", r, stable[0]["state"], labels[id(stable[0])]),
                      ("high", r, stable[-1]["state"], labels[id(stable[-1])])]
        else:
            starts = [(lab, 1.0, hbm.start_state(full, s["X"], w), None)
                      for lab, s in zip(("low", "high"), (nominal[0], nominal[-1]))] \
                if nominal else []
            if len(nominal) == 1:
                starts = starts[:1]
        for name, r_from, y0, expected in starts:
            t0 = time.perf_counter()
            res = steady_state(p_r, df.attrs["wbar"], x0=y0, **ns_options)
            ns = np.array([res["d4_max"], res["d4_mean"], res["d4_min"]])
            dev = [float(np.max(np.abs(ns - np.asarray(s["d4"])))) for s in stable]
            order = np.argsort(dev) if dev else []
            near = stable[order[0]] if dev else None
            close = bool(dev) and dev[order[0]] <= land_tol_mm and (
                len(dev) < 2 or dev[order[0]] < 0.5 * dev[order[1]])
            land = near if (res["converged"] and close) else None
            rows.append(dict(
                ratio=r, start=name, start_from=r_from, n_solutions=len(sols),
                n_stable=len(stable), ns_d4_max=ns[0], ns_d4_mean=ns[1], ns_d4_min=ns[2],
                hbm_d4_max=near["d4"][0] if near else np.nan,
                hbm_d4_mean=near["d4"][1] if near else np.nan,
                hbm_d4_min=near["d4"][2] if near else np.nan,
                nearest=labels[id(near)] if near else None,
                landed=labels[id(land)] if land else None, expected=expected,
                deviation_mm=dev[order[0]] if dev else np.nan,
                separation_mm=dev[order[1]] if len(dev) > 1 else np.nan,
                ns_regime=res["regime"], converged=bool(res["converged"]),
                multiplicity=int(res["multiplicity"]), periods=int(res["periods"]),
                message=res["message"], seconds=time.perf_counter() - t0))
    out = pd.DataFrame(rows)
    out.attrs.update(parameter=parameter, wbar=df.attrs["wbar"], ns_options=dict(ns_options),
                     land_tol_mm=land_tol_mm)
    return out


def ns_impact_scan(df: pd.DataFrame, ratios=None, n: int = 8, side: str | None = None,
                   params: Parameters | None = None, **ns_options) -> pd.DataFrame:
    """Impact regime of the time integration started on the high branch, over ratios.

    At each ratio NS starts from the high-branch state (:func:`cross_check`'s "high"
    start: the stable HBM solution of largest delta_4 peak-to-peak there, or the nominal
    one where the branches have merged) and its regime over the recorded periods is
    reported, settled or not. Default ratios: ``n`` evenly spaced from the nominal 1 (not
    included) to the range end on ``side`` (default: the paper's claim side). The NS
    no-impact threshold is bracketed in ``attrs["bracket"]``: (last scanned ratio where NS
    impacts, next scanned ratio) on that side, (None, first) when NS impacts nowhere, and
    (last, None) when it still impacts at the end.
    """
    parameter = df.attrs["parameter"]
    side = side or PAPER_THRESHOLDS[parameter]["side"]
    if side not in ("above", "below"):
        raise ValueError(f"side: must be 'above' or 'below', got {side!r}")
    lo, hi = df.attrs["ratio_range"]
    if ratios is None:
        end = hi if side == "above" else lo
        ratios = np.linspace(1.0, end, int(n) + 1)[1:]
    ratios = sorted((float(r) for r in ratios), reverse=(side == "below"))
    cc = cross_check(df, ratios=ratios, params=params, **ns_options)
    high = cc[cc["start"] == "high"] if (cc["start"] == "high").any() else cc
    high = high.drop_duplicates("ratio", keep="last").reset_index(drop=True)
    imp = (high["ns_regime"] != "none").to_numpy()
    r = high["ratio"].to_numpy(float)
    if not imp.any():
        bracket = (None, float(r[0]))
    elif imp[-1]:
        bracket = (float(r[np.flatnonzero(imp)[-1]]), None)
    else:
        j = int(np.flatnonzero(imp)[-1])
        bracket = (float(r[j]), float(r[j + 1]))
    high.attrs.update(side=side, bracket=bracket, parameter=parameter,
                      paper=PAPER_THRESHOLDS[parameter]["no_impact"])
    return high


def _labels(n):
    if n == 1:
        return ["only"]
    return ["low"] + [f"middle{k}" for k in range(1, n - 1)] + ["high"] if n > 1 else []
