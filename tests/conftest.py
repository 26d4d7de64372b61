"""Test session set-up: geardyn is imported before numpy loads, so its one-BLAS-thread
default (geardyn/__init__.py, the one place that sets it) holds for the whole session."""
import geardyn  # noqa: F401

import pytest  # noqa: E402


@pytest.fixture(scope="module")
def inproc():
    """An in-process dask cluster (threads): the test's functions and counters are
    visible to the tasks."""
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                      dashboard_address=":0") as lc, Client(lc) as c:
        yield c
