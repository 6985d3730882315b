"""Rows of agents: the fixed chunk shape every product is computed in, and the thread split.

Agents are stepped as rows of arrays. Every row belongs to a chunk of ``CHUNK`` rows (padded
with copies of real rows, ``pad``), so every matrix product has the same shape whatever the
crowd size; ``map_rows`` splits the rows over threads at chunk boundaries. Neither changes a
bit of any agent's frames.

Letters: N agents (rows).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

__all__ = ["BLOCK", "CHUNK", "COMPILED_THREAD_ROWS", "THREAD_ROWS", "map_rows", "pad",
           "thread_parts"]

CHUNK = 8
"""Agents are processed in chunks of ``CHUNK`` rows padded with copies of real rows: every
matrix product then has the same shape whatever the crowd size, so an agent's arithmetic (and,
since the sampler amplifies rounding, its whole future) does not depend on how many agents share
its step or where it sits among them. NumPy's BLAS rounds a row of an (N, D) @ (D, M) product
differently for different N, so without chunks the same seed gives visibly different agents
after about a second (test_batched.py). A small chunk is cheap for a lone variant, a large one
for big crowds; 8 is the compromise (benchmarks/bench_runtime.py measures it)."""

THREAD_ROWS = 256
"""Fewest rows per thread in ``map_rows`` with the NumPy backend: with fewer, threads lose to
the GIL (see benchmarks/bench_runtime.py's --threads runs)."""

COMPILED_THREAD_ROWS = 32
"""The same with the compiled backend, whose kernels hold the GIL only between calls: its
frame is short enough per agent that a second thread pays from a few dozen agents on."""

BLOCK = 128 * CHUNK
"""Rows per pass of ``Plan.predict_units``: bounds the temporaries of a pass whatever N."""

_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool(n: int) -> ThreadPoolExecutor:
    """One pool per thread count, kept for the process: a crowd steps every frame."""
    if n not in _POOLS:
        _POOLS[n] = ThreadPoolExecutor(n, thread_name_prefix="varimo-crowd")
    return _POOLS[n]


def thread_parts(n: int, threads: int, min_rows: int = THREAD_ROWS) -> int:
    """How many threads ``map_rows`` splits ``n`` rows over: at most ``threads``, each with
    at least ``min_rows`` rows."""
    return max(1, min(threads, n // min_rows))


def map_rows(n: int, work: Callable[[int, int], None], threads: int = 1,
             chunk: int = CHUNK, min_rows: int = THREAD_ROWS) -> None:
    """Run ``work(lo, hi)`` over rows [0, n) (n a multiple of ``chunk``): at once, or with
    ``threads`` > 1 over that many contiguous chunk-aligned parts in threads (NumPy and the
    compiled kernels release the GIL). Rows never interact and every chunk has the same shape,
    so the split changes no bit of the result."""
    parts = thread_parts(n, threads, min_rows)
    if parts <= 1:
        work(0, n)
        return
    cuts = [chunk * round(k * n / (parts * chunk)) for k in range(parts + 1)]
    list(_pool(parts).map(lambda k: work(cuts[k], cuts[k + 1]), range(parts)))


def pad(a: np.ndarray, chunk: int = CHUNK) -> np.ndarray:
    """``a`` (N, ...) padded to a multiple of ``chunk`` rows with copies of its first row (a
    copy of ``a`` when N is a multiple already)."""
    a = np.asarray(a)
    extra = (-len(a)) % chunk
    return np.concatenate([a, np.repeat(a[:1], extra, axis=0)]) if extra else a.copy()
