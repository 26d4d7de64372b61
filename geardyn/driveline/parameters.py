"""Parameters of the paper's driveline: Tables 2, 3 and 4 as one immutable object.

The numbers live once, in ``geardyn/driveline/data/paper_tables.json`` (Tables 2-4 and the values
quoted in the text). :func:`paper_parameters` loads them into a frozen :class:`Parameters`
in SI units (m, rad, N m, kg m^2); ``params.replace(name=value)`` derives a changed copy,
validated again.

Readings of the paper made here (docs/model.md, by section):

* (4) the negative-side transition angles of Table 3 are stored as magnitudes ``phi_n``
  (0.04 ... 0.15 rad), which is how Eqs. (5c), (6c) use them;
* (6) engine torque ``T_E = T_m + T_p cos(w t + phi_E)`` plus optional extra orders;
* (7) preloads ``T_Pr1 = T_Pr2 = phi_Pr = 0``;
* (10) the rigid-body load balance
  ``T_m - T_Di - T_Du R_iu/R_ou - (T_Do + T_DVE2) R_ie/R_oe = 0``
  is closed exactly through ``T_DVE2`` unless ``T_DVE2`` is given; the change against
  Table 4 is kept in ``T_DVE2_adjustment``. With every load given explicitly an imbalance
  above ``MAX_IMBALANCE`` (1 N m) is refused; a smaller one is kept and reported in
  ``imbalance`` (the solvers' gauge removes it with the rigid-body mode).
"""
from __future__ import annotations

import dataclasses
import json
import math
import numbers
from pathlib import Path

import numpy as np

DATA_FILE = Path(__file__).with_name("data") / "paper_tables.json"
MAX_IMBALANCE = 1.0  # N m, docs/model.md, section 10
CASES = ("I", "II", "III", "IV")


def load_tables(path: Path = DATA_FILE) -> dict:
    """The raw table data (JSON) as a dict."""
    with open(path, encoding="utf-8") as fh:
        return json.load(fh)


