"""Exact reference for the peer benchmark: periodic orbits by shooting (no harmonic truncation).

For the clearance oscillator of :mod:`peer_problem`,

    y = (x, v),  y' = f(t, y; w) = (v, F cos(w t) - c v - k x - f_gap(x)),  T = 2 pi / w,

a forced periodic orbit is a zero of the shooting residual R(y0, w) = phi_T(y0; w) - y0,
with phi_T the flow over one forcing period (scipy DOP853, rtol 1e-12; the vector field
is continuous and piecewise linear, so the variational equations need no saltation
term). The Jacobian [Phi(T) - I, dR/dw] comes from the variational equations
Phi' = A(x) Phi and psi' = A(x) psi + (0, -F t sin(w t)), with
dR/dw = psi(T) + f(T, y(T)) dT/dw, dT/dw = -T/w.

* Branch: pseudo-arclength continuation in z = (x0, v0, w) from w = 0.5 to 2, tangent
  = null vector of dR/dz, adaptive step; amplitude max_t |x(t)| located exactly with
  events v = 0; Floquet multipliers = eig(Phi(T)) give the stability of each orbit.
* Folds: each turning point of w is solved for directly, R(z) = 0 and
  det(Phi(T) - I) = 0 (scipy.optimize.root, hybr).
* Peak: the largest amplitude along the branch, maximised over the arc with Brent.
* Cross-check: plain long time integration (400 periods) from perturbed reference
  orbits at three stable points must land on the reference amplitude.

Run with any python that has numpy and scipy:  python benchmarks/peer_reference.py
It writes benchmarks/peer_reference.json (atomically) and prints its figures.
"""
import json
import math
import os
import sys
import tempfile
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import minimize_scalar, root

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import peer_problem as P  # noqa: E402

RTOL, ATOL = 1e-12, 1e-14
JSON_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "peer_reference.json")


def _rhs(t, y, w, nvar):
    x, v = y[0], y[1]
    fg, kg = P.f_gap(x)
    out = np.empty_like(y)
    out[0] = v
    out[1] = P.F * math.cos(w * t) - P.C * v - P.K * x - fg
    if nvar:
        kk = P.K + kg
        # Phi (column-major pairs) and psi: z' = A z, A = [[0, 1], [-kk, -c]]
        for j in range(2, 2 + 2 * nvar, 2):
            out[j] = y[j + 1]
            out[j + 1] = -kk * y[j] - P.C * y[j + 1]
        if nvar == 3:
            out[7] -= P.F * t * math.sin(w * t)
    return out


def _ev_v(t, y, w, nvar):
    return y[1]


def flow(y0, w, nvar=3):
    """One period from y0: returns y(T), Phi(T), psi(T), amplitude max_t |x|."""
    T = 2.0 * math.pi / w
    y = np.zeros(2 + 2 * nvar)
    y[:2] = y0
    if nvar >= 2:
        y[2] = 1.0   # Phi e1 = (x, v) columns
        y[5] = 1.0   # Phi e2
    sol = solve_ivp(_rhs, (0.0, T), y, method="DOP853", rtol=RTOL, atol=ATOL,
                    args=(w, nvar), events=_ev_v)
    if sol.status != 0:
        raise RuntimeError(f"flow: integration failed at w={w}: {sol.message}")
    yT = sol.y[:, -1]
    xe = sol.y_events[0][:, 0] if sol.y_events[0].size else np.zeros(0)
    amp = float(np.max(np.abs(np.concatenate([xe, [y0[0], yT[0]]]))))
    Phi = np.array([[yT[2], yT[4]], [yT[3], yT[5]]]) if nvar >= 2 else None
    psi = yT[6:8] if nvar == 3 else None
    return yT[:2], Phi, psi, amp


