"""Parameters (Tables 2-4): SI values, overrides by name, rigid-body load balance
(docs/model.md, section 10) and every validation error naming its parameter."""
import dataclasses
import math

import numpy as np
import pytest

from geardyn import Driveline, Parameters, paper_parameters
from geardyn.driveline.parameters import MAX_IMBALANCE

P = paper_parameters()

# Table 4 typed from the paper
TABLE4 = {"I": (75.0, 57.9, 3.9, 57.3), "II": (11.9, 9.2, 3.1, 189.0),
          "III": (48.4, 37.4, 2.5, 114.6), "IV": (30.8, 23.8, 7.2, 143.2)}


def balance(T_m, T_Di, T_Do, T_Du, T_DVE2, R_ie=35.5e-3, R_oe=46.0e-3, R_iu=45.9e-3,
            R_ou=35.6e-3):
    """Work of the mean loads on the rigid-body mode of Eqs. (1a-f): a rotation theta_f =
    theta_h = theta_i = 1 turns the unloaded gear by -R_iu/R_ou and the output shaft and
    vehicle by -R_ie/R_oe; the drags of Eqs. (1c-f) are -T_Di, +T_Du, +T_Do, +T_DVE2."""
    return T_m - T_Di + T_Du * (-R_iu / R_ou) + (T_Do + T_DVE2) * (-R_ie / R_oe)


def test_table_values_in_si_units():
    assert (P.I_f, P.I_h, P.I_ie, P.I_ou, P.I_OG, P.I_VE2) == (
        1.38e-1, 5.76e-3, 4.53e-3, 5.23e-4, 7.80e-3, 3.27)
    assert (P.k_i, P.k_VE2, P.k_g) == (10000.0, 663.0, 2.7e8)
    np.testing.assert_allclose([P.R_ie, P.R_oe, P.R_iu, P.R_ou],
                               [0.0355, 0.0460, 0.0459, 0.0356], rtol=1e-15)
    assert P.k_C == (10.1, 61.8, 595.8, 1838.0) and P.k_C4 == 1838.0
    assert P.H == (0.98, 1.96, 19.6, 26.5)
    assert P.phi_p == (0.05, 0.16, 0.30, 0.39)
    assert P.phi_n == (0.04, 0.05, 0.09, 0.15)  # magnitudes (docs/model.md, section 4)
    assert P.b == pytest.approx(1e-4, rel=1e-15)
    assert (P.sigma_C, P.sigma_H, P.sigma_g) == (1e2, 0.1, 1e10)
    assert (P.T_m, P.T_p, P.phi_E) == (168.9, 251.5, -1.93)
    assert (P.T_Pr1, P.T_Pr2, P.phi_Pr) == (0.0, 0.0, 0.0)
    assert P.zeta == 0.013 and paper_parameters(zeta=0.02).zeta == 0.02
    assert P.f_n == 60.6 and P.omega_n == pytest.approx(2 * math.pi * 60.6)
    assert P.n_stages == 4 and P.engine_orders == ()
    with pytest.raises(dataclasses.FrozenInstanceError):
        P.I_f = 1.0


@pytest.mark.parametrize("case", list(TABLE4))
def test_load_balance_closed_through_T_DVE2(case):
    T_Di, T_Do, T_Du, T_DVE2 = TABLE4[case]
    p = paper_parameters(case)
    assert (p.T_Di, p.T_Do, p.T_Du, p.T_DVE2_table, p.case) == (T_Di, T_Do, T_Du, T_DVE2, case)
    assert not p.T_DVE2_given
    assert abs(balance(p.T_m, p.T_Di, p.T_Do, p.T_Du, p.T_DVE2)) < 1e-12
    assert abs(p.imbalance) < 1e-12
    # Table 4 meets the balance to rounding only: a few hundredths of a N m
    assert 0.01 < abs(p.T_DVE2_adjustment) < 0.1
    assert p.T_DVE2_adjustment == pytest.approx(p.T_DVE2 - T_DVE2, abs=1e-15)
    # the Table 4 value itself leaves a small imbalance, accepted when given explicitly
    q = paper_parameters(case, T_DVE2=T_DVE2)
    assert q.T_DVE2_given and q.T_DVE2 == T_DVE2
    assert q.imbalance == pytest.approx(balance(168.9, T_Di, T_Do, T_Du, T_DVE2), rel=1e-12)
    assert 0.01 < abs(q.imbalance) < MAX_IMBALANCE


def test_adjustments_of_the_paper_cases():
    # closing T_DVE2 computed by hand from Interpretation 10 with Table 2 radii
    for case, (T_Di, T_Do, T_Du, _) in TABLE4.items():
        expected = (168.9 - T_Di - T_Du * 45.9 / 35.6) * 46.0 / 35.5 - T_Do
        assert paper_parameters(case).T_DVE2 == pytest.approx(expected, rel=1e-13)
    assert paper_parameters("IV").T_DVE2_adjustment == pytest.approx(-0.0824, abs=1e-4)