@dataclasses.dataclass(frozen=True)
class Parameters:
    """Driveline parameters in SI units; attribute names follow the paper's symbols."""

    # Table 2 (inertias kg m^2, stiffness N m/rad and N/m, radii m)
    I_f: float
    I_h: float
    I_ie: float
    I_ou: float
    I_OG: float
    I_VE2: float
    k_i: float
    k_VE2: float
    k_g: float
    R_ie: float
    R_oe: float
    R_iu: float
    R_ou: float
    # Table 3: clutch stages (k_C[-1] is the linear-model clutch stiffness of Table 2)
    k_C: tuple
    H: tuple
    phi_p: tuple
    phi_n: tuple  # magnitudes, docs/model.md, section 4
    # smoothing factors and backlash (Section 2 text, docs/model.md, section 8); a smoothing
    # factor may be math.inf, which makes that law exactly piecewise-linear
    sigma_C: float
    sigma_H: float
    sigma_g: float
    b: float
    # preloads (docs/model.md, section 7)
    T_Pr1: float
    T_Pr2: float
    phi_Pr: float
    # engine torque, Eq. (9) read as one firing harmonic (docs/model.md, section 6)
    T_m: float
    T_p: float
    phi_E: float
    engine_orders: tuple  # extra (order, amplitude N m, phase rad) terms, default none
    # drag torques, Table 4
    T_Di: float
    T_Do: float
    T_Du: float
    T_DVE2: float
    # modal damping ratio and normalising frequency (docs/model.md, sections 9 and 11)
    zeta: float
    f_n: float
    # the reading of Eq. (6) (docs/model.md, section 5): "printed" or "symmetric"
    hysteresis: str = "printed"
    # bookkeeping of the load balance
    case: str = "IV"
    T_DVE2_table: float = float("nan")
    T_DVE2_given: bool = False

    def __post_init__(self):
        _validate(self)

    # ------------------------------------------------------------------ derived values
    @property
    def k_C4(self) -> float:
        """Last-stage clutch stiffness (the paper's k_C4 = 1838 N m/rad)."""
        return self.k_C[-1]

    @property
    def n_stages(self) -> int:
        return len(self.k_C)

    @property
    def imbalance(self) -> float:
        """Mean-load work on the rigid-body mode, N m (zero when closed)."""
        return rigid_body_imbalance(self)

    @property
    def T_DVE2_adjustment(self) -> float:
        """T_DVE2 minus its Table 4 value (nan when the case has no table value)."""
        return self.T_DVE2 - self.T_DVE2_table

    @property
    def omega_n(self) -> float:
        """Normalising circular frequency 2 pi f_n (rad/s)."""
        return 2.0 * math.pi * self.f_n

    def replace(self, **changes) -> "Parameters":
        """A validated copy with ``changes`` (same names as :func:`paper_parameters`)."""
        raw = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if not self.T_DVE2_given:
            raw.pop("T_DVE2")
        return _build(raw, changes)

    def to_json(self, path) -> None:
        """Write the parameters to a JSON file that :meth:`from_json` reads back equal (the
        inputs only: a closed ``T_DVE2`` is closed again on reading; ``inf`` is written as
        JSON's non-standard ``Infinity``, which Python reads). The file is written whole or
        not at all."""
        from .._atomic import atomic_path
        raw = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
               if f.name not in DERIVED}
        if not self.T_DVE2_given:
            raw.pop("T_DVE2")
        raw = {k: [list(x) if isinstance(x, tuple) else x for x in v]
               if isinstance(v, tuple) else v for k, v in raw.items()}
        with atomic_path(Path(path)) as tmp:
            tmp.write_text(json.dumps(dict(geardyn_parameters=1, **raw), indent=1) + "\n",
                           encoding="utf-8")

    @classmethod
    def from_json(cls, path) -> "Parameters":
        """The parameters a :meth:`to_json` file holds (validated; errors name the file)."""
        path = Path(path)
        try:
            raw = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"path: cannot read parameters from {str(path)!r}: {exc}") \
                from None
        if not isinstance(raw, dict) or raw.pop("geardyn_parameters", None) != 1:
            raise ValueError(f"path: {path.name} is not a geardyn parameter file (written by "
                             "Parameters.to_json)")
        case = raw.pop("case", "IV")
        try:
            base = _table_values(case)
            names = {f.name for f in dataclasses.fields(cls)}
            missing = names - set(raw) - set(DERIVED) - {"case", "T_DVE2"}
            if missing:
                raise ValueError(f"{', '.join(sorted(missing))}: missing")
            return _build(base, raw)
        except ValueError as exc:
            raise ValueError(f"{path.name}: {exc}") from None

    def as_dict(self) -> dict:
        """Plain dict of every field (tuples as lists), for figure metadata."""
        d = dataclasses.asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = [list(x) if isinstance(x, tuple) else x for x in v]
        d["imbalance"] = self.imbalance
        d["T_DVE2_adjustment"] = self.T_DVE2_adjustment
        return d


def rigid_body_imbalance(p) -> float:
    """docs/model.md, section 10: T_m - T_Di - T_Du R_iu/R_ou - (T_Do + T_DVE2) R_ie/R_oe."""
    return p.T_m - p.T_Di - p.T_Du * p.R_iu / p.R_ou - (p.T_Do + p.T_DVE2) * p.R_ie / p.R_oe


def closing_T_DVE2(p) -> float:
    """The vehicle drag torque that makes :func:`rigid_body_imbalance` exactly zero."""
    return (p.T_m - p.T_Di - p.T_Du * p.R_iu / p.R_ou) * p.R_oe / p.R_ie - p.T_Do


_ALIASES = {"k_C4": ("k_C", -1), "H4": ("H", -1)}


