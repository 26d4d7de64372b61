"""Force laws as numba kernels over arrays of samples, and the one registry of laws.

These are the only implementations: the HBM (AFT, :mod:`geardyn.engine.hbm`) and the
time integration (:mod:`geardyn.engine.rk`) both call :func:`element_forces`, which
dispatches on an integer kind to one law per element. Each law returns its analytic
partial derivatives. The AFT's cell quadrature of contact kinks also needs the mean of a
kinked law over an interval of its argument, :func:`element_force_mean` (for the gear
mesh, :func:`gear_force_mean`: closed form from the law's potential; it reduces to
:func:`gear_force` wherever the interval lies on one side of a kink, tested).

**Adding a force law touches this file only**: write its kernel, add one branch to
:func:`element_forces` (and to :func:`element_force_mean` if it has a closed-form cell
mean), and register it in :data:`LAWS` with its kind id, name, whether it depends on the
rate ``v``, its cell width (None: sampled as it is), its parameter builder and its kinks.
:func:`geardyn.engine.system.make_system` validates kinds against :data:`LAWS`, and the HBM
takes the rate dependence and the cell quadrature from it.

Parameter vectors (float64):

* ``KIND_CLUTCH`` (the multi-stage clutch damper with hysteresis, Eqs. 3-6 of Yoon & Kim
  2015): ``[sigma_C, sigma_H, T_Pr1, T_Pr2, phi_Pr, N, k_C(1..N), H(1..N), phi_p(1..N),
  phi_n(1..N)]`` with ``phi_n`` the magnitudes of the negative transition angles
  (docs/model.md, section 4), and an optional last entry 1.0 for the symmetric reading of
  Eq. (6). By default Eq. (6) is implemented as printed (docs/model.md, section 5): past a
  transition its bracket leaves a rate-independent offset +-(H(i) - H(i-1))/2. The
  symmetric reading keeps only the bracket's rate-odd part, D_Hp + D_Hn ->
  h (tanh_p - tanh_n), h = tanh(sigma_H delta'): the stage's hysteresis H(i)/2 h and no
  offset (T_H odd in the rate, as a hysteresis law is).
* ``KIND_GEAR`` (gear mesh with backlash, Eq. 7a): ``[k_g, b, sigma_g]``;
  ``sigma_g = inf`` gives the exact piecewise-linear dead zone.
* ``KIND_CUBIC``: ``[k3]``, ``f = k3 u^3`` (Duffing element for verification).
"""
import dataclasses
import math

import numpy as np
from numba import njit

KIND_CLUTCH = 0
KIND_GEAR = 1
KIND_CUBIC = 2


@njit(cache=True)
def _switch(s, z):
    """tanh(s z) and z * d/dz tanh(s z) = s z sech^2(s z); s = inf gives sign(z), 0."""
    if math.isinf(s):
        if z > 0.0:
            return 1.0, 0.0
        if z < 0.0:
            return -1.0, 0.0
        return 0.0, 0.0
    t = math.tanh(s * z)
    return t, s * z * (1.0 - t * t)


