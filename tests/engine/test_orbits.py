"""The generic shooting-continuation engine (geardyn.engine.orbits) on analytic maps.

Hénon map x' = 1 - a x^2 + y, y' = b x (Hénon 1976, Commun. Math. Phys. 50, 69-77), a
the continuation parameter. Closed forms used below (derived in the test docstrings):

* fixed points x = [-(1 - b) +- sqrt((1 - b)^2 + 4 a)] / (2 a), a saddle-node (fold) at
  a = -(1 - b)^2 / 4, the period doubling of the fixed point at a = 3 (1 - b)^2 / 4;
* the period-2 orbit x1 + x2 = (1 - b) / a, x1 x2 = ((1 - b)^2 - a) / a^2, its
  monodromy J(x2) J(x1) with trace 4 a^2 x1 x2 + 2 b and determinant b^2, hence its
  doubling (a multiplier -1: 1 + trace + b^2 = 0) at a = (1 - b)^2 + (1 + b)^2 / 4
  (b = 0, the quadratic map x' = 1 - a x^2: a = 3/4 and 5/4).

The later doublings of the quadratic map are compared with the logistic map's
r_k = 3.449490, 3.544090, 3.564407, 3.568759, 3.569692 (Feigenbaum 1978, J. Stat. Phys.
19, 25-52; the usual tables, e.g. Peitgen, Jürgens & Saupe, Chaos and Fractals, 2004,
Table 11.2) through a = r (r - 2) / 4, and the measured ratios with Feigenbaum's
delta = 4.669201609. Neimark-Sacker: the delayed logistic map x' = y, y' = a y (1 - x),
whose fixed point has the multipliers of [[0, 1], [1 - a, 1]], on the unit circle at a = 2
with arg mu = pi/3.
"""
import numpy as np
import pytest

from geardyn.engine import orbits as ob

FEIGENBAUM = 4.669201609


def henon_fixed_point(a, b, sign=1.0):
    x = (-(1 - b) + sign * np.sqrt((1 - b) ** 2 + 4 * a)) / (2 * a)
    return np.array([x, b * x])


def pd_events(fam, period):
    return [e for e in fam.events if e["type"] == "pd" and e["period"] == period]


@pytest.fixture(scope="module")
def henon_cascade():
    b = 0.3
    fam = ob.continue_orbits(ob.henon(b), henon_fixed_point(0.2, b), 0.2, 1.08,
                             lam_scale=0.1, children="first_pd", max_period=256,
                             locate_tol=1e-12)
    return b, fam


def test_henon_fixed_point_doubling_exact(henon_cascade):
    """The fixed point doubles at a = 3 (1 - b)^2 / 4: located to 1e-10, multiplier -1."""
    b, fam = henon_cascade
    (ev,) = pd_events(fam, 1)
    exact = 3 * (1 - b) ** 2 / 4
    assert abs(ev["lam"] - exact) < 1e-10, (ev["lam"], exact)
    assert ev["located"] and ev["lam_error_bound"] < 1e-11
    assert abs(ev["multiplier"] + 1) < 1e-8
    # the critical eigenvector: J v = -v at the fixed point
    x = ev["y"][0]
    J = np.array([[-2 * ev["lam"] * x, 1.0], [b, 0.0]])
    v = ev["vector"] / np.linalg.norm(ev["vector"])
    assert np.allclose(J @ v, -v, atol=1e-8)
    # the period-1 branch itself reaches the end of the range, stable before the PD only
    main = fam.branches[0]
    assert main.completed and main.period == 1
    lam, st = main.lam, main.stable
    assert np.all(st[lam < exact - 1e-9]) and not np.any(st[lam > exact + 1e-9])


def test_henon_period2_doubling_closed_form(henon_cascade):
    """The switched period-2 branch: every point satisfies x1 + x2 = (1 - b)/a, it starts
    at the first PD and doubles again at a = (1 - b)^2 + (1 + b)^2 / 4 (to 1e-10)."""
    b, fam = henon_cascade
    br = next(x for x in fam.branches if x.period == 2)
    assert br.parent == 0 and abs(br.origin["lam"] - 3 * (1 - b) ** 2 / 4) < 1e-10
    a = br.lam[1:]
    x1 = np.array([q.y[0] for q in br.points[1:]])
    x2 = np.array([q.y[1] / b for q in br.points[1:]])   # y1 = b x2
    assert np.allclose(x1 + x2, (1 - b) / a, atol=1e-10)
    assert np.all(np.abs(x1 - x2) > 1e-3)                  # a true period-2 orbit
    (ev,) = pd_events(fam, 2)
    exact = (1 - b) ** 2 + (1 + b) ** 2 / 4
    assert abs(ev["lam"] - exact) < 1e-10, (ev["lam"], exact)


def test_henon_cascade_feigenbaum(henon_cascade):
    """b = 0.3: doublings followed to period 256; delta_k approaches 4.6692."""
    b, fam = henon_cascade
    (chain,) = fam.cascades
    assert chain["periods"] == [2 ** k for k in range(9)]
    r = np.array(chain["ratios"])
    assert abs(r[-1] - FEIGENBAUM) < 1e-3, r
    err = np.abs(r - FEIGENBAUM)
    assert np.all(err[3:] < err[2])                         # closer than the early ratios
    assert np.all(np.diff(chain["lam"]) > 0)