def _table_values(case: str) -> dict:
    t = load_tables()
    t2, t3, t4, tx = t["table2"], t["table3"], t["table4"], t["text"]
    if not isinstance(case, str) or case not in CASES:
        raise ValueError(f"case: {case!r} is not one of the paper's drag cases {CASES}")
    mm = 1e-3
    raw = {k: t2[k]["value"] for k in ("I_f", "I_h", "I_ie", "I_ou", "I_OG", "I_VE2",
                                        "k_i", "k_VE2", "k_g")}
    raw.update({k: t2[k]["value"] * mm for k in ("R_ie", "R_oe", "R_iu", "R_ou")})
    raw.update(k_C=tuple(t3["k_C"]["values"]), H=tuple(t3["H"]["values"]),
               phi_p=tuple(t3["phi_p"]["values"]),
               phi_n=tuple(-v for v in t3["phi_n"]["values"]))
    raw.update(sigma_C=tx["sigma_C"]["value"], sigma_H=tx["sigma_H"]["value"],
               sigma_g=tx["sigma_g"]["value"], b=tx["b"]["value"] * mm,
               T_Pr1=tx["T_Pr1"]["value"], T_Pr2=tx["T_Pr2"]["value"],
               phi_Pr=tx["phi_Pr"]["value"], T_m=tx["T_m"]["value"], T_p=tx["T_p"]["value"],
               phi_E=tx["phi_p"]["value"], engine_orders=(), zeta=tx["zeta"]["value"],
               f_n=tx["f_n"]["value"])
    raw.update({k: t4[k][case] for k in ("T_Di", "T_Do", "T_Du")})
    raw["case"] = case
    raw["T_DVE2_table"] = t4["T_DVE2"][case]
    return raw


def paper_parameters(case: str = "IV", zeta: float = 0.013, **overrides) -> Parameters:
    """The paper's driveline with the drag torques of Table 4 ``case``.

    ``zeta`` defaults to 0.013, the value of Figs. 3-5 and 7-15 (docs/model.md, section 13); the
    paper's baseline 0.02 is used by Fig. 6. Any field of :class:`Parameters` can be
    overridden by name (``T_Di, T_Do, T_Du, T_DVE2, I_f, I_ou, b, T_p, ...``); ``k_C4``
    sets the last clutch stage. Unless ``T_DVE2`` is given it closes the load balance.
    The bookkeeping fields ``T_DVE2_given`` and ``T_DVE2_table`` are derived (from whether
    ``T_DVE2`` is given, and from ``case``) and refused as overrides, saying so.
    """
    raw = _table_values(case)
    raw["zeta"] = zeta
    return _build(raw, overrides)


STAGE_FIELDS = ("k_C", "H", "phi_p", "phi_n")


def _real(v) -> bool:
    """A real number (numpy scalars included), not a bool."""
    return isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))


def _isfinite(v) -> bool:
    """math.isfinite, False for an int too large for a float."""
    try:
        return math.isfinite(v)
    except OverflowError:
        return False


def _iterable(value, ndim=1) -> bool:
    """A list, tuple or ``ndim``-dimensional array (not a string, mapping or set)."""
    return (not isinstance(value, (str, bytes, dict, set)) and hasattr(value, "__iter__")
            and getattr(value, "ndim", ndim) == ndim)


def _sequence(name, value) -> tuple:
    """``value`` as a tuple of floats, or a ValueError naming ``name``."""
    if not _iterable(value):
        raise ValueError(f"{name}: must be a sequence of finite numbers (one per clutch "
                         f"stage), got {value!r}")
    seq = tuple(value)
    for i, v in enumerate(seq):
        if not _real(v) or not _isfinite(v):
            raise ValueError(f"{name}[{i}]: must be a finite number, got {v!r}")
    return tuple(float(v) for v in seq)


