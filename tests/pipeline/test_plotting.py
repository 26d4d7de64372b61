"""The paper's figure layout (geardyn.pipeline.plotting): files, metadata, styles."""
import numpy as np
import pandas as pd
import pytest

from geardyn.pipeline import plotting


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


def test_time_history_figure_and_markdown(tmp_path):
    t = np.linspace(0, 0.03, 64, endpoint=False)
    panels = [dict(title="(a) up", t=t, ns=np.sin(300 * t) * 0.01 + 0.05, hbm=np.sin(300 * t) * 0.01 + 0.05),
              dict(title="(b) down", t=t, ns=np.cos(300 * t) * 0.05, hbm=np.cos(300 * t) * 0.04)]
    fig, data = plotting.time_history_figure(panels, b=1e-4)
    assert len(fig.axes) == 2 and list(data["panel"].unique()) == ["(a) up", "(b) down"]
    assert len(data) == 128
    with pytest.raises(ValueError, match="same length"):
        plotting.time_history_figure([dict(t=t, ns=t[:-1], hbm=t)])


def test_stacked_numbers_traces_and_drops_their_attrs():
    """Traces with different attrs (as the true-orbit tables carry) join into one table,
    each numbered in ``piece``, the inputs left as they were."""
    import pandas as pd
    from geardyn.pipeline import plotting

    a = pd.DataFrame({"wbar": [0.8, 0.81], "d4_max": [1.0, 2.0]})
    b = pd.DataFrame({"wbar": [1.05], "d4_max": [3.0]})
    a.attrs = {"table": pd.DataFrame({"x": [1]}), "stop_reasons": ["a"]}
    b.attrs = {"table": pd.DataFrame({"x": [2]}), "stop_reasons": ["b"]}
    out = plotting.stacked([a, b])
    assert out["piece"].tolist() == [0, 0, 1] and out["d4_max"].tolist() == [1.0, 2.0, 3.0]
    assert out.attrs == {} and a.attrs["stop_reasons"] == ["a"] and "piece" not in a.columns
    # a trace of several branches (an orbit_response table) is drawn branch by branch
    c = pd.DataFrame({"wbar": [0.9, 0.91, 0.88, 0.89], "d4_max": [1.0] * 4, "branch": [0, 0, 1, 1]})
    assert plotting.stacked([a, c, b])["piece"].tolist() == [0, 0, 1, 1, 2, 2, 3]


def test_legend_names_the_method_of_each_unstable_verdict():
    """Unstable parts of HBM curves are Hill's verdict, those of shooting orbits Floquet's;
    the one legend key for the thin dashed lines says which methods it stands for."""
    df = pd.DataFrame({"wbar": [0.9, 0.92, 0.93], "d4_max": [0.1, 0.2, 0.3], "d4_mean": 0.05,
                       "d4_min": [0.0, -0.05, -0.05], "stable": [True, False, True]})

    def key(*stabilities):
        fig = plotting.PaperFigure("figZ")
        for s in stabilities:
            fig.line(df, f"curve {s}", stability=s)
        labels = [t.get_text() for t in fig.finish().legends[0].get_texts()]
        return [t for t in labels if t.startswith("unstable")]

    assert key("Hill") == ["unstable (Hill), thin dashed"]
    assert key("Floquet") == ["unstable (Floquet), thin dashed"]
    assert key("Floquet", "Hill") == ["unstable (Hill or Floquet), thin dashed"]
    with pytest.raises(ValueError, match="stability"):
        plotting.PaperFigure("figZ").line(df, "x", stability="monodromy")
