"""The paper's figure layout (geardyn.pipeline.plotting, mapplots): files, metadata,
styles, and legends that show what is drawn."""
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import LogNorm, to_rgba
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from geardyn.driveline.results import Diagram, Orbits
from geardyn.pipeline import mapplots, plotting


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


def test_stacked_numbers_traces_results_or_tables():
    """Traces given as results with different facts (as the true-orbit results carry) or
    as tables join into one plain table, each numbered in ``piece``, the inputs left as
    they were."""
    a = Orbits(pd.DataFrame({"wbar": [0.8, 0.81], "d4_max": [1.0, 2.0]}),
               conditioning={"table": pd.DataFrame({"x": [1]})}, stop_reasons=["a"])
    b = Orbits(pd.DataFrame({"wbar": [1.05], "d4_max": [3.0]}),
               conditioning={"table": pd.DataFrame({"x": [2]})}, stop_reasons=["b"])
    out = plotting.stacked([a, b])
    assert type(out) is pd.DataFrame
    assert out["piece"].tolist() == [0, 0, 1] and out["d4_max"].tolist() == [1.0, 2.0, 3.0]
    assert out.attrs == {} and a.stop_reasons == ["a"] and "piece" not in a.columns
    assert a["d4_max"].tolist() == [1.0, 2.0]
    # a trace of several branches (an orbit_response table) is drawn branch by branch;
    # results and tables mix
    c = pd.DataFrame({"wbar": [0.9, 0.91, 0.88, 0.89], "d4_max": [1.0] * 4, "branch": [0, 0, 1, 1]})
    assert plotting.stacked([a, c, b])["piece"].tolist() == [0, 0, 1, 1, 2, 2, 3]
    assert "piece" not in c.columns and c["branch"].tolist() == [0, 0, 1, 1]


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

    assert key("Hill") == ["unstable (Hill): thin dashed, in the curve's colour"]
    assert key("Floquet") == ["unstable (Floquet): thin dashed, in the curve's colour"]
    assert key("Floquet", "Hill") == ["unstable (Hill or Floquet): thin dashed, in the curve's colour"]
    with pytest.raises(ValueError, match="stability"):
        plotting.PaperFigure("figZ").line(df, "x", stability="monodromy")


# ------------------------------------------------------------------ legends and markings

def _rgba(c):
    return tuple(np.round(to_rgba(c), 3))


def _parts(line, colour=True):
    """The visible parts of a Line2D: its line (style, width, colour, alpha) and its marker
    (shape, size, face, edge); ``colour=False`` leaves the line's colour out."""
    out = set()
    alpha = 1.0 if line.get_alpha() is None else round(float(line.get_alpha()), 3)
    if line.get_linestyle() not in ("None", "none", " ", ""):
        out.add(("line", line.get_linestyle(), round(float(line.get_linewidth()), 2),
                 _rgba(line.get_color()) if colour else None, alpha))
    if line.get_marker() not in ("None", "none", " ", "", None):
        out.add(("marker", line.get_marker(), round(float(line.get_markersize()), 2),
                 _rgba(line.get_markerfacecolor()), _rgba(line.get_markeredgecolor())))
    return out


def _drawn_lines(fig):
    """The Line2D artists with data on the figure's axes (colour bars have none)."""
    return [ln for ax in fig.axes for ln in ax.get_lines()
            if np.isfinite(np.asarray(ln.get_ydata(), float)).any()]


def _generic(handle):
    # the one key of the thin dashed unstable parts stands for every series colour
    return handle.get_label().startswith("unstable (")


