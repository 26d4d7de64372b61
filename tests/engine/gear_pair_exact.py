"""Exact periodic orbits of the single-mesh spur gear pair with backlash (test oracle).

The system is the classic dimensionless gear pair of Kahraman & Singh (1990), "Non-linear
dynamics of a spur gear pair", J. Sound Vib. 142(1):49-75,

    x'' + 2 zeta x' + f(x) = F_m + F_a cos(Omega t),
    f(x) = x - 1 (x > 1),   0 (|x| <= 1),   x + 1 (x < -1),

the dynamic transmission error x with the backlash normalised to 2b = 2. f is piecewise
linear, so between two contact switches (x crossing +-1) the motion solves one of three
linear ODEs y' = A_r y + g_r(t), y = [x, x'], region r in {+1 (drive flank), 0 (dead
zone, no contact), -1 (back flank)}:

    A_r = [[0, 1], [-k_r, -2 zeta]],  g_r = [0, c_r + F_a cos(Omega t)],
    k_{+-1} = 1, c_{+-1} = F_m +- 1;   k_0 = 0, c_0 = F_m.

Each segment is solved in closed form (:func:`propagate`): y(t) = y_p(t) + e^{A_r (t -
t0)} (y(t0) - y_p(t0)) with the particular solution y_p of the constant and the harmonic
load, and the 2x2 exponential written out (:func:`transition`): in contact (k = 1, zeta < 1)
e^{A t} = e^{-zeta t} [cos(w_d t) I + sin(w_d t)/w_d (A + zeta I)], w_d = sqrt(1 - zeta^2);
in the dead zone the stiffness is zero, the homogeneous solutions are 1 and e^{-2 zeta t},
e^{A t} = [[1, (1 - e^{-2 zeta t}) / (2 zeta)], [0, e^{-2 zeta t}]], and the constant load
F_m gives the drift x_p = F_m t / (2 zeta) (exact, no stiffness to balance it).

A period-1 orbit with a given switching sequence (regions r_0, r_1, ..., r_k = r_0 over
one period T = 2 pi / Omega, switches at 0 < t_1 < ... < t_k < T) is then the root of
k + 2 equations in the k + 2 unknowns (x(0), x'(0), t_1, ..., t_k):

    x(t_i) = +-1 (the boundary between r_{i-1} and r_i),    y(T) = y(0),

the state carried from switch to switch by the closed-form segments (:func:`orbit_residual`).
They are solved by scipy.optimize.root (hybrid Powell, xtol 1e-14) and polished by Newton
steps. The start - the state and the switching sequence - comes from a long solve_ivp
(DOP853, rtol 1e-9 through the transient, then one period at rtol 1e-12 with events at
x = +-1: :func:`settle`); the numbers of the oracle come from the closed-form segments
only.

Floquet multipliers. The variational equation along the orbit is Phi' = Df(t, y(t)) Phi
with Df = A_r on each segment, so between switches Phi advances by e^{A_r (t_{i+1} - t_i)}.
At a switch the flow map picks up the saltation matrix (Aizerman & Gantmacher; Leine &
Nijmeijer 2004)

    S = I + (F_+ - F_-) n^T / (n^T F_-),   n = [1, 0] the normal of the surface x = +-1,

where F_-, F_+ are the vector fields just before and after the switch at the switching
point; its second term carries the shift of the switching time that a perturbation of the
state causes (the perturbed orbit spends that time under the other field). Here
F(t, y) = [x', -2 zeta x' - f(x) + F_m + F_a cos(Omega t)] and f is continuous (f(+-1) = 0
from both sides: the kink is in f', not in f), so F_+ = F_- and S = I - for a
transversal crossing (n^T F_- = x'(t_i) != 0, checked by :meth:`Orbit.check`; a grazing
switch would make the flow map non-differentiable). Hence the monodromy matrix is exactly
the product of the segments' state-transition matrices,

    Phi(T) = e^{A_{r_k} (T - t_k)} ... e^{A_{r_1} (t_2 - t_1)} e^{A_{r_0} t_1},

and det Phi(T) = e^{-2 zeta T} (Liouville: trace A_r = -2 zeta in every region).

Everything an oracle should be checked for is here (:meth:`Orbit.check`): the residual of
the matching equations, the closed-form segments against solve_ivp (DOP853, rtol = atol =
1e-12), transversal switches, and each segment on its declared side of the kinks between
its ends (no missed grazing: the extrema of x inside a segment, located on the closed
form, must not cross +-1).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.optimize
from scipy.integrate import solve_ivp

REGIONS = (1, 0, -1)


@dataclasses.dataclass(frozen=True)
class GearPair:
    """x'' + 2 zeta x' + f(x) = F_m + F_a cos(Omega t) (module docstring)."""
    zeta: float
    Fm: float
    Fa: float
    Omega: float

    @property
    def T(self) -> float:
        return 2 * math.pi / self.Omega

    def stiffness(self, r) -> float:
        return 0.0 if r == 0 else 1.0

    def load(self, r) -> float:
        """The constant load c_r of region r: F_m + r (f(x) = x - r in contact)."""
        return self.Fm + r

    def matrix(self, r) -> np.ndarray:
        return np.array([[0.0, 1.0], [-self.stiffness(r), -2.0 * self.zeta]])

    def f(self, x):
        x = np.asarray(x, dtype=float)
        return np.where(x > 1, x - 1, np.where(x < -1, x + 1, 0.0))

    def rhs(self, t, y):
        x, v = y
        fx = x - 1.0 if x > 1.0 else (x + 1.0 if x < -1.0 else 0.0)
        return [v, -2.0 * self.zeta * v - fx + self.Fm + self.Fa * math.cos(self.Omega * t)]