@pytest.mark.parametrize("ratio", [0.5, 1.0, 1.35, 2.0])
def test_fig11_T_Du_sweep_recloses_via_T_DVE2(ratio):
    base = paper_parameters()
    p = paper_parameters(T_Du=ratio * 7.2)
    assert p.T_Du == ratio * 7.2 and not p.T_DVE2_given
    assert abs(p.imbalance) < 1e-12
    # each extra N m on the unloaded gear takes R_iu/R_ou * R_oe/R_ie N m off the vehicle
    dT = (ratio - 1.0) * 7.2
    assert p.T_DVE2 - base.T_DVE2 == pytest.approx(-dT * (45.9 / 35.6) * (46.0 / 35.5),
                                                   abs=1e-10)
    r = base.replace(T_Du=ratio * 7.2)
    assert r == p


@pytest.mark.parametrize("name, value", [("T_Di", 40.0), ("T_Do", 10.0), ("T_m", 150.0)])
def test_other_load_changes_reclose(name, value):
    p = paper_parameters(**{name: value})
    assert getattr(p, name) == value
    assert abs(p.imbalance) < 1e-12
    assert abs(p.T_DVE2_adjustment) > 1.0  # a real change, visible on the object


def test_replace_keeps_explicit_T_DVE2():
    p = paper_parameters(T_DVE2=143.15)
    q = p.replace(I_f=0.1433, k_C4=1562.3, zeta=0.015)
    assert q.T_DVE2 == 143.15 and q.T_DVE2_given
    assert (q.I_f, q.k_C4, q.zeta) == (0.1433, 1562.3, 0.015)
    # small load changes keep the explicit value and report the imbalance
    q = p.replace(T_Du=7.3)
    assert q.T_DVE2 == 143.15
    assert q.imbalance == pytest.approx(balance(168.9, 30.8, 23.8, 7.3, 143.15), rel=1e-12)
    # a large one is refused since every load is now explicit
    with pytest.raises(ValueError, match=r"^T_DVE2: .*imbalance"):
        p.replace(T_Du=1.35 * 7.2)
    # a closed object stays closed through replace
    c = paper_parameters().replace(I_ou=4.61e-4)
    assert not c.T_DVE2_given and abs(c.imbalance) < 1e-12


@pytest.mark.parametrize("name, value, check", [
    ("T_Di", 35.0, lambda p: p.T_Di == 35.0),
    ("T_Do", 20.0, lambda p: p.T_Do == 20.0),
    ("T_Du", 9.72, lambda p: p.T_Du == 9.72),
    ("T_DVE2", 143.1, lambda p: p.T_DVE2 == 143.1 and p.T_DVE2_given),
    ("zeta", 0.015, lambda p: p.zeta == 0.015),
    ("I_f", 0.1434, lambda p: p.I_f == 0.1434),
    ("I_ou", 4.97e-4, lambda p: p.I_ou == 4.97e-4),
    ("k_C4", 1279.2, lambda p: p.k_C == (10.1, 61.8, 595.8, 1279.2) and p.k_C4 == 1279.2),
    ("b", 0.08e-3, lambda p: p.b == 0.08e-3),
    ("T_p", 200.0, lambda p: p.T_p == 200.0),
    ("sigma_g", math.inf, lambda p: p.sigma_g == math.inf),
    ("engine_orders", [(2.0, 30.0, 0.5)], lambda p: p.engine_orders == ((2.0, 30.0, 0.5),)),
])
def test_overrides_by_name(name, value, check):
    for p in (paper_parameters(**{name: value}), P.replace(**{name: value})):
        assert check(p)
        # every other table value unchanged
        for f in ("I_h", "I_ie", "I_OG", "I_VE2", "k_i", "k_VE2", "k_g", "R_ie", "H", "phi_p"):
            assert getattr(p, f) == getattr(P, f)
    assert P.replace(**{name: value}) == paper_parameters(**{name: value})


def test_as_dict_carries_balance_bookkeeping():
    d = paper_parameters(T_Du=9.72).as_dict()
    assert d["T_Du"] == 9.72 and d["case"] == "IV" and d["T_DVE2_given"] is False
    assert abs(d["imbalance"]) < 1e-12 and d["T_DVE2_adjustment"] < -3.0
    assert d["k_C"] == [10.1, 61.8, 595.8, 1838.0]


# ------------------------------------------------------------------ validation
NONFINITE = [math.nan, math.inf, -math.inf]
POSITIVE_NAMES = ["I_f", "I_h", "I_ie", "I_ou", "I_OG", "I_VE2", "k_i", "k_VE2", "k_g",
                  "R_ie", "R_oe", "R_iu", "R_ou", "b"]


@pytest.mark.parametrize("name", POSITIVE_NAMES)
@pytest.mark.parametrize("value", NONFINITE + [0.0, -1e-3])
def test_inertia_stiffness_radius_backlash_must_be_finite_positive(name, value):
    with pytest.raises(ValueError, match=rf"^{name}: must be (a finite number|positive)"):
        paper_parameters(**{name: value})
    with pytest.raises(ValueError, match=rf"^{name}:"):
        P.replace(**{name: value})


