"""geardyn: nonlinear dynamics of geared drivelines (Yoon & Kim 2015 reproduced).

Three layers, each importing only the ones below it (docs/architecture.md):

* :mod:`geardyn.engine` - the generic solvers on a system M x'' + C x' + K x +
  W^T f(W x, W x') = F(t): force laws, HBM residual, Newton, Hill, continuation, starts,
  Runge-Kutta, steady state, shooting, parameter curves;
* :mod:`geardyn.driveline` - drivelines: the model seam and the description files a user
  writes (the paper's 6-DOF driveline and a spur gear pair ship), parameters and tables,
  measures (regimes, impacts, vibro-impact energy), frequency responses (HBM and NS),
  bifurcation diagrams and thresholds, rattle maps on dask.distributed;
* :mod:`geardyn.pipeline` - the reproduction: claims, report, plotting, tables, cache and
  atomic files (imported on demand, not by ``import geardyn``).

The names below are the public API; how geardyn reads the paper is docs/model.md.
"""
import os as _os

# geardyn's dense problems are small (tens to a few hundred unknowns): on a loaded 2-core
# machine a multithreaded BLAS made one 130 x 130 Hill eigenproblem 100x slower. One BLAS
# thread unless the user chose otherwise; effective when geardyn is imported before numpy.
# This is the one place that sets it: reproduce.py, the tests and the notebooks import
# geardyn before numpy (the notebook kernels inherit reproduce.py's environment).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

# Every engine module that holds a compiled kernel or that a kernel calls into (numba
# keys its on-disk cache on the kernel's own file only).
KERNEL_MODULES = ("lapack.py", "forces.py", "system.py", "hbm.py", "newton.py", "hill.py",
                  "floquet.py",
                  "rk.py")


def _purge_stale_kernel_caches():
    """Drop numba's on-disk caches of the kernels when any kernel module changed.

    numba keys a cached function on its own source file only: a kernel that calls into
    another module (newton_hbm -> hbm.aft -> forces.*) keeps its compiled copy of the
    callee after the callee's file is edited. A hash of the kernel modules
    (:data:`KERNEL_MODULES`) is kept beside the caches; when it differs they are all
    removed (recompiled on first use).
    """
    import hashlib
    from pathlib import Path
    from ._atomic import atomic_path
    engine = Path(__file__).resolve().parent / "engine"
    h = hashlib.sha256()
    for name in KERNEL_MODULES:
        h.update((engine / name).read_bytes())
    cache = engine / "__pycache__"
    stamp = cache / "geardyn-kernels.sha256"
    try:
        if stamp.read_text() == h.hexdigest():
            return
    except OSError:
        pass      # no stamp yet
    try:
        for f in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            f.unlink(missing_ok=True)
        with atomic_path(stamp) as tmp:
            tmp.write_text(h.hexdigest())
    except OSError:
        pass      # a read-only install: numba then caches elsewhere or not at all


_purge_stale_kernel_caches()

from .driveline.parameters import Parameters, paper_parameters, load_tables  # noqa: E402
from .driveline.model import Driveline  # noqa: E402
from .driveline.description import load_driveline, driveline_file  # noqa: E402
from .engine.system import System, make_system  # noqa: E402
from .engine.continuation import solve_and_continue, continue_parameter, Branch  # noqa: E402
from .driveline.response import hbm_response, hbm_sweep, simulate, simulate_sweep  # noqa: E402
from .driveline.diagrams import bifurcation, thresholds  # noqa: E402
from .driveline.maps import rattle_map  # noqa: E402
from .driveline.orbits import orbit_response, orbit_bifurcation  # noqa: E402
from .engine.result import Result  # noqa: E402
from .driveline.results import (Response, Sweep, Joined, TimeSweep, Diagram,  # noqa: E402
                                CrossCheck, ImpactScan, Orbits)

from ._version import __version__  # noqa: E402  (the package metadata)
__all__ = ["Parameters", "paper_parameters", "load_tables", "Driveline",
           "load_driveline", "driveline_file", "System",
           "make_system", "solve_and_continue", "continue_parameter", "Branch",
           "hbm_response", "hbm_sweep", "simulate", "simulate_sweep", "bifurcation",
           "thresholds", "rattle_map", "orbit_response", "orbit_bifurcation",
           "Result", "Response", "Sweep", "Joined", "TimeSweep", "Diagram", "CrossCheck",
           "ImpactScan", "Orbits"]
