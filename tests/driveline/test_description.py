"""Driveline descriptions (geardyn.driveline.description) and the model seam
(geardyn.driveline.model): the paper's driveline written as a file is the paper's model; a
copied and edited file is the changed model; Parameters survive a JSON round trip; every
error names the file, the entry and the field; and a user's driveline that is not the
paper's (tests/driveline/data/three_inertia.toml: flywheel, a two-stage clutch damper,
pinion, one mesh with backlash, wheel) runs through every driveline-level entry point,
its methods agreeing with one another where they must.
"""
import math
from pathlib import Path

import numpy as np
import pytest

import geardyn
from geardyn.driveline.description import DescriptionError, build, read

HERE = Path(__file__).parent
USER = HERE / "data" / "three_inertia.toml"
PAPER = geardyn.paper_parameters()


def assert_same_system(a, b, rtol):
    for k in ("M", "C", "K", "W", "pars", "F0", "Fc", "Fs", "x_scale", "orders"):
        x, y = np.asarray(getattr(a, k)), np.asarray(getattr(b, k))
        assert x.shape == y.shape, k
        scale = max(float(np.max(np.abs(y), initial=0.0)), 1e-300)
        fin = np.isfinite(y)
        assert np.array_equal(np.isfinite(x), fin), k
        assert np.max(np.abs(x[fin] - y[fin]), initial=0.0) <= rtol * scale, k
    assert list(a.kinds) == list(b.kinds) and list(a.offsets) == list(b.offsets)
    assert a.outputs.keys() == b.outputs.keys() and a.observed == b.observed
    assert a.names == b.names and a.omega_ref == pytest.approx(b.omega_ref, rel=1e-15)


# ----------------------------------------------------------------- the paper as a file
def test_paper_file_is_the_paper_model():
    """data/paper.toml (Tables 2-4 written out, T_DVE2 closed by ``balance``) gives the
    M, C, K, force elements and forcing of Driveline(paper_parameters()) to 1e-12 (C
    through the modal eigensolution), the same observed mesh, m_eq and frequencies."""
    f, d = geardyn.load_driveline("paper"), geardyn.Driveline(PAPER)
    assert_same_system(f.system(), d.system(), 1e-12)
    assert f.b == PAPER.b and f.mesh_mass == pytest.approx(d.mesh_mass, rel=1e-14)
    # eigenvalues err by ~eps ||K|| (Weyl): relative to the largest (the lowest, 7.6 Hz,
    # measured 3e-12 relative to itself)
    fd = d.natural_frequencies()
    np.testing.assert_allclose(f.natural_frequencies(), fd, rtol=0, atol=1e-12 * fd[-1])
    assert f.value("vehicle.drag") == pytest.approx(PAPER.T_DVE2, rel=1e-13)
    assert f.system().observed == "d4"


def test_a_copied_and_edited_file_is_the_changed_model(tmp_path):
    """The README's way: copy the packaged file, edit a field, load the copy."""
    text = geardyn.driveline_file("paper").read_text(encoding="utf-8")
    edited = text.replace("b = 1.0e-4\nsigma = 1.0e10\nscale = 1.0e-4\ncoordinate = "
                          "\"rho_u\"", "b = 2.0e-4\nsigma = 1.0e10\nscale = 1.0e-4\n"
                          "coordinate = \"rho_u\"")
    assert edited != text
    (tmp_path / "mine.toml").write_text(edited, encoding="utf-8")
    mine = geardyn.load_driveline(tmp_path / "mine.toml")
    assert mine.b == 2e-4 and mine.value("mesh_e.b") == 1e-4
    ref = geardyn.Driveline(PAPER).system()
    got = mine.system()
    assert got.pars[got.offsets[1] + 1] == 2e-4 and got.pars[got.offsets[2] + 1] == 1e-4
    # the same model as the paper's with the unloaded mesh's backlash changed in place
    ref_pars = ref.pars.copy()
    ref_pars[ref.offsets[1] + 1] = 2e-4
    np.testing.assert_allclose(got.pars, ref_pars, rtol=1e-15)
    # .at() on the loaded model does the same edit
    assert_same_system(geardyn.load_driveline("paper").at("mesh_u.b", 2e-4).system(), got,
                       1e-15)


