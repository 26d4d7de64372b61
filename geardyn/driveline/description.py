"""The driveline description a user writes: a TOML (or JSON) file loaded into a model.

A description lists inertias, the connections that join them (a tree: n inertias, n - 1
connections, every inertia reached) and the excitation, in SI units (kg m^2, N m/rad,
N/m, m, rad, N m). The paper's driveline (``data/paper.toml``) and the spur gear pair of
Kahraman & Singh (``data/gear_pair.toml``) ship as examples; docs/model.md, section 21 is
the reference of every field. The shape::

    format = 1                 # the version of this format
    name = "my_driveline"
    omega_ref = 380.76         # rad/s: w_bar = w / omega_ref
    observe = "mesh_u"         # the mesh whose rattle is measured (default: the only mesh)
    zeta = 0.013               # modal damping ratio of the linearised system (default 0)
    balance = "vehicle"        # optional: this inertia's drag closes the rigid-body balance

    [[inertia]]                # name, J; optional torque (signed, N m) and drag (resisting)
    name = "flywheel"
    J = 0.138
    torque = 168.9

    [[connection]]             # type = "shaft" | "clutch" | "mesh", between = [a, b]
    type = "mesh"              # u = R_a theta_a + R_b theta_b (m)
    name = "mesh_u"
    between = ["input_shaft", "unloaded_gear"]
    radii = [0.0459, 0.0356]
    k = 2.7e8                  # N/m
    b = 1e-4                   # total backlash, m
    sigma = 1e10               # smoothing factor 1/m (inf: the exact piecewise law)

    [[excitation]]             # a torque harmonic amplitude cos(order w t + phase)
    name = "engine"
    on = "flywheel"
    amplitude = 251.5

Shafts take ``k`` (N m/rad), clutch dampers the stage lists ``k``, ``H``, ``phi_p``,
``phi_n`` (magnitudes) and ``sigma_C``, ``sigma_H``, ``T_Pr1``, ``T_Pr2``, ``phi_Pr``
(Eqs. 3-6) and ``hysteresis`` (the reading of Eq. 6: "printed", the default, or
"symmetric", docs/model.md section 5); every connection may add a viscous ``c``, a characteristic ``scale`` of its
coordinate, a ``coordinate`` name and an ``output`` name (the paper's unloaded mesh has
``output = "d4"``). Its named parameters, for :meth:`Driveline.at` and ``bifurcation``,
are ``"<entry>.<field>"`` with ``[i]`` for a list element: ``"mesh_u.b"``,
``"clutch.k[-1]"``, ``"vehicle.drag"``, ``"engine.amplitude"``, and ``"zeta"``.

Every error names the file, the entry and the field: ``paper.toml: connection 'mesh_u'
(connection[2]): b: must be a positive finite number, got -1.0``.
"""
from __future__ import annotations

import copy
import json
import math
import numbers
import re
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:     # Python 3.10
    import tomli as tomllib

DATA = Path(__file__).with_name("data")
FORMAT = 1
TYPES = ("shaft", "clutch", "mesh")
_COMMON = {"type": None, "name": None, "between": None, "c": 0.0, "scale": None,
           "coordinate": None, "output": None}
FIELDS = {
    "inertia": {"name": None, "J": None, "torque": 0.0, "drag": 0.0},
    "shaft": dict(_COMMON, k=None),
    "clutch": dict(_COMMON, k=None, H=None, phi_p=None, phi_n=None, sigma_C=None,
                   sigma_H=None, T_Pr1=0.0, T_Pr2=0.0, phi_Pr=0.0, hysteresis="printed"),
    "mesh": dict(_COMMON, radii=None, k=None, b=None, sigma=math.inf),
    "excitation": {"name": None, "on": None, "order": 1.0, "amplitude": None, "phase": 0.0},
}
TOP = {"format": None, "name": None, "omega_ref": None, "observe": None, "zeta": 0.0,
       "balance": None, "inertia": None, "connection": None, "excitation": []}
STAGES = ("k", "H", "phi_p", "phi_n")


class DescriptionError(ValueError):
    """A description that cannot be loaded: the message names file, entry and field."""


