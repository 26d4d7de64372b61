"""reproduce.py end to end (quick mode) into a temporary folder: outputs exist, report parses.

The lead widens RUN_IDS to every notebook once the HBM and time-integration engines land.
"""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from geardyn import plotting, report

ROOT = Path(__file__).resolve().parents[1]
RUN_IDS = ["fig02"]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_figures")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "reproduce.py"), "--quick", "--only", ",".join(RUN_IDS),
         "--out", str(out), "--jobs", "2"],
        capture_output=True, text=True, timeout=900, cwd=ROOT)
    return out, proc


def test_exit_status_and_progress(quick_run):
    out, proc = quick_run
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "[1/1] fig02" in proc.stdout


def test_outputs_exist(quick_run):
    out, _ = quick_run
    for name in ["fig02.png", "fig02.pdf", "fig02.csv", "fig02.json", "REPORT.md",
                 "natural_frequencies.csv", "notebooks/fig02.ipynb", "claims/fig02.json"] + \
            [f"table{i}.{ext}" for i in (1, 2, 3, 4) for ext in ("csv", "md")]:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not list(out.rglob("*.tmp*")), "temporary files left behind"
    # figure metadata: every parameter that produced it, embedded in the PNG too
    meta = json.loads((out / "fig02.json").read_text())
    assert meta["settings"]["parameters"]["k_C"] == [10.1, 61.8, 595.8, 1838.0]
    assert plotting.read_png_metadata(out / "fig02.png") == meta
    assert b"code_version" in (out / "fig02.pdf").read_bytes()
    # the notebook kernel ran on this interpreter (so a fresh venv needs nothing else)
    assert json.loads((out / "claims" / "fig02.json").read_text())["python"] == sys.executable
    t2 = pd.read_csv(out / "table2.csv")
    assert t2.loc[t2.symbol == "I_f", "value"].item() == pytest.approx(0.138)


def test_report_parses(quick_run):
    out, _ = quick_run
    rows = report.parse_report(out / "REPORT.md")
    claims = report.load_claims()
    assert list(rows["id"]) == list(claims["id"])
    st = dict(zip(rows["id"], rows["status"]))
    for cid in ("freq_f1", "freq_f2", "freq_f3"):
        assert st[cid].endswith("reproduced") and "not" not in st[cid], st[cid]
    measured = dict(zip(rows["id"], rows["measured"]))
    assert abs(float(measured["freq_f2"]) - 60.6) < 0.02 * 60.6
    assert all(s.endswith("not run") for c, s in st.items() if c.startswith("fig1"))
    text = (out / "REPORT.md").read_text()
    assert "![fig02](fig02.png)" in text and "1 min 29 s" in text


