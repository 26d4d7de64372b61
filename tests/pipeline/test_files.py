"""Atomic writes leave no partial files; the result cache hits and misses correctly."""
import json
import os

import numpy as np
import pytest

import geardyn
from geardyn.pipeline import files as gio


def _listing(d):
    return sorted(p.name for p in d.iterdir())


def test_atomic_write_interrupted_leaves_old_file_and_no_temp(tmp_path):
    target = tmp_path / "result.csv"
    gio.atomic_write_text(target, "old complete content\n")
    with pytest.raises(RuntimeError, match="boom"):
        with gio.atomic_open(target, "w") as fh:
            fh.write("new half-written con")
            raise RuntimeError("boom")
    assert target.read_text() == "old complete content\n"
    assert _listing(tmp_path) == ["result.csv"]  # no temporary file left behind


def test_atomic_write_interrupted_new_file_never_appears(tmp_path):
    target = tmp_path / "sub" / "fig.png"

    class Interrupt(BaseException):  # like KeyboardInterrupt
        pass

    with pytest.raises(Interrupt):
        with gio.atomic_open(target, "wb") as fh:
            fh.write(b"\x89PNG partial")
            raise Interrupt()
    assert not target.exists()
    assert _listing(target.parent) == []


def test_atomic_write_success_and_permissions(tmp_path):
    p = gio.atomic_write_bytes(tmp_path / "a.bin", b"\x00\x01")
    assert p.read_bytes() == b"\x00\x01"
    mode = os.stat(p).st_mode & 0o777
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask  # not mkstemp's private 0600
    j = gio.atomic_write_json(tmp_path / "a.json", {"x": float("nan"), "y": np.arange(3)})
    assert json.loads(j.read_text()) == {"x": "nan", "y": [0, 1, 2]}


def test_cache_hit_and_miss(tmp_path):
    calls = []

    def work(params, wbar, n=3):
        calls.append((params.I_ou, wbar, n))
        return {"value": params.I_ou * wbar * n}

    p = geardyn.paper_parameters()
    cache = gio.Cache(tmp_path / ".cache", version="v1")
    r1 = cache.call(work, p, 0.9, n=3, cache_name="work")
    assert calls == [(p.I_ou, 0.9, 3)] and cache.last.hit is False
    r2 = cache.call(work, p, 0.9, n=3, cache_name="work")
    assert r2 == r1 and len(calls) == 1 and cache.last.hit is True
    assert cache.last.seconds == cache.events[0].seconds  # compute time of the original run
    # a changed input misses: parameter, argument, keyword
    cache.call(work, p.replace(I_ou=4.61e-4), 0.9, n=3, cache_name="work")
    cache.call(work, p, 0.9 + 1e-12, n=3, cache_name="work")
    cache.call(work, p, 0.9, n=4, cache_name="work")
    assert len(calls) == 4 and [e.hit for e in cache.events] == [False, True, False, False, False]
    # a new process (new Cache object, same root) hits
    again = gio.Cache(tmp_path / ".cache", version="v1")
    again.call(work, p, 0.9, n=3, cache_name="work")
    assert again.last.hit and len(calls) == 4
    # a different code version misses
    newer = gio.Cache(tmp_path / ".cache", version="v2")
    newer.call(work, p, 0.9, n=3, cache_name="work")
    assert not newer.last.hit and len(calls) == 5
    # disabled cache always computes
    off = gio.Cache(tmp_path / ".cache", version="v1", enabled=False)
    off.call(work, p, 0.9, n=3, cache_name="work")
    assert len(calls) == 6
    s = cache.summary()
    assert (s["hits"], s["misses"]) == (1, 4)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty", "not an entry"])
