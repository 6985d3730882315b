"""A progress bar for long commands: tqdm when it is installed (the ``train`` extra), on
standard error, and silent when that is not a terminal (tqdm's own rule); a no-op without
tqdm."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["progress"]


@contextmanager
def progress(total: int | None, desc: str, unit: str) -> Iterator[Callable[[int], None]]:
    """``with progress(n, "sampling", "variant") as done: ... done(k)`` adds k to the bar
    (``total`` None: a count without an end)."""
    try:
        from tqdm import tqdm
    except ImportError:
        yield lambda k=1: None
        return
    bar = tqdm(total=total, desc=desc, unit=unit, disable=None, leave=False)
    try:
        yield bar.update
    finally:
        bar.close()
