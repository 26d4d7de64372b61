"""The generic solvers: no driveline, no paper (docs/architecture.md).

``forces`` (force-law kernels and their registry), ``system`` (M, C, K + elements),
``lapack`` (the LAPACK bindings of the kernels), ``result`` (results as values: rows and
typed facts), ``hbm`` (harmonic basis, AFT residual),
``newton`` (the one Newton and its options, its compiled HBM twin, the fixed-frequency
solve, the tangent),
``hill`` (Hill's Floquet exponents), ``floquet`` (the converged time-domain multipliers of an
HBM solution's linearisation), ``stability`` (the one seam choosing between them),
``arclength`` (the one pseudo-arclength loop and its shared options), ``continuation`` (HBM
branches: their problem, options, Branch), ``locate`` (events located on a branch:
folds, stability changes), ``switching`` (branch switching at period doublings of HBM
branches), ``starts`` (static equilibrium, linear guesses), ``rk`` (Runge-Kutta),
``steady`` (steady-state detection), ``lyapunov`` (the largest Lyapunov exponent of a
motion), ``energy`` (the energy balance of a motion), ``shooting``
(monodromy, periodic orbits, the HBM return check), ``orbits`` (shooting continuation of
periodic orbits, their bifurcations and cascades), ``curves`` (solution curves in a
parameter, folds).
"""
