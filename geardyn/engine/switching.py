"""Branch switching at a period doubling of an HBM branch: from period T to period 2T.

A branch without sub-harmonics, computed in the eta = 1 subspace of its basis
(:meth:`~geardyn.engine.hbm.HarmonicBasis.reduced`), holds every Floquet exponent of its
T-periodic orbits; where Hill's method flags "pd" a real multiplier crosses -1. There the
orbit has a critical Floquet mode p(t) e^{lambda t} with e^{lambda T} = -1: a perturbation
of period 2T, i.e. made of the odd harmonics of w/2, which the reduced basis cannot hold
and the eta = 2 basis can. The period-2T branch bifurcates from the T-periodic one along
that mode (a pitchfork in the eta = 2 system: the orbit and its copy shifted by T).

:func:`switch_period_doubling` (1) locates the doubling between the two flagged points on
the continuous branch (:class:`geardyn.engine.locate.Locator`: where a multiplier passes
-1); (2) takes Hill's critical eigenvector there
(:func:`geardyn.engine.hill.critical_eigenpair`) and writes the real 2T-periodic
perturbation Re[e^{lambda t} sum_h Y_h phi_h(w t)] in the eta = 2 basis (sampled on its
time grid and projected); (3) solves the HBM equations of the eta = 2 basis with the
pseudo-arclength condition along that direction, a step ``epsilon`` (scaled) off the
doubling point, so Newton cannot fall back onto the T-periodic solution; (4) traces the
new branch from there, oriented away from the doubling point, with the same tracer. The
new branch has genuine sub-harmonics (``Branch.reduced`` False, period 2T).
"""
from __future__ import annotations

import numpy as np

from . import hbm, hill
from . import stability as _stability
from .continuation import (Branch, FrequencyProblem, ParameterProblem, Tracer, scales,
                           trace_options)
from .locate import Locator
from .newton import NEWTON_TOL


def _doubled(locator, pt):
    """The point has a real multiplier beyond -1 (its critical mode has doubled)."""
    br, prob = locator.br, locator.prob
    m = prob.m
    w = prob.w(pt.lam)
    v = _stability.choose(br.verdict or True)
    ex = v.exponents(prob.system(pt.lam), br.basis, w, pt.X, pt.J[:, :m], pt.fv)
    mu = v.multipliers(ex, w, br.basis.eta)
    real_neg = (np.abs(mu.imag) <= 1e-6 * np.abs(mu)) & (mu.real < 0)
    return bool(np.any(real_neg & (np.abs(mu) > 1.0)))


def locate_period_doubling(branch, i, problem=None):
    """The period doubling between points i-1 and i of a branch (a multiplier through -1),
    located by bisection on corrected points: (Point, exact)."""
    loc = Locator(branch, problem)
    return loc, *loc.boundary(i, lambda q: _doubled(loc, q))


def doubled_direction(branch, problem, pt, full):
    """Hill's critical mode at the located doubling point as harmonics of the eta = 2 basis
    ``full`` (H_full x n, real): the 2T-periodic perturbation of the module docstring."""
    basis = branch.basis
    m = problem.m
    w = problem.w(pt.lam)
    sysp = problem.system(pt.lam)
    lam, Y = hill.critical_eigenpair(sysp, basis, w, pt.J[:, :m], pt.fv, target=-1.0)
    tau = 2 * np.pi * np.arange(full.nt) / full.nt          # phases of w/2 over 2T
    t = tau / (w / full.eta)
    p_t = basis.synthesis(full.eta * tau / basis.eta) @ Y     # p(t) on the reduced basis
    pert = np.real(np.exp(lam * t)[:, None] * p_t)
    V = full.P @ pert
    return V / np.max(np.abs(V))