def test_quadratic_map_cascade_against_literature():
    """b = 0 (x' = 1 - a x^2): PDs at 3/4 and 5/4 exactly, then the logistic map's
    tabulated r_k converted to a = r (r - 2)/4 (6 decimals), ratios towards 4.669."""
    fam = ob.continue_orbits(ob.henon(0.0), henon_fixed_point(0.2, 0.0), 0.2, 1.5,
                             lam_scale=0.1, children="first_pd", max_period=64,
                             locate_tol=1e-12)
    chain = fam.cascades[0]
    a = np.array(chain["lam"])
    assert abs(a[0] - 0.75) < 1e-10 and abs(a[1] - 1.25) < 1e-10
    r_lit = np.array([3.544090, 3.564407, 3.568759, 3.569692])
    a_lit = r_lit * (r_lit - 2) / 4
    assert np.allclose(a[2:6], a_lit, atol=2e-6), (a[2:6], a_lit)
    ratios = np.array(chain["ratios"])
    assert len(ratios) >= 4
    assert abs(ratios[0] - 4.2337) < 1e-3                   # (5/4 - 3/4) / (a3 - 5/4)
    assert abs(ratios[-1] - FEIGENBAUM) < 3e-3
    assert np.all(np.diff(np.abs(ratios - FEIGENBAUM)) < 0)  # monotone approach


def test_henon_fold_exact():
    """Saddle-node at a = -(1 - b)^2 / 4: located to 1e-9, multiplier +1; past it the
    branch returns towards a = -0.05 on the other fixed point."""
    b = 0.3
    fam = ob.continue_orbits(ob.henon(b), henon_fixed_point(-0.05, b), -0.05, -0.2,
                             lam_scale=0.1, locate_tol=1e-11)
    folds = [e for e in fam.events if e["type"] == "fold"]
    assert len(folds) == 1
    exact = -(1 - b) ** 2 / 4
    assert abs(folds[0]["lam"] - exact) < 1e-9, (folds[0]["lam"], exact)
    assert abs(folds[0]["multiplier"] - 1) < 1e-6
    br = fam.branches[0]
    assert br.stop_reason.startswith("branch turned back out of the range")
    end = br.points[-1]
    assert abs(end.lam + 0.05) < 1e-12
    assert np.allclose(end.y, henon_fixed_point(-0.05, b, sign=-1.0), atol=1e-9)
    # the located fold point is a row of the branch, flagged
    assert sum(q.flag == "fold" for q in br.points) == 1


def test_neimark_sacker_delayed_logistic():
    fam = ob.continue_orbits(ob.delayed_logistic(), [1 / 3, 1 / 3], 1.5, 2.3, lam_scale=0.1,
                             locate_tol=1e-12)
    (ev,) = [e for e in fam.events if e["type"] == "ns"]
    assert abs(ev["lam"] - 2.0) < 1e-9
    assert abs(ev["angle"] - np.pi / 3) < 1e-6 and abs(ev["modulus"] - 1) < 1e-9
    assert not [e for e in fam.events if e["type"] in ("pd", "fold")]


def test_border_collision_is_not_a_smooth_doubling():
    """x' = a + (-x/2 if x < 0 else -2 x), y' = x/10: the fixed point crosses the kink at
    a = 0 and its multiplier jumps from -1/2 to -2 - a border-collision, not a period
    doubling of a smooth map. It is located (the test function changes sign there) but
    flagged smooth=False and not switched; the Hénon PDs are smooth."""
    def step(Y, a):
        x = Y[0]
        m = -0.5 if x < 0 else -2.0
        return np.array([a + m * x, 0.1 * x]), np.array([[m, 0.0], [0.1, 0.0]]), \
            np.array([1.0, 0.0])
    M = ob.ExplicitMap(step, 2)
    fam = ob.continue_orbits(M, [-0.2 / 1.5, -0.02 / 1.5], -0.2, 0.2, lam_scale=0.1)
    (ev,) = [e for e in fam.events if e["type"] == "pd"]
    assert abs(ev["lam"]) < 1e-8 and not ev["smooth"] and not ev["switched"]
    assert ev["jump"] > 1.0 and len(fam.branches) == 1 and not fam.cascades
    b = 0.3
    fam = ob.continue_orbits(ob.henon(b), henon_fixed_point(0.3, b), 0.3, 0.45, lam_scale=0.1,
                             switch=False)
    (ev,) = pd_events(fam, 1)
    assert ev["smooth"] and ev["jump"] < 1e-6 and ev["defect"] < 1e-6


def test_no_events_on_a_regular_branch():
    b = 0.3
    fam = ob.continue_orbits(ob.henon(b), henon_fixed_point(0.1, b), 0.1, 0.3,
                             lam_scale=0.1)
    assert fam.completed and not fam.events and len(fam.branches) == 1


