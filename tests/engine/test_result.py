"""Results as values (geardyn.engine.result): the rows are read through ``to_frame()``
(a copy of one's own) or by column name, the facts are typed fields, and a result
pickles whole (the pipeline caches results by pickle)."""
import dataclasses
import pickle

import numpy as np
import pandas as pd
import pytest

from geardyn.driveline.results import Diagram, Response, Sweep
from geardyn.engine.result import Result, frame


def _rows():
    return pd.DataFrame({"wbar": [0.8, 0.85, 0.9], "d4_max": [0.051, 0.053, 0.06],
                         "stable": [True, False, True]})


def _response():
    return Response(_rows(), stability="hill", completed=True, stop_reason="reached 0.9",
                    seconds=1.5, settings={"nmax": 6, "eta": 2})


def test_to_frame_is_a_copy():
    r = _response()
    df = r.to_frame()
    assert type(df) is pd.DataFrame
    pd.testing.assert_frame_equal(df, _rows())
    assert df is not r.table
    # adding a column, changing a value, selecting rows: the result is as returned
    df["extra"] = 1.0
    df.loc[0, "d4_max"] = -1.0
    _ = df[df["stable"]]
    assert "extra" not in r.columns and "extra" not in r
    assert r["d4_max"].tolist() == [0.051, 0.053, 0.06]
    pd.testing.assert_frame_equal(r.to_frame(), _rows())


def test_columns_by_name_and_list():
    r = _response()
    col = r["wbar"]
    assert isinstance(col, pd.Series) and col.tolist() == [0.8, 0.85, 0.9]
    two = r[["wbar", "d4_max"]]
    assert isinstance(two, pd.DataFrame) and list(two.columns) == ["wbar", "d4_max"]
    assert two["d4_max"].tolist() == [0.051, 0.053, 0.06]


def test_missing_column_is_a_key_error_naming_it():
    r = _response()
    with pytest.raises(KeyError, match=r"Response has no column 'd4_min'.*wbar, d4_max, "
                                       r"stable"):
        r["d4_min"]
    with pytest.raises(KeyError, match="'nope'"):
        r[["wbar", "nope"]]


def test_row_selection_is_refused_pointing_to_to_frame():
    r = _response()
    mask = r["stable"]
    with pytest.raises(TypeError, match=r"to_frame\(\)"):
        r[mask]
    with pytest.raises(TypeError, match=r"to_frame\(\)"):
        r[mask.to_numpy()]
    with pytest.raises(TypeError, match=r"to_frame\(\)"):
        r[0]
    # the same selection on the frame
    assert r.to_frame()[mask]["wbar"].tolist() == [0.8, 0.9]


def test_len_columns_contains():
    r = _response()
    assert len(r) == 3 and len(Response(pd.DataFrame(columns=["wbar"]))) == 0
    assert list(r.columns) == ["wbar", "d4_max", "stable"]
    assert "wbar" in r and "stable" in r and "d4_min" not in r
    # "in" asks about columns, not facts or values
    assert "completed" not in r and 0.8 not in r


def test_replace_returns_a_new_result():
    r = _response()
    s = r.replace(completed=False, stop_reason="stopped")
    assert type(s) is Response
    assert (s.completed, s.stop_reason) == (False, "stopped")
    assert (r.completed, r.stop_reason) == (True, "reached 0.9")     # the original unchanged
    assert s.table is r.table and s.settings == {"nmax": 6, "eta": 2}
    t = r.replace(table=r.to_frame().assign(stable=True))
    assert t["stable"].tolist() == [True] * 3 and r["stable"].tolist() == [True, False, True]
    assert t.stability == "hill" and t.seconds == 1.5
    with pytest.raises(TypeError):
        r.replace(no_such_field=1)


def test_facts_and_fact_names():
    r = _response()
    assert Response.fact_names() == ("branch", "stability", "completed", "stop_reason",
                                     "seconds", "settings")
    assert r.fact_names() == Response.fact_names()
    f = r.facts()
    assert "table" not in f and tuple(f) == Response.fact_names()
    assert f == dict(branch=None, stability="hill", completed=True, stop_reason="reached 0.9",
                     seconds=1.5, settings={"nmax": 6, "eta": 2})
    assert f["settings"] is r.settings                               # shallow
    # a subclass adds its own fields after the inherited ones
    assert Sweep.fact_names() == Response.fact_names() + ("direction", "sweep_end")
    assert Result.fact_names() == ()
    assert Result(_rows()).facts() == {}
    # the defaults of a bare result: nothing claimed
    bare = Response(_rows())
    assert bare.completed is False and bare.stop_reason == "" and bare.settings == {}
    assert Response(_rows()).settings is not bare.settings           # no shared default