def residual_jac(z):
    """R(z) (2,) and dR/dz (2, 3) at z = (x0, v0, w); also Phi(T) and amplitude."""
    y0, w = z[:2], z[2]
    yT, Phi, psi, amp = flow(y0, w)
    T = 2.0 * math.pi / w
    fT = _rhs(T, np.array([yT[0], yT[1]]), w, 0)
    dRdw = psi + fT * (-T / w)
    J = np.column_stack([Phi - np.eye(2), dRdw])
    return yT - y0, J, Phi, amp


def _tangent(J, prev=None):
    t = np.cross(J[0], J[1])
    t /= np.linalg.norm(t)
    if prev is not None and np.dot(t, prev) < 0:
        t = -t
    return t


def correct(z_pred, t, tol=1e-11, maxit=8, max_dist=None):
    """Newton on [R(z); t.(z - z_pred)] = 0. Returns (z, J, Phi, amp, iterations) or None.

    ``max_dist`` rejects a converged point farther than that from the prediction (a
    corrector that converges onto another part of the branch, across a fold).
    """
    z = z_pred.copy()
    for it in range(1, maxit + 1):
        R, J, Phi, amp = residual_jac(z)
        G = np.concatenate([R, [np.dot(t, z - z_pred)]])
        dz = np.linalg.solve(np.vstack([J, t]), -G)
        z = z + dz
        if max_dist is not None and np.linalg.norm(z - z_pred) > max_dist:
            return None
        if np.linalg.norm(dz) < tol and np.linalg.norm(R) < 1e-9:
            R, J, Phi, amp = residual_jac(z)
            return z, J, Phi, amp, it
    return None


def linear_start(w):
    """Periodic orbit of the linear oscillator (valid while max |x| <= gap)."""
    H = P.F / complex(P.K - w * w, P.C * w)
    return np.array([H.real, -w * H.imag])  # x = Re(H e^{iwt})


def continuation(ds0=0.01, ds_max=0.02, ds_min=1e-7, verbose=False):
    w0 = P.W_START
    y0 = linear_start(w0)
    R, J, Phi, amp = residual_jac(np.array([*y0, w0]))
    # fixed-w Newton from the linear orbit
    z = np.array([*y0, w0])
    for _ in range(20):
        R, J, Phi, amp = residual_jac(z)
        dz = np.linalg.solve(J[:, :2], -R)
        z[:2] += dz
        if np.linalg.norm(dz) < 1e-12:
            break
    R, J, Phi, amp = residual_jac(z)
    t = _tangent(J, np.array([0.0, 0.0, 1.0]))
    pts = [(z.copy(), t.copy(), amp, Phi)]
    ds = ds0
    while z[2] < P.W_END:
        res = correct(z + ds * t, t, max_dist=0.5 * ds)
        if res is None or np.dot(res[0] - z, t) <= 0.0:
            ds *= 0.5
            if ds < ds_min:
                raise RuntimeError(f"continuation: step below {ds_min} at w={z[2]:.6f}")
            continue
        z, J, Phi, amp, it = res
        t = _tangent(J, t)
        pts.append((z.copy(), t.copy(), amp, Phi))
        if verbose:
            print(f"  w={z[2]:.6f} amp={amp:.5f} ds={ds:.2e} it={it}", flush=True)
        ds = min(ds * (1.5 if it <= 3 else 1.0), ds_max)
    return pts


def solve_fold(z0):
    """Fold: R(z) = 0 and det(Phi(T) - I) = 0, from a nearby branch point z0."""
    def eqs(z):
        R, J, _, _ = residual_jac(z)
        return np.concatenate([R, [np.linalg.det(J[:, :2])]])
    sol = root(eqs, z0, method="hybr", options=dict(xtol=1e-13))
    if not sol.success:
        raise RuntimeError(f"solve_fold: {sol.message}")
    _, _, Phi, amp = residual_jac(sol.x)
    return sol.x, amp


