"""notebooks/08_gear_pair.ipynb runs headless (papermill) and its numbers hold: the gear pair
built from its description file (geardyn/driveline/data/gear_pair.toml) against the exact
periodic orbits of the piecewise-linear matching (tests/engine/gear_pair_exact.py;
Kahraman & Singh 1990, J. Sound Vib. 142(1):49-75): HBM with N_max = 15 within 1e-4 of the
exact x max/min on both slow sweeps (measured 2.3e-5), NS within 1e-6 (measured 7e-9),
and each sweep's jump - the located fold of the HBM branch - within 1e-4 of the exact
fold found by continuing the matching equations (measured 3e-6 and 1e-5)."""
import ast
import json
from pathlib import Path

import papermill as pm

ROOT = Path(__file__).resolve().parents[1]


def test_gear_pair_notebook(tmp_path):
    out = tmp_path / "08.ipynb"
    pm.execute_notebook(str(ROOT / "notebooks" / "08_gear_pair.ipynb"), str(out),
                        kernel_name="python3", cwd=str(ROOT / "notebooks"),
                        progress_bar=False)
    texts = []
    for cell in json.loads(out.read_text())["cells"]:
        for o in cell.get("outputs", []):
            assert o.get("output_type") != "error", o
            if o.get("output_type") == "stream":
                texts.append("".join(o["text"]))
    line = next(ln for t in texts for ln in t.splitlines() if ln.startswith("summary:"))
    s = ast.literal_eval(line.split(":", 1)[1].strip())
    assert s["checked"] >= 100
    assert s["hbm_max"] < 1e-4 and s["ns_max"] < 1e-6
    for d in ("up", "down"):
        assert len(s["hbm_jumps"][d]) == len(s["exact_jumps"][d]) == 1
        assert abs(s["hbm_jumps"][d][0] - s["exact_jumps"][d][0]) < 1e-4
    assert "an error names the entry and field: gear_pair.toml: connection 'mesh'" in \
        "".join(texts)
