"""Rattle maps on dask.distributed (geardyn.rattle_map, geardyn.driveline.maps,
geardyn.driveline.cluster): the task runner's cache, failures and interrupts, the default
LocalCluster (one BLAS thread per worker process, no stray processes), a small HBM map of
T_Du against w_bar (regimes where the response tables put them, NetCDF round trip, resume
from the cache), a failed task kept in the map, a two-parameter map and an NS map.
"""
import os

import numpy as np
import psutil
import pytest
import xarray as xr

import geardyn
from geardyn.driveline import cluster, maps
from geardyn.pipeline import files

P = geardyn.paper_parameters("IV", zeta=0.013)
CALLS = []


def square(x):
    CALLS.append(x)
    if x == 3:
        raise ValueError("three is not allowed")
    return x * x


def test_run_tasks_cache_failure_and_interrupt(tmp_path, inproc):
    cache = files.Cache(tmp_path)
    tasks = [dict(x=i) for i in range(6)]
    seen = []

    def stop_after_two(i, res):
        seen.append(i)
        if len(seen) == 2:
            raise KeyboardInterrupt
    CALLS.clear()
    with pytest.raises(KeyboardInterrupt):
        cluster.run_tasks(square, tasks, client=inproc, cache=cache, progress=False,
                          on_result=stop_after_two)
    done = [i for i in seen if i != 3]              # a failure is never cached
    # the client given is left usable; re-run: the finished tasks come from the cache
    CALLS.clear()
    res = cluster.run_tasks(square, tasks, client=inproc, cache=cache, progress=False)
    assert [r.status for r in res] == ["ok", "ok", "ok", "failed", "ok", "ok"]
    assert "three is not allowed" in res[3].reason and res[3].value is None
    assert [r.value for r in res if r.status == "ok"] == [0, 1, 4, 16, 25]
    assert {i for i, r in enumerate(res) if r.cached} == set(done)
    assert sorted(CALLS) == sorted(set(range(6)) - set(done))
    # a third run computes only the failed one
    CALLS.clear()
    res = cluster.run_tasks(square, tasks, client=inproc, cache=cache, progress=False)
    assert CALLS == [3] and sum(r.cached for r in res) == 5


def _workers_left():
    return [p for p in psutil.Process().children(recursive=True)
            if p.is_running() and "resource_tracker" not in " ".join(p.cmdline())]


def test_default_cluster_one_thread_per_worker_and_no_stray_processes():
    with cluster.connect(n_workers=2) as c:
        env = c.run(lambda: {k: os.environ.get(k) for k in cluster.THREAD_VARS})
        nthreads = c.nthreads()
        assert len(_workers_left()) >= 2
    assert len(env) == 2 and all(v == "1" for e in env.values() for v in e.values())
    assert sorted(nthreads.values()) == [1, 1]
    assert _workers_left() == []
    # also when the block raises
    with pytest.raises(RuntimeError):
        with cluster.connect(n_workers=1):
            raise RuntimeError("boom")
    assert _workers_left() == []


