"""geardyn: nonlinear dynamics of geared drivelines (Yoon & Kim 2015 reproduced).

Modules mirror the paper: ``parameters`` (Tables 2-4), ``model`` (Eqs. 1-2, 8-9),
``forces`` (Eqs. 3-7, numba kernels), ``system`` (the generic M, C, K + nonlinear elements
that both solvers take).
"""
from .parameters import Parameters, paper_parameters, load_tables
from .model import Driveline
from .system import System, make_system

__version__ = "0.1.0"
