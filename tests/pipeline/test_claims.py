"""The claims: evaluation of every check kind, the claims table, and the measurement
helpers the notebooks use (geardyn.pipeline.claims), on hand-made tables (no engine)."""
import numpy as np
import pandas as pd
import pytest

from geardyn.driveline.results import Joined, Response
from geardyn.pipeline import claims, plotting


@pytest.mark.parametrize("check, paper, measured, status", [
    ("rel:0.02", "7.5", 7.64, "reproduced"),
    ("rel:0.02", "7.5", 7.66, "not reproduced"),
    ("abs:0.01", "0.91", 0.9195, "reproduced"),
    ("abs:0.01", "0.91", 0.8995, "not reproduced"),
    ("abs:0.05", "1.35", "never", "not reproduced"),
    ("range:0.92:0.93", "x", 0.925, "reproduced"),
    ("range:0.92:0.93", "x", 0.919, "not reproduced"),
    ("le:0.05", "x", 0.05, "reproduced"),
    ("gt:1", "x", 1.0, "not reproduced"),
    ("factor:10", "121", 12.0, "not reproduced"),
    ("factor:10", "121", 1000.0, "reproduced"),
    ("equal", "never", "never", "reproduced"),
    ("in:single|double", "x", "none", "not reproduced"),
    ("regimes:double:none", "x", ["double", "single", "none"], "reproduced"),
    ("regimes:double:none", "x", ["double", "none", "single"], "not reproduced"),
    ("regimes:double:single", "x", ["double", "double", "single"], "reproduced"),
    ("improves", "x", [[2, 0.05], [2, 0.03], [1, 0.04]], "reproduced"),
    ("improves", "x", [[2, 0.05], [2, 0.05]], "not reproduced"),
    ("improves", "x", [[1, 0.05], [2, 0.01]], "not reproduced"),
    ("abs:0.01", "0.93", None, "not reproduced"),
    ("abs:0.01", "0.93", float("nan"), "not reproduced"),
])
def test_evaluate(check, paper, measured, status):
    assert claims.evaluate(check, paper, measured) == status


def test_evaluate_rejects_malformed_checks():
    with pytest.raises(ValueError, match="unknown operation"):
        claims.evaluate("about:0.1", "1", 1.0)
    with pytest.raises(ValueError, match="unknown regime"):
        claims.evaluate("regimes:double:none", "", ["double", "sometimes"])


def test_claims_table_is_complete_and_parsable():
    c = claims.load_claims()
    assert len(c) >= 38 and not c["id"].duplicated().any()
    assert {"freq_f1", "freq_f2", "freq_f3", "timing_speedup"} <= set(c["id"])
    for f in [f"Fig. {i}" for i in (3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15)]:
        assert (c["figure"] == f).any(), f
    for _, r in c.iterrows():  # every check is understood (evaluating a dummy raises nothing)
        assert r["criterion"] and r["measured_by"] and r["run"].startswith("fig")
        op = r["check"].split(":")[0]
        dummy = {"regimes": ["double", "none"], "improves": [[2, 1], [1, 0]], "equal": "x",
                 "in": "x"}.get(op, 1.0)
        assert claims.evaluate(r["check"], r["paper_value"], dummy) in claims.STATUSES


def test_recorded_readings_cover_the_claims():
    """REPORT.md's sections of recorded readings (geardyn.pipeline.report.READINGS: the
    earlier harmonic basis, the symmetric Eq. (6)) hold one row per claim with a known
    status, and each section is drawn with every claim."""
    from geardyn.pipeline import report
    ids = set(claims.load_claims()["id"])
    st = pd.DataFrame({"id": sorted(ids), "measured": "1", "status": "reproduced"})
    for path, title, _, column in report.READINGS:
        rec = pd.read_csv(path, comment="#", dtype=str, keep_default_na=False)
        assert not rec["id"].duplicated().any(), path.name
        assert set(rec["id"]) <= ids and len(set(rec["id"]) & ids) >= len(ids) - 2, path.name
        assert set(rec["status"]) <= set(claims.STATUSES) | {"not run"}, path.name
        lines = report._reading_section(st, path, title, "", column)
        assert lines[1] == f"## {title}" and sum(ln.startswith("| ") for ln in lines) \
            == len(ids) + 1


def _sweep(x, y, jump_rows):
    return pd.DataFrame({"wbar": x, "d4_max": y, "d4_mean": y, "d4_min": y,
                         "jump": [i in jump_rows for i in range(len(x))]})


def test_jumps_from_steps():
    # (the jumps of an HBM sweep are located on its branch: tests/driveline/test_located.py)
    x = [0.90, 0.91, 0.92, 0.93, 0.94]
    y = [0.10, 0.11, 0.20, 0.19, 0.07]
    d = claims.detect_jumps(_sweep(x, y, set()), fraction=0.3)
    assert [(round(a["at"], 4), a["direction"]) for a in d] == [(0.915, "up"), (0.935, "down")]


def test_worst_regime():
    # (impact lengths and peaks are located on the branch: tests/driveline/test_located.py)
    df = pd.DataFrame({"wbar": [0.80, 0.85, 0.90, 0.95, 0.92, 1.00],
                       "d4_max": [0.06, 0.08, 0.12, 0.15, 0.10, 0.06],
                       "stable": [True, True, True, False, True, True],
                       "regime": ["none", "single", "double", "double", "single", "none"]})
    assert claims.worst_regime(df) == "double"
    assert claims.worst_regime(df[df.regime == "none"]) == "none"