@njit(cache=True)
def clutch_torque(d, dd, par, T, dT_d, dT_dd):
    """Clutch torque T_C(delta_1, delta_1') of Eqs. (3)-(6) with its partials.

    T_C = T_SPr + T_S + T_H with delta_1pr = delta_1 - phi_Pr, for every sample of
    ``d`` (delta_1, rad) and ``dd`` (its rate, rad/s); results written into T, dT_d, dT_dd.
    """
    sC = par[0]
    sH = par[1]
    T1 = par[2]
    T2 = par[3]
    phPr = par[4]
    N = int(par[5])
    k = par[6:6 + N]
    H = par[6 + N:6 + 2 * N]
    php = par[6 + 2 * N:6 + 3 * N]
    phn = par[6 + 3 * N:6 + 4 * N]
    sym = par.shape[0] > 6 + 4 * N and par[6 + 4 * N] != 0.0
    for j in range(d.shape[0]):
        x = d[j] - phPr
        # Eq. (4a): preload
        t0, _ = _switch(sC, x)
        g0 = sC * (1.0 - t0 * t0) if not math.isinf(sC) else 0.0
        tq = 0.5 * T1 * (t0 + 1.0) + 0.5 * T2 * (1.0 - t0)
        dq = 0.5 * (T1 - T2) * g0
        # Eq. (5a): stiffness
        tq += k[0] * x
        dq += k[0]
        # Eq. (6a) first term
        if math.isinf(sH):
            h = 1.0 if dd[j] > 0.0 else (-1.0 if dd[j] < 0.0 else 0.0)
            gh = 0.0
        else:
            h = math.tanh(sH * dd[j])
            gh = sH * (1.0 - h * h)
        tq += 0.5 * H[N - 1] * h
        dv = 0.5 * H[N - 1] * gh
        for i in range(1, N):
            dk = k[i] - k[i - 1]
            ap = x - php[i - 1]
            an = x + phn[i - 1]
            sp, zp = _switch(sC, ap)
            sn, zn = _switch(sC, an)
            # Eq. (5b,c): D_sp = ap (sp + 1), D_sn = an (sn - 1)
            tq += 0.5 * dk * (ap * (sp + 1.0) - an * (sn - 1.0))
            dq += 0.5 * dk * ((sp + 1.0) + zp - (sn - 1.0) - zn)
            # Eq. (6b,c): D_Hp = sp (1 + h), D_Hn = sn (1 - h); symmetric: h (sp - sn)
            dH = 0.25 * (H[i] - H[i - 1])
            # d sp / dx = zp / ap (= sC sech^2), written without the division
            gp = sC * (1.0 - sp * sp) if not math.isinf(sC) else 0.0
            gn = sC * (1.0 - sn * sn) if not math.isinf(sC) else 0.0
            if sym:
                tq += dH * (sp - sn) * h
                dq += dH * (gp - gn) * h
            else:
                tq += dH * (sp * (1.0 + h) + sn * (1.0 - h))
                dq += dH * (gp * (1.0 + h) + gn * (1.0 - h))
            dv += dH * (sp - sn) * gh
        T[j] = tq
        dT_d[j] = dq
        dT_dd[j] = dv


@njit(cache=True)
def gear_force(rho, par, F, dF):
    """Gear mesh force F_g(rho) of Eq. (7a) and dF/drho.

    Written as F = k_g/2 [a (1 + tanh(sigma a)) + c (1 - tanh(sigma c))], a = rho - b/2,
    c = rho + b/2, which equals Eq. (7a) and avoids its cancellation k_g rho - k_g rho.
    """
    kg = par[0]
    hb = 0.5 * par[1]
    s = par[2]
    for j in range(rho.shape[0]):
        a = rho[j] - hb
        c = rho[j] + hb
        ta, za = _switch(s, a)
        tc, zc = _switch(s, c)
        F[j] = 0.5 * kg * (a * (1.0 + ta) + c * (1.0 - tc))
        dF[j] = 0.5 * kg * ((1.0 + ta) + za + (1.0 - tc) - zc)


@njit(cache=True)
def _ramp_mean(x, h):
    """Mean of max(0, y) over y in [x - h, x + h] (h > 0), with d/dx and d/dh."""
    if x - h >= 0.0:
        return x, 1.0, 0.0
    if x + h <= 0.0:
        return 0.0, 0.0, 0.0
    p = x + h
    g = p * p / (4.0 * h)
    return g, p / (2.0 * h), p * (2.0 * h - p) / (4.0 * h * h)


@njit(cache=True)
def gear_force_mean(rho, h, par, F, dF, dFh):
    """Mean of Eq. (7a) over rho in [rho_j - h_j, rho_j + h_j], with d/drho and d/dh.

    The mean of the dead zone k_g [max(0, rho - b/2) - max(0, -rho - b/2)] follows from its
    potential in closed form; it is the time average of F_g over a sample's cell when rho
    is linear across it (the AFT's cell quadrature, :mod:`geardyn.engine.hbm`), equals
    :func:`gear_force` wherever the interval lies on one side of a kink, and is C^1 in
    (rho, h). The tanh rounding of width 1/sigma_g is below the cell widths h >= 1/sigma_g
    the AFT uses (its effect on the mean is below k_g / sigma_g) and is not repeated here.
    """
    kg = par[0]
    hb = 0.5 * par[1]
    for j in range(rho.shape[0]):
        g1, d1, e1 = _ramp_mean(rho[j] - hb, h[j])
        g2, d2, e2 = _ramp_mean(-rho[j] - hb, h[j])
        F[j] = kg * (g1 - g2)
        dF[j] = kg * (d1 + d2)
        dFh[j] = kg * (e1 - e2)