def region_of(x) -> int:
    return 1 if x > 1 else (-1 if x < -1 else 0)


def boundary(r_from, r_to) -> float:
    """The kink between two adjacent regions: +1 between drive flank and dead zone, -1
    between dead zone and back flank."""
    pair = {r_from, r_to}
    if pair == {1, 0}:
        return 1.0
    if pair == {0, -1}:
        return -1.0
    raise ValueError(f"regions {r_from} -> {r_to} are not adjacent")


# ------------------------------------------------------------------ closed-form segments
def transition(sys: GearPair, r, t):
    """e^{A_r t} in closed form (module docstring); t scalar or array -> (..., 2, 2)."""
    t = np.asarray(t, dtype=float)
    z = sys.zeta
    out = np.empty(t.shape + (2, 2))
    if r == 0:
        e = np.exp(-2 * z * t)
        out[..., 0, 0] = 1.0
        out[..., 0, 1] = -np.expm1(-2 * z * t) / (2 * z)
        out[..., 1, 0] = 0.0
        out[..., 1, 1] = e
        return out
    if not z < 1:
        raise ValueError("zeta: the closed form is written for an underdamped contact")
    wd = math.sqrt(1 - z * z)
    e = np.exp(-z * t)
    c = np.cos(wd * t)
    s = np.sin(wd * t) / wd
    # A + zeta I = [[zeta, 1], [-1, -zeta]]
    out[..., 0, 0] = e * (c + z * s)
    out[..., 0, 1] = e * s
    out[..., 1, 0] = -e * s
    out[..., 1, 1] = e * (c - z * s)
    return out


def particular(sys: GearPair, r, t):
    """A particular solution [x_p, x_p'] of region r at times t: (..., 2)."""
    t = np.asarray(t, dtype=float)
    k, c, z, W = sys.stiffness(r), sys.load(r), sys.zeta, sys.Omega
    X = sys.Fa / (k - W * W + 2j * z * W)               # x = Re(X e^{i W t})
    ph = np.exp(1j * W * t)
    x = (X * ph).real
    v = (1j * W * X * ph).real
    if k == 0:
        x = x + c * t / (2 * z)                          # x'' + 2 zeta x' = c: drift
        v = v + c / (2 * z)
    else:
        x = x + c / k
    return np.stack([x, v], axis=-1)


