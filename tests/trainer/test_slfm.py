"""Exact SLFM: log marginal likelihood against a dense scipy reference, gradients against finite
differences, and the estimator's API, validation and degenerate data."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from tests.numeric import central_difference as _fd
from varimo.trainer import SLFM
from varimo.trainer.exact_slfm import exact_lml
from varimo.trainer.kernels import rbf
from varimo.trainer.slfm import IndependentGP


def _problem(seed=0, N=12, D=2, P=3, L=2):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(N, D))
    Y = rng.normal(size=(N, P))
    W = rng.normal(size=(P, L))
    ell = np.exp(0.3 * rng.normal(size=(L, D)))
    noise = 0.3 * np.exp(rng.normal(size=P))
    return X, Y, W, ell, noise


def _dense_reference(X, Y, W, ell, noise):
    """Builds the (N P) x (N P) covariance entry by entry from Cov(y_p(x), y_q(x'))."""
    N, P = Y.shape
    C = np.zeros((N * P, N * P))
    for p in range(P):
        for q in range(P):
            for i in range(N):
                for j in range(N):
                    c = sum(W[p, l] * W[q, l] * rbf(X[i:i + 1], X[j:j + 1], ell[l])[0, 0]
                            for l in range(W.shape[1]))
                    C[p * N + i, q * N + j] = c + (noise[p] if (p == q and i == j) else 0.0)
    return multivariate_normal(np.zeros(N * P), C).logpdf(Y.T.ravel())




@pytest.mark.parametrize("L", [1, 3, 4])
def test_exact_lml_matches_dense_scipy(L):
    X, Y, W, ell, noise = _problem(L=L)
    # both are Cholesky-based in float64 on a ~36x36 well-conditioned matrix: 1e-10 relative
    assert exact_lml(X, Y, W, ell, noise, grad=False).value == pytest.approx(
        _dense_reference(X, Y, W, ell, noise), rel=1e-10)


def test_exact_gradients_match_finite_differences():
    X, Y, W, ell, noise = _problem(seed=4, L=3)
    g = exact_lml(X, Y, W, ell, noise)
    le0, ln0 = np.log(ell), np.log(noise)

    def val(w=W, le=le0, ln=ln0):
        return exact_lml(X, Y, w, np.exp(le), np.exp(ln), grad=False).value

    # central differences with h = 1e-6: truncation O(h^2) ~ 1e-12, round-off ~ 1e-16 |L| / h
    # ~ 1e-8 for |L| ~ 60, so 1e-6 absolute bounds the error with margin and still fails on a
    # wrong factor (gradients are O(1..100))
    np.testing.assert_allclose(g.dW, _fd(lambda w: val(w=w), W), atol=1e-6)
    np.testing.assert_allclose(g.dlog_ell, _fd(lambda le: val(le=le), np.log(ell)), atol=1e-6)
    np.testing.assert_allclose(g.dlog_noise, _fd(lambda ln: val(ln=ln), np.log(noise)), atol=1e-6)


def _smooth_data(N=40, D=2, seed=0, scale=(1.0, 10.0, 0.1)):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2, 2, size=(N, D))
    u = np.stack([np.sin(1.5 * X[:, 0]), np.cos(X[:, 1])], 1)
    Y = u @ np.array([[1.0, 0.5, -1.0], [0.3, -1.0, 0.8]])
    Y = (Y + 0.05 * rng.normal(size=Y.shape)) * np.array(scale) + 3.0
    return X, Y


def test_fit_api_shapes_and_raw_unit_lml():
    X, Y = _smooth_data()
    m = SLFM(n_restarts=1, max_iter=200).fit(X, Y)
    assert m.fit(X, Y) is m and not m.sparse_
    assert m.W_.shape == (3, 3) and m.lengthscales_.shape == (3, 2) and m.noise_.shape == (3,)
    # the reported LML is that of the raw (centred) data at the raw-unit hyperparameters
    ref = exact_lml(X, Y - Y.mean(0), m.W_, m.lengthscales_, m.noise_, grad=False).value
    assert m.log_marginal_likelihood_ == pytest.approx(ref, rel=1e-8)
    mean = m.predict(X[:5])
    mean2, cov = m.predict(X[:5], return_cov=True)
    _, cov_f = m.predict(X[:5], return_cov=True, include_noise=False)
    assert mean.shape == (5, 3) and cov.shape == (5, 3, 3)
    np.testing.assert_allclose(mean, mean2)
    np.testing.assert_allclose(cov - cov_f, np.broadcast_to(np.diag(m.noise_), cov.shape),
                               atol=1e-12)
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    # a good fit: training residuals near the 5% noise level, scaled per output
    rel = np.abs(m.predict(X) - Y).std(0) / Y.std(0)
    assert np.all(rel < 0.2)
    s = m.sample_y(X[:4], n_samples=3000, random_state=1)
    assert s.shape == (4, 3, 3000)
    # sample covariance of 3000 draws: relative error ~ sqrt(2/3000) ~ 3%; 15% is a safe bound
    sd = np.sqrt(np.diag(cov[0]))
    np.testing.assert_allclose(np.cov(s[0]) / np.outer(sd, sd), cov[0] / np.outer(sd, sd),
                               atol=0.15)


def test_restarts_are_deterministic_given_the_seed():
    X, Y = _smooth_data(N=25)
    a = SLFM(n_restarts=2, max_iter=50, random_state=3).fit(X, Y)
    b = SLFM(n_restarts=2, max_iter=50, random_state=3).fit(X, Y)
    np.testing.assert_array_equal(a.W_, b.W_)
    assert a.log_marginal_likelihood_ == b.log_marginal_likelihood_


def test_noise_floor_holds_on_collinear_outputs():
    # three exactly collinear outputs (like a hinge's exp map): free noise would collapse to ~0
    rng = np.random.default_rng(5)
    X = rng.uniform(-2, 2, size=(30, 2))
    y = np.sin(X[:, 0]) + 0.5 * X[:, 1]
    Y = np.stack([y, -2 * y, 0.5 * y], 1)
    m = SLFM(noise_floor=1e-4, n_restarts=1, max_iter=200).fit(X, Y)
    rel = m.noise_ / Y.var(0)
    assert np.all(rel >= 1e-4 * (1 - 1e-9))
    assert np.all(np.isfinite(m.predict(X, return_cov=True)[1]))


def test_independent_mode_is_diagonal_and_matches_per_output_fits():
    X, Y = _smooth_data(N=30)
    ind = SLFM(independent=True, n_restarts=1, max_iter=300).fit(X, Y)
    assert np.all(ind.W_[~np.eye(3, dtype=bool)] == 0.0)
    _, cov = ind.predict(X[:3], return_cov=True)
    assert np.all(cov[:, ~np.eye(3, dtype=bool)] == 0.0)
    assert isinstance(IndependentGP().fit(X, Y), SLFM)
    # W diagonal makes the likelihood a sum over outputs: each term equals a one-output fit's
    total = sum(exact_lml(X, Y[:, p:p + 1] - Y[:, p].mean(), ind.W_[p:p + 1, p:p + 1],
                          ind.lengthscales_[p:p + 1], ind.noise_[p:p + 1], grad=False).value
                for p in range(3))
    assert ind.log_marginal_likelihood_ == pytest.approx(total, rel=1e-8)


def test_validation_errors_name_the_values():
    X, Y = _smooth_data(N=10)
    with pytest.raises(ValueError, match="10 rows and Y with 9"):
        SLFM().fit(X, Y[:9])
    Xb = X.copy()
    Xb[3, 1] = np.nan
    with pytest.raises(ValueError, match="row 3, column 1"):
        SLFM().fit(Xb, Y)
    with pytest.raises(ValueError, match=r"shape \(10,\)"):
        SLFM().fit(X[:, 0], Y)
    with pytest.raises(ValueError, match="n_latent = P = 3"):
        SLFM(n_latent=2, independent=True).fit(X, Y)
    with pytest.raises(ValueError, match="noise_floor"):
        SLFM(noise_floor=0.0).fit(X, Y)
    with pytest.raises(RuntimeError, match="not fitted"):
        SLFM().predict(X)
    m = SLFM(n_restarts=0, max_iter=20).fit(X, Y)
    with pytest.raises(ValueError, match="X has 3 features but the SLFM was fitted with 2"):
        m.predict(np.zeros((2, 3)))


@pytest.mark.parametrize("case", ["duplicates", "constant_output", "n_lt_d", "ten_rows",
                                  "scales", "one_output"])
def test_degenerate_data(case):
    rng = np.random.default_rng(7)
    X, Y = _smooth_data(N=24)
    if case == "duplicates":
        X = np.vstack([X, X[:8]])
        Y = np.vstack([Y, Y[:8] + 0.01 * rng.normal(size=(8, 3))])
    elif case == "constant_output":
        Y[:, 1] = 0.7  # a DOF that never moves
    elif case == "n_lt_d":
        X = rng.normal(size=(8, 20))
        Y = rng.normal(size=(8, 3))
    elif case == "ten_rows":
        X, Y = X[:10], Y[:10]
    elif case == "scales":
        X = X * np.array([1e-4, 1e4])
    elif case == "one_output":
        Y = Y[:, 0]
    m = SLFM(n_restarts=1, max_iter=100).fit(X, Y)
    mean, cov = m.predict(X, return_cov=True)
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    assert np.isfinite(m.log_marginal_likelihood_)
    if case == "constant_output":
        np.testing.assert_allclose(mean[:, 1], 0.7, atol=1e-3)
    if case == "scales":
        # standardisation makes this the unscaled problem up to rounding of X (1e-16), but the
        # optimiser's path then differs in the last bits and it stops at a slightly different
        # point: 1e-5 relative in the converged LML (a scale-dependent fit would differ by O(1))
        fit = SLFM(n_restarts=0, max_iter=2000)
        a = fit.fit(X, Y).log_marginal_likelihood_
        b = fit.fit(X / np.array([1e-4, 1e4]), Y).log_marginal_likelihood_
        assert a == pytest.approx(b, rel=1e-5)


@pytest.mark.mocap
def test_real_elbow_slfm_beats_independent_gps_on_a_held_out_take():
    """The paper's Section 5 claim on real data: the elbow's 3 exp-map DOFs are almost collinear
    (|corr| ~ 1), so modelling them jointly predicts a held-out take better than independent
    GPs, and the noise floor keeps every noise above its bound."""
    from tests.conftest import mocap_path
    from varimo.trainer import dataset as ds
    from varimo.trainer.takes import load_take

    names = ["07_01", "07_02", "07_03", "07_06"]
    ts = ds.prepare([load_take(mocap_path("cmu-daz-bvh", "07", f"{n}.bvh")) for n in names])
    j = ts.skeleton.index("rForeArm")
    layout = next(lay for lay in ts.layouts if lay.unit == j)
    X, Y = ds.unit_rows(ts, layout, 4, stride=15, takes=ts.takes[:3])
    Xt, Yt = ds.unit_rows(ts, layout, 4, stride=5, takes=ts.takes[3:])
    assert np.abs(np.corrcoef(Y.T)[0, 1]) > 0.9

    def nlpd(m):
        mean, cov = m.predict(Xt, return_cov=True)
        r = np.linalg.solve(np.linalg.cholesky(cov), (Yt - mean)[..., None])[..., 0]
        return np.mean(0.5 * (r * r).sum(1) + 0.5 * np.linalg.slogdet(cov)[1]
                       + 1.5 * np.log(2 * np.pi))

    joint = SLFM(random_state=0).fit(X, Y)
    indep = SLFM(independent=True, random_state=0).fit(X, Y)
    assert np.all(joint.noise_ / Y.var(0) >= joint.noise_floor * (1 - 1e-9))
    # measured: -21.4 vs -17.2 nats per row; a margin of 1 nat leaves room for the optimiser
    # and still fails if the cross-covariance did nothing
    assert nlpd(joint) < nlpd(indep) - 1.0