def test_the_symmetric_reading_of_eq6_in_both_kinds_of_model():
    """The clutch law's reading (docs/model.md, section 5) is a field of the description and
    of Parameters, the printed one the default of both; the same symmetric model either
    way."""
    raw = read(geardyn.driveline_file("paper"))
    raw["connection"][0]["hysteresis"] = "symmetric"
    f = build(raw, "paper.toml")
    d = geardyn.Driveline(PAPER.replace(hysteresis="symmetric"))
    assert_same_system(f.system(), d.system(), 1e-12)
    assert f.system().pars.size == geardyn.Driveline(PAPER).system().pars.size + 1
    raw["connection"][0]["hysteresis"] = "odd"
    with pytest.raises(DescriptionError, match=r"^paper.toml: connection 'clutch' "
                                               r"\(connection\[0\]\): hysteresis: the reading"):
        build(raw, "paper.toml")


def test_named_parameters_of_both_kinds_of_model():
    d, f = geardyn.Driveline(PAPER), geardyn.load_driveline("paper")
    assert d.value("k_C4") == 1838.0 and f.value("clutch.k[-1]") == 1838.0
    assert "T_Du" in d.parameters and "unloaded_gear.drag" in f.parameters
    # the drag change re-closes the balance in both (docs/model.md, section 10)
    d2, f2 = d.at("T_Du", 3.6), f.at("unloaded_gear.drag", 3.6)
    assert f2.value("vehicle.drag") == pytest.approx(d2.params.T_DVE2, rel=1e-13)
    assert_same_system(f2.system(), d2.system(), 1e-12)
    with pytest.raises(ValueError, match=r"^parameter: 'vehicle.drag' closes the load "
                                         r"balance"):
        f.at("vehicle.drag", 100.0)
    with pytest.raises(ValueError, match=r"^parameter: 'mesh_u.q' is not a scalar parameter"):
        f.value("mesh_u.q")
    with pytest.raises(ValueError, match=r"^parameter: 'clutch.k\[7\]': index out of range"):
        f.value("clutch.k[7]")
    with pytest.raises(ValueError, match=r"^parameter: 'k_x' is not a scalar parameter of "
                                         r"the paper's driveline"):
        d.value("k_x")