def propagate(sys: GearPair, r, t0, y0, t):
    """The state of region r's linear solution through (t0, y0) at times t (scalar or
    array): y_p(t) + e^{A_r (t - t0)} (y0 - y_p(t0))."""
    d = np.asarray(y0, dtype=float) - particular(sys, r, t0)
    P = transition(sys, r, np.asarray(t, dtype=float) - t0)
    return particular(sys, r, t) + P @ d


# ---------------------------------------------------------------------- the orbit equations
def _segments(regions, times, T):
    """(region, t_start, t_end) of each segment; ``times`` the k switching times."""
    edges = np.concatenate([[0.0], times, [T]])
    return [(regions[i], edges[i], edges[i + 1]) for i in range(len(regions))]


def orbit_residual(sys: GearPair, regions, z):
    """The k + 2 matching equations at z = (x(0), x'(0), t_1 ... t_k) (module docstring);
    ``regions`` = (r_0, ..., r_k), r_k = r_0."""
    y0 = np.asarray(z[:2], dtype=float)
    times = np.asarray(z[2:], dtype=float)
    y = y0
    res = []
    segs = _segments(regions, times, sys.T)
    for i, (r, a, b) in enumerate(segs):
        y = propagate(sys, r, a, y, b)
        if i < len(segs) - 1:
            res.append(y[0] - boundary(r, segs[i + 1][0]))
    res.extend(y - y0)
    return np.array(res)


def _jacobian_fd(fun, z, h=1e-7):
    J = np.empty((z.size, z.size))
    for j in range(z.size):
        e = np.zeros_like(z)
        e[j] = h * max(1.0, abs(z[j]))
        J[:, j] = (fun(z + e) - fun(z - e)) / (2 * e[j])
    return J


# --------------------------------------------------------------------------- the start
def settle(sys: GearPair, y0=(1.1, 0.0), max_periods=400, chunk=10, tol=1e-6, rtol=1e-12):
    """Integrate (solve_ivp, DOP853, rtol 1e-9) from y0 in chunks of ``chunk`` excitation
    periods until the stroboscopic state changes by less than ``tol`` over one period, then
    one more period (rtol ``rtol``) with events at x = +-1: returns (the state at the start
    of that period, regions, switching times in [0, T)). Used only to find the start and
    the switching sequence of the oracle. RuntimeError when it does not settle to a
    period-1 motion within ``max_periods``."""
    T = sys.T
    y = np.array(y0, dtype=float)
    n = 0
    while True:
        s = solve_ivp(sys.rhs, (0.0, chunk * T), y, method="DOP853", rtol=1e-9, atol=1e-11,
                      t_eval=[(chunk - 1) * T, chunk * T])
        if not s.success:
            raise RuntimeError(s.message)
        n += chunk
        y = s.y[:, -1]
        if np.max(np.abs(s.y[:, 1] - s.y[:, 0])) < tol:
            break
        if n >= max_periods:
            change = np.max(np.abs(s.y[:, 1] - s.y[:, 0]))
            raise RuntimeError(f"settle: no period-1 motion within {max_periods} periods "
                               f"(last change per period {change:.2g})")
    ev = [lambda t, y: y[0] - 1.0, lambda t, y: y[0] + 1.0]
    s = solve_ivp(sys.rhs, (0.0, T), y, method="DOP853", rtol=rtol, atol=1e-13,
                  events=ev)
    if not s.success:
        raise RuntimeError(s.message)
    hits = sorted([(t, +1.0) for t in s.t_events[0]] + [(t, -1.0) for t in s.t_events[1]])
    regions = [region_of(y[0])]
    times = []
    for t, level in hits:
        r_prev = regions[-1]
        if level > 0:
            r_new = 0 if r_prev == 1 else 1
        else:
            r_new = -1 if r_prev == 0 else 0
        regions.append(r_new)
        times.append(t)
    if regions[-1] != regions[0]:
        raise RuntimeError(f"switching sequence {regions} does not close over one period "
                           f"(not settled to a period-1 orbit?)")
    return y, tuple(regions), np.array(times)


