"""A real two-worker Dask ``LocalCluster`` for the tests of ``varimo.cluster``, distributed
training and baking (issue 14). Skipped without the ``distributed`` extra."""

from __future__ import annotations

import os

import pytest

from tests.conftest import REPO


@pytest.fixture(scope="module")
def dask_cluster():
    """(scheduler address, client) of a LocalCluster of two single-threaded worker processes,
    one per test module. The workers get the repository on their path, so functions of these
    test modules (the fault injections) can run on them."""
    distributed = pytest.importorskip("distributed")
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), old) if p)
    try:
        with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      dashboard_address=":0", silence_logs=50) as lc, \
                distributed.Client(lc) as client:
            yield lc.scheduler_address, client
    finally:
        if old is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old