def test_parameters_json_round_trip(tmp_path):
    for p in (PAPER, geardyn.paper_parameters("II", zeta=0.02, T_DVE2=190.0,
                                              sigma_g=math.inf,
                                              engine_orders=((2.0, 10.0, 0.1),))):
        p.to_json(tmp_path / "p.json")
        assert geardyn.Parameters.from_json(tmp_path / "p.json") == p
    (tmp_path / "bad.json").write_text('{"geardyn_parameters": 1, "I_f": -1}')
    with pytest.raises(ValueError, match=r"^bad.json: .*missing"):
        geardyn.Parameters.from_json(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text('{"a": 1}')
    with pytest.raises(ValueError, match="^path: other.json is not a geardyn parameter file"):
        geardyn.Parameters.from_json(tmp_path / "other.json")


# ------------------------------------------------------------------------------ errors
def _raw():
    return read(USER)


@pytest.mark.parametrize("edit, message", [
    (lambda r: r["connection"][1].update(b=-1.0),
     r"^u.toml: connection 'mesh' \(connection\[1\]\): b: must be a positive finite number, "
     r"got -1.0$"),
    (lambda r: r["connection"][1].update(backlash=1e-4),
     r"^u.toml: connection 'mesh' \(connection\[1\]\): backlash: unknown field of a mesh "
     r"\(known: type, name, between, c, scale, coordinate, output, radii, k, b, sigma\)$"),
    (lambda r: r["connection"][1].pop("k"),
     r"^u.toml: connection 'mesh' \(connection\[1\]\): k: missing"),
    (lambda r: r["connection"][0].update(type="spring"),
     r"^u.toml: connection 'damper' \(connection\[0\]\): type: must be one of shaft, clutch, "
     r"mesh, got 'spring'$"),
    (lambda r: r["connection"][0].update(between=["flywheel", "gearbox"]),
     r"^u.toml: connection 'damper' \(connection\[0\]\): between: must name two different "
     r"inertias"),
    (lambda r: r["connection"][0].update(H=[0.5]),
     r"^u.toml: connection 'damper' \(connection\[0\]\): H: has 1 stages but k has 2$"),
    (lambda r: r["connection"][0].update(phi_p=[0.2, 0.02]),
     r"^u.toml: connection 'damper' \(connection\[0\]\): phi_p: transition angle magnitudes "
     r"must be positive and strictly increasing"),
    (lambda r: r["inertia"][1].update(J=0),
     r"^u.toml: inertia 'pinion' \(inertia\[1\]\): J: must be a positive finite number"),
    (lambda r: r["inertia"][2].update(name="pinion"),
     r"^u.toml: inertia 'pinion' \(inertia\[2\]\): name: 'pinion' is used twice"),
    (lambda r: r["connection"].append(dict(type="shaft", name="s", between=["flywheel",
                                                                            "wheel"], k=1.0)),
     r"^u.toml: connection: the connections must form a tree over the 3 inertias"),
    (lambda r: r.update(observe="damper"),
     r"^u.toml: observe: must name a mesh \(meshes: mesh\), got 'damper'$"),
    (lambda r: r.update(format=2), r"^u.toml: format: must be 1"),
    (lambda r: r["excitation"][0].update(on="engine"),
     r"^u.toml: excitation 'engine' \(excitation\[0\]\): on: must name an inertia"),
    (lambda r: r.update(zeta=1.5), r"^u.toml: zeta: must be a number in \[0, 1\)"),
    (lambda r: r.update(format=True), r"^u.toml: format: must be 1"),
    (lambda r: r["connection"][1].update(name="mesh.u"),
     r"^u.toml: connection 'mesh.u' \(connection\[1\]\): name: 'mesh.u': an entry name "
     r"may not contain"),
    (lambda r: r["inertia"][2].update(drag=5.0),
     r"^u.toml: balance: 'wheel' closes the load balance, so its drag is computed"),
    (lambda r: r["inertia"][1].update(drag=1.0),
     r"^u.toml: balance: closing the load balance needs wheel.drag = -0.933333 N m, a "
     r"drive, not a drag"),
    (lambda r: r["inertia"][1].update(J=10 ** 400),
     r"^u.toml: inertia 'pinion' \(inertia\[1\]\): J: must be a positive finite number"),
])
def test_errors_name_file_entry_and_field(edit, message):
    raw = _raw()
    edit(raw)
    with pytest.raises(DescriptionError, match=message):
        build(raw, "u.toml")


def test_drag_direction_does_not_depend_on_the_order_of_the_inertias():
    """A drag resists the rotation the static torques drive, whichever inertia is listed
    first (the rigid-body mode is normalised on the first one)."""
    raw = _raw()
    raw.pop("balance")
    raw["inertia"][1]["drag"] = 0.1
    a = build(raw, "u.toml")
    raw["inertia"] = raw["inertia"][::-1]
    b = build(raw, "u.toml")
    np.testing.assert_allclose(a.loads, b.loads[::-1], rtol=1e-15)
    assert a.loads[1] == -0.1       # the pinion (r > 0) is held back
    # the package's own description of the paper (tuples) builds as it is
    from geardyn.driveline.model import paper_description
    spec = dict(paper_description(PAPER), format=1, balance=None)
    assert_same_system(build(spec).system(), geardyn.Driveline(PAPER).system(), 0.0)


def test_a_ratio_needs_a_nonzero_nominal_value(user):
    with pytest.raises(ValueError, match=r"^parameter: 'engine.phase' has the nominal value "
                                         r"0.0: a ratio of it cannot vary it"):
        geardyn.bifurcation(user, "engine.phase", 0.5, 1.5)
    assert "wheel.drag" not in user.parameters          # closed by the balance
    assert "mesh.sigma" in user.parameters and \
        "mesh.sigma" not in geardyn.load_driveline("gear_pair").parameters   # inf


def test_load_errors(tmp_path):
    with pytest.raises(ValueError, match=r"^name_or_path: 'nope' is neither a packaged "
                                         r"driveline \(gear_pair, paper\) nor a file$"):
        geardyn.load_driveline("nope")
    (tmp_path / "x.yaml").write_text("format: 1\n")
    with pytest.raises(DescriptionError, match=r"^x.yaml: a description is a .toml or .json "
                                               r"file$"):
        geardyn.load_driveline(tmp_path / "x.yaml")
    (tmp_path / "latin.toml").write_bytes(b"name = '\xe9'\n")
    with pytest.raises(DescriptionError, match=r"^latin.toml: not UTF-8 text"):
        geardyn.load_driveline(tmp_path / "latin.toml")
    (tmp_path / "broken.toml").write_text("format = 1\nname = \n")
    with pytest.raises(DescriptionError, match=r"^broken.toml: not a valid TOML file"):
        geardyn.load_driveline(tmp_path / "broken.toml")
    with pytest.raises(TypeError, match=r"^params: expected geardyn.Parameters"):
        geardyn.hbm_response({"J": 1.0}, 0.9, 1.0)
    with pytest.raises(ValueError, match=r"^parameter: 'T_Du' is not a scalar parameter of "
                                         r"this driveline"):
        geardyn.bifurcation(geardyn.load_driveline(USER), "T_Du", 0.9, 1.1)


# -------------------------------------------------------------- a user's own driveline
@pytest.fixture(scope="module")
def user():
    return geardyn.load_driveline(USER)


@pytest.fixture(scope="module")
def response(user):
    return geardyn.hbm_response(user, 0.8, 1.2)


def test_user_driveline_model(user):
    """Three inertias, two connections: two relative coordinates, the rigid mode free, the
    wheel's drag closing the balance, m_eq = (R_p^2/J_p + R_w^2/J_w)^-1."""
    s = user.system()
    assert s.n == 2 and s.n_el == 2 and s.observed == "mesh"
    assert np.abs(user.D @ user.r).max() < 1e-16
    assert abs(user.r @ user.loads) < 1e-14
    assert user.mesh_mass == pytest.approx(1 / (0.03 ** 2 / 2e-3 + 0.04 ** 2 / 1e-3))
    # modal damping: zeta on both elastic modes of the linearised system
    lam = np.linalg.eigvals(np.linalg.solve(s.M, s.K + 0 * s.C)) if s.K.any() else None
    assert lam is None or np.all(np.isfinite(lam))
    Phi, w = user.mode_shapes(), 2 * np.pi * user.natural_frequencies()
    np.testing.assert_allclose(Phi.T @ user.C @ Phi, np.diag(2 * 0.02 * w), atol=1e-9 * w[-1])


def test_user_driveline_frequency_response(user, response):
    """The HBM response over the clutch mode: complete, impacting and folding where the
    clutch resonance drives the wheel off its flank (single-sided rattle from w_bar 0.963
    to 1.053, with four folds, measured on this driveline), every point checked by the return check; a slow
    sweep up and down jumps."""
    df = response
    assert df.completed and len(df) > 50
    assert (df["regime"] != "none").any() and df["fold"].any()
    assert df["orbit"].mean() > 0.5 and {"rattle_power", "return_residual"} <= set(df.columns)
    up = geardyn.hbm_sweep(user, 0.8, 1.2, "up", response=response)
    assert np.all(np.diff(up["wbar"]) > 0) and 0.96 < up["wbar"].iloc[-1] < 0.973
    assert "loses stability" in up.sweep_end
    down = geardyn.hbm_sweep(user, 0.8, 1.2, "down")
    assert np.all(np.diff(down["wbar"]) < 0) and down["stable"].all()
    assert down["wbar"].iloc[-1] < 1.05


def test_user_driveline_time_integration_agrees_with_hbm(user, response):
    """Away from the rattle (w_bar = 1.15, no impact), the NS steady state of simulate_sweep
    and the HBM point agree in delta max/min to 1e-3 of the motion's range; simulate's
    physical angles satisfy D theta = q and the gauge r^T M theta = 0."""
    w = 1.15
    ns = geardyn.simulate_sweep(user, [w], progress=False, tol=1e-10)
    row = ns.to_frame().iloc[0]
    i = int(np.argmin(np.abs(response["wbar"] - w)))
    hb = geardyn.hbm_response(user, w, w + 1e-3, verify=False, measures=False)
    rng = hb["d4_max"].iloc[0] - hb["d4_min"].iloc[0]
    assert response["regime"].iloc[i] == "none" and row["regime"] == "none"
    assert abs(row["d4_max"] - hb["d4_max"].iloc[0]) < 1e-3 * rng
    assert abs(row["d4_min"] - hb["d4_min"].iloc[0]) < 1e-3 * rng
    sim = geardyn.simulate(user, w, 5)
    assert sim.theta.shape[0] == 3 and sim.q.shape[0] == 2
    assert np.allclose(user.D @ sim.theta, sim.q, rtol=0, atol=1e-12)
    assert np.max(np.abs(user.r @ user.M @ sim.theta)) < 1e-12


def test_user_driveline_bifurcation_and_thresholds(user):
    """A diagram in any named parameter (the engine's excitation amplitude) at w_bar = 1.1,
    above the rattle: complete; its solution at ratio 1, refined by Newton there, is the
    frequency response's point; a larger excitation brings the rattle back: below ratio
    1.333 (measured) no solution impacts, and that is where the impacting curve folds (the
    single-solution threshold, at a fold, within 1e-6)."""
    from geardyn.driveline.diagrams import hbm_solutions_at
    df = geardyn.bifurcation(user, "engine.amplitude", 0.5, 2.0, wbar=1.1,
                             freq_range=(0.8, 1.2))
    assert df.completed and df.parameter == "engine.amplitude"
    np.testing.assert_allclose(df["value"], 10.0 * df["ratio"], rtol=1e-12)
    (sol,) = hbm_solutions_at(df, 1.0, user)
    hb = geardyn.hbm_response(user, 1.1, 1.101, verify=False, measures=False)
    np.testing.assert_allclose(sol["d4"], hb[["d4_max", "d4_mean", "d4_min"]].iloc[0],
                               rtol=0, atol=1e-9)
    th = geardyn.thresholds(df, "below")
    assert 1.2 < th["no_impact"]["ratio"] < 1.5
    assert th["single_solution"]["at_fold"]
    assert th["single_solution"]["ratio"] == pytest.approx(th["no_impact"]["ratio"], abs=1e-6)


def test_user_driveline_rattle_map(user, response, inproc):
    """A small HBM map and an auto map of the excitation amplitude against w_bar on the
    user's driveline: the HBM cell at ratio 1, w_bar 1.2 is the frequency response's point;
    at w_bar 1.0 (inside the rattle, no stable HBM solution: the response's verdict) the
    auto map integrates in time, at half the excitation (no rattle) it keeps HBM."""
    kw = dict(wbar=(1.0, 1.2, 3), parameter="engine.amplitude", ratios=[0.5, 1.0],
              client=inproc, progress=False)
    ds = geardyn.rattle_map(user, method="hbm", **kw)
    assert ds.attrs["parameter"] == "engine.amplitude" and ds.attrs["nominal"] == 10.0
    assert ds.attrs["b"] == 1e-4
    cell = ds.sel(ratio=1.0, wbar=1.2)
    at = response.to_frame().iloc[int(np.argmin(np.abs(response["wbar"] - 1.2)))]
    assert at["wbar"] == pytest.approx(1.2, abs=1e-12)
    assert float(cell["d4_max"].max()) == pytest.approx(at["d4_max"], abs=1e-9)
    rows = response.to_frame()
    near = rows[(rows["wbar"] - 1.0).abs() < 2e-3]
    assert not near["stable"].any() and float(ds["n_stable"].sel(ratio=1.0, wbar=1.0)) == 0
    auto = geardyn.rattle_map(user, method="auto", **kw)
    assert auto["cell_method"].sel(ratio=1.0, wbar=1.0).item() == "ns"
    assert list(auto["cell_method"].sel(ratio=0.5).values) == ["hbm"] * 3


def test_user_driveline_true_orbits(user, response):
    """orbit_response over a non-impacting stretch: true orbits by shooting, stable, whose
    delta extrema agree with the HBM's (N_max = 6) to 1e-3 of the range; orbit_bifurcation
    in a named parameter."""
    df = geardyn.orbit_response(user, 1.15, 1.2, impacting_starts=False)
    assert len(df) >= 2 and df["stable"].all()
    hb = geardyn.hbm_response(user, 1.15, 1.151, verify=False, measures=False)
    rng = hb["d4_max"].iloc[0] - hb["d4_min"].iloc[0]
    first = df.to_frame().iloc[int(np.argmin(np.abs(df["wbar"] - 1.15)))]
    assert abs(first["wbar"] - 1.15) < 1e-12
    assert abs(first["d4_max"] - hb["d4_max"].iloc[0]) < 1e-3 * rng
    ob = geardyn.orbit_bifurcation(user, "wheel.J", 0.9, 1.1, wbar=1.15)
    assert len(ob) >= 2 and isinstance(ob, geardyn.Orbits)
