"""Atomic file output and a result cache keyed by inputs and code version.

Atomic writes (:func:`geardyn._atomic.atomic_path`, shared with the driveline's map
files): every output goes to a temporary file in the destination's own folder (same file
system), is fsync'ed, then renamed over the destination with ``os.replace`` (atomic on
POSIX and Windows). An exception or interrupt before the rename deletes the temporary
file, so a destination is either its old complete version or its new complete version,
never half-written.

Result cache: ``key = sha256(json({name, inputs, code_version}))`` with

* ``name``     the computation (e.g. ``"geardyn.hbm_response"``),
* ``inputs``   its arguments in canonical JSON (a :class:`geardyn.Parameters` by every
  field, arrays by dtype, shape and values, floats by ``repr`` so no digit is lost),
* ``code_version`` = sha256 over the code a cached computation runs: the sources of the
  engine and driveline layers (``geardyn/engine/**/*.py``, ``geardyn/driveline/**/*.py``)
  the driveline's data (``geardyn/driveline/data/*``) and the argument checks below the
  layers (``geardyn/_checks.py``, whose results feed every call). The pipeline (claims, report,
  plotting, tables, this module) is not part of it: editing the report recomputes no HBM
  or NS result. :func:`pipeline_version` hashes the pipeline the same way; the notebook
  runs of ``reproduce.py`` are keyed on both.

Entries live in ``<root>/<name>/<key>.pkl`` (pickle of value + metadata) with a
readable ``<key>.json`` beside it (inputs, compute seconds, creation time), written
atomically, so parallel notebook runs can share one cache. An entry that cannot be
read (truncated, garbage, or pickled by incompatible code) is reported in one line (a
:class:`CacheWarning` naming the file, also kept in ``cache.problems``), removed with its
sidecar, and recomputed. Exceptions are never cached.
"""
from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import hashlib
import io as _io
import json
import math
import pickle
import time
import warnings
from pathlib import Path

import numpy as np

from .._atomic import atomic_path

PACKAGE_DIR = Path(__file__).resolve().parent.parent       # geardyn/
COMPUTATION_LAYERS = ("engine", "driveline")                # what cached computations run
COMPUTATION_BELOW = ("_checks.py",)                         # ... and the checks they share
PIPELINE_LAYERS = ("pipeline",)


# ----------------------------------------------------------------------------- atomic writes
@contextlib.contextmanager
def atomic_open(path, mode: str = "w", encoding: str = "utf-8"):
    """Open a temporary file beside ``path`` for writing; rename it onto ``path`` on success.

    ``mode`` is ``"w"`` (text) or ``"wb"`` (bytes). On any exception (including
    KeyboardInterrupt) inside the ``with`` block the temporary file is removed and
    ``path`` is left untouched.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"mode: must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        text = {} if "b" in mode else {"encoding": encoding, "newline": ""}
        with open(tmp, mode, **text) as fh:
            yield fh


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def atomic_write_text(path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_open(path, "w", encoding=encoding) as fh:
        fh.write(text)
    return Path(path)


def atomic_write_json(path, obj, indent: int = 1) -> Path:
    """Write ``obj`` (made JSON-safe by :func:`to_jsonable`) to ``path`` atomically."""
    return atomic_write_text(path, json.dumps(to_jsonable(obj), indent=indent,
                                              allow_nan=False) + "\n")


CSV_DIGITS = 8   # significant digits of a float in a CSV output


def atomic_write_csv(path, df, **kw) -> Path:
    """Write a pandas DataFrame as CSV atomically (``index=False`` unless given), floats to
    :data:`CSV_DIGITS` significant digits: the rounding (<= 5e-8 of the value) stays a
    tenth of the tightest tolerance of a fresh run against the committed one (HBM, 1e-6 of
    the scale: geardyn.pipeline.check).
    More digits would only record the machine's rounding, and change the tracked file on
    every other machine."""
    kw.setdefault("index", False)
    kw.setdefault("float_format", f"%.{CSV_DIGITS}g")
    return atomic_write_text(path, df.to_csv(**kw))


# ------------------------------------------------------------------------ canonical inputs
def to_jsonable(obj):
    """A JSON-safe, deterministic rendering of ``obj`` (dicts sorted by key later by dumps).

    Non-finite floats become the strings "nan", "inf", "-inf"; numpy arrays become lists;
    dataclasses (e.g. :class:`geardyn.Parameters`) become dicts via ``as_dict()`` when
    they have one. Unknown types raise TypeError rather than being guessed.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, (int, np.integer)) and not isinstance(obj, bool):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if math.isfinite(x):
            return x
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()] if obj.ndim else to_jsonable(obj.item())
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "as_dict") and callable(obj.as_dict):
        return to_jsonable(obj.as_dict())
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj))
    raise TypeError(f"to_jsonable: cannot represent {type(obj).__name__!r} as JSON")