def _orders(value) -> tuple:
    """``engine_orders`` as a tuple of (order, amplitude, phase) float triples."""
    msg = ("engine_orders: must be a sequence of (order > 0, amplitude N m, phase rad) "
           f"triples of finite numbers, got {value!r}")
    if not (_iterable(value) or _iterable(value, 2)):
        raise ValueError(msg)
    out = []
    for o in value:
        if not _iterable(o):
            raise ValueError(msg)
        o = tuple(o)
        if len(o) != 3 or not all(_real(v) and _isfinite(v) for v in o):
            raise ValueError(msg)
        out.append(tuple(float(v) for v in o))
    return tuple(out)


# bookkeeping fields of Parameters that follow from other inputs: not overrides
DERIVED = {
    "T_DVE2_given": "cannot be set, it is derived (True exactly when T_DVE2 is given): give "
                    "T_DVE2 (N m) to set the vehicle drag explicitly, or leave T_DVE2 out to "
                    "have it close the load balance (docs/model.md, section 10)",
    "T_DVE2_table": "cannot be set, it is derived (the Table 4 value of T_DVE2 for the drag "
                    "case): give T_DVE2 (N m) to set the vehicle drag explicitly, or choose the "
                    "case with paper_parameters(case=...)",
}


def _build(raw: dict, changes: dict) -> Parameters:
    names = {f.name for f in dataclasses.fields(Parameters)}
    raw = dict(raw)
    for key, value in changes.items():
        if key in _ALIASES:
            field, idx = _ALIASES[key]
            if not _real(value):
                raise ValueError(f"{key}: must be a finite number, got {value!r}")
            seq = list(raw[field])
            seq[idx] = value
            raw[field] = tuple(seq)
        elif key == "case":
            raise ValueError("case: the drag case cannot be overridden (it would relabel the "
                             "loads without changing them); use paper_parameters(case=...)")
        elif key in DERIVED:
            raise ValueError(f"{key}: {DERIVED[key]}")
        elif key in names:
            raw[key] = tuple(value) if isinstance(value, list) else value
        else:
            settable = (names - set(DERIVED) - {"case"}) | set(_ALIASES)
            raise ValueError(f"{key}: unknown parameter name (known: {sorted(settable)})")
    for key in STAGE_FIELDS:
        raw[key] = _sequence(key, raw[key])
    raw["engine_orders"] = _orders(raw.get("engine_orders", ()))
    _validate_inputs(raw)   # every field a finite number of the right kind, before arithmetic
    if "T_DVE2" in changes or raw.get("T_DVE2_given", False):
        raw["T_DVE2_given"] = True
    else:
        raw["T_DVE2_given"] = False
        tmp = dict(raw, T_DVE2=0.0)
        try:
            raw["T_DVE2"] = closing_T_DVE2(_Obj(tmp))
        except (ZeroDivisionError, TypeError, OverflowError):  # _validate names the input
            raw["T_DVE2"] = math.nan
        if not math.isfinite(raw["T_DVE2"]):
            # every input is a finite number, only their combination overflows
            # (e.g. R_ie = 1e-310)
            involved = [k for k in ("T_m", "T_Di", "T_Du", "T_Do", "R_iu", "R_ou", "R_ie",
                                    "R_oe") if k in changes] or ["T_DVE2"]
            raise ValueError(f"{', '.join(involved)}: the load balance cannot be closed "
                             f"(the closing T_DVE2 is {raw['T_DVE2']!r}); docs/model.md, "
                             "section 10")
    return Parameters(**raw)


def _validate_inputs(raw: dict) -> None:
    """The checks of :func:`_validate` on a field dict (before the balance is closed)."""
    _validate(_Obj(dict(raw, T_DVE2=0.0)), balance=False)


class _Obj:
    def __init__(self, d):
        self.__dict__.update(d)


def _finite(name, v):
    if not _real(v) or not _isfinite(v):
        raise ValueError(f"{name}: must be a finite number, got {v!r}")


