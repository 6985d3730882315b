"""Against a peer: GPy's LCM (L rank-1 coregionalised RBF-ARD kernels, per-output noise) is the
same model as our SLFM when each RBF variance is 1 and each coregionalisation kappa is 0."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from tests.conftest import mocap_path
from tests.gpy_peer import gpy_lcm_model
from varimo.trainer import SLFM
from varimo.trainer.exact_slfm import exact_lml

GPy = pytest.importorskip("GPy")


def _gpy_model(X, Y, noise_floor=None):
    return gpy_lcm_model(X, Y, noise_floor)


def _set(m, W, ell, noise):
    for l in range(W.shape[1]):
        icm = getattr(m.sum, f"ICM{l}")
        icm.rbf.lengthscale[:] = ell[l]
        icm.B.W[:] = W[:, l:l + 1]
    for p in range(W.shape[0]):
        getattr(m.mixed_noise, f"Gaussian_noise_{p}").variance[:] = noise[p]
    m.update_model(False)  # GPy's Add kernel caches K(X): force a recompute
    m.update_model(True)


def _params(m, P):
    W = np.hstack([getattr(m.sum, f"ICM{l}").B.W.values for l in range(P)])
    ell = np.stack([getattr(m.sum, f"ICM{l}").rbf.lengthscale.values for l in range(P)])
    noise = np.array([getattr(m.mixed_noise, f"Gaussian_noise_{p}").variance.values[0]
                      for p in range(P)])
    return W, ell, noise


@pytest.fixture(scope="module")
def elbow_rows():
    """Standardised t > 3 rows of the right elbow from three CMU 07 walks (about 70 rows)."""
    from varimo.trainer import dataset as ds
    from varimo.trainer.takes import load_take

    files = [mocap_path("cmu-daz-bvh", "07", f"07_0{i}.bvh") for i in (1, 2, 3)]
    ts = ds.prepare([load_take(f) for f in files])
    j = ts.skeleton.index("rForeArm")
    layout = next(lay for lay in ts.layouts if lay.unit == j)
    X, Y = ds.unit_rows(ts, layout, 4, stride=15)
    X = (X - X.mean(0)) / np.where(X.std(0) > 0, X.std(0), 1.0)
    Y = (Y - Y.mean(0)) / Y.std(0)
    return X, Y


def test_same_lml_at_same_hyperparameters(elbow_rows):
    X, Y = elbow_rows
    rng = np.random.default_rng(0)
    m = _gpy_model(X, Y)
    for _ in range(3):
        W = rng.normal(size=(3, 3))
        ell = np.sqrt(X.shape[1]) * np.exp(0.5 * rng.normal(size=(3, X.shape[1])))
        noise = np.exp(rng.uniform(np.log(1e-3), np.log(0.5), size=3))
        _set(m, W, ell, noise)
        ours = exact_lml(X, Y, W, ell, noise, grad=False).value
        # both are exact Gaussian log densities of the same (N P) covariance; GPy adds no
        # jitter when the Cholesky succeeds, so only round-off separates them (~1e-9 seen)
        assert ours == pytest.approx(float(m.log_likelihood()), rel=1e-6)


@pytest.mark.slow
def test_our_optimum_is_at_least_as_good_as_gpys(elbow_rows):
    X, Y = elbow_rows
    floor = 1e-6  # the SLFM's default floor, given to GPy too so both search the same space
    m = _gpy_model(X, Y, noise_floor=floor)
    np.random.seed(0)  # noqa: NPY002 - GPy draws its restarts from the legacy global RNG
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        m.optimize_restarts(num_restarts=3, verbose=False, robust=True)
    W, ell, noise = _params(m, 3)
    gpy_best = exact_lml(X, Y, W, ell, noise, grad=False).value
    ours = SLFM(noise_floor=floor, n_restarts=2, random_state=0).fit(X, Y)
    # X and Y are already standardised, so our scale factors are ~1 and the LMLs comparable
    np.testing.assert_allclose(ours.y_scale_, 1.0, atol=1e-12)
    # at least as good: allow 1e-3 nats for where two L-BFGS runs stop on a flat optimum
    assert ours.log_marginal_likelihood_ >= gpy_best - 1e-3
