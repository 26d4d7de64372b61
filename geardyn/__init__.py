"""geardyn: nonlinear dynamics of geared drivelines (Yoon & Kim 2015 reproduced).

Modules mirror the paper and the method: ``parameters`` (Tables 2-4), ``model``
(Eqs. 1-2, 8-9), ``forces`` (Eqs. 3-7, numba kernels), ``system`` (the generic M, C, K +
nonlinear elements that both solvers take), ``hbm`` (AFT residual), ``newton``,
``continuation`` (pseudo-arclength), ``hill`` (stability), ``response`` (frequency
responses and sweeps), ``rk`` / ``simulate`` / ``monodromy`` (time domain),
``bifurcation`` (Section 5), ``measures`` (delta_4 statistics, impact regimes).
"""
import os as _os

# geardyn's dense problems are small (tens to a few hundred unknowns): on a loaded 2-core
# machine a multithreaded BLAS made one 130 x 130 Hill eigenproblem 100x slower. One BLAS
# thread unless the user chose otherwise; effective when geardyn is imported before numpy.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

from .parameters import Parameters, paper_parameters, load_tables  # noqa: E402
from .model import Driveline  # noqa: E402
from .system import System, make_system  # noqa: E402
from .continuation import solve_and_continue, continue_parameter, Branch  # noqa: E402
from .response import hbm_response, hbm_sweep  # noqa: E402

from .simulate import simulate, simulate_sweep  # noqa: E402
from .bifurcation import bifurcation, thresholds  # noqa: E402

__version__ = "0.1.0"