@njit(cache=True)
def cubic_force(u, par, F, dF):
    """Cubic spring f = k3 u^3 (Duffing verification element)."""
    k3 = par[0]
    for j in range(u.shape[0]):
        F[j] = k3 * u[j] ** 3
        dF[j] = 3.0 * k3 * u[j] ** 2


@njit(cache=True)
def element_forces(kinds, offsets, pars, u, v, f, dfu, dfv):
    """All nonlinear element forces at samples: u, v, f, dfu, dfv are (n_el, n_s).

    Element e uses ``pars[offsets[e]:offsets[e + 1]]`` with the law ``kinds[e]``.
    """
    for e in range(kinds.shape[0]):
        p = pars[offsets[e]:offsets[e + 1]]
        kind = kinds[e]
        if kind == KIND_CLUTCH:
            clutch_torque(u[e], v[e], p, f[e], dfu[e], dfv[e])
        elif kind == KIND_GEAR:
            gear_force(u[e], p, f[e], dfu[e])
            dfv[e, :] = 0.0
        elif kind == KIND_CUBIC:
            cubic_force(u[e], p, f[e], dfu[e])
            dfv[e, :] = 0.0


@njit(cache=True)
def element_force_mean(kind, u, h, par, F, dF, dFh):
    """Mean of law ``kind`` over u in [u_j - h_j, u_j + h_j] with d/du and d/dh, for the
    laws registered with a cell width (:data:`LAWS`)."""
    if kind == KIND_GEAR:
        gear_force_mean(u, h, par, F, dF, dFh)


# ------------------------------------------------------------------- the registry of laws
SMOOTH_LAW = 1e4   # sigma_g b below this: the tanh rounding is not negligible, no cell means


HYSTERESIS = ("printed", "symmetric")   # the readings of Eq. (6), docs/model.md section 5


def clutch_pars(*, k_C, H, phi_p, phi_n, sigma_C, sigma_H, T_Pr1=0.0, T_Pr2=0.0,
                phi_Pr=0.0, hysteresis="printed") -> np.ndarray:
    """Parameter vector of :func:`clutch_torque`: N stages of stiffness ``k_C``, hysteresis
    ``H``, transition angles ``phi_p`` and (magnitudes) ``phi_n``, smoothing factors, the
    preload (``T_Pr1``, ``T_Pr2`` at ``phi_Pr``) and the reading of Eq. (6),
    ``hysteresis`` "printed" (the default, the paper's equation) or "symmetric"."""
    if hysteresis not in HYSTERESIS:
        raise ValueError(f"hysteresis: must be one of {', '.join(HYSTERESIS)}, got "
                         f"{hysteresis!r}")
    k_C, H, phi_p, phi_n = (tuple(float(x) for x in a) for a in (k_C, H, phi_p, phi_n))
    flag = (1.0,) if hysteresis == "symmetric" else ()
    return np.array([sigma_C, sigma_H, T_Pr1, T_Pr2, phi_Pr, len(k_C), *k_C, *H, *phi_p,
                     *phi_n, *flag], dtype=np.float64)


def gear_pars(*, k_g, b, sigma_g=math.inf) -> np.ndarray:
    """Parameter vector of :func:`gear_force`: mesh stiffness, backlash, smoothing factor."""
    return np.array([k_g, b, sigma_g], dtype=np.float64)


def cubic_pars(*, k3) -> np.ndarray:
    """Parameter vector of :func:`cubic_force`."""
    return np.array([k3], dtype=np.float64)


def _gear_cell_width(par) -> float:
    """The AFT cell-mean floor h_0 of a gear element (its own rounding 1/sigma_g), or 0.0
    when its rounding is visible (sigma_g b < SMOOTH_LAW): then it is sampled as it is."""
    k_g, b, sigma = par
    if sigma * b < SMOOTH_LAW:
        return 0.0
    return 1.0 / sigma if math.isfinite(sigma) else max(1e-9 * b, 1e-18)