def test_both_ways_from_an_interior_start():
    """A start inside the range is traced both ways and joined into one branch in
    increasing order, the PD located once."""
    b = 0.3
    fam = ob.continue_orbits(ob.henon(b), henon_fixed_point(0.3, b), 0.3, 0.5,
                             lam_range=(0.1, 0.5), lam_scale=0.1, switch=False)
    br = fam.branches[0]
    assert br.completed and br.lam[0] == pytest.approx(0.1) and br.lam[-1] == 0.5
    assert np.all(np.diff(br.lam) > 0)
    assert len(pd_events(fam, 1)) == 1


def test_explicit_map_derivatives_against_finite_differences():
    H = ob.henon(0.3)
    y, a, p = np.array([0.3, -0.1]), 1.0, 3
    mv = H.evaluate(y, a, p, "accurate")
    h = 1e-6
    J = np.column_stack([(H.evaluate(y + h * e, a, p).value
                          - H.evaluate(y - h * e, a, p).value) / (2 * h) for e in np.eye(2)])
    G = (H.evaluate(y, a + h, p).value - H.evaluate(y, a - h, p).value) / (2 * h)
    assert np.allclose(mv.dy, J, atol=1e-7) and np.allclose(mv.dlam, G, atol=1e-7)
    assert np.allclose(mv.iterates[-1], mv.value)


def test_failed_start_is_reported_not_used():
    fam = ob.continue_orbits(ob.henon(0.3), [50.0, 50.0], 1.2, 1.3, max_iter=3)
    assert not fam.completed
    assert fam.branches[0].stop_reason.startswith("no periodic orbit at the start")
    assert len(fam.branches[0]) == 0 and not fam.events


def test_options_and_ranges_are_validated():
    H = ob.henon(0.3)
    y = henon_fixed_point(0.2, 0.3)
    with pytest.raises(ValueError, match="^dss: unknown option"):
        ob.continue_orbits(H, y, 0.2, 0.3, dss=0.1)
    with pytest.raises(ValueError, match="^ds_min"):
        ob.continue_orbits(H, y, 0.2, 0.3, ds_min=-1.0)
    with pytest.raises(ValueError, match="^locate: unknown bifurcation kind"):
        ob.continue_orbits(H, y, 0.2, 0.3, locate=("pd", "hopf"))
    with pytest.raises(ValueError, match="^children"):
        ob.continue_orbits(H, y, 0.2, 0.3, children="all")
    with pytest.raises(ValueError, match="^lam_end: must differ"):
        ob.continue_orbits(H, y, 0.2, 0.2)
    with pytest.raises(ValueError, match="^lam_range"):
        ob.continue_orbits(H, y, 0.2, 0.3, lam_range=(0.25, 0.4))
    with pytest.raises(ValueError, match="^period"):
        ob.continue_orbits(H, y, 0.2, 0.3, period=0)
    with pytest.raises(ValueError, match="^y0"):
        ob.continue_orbits(H, [1.0, 2.0, 3.0], 0.2, 0.3)
    with pytest.raises(ValueError, match="^lam0: must be a finite number"):
        ob.continue_orbits(H, y, float("nan"), 0.3)


def test_multiple_shooting_matrix_structure():
    rng = np.random.default_rng(1)
    P1, P2 = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    A1 = ob.multiple_shooting_matrix([P1])
    assert np.allclose(A1, P1 - np.eye(3))
    A2 = ob.multiple_shooting_matrix([P1, P2])
    # its determinant is (up to sign) that of single shooting with Phi = P2 P1
    assert np.isclose(abs(np.linalg.det(A2)), abs(np.linalg.det(P2 @ P1 - np.eye(3))))


def test_feigenbaum_ratios_helper():
    assert ob.feigenbaum_ratios([0.0, 1.0, 1.25]) == [4.0]
    assert ob.feigenbaum_ratios([1.0, 2.0]) == []


def test_a_rewind_keeps_the_switched_start_and_no_located_point_without_its_segment():
    """The rewind's bookkeeping of an orbit branch (``max_rewinds`` > 0): a switched
    branch keeps its PD point and the first point off it (the segment between them is not
    searched); a located point is dropped with the end of its segment, and its event with
    it (else it would be located a second time)."""
    from types import SimpleNamespace as NS

    def branch():
        br = ob.OrbitBranch(2, np.ones(2), 0.01)
        br.points.append(NS(located=False, lam=0.0))         # the PD point, before the trace
        pr = ob._Branch(None, br, {1.0}, False, True)
        for k in range(1, 7):
            q = NS(located=k == 3, lam=0.1 * k)               # point 3: a located PD
            if q.located:
                br.events.append({"type": "pd", "lam": q.lam})
            pr.append(q)
        return br, pr
    br, pr = branch()
    pr.drop(1)
    assert [q.lam for q in br.points] == [0.0, 0.1] and br.events == []
    br, pr = branch()
    pr.drop(4)                       # would keep the located point 3 without point 4
    assert [q.lam for q in br.points] == [0.0, 0.1, 0.2] and br.events == []
    br, pr = branch()
    pr.drop(5)
    assert len(br.points) == 5 and br.events == [{"type": "pd", "lam": 0.30000000000000004}]