def packaged() -> dict:
    """The descriptions that ship with geardyn: name -> path."""
    return {p.stem: p for p in sorted(DATA.glob("*.toml"))}


def driveline_file(name: str) -> Path:
    """The path of the packaged description ``name`` (copy it to edit your own)."""
    files = packaged()
    if name not in files:
        raise ValueError(f"name: no packaged driveline {name!r} (packaged: "
                         f"{', '.join(files)})")
    return files[name]


def load_driveline(name_or_path):
    """The :class:`~geardyn.driveline.model.Driveline` of a description: a packaged one by
    name (``"paper"``, ``"gear_pair"``) or a ``.toml`` / ``.json`` file by path."""
    if isinstance(name_or_path, str) and name_or_path in packaged():
        path = packaged()[name_or_path]
    elif isinstance(name_or_path, (str, Path)):
        path = Path(name_or_path)
        if not path.is_file():
            raise ValueError(f"name_or_path: {str(name_or_path)!r} is neither a packaged "
                             f"driveline ({', '.join(packaged())}) nor a file")
    else:
        raise TypeError(f"name_or_path: expected a packaged driveline's name or a file path, "
                        f"got {type(name_or_path).__name__}")
    raw = read(path)
    return build(raw, path.name)


def read(path: Path) -> dict:
    """The raw description (a dict) of a TOML or JSON file."""
    path = Path(path)
    kind = {".json": "JSON", ".toml": "TOML"}.get(path.suffix.lower())
    if kind is None:
        raise DescriptionError(f"{path.name}: a description is a .toml or .json file")
    try:
        text = path.read_text(encoding="utf-8")
        return json.loads(text) if kind == "JSON" else tomllib.loads(text)
    except UnicodeDecodeError as exc:
        raise DescriptionError(f"{path.name}: not UTF-8 text ({exc})") from None
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as exc:
        raise DescriptionError(f"{path.name}: not a valid {kind} file: {exc}") from None


def build(raw: dict, source: str = "<description>"):
    """The Driveline of a raw description dict (validated, defaults filled)."""
    from .model import Driveline
    return Driveline(None, _spec=resolve(raw, source), _raw=copy.deepcopy(raw),
                     _source=source)


# ------------------------------------------------------------------------- validation
def _real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


class _Where:
    def __init__(self, source, entry=""):
        self.source, self.entry = source, entry

    def error(self, field, msg):
        where = f"{self.source}: {self.entry}: " if self.entry else f"{self.source}: "
        return DescriptionError(f"{where}{field}: {msg}")

    def number(self, d, field, positive=False, nonneg=False, inf=False, unit_range=False):
        v = d[field]
        try:
            ok = _real(v) and (math.isfinite(v) or (inf and v == math.inf))
        except OverflowError:     # an integer too large for a float
            ok = False
        if ok and positive:
            ok = v > 0
        if ok and nonneg:
            ok = v >= 0
        if ok and unit_range:
            ok = 0 <= v < 1
        if not ok:
            what = ("a number in [0, 1)" if unit_range else
                    "a positive number (inf for the exact piecewise law)" if inf else
                    "a positive finite number" if positive else
                    "a non-negative finite number" if nonneg else "a finite number")
            raise self.error(field, f"must be {what}, got {v!r}")
        return float(v)

    def text(self, d, field):
        v = d[field]
        if not isinstance(v, str) or not v:
            raise self.error(field, f"must be a non-empty string, got {v!r}")
        return v


def _fields(where, d, allowed, kind):
    if not isinstance(d, dict):
        raise where.error(kind, f"must be a table of fields, got {d!r}")
    out = {}
    for k in d:
        if k not in allowed:
            raise where.error(k, f"unknown field of a {kind} (known: {', '.join(allowed)})")
    for k, default in allowed.items():
        if k in d:
            out[k] = d[k]
        elif default is None and k not in ("scale", "coordinate", "output", "observe",
                                           "balance"):
            needed = [x for x, v in allowed.items() if v is None
                      and x not in ("scale", "coordinate", "output", "observe", "balance")]
            raise where.error(k, f"missing (a {kind} needs {', '.join(needed)})")
        else:
            out[k] = copy.deepcopy(default)
    return out


