"""One helper to limit BLAS threads around small-matrix work, used by the trainer, the
evaluation and the commands that sample.

The fits and the per-frame sampler multiply and factor many small matrices, where a threaded
BLAS only adds synchronisation, and on a busy machine it loses far more
(``benchmarks/results`` has the measurements). ``threadpoolctl`` (the ``train`` extra) does the
limiting; without it the block runs with the process's BLAS settings.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

__all__ = ["blas_threads"]


@contextlib.contextmanager
def blas_threads(n: int | None = 1) -> Iterator[None]:
    """Limit BLAS to ``n`` threads inside the block (None: leave the process's setting)."""
    if n is None:
        yield
        return
    try:
        from threadpoolctl import threadpool_limits  # optional dependency
    except ImportError:
        yield
        return
    with threadpool_limits(limits=int(n), user_api="blas"):
        yield