def _assert_keys_match(fig):
    """Every part of every legend key is drawn, and every drawn part has a key."""
    handles = fig.legends[0].legend_handles
    keys = [h for h in handles if isinstance(h, Line2D)]
    drawn = set().union(*(_parts(ln) for ln in _drawn_lines(fig)))
    drawn_no_colour = set().union(*(_parts(ln, False) for ln in _drawn_lines(fig)))
    for h in keys:
        parts = _parts(h, colour=not _generic(h))
        missing = parts - (drawn_no_colour if _generic(h) else drawn)
        assert not missing, f"legend key {h.get_label()!r} draws {missing}, not in the axes"
    keyed = set().union(*(_parts(h) for h in keys if not _generic(h)))
    keyed_no_colour = set().union(*(_parts(h, False) for h in keys if _generic(h)))
    for ln in _drawn_lines(fig):
        for p in _parts(ln):
            q = p[:3] + (None,) + p[4:] if p[0] == "line" else p
            assert p in keyed or q in keyed_no_colour, f"drawn {p} has no legend key"
    return handles


def _response(n=40):
    w = np.linspace(0.85, 0.95, n)
    st = np.ones(n, bool)
    st[15:22] = False
    orbit = np.ones(n, bool)
    orbit[10:25] = False
    return pd.DataFrame({"wbar": w, "d4_max": 0.05 + 0.01 * np.sin(30 * w), "d4_mean": 0.05,
                         "d4_min": 0.05 - 0.1 * np.sin(30 * w) ** 2, "stable": st,
                         "orbit": orbit})


def _ns(markers):
    w = np.linspace(0.85, 0.95, 6)
    return pd.DataFrame({"wbar": w, "d4_max": 0.06, "d4_mean": 0.04, "d4_min": -0.05,
                         "motion": markers})


def _bifurcation(stable=None, orbit=None):
    r = np.linspace(0.5, 2.0, 30)
    df = pd.DataFrame({"ratio": r, "d4_max": 0.052 + 0.001 * r, "d4_mean": 0.04,
                       "d4_min": np.where(r < 1.0, -0.051, 0.05),
                       "stable": np.ones(30, bool) if stable is None else stable,
                       "branch": 0})
    if orbit is not None:
        df["orbit"] = orbit
    return Diagram(table=df, parameter="T_Du", stability="hill")


def test_legend_keys_are_the_markers_drawn():
    """Figs. 3 and 11 showed "NS chaotic" as an orange dot where the chaotic NS points were
    orange "+" or diamonds: every key is now built from what is drawn, each chaotic series
    with its own marker, and a kind that is not drawn has no key."""
    fig = plotting.PaperFigure("figK")
    fig.line(_response(), "HBM")
    fig.points(_ns(["periodic"] * 5 + ["chaotic"]), "NS up", marker="o")
    fig.points(_ns(["chaotic", "quasi-periodic"] + ["periodic"] * 4), "NS down", marker="+",
               color="tab:blue")
    fig.finish()
    try:
        handles = _assert_keys_match(fig.fig)
        chaotic = {h.get_label(): h.get_marker() for h in handles
                   if "chaotic" in h.get_label()}
        assert sorted(chaotic.values()) == ["+", "o"], chaotic
        assert all(_rgba(h.get_color()) == _rgba(plotting.MOTION_COLORS["chaotic"])
                   for h in handles if "chaotic" in h.get_label())
        assert not any("not settled" in h.get_label() for h in handles)
    finally:
        plt.close(fig.fig)

    fig = plotting.PaperFigure("figB", xlabel=plotting.RATIO_LABELS["T_Du"])
    fig.bifurcation(_bifurcation(orbit=np.arange(30) < 10), x="ratio")
    fig.points(_ns(["periodic"] * 5 + ["chaotic"]).assign(ratio=np.linspace(0.5, 2, 6)),
               "NS", x="ratio", marker="D", color="tab:blue", size=3.5)
    fig.finish()
    try:
        handles = _assert_keys_match(fig.fig)     # all stable: no key for unstable values
        assert not any("unstable" in h.get_label() for h in handles)
        [d] = [h for h in handles if "chaotic" in h.get_label()]
        assert d.get_marker() == "D"
    finally:
        plt.close(fig.fig)


