"""Property-based tests (hypothesis) of the inputs of paper_parameters, Parameters.replace
and the public entry points: any value either works or raises a ValueError / TypeError
that names the argument the user typed.

Kept fast: the entry points are called with cheap settings (a tiny frequency range, a
few tracer points, one NS period), and the fuzzed values of numeric arguments are
invalid ones (non-numbers, non-finite, zero, negative), which are refused before any
work; valid values of the other arguments cost milliseconds.
"""
import dataclasses
import math
import re

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import geardyn
from geardyn import Parameters, paper_parameters

P = paper_parameters()
FIELDS = [f.name for f in dataclasses.fields(Parameters)]
ALIASES = {"k_C4": ("k_C[3]",), "H4": ("H[3]",)}
FAST = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])
FEW = settings(max_examples=25, deadline=None, derandomize=True,
               suppress_health_check=[HealthCheck.too_slow])

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-10**6, 10**6), st.integers(10**300, 10**400),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=4),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, 1e-300, 1e300]),
    st.builds(np.float64, st.floats(allow_nan=True, allow_infinity=True)),
    st.builds(lambda x: np.array(x), st.floats(-10, 10)))
values = st.one_of(
    scalars,
    st.lists(scalars, max_size=5), st.tuples(scalars, scalars, scalars),
    st.lists(st.tuples(scalars, scalars, scalars), max_size=3),
    st.dictionaries(st.text(max_size=3), scalars, max_size=2),
    st.builds(np.asarray, st.lists(st.floats(-5, 5), min_size=1, max_size=6)),
    st.builds(lambda n: np.ones((n, 2)), st.integers(1, 3)))
# values a numeric argument that must be positive can never take
not_positive = st.one_of(
    st.none(), st.booleans(), st.text(max_size=4), st.lists(st.floats(), max_size=3),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=1),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, -1e-9, 0, -3]),
    st.floats(max_value=0.0), st.integers(max_value=0))


def _names_it(msg: str, names) -> bool:
    return any(re.search(r"(?<![A-Za-z0-9_])" + re.escape(n) + r"(?![A-Za-z0-9_])", msg)
               for n in names)


def _check(call, names):
    """``call()`` works, or raises ValueError/TypeError naming one of ``names``."""
    try:
        call()
    except (ValueError, TypeError) as exc:
        assert _names_it(str(exc), names), f"{type(exc).__name__}: {exc} (names {names})"


# ------------------------------------------------------------------------ parameters
@FAST
@given(name=st.sampled_from(FIELDS + list(ALIASES) + ["zeta", "case", "k_C5"]), value=values)
def test_paper_parameters_any_value_works_or_is_named(name, value):
    names = (name,) + ALIASES.get(name, ())
    _check(lambda: isinstance(paper_parameters(**{name: value}), Parameters), names)


@FAST
@given(changes=st.dictionaries(st.sampled_from(FIELDS + list(ALIASES)), values,
                               min_size=1, max_size=3))
def test_replace_any_values_work_or_one_is_named(changes):
    names = tuple(changes) + sum((ALIASES.get(n, ()) for n in changes), ())
    # a combination of loads and radii may be named by the field it breaks
    names += ("T_DVE2",) if "T_DVE2" in changes else ()
    _check(lambda: P.replace(**changes), names)


@FAST
@given(case=values)
def test_case_any_value(case):
    _check(lambda: paper_parameters(case), ("case",))


# ------------------------------------------------------------------------ entry points
# (three points do not reach wbar_end: warn=False, the warning is tested elsewhere)
HBM = dict(wbar_start=0.8, wbar_end=0.801, nmax=1, eta=1, stability=False, max_points=3,
           warn=False)


@FEW
@given(arg=st.sampled_from(["wbar_start", "wbar_end", "nmax", "eta", "max_points", "ds_max",
                            "tol", "max_iter"]), value=not_positive)
def test_hbm_response_numeric_arguments(arg, value):
    kw = dict(HBM, **{arg: value})
    with pytest.raises((ValueError, TypeError)) as exc:
        geardyn.hbm_response(P, **kw)
    assert _names_it(str(exc.value), (arg,)), str(exc.value)


@FEW
@given(arg=st.sampled_from(["stability", "verify", "quadrature", "symmetry", "progress",
                            "nt", "X0", "warn"]), value=values)