def resolve(raw: dict, source: str = "<description>") -> dict:
    """The validated description: every field checked and named in errors, defaults
    filled, the balance closed. Raises :class:`DescriptionError`."""
    top = _Where(source)
    if not isinstance(raw, dict):
        raise top.error("description", f"must be a table, got {type(raw).__name__}")
    s = _fields(top, raw, TOP, "description")
    if type(s["format"]) is not int or s["format"] != FORMAT:
        raise top.error("format", f"must be {FORMAT} (this geardyn reads format {FORMAT}), "
                                  f"got {s['format']!r}")
    top.text(s, "name")
    s["omega_ref"] = top.number(s, "omega_ref", positive=True)
    s["zeta"] = top.number(s, "zeta", unit_range=True)
    names = set()

    def entries(key, kind_of):
        lst = s[key]
        if not isinstance(lst, list) or (key != "excitation" and not lst):
            raise top.error(key, f"must be a list of tables ([[{key}]]), got {lst!r}")
        out = []
        for k, d in enumerate(lst):
            label = d.get("name") if isinstance(d, dict) else None
            w = _Where(source, f"{key} {label!r} ({key}[{k}])" if isinstance(label, str)
                       else f"{key}[{k}]")
            kind = kind_of(w, d)
            e = _fields(w, d, FIELDS[kind], kind)
            n = w.text(e, "name")
            if any(ch in n for ch in ".[] "):
                raise w.error("name", f"{n!r}: an entry name may not contain '.', '[', ']' "
                                      "or spaces (they name its parameters, '<entry>.<field>')")
            if n in names or n == "zeta":
                raise w.error("name", f"{n!r} is used twice (entry names are unique)")
            names.add(n)
            out.append((w, e))
        return out

    inertia = []
    for w, e in entries("inertia", lambda w, d: "inertia"):
        e["J"] = w.number(e, "J", positive=True)
        e["torque"] = w.number(e, "torque")
        e["drag"] = w.number(e, "drag")
        inertia.append(e)
    if len(inertia) < 2:
        raise top.error("inertia", "a driveline needs at least two inertias")
    inames = [i["name"] for i in inertia]

    def conn_kind(w, d):
        t = d.get("type") if isinstance(d, dict) else None
        if t not in TYPES:
            raise w.error("type", f"must be one of {', '.join(TYPES)}, got {t!r}")
        return t

    conns = []
    for w, e in entries("connection", conn_kind):
        bt = e["between"]
        if (not isinstance(bt, (list, tuple)) or len(bt) != 2 or bt[0] == bt[1]
                or any(x not in inames for x in bt)):
            raise w.error("between", f"must name two different inertias (of "
                                     f"{', '.join(inames)}), got {bt!r}")
        e["between"] = tuple(bt)
        e["c"] = w.number(e, "c", nonneg=True)
        for f in ("coordinate", "output"):
            if e[f] is not None:
                w.text(e, f)
        if e["scale"] is not None:
            e["scale"] = w.number(e, "scale", positive=True)
        t = e["type"]
        if t in ("shaft", "mesh"):
            e["k"] = w.number(e, "k", positive=True)
        if t == "mesh":
            r = e["radii"]
            if not isinstance(r, (list, tuple)) or len(r) != 2 or not all(
                    _real(x) and math.isfinite(x) and x > 0 for x in r):
                raise w.error("radii", f"must be two positive radii [R_a, R_b] (m), got {r!r}")
            e["radii"] = (float(r[0]), float(r[1]))
            e["b"] = w.number(e, "b", positive=True)
            e["sigma"] = w.number(e, "sigma", positive=True, inf=True)
        if t == "clutch":
            _clutch(w, e)
        conns.append(e)
    if len(conns) != len(inertia) - 1 or not _is_tree(inames, conns):
        raise top.error("connection", f"the connections must form a tree over the "
                                      f"{len(inertia)} inertias ({len(inertia) - 1} "
                                      f"connections, every inertia reached, no loop); got "
                                      f"{len(conns)}")
    meshes = [c["name"] for c in conns if c["type"] == "mesh"]
    if s["observe"] is None:
        if len(meshes) != 1:
            raise top.error("observe", f"missing: name the mesh whose rattle is measured "
                                       f"(meshes: {', '.join(meshes) or 'none'})")
        s["observe"] = meshes[0]
    elif s["observe"] not in meshes:
        raise top.error("observe", f"must name a mesh (meshes: {', '.join(meshes) or 'none'}),"
                                   f" got {s['observe']!r}")
    outs = [c.get("output") or c["name"] for c in conns]
    if len(set(outs)) != len(outs):
        raise top.error("connection", f"output names must be unique, got {outs}")
    excitation = []
    for w, e in entries("excitation", lambda w, d: "excitation"):
        if e["on"] not in inames:
            raise w.error("on", f"must name an inertia (of {', '.join(inames)}), got "
                                f"{e['on']!r}")
        e["order"] = w.number(e, "order", positive=True)
        e["amplitude"] = w.number(e, "amplitude")
        e["phase"] = w.number(e, "phase")
        excitation.append(e)
    s.update(inertia=inertia, connection=conns, excitation=excitation)
    if s["balance"] is not None:
        if s["balance"] not in inames:
            raise top.error("balance", f"must name an inertia (of {', '.join(inames)}), got "
                                       f"{s['balance']!r}")
        given = raw["inertia"][inames.index(s["balance"])]
        if isinstance(given, dict) and "drag" in given:
            raise top.error("balance", f"{s['balance']!r} closes the load balance, so its "
                                       "drag is computed: leave its drag out of the file")
        _close_balance(s, source)
    return s


