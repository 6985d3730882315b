"""Kernel, derivative contractions and jittered Cholesky against naive references."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from varimo.runtime.errors import NumericalError
from varimo.trainer.kernels import cholesky, rbf, rbf_grad_log_lengthscales, rbf_grad_x1


def _naive_rbf(X1, X2, ell):
    K = np.empty((len(X1), len(X2)))
    for i, a in enumerate(X1):
        for j, b in enumerate(X2):
            K[i, j] = np.exp(-0.5 * np.sum(((a - b) / ell) ** 2))
    return K


def test_rbf_matches_double_loop():
    rng = np.random.default_rng(1)
    X1, X2 = rng.normal(size=(7, 4)), rng.normal(size=(5, 4)) * 3
    ell = np.array([0.5, 1.0, 2.0, 10.0])
    # the expanded |a|^2 + |b|^2 - 2ab form loses ~1e-15 relative to |a|^2: 1e-12 is ample
    np.testing.assert_allclose(rbf(X1, X2, ell), _naive_rbf(X1, X2, ell), rtol=0, atol=1e-12)
    K = rbf(X1, X1, ell)
    np.testing.assert_allclose(np.diag(K), 1.0, atol=1e-12)


def test_contractions_match_finite_differences():
    rng = np.random.default_rng(2)
    X1, X2 = rng.normal(size=(6, 3)), rng.normal(size=(4, 3))
    ell = np.exp(rng.normal(size=3) * 0.3)
    G = rng.normal(size=(6, 4))
    f = lambda le, A=X1: np.sum(G * rbf(A, X2, np.exp(le)))  # noqa: E731
    h = 1e-6
    fd = np.array([(f(np.log(ell) + h * e) - f(np.log(ell) - h * e)) / (2 * h) for e in np.eye(3)])
    K = rbf(X1, X2, ell)
    # central differences: truncation ~h^2 = 1e-12, round-off ~1e-16 |f| / h ~ 1e-10
    np.testing.assert_allclose(rbf_grad_log_lengthscales(G, K, X1, X2, ell), fd, atol=1e-8)
    fdx = np.zeros_like(X1)
    for i in np.ndindex(X1.shape):
        Ap, Am = X1.copy(), X1.copy()
        Ap[i] += h
        Am[i] -= h
        fdx[i] = (f(np.log(ell), Ap) - f(np.log(ell), Am)) / (2 * h)
    np.testing.assert_allclose(rbf_grad_x1(G, K, X1, X2, ell), fdx, atol=1e-8)


def test_cholesky_plain_jittered_and_failing():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(5, 5))
    S = A @ A.T + np.eye(5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no jitter needed, so no warning
        L, jit = cholesky(S)
    assert jit == 0.0
    np.testing.assert_allclose(L @ L.T, S, atol=1e-12)
    # a duplicated point makes the kernel matrix exactly singular: jitter and say so
    X = np.array([[0.0], [0.0], [1.0]])
    K = rbf(X, X, np.array([1.0]))
    with pytest.warns(RuntimeWarning, match="jitter"):
        L, jit = cholesky(K, "test kernel")
    assert 0.0 < jit <= 1e-5
    np.testing.assert_allclose(L @ L.T, K + jit * np.eye(3), atol=1e-12)
    with pytest.raises(NumericalError, match="not positive definite"):
        cholesky(-np.eye(3), "negative matrix")
    with pytest.raises(NumericalError, match="NaN"):
        cholesky(np.full((2, 2), np.nan))