# ---------------------------------------------------------------------------- the orbit
@dataclasses.dataclass
class Orbit:
    """An exact period-1 orbit: y0 = [x(0), x'(0)], the regions r_0 ... r_k (r_k = r_0)
    and the switching times t_1 ... t_k."""
    sys: GearPair
    y0: np.ndarray
    regions: tuple
    times: np.ndarray
    residual: float

    @property
    def segments(self):
        return _segments(self.regions, self.times, self.sys.T)

    @property
    def regime(self) -> str:
        """"no impact" (always in contact), "single-sided" (enters the dead zone, never
        the back flank) or "double-sided" (reaches x < -1)."""
        used = set(self.regions)
        if used == {1}:
            return "no impact"
        if -1 in used:
            return "double-sided"
        return "single-sided"

    def start_states(self):
        """The state at the start of each segment (closed form)."""
        out, y = [], self.y0
        for r, a, b in self.segments:
            out.append(y)
            y = propagate(self.sys, r, a, y, b)
        return out

    def state(self, t):
        """[x, x'] at times t (array, taken mod T): (len(t), 2)."""
        t = np.mod(np.atleast_1d(np.asarray(t, dtype=float)), self.sys.T)
        out = np.empty((t.size, 2))
        for (r, a, b), ya in zip(self.segments, self.start_states()):
            m = (t >= a) & (t <= b)
            if np.any(m):
                out[m] = propagate(self.sys, r, a, ya, t[m])
        return out

    def monodromy(self) -> np.ndarray:
        """Product of the segments' e^{A_r dt} (module docstring: saltation = I)."""
        Phi = np.eye(2)
        for r, a, b in self.segments:
            Phi = transition(self.sys, r, b - a) @ Phi
        return Phi

    @property
    def multipliers(self) -> np.ndarray:
        mu = np.linalg.eigvals(self.monodromy())
        return mu[np.argsort(-np.abs(mu), kind="stable")]

    @property
    def stable(self) -> bool:
        return bool(np.max(np.abs(self.multipliers)) < 1.0)

    # -------------------------------------------------------------- derived quantities
    def _interior_extrema(self, r, a, b, ya, n=400):
        """Times in (a, b) where x' = 0 (sign changes on a grid, refined by brentq on the
        closed form)."""
        tt = np.linspace(a, b, n + 1)
        v = propagate(self.sys, r, a, ya, tt)[:, 1]
        out = []
        for j in np.flatnonzero(np.sign(v[:-1]) * np.sign(v[1:]) < 0):
            out.append(scipy.optimize.brentq(
                lambda t: propagate(self.sys, r, a, ya, t)[1], tt[j], tt[j + 1], xtol=1e-15,
                rtol=1e-15))
        return out

    def extrema(self):
        """(min x, max x) over the period: the segments' interior stationary points and
        their ends."""
        xs = []
        for (r, a, b), ya in zip(self.segments, self.start_states()):
            ts = [a, b] + self._interior_extrema(r, a, b, ya)
            xs.extend(propagate(self.sys, r, a, ya, np.array(ts))[:, 0])
        return float(min(xs)), float(max(xs))

    def fourier(self, nmax, nodes=16, pieces_per_period=128):
        """Fourier coefficients [a_0, a_1, b_1, ..., a_nmax, b_nmax] of x(t) (the HBM layout
        x = a_0 + sum a_k cos(k Omega t) + b_k sin(k Omega t)), by Gauss-Legendre
        quadrature on each smooth segment (cut into short pieces): exact to rounding."""
        g, wq = np.polynomial.legendre.leggauss(nodes)
        T, W = self.sys.T, self.sys.Omega
        out = np.zeros(2 * nmax + 1)
        k = np.arange(1, nmax + 1)
        for (r, a, b), ya in zip(self.segments, self.start_states()):
            m = max(1, math.ceil((b - a) / T * pieces_per_period))
            edges = np.linspace(a, b, m + 1)
            for lo, hi in zip(edges[:-1], edges[1:]):
                t = 0.5 * (hi - lo) * g + 0.5 * (hi + lo)
                wt = 0.5 * (hi - lo) * wq
                x = propagate(self.sys, r, a, ya, t)[:, 0]
                out[0] += np.sum(wt * x) / T
                out[1::2] += 2 / T * np.cos(np.outer(k, W * t)) @ (wt * x)
                out[2::2] += 2 / T * np.sin(np.outer(k, W * t)) @ (wt * x)
        return out

    # ------------------------------------------------------------------ self-checks
    def check(self, rtol=1e-12):
        """The oracle's own verification: returns a dict of
        ``residual`` (max |matching equations|), ``ivp`` (max |closed form - solve_ivp|
        over the segments' ends, DOP853 rtol = atol = 1e-12 from each segment's start),
        ``min_switch_speed`` (min |x'| at the switches: transversal crossings),
        ``inside`` (every segment strictly on its declared side of the kinks on a grid of
        its interior), ``side_margin`` (min over segments of the distance of x, at its
        interior extrema, to the kinks of the side declared - negative if a segment
        crosses a kink between its ends: a missed grazing; inf without such extrema) and
        ``det_error`` (|det Phi - e^{-2 zeta T}|)."""
        sys = self.sys
        ivp = 0.0
        margin = np.inf
        inside = True
        speeds = []
        for (r, a, b), ya in zip(self.segments, self.start_states()):
            yb = propagate(sys, r, a, ya, b)
            s = solve_ivp(_linear_rhs, (a, b), ya, method="DOP853", rtol=rtol, atol=rtol,
                          args=(sys, sys.stiffness(r), sys.load(r)))
            ivp = max(ivp, float(np.max(np.abs(s.y[:, -1] - yb))))
            if a > 0:
                speeds.append(abs(ya[1]))
            # the signed distance to the kinks of the declared side: positive inside the
            # segment (grid), and its minimum - at an interior extremum of x - reported
            ts = np.array(self._interior_extrema(r, a, b, ya))
            for tt, grid in ((np.linspace(a, b, 401)[1:-1], True), (ts, False)):
                if not tt.size:
                    continue
                x = propagate(sys, r, a, ya, tt)[:, 0]
                d = x - 1 if r == 1 else (-1 - x if r == -1 else 1 - np.abs(x))
                if grid:
                    inside = inside and bool(np.all(d > 0))
                else:
                    margin = min(margin, float(np.min(d)))
        det = abs(np.linalg.det(self.monodromy()) - math.exp(-2 * sys.zeta * sys.T))
        return dict(residual=self.residual, ivp=ivp,
                    min_switch_speed=min(speeds) if speeds else np.inf,
                    inside=inside, side_margin=margin, det_error=det)