def test_signal_measures():
    n, P = 256, 2
    th = np.arange(n) * 2 * np.pi * P / n
    pure = np.cos(P / P * th)  # the excitation frequency only
    assert claims.superharmonic_share(pure, P) == pytest.approx(0.0, abs=1e-12)
    rich = np.cos(th) + 0.5 * np.cos(3 * th)
    assert claims.superharmonic_share(rich, P) == pytest.approx(0.5 / np.sqrt(1.25))
    half = np.roll(rich, n // P)
    assert claims.periodic_difference(rich, half, shifts=P) == pytest.approx(0.0, abs=1e-12)
    assert claims.periodic_difference(rich, half + 0.1, shifts=1) >= 0.1


# ------------------------------------------------- helpers used by notebooks 02-04
def _trace(wbar, d4_min, completed, stop="", stable=True, end=1.05):
    d = pd.DataFrame({"wbar": wbar, "d4_max": 0.06, "d4_mean": 0.05, "d4_min": d4_min,
                      "stable": stable, "regime": ["none" if m >= 0.05 else "double"
                                                   for m in d4_min]})
    return Response(d, completed=completed, stop_reason=stop, seconds=1.0,
                    settings={"wbar_end": end})


def test_join_traces_pieces_and_coverage():
    # traced up: folds and turns back below the start; traced down: reaches the start
    up = _trace([0.80, 0.85, 0.90, 0.85, 0.79], [0.05, -0.06, -0.06, -0.06, 0.05], False,
                "turned back")
    down = _trace([1.05, 0.95, 0.90, 0.80], [0.05, -0.06, -0.06, 0.05], True, "reached")
    j = claims.join_traces(up, down)
    assert list(j["piece"]) == [0] * 5 + [1] * 4
    assert isinstance(j, Joined)
    assert j.completed and j.covered and j.gaps == []
    alone = claims.join_traces(up)
    assert not alone.completed and alone.gaps == [(pytest.approx(0.90), 1.05)]
    d2 = _trace([1.05, 0.93], [0.05, 0.05], False, "stopped")
    both = claims.join_traces(up, d2)
    assert not both.completed and both.gaps == [(pytest.approx(0.90), 0.93)]
    # plotted trace by trace: no line joins the two traces
    fig = plotting.PaperFigure("x").line(j, "joined")
    for ln in fig.axes[0].lines[2:]:
        x = ln.get_xdata()
        assert not (0.79 in x and 1.05 in x)


def test_sweep_difference_includes_non_periodic_points():
    hbm = pd.DataFrame({"wbar": [0.8, 0.9, 1.0], "d4_max": 0.06, "d4_mean": 0.05, "d4_min": 0.05})
    ns = pd.DataFrame({"wbar": [0.85, 0.95], "d4_max": [0.06, 0.10], "d4_mean": 0.05,
                       "d4_min": 0.05, "converged": [True, False]})
    d, n = claims.sweep_difference(ns, hbm)
    assert (d, n) == (pytest.approx(0.04), 2)
    d, n = claims.sweep_difference(ns, hbm, converged_only=True)
    assert (d, n) == (pytest.approx(0.0), 1)
    d, n = claims.sweep_difference(ns, hbm, exclude=[0.95], window=0.01)
    assert (d, n) == (pytest.approx(0.0), 1)


class _FakeBasis:
    def __init__(self, eta):
        self.eta = eta


class _FakeBranch:
    """time(i, "d4") of a branch point: one base period of cos(eta' t) ... in m (mm / 1e3)."""

    def __init__(self, eta):
        self.basis = _FakeBasis(eta)

    def time(self, i, output, n):
        assert output == "d4"
        tau = 2 * np.pi * np.arange(n) / n
        return 1e-3 * (np.cos(tau) + (0.1 * np.cos(tau / 1) if self.basis.eta == 1 else 0.0))


def test_hbm_periods_repeats_the_base_period():
    for eta in (1, 2):
        br = _FakeBranch(eta)
        y = claims.hbm_periods(br, 0, periods=2, samples=16)
        assert y.shape == (32,)
        base = br.time(0, "d4", 16 * eta) * 1e3
        assert np.allclose(y, np.tile(base, 2 // eta))
    with pytest.raises(ValueError, match="periods"):
        claims.hbm_periods(_FakeBranch(1), 0, periods=0, samples=16)


def test_dataframe_markdown():
    md = claims.dataframe_markdown(pd.DataFrame({"a": [1.23456, float("nan")], "b|c": ["x", "y"]}))
    assert md.splitlines()[0] == "| a | b\\|c |" and "1.235" in md and "—" in md


def test_threshold_claims_name_their_side_and_paper_values():
    """The side each threshold claim of Section 5 speaks about, and the paper's values, are
    the claims table's (the driveline reports measured values only)."""
    assert {p: t.side for p, t in claims.THRESHOLD_CLAIMS.items()} == {
        "T_Du": "above", "zeta": "above", "k_C4": "below", "I_f": "above", "I_ou": "below"}
    table = claims.load_claims()
    for p, t in claims.THRESHOLD_CLAIMS.items():
        assert {t.no_impact, t.single_solution} <= set(table["id"]), p
    assert claims.paper_thresholds("T_Du") == {"side": "above", "no_impact": 1.35,
                                               "single_solution": "never"}
    assert claims.paper_thresholds("k_C4") == {"side": "below", "no_impact": 0.8,
                                               "single_solution": 0.9}
    with pytest.raises(ValueError, match="parameter"):
        claims.paper_thresholds("b")