def _clutch(w, e):
    n = None
    for f in STAGES:
        v = e[f]
        if not isinstance(v, (list, tuple)) or not v or not all(_real(x) and math.isfinite(x)
                                                                for x in v):
            raise w.error(f, f"must be a list of finite numbers (one per stage), got {v!r}")
        if n is not None and len(v) != n:
            raise w.error(f, f"has {len(v)} stages but k has {n}")
        n = len(v)
        e[f] = tuple(float(x) for x in v)
    if any(x <= 0 for x in e["k"]):
        raise w.error("k", f"stage stiffnesses must be positive, got {list(e['k'])}")
    if any(x < 0 for x in e["H"]):
        raise w.error("H", f"hysteresis levels must be non-negative, got {list(e['H'])}")
    for f in ("phi_p", "phi_n"):
        v = e[f]
        if v[0] <= 0 or any(b <= a for a, b in zip(v, v[1:])):
            raise w.error(f, f"transition angle magnitudes must be positive and strictly "
                             f"increasing, got {list(v)}")
    for f in ("sigma_C", "sigma_H"):
        e[f] = w.number(e, f, positive=True, inf=True)
    for f in ("T_Pr1", "T_Pr2", "phi_Pr"):
        e[f] = w.number(e, f)
    if e["hysteresis"] not in ("printed", "symmetric"):
        raise w.error("hysteresis", f"the reading of Eq. (6): 'printed' (the paper's "
                                    f"equation) or 'symmetric' (docs/model.md, section 5), "
                                    f"got {e['hysteresis']!r}")


def _is_tree(inames, conns) -> bool:
    reach, grew = {inames[0]}, True
    while grew:
        grew = False
        for c in conns:
            a, b = c["between"]
            if (a in reach) != (b in reach):
                reach |= {a, b}
                grew = True
    return len(reach) == len(inames)


