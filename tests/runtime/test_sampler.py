"""The sampler's draw: the written-out Cholesky factor against LAPACK and on singular input."""

from __future__ import annotations

import numpy as np

from tests.runtime.reference_sampler import _draw
from varimo.runtime.kernels import chol_lower


def test_chol_lower_matches_lapack_and_handles_singular_covariances() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(400, 7, 7))
    cov = a @ a.transpose(0, 2, 1) + 1e-3 * np.eye(7)
    # same algorithm as LAPACK's potrf up to summation order: agreement to 1e-10 relative
    np.testing.assert_allclose(chol_lower(cov), np.linalg.cholesky(cov), atol=1e-10 * 50)
    # rank-1 (a DOF fully determined by another) and all-zero covariances still factor
    v = rng.normal(size=(50, 3, 1))
    sing = np.concatenate([v @ v.transpose(0, 2, 1), np.zeros((1, 3, 3))])
    low = chol_lower(sing)
    np.testing.assert_allclose(low @ low.transpose(0, 2, 1), sing, atol=1e-9)
    assert np.all(np.isfinite(low))


def test_draw_has_the_predictive_moments_and_is_batch_invariant() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3, 3))
    cov = a @ a.T + 0.1 * np.eye(3)
    mean = np.array([0.5, -1.0, 2.0])
    z = rng.standard_normal((200_000, 3))
    x = _draw(np.broadcast_to(mean, z.shape), np.broadcast_to(cov, (len(z), 3, 3)), z,
              np.full(len(z), 0.25))
    # 200 000 draws: sampling error of the mean ~ 0.5 * sqrt(cov) / 450, of the covariance ~1 %
    np.testing.assert_allclose(x.mean(0), mean, atol=0.01)
    np.testing.assert_allclose(np.cov(x, rowvar=False), 0.25 * cov, rtol=0.03, atol=0.005)
    one = _draw(mean[None], cov[None], z[:1], np.full(1, 0.25))
    np.testing.assert_array_equal(one[0], x[0])