def test_jump_lines_are_named_in_the_legend():
    """Fig. 5's jump labels, written into panel (a), ran over the curves and did not say
    whose jumps they were: vlines draws them on every panel with one key that names them."""
    fig = plotting.PaperFigure("figJ")
    fig.line(_response(), "HBM")
    fig.vlines([0.88, 0.91], "down-sweep jumps of N_max = 6 at 0.880, 0.910", ls="--")
    fig.vlines([], "up-sweep jumps (none)")
    fig.finish()
    try:
        handles = _assert_keys_match(fig.fig)
        assert [h.get_label() for h in handles if "jump" in h.get_label()] == [
            "down-sweep jumps of N_max = 6 at 0.880, 0.910"]
        for ax in fig.axes:
            xs = sorted(ln.get_xdata()[0] for ln in ax.get_lines() if ln.get_linestyle() == "--"
                        and len(ln.get_xdata()) == 2 and ln.get_xdata()[0] == ln.get_xdata()[1])
            assert xs == [0.88, 0.91]
        assert not fig.axes[0].texts
    finally:
        plt.close(fig.fig)


def test_threshold_lines_of_several_sources_are_told_apart_without_colour():
    """Figs. 11-15 draw thresholds of three sources (NS located, HBM, paper) in one line
    style per condition: each source's tag stands above the top panel at its lines, one row
    per source, and in front of its legend key."""
    fig = plotting.PaperFigure("figT", xlabel="ratio")
    fig.line(_response(), "HBM")
    fig.vlines([0.92], "NS located: no-impact threshold 0.92", color="tab:blue", tag="NS")
    fig.vlines([0.9234], "HBM (hill): no-impact threshold 0.9234", color="tab:red", tag="HBM")
    fig.vlines([0.8415], "HBM (hill): single-solution threshold 0.8415", ls="--",
               color="tab:red", tag="HBM")
    fig.finish()
    try:
        labels = [h.get_label() for h in _assert_keys_match(fig.fig)]
        assert "[NS] NS located: no-impact threshold 0.92" in labels
        assert "[HBM] HBM (hill): single-solution threshold 0.8415" in labels
        tags = [(t.get_text(), t.get_position()) for t in fig.axes[0].texts]
        assert sorted(x for text, (x, _) in tags if text == "HBM") == [0.8415, 0.9234]
        rows = {text: y for text, (_, y) in tags}
        assert rows["NS"] != rows["HBM"] and min(rows.values()) > 1.0   # above the frame
        assert not fig.axes[1].texts and not fig.axes[2].texts
        # two lines of one source closer than a tag is wide get one tag, not two overprinted
        fig.vlines([0.9236], "HBM: another threshold 0.9236", color="tab:red", tag="HBM")
        assert sorted(t.get_position()[0] for t in fig.axes[0].texts
                      if t.get_text() == "HBM") == [0.8415, 0.9234]
    finally:
        plt.close(fig.fig)


def _not_orbit_marks(fig):
    return [ln for ln in _drawn_lines(fig) if ln.get_gid() == plotting.NOT_ORBIT_GID]