def _close_balance(s, source):
    """Set the balance inertia's drag so that the static torques do no work on the
    rigid-body mode (r^T loads = 0, docs/model.md, section 10)."""
    import numpy as np

    from .model import _rigid_mode, drag_direction, static_loads
    idx = {i["name"]: k for k, i in enumerate(s["inertia"])}
    n = len(idx)
    edges = []
    for c in s["connection"]:
        a, b = idx[c["between"][0]], idx[c["between"][1]]
        w = np.zeros(n)
        w[a], w[b] = c["radii"] if c["type"] == "mesh" else (1.0, -1.0)
        edges.append((a, b, w))
    r = _rigid_mode(n, edges)
    v = idx[s["balance"]]
    loads = static_loads(s["inertia"], r)
    other = sum(r[k] * loads[k] for k in range(n) if k != v)
    inert = s["inertia"][v]
    sign = drag_direction(s["inertia"], r) * math.copysign(1.0, r[v])
    inert["drag"] = (inert["torque"] + other / r[v]) * sign
    if inert["drag"] < 0:
        raise DescriptionError(
            f"{source}: balance: closing the load balance needs {s['balance']}.drag = "
            f"{inert['drag']:.6g} N m, a drive, not a drag: the other drags exceed the "
            "driving torques (docs/model.md, section 10)")


# ------------------------------------------------------------------ named parameters
_PATH = re.compile(r"^([^.\[\]]+)\.([A-Za-z_][A-Za-z_0-9]*)(?:\[(-?\d+)\])?$")
_NOT_PARAMETERS = ("name", "type", "between", "on", "coordinate", "output", "hysteresis")


def _entries(spec):
    for key in ("inertia", "connection", "excitation"):
        yield from spec[key]


def parameter_names(spec) -> tuple:
    """Every named scalar parameter of a resolved description."""
    out = ["zeta"]
    for e in _entries(spec):
        for f, v in e.items():
            if (f in _NOT_PARAMETERS or v is None
                    or (f == "drag" and e["name"] == spec.get("balance"))
                    or (not isinstance(v, tuple) and not math.isfinite(v))):
                continue
            if isinstance(v, tuple):
                out += [f"{e['name']}.{f}[{i}]" for i in range(len(v))]
            else:
                out.append(f"{e['name']}.{f}")
    return tuple(out)


def _locate(spec, parameter):
    """(entry dict, field, index or None) of a parameter name, or a ValueError."""
    m = _PATH.match(parameter) if isinstance(parameter, str) else None
    entry = None
    if m:
        entry = next((e for e in _entries(spec) if e["name"] == m.group(1)), None)
    if (entry is None or m.group(2) not in entry or m.group(2) in _NOT_PARAMETERS
            or (m.group(3) is None) != (not isinstance(entry[m.group(2)], tuple))):
        sample = ", ".join(parameter_names(spec)[:8])
        raise ValueError(f"parameter: {parameter!r} is not a scalar parameter of this "
                         f"driveline ('<entry>.<field>', '<entry>.<field>[i]' or 'zeta'; "
                         f"e.g. {sample}, ...)")
    idx = None if m.group(3) is None else int(m.group(3))
    if idx is not None and not -len(entry[m.group(2)]) <= idx < len(entry[m.group(2)]):
        raise ValueError(f"parameter: {parameter!r}: index out of range (the list has "
                         f"{len(entry[m.group(2)])} elements)")
    return entry, m.group(2), idx


def get_value(spec, parameter) -> float:
    """The value of a named parameter of a resolved description."""
    if parameter == "zeta":
        return float(spec["zeta"])
    entry, field, idx = _locate(spec, parameter)
    v = entry[field]
    if v is None:
        raise ValueError(f"parameter: {parameter!r} is not set in this description")
    return float(v if idx is None else v[idx])


def set_value(raw, parameter, value, source="<description>"):
    """A copy of the raw description with ``parameter`` set to ``value`` (validated when
    the copy is built)."""
    if not _real(value):
        raise ValueError(f"{parameter}: must be a number, got {value!r}")
    new = copy.deepcopy(raw)
    if parameter == "zeta":
        new["zeta"] = float(value)
        return new
    spec = resolve(raw, source)
    entry, field, idx = _locate(spec, parameter)
    if spec.get("balance") == entry["name"] and field == "drag":
        raise ValueError(f"parameter: {parameter!r} closes the load balance (balance = "
                         f"{spec['balance']!r}); change another load instead")
    for key in ("inertia", "connection", "excitation"):
        for e in new.get(key, []):
            if e.get("name") == entry["name"]:
                if idx is None:
                    e[field] = float(value)
                else:
                    lst = list(e[field])
                    lst[idx] = float(value)
                    e[field] = lst
    return new