@pytest.mark.parametrize("name", ["T_Di", "T_Do", "T_Du", "T_m", "T_p", "phi_E", "T_Pr1"])
def test_loads_must_be_finite(name):
    with pytest.raises(ValueError, match=rf"^{name}: must be a finite number"):
        paper_parameters(**{name: math.nan})


@pytest.mark.parametrize("value", [0.0, -1.0, math.nan])
@pytest.mark.parametrize("name", ["sigma_C", "sigma_H", "sigma_g"])
def test_smoothing_factors_positive(name, value):
    with pytest.raises(ValueError, match=rf"^{name}: smoothing factor"):
        paper_parameters(**{name: value})


@pytest.mark.parametrize("stage", [0, 3])
@pytest.mark.parametrize("value", [0.0, -5.0, math.nan])
def test_clutch_stage_stiffness_positive(stage, value):
    k = list(P.k_C)
    k[stage] = value
    with pytest.raises(ValueError, match=rf"^k_C\[{stage}\]:"):
        paper_parameters(k_C=k)
    if stage == 3:
        with pytest.raises(ValueError, match=r"^k_C\[3\]:"):
            paper_parameters(k_C4=value)


@pytest.mark.parametrize("value", [0.0, 1.0, -0.01, 1.3, math.nan, math.inf])
def test_zeta_in_open_unit_interval(value):
    with pytest.raises(ValueError, match=r"^zeta:"):
        paper_parameters(zeta=value)
    with pytest.raises(ValueError, match=r"^zeta:"):
        P.replace(zeta=value)


@pytest.mark.parametrize("name, seq", [
    ("phi_p", (0.05, 0.30, 0.16, 0.39)),
    ("phi_p", (0.05, 0.16, 0.16, 0.39)),
    ("phi_p", (0.0, 0.16, 0.30, 0.39)),
    ("phi_n", (0.04, 0.09, 0.05, 0.15)),
    ("phi_n", (-0.04, -0.05, -0.09, -0.15)),  # Table 3 positions instead of magnitudes
])
def test_transition_angles_increasing(name, seq):
    with pytest.raises(ValueError, match=rf"^{name}: transition angle magnitudes must be "
                                         "positive and strictly increasing"):
        paper_parameters(**{name: seq})


@pytest.mark.parametrize("name", ["H", "phi_p", "phi_n"])
def test_stage_arrays_equal_length(name):
    short = getattr(P, name)[:3]
    with pytest.raises(ValueError, match=rf"^{name}: has 3 stages but k_C has 4"):
        paper_parameters(**{name: short})
    with pytest.raises(ValueError, match=r"^H: has 4 stages but k_C has 3"):
        paper_parameters(k_C=P.k_C[:3])


def test_negative_hysteresis_refused():
    with pytest.raises(ValueError, match=r"^H\[1\]:"):
        paper_parameters(H=(0.98, -1.0, 19.6, 26.5))


@pytest.mark.parametrize("name", ["foo", "k_C5", "I_F"])  # T_DVE2_table, _given: test_messages
def test_unknown_names(name):
    with pytest.raises(ValueError, match=rf"^{name}: unknown parameter name"):
        paper_parameters(**{name: 1.0})
    with pytest.raises(ValueError, match=rf"^{name}: unknown parameter name"):
        P.replace(**{name: 1.0})


def test_case_cannot_be_relabelled():
    with pytest.raises(ValueError, match=r"^case:"):
        P.replace(case="I")
    with pytest.raises(ValueError, match=r"^case:"):
        paper_parameters("V")


def test_imbalance_limit_when_every_load_is_explicit():
    closing = P.T_DVE2
    lever = 35.5 / 46.0  # imbalance per N m of T_DVE2
    ok = paper_parameters(T_DVE2=closing + 0.99 * MAX_IMBALANCE / lever)
    assert ok.imbalance == pytest.approx(-0.99 * MAX_IMBALANCE, rel=1e-9)
    for sign in (+1, -1):
        with pytest.raises(ValueError, match=r"^T_DVE2: drag loads leave a rigid-body "
                                             r"imbalance of [-0-9.]+ N m"):
            paper_parameters(T_DVE2=closing + sign * 1.01 * MAX_IMBALANCE / lever)
    # with the Table 4 Case III vehicle load but Case I shaft drags: far off balance
    with pytest.raises(ValueError, match=r"^T_DVE2:"):
        paper_parameters("I", T_DVE2=114.6)


def test_engine_orders_validated():
    with pytest.raises(ValueError, match=r"^engine_orders:"):
        paper_parameters(engine_orders=[(0.0, 10.0, 0.0)])
    with pytest.raises(ValueError, match=r"^engine_orders:"):
        paper_parameters(engine_orders=[(2.0, 10.0)])


def test_numpy_scalars_accepted():
    p = paper_parameters(I_f=np.float32(0.1433), T_Du=np.float64(9.72), k_C4=np.int64(1600))
    assert p.I_f == pytest.approx(0.1433, rel=1e-7) and p.k_C4 == 1600.0
    assert isinstance(Driveline(p).natural_frequencies(), np.ndarray)


def test_parameters_type():
    assert isinstance(P, Parameters)
