"""``varimo.fast.vexp``: the kernel's exponential against NumPy's, its edges, and the same bits
in a vectorised loop and a scalar one.

Tolerance: 2 ulp of NumPy's exp over the range the kernel uses ([-300, 0]); the reduction
x = n ln 2 + r is exact and the degree-12 Taylor polynomial errs below 2e-16 relative on
|r| <= ln 2 / 2, so the result is within an ulp or two of the correctly rounded value, as
NumPy's is.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba", reason="the compiled backend needs numba (pip install varimo[fast])")

from numba import njit  # noqa: E402

from varimo.fast.vexp import TINY_LOG, exp_parts, exp_scale  # noqa: E402


@njit(cache=False)
def _vexp(x):
    """exp of a 1-D array through the vectorisable loop the kernel runs."""
    p, t = np.empty_like(x), np.empty_like(x)
    for i in range(x.shape[0]):
        p[i], t[i] = exp_parts(x[i])
    exp_scale(p, t)
    return p


@njit(cache=False)
def _vexp_one_at_a_time(x):
    """The same values one call each (a scalar loop)."""
    out = np.empty_like(x)
    p, t = np.empty(1), np.empty(1)
    for i in range(x.shape[0]):
        p[0], t[0] = exp_parts(x[i])
        exp_scale(p, t)
        out[i] = p[0]
    return out


def _ulps(a, b):
    return np.abs(a.view(np.int64) - b.view(np.int64))


def test_within_two_ulp_of_numpy_over_the_kernels_range() -> None:
    rng = np.random.default_rng(0)
    x = np.concatenate([-rng.uniform(0, 300, 200_000), -rng.exponential(1.0, 50_000),
                        -np.arange(0, 300, 0.3465735902799726), [0.0, -0.0, -1e-300, TINY_LOG]])
    got = _vexp(x)
    assert _ulps(got, np.exp(x)).max() <= 2


def test_edges_positive_tiny_and_nan() -> None:
    x = np.array([0.5, 1e300, TINY_LOG - 1e-9, -1e300, -np.inf, np.nan, 0.0])
    got = _vexp(x)
    # exp(min(x, 0)): positives give 1; under TINY_LOG (and -inf) give 0; NaN stays NaN
    assert got[0] == 1.0 and got[1] == 1.0 and got[6] == 1.0
    assert got[2] == 0.0 and got[3] == 0.0 and got[4] == 0.0
    assert np.isnan(got[5])


def test_vectorised_and_scalar_loops_give_the_same_bits() -> None:
    x = -np.random.default_rng(1).uniform(0, 300, 4099)
    assert np.array_equal(_vexp(x), _vexp_one_at_a_time(x))