def test_list_and_bad_only():
    lst = subprocess.run([sys.executable, str(ROOT / "reproduce.py"), "--list"],
                         capture_output=True, text=True, cwd=ROOT)
    assert lst.returncode == 0
    for i in ["fig02", "fig03", "fig05"] + [f"fig{i:02d}" for i in range(6, 16)]:
        assert i in lst.stdout
    bad = subprocess.run([sys.executable, str(ROOT / "reproduce.py"), "--only", "fig99"],
                         capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode != 0 and "fig99" in bad.stderr


# ------------------------------------------------------------ claim evaluation (no engine)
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
    assert report.evaluate(check, paper, measured) == status


def test_evaluate_rejects_malformed_checks():
    with pytest.raises(ValueError, match="unknown operation"):
        report.evaluate("about:0.1", "1", 1.0)
    with pytest.raises(ValueError, match="unknown regime"):
        report.evaluate("regimes:double:none", "", ["double", "sometimes"])


def test_claims_table_is_complete_and_parsable():
    c = report.load_claims()
    assert len(c) >= 38 and not c["id"].duplicated().any()
    assert {"freq_f1", "freq_f2", "freq_f3", "timing_speedup"} <= set(c["id"])
    for f in [f"Fig. {i}" for i in (3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15)]:
        assert (c["figure"] == f).any(), f
    for _, r in c.iterrows():  # every check is understood (evaluating a dummy raises nothing)
        assert r["criterion"] and r["measured_by"] and r["run"].startswith("fig")
        op = r["check"].split(":")[0]
        dummy = {"regimes": ["double", "none"], "improves": [[2, 1], [1, 0]], "equal": "x",
                 "in": "x"}.get(op, 1.0)
        assert report.evaluate(r["check"], r["paper_value"], dummy) in report.STATUSES


def _sweep(x, y, jump_rows):
    return pd.DataFrame({"wbar": x, "d4_max": y, "d4_mean": y, "d4_min": y,
                         "jump": [i in jump_rows for i in range(len(x))]})


def test_jumps_from_flag_and_from_steps():
    x = [0.90, 0.91, 0.92, 0.93, 0.94]
    y = [0.10, 0.11, 0.20, 0.19, 0.07]
    j = report.sweep_jumps(_sweep(x, y, {2, 4}))
    assert [(round(a["at"], 4), a["direction"]) for a in j] == [(0.915, "up"), (0.935, "down")]
    d = report.detect_jumps(_sweep(x, y, set()), fraction=0.3)
    assert [(round(a["at"], 4), a["direction"]) for a in d] == [(0.915, "up"), (0.935, "down")]


def test_impact_length_and_peak_and_worst():
    df = pd.DataFrame({"wbar": [0.80, 0.85, 0.90, 0.95, 0.92, 1.00],
                       "d4_max": [0.06, 0.08, 0.12, 0.15, 0.10, 0.06],
                       "stable": [True, True, True, False, True, True],
                       "regime": ["none", "single", "double", "double", "single", "none"]})
    # stable impacting segments: 0.85-0.90 only (0.90-0.95 has an unstable end)
    assert report.impact_length(df) == pytest.approx(0.05)
    assert report.impact_length(df, stable_only=False) == pytest.approx(0.10)
    assert report.peak_location(df) == 0.90
    assert report.worst_regime(df) == "double"
    assert report.worst_regime(df[df.regime == "none"]) == "none"


def _s_curve(n=201, fold=True):
    t = np.linspace(0.0, 1.0, n)
    ratio = 0.5 + t + (0.25 * np.sin(2 * np.pi * t) if fold else 0.0)  # folds back once
    d4_min = np.where(t < 0.7, -0.05, 0.05)
    return pd.DataFrame({"ratio": ratio, "d4_max": 0.05 + t, "d4_mean": 0.05 + t / 2,
                         "d4_min": d4_min, "stable": True, "branch": 0,
                         "regime": np.where(t < 0.7, "double", "none")})


def test_bifurcation_thresholds_on_a_folded_branch():
    df = _s_curve()
    t = np.linspace(0, 1, 201)
    r = df.ratio.to_numpy()
    lo_fold, hi_fold = r[t < 0.5].max(), r[t > 0.5].min()   # the multivalued ratio interval
    thr = report.threshold(df, "single_solution", "above")
    assert thr == pytest.approx(lo_fold, abs=0.02)
    assert report.threshold(df, "single_solution", "below") == pytest.approx(hi_fold, abs=0.02)
    r_imp = r[t < 0.7].max()  # last ratio that any impacting solution reaches
    assert report.threshold(df, "no_impact", "above") == pytest.approx(r_imp, abs=0.02)
    assert report.threshold(df, "no_impact", "below") == "never"
    single = _s_curve(fold=False)
    assert report.threshold(single, "single_solution", "above") == "whole range"


def test_solutions_at_merges_coincident_branches():
    a = _s_curve(fold=False)
    b = a.copy()
    b["branch"] = 1  # an up- and a down-sweep that coincide: one solution, not two
    both = pd.concat([a, b], ignore_index=True)
    assert len(report.solutions_at(both, 1.0)) == 1
    b["d4_max"] += 0.02
    assert len(report.solutions_at(pd.concat([a, b], ignore_index=True), 1.0)) == 2


def test_signal_measures():
    n, P = 256, 2
    th = np.arange(n) * 2 * np.pi * P / n
    pure = np.cos(P / P * th)  # the excitation frequency only
    assert report.superharmonic_share(pure, P) == pytest.approx(0.0, abs=1e-12)
    rich = np.cos(th) + 0.5 * np.cos(3 * th)
    assert report.superharmonic_share(rich, P) == pytest.approx(0.5 / np.sqrt(1.25))
    half = np.roll(rich, n // P)
    assert report.periodic_difference(rich, half, shifts=P) == pytest.approx(0.0, abs=1e-12)
    assert report.periodic_difference(rich, half + 0.1, shifts=1) >= 0.1


def test_paper_figure_saves_everything(tmp_path):
    df = pd.DataFrame({"wbar": [0.9, 0.92, 0.93, 0.92, 0.95], "d4_max": [0.1, 0.2, 0.3, 0.25, 0.1],
                       "d4_mean": 0.05, "d4_min": [0.05, -0.05, -0.05, 0.0, 0.05],
                       "stable": [True, True, False, True, True],
                       "regime": ["none", "double", "double", "single", "none"]})
    fig = plotting.PaperFigure("figX", b=1e-4, title="test")
    fig.line(df, "A", ls="--").points(df, "NS up", marker="o")
    paths = fig.save(tmp_path, {"series": {"A": {"zeta": 0.013}}})
    assert {p.name for p in paths.values()} == {"figX.png", "figX.pdf", "figX.csv", "figX.json"}
    data = pd.read_csv(paths["csv"])
    assert list(data["series"].unique()) == ["A", "NS up"] and len(data) == 10
    meta = plotting.read_png_metadata(paths["png"])
    assert meta["settings"] == {"series": {"A": {"zeta": 0.013}}}
    ax = fig.axes[0]
    # +-b/2 lines at +-0.05 mm on every panel; unstable part drawn thin
    assert sorted(l.get_ydata()[0] for l in ax.lines[:2]) == [-0.05, 0.05]
    widths = {l.get_linewidth() for l in ax.lines[2:] if l.get_linestyle() != "None"}
    assert widths == {plotting.STABLE_LW, plotting.UNSTABLE_LW}
    with pytest.raises(ValueError, match="settings"):
        plotting.save_figure(fig.fig, tmp_path, "figY", data, {})
