"""An entry point whose traced branch, diagram or orbit family stops before the end of the
requested range warns: one UserWarning naming the entry point, where the result stopped
(the value reached and the requested range) and why (the tracer's stop reason), pointing
at the caller's line, unless ``warn=False``; a complete result is silent, and ``warn`` is
checked like the other flags.

The HBM case is the issue's: Case IV with b = 1e-2 m traced over 0.8 -> 1.05 reaches
w_bar ~ 0.920 and turns back out of the range at 0.796. Its trace does not depend on the
per-point work (stability, return check, measures), which is switched off to keep it at
~1 s.
"""
import warnings

import numpy as np
import pytest

import geardyn
from geardyn.driveline import maps
from geardyn.driveline.orbits import orbit_bifurcation, orbit_response

P = geardyn.paper_parameters("IV", zeta=0.013)
B1E2 = geardyn.paper_parameters(b=1e-2)
TRACE_ONLY = dict(stability=False, verify=False, measures=False)
# the double-sided period-1 orbit at w_bar = 0.9 (tests/driveline/test_true_orbits.py)
Y_DOUBLE = np.array([2.21191e-01, 1.25927e-02, -3.76778e-05, 6.35539e-05, -2.91166e-01,
                     -2.32551e+01, 5.81225e+00, -3.23988e-02, 8.13513e-04, -8.71306e+00])
# a bifurcation diagram cut short: three points per curve and direction
SHORT_DIAGRAM = dict(nmax=2, eta=1, end_starts=False, max_points=3)


def user_warnings(call):
    """(result of ``call()``, the UserWarnings it emitted)."""
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        out = call()
    return out, [w for w in rec if issubclass(w.category, UserWarning)]