def _validate(p: Parameters, balance: bool = True) -> None:
    for name in STAGE_FIELDS:
        if not isinstance(getattr(p, name), tuple):
            raise ValueError(f"{name}: must be a sequence of finite numbers (one per clutch "
                             f"stage), got {getattr(p, name)!r}")
    if not isinstance(p.engine_orders, tuple):
        raise ValueError(f"engine_orders: must be a sequence of (order, amplitude, phase) "
                         f"triples, got {p.engine_orders!r}")
    for name in ("I_f", "I_h", "I_ie", "I_ou", "I_OG", "I_VE2", "k_i", "k_VE2", "k_g",
                 "R_ie", "R_oe", "R_iu", "R_ou", "b", "f_n"):
        v = getattr(p, name)
        _finite(name, v)
        if v <= 0:
            raise ValueError(f"{name}: must be positive, got {v!r}")
    for name in ("sigma_C", "sigma_H", "sigma_g"):
        # +inf is allowed: the kernels then use the exact piecewise-linear law
        v = getattr(p, name)
        if not _real(v) or (not _isfinite(v) and v != math.inf) or v <= 0:
            raise ValueError(f"{name}: smoothing factor must be a positive number "
                             f"(math.inf for the exact piecewise law), got {v!r}")
    for name in ("T_Pr1", "T_Pr2", "phi_Pr", "T_m", "T_p", "phi_E", "T_Di", "T_Do", "T_Du",
                 "T_DVE2"):
        _finite(name, getattr(p, name))
    _finite("zeta", p.zeta)
    if not 0.0 < p.zeta < 1.0:
        raise ValueError(f"zeta: modal damping ratio must lie in (0, 1), got {p.zeta!r}")
    n = len(p.k_C)
    for name in ("H", "phi_p", "phi_n"):
        if len(getattr(p, name)) != n:
            raise ValueError(f"{name}: has {len(getattr(p, name))} stages but k_C has {n}; "
                             "clutch stage arrays must have equal length")
    if n < 1:
        raise ValueError("k_C: at least one clutch stage is needed")
    for name in ("k_C", "H", "phi_p", "phi_n"):
        for i, v in enumerate(getattr(p, name)):
            _finite(f"{name}[{i}]", v)
    for i, v in enumerate(p.k_C):
        if v <= 0:
            raise ValueError(f"k_C[{i}]: clutch stage stiffness must be positive, got {v!r}")
    for i, v in enumerate(p.H):
        if v < 0:
            raise ValueError(f"H[{i}]: hysteresis level must be non-negative, got {v!r}")
    for name in ("phi_p", "phi_n"):
        seq = getattr(p, name)
        if seq[0] <= 0 or any(b <= a for a, b in zip(seq, seq[1:])):
            raise ValueError(f"{name}: transition angle magnitudes must be positive and "
                             f"strictly increasing, got {seq}")
    for o in p.engine_orders:
        if (not isinstance(o, tuple) or len(o) != 3 or not all(_real(v) for v in o)
                or not all(_isfinite(v) for v in o) or o[0] <= 0):
            raise ValueError(f"engine_orders: each entry must be (order > 0, amplitude, "
                             f"phase), got {o!r}")
    if getattr(p, "hysteresis", "printed") not in ("printed", "symmetric"):
        raise ValueError(f"hysteresis: the reading of Eq. (6) must be 'printed' (the paper's "
                         f"equation) or 'symmetric' (docs/model.md, section 5), got "
                         f"{p.hysteresis!r}")
    if not isinstance(p.case, str) or p.case not in CASES:
        raise ValueError(f"case: {p.case!r} is not one of the paper's drag cases {CASES}")
    if balance and p.T_DVE2_given and abs(rigid_body_imbalance(p)) > MAX_IMBALANCE:
        raise ValueError(
            f"T_DVE2: drag loads leave a rigid-body imbalance of "
            f"{rigid_body_imbalance(p):.3f} N m (limit {MAX_IMBALANCE} N m, docs/model.md, section 10); "
            f"a periodic steady state needs T_DVE2 = {closing_T_DVE2(p):.3f} N m, or leave "
            "T_DVE2 out to have it closed automatically")
