"""geardyn: nonlinear dynamics of geared drivelines (Yoon & Kim 2015 reproduced).

Modules mirror the paper and the method: ``parameters`` (Tables 2-4), ``model``
(Eqs. 1-2, 8-9), ``forces`` (Eqs. 3-7, numba kernels), ``system`` (the generic M, C, K +
nonlinear elements that both solvers take), ``hbm`` (AFT residual), ``newton``,
``continuation`` (pseudo-arclength), ``hill`` (stability), ``response`` (frequency
responses and sweeps), ``rk`` / ``simulate`` / ``monodromy`` (time domain),
``bifurcation`` (Section 5), ``measures`` (delta_4 statistics, impact regimes).
"""
from .parameters import Parameters, paper_parameters, load_tables
from .model import Driveline
from .system import System, make_system
from .continuation import solve_and_continue, continue_parameter, Branch
from .response import hbm_response, hbm_sweep

try:  # time domain (optional while it is being built)
    from .simulate import simulate, simulate_sweep
except ImportError:  # pragma: no cover
    pass
try:
    from .bifurcation import bifurcation, thresholds
except ImportError:  # pragma: no cover
    pass

__version__ = "0.1.0"