def _gear_kinks(par) -> tuple:
    """The gear law's kinks u = -+b/2 where they are sharp (sigma_g b >= SMOOTH_LAW; a
    visibly rounded law is smooth and has none)."""
    k_g, b, sigma = par
    return (-0.5 * b, 0.5 * b) if sigma * b >= SMOOTH_LAW else ()


def _clutch_kinks(par) -> tuple:
    """The clutch law's stage transitions phi_Pr + phi_p(i), phi_Pr - phi_n(i) (and the
    preload at phi_Pr) where they are sharp against the stages (sigma_C times the
    narrowest stage >= SMOOTH_LAW); with the paper's sigma_C = 100 / rad they are rounded
    over 0.01 rad, smooth, and have none."""
    sC, phPr, N = par[0], par[4], int(par[5])
    php, phn = par[6 + 2 * N:6 + 3 * N], par[6 + 3 * N:6 + 4 * N]
    at = sorted({phPr, *(phPr + php[:N - 1]), *(phPr - phn[:N - 1])})
    width = min(np.diff(at)) if len(at) > 1 else math.inf
    return tuple(float(a) for a in at) if sC * width >= SMOOTH_LAW else ()


def _gear_sharp(par):
    """The gear law without its rounding where its kinks are sharp (:func:`_gear_kinks`)."""
    return np.array([par[0], par[1], math.inf]) if _gear_kinks(par) else np.asarray(par)


def _clutch_sharp(par):
    """The clutch law with sharp stage transitions where they count as kinks."""
    out = np.array(par, dtype=float)
    if _clutch_kinks(par):
        out[0] = math.inf
    return out


@dataclasses.dataclass(frozen=True)
class Law:
    """One registered force law.

    ``rate``: the law depends on the rate v (df/dv may be non-zero: the HBM adds its rate
    terms, Hill its Delta_1 term); ``cell_width(par)``: the smallest half-width h_0 of the
    AFT's cell mean of this element (0.0: sample it), None when the law has no cell mean
    (:func:`element_force_mean`); ``pars``: the parameter-vector builder; ``kinks(par)``:
    the values of u at which df/du jumps (the piece boundaries of
    :mod:`geardyn.engine.floquet`), and ``sharp(par)`` the parameters of the law with those
    kinks unrounded (between two kinks its derivative is then exactly one side's, as the
    AFT's cell mean assumes). A law whose force itself jumps (a hysteresis with sigma_H =
    inf) has a discontinuous vector field, which none of these covers.
    """
    kind: int
    name: str
    rate: bool
    cell_width: object
    pars: object
    kinks: object = lambda par: ()
    sharp: object = lambda par: par


LAWS = {law.kind: law for law in (
    Law(KIND_CLUTCH, "clutch", rate=True, cell_width=None, pars=clutch_pars,
        kinks=_clutch_kinks, sharp=_clutch_sharp),
    Law(KIND_GEAR, "gear", rate=False, cell_width=_gear_cell_width, pars=gear_pars,
        kinks=_gear_kinks, sharp=_gear_sharp),
    Law(KIND_CUBIC, "cubic", rate=False, cell_width=None, pars=cubic_pars),
)}


def law(kind) -> Law:
    """The registered :class:`Law` of ``kind``; ValueError naming the known kinds."""
    try:
        return LAWS[int(kind)]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"unknown force-law kind {kind!r} (registered: "
                         f"{', '.join(f'{k} {v.name}' for k, v in LAWS.items())})") from None


def evaluate(kind, par, u, v=None):
    """Convenience wrapper for one law on 1-D samples: returns (f, df/du, df/dv)."""
    law(kind)
    u = np.ascontiguousarray(u, dtype=np.float64).reshape(1, -1)
    v = np.zeros_like(u) if v is None else np.ascontiguousarray(v, dtype=np.float64).reshape(1, -1)
    f, fu, fv = np.empty_like(u), np.empty_like(u), np.empty_like(u)
    par = np.ascontiguousarray(par, dtype=np.float64)
    element_forces(np.array([kind], dtype=np.int64), np.array([0, par.size], dtype=np.int64),
                   par, u, v, f, fu, fv)
    return f[0], fu[0], fv[0]
