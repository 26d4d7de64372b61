"""Solution curves of an HBM system in a model parameter at a fixed frequency.

Generic in the System: ``system_of(p)`` builds the System at the parameter value p, and
the HBM equations R(X; p) = 0 of :mod:`geardyn.engine.hbm` are continued in p by
pseudo-arclength (:func:`geardyn.engine.continuation.continue_parameter`), so that
S-shaped curves are traced through their folds with their unstable middle parts.
Stability is the verdict of the ``stability`` option (:mod:`geardyn.engine.stability`,
default Floquet's); every isolated solution is the
fixed-frequency solve :func:`geardyn.engine.newton.solve_fixed`.

Curves (:func:`parameter_diagram`): from each start not lying on a curve traced already,
the curve is followed both ways (:func:`trace_curve`). The tracer ends a leg when the
curve turns back over the leg's own start value (``"branch turned back out of the
range"``); the leg is then restarted from its last point towards the other end, so one
curve is followed through any number of folds until it leaves [p_start, p_end] at both
ends, closes onto itself, or the tracer fails (stop reason kept). A start is on a traced
curve when Newton at p0 from that curve's crossing of p0 reproduces it (to ``SAME_TOL``);
it is then not traced again. A curve whose trace failed may still overlap a curve traced
from another start: its points lying on a kept curve (:class:`_OnCurve`) are dropped, the
rest kept as pieces; its failed end is *covered* when it lies on another curve.

Each piece (``branch``) is a polyline in the parameter, rows in order; folds are refined
by cubic Hermite interpolation (:func:`fold_points`).
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from . import hbm
from . import stability as _stability
from .continuation import continue_parameter
from .newton import solve_fixed
from .result import Result, frame

SAME_TOL = 1e-6      # two Newton solutions are one when max |dX / x_scale| < SAME_TOL
TURNED_BACK = "branch turned back out of the range"
LOOP = "the branch closes onto itself"
CURVE_COLUMNS = ("p", "max", "mean", "min", "stable", "fold", "leg", "newton_iterations",
                 "bifurcation", "branch", "curve")


@dataclasses.dataclass(eq=False, repr=False)
class Curves(Result):
    """The curves of :func:`parameter_diagram`: rows ``p, max, mean, min, stable, fold,
    leg, newton_iterations, bifurcation, branch`` (piece: one polyline), ``curve``
    (connected curve), in curve order."""

    starts: list = dataclasses.field(default_factory=list)
    """Per start: ``index, p, curve, note`` and, refined, ``max, mean, min, stable, X``."""
    curves: list = dataclasses.field(default_factory=list)
    """Per connected curve: ``start, joined, legs`` (each leg ``direction, leg, points,
    completed, stop_reason, seconds, corners, p_first, p_last``), ``complete,
    down_failed, up_failed, ends, covered, merged_into, curve``."""
    completed: bool = False
    """Every curve complete (left the range at both ends) or covered (a failed end lies
    on another curve)."""
    stop_reasons: list = dataclasses.field(default_factory=list)
    """One line per leg: curve, start, direction, leg and its stop reason."""
    folds: list = dataclasses.field(default_factory=list)
    """Hermite-refined folds: ``p, vertex_p, point, max, mean, min, leg, branch, curve,
    row``."""
    harmonics: np.ndarray | None = None
    """rows x H x n, the (nmax, eta) layout."""
    lam_scale: float = 1.0
    p_range: tuple = (0.0, 0.0)
    p0: float = 0.0


def check_range(p_start, p_end, p0, names=("p_start", "p_end")):
    """[p_start, p_end] is a finite increasing range containing p0 (messages name ``names``)."""
    for name, v in zip(names, (p_start, p_end)):
        if not isinstance(v, (int, float, np.floating, np.integer)) or isinstance(v, bool) \
                or not np.isfinite(v):
            raise ValueError(f"{name}: must be a finite number, got {v!r}")
    if not p_start < p_end:
        raise ValueError(f"{names[1]}: must exceed {names[0]} ({p_start!r}), got {p_end!r}")
    if not p_start <= p0 <= p_end:
        raise ValueError(f"{names[0]}, {names[1]}: the range [{p_start}, {p_end}] must contain "
                         f"the start value {p0} (the diagram starts from the solutions there)")


# ---------------------------------------------------------------- HBM at a fixed (w, p)
def bases(nmax, eta, nt=None):
    """(reduced, full): the sub-harmonic-free (eta = 1) basis the engine uses for
    T-periodic solutions, and the requested (nmax, eta) basis (``nt`` samples per
    excitation period in both, the tracer's rule: :class:`geardyn.engine.hbm.HarmonicBasis`)."""
    full = hbm.HarmonicBasis(nmax, eta, nt)
    return full.reduced(), full


def solve_layout(sys, X, wbar, bases_):
    """Newton at w_bar from X ((nmax, eta) layout), in the reduced basis when X has no
    sub-harmonics: (X full layout, basis used, X in that basis, NewtonResult)."""
    rbasis, full = bases_
    if hbm.is_T_periodic(X, full):
        res = solve_fixed(sys, rbasis, hbm.to_reduced(X, full), wbar)
        Xr = res.y.reshape(rbasis.H, sys.n)
        return hbm.to_full(Xr, full), rbasis, Xr, res
    res = solve_fixed(sys, full, X, wbar)
    Xf = res.y.reshape(full.H, sys.n)
    return Xf, full, Xf, res


def output_stats(sys, basis, X, output, scale, n_samples=1024):
    """(max, mean, min) of an output times ``scale``, harmonics X in ``basis``."""
    y = hbm.time_samples(basis, X, n_samples) @ sys.output(output)
    return scale * y.max(), scale * (X[0] @ sys.output(output)), scale * y.min()


def is_stable(sys, basis, X, w, stability=True):
    """Stability of the HBM solution X at w (rad/s) by the verdict ``stability``
    (:func:`geardyn.engine.stability.choose`): (stable, exponents)."""
    v = _stability.choose(stability)
    R, J, _, aux = hbm.residual(sys, basis, X, w)
    ex = v.exponents(sys, basis, w, X, J, aux[1])
    return v.is_stable(ex, w, basis.eta), ex


def same(sys, X1, X2, tol=SAME_TOL):
    """Two solutions are one: max |dX / x_scale| < tol."""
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
                param_name="p", nt=None, **options):
    """One connected curve through the solution X0 at p0: (down legs, up legs).

    Each leg is a :class:`~geardyn.engine.continuation.Branch`; a leg that turns back over its
    start value is continued from its last point towards the other end of [lo, hi], at
    most ``max_legs`` legs and ``max_points`` points per direction.
    """
    out = {}
    for name, first_end in (("up", hi), ("down", lo)):
        legs = []
        budget = int(max_points)
        X, p, target = X0, float(p0), first_end
        while p != target and len(legs) < max_legs and budget > 1:
            br = continue_parameter(system_of, p, target, wbar, X, nmax, eta, nt=nt,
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
                    corners=len(br.corners),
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

    def __init__(self, system_of, wbar, bases_, lam_scale, prefilter=0.5, tol=1e-4,
                 geo_tol=0.01):
        self.system_of, self.wbar, self.bases = system_of, wbar, bases_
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
        for _, i, t in cand:
            j = min(i + 1, len(ps) - 1)
            Xr, _, _, res = solve_layout(sys, (1 - t) * Xs[i] + t * Xs[j], self.wbar, self.bases)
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


def _on_traced(curves, X, p0, sys0, wbar, bases_):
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
                Xr, _, _, res = solve_layout(sys0, Xg, wbar, bases_)
                if res.converged and same(sys0, Xr, X):
                    return cid
    return None


# --------------------------------------------------------------------------- the diagram
def parameter_diagram(system_of, starts, p0, p_start, p_end, wbar, nmax=6, eta=2,
                      *, output, scale=1.0, max_legs=8, max_points=3000, param_name="p",
                      more_starts=(), nt=None, **options):
    """Every solution curve through the ``starts`` at p0, over [p_start, p_end].

    ``system_of(p)`` builds the System at parameter p; ``starts``: harmonics (guesses are
    refined by Newton at p0; (nmax, eta) layout, the sub-harmonic-free one with
    2 nmax + 1 rows, or fewer rows padded with zeros) of the
    solutions at p0 at the fixed frequency ``wbar`` (w / omega_ref); ``more_starts``:
    further (p, harmonics) pairs, used after them (e.g. the solutions at the range ends,
    to reach curve parts a failed trace left out). ``output`` is the
    System output whose (max, mean, min) times ``scale`` is tabulated; ``param_name``
    names p in the stop reasons. ``options`` go to the tracer
    (:class:`~geardyn.engine.continuation.TraceOptions`); ``lam_scale`` defaults to
    0.01 max(|p_start|, |p_end|).

    Four steps: refine the starts (:func:`_refine_starts`), trace a curve from each start
    not on a traced one (:func:`_trace_curves`), tabulate the curves and drop the parts
    traced twice (:func:`_merge_overlaps`), join the pieces (:func:`_join_pieces`).

    Returns a :class:`Curves`, rows in curve order: ``p, max, mean, min, stable, fold,
    leg, newton_iterations, bifurcation, branch`` (piece id: one polyline) and ``curve``
    (connected-curve id).
    """
    check_range(p_start, p_end, p0, names=("p_start", "p_end"))
    lo, hi = float(p_start), float(p_end)
    options = dict(options)
    options.setdefault("lam_scale", 0.01 * max(abs(lo), abs(hi)))
    lam_scale = options["lam_scale"]
    bases_ = bases(nmax, eta, nt)
    start_info, systems = _refine_starts(system_of, starts, more_starts, p0, lo, hi, wbar,
                                         bases_, output, scale,
                                         options.get("stability", True))
    curves = _trace_curves(start_info, systems, system_of, lo, hi, wbar, nmax, eta, bases_,
                           max_legs, max_points, param_name, dict(options, nt=nt))
    tables = []
    for cid, c in enumerate(curves):
        d, X, f = _curve_rows(c, output, scale, lam_scale)
        tables.append(dict(curve=cid, df=d, X=X, folds=f, meta=_curve_meta(c)))
    pieces = _merge_overlaps(tables, _OnCurve(system_of, wbar, bases_, lam_scale))
    return _join_pieces(pieces, tables, start_info, bases_[1].H, system_of(p0).n,
                        lam_scale=lam_scale, p_range=(lo, hi), p0=float(p0))


def _refine_starts(system_of, starts, more_starts, p0, lo, hi, wbar, bases_, output, scale,
                   stability=True):
    """Every start refined by Newton at its p: (start_info, systems by p); duplicates and
    failed starts are noted, not dropped."""
    rbasis, full = bases_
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
            X = hbm.to_full(X, full)          # the sub-harmonic-free layout
        elif X.shape[0] < full.H:
            X = np.vstack([X, np.zeros((full.H - X.shape[0], sys_p.n))])
        Xf, basis, Xb, res = solve_layout(sys_p, X, wbar, bases_)
        info = dict(index=k, p=p)
        if not res.converged:
            info.update(curve=None, note=f"Newton at the start failed: {res.reason}")
        elif any(o.get("X") is not None and o["p"] == p and same(sys_p, Xf, o["X"])
                 for o in start_info):
            info.update(curve=None, note="duplicate of an earlier start")
        else:
            st, _ = is_stable(sys_p, basis, Xb, wbar * sys_p.omega_ref, stability)
            mx, mean, mn = output_stats(sys_p, basis, Xb, output, scale)
            info.update(max=float(mx), mean=float(mean), min=float(mn), stable=bool(st), X=Xf)
        start_info.append(info)
    return start_info, systems


def _trace_curves(start_info, systems, system_of, lo, hi, wbar, nmax, eta, bases_,
                  max_legs, max_points, param_name, options):
    """One :class:`_Curve` per start that does not lie on a curve traced already."""
    curves = []
    for info in start_info:
        if info.get("X") is None:
            continue
        p, sys_p = info["p"], systems[info["p"]]
        on = _on_traced(curves, info["X"], p, sys_p, wbar, bases_)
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
    return curves


def _join_pieces(pieces, tables, start_info, H, n, **fields):
    """The pieces as one :class:`Curves` in curve order (module docstring), ``fields``
    its scale and range; curve ids renumbered 0, 1, ... as they appear among the
    pieces."""
    def merged(cid):
        into = tables[cid]["meta"]["merged_into"]
        return into[0] if into else cid
    renum = {}
    for pc in pieces:
        renum.setdefault(pc["curve"], len(renum))
    for info in start_info:
        if info.get("curve") is not None:
            info["curve"] = renum.get(merged(info["curve"]))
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
        df = pd.DataFrame(columns=list(CURVE_COLUMNS))
    first_row = {bid: int(np.flatnonzero((df["branch"] == bid).to_numpy())[0])
                 for bid in range(len(pieces))}
    for f in folds:
        f["row"] = first_row[f["branch"]] + f.pop("piece_row")
    metas = [t["meta"] for t in tables]
    for t, m in zip(tables, metas):
        m["curve"] = renum.get(merged(t["curve"]))
    return Curves(
        df, starts=start_info, curves=metas,
        completed=bool(metas) and all(m["complete"] or m["covered"] for m in metas),
        stop_reasons=[f"curve {m['curve']} (start {m['start']}) {g['direction']} leg "
                      f"{g['leg']}: {g['stop_reason']}" for m in metas for g in m["legs"]],
        folds=folds, harmonics=np.concatenate(harm) if harm else np.zeros((0, H, n)),
        **fields)


# ----------------------------------------------------------------------------- read-outs
def polylines(df, x="p", y=None):
    """Per piece of a curve table (a :class:`Curves`, a diagram or their frame): (branch
    id, row labels, x, y or None, stable) arrays in curve order."""
    for bid, g in frame(df).groupby("branch", sort=True):
        yield (bid, g.index.to_numpy(), g[x].to_numpy(float),
               g[y].to_numpy(float) if y in g else None, g["stable"].to_numpy(bool))


def count_solutions(df: pd.DataFrame, ratio: float, stable_only: bool = False,
                    x: str = "ratio") -> int:
    """n(ratio): the number of segments of the curve table's pieces (column ``branch``,
    rows in curve order, parameter column ``x``) crossing ``ratio``, plus vertices exactly
    at ``ratio``; with ``stable_only`` only segments whose two ends (vertices that) are
    stable."""
    n = 0
    r = float(ratio)
    for _, _, xs, _, st in polylines(df, x, None):
        c = (xs[:-1] - r) * (xs[1:] - r) < 0
        v = xs == r                       # a vertex exactly at r counts once
        if stable_only:
            c &= st[:-1] & st[1:]
            v &= st
        n += int(c.sum()) + int(v.sum())
    return n
