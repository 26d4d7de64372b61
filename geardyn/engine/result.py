"""Results as values: a table of points, and the facts about the whole as typed attributes.

A traced result is more than its rows: whether it covered the requested range
(``completed``), why it stopped (``stop_reason``), the branch it came from (harmonics,
tangents, exponents), the located points. Every tracing entry point of geardyn returns a
:class:`Result` subclass that names those facts as its fields, each with its type and
meaning in the class that declares it, and keeps the rows as a table::

    r = geardyn.hbm_response(params)
    r.completed, r.stop_reason        # the facts, typed
    df = r.to_frame()                 # the rows, a pandas DataFrame of one's own
    r["d4_max"]                       # one column (a Series of the result's table)

Why not ``DataFrame.attrs``: pandas carries attrs through some operations and not others
(a boolean selection keeps them, ``concat`` compares and may drop them), nothing declares
what they hold, and a misspelt key reads as absent. A field is declared once, here or in
the subclass, and is part of the result's pickle (the pipeline caches results whole).

``to_frame()`` returns a copy: adding columns to it or selecting rows leaves the result
as it was returned. The result itself is not a table: selecting rows, ``iloc`` and the
like are the frame's (``to_frame()``); ``r[name]`` reads a column only.
"""
from __future__ import annotations

import dataclasses

import pandas as pd


@dataclasses.dataclass(eq=False, repr=False)
class Result:
    """The rows of a result (``table``; read them with :meth:`to_frame`) and, in each
    subclass, its facts as fields."""

    table: pd.DataFrame
    produced_by = "a geardyn result"   # what returns one (a class attribute, not a field)

    @classmethod
    def expect(cls, value, name: str):
        """``value`` when it is a ``cls``, else a TypeError naming the argument ``name`` as
        the user typed it and what returns a ``cls`` (the one guard of the read-outs)."""
        if not isinstance(value, cls):
            raise TypeError(f"{name}: expected {cls.produced_by}, got {type(value).__name__}")
        return value

    def to_frame(self) -> pd.DataFrame:
        """The rows as a DataFrame of the caller's own (a copy)."""
        return self.table.copy()

    def __len__(self) -> int:
        return len(self.table)

    @property
    def columns(self) -> pd.Index:
        return self.table.columns

    def __contains__(self, column) -> bool:
        return column in self.table.columns

    def __getitem__(self, column):
        """One column (``r["wbar"]``) or several (``r[["wbar", "d4_max"]]``) by name."""
        names = column if isinstance(column, list) else [column]
        if not all(isinstance(c, str) for c in names):
            raise TypeError(f"{type(self).__name__}[...]: a column name or a list of names, "
                            f"got {type(column).__name__}; select rows on .to_frame()")
        missing = [c for c in names if c not in self.table.columns]
        if missing:
            raise KeyError(f"{type(self).__name__} has no column {missing[0]!r} (columns: "
                           f"{', '.join(map(str, self.table.columns))})")
        return self.table[column]

    def replace(self, **changes) -> "Result":
        """A copy with the fields in ``changes`` replaced (``table`` included)."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def fact_names(cls) -> tuple:
        """The names of the fields but the table."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.name != "table")

    def facts(self) -> dict:
        """The fields but the table, by name (shallow)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name != "table"}

    def __repr__(self) -> str:
        shown = []
        for k in ("completed", "stop_reason"):
            if hasattr(self, k):
                v = str(getattr(self, k))
                shown.append(f"{k}={v[:60] + '...' if len(v) > 63 else v!r}"
                             if k == "stop_reason" else f"{k}={v}")
        return (f"{type(self).__name__}({len(self)} rows x {len(self.columns)} columns"
                + (", " + ", ".join(shown) if shown else "") + ")")


def frame(x) -> pd.DataFrame:
    """The rows of a :class:`Result`, or a DataFrame as it is (for code that reads both,
    e.g. plotting an NS table beside an HBM result)."""
    if isinstance(x, Result):
        return x.table
    if isinstance(x, pd.DataFrame):
        return x
    raise TypeError(f"expected a geardyn result or a DataFrame, got {type(x).__name__}")
