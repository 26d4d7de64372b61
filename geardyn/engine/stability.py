"""The stability of an HBM solution: one seam, two verdicts, chosen by name.

Every caller that needs the stability of an HBM point - the tracer at each point
(:mod:`geardyn.engine.continuation`), the locator's stability margin
(:mod:`geardyn.engine.locate`), period-doubling switching (:mod:`geardyn.engine.switching`),
parameter curves (:mod:`geardyn.engine.curves`) and the driveline's entry points - asks a
:class:`Verdict` for the point's Floquet exponents and reads stability, multipliers and
the bifurcation flags from them the same way:

* ``"floquet"`` (:mod:`geardyn.engine.floquet`, the default): the multipliers of the HBM
  solution's linearisation integrated in time, kink crossings located on the series; no
  truncation and no selection. It is the verdict that holds where the gear impacts.
* ``"hill"`` (:mod:`geardyn.engine.hill`): Hill's truncated eigenproblem with the centroid
  selection - the paper's method, which the reproduction's measured column uses. Where
  the mesh stiffness switches within the period it can call stable a solution whose
  linearisation grows by orders of magnitude per period (docs/model.md, section 20).

Both give 2 n exponents lambda with mu = exp(lambda T_b), T_b = 2 pi eta / w (for Floquet
lambda = log(mu) / T_b, principal branch), and the same criterion: stable when every
Re lambda < TOL_RE W, W = w / eta (|mu| < 1 + 2 pi eta TOL_RE). Folds, period doublings (a
real multiplier through -1) and Neimark-Sacker points are then read from either alike.
"""
from __future__ import annotations

import numpy as np

from . import floquet, hill

TOL_RE = hill.TOL_RE
DEFAULT = "floquet"


class Verdict:
    """A stability verdict for HBM solutions (module docstring); ``name`` is its key."""
    name = ""

    def exponents(self, sys, basis, w, X, J, fv):
        """The 2 n Floquet exponents of the solution X (H x n) at w (rad/s), given its HBM
        Jacobian ``J`` (dR/dX) and force-rate samples ``fv``; NaN where none can be had."""
        raise NotImplementedError

    @staticmethod
    def is_stable(ex, w, eta, tol_re=TOL_RE):
        """Every exponent has Re lambda < tol_re W; False when any is NaN."""
        return hill.is_stable(ex, w, eta, tol_re)

    @staticmethod
    def margin(ex, w, eta):
        """max Re lambda / W - TOL_RE: negative when stable, NaN when not computed."""
        re = np.asarray(ex).real
        if not np.all(np.isfinite(re)):
            return np.nan
        return float(np.max(re) / (w / eta) - TOL_RE)

    @staticmethod
    def multipliers(ex, w, eta):
        """mu = exp(lambda T_b) over the base period."""
        return hill.multipliers(ex, w, eta)

    def __repr__(self):
        return f"stability {self.name!r}"


class Floquet(Verdict):
    name = "floquet"

    def exponents(self, sys, basis, w, X, J, fv):
        return floquet.exponents(sys, basis, X, w)


class Hill(Verdict):
    name = "hill"

    def exponents(self, sys, basis, w, X, J, fv):
        return hill.floquet_exponents(sys, basis, w, J, fv)


VERDICTS = {v.name: v for v in (Floquet(), Hill())}


def choose(stability, name="stability"):
    """The :class:`Verdict` of a ``stability=`` argument: ``"floquet"`` or ``"hill"`` (or a
    Verdict), True for the default (``"floquet"``), False or None for none (returns None).
    Anything else is a ValueError naming ``name`` and the allowed values."""
    if isinstance(stability, Verdict):
        return stability
    if stability is None or stability is False or (isinstance(stability, np.bool_)
                                                   and not stability):
        return None
    if stability is True or isinstance(stability, np.bool_):
        return VERDICTS[DEFAULT]
    if isinstance(stability, str) and stability in VERDICTS:
        return VERDICTS[stability]
    raise ValueError(f"{name}: must be one of {', '.join(repr(k) for k in VERDICTS)}, True "
                     f"(the default, {DEFAULT!r}) or False, got {stability!r}")
