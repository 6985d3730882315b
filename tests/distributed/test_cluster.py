"""``varimo.cluster``: tasks in this process or on a real two-worker cluster give the same
results in the same order; a failing task stops the map with an error naming it."""

from __future__ import annotations

import pytest

from varimo import cluster
from varimo.runtime.errors import VarimoError


def _square(shared, x):
    if x == 3:
        raise ZeroDivisionError("no threes")
    return shared * x * x


def test_in_process_results_in_order_and_errors_name_the_task():
    pool = cluster.Pool()
    assert pool.ordered(_square, [0, 1, 2], shared=2) == [0, 2, 8]
    with pytest.raises(VarimoError, match=r"unit three failed: ZeroDivisionError: no threes"):
        pool.ordered(_square, [1, 3], 1, labels=["unit one", "unit three"])


def test_cluster_gives_the_in_process_results(dask_cluster):
    address, _ = dask_cluster
    with cluster.open_pool(address, quiet=True) as pool:
        assert pool.distributed and pool.workers == 2
        items = [0, 1, 2, 4, 5, 6, 7, 8]  # no 3
        assert pool.ordered(_square, items, 3) == cluster.Pool().ordered(_square, items, 3)
        with pytest.raises(VarimoError, match="shard 3 failed: ZeroDivisionError: no threes"):
            pool.ordered(_square, [1, 2, 3, 4], 1, labels=[f"shard {k}" for k in (1, 2, 3, 4)])


def test_default_follows_the_environment(monkeypatch):
    monkeypatch.setenv(cluster.ENV, "tcp://10.0.0.1:8786")
    assert cluster.default_spec() == "tcp://10.0.0.1:8786"
    monkeypatch.delenv(cluster.ENV)
    monkeypatch.setattr(cluster.importlib.util, "find_spec", lambda name: None)
    assert cluster.default_spec() == "none"  # no Dask: in process, whatever the cores


def test_no_scheduler_at_the_address_is_one_clear_error():
    pytest.importorskip("distributed")
    with pytest.raises(VarimoError, match=r"--scheduler tcp://127.0.0.1:9: no Dask scheduler"):
        with cluster.open_pool("tcp://127.0.0.1:9", timeout="1s"):
            pass


def test_workers_must_be_positive():
    with pytest.raises(VarimoError, match="--workers must be at least 1; got 0"):
        with cluster.open_pool("local", workers=0):
            pass


def test_tasks_without_shared_data_run_on_the_cluster(dask_cluster):
    # Dask's scatter of None never returns: nothing is scattered then
    with cluster.open_pool(dask_cluster[0], quiet=True) as pool:
        assert pool.ordered(_square_of_item, [1, 2]) == [1, 4]


def _square_of_item(shared, x):
    assert shared is None
    return x * x


def _malloc_trim(shared, x):
    import os

    return os.environ.get("MALLOC_TRIM_THRESHOLD_")


def test_local_workers_keep_the_adaptive_mmap_threshold():
    # Dask's default MALLOC_TRIM_THRESHOLD_ made every fit's temporaries page-fault: twice the
    # CPU time of the same fit in process (benchmarks/bench_distributed.py)
    pytest.importorskip("distributed")
    with cluster.open_pool("local", workers=1, quiet=True) as pool:
        assert pool.ordered(_malloc_trim, [0]) == [None]