def test_every_hbm_figure_marks_non_orbits_alike_beneath_the_curves():
    """Fig. 5's crosses over the non-orbit points hid its curves, and Fig. 11 marked none:
    curves and bifurcation diagrams mark them with the one band of mark_not_orbit, on each
    panel, at exactly those points, below every other artist; no crosses."""
    styles = []
    for make in ("line", "bifurcation"):
        fig = plotting.PaperFigure("figN")
        if make == "line":
            df = _response()
            fig.line(df, "HBM", ls="--").line(df.assign(d4_max=df.d4_max + 0.01), "HBM 2")
            n_bad = 2 * int((~df.orbit).sum())
        else:
            df = _bifurcation(stable=np.arange(30) % 3 > 0, orbit=np.arange(30) < 12)
            fig.bifurcation(df, x="ratio")
            n_bad = int((~df["orbit"]).sum())
        fig.finish()
        try:
            marks = _not_orbit_marks(fig.fig)
            assert len(marks) == 3 * (2 if make == "line" else 1), make
            for ax in fig.axes:
                mine = [m for m in marks if m.axes is ax]
                assert mine
                others = [ln for ln in ax.get_lines() if ln not in mine]
                assert max(m.get_zorder() for m in mine) < min(o.get_zorder() for o in others)
            per_panel = sum(np.isfinite(np.asarray(m.get_xdata(), float)).sum()
                            for m in marks if m.axes is fig.axes[0])
            assert per_panel == n_bad, make
            assert not any(ln.get_marker() == "x" for ln in _drawn_lines(fig.fig))
            styles.append({frozenset(_parts(m)) for m in marks})
            [key] = [h for h in fig.fig.legends[0].legend_handles
                     if h.get_label() == plotting.NOT_ORBIT_LABEL]
            assert {frozenset(_parts(key))} == styles[-1]
        finally:
            plt.close(fig.fig)
    assert styles[0] == styles[1] and len(styles[0]) == 1


def test_true_orbits_are_drawn_above_the_hbm_series():
    """Fig. 11 hid its true-orbit line under the HBM dots: orbits (line(orbits=True)) are
    drawn above every HBM artist, on curves and bifurcation diagrams alike."""
    for make in ("line", "bifurcation"):
        fig = plotting.PaperFigure("figO")
        if make == "line":
            fig.line(_response(), "HBM")
            x = "wbar"
            orb = _response().drop(columns="orbit")
        else:
            fig.bifurcation(_bifurcation(stable=np.arange(30) % 2 > 0, orbit=np.arange(30) < 5))
            x = "ratio"
            orb = _bifurcation().to_frame().drop(columns="branch")
        hbm = set(fig.axes[0].get_lines())
        fig.line(orb, "true orbits", x=x, color="tab:purple", stability="Floquet", orbits=True)
        try:
            for ax in fig.axes:
                mine = [ln for ln in ax.get_lines() if _rgba(ln.get_color()) == _rgba("tab:purple")]
                below = [ln for ln in ax.get_lines() if ln not in mine
                         and ln.get_gid() != plotting.NOT_ORBIT_GID
                         and _rgba(ln.get_color()) != _rgba(plotting.BACKLASH_COLOR)]
                assert mine and below and (ax is not fig.axes[0] or set(below) <= hbm)
                assert min(m.get_zorder() for m in mine) > max(b.get_zorder() for b in below)
        finally:
            plt.close(fig.fig)


def _small_map(method="hbm"):
    import xarray as xr
    regime = np.array([["none", "double", "double", "single"],
                       ["none", "single", "no stable solution", "none"],
                       ["none", "none", "none", "none"]])
    category = regime.copy()
    category[0, 1] = category[0, 2] = "not an orbit"
    power = np.select([regime == "double", regime == "single", regime == "none"],
                      [3e-2, 1e-5, 0.0], np.nan)
    coex = np.zeros(regime.shape, int)
    coex[1, 1] = 1
    ratio, wbar = np.array([0.5, 1.0, 1.5]), np.array([0.85, 0.9, 0.95, 1.0])
    dims = ("ratio", "wbar")
    ds = xr.Dataset({"map_regime": (dims, regime), "map_category": (dims, category),
                     "coexistence": (dims, coex), "n_solutions": (dims, np.ones(regime.shape)),
                     "n_stable": (dims, np.ones(regime.shape)),
                     "impact_energy_max": (dims, power), "rattle_power_max": (dims, power)},
                    coords={"ratio": ratio, "wbar": wbar, "value": ("ratio", 7.2 * ratio)},
                    attrs={"parameter": "T_Du", "method": method, "orbit_threshold": 0.03})
    paper = {"side": "above", "no_impact": 1.25, "single_solution": "never"}
    thresholds = pd.DataFrame({"wbar": wbar, "no_impact": [np.nan, 1.25, 1.25, 0.75],
                               "no_impact_status": ["none", "threshold", "threshold",
                                                    "threshold"]})
    return ds, paper, thresholds


