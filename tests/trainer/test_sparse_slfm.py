"""Sparse SLFM (Titsias' collapsed bound for mixed outputs): gradients against finite
differences, the bound against the exact likelihood, inducing selection and large data."""

from __future__ import annotations

import numpy as np
import pytest

from tests.numeric import central_difference as _fd
from varimo.trainer import SLFM
from varimo.trainer.exact_slfm import exact_lml, exact_predict
from varimo.trainer.sparse_slfm import greedy_inducing, sparse_bound, sparse_predict


def _problem(seed=0, N=15, D=2, P=3, L=2):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2, 2, size=(N, D))
    Y = rng.normal(size=(N, P))
    W = rng.normal(size=(P, L))
    ell = np.exp(0.3 * rng.normal(size=(L, D)))
    noise = 0.3 * np.exp(rng.normal(size=P))
    return rng, X, Y, W, ell, noise




def test_bound_gradients_match_finite_differences():
    rng, X, Y, W, ell, noise = _problem(seed=1, L=3)
    Z = rng.uniform(-2, 2, size=(3, 5, 2))  # each latent its own inducing inputs
    g = sparse_bound(X, Y, W, ell, noise, Z, grad_Z=True)

    def val(w=W, le=np.log(ell), ln=np.log(noise), z=Z):  # noqa: B008
        return sparse_bound(X, Y, w, np.exp(le), np.exp(ln), z, grad=False).value

    # central differences, h = 1e-6: truncation ~1e-12, round-off ~1e-16 |F| / h ~ 1e-8 (K_uu
    # of 5 spread points is well conditioned, so whitening adds little); 1e-6 absolute
    np.testing.assert_allclose(g.dW, _fd(lambda w: val(w=w), W), atol=1e-6)
    np.testing.assert_allclose(g.dlog_ell, _fd(lambda le: val(le=le), np.log(ell)), atol=1e-6)
    np.testing.assert_allclose(g.dlog_noise, _fd(lambda ln: val(ln=ln), np.log(noise)),
                               atol=1e-6)
    np.testing.assert_allclose(g.dZ, _fd(lambda z: val(z=z), Z), atol=1e-6)


@pytest.mark.parametrize("seed", range(4))
def test_bound_below_exact_and_equal_at_training_inputs(seed):
    rng, X, Y, W, ell, noise = _problem(seed=seed)
    exact = exact_lml(X, Y, W, ell, noise, grad=False).value
    for M in (1, 4, 10):
        Z = rng.uniform(-2, 2, size=(2, M, 2))
        assert sparse_bound(X, Y, W, ell, noise, Z, grad=False).value <= exact + 1e-9
    Zx = np.stack([X, X])
    s = sparse_bound(X, Y, W, ell, noise, Zx)
    e = exact_lml(X, Y, W, ell, noise)
    # Z = X makes Q_ff = K_ff: the bound is the likelihood; only round-off of the whitened
    # K_uu (condition ~1e4 here) separates them, far below 1e-6
    assert s.value == pytest.approx(exact, rel=1e-6, abs=1e-6)
    np.testing.assert_allclose(s.dW, e.dW, atol=1e-6)
    np.testing.assert_allclose(s.dlog_ell, e.dlog_ell, atol=1e-6)
    np.testing.assert_allclose(s.dlog_noise, e.dlog_noise, atol=1e-6)
    Xq = rng.uniform(-2, 2, size=(6, 2))
    ms, cs = sparse_predict(X, Y, W, ell, noise, Zx, Xq)
    me, ce = exact_predict(X, Y, W, ell, noise, Xq)
    np.testing.assert_allclose(ms, me, atol=1e-8)
    np.testing.assert_allclose(cs, ce, atol=1e-8)


def test_greedy_inducing_is_deterministic_and_skips_duplicates():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(50, 3))
    a = greedy_inducing(X, 10, np.ones(3), np.random.default_rng(5))
    b = greedy_inducing(X, 10, np.ones(3), np.random.default_rng(5))
    np.testing.assert_array_equal(a, b)
    assert len(set(a.tolist())) == 10
    Xd = np.repeat(X[:4], 10, axis=0)  # only 4 distinct points
    c = greedy_inducing(Xd, 10, np.ones(3), np.random.default_rng(0))
    assert len(c) == 4 and len({tuple(r) for r in Xd[c]}) == 4


def _rows(N, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-3, 3, size=(N, 2))
    Y = np.stack([np.sin(X[:, 0]), np.sin(X[:, 0]) + 0.5 * np.cos(X[:, 1]),
                  np.cos(X[:, 1])], 1)
    return X, Y + 0.05 * rng.normal(size=Y.shape)


def test_auto_switches_to_sparse_and_fits_well():
    X, Y = _rows(800)
    m = SLFM(n_inducing=30, n_restarts=0, max_iter=200).fit(X, Y)
    assert m.sparse_ and m.inducing_inputs_.shape == (3, 30, 2)
    Xt, Yt = _rows(200, seed=1)
    mean, cov = m.predict(Xt, return_cov=True)
    # noise sd 0.05; a good sparse fit predicts held-out rows to about that
    assert np.sqrt(np.mean((mean - Yt) ** 2)) < 0.08
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    small = SLFM(n_inducing=30, n_restarts=0, max_iter=50).fit(X[:100], Y[:100])
    assert not small.sparse_


def test_optimised_inducing_inputs_do_not_lower_the_bound():
    X, Y = _rows(300)
    fixed = SLFM(sparse=True, n_inducing=8, n_restarts=0, max_iter=150).fit(X, Y)
    moved = SLFM(sparse=True, n_inducing=8, optimize_inducing=True, n_restarts=0,
                 max_iter=150).fit(X, Y)
    assert moved.log_marginal_likelihood_ >= fixed.log_marginal_likelihood_ - 1e-6
    assert not np.allclose(moved.inducing_inputs_, fixed.inducing_inputs_)


@pytest.mark.slow
def test_twenty_thousand_rows_fit_sparse():
    # O(N (L M)^2) per gradient: an O((N P)^3) implementation would not finish in the suite's
    # budget (timings are benchmarks/bench_slfm.py's, never a test's)
    X, Y = _rows(20000, seed=2)
    m = SLFM(n_inducing=20, n_restarts=0, max_iter=60).fit(X, Y)
    assert m.sparse_
    Xt, Yt = _rows(500, seed=3)
    assert np.sqrt(np.mean((m.predict(Xt) - Yt) ** 2)) < 0.08