def _linear_rhs(t, y, sys, k, c):
    """Region r's linear ODE (stiffness k, load c), for the solve_ivp check."""
    return [y[1], -2 * sys.zeta * y[1] - k * y[0] + c + sys.Fa * math.cos(sys.Omega * t)]


def exact_orbit(sys: GearPair, start=None) -> Orbit:
    """The exact period-1 orbit of ``sys`` that a long integration from ``start``
    (default (1 + F_m, 0), the static contact) settles to (module docstring)."""
    y, regions, times = settle(sys, y0=(1 + sys.Fm, 0.0) if start is None else start)
    z0 = np.concatenate([y, times])

    def fun(z):
        return orbit_residual(sys, regions, z)
    sol = scipy.optimize.root(fun, z0, method="hybr", options=dict(xtol=1e-14))
    z = sol.x
    for _ in range(3):                     # Newton polish (the root is simple)
        r = fun(z)
        if np.max(np.abs(r)) < 1e-15:
            break
        z = z - np.linalg.solve(_jacobian_fd(fun, z), r)
    res = float(np.max(np.abs(fun(z))))
    gap = float(np.max(np.abs(z - z0)))
    if gap > 1e-4:
        raise RuntimeError(f"the matching equations' root is {gap:.2g} away from the settled "
                           f"motion: not the orbit the integration found")
    times = z[2:]
    if times.size and not (np.all(np.diff(times) > 0) and 0 < times[0] and times[-1] < sys.T):
        raise RuntimeError(f"switching times out of order: {times}")
    return Orbit(sys, z[:2].copy(), regions, times.copy(), res)
