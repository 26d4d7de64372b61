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



def _purge_stale_kernel_caches():
    """Drop numba's on-disk caches of the kernels when any kernel module changed.

    numba keys a cached function on its own source file only: a kernel that calls into
    another module (newton_hbm -> hbm._aft -> forces.*) keeps its compiled copy of the
    callee after the callee's file is edited. A hash of the kernel modules is kept beside
    the caches; when it differs they are all removed (recompiled on first use).
    """
    import hashlib
    from pathlib import Path
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for name in ("forces.py", "hbm.py", "hill.py", "newton.py", "rk.py"):
        h.update((here / name).read_bytes())
    cache = here / "__pycache__"
    stamp = cache / "geardyn-kernels.sha256"
    try:
        if stamp.read_text() == h.hexdigest():
            return
    except OSError:
        pass      # no stamp yet
    try:
        for f in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            f.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        tmp = cache / f".geardyn-kernels.{_os.getpid()}.tmp"
        tmp.write_text(h.hexdigest())
        _os.replace(tmp, stamp)
    except OSError:
        pass      # a read-only install: numba then caches elsewhere or not at all


_purge_stale_kernel_caches()

from .parameters import Parameters, paper_parameters, load_tables  # noqa: E402
from .model import Driveline  # noqa: E402
from .system import System, make_system  # noqa: E402
from .continuation import solve_and_continue, continue_parameter, Branch  # noqa: E402
from .response import hbm_response, hbm_sweep  # noqa: E402

from .simulate import simulate, simulate_sweep  # noqa: E402
from .bifurcation import bifurcation, thresholds  # noqa: E402

__version__ = "0.1.0"
