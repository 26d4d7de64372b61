"""notebooks/07_explorer.ipynb runs headless with its default values (papermill): the
widgets do not render, but the first drawing is made, through the result cache, and a
second run is served from it. (tests/test_browser.py moves a slider in a real browser.)"""
import base64
import io
import json
from pathlib import Path

import papermill as pm
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]


def _outputs(nb_path):
    outs = [o for cell in json.loads(Path(nb_path).read_text())["cells"]
            for o in cell.get("outputs", [])]
    for o in outs:
        assert o.get("output_type") != "error", o
    return outs


def _text(o):
    """An output's text: a stream's, or a display's plain text (the summary is a display
    the sliders replace)."""
    t = o["text"] if o.get("output_type") == "stream" else o.get("data", {}).get("text/plain", "")
    return "".join(t)


def _summaries(nb_path):
    return [_text(o) for o in _outputs(nb_path) if "drawn:" in _text(o)]


def _figure_titles(nb_path):
    """The titles of the PNG figures among the outputs (the explorer writes its figure's
    title into the PNG's "Title" text)."""
    return [Image.open(io.BytesIO(base64.b64decode("".join(o["data"]["image/png"])))).text.get("Title")
            for o in _outputs(nb_path) if "image/png" in o.get("data", {})]


def test_explorer_headless(tmp_path):
    kw = dict(kernel_name="python3", cwd=str(ROOT / "notebooks"), progress_bar=False,
              parameters=dict(out_dir=str(tmp_path), cache_dir=str(tmp_path / "cache")))
    pm.execute_notebook(str(ROOT / "notebooks" / "07_explorer.ipynb"),
                        str(tmp_path / "a.ipynb"), **kw)
    text = _summaries(tmp_path / "a.ipynb")[0]
    s = eval(text.split("drawn:", 1)[1].strip())          # the summary dict printed
    assert s["completed"] and s["points"] > 100
    # Case IV, zeta = 0.013, the default (Floquet) verdict: the double-sided HBM solutions
    # that Hill calls stable are unstable in their own linearisation
    assert s["stable regimes"] == ["none", "single"]
    # the Floquet-stable solutions barely touch a flank; the motion at w_bar 0.9 rattles
    # (NS, the star) with 10-100 x the largest HBM rattle power there
    assert s["stability"] == "floquet"
    assert s["max impact energy, stable (J)"] < 1e-5
    assert s["ns rattle power (W)"] > 10 * s["hbm rattle power at ns_wbar (W)"] > 0
    assert s["not an orbit"] > 0 and s["cache"] == "computed"
    assert list((tmp_path / "cache").rglob("*.pkl"))
    # one figure, titled with the parameters' values
    [title] = _figure_titles(tmp_path / "a.ipynb")
    assert title.startswith("Case IV, zeta = 0.013, k_C4 = 1838,") and "N_max = 6" in title
    pm.execute_notebook(str(ROOT / "notebooks" / "07_explorer.ipynb"),
                        str(tmp_path / "b.ipynb"), **kw)
    again = eval(_summaries(tmp_path / "b.ipynb")[0].split("drawn:", 1)[1].strip())
    assert again["cache"] == "hit" and again["max impact energy (J)"] == s["max impact energy (J)"]