def test_cache_corrupt_entry_reported_removed_recomputed(tmp_path, damage):
    import pickle
    cache = gio.Cache(tmp_path, version="v1")
    cache.call(np.linspace, 0.0, 1.0, 5)
    pkl = next(tmp_path.rglob("*.pkl"))
    side = pkl.with_suffix(".json")
    assert side.is_file()
    good = pkl.read_bytes()
    pkl.write_bytes({"garbage": b"not a pickle", "truncated": good[:len(good) // 2],
                     "empty": b"", "not an entry": pickle.dumps([1, 2])}[damage])
    fresh = gio.Cache(tmp_path, version="v1")     # a new run finds the damaged entry
    with pytest.warns(gio.CacheWarning) as rec:
        out = fresh.call(np.linspace, 0.0, 1.0, 5)
    assert not fresh.last.hit and np.allclose(out, np.linspace(0, 1, 5))
    lines = [str(w.message) for w in rec]
    assert len(lines) == 1 and pkl.name in lines[0] and "removed, recomputing" in lines[0]
    assert "\n" not in lines[0] and fresh.problems == lines
    assert fresh.summary()["problems"] == lines
    # recomputed and stored again (with its sidecar): the next call hits
    assert pkl.read_bytes() != b"" and side.is_file()
    again = gio.Cache(tmp_path, version="v1")
    again.call(np.linspace, 0.0, 1.0, 5)
    assert again.last.hit and again.problems == []


def test_cache_results_summary_is_the_same_on_a_hit(tmp_path):
    a = gio.Cache(tmp_path, version="v1")
    a.call(np.linspace, 0.0, 1.0, 5)
    b = gio.Cache(tmp_path, version="v1")
    b.call(np.linspace, 0.0, 1.0, 5)
    assert b.last.hit and a.results_summary() == b.results_summary()
    assert a.summary()["misses"] == 1 and b.summary()["hits"] == 1


def _package(tmp_path):
    """A package tree with the three layers, data beside the driveline and the pipeline."""
    pkg = tmp_path / "pkg"
    for layer in ("engine", "driveline", "pipeline"):
        (pkg / layer / "data").mkdir(parents=True)
        (pkg / layer / "a.py").write_text("x = 1\n")
    (pkg / "driveline" / "data" / "t.json").write_text("{}")
    (pkg / "pipeline" / "data" / "claims.csv").write_text("id\n")
    (pkg / "_checks.py").write_text("y = 1\n")          # below the layers, shared by both
    return pkg


def test_code_version_tracks_sources(tmp_path):
    pkg = _package(tmp_path)
    v1 = gio.code_version(pkg)
    assert gio.code_version(pkg) == v1
    (pkg / "engine" / "a.py").write_text("x = 2\n")
    v2 = gio.code_version(pkg)
    (pkg / "driveline" / "data" / "t.json").write_text('{"a": 1}')
    v3 = gio.code_version(pkg)
    (pkg / "driveline" / "a.py").write_text("x = 3\n")
    v4 = gio.code_version(pkg)
    (pkg / "_checks.py").write_text("y = 2\n")     # the checks feed every cached call
    assert len({v1, v2, v3, v4, gio.code_version(pkg)}) == 5
    assert len(gio.code_version()) == 64


def test_editing_the_pipeline_keeps_the_computation_key(tmp_path):
    """Cache keys of computations hash the engine and driveline only: a report edit (or
    the claims table) recomputes no HBM or NS result, but changes the pipeline version
    that the notebook runs are keyed on."""
    pkg = _package(tmp_path)
    code, pipe = gio.code_version(pkg), gio.pipeline_version(pkg)
    key = gio.cache_key("geardyn.hbm_response", {"args": [0.8]}, code)
    (pkg / "pipeline" / "a.py").write_text("x = 'a sentence of the report changed'\n")
    (pkg / "pipeline" / "data" / "claims.csv").write_text("id\nnew\n")
    assert gio.code_version(pkg) == code
    assert gio.cache_key("geardyn.hbm_response", {"args": [0.8]}, gio.code_version(pkg)) == key
    assert gio.pipeline_version(pkg) != pipe
    (pkg / "engine" / "a.py").write_text("x = 2\n")
    assert gio.code_version(pkg) != code
    # the installed package: the computation version covers engine + driveline and the
    # argument checks below them (their results feed every cached call), nothing else
    here = gio.PACKAGE_DIR
    assert gio.COMPUTATION_LAYERS == ("engine", "driveline")
    assert gio.COMPUTATION_BELOW == ("_checks.py",) and (here / "_checks.py").is_file()
    assert gio.code_version() == gio.code_version(here) != gio.pipeline_version()
    assert gio.code_version() != gio.layers_version(("engine", "driveline"), here)


def test_cache_inputs_are_exact_and_typed():
    k = lambda x: gio.cache_key("f", x, "v")  # noqa: E731
    assert k(0.1) != k(float(np.nextafter(0.1, 1.0)))  # one ulp apart
    assert k(1) != k(1.0) and k([1, 2]) != k((1, 2))
    assert k(np.array([1.0, 2.0])) != k(np.array([1.0, 2.0], dtype=np.float32))
    with pytest.raises(TypeError, match="cannot hash"):
        k(object())


def test_cache_unpicklable_result_is_returned_not_cached(tmp_path):
    cache = gio.Cache(tmp_path, version="v1")
    with pytest.warns(RuntimeWarning, match="cannot be pickled"):
        out = cache.call(lambda x: (lambda: x), 3, cache_name="closure")
    assert out() == 3 and not list(tmp_path.rglob("*.pkl"))


def test_cache_refuses_anonymous_functions(tmp_path):
    with pytest.raises(ValueError, match="cache_name"):
        gio.Cache(tmp_path).call(lambda: 1)
