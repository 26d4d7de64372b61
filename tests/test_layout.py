"""The package's layout: three layers importing only downward (the package itself, which
imports every layer, counts as above them all; ``_atomic``, ``_version`` and ``_checks``
lie below them), no submodule named like an exported function, and the numba cache purge covering every
kernel module."""
import ast
import re
from pathlib import Path

import pytest

import geardyn

PKG = Path(geardyn.__file__).resolve().parent
LAYERS = ("engine", "driveline", "pipeline")      # bottom to top
BELOW = ("_atomic", "_version", "_checks")         # below the layers
TOP = "geardyn"                                    # the package: above every layer


def _top_names(names):
    """What ``from geardyn import names`` takes: a layer or a module below them by name,
    else something of the package itself (which imports every layer)."""
    return {n if n in LAYERS or n in BELOW else TOP for n in names}


def _imports(path, source=None, here=None):
    """geardyn layers (or TOP) a module imports, relative or absolute, in any form."""
    tree = ast.parse(path.read_text() if source is None else source)
    here = here or path.relative_to(PKG).parts[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:
                out.add(here)
            elif node.level >= 2:
                mod = (node.module or "").split(".")[0]
                out.update({mod} if mod else _top_names(a.name for a in node.names))
            elif node.module == "geardyn":
                out.update(_top_names(a.name for a in node.names))
            elif node.module and node.module.startswith("geardyn."):
                out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "geardyn":
                    out.add(TOP)
                elif a.name.startswith("geardyn."):
                    out.add(a.name.split(".")[1])
    return out


def _upward(layer, imports):
    return {m for m in imports if m in LAYERS or m == TOP} - set(
        LAYERS[:LAYERS.index(layer) + 1])


def test_layers_import_only_downward():
    for layer in LAYERS:
        for f in sorted((PKG / layer).rglob("*.py")):
            bad = _upward(layer, _imports(f))
            assert not bad, f"{f.relative_to(PKG)} imports the layer(s) above it: {bad}"


@pytest.mark.parametrize("source, bad", [
    ("from .. import __version__", {TOP}), ("from .. import pipeline", {"pipeline"}),
    ("from ..pipeline import files", {"pipeline"}), ("import geardyn", {TOP}),
    ("from geardyn import paper_parameters", {TOP}), ("import geardyn.pipeline.files", {"pipeline"}),
    ("from geardyn.pipeline import files", {"pipeline"}),
    ("from ..._version import __version__", set()), ("from .._atomic import atomic_path", set()),
    ("from .. import _version", set()), ("from ..engine import hbm", set())])
def test_every_form_of_upward_import_is_caught(source, bad):
    """The check above sees an upward import in any form (a driveline module shown)."""
    assert _upward("driveline", _imports(PKG / "driveline" / "maps.py", source,
                                         "driveline")) == bad


def test_no_submodule_shadows_an_exported_name():
    modules = {f.stem for f in PKG.rglob("*.py")} | {d.name for d in PKG.iterdir() if d.is_dir()}
    assert not set(geardyn.__all__) & modules
    for name in geardyn.__all__:
        assert callable(getattr(geardyn, name)), name


def test_the_engine_knows_no_paper():
    """No Parameters and no driveline names in the generic solvers."""
    for f in sorted((PKG / "engine").glob("*.py")):
        text = f.read_text()
        assert "Parameters" not in text and "paper_parameters" not in text, f.name
        assert not re.search(r"\bDriveline\b|\bT_Du\b|\bk_C4\b", text), f.name


def test_kernel_cache_purge_covers_every_kernel_module():
    """Every engine module with a compiled kernel, or whose records a kernel takes, is in
    the list whose hash decides when numba's disk caches are dropped."""
    kernels = {f.name for f in (PKG / "engine").glob("*.py")
               if "@njit" in f.read_text() or "ExternalFunction" in f.read_text()
               or "namedtuple(" in f.read_text()}
    assert kernels <= set(geardyn.KERNEL_MODULES), kernels - set(geardyn.KERNEL_MODULES)


@pytest.mark.parametrize("layer", LAYERS)
def test_each_layer_docstring_lists_its_modules(layer):
    """A reader opening a layer's ``__init__`` finds every module of it named there."""
    import importlib
    doc = importlib.import_module(f"geardyn.{layer}").__doc__ or ""
    modules = sorted(p.stem for p in (PKG / layer).glob("*.py") if p.stem != "__init__")
    missing = [m for m in modules if f"``{m}``" not in doc]
    assert not missing, f"geardyn/{layer}/__init__.py does not name {missing}"