def test_frame_of_a_result_a_dataframe_and_anything_else():
    r = _response()
    assert frame(r) is r.table
    df = _rows()
    assert frame(df) is df
    for bad in (None, [1, 2], {"wbar": [0.8]}, pd.Series([1.0]), np.zeros(3)):
        with pytest.raises(TypeError, match=r"expected a geardyn result or a DataFrame, got "
                                            + type(bad).__name__):
            frame(bad)


def test_repr_names_the_class_size_and_completion():
    r = _response()
    assert repr(r) == "Response(3 rows x 3 columns, completed=True, stop_reason='reached 0.9')"
    d = Diagram(_rows(), parameter="T_Du")
    assert repr(d) == "Diagram(3 rows x 3 columns, completed=False)"


def test_results_compare_by_identity():
    """``eq=False``: comparing two results never compares their tables element-wise."""
    a, b = _response(), _response()
    assert a == a and a != b


def test_response_pickles_with_its_fields():
    r = _response()
    r = r.replace(settings={"nmax": 6, "eta": 2, "params": {"zeta": 0.013}},
                  branch={"lam": [0.8, 0.85, 0.9]})
    back = pickle.loads(pickle.dumps(r))
    assert type(back) is Response
    pd.testing.assert_frame_equal(back.to_frame(), r.to_frame())
    assert back.facts() == r.facts()
    assert (back.completed, back.stop_reason, back.seconds, back.stability) == \
        (True, "reached 0.9", 1.5, "hill")
    assert back.settings["params"] == {"zeta": 0.013} and back.branch["lam"][2] == 0.9
    assert back.table is not r.table


def test_diagram_pickles_with_its_arrays():
    H = np.arange(3 * 4 * 2, dtype=float).reshape(3, 4, 2)
    d = Diagram(_rows().rename(columns={"wbar": "ratio"}), parameter="T_Du", nominal=7.2,
                wbar=0.9, nmax=3, eta=2, ratio_range=(0.8, 0.9), b=1e-4, harmonics=H,
                completed=True, folds=[dict(ratio=0.85, vertex_ratio=0.851)])
    back = pickle.loads(pickle.dumps(d))
    assert type(back) is Diagram and back.completed and back.parameter == "T_Du"
    assert np.array_equal(back.harmonics, H) and back.ratio_range == (0.8, 0.9)
    assert back.folds == [dict(ratio=0.85, vertex_ratio=0.851)]
    pd.testing.assert_frame_equal(back.to_frame(), d.to_frame())
    assert {f.name for f in dataclasses.fields(back)} == {"table", *Diagram.fact_names()}


def test_a_sweep_is_read_off_a_response_only():
    """hbm_sweep(response=) takes what hbm_response returned: a Joined response (two
    traces, rows numbered across both) or a Sweep is refused, naming the argument."""
    import geardyn
    from geardyn.driveline.results import Joined, Sweep
    rows = _rows()
    for r in (Joined(rows, completed=True), Sweep(rows, completed=True)):
        with pytest.raises(ValueError, match=r"^response: must be a result of hbm_response"):
            geardyn.hbm_sweep(geardyn.paper_parameters(), 0.8, 0.9, response=r)


def test_expect_names_the_argument_and_what_returns_one():
    """One guard for every read-out: the class's own producer in the message; a subclass
    passes (a Sweep is a Response), anything else is a TypeError naming the argument."""
    r = Response(pd.DataFrame({"wbar": [0.9]}))
    assert Response.expect(r, "df") is r
    s = Sweep(pd.DataFrame({"wbar": [0.9]}))
    assert Response.expect(s, "df") is s
    with pytest.raises(TypeError, match=r"^response: expected a result of "
                                        r"geardyn.hbm_response\(\) or hbm_sweep\(\), got "
                                        r"DataFrame$"):
        Response.expect(r.to_frame(), "response")
    with pytest.raises(TypeError, match=r"^d: expected the result of geardyn.bifurcation\(\), "
                                        r"got Response$"):
        Diagram.expect(r, "d")
    assert "produced_by" not in Response.fact_names()