def silent(call):
    """``call()``, failing on any UserWarning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        return call()


def the_warning(rec):
    assert len(rec) == 1, [str(w.message) for w in rec]
    assert rec[0].filename == __file__, rec[0].filename     # the caller's line
    return str(rec[0].message)


# ---------------------------------------------------------------------------- HBM
def test_hbm_response_that_stops_early_warns():
    df, rec = user_warnings(lambda: geardyn.hbm_response(B1E2, 0.8, 1.05, **TRACE_ONLY))
    lam = np.asarray(df.branch.lam, float)
    assert not df.completed
    assert 0.91 < lam.max() < 0.93 and 0.79 < lam[-1] < 0.80      # the numbers
    msg = the_warning(rec)
    assert msg.startswith("hbm_response: ")
    assert f"reached w_bar = {lam.max():.5g} of the requested 0.8 -> 1.05" in msg
    assert f"ended at w_bar = {lam[-1]:.5g}" in msg
    assert df.stop_reason in msg and "warn=False" in msg


def test_hbm_response_warn_false_is_silent_and_the_same():
    quiet = silent(lambda: geardyn.hbm_response(B1E2, 0.8, 1.05, warn=False, **TRACE_ONLY))
    loud, rec = user_warnings(lambda: geardyn.hbm_response(B1E2, 0.8, 1.05, **TRACE_ONLY))
    assert len(rec) == 1 and not quiet.completed
    assert quiet.stop_reason == loud.stop_reason
    assert np.array_equal(quiet["wbar"].to_numpy(), loud["wbar"].to_numpy())
    assert np.array_equal(quiet["d4_max"].to_numpy(), loud["d4_max"].to_numpy())


def test_complete_hbm_response_is_silent():
    df = silent(lambda: geardyn.hbm_response(P, 0.8, 0.85, nmax=3, eta=1, **TRACE_ONLY))
    assert df.completed


def test_hbm_sweep_warns_once_for_its_branch():
    """Traced by the sweep: one warning, the sweep's (hbm_response is told not to);
    passed as ``response``: the sweep warns for the branch it reads as well."""
    sw, rec = user_warnings(lambda: geardyn.hbm_sweep(B1E2, 0.8, 1.05, "up", stability="hill",
                                                      verify=False, measures=False))
    lam = np.asarray(sw.branch.lam, float)
    msg = the_warning(rec)
    assert msg.startswith("hbm_sweep: the HBM branch of the sweep reached "
                          f"w_bar = {lam.max():.5g} of the requested 0.8 -> 1.05")
    assert sw.stop_reason in msg
    resp = geardyn.hbm_response(B1E2, 0.8, 1.05, warn=False, **TRACE_ONLY)
    # a verdict is all the sweep needs; the trace is the same
    resp = resp.replace(table=resp.to_frame().assign(stable=True))
    _, rec = user_warnings(lambda: geardyn.hbm_sweep(B1E2, 0.8, 1.05, "up", response=resp))
    assert the_warning(rec).startswith("hbm_sweep: ")
    silent(lambda: geardyn.hbm_sweep(B1E2, 0.8, 1.05, "up", response=resp, warn=False))


# ----------------------------------------------------------------- bifurcation diagram
def test_bifurcation_cut_short_warns_naming_the_curve_ends():
    df, rec = user_warnings(lambda: geardyn.bifurcation(P, "T_Du", 0.9, 1.1,
                                                        **SHORT_DIAGRAM))
    assert not df.completed
    msg = the_warning(rec)
    assert msg.startswith("bifurcation: the T_Du diagram at w_bar = 0.9 is incomplete over "
                          "the requested ratio 0.9 -> 1.1: ")
    m = df.curves[0]
    assert f"curve {m['curve']} towards 0.9 stopped at ratio = {m['ends'][0]:.5g}: " in msg
    assert f"curve {m['curve']} towards 1.1 stopped at ratio = {m['ends'][1]:.5g}: " in msg
    assert "max_points=3 reached" in msg
    silent(lambda: geardyn.bifurcation(P, "T_Du", 0.9, 1.1, warn=False, **SHORT_DIAGRAM))


def test_complete_bifurcation_is_silent():
    df = silent(lambda: geardyn.bifurcation(P, "T_Du", 0.9, 1.1, nmax=2, eta=1,
                                            end_starts=False))
    assert df.completed


def test_map_task_of_an_incomplete_diagram_does_not_warn():
    """A two-parameter map's task records an incomplete diagram in its column
    (``completed``, ``reason``) and warns nothing."""
    out = silent(lambda: maps.parameter_task(P, "T_Du", 1.0, "k_C4", [0.95, 1.0, 1.05], 0.9,
                                             verify=False, stability="hill",
                                             **SHORT_DIAGRAM))
    assert not out["completed"] and "max_points=3 reached" in out["reason"]


# ------------------------------------------------------------------------- orbits
def test_orbit_response_cut_short_warns():
    df, rec = user_warnings(lambda: orbit_response(P, 0.9, 0.9001, y0=Y_DOUBLE, switch=False,
                                                   max_points=2))
    assert not df.completed
    msg = the_warning(rec)
    br = df.branches[0]
    assert msg.startswith("orbit_response: 1 of 1 branches stopped inside the requested "
                          "w_bar 0.9 -> 0.9001: ")
    assert (f"branch 0 (period 1, w_bar {br['lam_first']:.5g} -> {br['lam_last']:.5g}): "
            f"{br['stop_reason']}") in msg
    silent(lambda: orbit_response(P, 0.9, 0.9001, y0=Y_DOUBLE, switch=False, max_points=2,
                                  warn=False))


def test_orbit_response_without_a_start_warns():
    df, rec = user_warnings(lambda: orbit_response(P, 0.9, 0.91, y0=Y_DOUBLE * 1.5,
                                                   start_max_iter=1))
    assert len(df) == 0
    assert the_warning(rec).startswith(
        "orbit_response: no orbit was traced over the requested w_bar 0.9 -> 0.91: "
        + df.stop_reasons[0])


def test_orbit_bifurcation_cut_short_warns_and_complete_is_silent():
    kw = dict(wbar=0.85, switch=False)
    df, rec = user_warnings(lambda: orbit_bifurcation(P, "k_C4", 1.0, 1.01, max_points=2,
                                                      **kw))
    assert not df.completed
    assert the_warning(rec).startswith("orbit_bifurcation: 1 of 1 branches stopped inside "
                                       "the requested ratio 1 -> 1.01: branch 0")
    df = silent(lambda: orbit_bifurcation(P, "k_C4", 1.0, 1.01, **kw))
    assert df.completed


# ----------------------------------------------------------------------- the flag
@pytest.mark.parametrize("value", ["yes", 1, None, [True]])
@pytest.mark.parametrize("call", [
    lambda w: geardyn.hbm_response(P, 0.8, 0.81, warn=w),
    lambda w: geardyn.hbm_sweep(P, 0.8, 0.81, warn=w),
    lambda w: geardyn.bifurcation(P, "T_Du", 0.9, 1.1, warn=w),
    lambda w: orbit_response(P, 0.9, 0.91, warn=w),
    lambda w: orbit_bifurcation(P, "k_C4", 1.0, 1.01, warn=w),
], ids=["hbm_response", "hbm_sweep", "bifurcation", "orbit_response", "orbit_bifurcation"])
def test_warn_must_be_a_flag(call, value):
    with pytest.raises(ValueError, match=r"^warn: must be True or False, got "):
        call(value)