def _mesh_colours(fig):
    """The colours of the drawn cells outside the rattle-power colour scale."""
    fig.canvas.draw()
    out = set()
    for ax in fig.axes[:2]:
        for m in ax.collections:
            if isinstance(m.norm, LogNorm) or m.get_hatch():
                continue
            fc = np.asarray(m.get_facecolor())
            out |= {tuple(np.round(c, 3)) for c in fc if c[3] > 0}
    return out


def test_map_legend_has_every_drawn_element_and_nothing_else():
    """The T_Du map had a key that drew nothing (the paper's "single solution: never"), a
    white and a light grey cell kind in panel (b) without a key, and the w_bar = 0.9 line
    without one: every key is drawn, every drawn line and cell colour has a key."""
    ds, paper, th = _small_map()
    fig, _ = mapplots.map_figure(ds, paper, th)
    try:
        handles = _assert_keys_match(fig)
        patches = [h for h in handles if isinstance(h, Patch)]
        keyed = {_rgba(h.get_facecolor()) for h in patches if not h.get_hatch()}
        drawn = _mesh_colours(fig)
        assert drawn == keyed, (drawn - keyed, keyed - drawn)
        # the no-stable-solution cell is drawn in its key's grey on both panels
        grey = _rgba(mapplots.REGIME_COLORS["no stable solution"])
        for ax in fig.axes[:2]:
            fc = {tuple(np.round(c, 3)) for m in ax.collections if not isinstance(m.norm, LogNorm)
                  and not m.get_hatch() for c in np.asarray(m.get_facecolor()) if c[3] > 0}
            assert grey in fc
        assert any(h.get_hatch() for h in patches)            # a coexisting cell is drawn
        assert "never" in fig.legends[0].get_title().get_text()
    finally:
        plt.close(fig)
    ds["coexistence"][:] = 0
    fig, _ = mapplots.map_figure(ds)
    try:
        assert not any(getattr(h, "get_hatch", lambda: None)()
                       for h in fig.legends[0].legend_handles)
    finally:
        plt.close(fig)


def test_map_not_an_orbit_crosses_show_on_every_colour():
    """Grey crosses vanished on the dark rattle-power cells: they are black with a white
    edge, on both panels, at every not-an-orbit cell."""
    ds, paper, th = _small_map()
    fig, _ = mapplots.map_figure(ds, paper, th)
    try:
        for ax in fig.axes[:2]:
            [m] = [ln for ln in ax.get_lines() if ln.get_gid() == plotting.NOT_ORBIT_GID]
            assert len(m.get_xdata()) == int((ds.map_category == "not an orbit").sum())
            face, edge = to_rgba(m.get_markerfacecolor()), to_rgba(m.get_markeredgecolor())
            lum = [0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2] for c in (face, edge)]
            assert lum[0] < 0.2 and lum[1] > 0.8 and m.get_markeredgewidth() > 0
            assert m.get_marker() in Line2D.filled_markers
    finally:
        plt.close(fig)


def test_map_rattle_power_panel_names_its_method():
    """The rattle power of an HBM map lies far below the motion's where the gear impacts:
    its panel title and colour bar say whose rattle power it is."""
    for method, word in (("hbm", "HBM"), ("ns", "NS")):
        ds, paper, th = _small_map(method)
        fig, _ = mapplots.map_figure(ds, paper, th)
        try:
            assert word in fig.axes[1].get_title()
            assert word in fig.axes[2].get_ylabel()        # the colour bar
        finally:
            plt.close(fig)
