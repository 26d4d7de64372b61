"""geardyn.pipeline.check: a fresh run against the committed outputs, each quantity within
the tolerance of its kind. Synthetic output folders, perturbed by known amounts on either
side of each kind's tolerance; the end-to-end ``reproduce.py --check`` on the quick outputs
is in tests/test_reproduce.py."""
import json
import shutil

import numpy as np
import pandas as pd
import pytest

from geardyn.pipeline import check, files


def _response(n_trace=50, shift=0.0, chaotic=0.0, periodic=0.0, hbm=0.0):
    """A figure's data: an HBM trace, a true-orbit trace (adaptive: ``n_trace`` points on
    one curve) and NS points, two of them chaotic."""
    x = np.linspace(0.8, 1.0, 21)
    hb = pd.DataFrame(dict(series="HBM", kind="line", x=x, d4_max=0.05 + 0.01 * x * (1 + hbm),
                           stable=True, regime="none", motion=None, lyapunov=np.nan))
    xs = np.linspace(0.8, 1.0, n_trace)
    orb = pd.DataFrame(dict(series="true periodic orbits", kind="line", x=xs,
                            d4_max=0.05 + 0.01 * np.sin(3 * xs) + shift, stable=True,
                            regime="none", motion=None, lyapunov=np.nan))
    xn = np.linspace(0.8, 1.0, 5)
    motion = ["periodic", "periodic", "chaotic", "chaotic", "periodic"]
    d4 = 0.05 + 0.01 * xn
    d4 = d4 + np.where(np.array(motion) == "chaotic", chaotic * 0.06, periodic * 0.06)
    ns = pd.DataFrame(dict(series="NS up", kind="points", x=xn, d4_max=d4, stable=np.nan,
                           regime="single", motion=motion,
                           lyapunov=np.where(np.array(motion) == "chaotic", 50.0, -1.0)))
    return pd.concat([hb, orb, ns], ignore_index=True)


def _claims(measured=0.9196, ns=0.2586, seconds=12.0, speedup=7.7):
    return {"run": "figX", "quick": False, "code_version": "abc", "python": "CPython 3.11",
            "cache": {"calls": 3, "seconds": seconds},
            "claims": [{"id": "fig05_up_jump", "measured": measured, "details": {},
                        "error": None},
                       {"id": "fig03_ns_agreement", "measured": ns, "details": {},
                        "error": None},
                       {"id": "timing_speedup", "measured": speedup, "details": {},
                        "error": None}]}


def _folder(path, df, claims):
    (path / "claims").mkdir(parents=True)
    files.atomic_write_csv(path / "figX.csv", df)
    files.atomic_write_json(path / "claims" / "figX.json", claims)
    (path / "figX.png").write_bytes(b"png bytes " + str(path).encode())
    return path


def _run(tmp_path, df_new, claims_new):
    ref = _folder(tmp_path / "ref", _response(), _claims())
    new = _folder(tmp_path / "new", df_new, claims_new)
    checks = {fc.file: fc for fc in check.compare_folders(ref, new)[0]}
    return checks


def _statuses_same(n):
    return pd.DataFrame({"id": [f"c{i}" for i in range(n)], "same": True})


def test_identical_outputs_agree_and_images_are_not_compared(tmp_path):
    c = _run(tmp_path, _response(), _claims())
    assert all(fc.n("beyond") == 0 and fc.n("within") == 0 for fc in c.values())
    assert c["figX.csv"].n("equal") > 100
    assert c["figX.png"].n("not compared") == 1 and c["figX.png"].n("equal") == 0
    assert not check.failed(list(c.values()), _statuses_same(3))


@pytest.mark.parametrize("hbm, outcome", [(3e-6, "within"), (1e-4, "beyond")])
def test_hbm_values_tight(tmp_path, hbm, outcome):
    c = _run(tmp_path, _response(hbm=hbm), _claims())["figX.csv"]
    moved = c.counts.get(("hbm", outcome), 0)
    assert moved > 0 and c.n("beyond") == (moved if outcome == "beyond" else 0)


@pytest.mark.parametrize("amount, outcome", [(0.05, "within"), (0.3, "beyond")])
def test_chaotic_points_by_their_statistics(tmp_path, amount, outcome):
    # 0.05 / 0.3 of 0.06 mm on a scale of 0.06 mm: 5 % and 30 % against the 10 % tolerance
    c = _run(tmp_path, _response(chaotic=amount), _claims())["figX.csv"]
    assert c.counts.get(("chaotic", outcome), 0) == 2
    assert c.counts.get(("ns", "within"), 0) == 0 and c.counts.get(("ns", "beyond"), 0) == 0


def test_periodic_ns_points_to_the_ns_tolerance(tmp_path):
    c = _run(tmp_path, _response(periodic=0.01), _claims())["figX.csv"]   # 1 % > 2e-3
    assert c.counts.get(("ns", "beyond"), 0) == 3


def test_an_adaptive_trace_with_other_points_is_compared_as_a_curve(tmp_path):
    same = _run(tmp_path / "a", _response(n_trace=73), _claims())["figX.csv"]
    assert same.n("beyond") == 0 and same.counts.get(("orbit", "within"), 0) >= 1
    moved = _run(tmp_path / "b", _response(n_trace=73, shift=0.001), _claims())["figX.csv"]
    assert moved.counts.get(("orbit", "beyond"), 0) >= 1
    assert any("as a curve" in b for b in moved.beyond)


