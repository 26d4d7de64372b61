"""The notebook runner (geardyn.pipeline.runner): a kernel that dies before its first reply
(two kernels started at once given the same TCP port by jupyter_client) is started again,
and no other failure is retried. papermill is replaced by a stand-in that fails as told."""
import json

import nbformat
import pytest

from geardyn.pipeline import runner


def _spec(tmp_path):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("# x")])
    src = tmp_path / "n.ipynb"
    src.write_text(nbformat.writes(nb))
    out, staging = tmp_path / "out", tmp_path / "out" / ".staging" / "r.1"
    return dict(out=str(out), staging=str(staging), staging_param=str(staging), run="r",
                notebook="n.ipynb", notebook_path=str(src), params={}, cwd=str(tmp_path),
                expected=[], key="k", out_repr="out", cache_dir=str(tmp_path / "c"),
                cache_repr="c", root=str(tmp_path))


def _papermill(monkeypatch, failures):
    import papermill
    calls = []

    def execute(nb_in, nb_out, **kw):
        calls.append(nb_out)
        if len(calls) <= len(failures):
            raise failures[len(calls) - 1]
        with open(nb_in) as f, open(nb_out, "w") as g:
            g.write(f.read())

    monkeypatch.setattr(papermill, "execute_notebook", execute)
    monkeypatch.setattr(runner.time, "sleep", lambda s: None)
    return calls


def test_a_kernel_dead_at_start_is_started_again(tmp_path, monkeypatch):
    calls = _papermill(monkeypatch, [RuntimeError("Kernel died before replying to kernel_info")])
    info = runner.execute(_spec(tmp_path), lambda *a, **k: None)
    assert info["status"] == "ok", info["error"]
    assert len(calls) == 2
    assert json.loads((tmp_path / "out" / "notebooks" / "r.ipynb").read_text())["cells"]
    assert (tmp_path / "out" / "notebooks" / ".r.key").read_text() == "k\n"


@pytest.mark.parametrize("failures, tries", [
    ([RuntimeError("Kernel died before replying to kernel_info")] * runner.KERNEL_START_TRIES,
     runner.KERNEL_START_TRIES),
    ([RuntimeError("the notebook did something else")], 1)])
def test_other_failures_and_the_last_try_fail_the_run(tmp_path, monkeypatch, failures, tries):
    calls = _papermill(monkeypatch, failures)
    info = runner.execute(_spec(tmp_path), lambda *a, **k: None)
    assert info["status"] == "failed" and len(calls) == tries
    assert str(failures[-1]) in info["error"]
    assert not (tmp_path / "out" / "notebooks" / ".r.key").exists()