def canonical_inputs(obj):
    """Canonical, type-tagged form of inputs for hashing (floats exact via repr)."""
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return {"int": int(obj)}
    if isinstance(obj, (float, np.floating)):
        return {"float": repr(float(obj))}
    if isinstance(obj, np.ndarray):
        return {"ndarray": str(obj.dtype), "shape": list(obj.shape),
                "data": [canonical_inputs(v) for v in obj.ravel().tolist()]}
    if isinstance(obj, dict):
        return {"dict": sorted([str(k), canonical_inputs(v)] for k, v in obj.items())}
    if isinstance(obj, (list, tuple)):
        return {type(obj).__name__: [canonical_inputs(v) for v in obj]}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        fields = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
        return {"dataclass": f"{type(obj).__module__}.{type(obj).__qualname__}",
                "fields": canonical_inputs(fields)}
    raise TypeError(f"cache inputs: cannot hash {type(obj).__name__!r}; pass numbers, "
                    "strings, arrays, dicts, lists or dataclasses such as Parameters")


def layers_version(layers, package_dir=PACKAGE_DIR) -> str:
    """sha256 over the ``*.py`` sources and ``data/*`` files of the package folders
    ``layers`` (relative path + content, in sorted order; caches skipped)."""
    package_dir = Path(package_dir)
    found = []
    for layer in layers:
        d = package_dir / layer
        found += [f for f in d.rglob("*") if f.is_file()
                  and (f.suffix == ".py" or "data" in f.relative_to(d).parts[:-1])]
    h = hashlib.sha256()
    for f in sorted(found):
        if "__pycache__" in f.parts:
            continue
        h.update(f.relative_to(package_dir).as_posix().encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def code_version(package_dir=PACKAGE_DIR) -> str:
    """The version of the code cached computations run (module docstring): the engine and
    driveline layers with their data, and the argument checks below them."""
    h = hashlib.sha256(layers_version(COMPUTATION_LAYERS, package_dir).encode())
    for name in COMPUTATION_BELOW:
        f = Path(package_dir) / name
        if f.is_file():
            h.update(b"\0" + name.encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def pipeline_version(package_dir=PACKAGE_DIR) -> str:
    """The version of the pipeline (claims, report, plotting, tables, files) and its data."""
    return layers_version(PIPELINE_LAYERS, package_dir)


def cpu_model(cpuinfo="/proc/cpuinfo") -> str:
    """The processor's model name: the first ``model name`` of ``/proc/cpuinfo`` (Linux),
    else :func:`platform.processor`, else "unknown CPU model"."""
    import platform
    try:
        with open(cpuinfo, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                key, sep, value = line.partition(":")
                if sep and key.strip().lower() == "model name" and value.strip():
                    return " ".join(value.split())
    except OSError:
        pass
    return platform.processor().strip() or "unknown CPU model"


def machine_description() -> str:
    """This machine as measured now, for notes on wall times: its CPU count
    (:func:`os.cpu_count`) and model (:func:`cpu_model`), e.g. "4 CPUs, AMD EPYC 7B13"."""
    import os
    n = os.cpu_count()
    count = f"{n} CPU{'s' if n != 1 else ''}" if n else "unknown CPU count"
    return f"{count}, {cpu_model()}"


def cache_key(name: str, inputs, version: str) -> str:
    """sha256 hex digest of (name, canonical inputs, code version)."""
    blob = json.dumps({"name": name, "inputs": canonical_inputs(inputs), "code": version},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def _safe_dirname(name: str) -> str:
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in name)


# ---------------------------------------------------------------------------------- cache
class CacheWarning(UserWarning):
    """A cache entry could not be read (it is removed and recomputed)."""


@dataclasses.dataclass
class CacheEvent:
    """One cached call: whether it hit, its compute time (when it was computed)."""

    name: str
    key: str
    hit: bool
    seconds: float  # wall seconds of the computation (of the original run on a hit)
    created: str  # ISO time of the computation
    load_seconds: float = 0.0


class Cache:
    """Result cache under ``root`` (default layout: ``paper_figures/.cache``).

    ``cache.call(func, *args, **kwargs)`` returns ``func(*args, **kwargs)``, loading it
    from disk when an entry with the same (name, inputs, code version) exists. Every
    call is logged in ``cache.events`` (and so is every entry used through ``get``/``put``
    and reported with :meth:`record`). ``enabled=False`` computes always (and logs).
    """

    def __init__(self, root, enabled: bool = True, version: str | None = None):
        self.root = Path(root)
        self.enabled = bool(enabled)
        self.version = version if version is not None else code_version()
        self.events: list[CacheEvent] = []
        self.problems: list[str] = []  # one line per unreadable entry found (and removed)

    # -- low level
    def key(self, name: str, inputs) -> str:
        return cache_key(name, inputs, self.version)

    def _paths(self, name: str, key: str):
        d = self.root / _safe_dirname(name)
        return d / f"{key}.pkl", d / f"{key}.json"

    def get(self, name: str, inputs):
        """(hit, value, meta); a missing or unreadable entry gives (False, None, None)."""
        if not self.enabled:
            return False, None, None
        pkl, side = self._paths(name, self.key(name, inputs))
        try:
            with open(pkl, "rb") as fh:
                entry = pickle.load(fh)
            if not isinstance(entry, dict) or not isinstance(entry.get("meta"), dict) \
                    or "value" not in entry:
                raise ValueError("not a cache entry (no value and meta)")
            return True, entry["value"], entry["meta"]
        except FileNotFoundError:
            return False, None, None
        except Exception as exc:  # truncated, garbage or incompatible entry: recompute
            self._discard(pkl, side, exc)
            return False, None, None

    def _discard(self, pkl: Path, side: Path, exc: Exception) -> None:
        """Report an unreadable entry in one line, remove it and its sidecar."""
        try:
            where = pkl.relative_to(self.root)
        except ValueError:
            where = pkl
        reason = f"{type(exc).__name__}: {exc}".splitlines()[0][:120]
        line = (f"cache: entry {self.root.name}/{where} is unreadable ({reason}); removed, "
                "recomputing")
        for f in (pkl, side):
            with contextlib.suppress(OSError):
                f.unlink()
        self.problems.append(line)
        warnings.warn(line, CacheWarning, stacklevel=4)

    def put(self, name: str, inputs, value, meta: dict | None = None) -> str:
        """Store ``value`` (pickled) and a readable JSON sidecar; returns the key."""
        key = self.key(name, inputs)
        meta = dict(meta or {})
        meta.setdefault("created", _dt.datetime.now().isoformat(timespec="seconds"))
        meta.update(name=name, key=key, code_version=self.version)
        if not self.enabled:
            return key
        pkl, side = self._paths(name, key)
        buf = _io.BytesIO()
        try:
            pickle.dump({"value": value, "meta": meta}, buf, protocol=pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, TypeError, AttributeError) as exc:
            warnings.warn(f"cache: result of {name} cannot be pickled ({exc!r}); not cached",
                          RuntimeWarning, stacklevel=3)
            return key
        atomic_write_bytes(pkl, buf.getvalue())
        try:
            readable = to_jsonable(inputs)
        except TypeError:
            readable = repr(inputs)
        atomic_write_json(side, {"meta": meta, "inputs": readable})
        return key

    # -- high level
    def call(self, func, *args, cache_name: str | None = None, **kwargs):
        """``func(*args, **kwargs)`` through the cache (``cache_name`` defaults to
        ``module.qualname`` of ``func``)."""
        qual = getattr(func, "__qualname__", None)
        if cache_name is None and (qual is None or "<" in qual):
            raise ValueError(f"cache_name: required for {func!r} (a lambda or local function "
                             "has no unique name to key the cache by)")
        name = cache_name or f"{getattr(func, '__module__', '')}.{qual}"
        inputs = {"args": list(args), "kwargs": kwargs}
        t0 = time.perf_counter()
        hit, value, meta = self.get(name, inputs)
        if hit:
            self.events.append(CacheEvent(name, self.key(name, inputs), True,
                                          float(meta.get("seconds", float("nan"))),
                                          str(meta.get("created", "")),
                                          time.perf_counter() - t0))
            return value
        t0 = time.perf_counter()
        value = func(*args, **kwargs)
        seconds = time.perf_counter() - t0
        created = _dt.datetime.now().isoformat(timespec="seconds")
        key = self.put(name, inputs, value, {"seconds": seconds, "created": created})
        self.events.append(CacheEvent(name, key, False, seconds, created))
        return value

    def record(self, name: str, inputs, hit: bool, seconds: float, created: str = "") -> None:
        """Log a cached computation made through :meth:`get` and :meth:`put` instead of
        :meth:`call` (the tasks of :func:`geardyn.driveline.cluster.run_tasks`, computed in
        other processes): it counts in :meth:`summary` and :meth:`results_summary` like a
        call. ``seconds``: its compute time (of the original run on a hit)."""
        self.events.append(CacheEvent(name, self.key(name, inputs), bool(hit), float(seconds),
                                      str(created)))

    @property
    def last(self) -> CacheEvent | None:
        return self.events[-1] if self.events else None

    def summary(self) -> dict:
        """Counts and seconds of this session's calls (for the run log: they depend on
        what was in the cache, not only on the results)."""
        hits = [e for e in self.events if e.hit]
        miss = [e for e in self.events if not e.hit]
        return {"hits": len(hits), "misses": len(miss),
                "computed_seconds": float(sum(e.seconds for e in miss)),
                "problems": list(self.problems),
                "events": [dataclasses.asdict(e) for e in self.events]}

    def results_summary(self) -> dict:
        """What the results cost, the same whether they were computed now or loaded:
        the number of cached calls and the compute seconds of their results (the seconds
        of the original computation on a hit)."""
        return {"calls": len(self.events),
                "seconds": float(sum(e.seconds for e in self.events
                                     if math.isfinite(e.seconds)))}