def test_claims_by_their_kind_and_timing_not_compared(tmp_path):
    # an HBM claim 1e-3 off is beyond; an NS claim 5 % off is within; timing never compared
    c = _run(tmp_path, _response(), _claims(measured=0.9196 * (1 + 1e-3), ns=0.2586 * 1.05,
                                            seconds=99.0, speedup=3.1))["claims/figX.json"]
    assert c.counts.get(("hbm", "beyond"), 0) == 1
    assert c.counts.get(("chaotic", "within"), 0) == 1
    assert c.counts.get(("timing", "not compared"), 0) >= 2
    assert c.counts.get(("provenance", "not compared"), 0) == 2
    assert any("fig05_up_jump" in b for b in c.beyond)


def test_a_changed_status_or_a_missing_file_fails(tmp_path):
    ref = _folder(tmp_path / "ref", _response(), _claims())
    new = _folder(tmp_path / "new", _response(), _claims())
    (new / "figX.png").unlink()
    checks, _ = check.compare_folders(ref, new)
    assert [fc.file for fc in checks if fc.n("beyond")] == ["figX.png"]
    st = _statuses_same(2)
    assert not check.failed([fc for fc in checks if fc.file != "figX.png"], st)
    st.loc[1, "same"] = False
    assert check.failed([fc for fc in checks if fc.file != "figX.png"], st)


def test_lyapunov_within_three_standard_errors(tmp_path):
    fc = check.FileCheck("x")
    check.compare_value(fc, "chaotic", "l", 50.0, 80.0, scale=50.0, stderr=12.0)   # 3 se = 36
    check.compare_value(fc, "chaotic", "l", 50.0, 90.0, scale=50.0, stderr=12.0)
    assert fc.counts == {("chaotic", "within"): 1, ("chaotic", "beyond"): 1}


def test_csv_outputs_carry_the_digits_the_tolerance_supports(tmp_path):
    p = files.atomic_write_csv(tmp_path / "a.csv", pd.DataFrame({"v": [np.pi, 1 / 3]}))
    text = p.read_text()
    assert "3.1415927" in text and "3.14159265" not in text and "0.33333333" in text
    back = pd.read_csv(p)["v"].to_numpy()
    assert np.all(np.abs(back - [np.pi, 1 / 3]) <= check.TOLERANCES["hbm"].rel * 0.1 *
                  np.abs([np.pi, 1 / 3]))


def test_the_table_names_what_moved(tmp_path):
    ref = _folder(tmp_path / "ref", _response(), _claims())
    new = _folder(tmp_path / "new", _response(hbm=1e-3), _claims())
    checks, _ = check.compare_folders(ref, new)
    st = pd.DataFrame({"id": ["a"], "run": ["figX"], "status": ["reproduced"],
                       "status_new": ["not reproduced"], "floquet_status": ["—"],
                       "floquet_status_new": ["—"], "physical_status": ["—"],
                       "physical_status_new": ["—"], "same": [False]})
    text = check.table(checks, st)
    assert "| figX.csv |" in text and "beyond their tolerance:" in text
    assert "HBM" in text.split("beyond their tolerance:")[1].split("\n")[1]
    assert "a: status reproduced -> not reproduced" in text
    for kind in check.TOLERANCES:
        assert f"  {kind}" in text
    shutil.rmtree(tmp_path / "new")


def test_any_seconds_field_is_a_machine_fact(tmp_path):
    """Wall times under any name (a CSV column ``seconds``, a JSON ``compute_seconds``) and
    tables rendered as text are not compared: on another installation they moved by 20-40 %
    while every number they sit beside was equal."""
    fc = check.FileCheck("x.json")
    check.compare_json(fc, {"settings": {"compute_seconds": 54.9, "points": 904},
                            "tables": [{"markdown": "| a | 1.3 s |"}]},
                       {"settings": {"compute_seconds": 34.8, "points": 904},
                        "tables": [{"markdown": "| a | 1.1 s |"}]})
    assert fc.n("beyond") == 0 and fc.counts[("timing", "not compared")] == 1
    assert fc.counts[("narrative", "not compared")] == 1 and fc.n("equal") == 1
    a = pd.DataFrame({"N_max": [1, 3], "seconds": [1.36, 1.03], "d4": [0.05, 0.06]})
    b = a.assign(seconds=[1.06, 0.76])
    fc = check.FileCheck("c.csv")
    check.compare_csv(fc, a, b)
    assert fc.n("beyond") == 0 and fc.counts[("timing", "not compared")] == 1
    fc = check.FileCheck("c.csv")
    check.compare_csv(fc, a, b.assign(d4=[0.05, 0.07]))
    assert fc.n("beyond") == 1


def test_a_map_cell_is_judged_by_the_method_that_gave_it():
    """An auto map's table says per cell which method gave it: an NS cell's rattle power (a
    statistic to its interval) 5 % off is within, an HBM cell's 1 % off is beyond."""
    a = pd.DataFrame({"ratio": [0.5, 0.5], "wbar": [0.9, 0.91], "map_regime": ["double"] * 2,
                      "rattle_power_max": [2.0, 0.02], "cell_method": ["ns", "hbm"]})
    fc = check.FileCheck("m.csv")
    check.compare_csv(fc, a, a.assign(rattle_power_max=[2.1, 0.02]))
    assert fc.counts.get(("chaotic", "within"), 0) == 1 and fc.n("beyond") == 0
    fc = check.FileCheck("m.csv")
    check.compare_csv(fc, a, a.assign(rattle_power_max=[2.0, 0.0202]))
    assert fc.counts.get(("hbm", "beyond"), 0) == 1
