"""``varimo.fast.lanes``: the products across a chunk's lanes against a naive reference, and a
lane's bits whatever its chunk holds.

Tolerance against the reference: the reference sums in the same order, but the kernel fuses
each multiply-add (one rounding instead of two), so a sum of J terms of order 1 moves by a few
ulps of its largest partial sum: 1e-12 for J <= 64 terms of unit normals (measured ~1e-14).
The bits of a lane are compared exactly: that is the batch-independence the crowd relies on.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba", reason="the compiled backend needs numba (pip install varimo[fast])")

from varimo.fast.lanes import LANES, lane_dots, lane_vec, rows  # noqa: E402

TOL = 1e-12
# shapes of the predictor's products: R h (M x M), the kernel (L M x D), C's blocks (L M x M),
# the W sandwich (P P x L L), and odd sizes for every tail of the 16-, 8- and 4-row blocks
SHAPES = [(32, 32), (96, 21), (224, 41), (9, 9), (4, 4), (1, 7), (23, 5), (17, 33), (3, 64)]


def _naive(A, X, r0, W):
    out = np.zeros((A.shape[0], LANES))
    for r in range(r0, A.shape[0]):
        for k in range(W):
            out[r, k] = sum(A[r, j] * X[j, k] for j in range(A.shape[1]))
    return out


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("r0", [0, 3])
def test_rows_match_the_naive_product_for_full_and_short_chunks(shape, r0) -> None:
    rng = np.random.default_rng(sum(shape) + r0)
    A = rng.standard_normal(shape)
    X = rng.standard_normal((shape[1], LANES))
    r0 = min(r0, shape[0] - 1)
    for W in (LANES, 5, 1):
        out = np.full((shape[0], LANES), np.nan)
        rows(A, np.ascontiguousarray(A.T), X, out, r0, W)
        want = _naive(A, X, r0, W)
        np.testing.assert_allclose(out[r0:, :W], want[r0:, :W], rtol=0, atol=TOL)
        # rows above r0 and lanes past W are left as they were
        assert np.isnan(out[:r0]).all() and np.isnan(out[:, W:]).all()


@pytest.mark.parametrize("shape", SHAPES)
def test_a_lane_has_the_same_bits_in_a_full_chunk_and_alone(shape) -> None:
    rng = np.random.default_rng(7 * shape[0] + shape[1])
    A = rng.standard_normal(shape)
    AT = np.ascontiguousarray(A.T)
    X = rng.standard_normal((shape[1], LANES))
    full = np.empty((shape[0], LANES))
    rows(A, AT, X, full, 0, LANES)
    for k in range(LANES):
        alone = np.empty((shape[0], LANES))
        # the lane moved to column 0 of a one-agent chunk, other lanes holding garbage
        Xk = rng.standard_normal((shape[1], LANES)) * 1e6
        Xk[:, 0] = X[:, k]
        rows(A, AT, Xk, alone, 0, 1)
        assert np.array_equal(alone[:, 0], full[:, k])


def test_lane_dots_and_vec_match_numpy_and_keep_a_lanes_bits() -> None:
    rng = np.random.default_rng(3)
    M, off = 32, 5
    P = rng.standard_normal((off + M + 4, LANES))
    Q = rng.standard_normal((off + M + 4, LANES))
    v = rng.standard_normal(M)
    dots, vec = np.empty(LANES), np.empty(LANES)
    lane_dots(P, Q, off, M, dots, LANES)
    lane_vec(P, off, v, vec, LANES)
    np.testing.assert_allclose(dots, np.einsum("mk,mk->k", P[off:off + M], Q[off:off + M]),
                               rtol=0, atol=TOL)
    np.testing.assert_allclose(vec, v @ P[off:off + M], rtol=0, atol=TOL)
    for k in range(LANES):
        P1, Q1 = rng.standard_normal(P.shape), rng.standard_normal(Q.shape)
        P1[:, 0], Q1[:, 0] = P[:, k], Q[:, k]
        d1, v1 = np.empty(LANES), np.empty(LANES)
        lane_dots(P1, Q1, off, M, d1, 1)
        lane_vec(P1, off, v, v1, 1)
        assert d1[0] == dots[k] and v1[0] == vec[k]