def test_cluster_started_from_a_script_without_the_main_guard_says_why(tmp_path):
    """The LocalCluster's workers import the main script again; unguarded, they fail and
    distributed says only "Nanny failed to start". The error names the guard."""
    import subprocess
    import sys
    script = tmp_path / "unguarded.py"
    script.write_text("from geardyn.driveline import cluster\n"
                      "with cluster.connect(n_workers=1):\n    pass\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path)
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("RuntimeError: the local dask cluster of 1 worker process(es) "
                           "did not start"), last
    assert 'if __name__ == "__main__":' in last and "client=" in last


@pytest.fixture(scope="module")
def small_map(tmp_path_factory):
    root = tmp_path_factory.mktemp("map")
    cache = files.Cache(root / "cache")
    # Hill's verdict, the paper's method (test_floquet_map_calls_the_rattle_unstable: the
    # default)
    ds = geardyn.rattle_map(P, wbar=(0.85, 0.95, 5), parameter="T_Du", ratios=(0.5, 2.0, 3),
                            cache=cache, progress=False, path=root / "map.nc", n_workers=2,
                            stability="hill", method="hbm")
    return ds, root, cache


def test_small_map_regimes(small_map):
    """T_Du against w_bar: dims, the regimes where the frequency responses put them (at
    half the drag the gear rattles double-sided from w_bar = 0.9 on; at 1.25 x the drag a
    stable single-sided solution coexists with the resting one at 0.9; at twice the drag
    the rattle is gone), the impact columns consistent with the regimes."""
    ds, _, _ = small_map
    assert ds.sizes["ratio"] == 3 and ds.sizes["wbar"] == 5 and ds.sizes["branch"] >= 3
    assert list(ds.task_status.values) == ["ok", "ok", "ok"]
    assert np.allclose(ds.value, np.array([0.5, 1.25, 2.0]) * P.T_Du)
    assert list(ds.map_regime.sel(ratio=0.5).values) == ["none", "none", "double",
                                                         "double", "double"]
    assert list(ds.map_regime.sel(ratio=1.25).values) == ["none", "none", "single",
                                                          "none", "none"]
    assert set(ds.map_regime.sel(ratio=2.0).values) == {"none"}
    assert (ds.rattle_power_max.sel(ratio=2.0) == 0).all()
    assert (ds.rattle_power_max.sel(ratio=0.5, wbar=0.9) > 1e-3)       # W
    reg = ds.regime.values
    none = reg == "none"
    assert (ds.impacts_drive.values[none] == 0).all()
    assert (ds.impacts_drive.values[(reg == "single") | (reg == "double")] >= 1).all()
    # coexistence where more than one stable solution; n_solutions counts them all
    assert ((ds.coexistence == 1) == (ds.n_stable >= 2)).all()
    assert int(ds.n_solutions.sel(ratio=1.25, wbar=0.9)) >= 3
    # every stable impacting HBM point with N_max = 6 fails the return check
    imp = (reg != "none") & (reg != "") & (ds.stable.values == 1)
    assert imp.any() and (ds.orbit.values[imp] == 0).all()
    assert (ds.map_category.values[ds.map_regime.values != "none"] == "not an orbit").all()


def test_floquet_map_calls_the_rattle_unstable():
    """The default verdict (Floquet's): at half the drag the double-sided HBM solutions from
    w_bar = 0.9 on, stable by Hill's verdict (test_small_map_regimes), are unstable in their
    own linearisation, so no stable solution is double-sided there; below the rattle both
    verdicts agree."""
    ds = geardyn.rattle_map(P, wbar=(0.85, 0.95, 5), parameter="T_Du", ratios=[0.5],
                            progress=False, n_workers=1, method="hbm")
    assert ds.attrs["stability"] == "floquet"
    reg = list(ds.map_regime.sel(ratio=0.5).values)
    assert reg[:2] == ["none", "none"]
    assert "double" not in reg[2:], reg


def test_map_matches_the_response_table(small_map):
    """The map's solutions at the nominal ratio = the refined HBM response at those w_bar
    (same regime set, same delta_4 to the Newton tolerance)."""
    ds, _, _ = small_map
    col = maps.frequency_task(P, "T_Du", 1.25, ds.wbar.values, stability="hill")
    sel = ds.sel(ratio=1.25)
    n = col["regime"].shape[1]
    assert np.array_equal(sel.regime.values[:, :n], col["regime"])
    assert np.allclose(sel.d4_max.values[:, :n], col["d4_max"], equal_nan=True, rtol=0,
                       atol=1e-9)


def test_netcdf_round_trip(small_map):
    ds, root, _ = small_map
    back = xr.open_dataset(root / "map.nc")
    try:
        assert back.identical(ds)
        for v in ("regime", "motion", "map_regime", "map_category", "task_status",
                  "task_reason"):
            assert back[v].values.tolist() == ds[v].values.tolist(), v
    finally:
        back.close()
    assert maps.open_map(root / "map.nc").identical(ds)
    # written atomically through a temporary file, yet with the mode of any new file (the
    # temporary file's private 0600 must not survive the rename)
    umask = os.umask(0)
    os.umask(umask)
    assert (root / "map.nc").stat().st_mode & 0o777 == 0o666 & ~umask


def test_resume_recomputes_only_unfinished_tasks(small_map):
    """An interrupted map: one task's result missing from the cache (as if it had not
    finished) - the re-run computes that one only, and the map is the same."""
    ds, root, cache = small_map
    entries = sorted((root / "cache").rglob("*.pkl"))
    assert len(entries) == 3
    task = dict(params=P, parameter="T_Du", ratio=1.25, wbar=ds.wbar.values, nmax=6, eta=2,
                verify=True, stability="hill")
    key = cache.key("geardyn.driveline.maps.frequency_task", task)
    victim = [e for e in entries if e.stem == key]
    assert len(victim) == 1
    victim[0].unlink()
    again = geardyn.rattle_map(P, wbar=(0.85, 0.95, 5), parameter="T_Du",
                               ratios=(0.5, 2.0, 3), cache=cache, progress=False, n_workers=1,
                               stability="hill", method="hbm")
    assert list(again.task_cached.values) == [1, 0, 1]
    keep = [v for v in ds.data_vars if not v.startswith("task_")]
    assert again[keep].equals(ds[keep])


def test_failed_task_is_kept_in_the_map():
    """zeta at 100 x 0.013 is no damping ratio: that task fails, its points are NaN and
    its reason is in the map; the other task is computed."""
    ds = geardyn.rattle_map(P, wbar=(0.85, 0.9, 2), parameter="zeta", ratios=[1.0, 100.0],
                            progress=False, n_workers=2)
    assert list(ds.task_status.values) == ["ok", "failed"]
    assert "zeta" in str(ds.task_reason.sel(ratio=100.0).values)
    assert np.isnan(ds.d4_max.sel(ratio=100.0)).all()
    assert (ds.map_regime.sel(ratio=100.0) == "").all()
    assert (ds.map_regime.sel(ratio=1.0) == "none").all()


def test_two_parameter_map():
    """T_Du x k_C4 at w_bar = 0.9 (HBM: bifurcation diagrams in k_C4 from the solutions of
    the frequency branch, cut at the grid ratios): at twice the drag nothing impacts; at
    half the drag the stable double-sided rattle of k_C4 0.95-1 loses stability by 1.05,
    where the resting solution remains (the rattling one still exists, unstable)."""
    hb = geardyn.rattle_map(P, wbar=0.9, parameter="T_Du", ratios=[0.5, 2.0],
                            parameter2="k_C4", ratios2=[0.95, 1.0, 1.05], progress=False,
                            n_workers=2, freq_range=(0.88, 0.92), end_starts=False,
                            stability="hill", method="hbm")
    assert hb.map_regime.dims == ("ratio", "ratio2") and hb.attrs["parameter2"] == "k_C4"
    assert hb.attrs["wbar"] == 0.9
    assert list(hb.task_status.values) == ["ok", "ok"]
    assert set(hb.map_regime.sel(ratio=2.0).values) == {"none"}
    assert list(hb.map_regime.sel(ratio=0.5).values) == ["double", "double", "none"]
    assert (hb.rattle_power_max.sel(ratio=0.5, ratio2=[0.95, 1.0]) > 0).all()
    assert list(hb.n_solutions.sel(ratio=0.5).values) == [2, 2, 2]
    th = maps.map_thresholds(hb, "above")
    assert list(th.no_impact_status) == ["threshold"] * 3 and np.allclose(th.no_impact, 1.25)


def test_ns_maps():
    """The NS map (up- and down-sweeps, dim ``sweep``) against w_bar and in a second
    parameter; at twice the drag the motions are periodic and do not impact."""
    ns = geardyn.rattle_map(P, method="ns", wbar=[0.85, 0.9], parameter="T_Du",
                            ratios=[2.0], progress=False, n_workers=2)
    assert ns.regime.dims == ("ratio", "wbar", "sweep")
    assert list(ns.sweep.values) == ["up", "down"] and ns.task_status.dims == ("ratio", "sweep")
    assert set(ns.regime.values.ravel()) == {"none"}
    assert set(ns.motion.values.ravel()) == {"periodic"}
    assert (ns.impact_energy == 0).all() and (abs(ns.energy_residual) < 1e-6).all()
    assert (ns.coexistence == 0).all() and set(ns.map_category.values.ravel()) == {"none"}
    two = geardyn.rattle_map(P, method="ns", wbar=0.85, parameter="T_Du", ratios=[2.0],
                             parameter2="k_C4", ratios2=[0.95, 1.05], progress=False,
                             n_workers=2)
    assert two.regime.dims == ("ratio", "ratio2", "sweep")
    assert set(two.map_regime.values.ravel()) == {"none"}


def test_map_figure_marks_not_an_orbit_on_both_panels(small_map):
    """Where the regime-defining HBM solution is not an orbit, its rattle power is not a
    motion's either: the crosses stand on the regime and on the rattle-power panel."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from geardyn.pipeline import mapplots, plotting

    ds, _, _ = small_map
    n = int((ds["map_category"] == "not an orbit").sum())
    assert n >= 1     # the double-sided HBM rattle at half the drag (test_small_map_regimes)
    fig, _ = mapplots.map_figure(ds)
    try:
        for ax in fig.axes[:2]:
            crosses = [ln for ln in ax.get_lines() if ln.get_gid() == plotting.NOT_ORBIT_GID]
            assert len(crosses) == 1 and len(crosses[0].get_xdata()) == n
    finally:
        plt.close(fig)


def test_auto_map_against_brute_force_ns():
    """The auto map (the default method) against the NS map of the same small grid (T_Du
    ratios 0.5 and 2, w_bar 0.86 / 0.90 / 0.94): the same regime in every cell, and where NS
    impacts the rattle power inside the auto cell's 95 % interval or within 10 % (the
    acceptance of benchmarks/bench_maps.py on the 11 x 26 grid); HBM answers the quiet
    cells, NS the rattling ones, and the dataset says which."""
    kw = dict(wbar=[0.86, 0.90, 0.94], parameter="T_Du", ratios=[0.5, 2.0], progress=False,
              n_workers=2)
    auto = geardyn.rattle_map(P, **kw)
    ns = geardyn.rattle_map(P, method="ns", **kw)
    assert auto.attrs["method"] == "auto" and auto.attrs["stability"] == "floquet"
    assert list(auto.task_status.values) == ["ok", "ok"]
    assert (auto.map_regime.values == ns.map_regime.values).all(), (
        auto.map_regime.values, ns.map_regime.values)
    imp = np.isin(ns.map_regime.values, ("single", "double"))
    assert imp.any()
    pa, pn = auto.rattle_power_max.values, ns.rattle_power_max.values
    hw = auto.rattle_power_hw_max.values
    ok = (np.abs(pa - pn) <= hw) | (np.abs(pa - pn) <= 0.1 * pn)
    assert ok[imp].all(), (pa, pn, hw)
    assert (auto.cell_method.values[imp] == "ns").all()
    assert (auto.cell_method.sel(ratio=2.0).values == "hbm").all()
    assert (auto.task_ns_seconds.sel(ratio=2.0) < 1.0).all()
    with pytest.raises(ValueError, match="method: 'auto'"):
        geardyn.rattle_map(P, wbar=0.9, parameter="T_Du", ratios=[1.0], parameter2="k_C4",
                           ratios2=[0.9, 1.1], method="auto")
    with pytest.raises(ValueError, match="method: must be one of"):
        geardyn.rattle_map(P, method="monte-carlo")
