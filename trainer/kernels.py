"""Squared-exponential ARD kernel, its hyperparameter/input derivative contractions, and a
Cholesky that adds jitter only when it has to (NumPy only, so the runtime could share it).

Every latent GP u_l of the SLFM (paper Section 5, equation (3)) has the kernel

    k_l(x, x') = exp(-0.5 * sum_d (x_d - x'_d)^2 / ell_{l,d}^2)

with unit variance: the output scale lives in the mixing matrix W. Derivatives are never formed as
(N, N, D) tensors; instead a gradient matrix G = dF/dK is contracted with dK/dtheta directly, which
costs O(N M D) and no extra memory.

Shapes: X1 (N, D), X2 (M, D), ell (D,), K (N, M).
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np

from varimo.runtime.errors import NumericalError

__all__ = [
    "LikelihoodGrad",
    "rbf",
    "sq_dist",
    "rbf_grad_log_lengthscales",
    "rbf_grad_x1",
    "cholesky",
]


class LikelihoodGrad(NamedTuple):
    """Value and gradient of an SLFM's log marginal likelihood (exact) or its collapsed bound
    (sparse; ``dZ`` is empty unless the inducing inputs are optimised)."""

    value: float
    dW: np.ndarray  # (P, L)
    dlog_ell: np.ndarray  # (L, D)
    dlog_noise: np.ndarray  # (P,)
    dZ: np.ndarray | None = None  # (L, M, D), (0,) or None (exact)


def sq_dist(X1: np.ndarray, X2: np.ndarray, ell: np.ndarray) -> np.ndarray:
    """Scaled squared distances ``sum_d (X1[n,d]-X2[m,d])^2 / ell_d^2``, shape (N, M), >= 0."""
    A = X1 / ell
    B = X2 / ell
    d2 = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * A @ B.T
    return np.maximum(d2, 0.0)


def rbf(X1: np.ndarray, X2: np.ndarray, ell: np.ndarray) -> np.ndarray:
    """Unit-variance squared-exponential ARD kernel matrix, shape (N, M)."""
    return np.exp(-0.5 * sq_dist(X1, X2, ell))


def rbf_grad_log_lengthscales(
    G: np.ndarray, K: np.ndarray, X1: np.ndarray, X2: np.ndarray, ell: np.ndarray
) -> np.ndarray:
    """``sum_{n,m} G[n,m] dK[n,m]/dlog(ell_d)`` for every d, shape (D,).

    dK/dlog ell_d = K * (x1_d - x2_d)^2 / ell_d^2, and sum_{nm} GK_{nm} (a_n - b_m)^2 expands
    into row/column sums and one matrix product, so the cost is O(N M + (N + M) D).
    """
    GK = G * K
    r = GK.sum(1)  # (N,)
    c = GK.sum(0)  # (M,)
    s = r @ (X1 * X1) + c @ (X2 * X2) - 2.0 * np.einsum("nd,nd->d", X1, GK @ X2)
    return s / (ell * ell)


def rbf_grad_x1(
    G: np.ndarray, K: np.ndarray, X1: np.ndarray, X2: np.ndarray, ell: np.ndarray
) -> np.ndarray:
    """``dF/dX1[n,d] = sum_m G[n,m] dK[n,m]/dX1[n,d]``, shape (N, D).

    dK/dx1_d = -K (x1_d - x2_d) / ell_d^2. When X1 and X2 are the same points and K is
    symmetric, call this with 2 G (the matrix appears on both sides).
    """
    GK = G * K
    return (GK @ X2 - GK.sum(1)[:, None] * X1) / (ell * ell)


def cholesky(
    A: np.ndarray, what: str = "matrix", max_tries: int = 6
) -> tuple[np.ndarray, float]:
    """Lower Cholesky factor of a symmetric matrix, adding jitter only if the plain one fails.

    Jitter starts at 1e-10 times the mean diagonal and grows tenfold per try (at most 1e-5 times
    the mean diagonal after ``max_tries``). Each jittered success is reported with
    ``warnings.warn`` (RuntimeWarning), naming ``what`` and the jitter used.

    Returns:
        (L, jitter) with ``L @ L.T == A + jitter * I``; jitter is 0.0 when none was needed.

    Raises:
        NumericalError: the matrix has NaN/inf entries or is not positive definite even with the
            largest jitter.
    """
    if not np.all(np.isfinite(A)):
        raise NumericalError(
            f"cannot factorise the {what}: it has NaN or infinite entries (the hyperparameters "
            "have probably overflowed; check the data scale)"
        )
    try:
        return np.linalg.cholesky(A), 0.0
    except np.linalg.LinAlgError:
        pass
    scale = float(np.mean(np.diag(A)))
    if not scale > 0.0:
        scale = 1.0
    jitter = 1e-10 * scale
    eye = np.eye(A.shape[0])
    for _ in range(max_tries):
        try:
            L = np.linalg.cholesky(A + jitter * eye)
        except np.linalg.LinAlgError:
            jitter *= 10.0
            continue
        warnings.warn(
            f"the {what} ({A.shape[0]}x{A.shape[0]}) was not numerically positive definite; "
            f"added jitter {jitter:.1e} to its diagonal",
            RuntimeWarning,
            stacklevel=2,
        )
        return L, jitter
    raise NumericalError(
        f"the {what} ({A.shape[0]}x{A.shape[0]}) is not positive definite even with jitter "
        f"{jitter / 10.0:.1e} (mean diagonal {scale:.3g}): the inputs are probably duplicated "
        "with a very long length scale or the noise floor is too low; raise noise_floor or "
        "remove duplicate rows"
    )
