"""Fixtures of the trainer tests."""

from __future__ import annotations

import pytest

from varimo.blas import blas_threads


@pytest.fixture(autouse=True)
def _one_blas_thread():
    """Small matrices: threaded BLAS only loses time on a busy machine (see blas_threads)."""
    with blas_threads(1):
        yield