def switch_period_doubling(branch, i, p_range=None, eta=2, epsilon=0.05, system_of=None,
                           wbar=None, **options):
    """Start and trace the period-2T HBM branch at the period doubling flagged between
    points i-1 and i of ``branch`` (module docstring).

    ``branch``: a branch computed in the sub-harmonic-free subspace (``branch.reduced``),
    in w_bar or - with ``system_of`` (p -> System) and ``wbar`` - in a model parameter;
    ``p_range`` (lo, hi): the new branch is traced to the end on the side it bifurcates to
    (default: the branch's own range); ``epsilon``: the scaled distance of the first point
    from the doubling point (a pitchfork: the new branch leaves it perpendicular to lam,
    and the side shows in the sign of lam(first point) - lam(doubling));
    ``options``: tracer options. Returns ``(new_branch, info)`` with ``info`` the located
    doubling (``lam``, ``exact``), the first point's sub-harmonic share and the reason when
    no branch was found (then new_branch has no points).
    """
    if not branch.reduced:
        raise ValueError("branch: a sub-harmonic-free branch (computed in the eta = 1 "
                         "subspace of an eta > 1 request) is needed")
    full = hbm.HarmonicBasis(branch.requested.nmax, eta, branch.basis.nt_period,
                             branch.basis.quadrature)
    if branch.param_name == "wbar":
        prob_r, prob_f = FrequencyProblem(branch.system, branch.basis), None
    else:
        if system_of is None or wbar is None:
            raise ValueError("system_of, wbar: needed for a branch in a parameter")
        w = wbar * branch.system.omega_ref
        prob_r = ParameterProblem(system_of, branch.basis, w, branch.lam[0])
    loc, pt, exact = locate_period_doubling(branch, i, prob_r)
    info = dict(lam=float(pt.lam), exact=bool(exact))
    if not pt.converged:
        return Branch(branch.system, full, requested=full), dict(info, reason=(
            f"the corrector failed at the doubling point: {pt.result.reason}"))
    V = doubled_direction(branch, prob_r, pt, full)
    if branch.param_name == "wbar":
        prob_f = FrequencyProblem(branch.system, full)
    else:
        prob_f = ParameterProblem(system_of, full, w, pt.lam)
    opts = trace_options(dict(options), lam_scale=branch.lam_scale)
    s = scales(prob_f.sys0, full, opts.lam_scale)
    Xf = hbm.to_full(pt.X, full)
    y_pd = np.concatenate([Xf.reshape(-1), [pt.lam]])
    zt = np.concatenate([V.reshape(-1) / s[:-1], [0.0]])
    zt /= np.linalg.norm(zt)
    _, Jf, _ = prob_f.eval(y_pd)
    m = prob_f.m
    s_r = np.max(np.abs(Jf[:, :m] * s[None, :m]), axis=1) + 1e-300
    s_r_aug = np.concatenate([s_r, [1.0]])
    res = prob_f.solve_arc(y_pd + epsilon * zt * s, zt, s, s_r_aug, NEWTON_TOL, 40)
    if not res.converged:
        return Branch(prob_f.sys0, full, requested=full), dict(info, reason=(
            f"no period-2T solution off the doubling point: {res.reason}"))
    X1 = res.y[:m].reshape(full.H, -1)
    k = full.harmonic_of_row
    odd = np.abs(X1[k % eta != 0]).max() / max(np.abs(X1).max(), 1e-300)
    info["subharmonic_share"] = float(odd)
    lam1 = float(res.y[-1])
    # trace away from the doubling point: orient the first tangent along the step taken,
    # to the end of the range on the side the branch bifurcates to
    step = (res.y - y_pd) / s
    lo, hi = sorted(p_range) if p_range is not None else (min(branch.lam), max(branch.lam))
    end = hi if lam1 >= pt.lam else lo
    info["side"] = "above" if lam1 >= pt.lam else "below"
    br = Branch(prob_f.sys0, full, requested=full, param_name=branch.param_name,
                start="period doubling")
    br = Tracer(prob_f, br, opts, stability=branch.verdict or True).run(X1, lam1, end,
                                                                        t_start=step)
    return br, info
