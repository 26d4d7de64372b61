"""reproduce.py end to end (quick mode, every notebook run) into a temporary folder:
exit status, outputs exist, the report parses and every claim was judged.

The whole quick run takes ~2-3 min on 2 cores (target <= 3 min); it is run once per
session (module fixture) and shared by the tests below.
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
sys.path.insert(0, str(ROOT))
import reproduce  # noqa: E402

RUN_IDS = [r.id for r in reproduce.RUNS]


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper_figures")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "reproduce.py"), "--quick", "--only", ",".join(RUN_IDS),
         "--out", str(out), "--jobs", "2"],
        capture_output=True, text=True, timeout=1200, cwd=ROOT)
    return out, proc


def test_exit_status_and_progress(quick_run):
    out, proc = quick_run
    assert proc.returncode == 0, proc.stdout[-5000:] + proc.stderr[-5000:]
    n = len(RUN_IDS)
    assert f"[{n}/{n}]" in proc.stdout
    for rid in RUN_IDS:
        assert f" {rid} " in proc.stdout or f" {rid}  " in proc.stdout, rid


def test_outputs_exist(quick_run):
    out, _ = quick_run
    names = ["REPORT.md", "natural_frequencies.csv", "timing.json", "fig04.png", "fig04.pdf",
             "fig04.csv", "fig04.json", "fig05_convergence.csv"] + \
        [f"table{i}.{ext}" for i in (1, 2, 3, 4) for ext in ("csv", "md")]
    for rid in RUN_IDS:
        names += [f"{rid}.{e}" for e in ("png", "pdf", "csv", "json")]
        names += [f"notebooks/{rid}.ipynb", f"claims/{rid}.json"]
    for name in names:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert not list(out.rglob("*.tmp*")), "temporary files left behind"
    # figure metadata: every parameter that produced it, embedded in the PNG too
    meta = json.loads((out / "fig02.json").read_text())
    assert meta["settings"]["parameters"]["k_C"] == [10.1, 61.8, 595.8, 1838.0]
    assert plotting.read_png_metadata(out / "fig02.png") == meta
    assert b"code_version" in (out / "fig02.pdf").read_bytes()
    for rid in RUN_IDS:
        assert plotting.read_png_metadata(out / f"{rid}.png")["settings"], rid
    # the notebook kernel ran on this interpreter (so a fresh venv needs nothing else)
    assert json.loads((out / "claims" / "fig02.json").read_text())["python"] == sys.executable
    t2 = pd.read_csv(out / "table2.csv")
    assert t2.loc[t2.symbol == "I_f", "value"].item() == pytest.approx(0.138)
    # every plotted series of a frequency response figure covers omega_bar, in mm
    d6 = pd.read_csv(out / "fig06.csv")
    assert set(d6["series"]) == {"Case I", "Case II", "Case III", "Case IV"}
    assert d6["x"].between(0.7, 1.1).all() and d6["d4_max"].abs().max() < 1.0
    # Fig. 4: HBM and NS on the same time samples, two panels (up, down)
    d4 = pd.read_csv(out / "fig04.csv")
    assert d4["panel"].nunique() == 2 and d4[["HBM d4 (mm)", "NS d4 (mm)"]].notna().all().all()
    # timing measured in this run, both computations positive
    t = json.loads((out / "timing.json").read_text())
    assert t["hbm_seconds"] > 0 and t["ns_seconds"] > 0 and t["quick"] is True
    conv = pd.read_csv(out / "fig05_convergence.csv")
    assert [(int(a), int(b)) for a, b in zip(conv["N_max"], conv["eta"])] == \
        [(1, 1), (3, 1), (6, 1), (6, 2)]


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
    # every claim was measured and judged: none left "not run", none errored
    assert not [c for c, s in st.items() if s.endswith("not run") or s.endswith("error")], st
    assert all(s.endswith("reproduced") for s in st.values())
    text = (out / "REPORT.md").read_text()
    for rid in RUN_IDS:
        assert f"![{rid}]({rid}.png)" in text, rid
    assert "1 min 29 s" in text and "## Notes from the notebook runs" in text
    # the timing table holds numbers measured here, not placeholders
    timing = text[text.index("## Computation time"):].split("##")[1]
    assert "not run" not in timing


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


# ------------------------------------------------- helpers used by notebooks 02-04
def _trace(wbar, d4_min, completed, stop="", stable=True, end=1.05):
    d = pd.DataFrame({"wbar": wbar, "d4_max": 0.06, "d4_mean": 0.05, "d4_min": d4_min,
                      "stable": stable, "regime": ["none" if m >= 0.05 else "double"
                                                   for m in d4_min]})
    d.attrs = {"completed": completed, "stop_reason": stop, "seconds": 1.0,
               "settings": {"wbar_end": end}}
    return d


def test_join_traces_pieces_coverage_and_impact_length():
    # traced up: folds and turns back below the start; traced down: reaches the start
    up = _trace([0.80, 0.85, 0.90, 0.85, 0.79], [0.05, -0.06, -0.06, -0.06, 0.05], False,
                "turned back")
    down = _trace([1.05, 0.95, 0.90, 0.80], [0.05, -0.06, -0.06, 0.05], True, "reached")
    j = report.join_traces(up, down)
    assert list(j["piece"]) == [0] * 5 + [1] * 4
    assert j.attrs["completed"] and j.attrs["covered"] and j.attrs["gaps"] == []
    # impacting stable segments: 0.85-0.90 and 0.90-0.85 (up), 0.95-0.90 (down); the
    # jump from the last up point (0.79) to the first down point (1.05) is no segment
    assert report.impact_length(j) == pytest.approx(0.05 + 0.05)
    alone = report.join_traces(up)
    assert not alone.attrs["completed"] and alone.attrs["gaps"] == [(pytest.approx(0.90), 1.05)]
    d2 = _trace([1.05, 0.93], [0.05, 0.05], False, "stopped")
    both = report.join_traces(up, d2)
    assert not both.attrs["completed"] and both.attrs["gaps"] == [(pytest.approx(0.90), 0.93)]
    # plotted trace by trace: no line joins the two traces
    fig = plotting.PaperFigure("x").line(j, "joined")
    for ln in fig.axes[0].lines[2:]:
        x = ln.get_xdata()
        assert not (0.79 in x and 1.05 in x)


def test_sweep_difference_includes_non_periodic_points():
    hbm = pd.DataFrame({"wbar": [0.8, 0.9, 1.0], "d4_max": 0.06, "d4_mean": 0.05, "d4_min": 0.05})
    ns = pd.DataFrame({"wbar": [0.85, 0.95], "d4_max": [0.06, 0.10], "d4_mean": 0.05,
                       "d4_min": 0.05, "converged": [True, False]})
    d, n = report.sweep_difference(ns, hbm)
    assert (d, n) == (pytest.approx(0.04), 2)
    d, n = report.sweep_difference(ns, hbm, converged_only=True)
    assert (d, n) == (pytest.approx(0.0), 1)
    d, n = report.sweep_difference(ns, hbm, exclude=[0.95], window=0.01)
    assert (d, n) == (pytest.approx(0.0), 1)


class _FakeBasis:
    def __init__(self, eta):
        self.eta = eta


class _FakeBranch:
    """d4_time of a branch point: one base period of cos(eta' t) ... in mm."""

    def __init__(self, eta):
        self.basis = _FakeBasis(eta)

    def d4_time(self, i, n):
        tau = 2 * np.pi * np.arange(n) / n
        return np.cos(tau) + (0.1 * np.cos(tau / 1) if self.basis.eta == 1 else 0.0)


def test_hbm_periods_repeats_the_base_period():
    for eta in (1, 2):
        br = _FakeBranch(eta)
        y = report.hbm_periods(br, 0, periods=2, samples=16)
        assert y.shape == (32,)
        base = br.d4_time(0, 16 * eta)
        assert np.allclose(y, np.tile(base, 2 // eta))
    with pytest.raises(ValueError, match="periods"):
        report.hbm_periods(_FakeBranch(1), 0, periods=0, samples=16)


def test_time_history_figure_and_markdown(tmp_path):
    t = np.linspace(0, 0.03, 64, endpoint=False)
    panels = [dict(title="(a) up", t=t, ns=np.sin(300 * t) * 0.01 + 0.05, hbm=np.sin(300 * t) * 0.01 + 0.05),
              dict(title="(b) down", t=t, ns=np.cos(300 * t) * 0.05, hbm=np.cos(300 * t) * 0.04)]
    fig, data = plotting.time_history_figure(panels, b=1e-4)
    assert len(fig.axes) == 2 and list(data["panel"].unique()) == ["(a) up", "(b) down"]
    assert len(data) == 128
    with pytest.raises(ValueError, match="same length"):
        plotting.time_history_figure([dict(t=t, ns=t[:-1], hbm=t)])
    md = report.dataframe_markdown(pd.DataFrame({"a": [1.23456, float("nan")], "b|c": ["x", "y"]}))
    assert md.splitlines()[0] == "| a | b\\|c |" and "1.235" in md and "—" in md
