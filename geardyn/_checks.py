"""The argument checks every layer shares: a value the user typed, or a ValueError naming
the argument as they typed it.

Below the layers (like :mod:`geardyn._atomic`): the engine's options records
(:class:`geardyn.engine.arclength.StepOptions`) and the driveline's entry points
(:mod:`geardyn.driveline.response`) check with the same functions, so that one wrong
value reads the same wherever it is given.
"""
import math
import numbers

import numpy as np


def is_real(v) -> bool:
    """A real number that is not a bool (True is not a step size)."""
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def check_number(name, v, positive=False) -> float:
    """``v`` as a float, or a ValueError naming ``name`` (finite; > 0 if ``positive``)."""
    try:
        ok = is_real(v) and math.isfinite(v) and (not positive or v > 0)
    except OverflowError:
        ok = False
    if not ok:
        raise ValueError(f"{name}: must be a {'positive ' if positive else ''}finite number, "
                         f"got {v!r}")
    return float(v)


def check_integer(name, v, low=1) -> int:
    """``v`` as an int >= ``low``, or a ValueError naming ``name``."""
    if not isinstance(v, numbers.Integral) or isinstance(v, (bool, np.bool_)) or v < low:
        raise ValueError(f"{name}: must be an integer >= {low}, got {v!r}")
    return int(v)


def check_flag(name, v) -> bool:
    """``v`` as a bool (True/False or numpy's), or a ValueError naming ``name``."""
    if not isinstance(v, (bool, np.bool_)):
        raise ValueError(f"{name}: must be True or False, got {v!r}")
    return bool(v)