def test_hbm_response_other_arguments(arg, value):
    _check(lambda: geardyn.hbm_response(P, **dict(HBM, **{arg: value})), (arg,))


@FEW
@given(name=st.from_regex(r"[a-z][a-z_]{0,8}", fullmatch=True), value=st.integers(1, 5))
def test_misspelt_solver_options_are_named(name, value):
    _check(lambda: geardyn.hbm_response(P, **dict(HBM, **{name: value})), (name,))
    _check(lambda: geardyn.simulate_sweep(P, [0.9], progress=False, max_periods=2,
                                          **{name: value}), (name,))


@FEW
@given(arg=st.sampled_from(["wbar_start", "wbar_end", "direction", "response", "warn"]),
       value=st.one_of(not_positive, values))
def test_hbm_sweep_arguments(arg, value):
    kw = dict(wbar_start=0.8, wbar_end=0.801, direction="up", nmax=1, eta=1, max_points=3,
              warn=False)
    kw[arg] = value
    _check(lambda: geardyn.hbm_sweep(P, **kw), (arg,))


@FEW
@given(arg=st.sampled_from(["wbar", "periods", "samples_per_period", "tol", "h"]),
       value=not_positive)
def test_simulate_numeric_arguments(arg, value):
    kw = dict(wbar=0.9, periods=1, samples_per_period=8, tol=1e-4, method="RK4", h=1e-3)
    kw[arg] = value
    if arg == "h" and value is None:
        return   # h=None is the adaptive default (with RK4: refused, naming h)
    with pytest.raises((ValueError, TypeError)) as exc:
        geardyn.simulate(P, **kw)
    assert _names_it(str(exc.value), (arg,)), str(exc.value)


@FEW
@given(arg=st.sampled_from(["x0", "method"]), value=values)
def test_simulate_other_arguments(arg, value):
    kw = dict(wbar=0.9, periods=1, samples_per_period=8, tol=1e-3)
    kw[arg] = value
    _check(lambda: geardyn.simulate(P, **kw), (arg,))


@FEW
@given(arg=st.sampled_from(["wbar", "direction", "x0", "progress", "tol", "max_periods",
                            "confirm", "accelerate"]), value=values)
def test_simulate_sweep_arguments(arg, value):
    kw = dict(wbar=[0.9], direction="up", progress=False, max_periods=2, tol=1e-3,
              accelerate=False)
    if arg in ("tol", "max_periods", "confirm") and isinstance(value, (int, float)) and \
            not isinstance(value, bool) and math.isfinite(value) and value > 0:
        return   # a valid tolerance or budget: a real simulation, not an input check
    kw[arg] = value
    _check(lambda: geardyn.simulate_sweep(P, **kw), (arg,))


@FEW
@given(arg=st.sampled_from(["parameter", "ratio_start", "ratio_end", "wbar", "nmax", "eta",
                            "freq_range", "max_legs", "max_points", "end_starts", "ds_max",
                            "tol", "warn"]),
       value=not_positive)
def test_bifurcation_arguments_refused_before_any_work(arg, value):
    if arg in ("end_starts", "warn") and isinstance(value, bool):
        return   # valid: a whole diagram, not an input check
    kw = dict(parameter="T_Du", ratio_start=0.9, ratio_end=1.1)
    kw[arg] = value
    with pytest.raises((ValueError, TypeError)) as exc:
        geardyn.bifurcation(P, **kw)
    assert _names_it(str(exc.value), (arg,)) or \
        (arg.startswith("ratio") and "ratio_start, ratio_end" in str(exc.value)), exc.value


@FEW
@given(df=values, side=values)
def test_thresholds_inputs(df, side):
    with pytest.raises((ValueError, TypeError)) as exc:
        geardyn.thresholds(df, side)
    assert _names_it(str(exc.value), ("df", "side")), str(exc.value)
    rows = pd.DataFrame({"ratio": [0.9, 1.1], "d4_min": [0.1, 0.1]})
    table = geardyn.Diagram(table=rows, b=1e-4, parameter="T_Du")
    # the rows alone are no diagram: refused naming the argument
    with pytest.raises(TypeError, match=r"^df: expected the result of geardyn.bifurcation"):
        geardyn.thresholds(rows, "above")
    if not (isinstance(side, str) and side in ("above", "below")):
        with pytest.raises(ValueError, match="side"):
            geardyn.thresholds(table, side)
