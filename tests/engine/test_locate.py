"""The two one-dimensional searches every located event uses (geardyn/engine/locate.py):
``root`` (Illinois, safeguarded by bisection) and ``bisect``, on functions whose zeros and
switches are known exactly."""
import math

import numpy as np
import pytest

from geardyn.engine.locate import bisect, root


def _counted(f):
    calls = []

    def g(x):
        calls.append(x)
        return f(x)
    return g, calls


@pytest.mark.parametrize("f, lo, hi, x_star", [
    (lambda x: math.cos(x) - x, 0.0, 1.0, 0.7390851332151607),   # the Dottie number
    (lambda x: x ** 3 - 2.0, 1.0, 2.0, 2.0 ** (1.0 / 3.0)),
    (lambda x: math.exp(x) - 10.0, 3.0, 0.0, math.log(10.0)),     # bracket given high-low
])
def test_root_brackets_the_known_zero_faster_than_bisection(f, lo, hi, x_star):
    g, calls = _counted(f)
    br = root(g, lo, hi, f(lo), f(hi), xtol=1e-13)
    assert abs(br.hi - br.lo) <= 1e-13 or br.f_lo == br.f_hi == 0.0
    assert min(br.lo, br.hi) - 1e-15 <= x_star <= max(br.lo, br.hi) + 1e-15
    assert abs(br.best() - x_star) <= 1e-13
    assert not br.failed and br.converged and br.evaluations == len(calls)
    # the values at the ends are f's own there (not the Illinois-halved ones)
    assert br.f_lo == f(br.lo) and br.f_hi == f(br.hi)
    # the sign of each end is kept: lo keeps the start's sign at lo
    assert np.sign(br.f_lo) in (np.sign(f(lo)), 0.0)
    # never worse than bisection, which needs log2(|hi - lo| / xtol) = 44-45 evaluations
    # here (measured: 10, 16, 29 - a zero close to one end costs the most, the trials
    # being kept 1e-3 of the width off the ends)
    assert br.evaluations <= math.ceil(math.log2(abs(hi - lo) / 1e-13))


def test_root_scale_and_max_iter():
    f = lambda x: x - 0.3         # noqa: E731
    br = root(f, 0.0, 1.0, f(0.0), f(1.0), xtol=1e-6, scale=1e3)   # |hi - lo| <= 1e-9
    assert abs(br.hi - br.lo) <= 1e-9 and abs(br.best() - 0.3) <= 1e-9
    br = root(lambda x: math.tanh(50 * (x - 0.61)), 0.0, 1.0, math.tanh(-30.5),
              math.tanh(19.5), xtol=1e-15, max_iter=3)
    assert br.evaluations == 3 and abs(br.hi - br.lo) > 1e-15 and not br.failed
    assert not br.converged                  # out of evaluations: said, not hidden


def test_root_exact_zero_and_failures():
    br = root(lambda x: 0.0 if x == 0.5 else x - 0.5, 0.0, 1.0, -0.5, 0.5, xtol=1e-12)
    assert br.lo == br.hi == 0.5 and br.f_lo == br.f_hi == 0.0 and br.evaluations == 1
    # no value on a part of the bracket: the middle is tried instead
    f = lambda x: None if 0.2 < x < 0.3 else x - 0.7    # noqa: E731
    g, calls = _counted(f)
    br = root(g, 0.0, 1.0, -0.7, 0.3, xtol=1e-12)
    assert not br.failed and abs(br.best() - 0.7) <= 1e-12
    # no value anywhere inside: reported, the last bracket with values kept
    br = root(lambda x: None, 0.0, 1.0, -1.0, 1.0, xtol=1e-12)
    assert br.failed and not br.converged and (br.lo, br.hi) == (0.0, 1.0)
    assert br.evaluations == 2


def test_bisect_halves_to_the_known_switch():
    before, after, n, answered = bisect(lambda x: x >= 0.3125 + 1e-3, 0.0, 1.0, 1e-6)
    assert answered and before < 0.3135 <= after and after - before <= 1e-6
    assert n == math.ceil(math.log2(1.0 / 1e-6))
    # no answer ends the bisection, reported
    before, after, n, answered = bisect(lambda x: None, 0.0, 1.0, 1e-6)
    assert not answered and (before, after, n) == (0.0, 1.0, 1)