def solve_peak(z_near, t_near, h=0.05):
    """Largest amplitude along the arc: maximise amp(s) on the branch near z_near."""
    def neg_amp(s):
        res = correct(z_near + s * t_near, t_near)
        if res is None:
            raise RuntimeError("solve_peak: corrector failed")
        return -res[3]
    r = minimize_scalar(neg_amp, bounds=(-h, h), method="bounded", options=dict(xatol=1e-9))
    res = correct(z_near + r.x * t_near, t_near)
    return res[0], res[3]


def time_integration_check(pts, w_targets=(1.0, 1.2, 1.3), periods=400):
    """Independent check of the shooting: plain long time integration from a perturbed
    reference orbit at stable reference points near ``w_targets`` (largest-amplitude
    stable point there); returns, per point, w, the reference amplitude and max |x| over
    the last period (they must agree if the orbit is right and stable)."""
    out = []
    for wt in w_targets:
        cand = [p for p in pts if abs(p[0][2] - wt) < 0.02
                and np.abs(np.linalg.eigvals(p[3])).max() < 1.0]
        if not cand:
            continue
        z, _, amp, _ = max(cand, key=lambda p: p[2])
        w = z[2]
        T = 2.0 * math.pi / w
        sol = solve_ivp(_rhs, (0.0, periods * T), 1.01 * z[:2], method="DOP853",
                        rtol=1e-10, atol=1e-12, args=(w, 0), dense_output=True)
        t = (periods - 1) * T + np.linspace(0.0, T, 4001)
        out.append(dict(w=float(w), amp_reference=float(amp),
                        amp_time_integration=float(np.max(np.abs(sol.sol(t)[0])))))
    return out


def compute():
    t0 = time.perf_counter()
    pts = continuation()
    z = np.array([p[0] for p in pts])
    tan = np.array([p[1] for p in pts])
    amp = np.array([p[2] for p in pts])
    mult = [np.abs(np.linalg.eigvals(p[3])).max() for p in pts]
    stable = [bool(m < 1.0) for m in mult]
    folds = []
    for i in np.flatnonzero(np.sign(tan[1:, 2]) != np.sign(tan[:-1, 2])):
        zi = z[i] if abs(tan[i, 2]) < abs(tan[i + 1, 2]) else z[i + 1]
        zf, af = solve_fold(zi)
        folds.append((zf, af, "max" if tan[i, 2] > 0 else "min"))
    ip = int(np.argmax(amp))
    zp, ap = solve_peak(z[ip], tan[ip])
    kinds = [f[2] for f in folds]
    if kinds != ["max", "min"]:
        raise RuntimeError(f"reference: expected folds ['max', 'min'], found {kinds}")
    out = dict(
        method="shooting (DOP853 rtol 1e-12, variational equations), pseudo-arclength; "
               "folds solved from R = 0, det(Phi - I) = 0",
        fold_w_max=float(folds[0][0][2]), fold_amp_max=float(folds[0][1]),
        fold_w_min=float(folds[1][0][2]), fold_amp_min=float(folds[1][1]),
        amp_peak=float(ap), w_at_peak=float(zp[2]),
        n_points=len(pts), seconds=time.perf_counter() - t0,
        time_integration_check=time_integration_check(pts),
        branch=dict(w=[float(v) for v in z[:, 2]], amp=[float(v) for v in amp],
                    stable=stable, max_abs_multiplier=[float(m) for m in mult]),
    )
    return out


def write_json(out, path=JSON_PATH):
    d = os.path.dirname(path)
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".peer_reference.", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        json.dump(out, fh, indent=1)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)


def load_or_compute(path=JSON_PATH, recompute=False):
    if not recompute and os.path.exists(path):
        with open(path) as fh:
            return json.load(fh)
    out = compute()
    write_json(out, path)
    return out


def summary(ref):
    return {k: ref[k] for k in ("fold_w_max", "fold_amp_max", "fold_w_min", "fold_amp_min",
                                "amp_peak", "w_at_peak", "n_points", "seconds",
                                "time_integration_check")}


if __name__ == "__main__":
    ref = compute()
    write_json(ref)
    print(json.dumps(summary(ref)))
