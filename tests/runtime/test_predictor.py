"""The NumPy-only runtime predictor reproduces the trainer's predictions from flat arrays."""

from __future__ import annotations

import io
import subprocess
import sys

import numpy as np
import pytest

from varimo.runtime.predictor import SLFMPredictor
from varimo.trainer import SLFM


def _data(N, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2, 2, size=(N, 3)) * np.array([1.0, 5.0, 0.2]) + 1.0
    u = np.stack([np.sin(X[:, 0]), np.cos(0.3 * X[:, 1]), X[:, 2]], 1)
    Y = u @ rng.normal(size=(3, 3)) * np.array([0.1, 1.0, 10.0])
    return X, Y + 0.02 * rng.normal(size=Y.shape) * np.array([0.1, 1.0, 10.0])


@pytest.fixture(scope="module")
def models():
    X, Y = _data(60)
    Xl, Yl = _data(700, seed=1)
    exact = SLFM(n_restarts=0, max_iter=150).fit(X, Y)
    sparse = SLFM(n_inducing=25, n_restarts=0, max_iter=150).fit(Xl, Yl)
    assert not exact.sparse_ and sparse.sparse_
    return {"exact": exact, "sparse": sparse}


@pytest.mark.parametrize("kind", ["exact", "sparse"])
def test_runtime_equals_trainer(models, kind):
    m = models[kind]
    Xq, _ = _data(300, seed=9)
    Xq[:5] = m.inducing_inputs_[0, :5] if kind == "sparse" else Xq[:5]  # include data points
    p = SLFMPredictor.from_arrays(m.to_arrays())
    for noise in (True, False):
        mt, ct = m.predict(Xq, return_cov=True, include_noise=noise)
        mr, cr = p.predict(Xq, include_noise=noise)
        # same model, two computations (trainer: triangular solves on the training data;
        # runtime: precomputed triangular inverses) differing only by round-off; relative to
        # each output's scale 1e-9 (the brief's bar) with margin over the ~1e-12 seen
        scale = m.y_scale_
        np.testing.assert_allclose(mr / scale, mt / scale, rtol=0, atol=1e-9)
        np.testing.assert_allclose(cr / np.outer(scale, scale), ct / np.outer(scale, scale),
                                   rtol=0, atol=1e-9)


def test_batched_equals_one_by_one_and_npz_round_trip(models):
    m = models["sparse"]
    Xq, _ = _data(20, seed=4)
    buf = io.BytesIO()
    np.savez(buf, **m.to_arrays())
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as d:
        p = SLFMPredictor.from_arrays(d)
    mb, cb = p.predict(Xq)
    sc = m.y_scale_
    for i in range(len(Xq)):
        mi, ci = p.predict(Xq[i:i + 1])
        # BLAS blocks a batch differently from one row; the kernel weights of a K_uu with
        # condition ~1e10 (25 inducing inputs in 3-D) amplify that 1e-16 round-off ~1e6 times
        np.testing.assert_allclose(mi[0] / sc, mb[i] / sc, rtol=0, atol=1e-9)
        np.testing.assert_allclose(ci[0] / np.outer(sc, sc), cb[i] / np.outer(sc, sc), rtol=0,
                                   atol=1e-9)


def test_float32_storage_on_a_well_conditioned_model():
    # float32 storage costs ~6e-8 relative in every factor, amplified by the conditioning of
    # K_uu (see runtime/predictor.py); with M = 10 inducing inputs (max |R| ~ 6e4) it is fine
    Xl, Yl = _data(700, seed=1)
    m = SLFM(n_inducing=10, n_restarts=0, max_iter=150).fit(Xl, Yl)
    Xq, _ = _data(200, seed=5)
    p64 = SLFMPredictor.from_arrays(m.to_arrays())
    p32 = SLFMPredictor.from_arrays(m.to_arrays(dtype=np.float32))
    m64, c64 = p64.predict(Xq)
    m32, c32 = p32.predict(Xq)
    assert p32.R.dtype == np.float64  # promoted on load
    # measured: mean within 3e-4 of each output's scale, variances (with noise) within 6%
    np.testing.assert_allclose(m32 / m.y_scale_, m64 / m.y_scale_, atol=2e-3)
    d32, d64 = np.diagonal(c32, 0, 1, 2), np.diagonal(c64, 0, 1, 2)
    np.testing.assert_allclose(d32, d64, rtol=0.1)


def test_samples_follow_the_predictive_distribution(models):
    p = models["exact"].to_predictor()
    Xq = np.repeat(_data(1, seed=6)[0], 4000, axis=0)
    s = p.sample(Xq, rng=0)
    mean, cov = p.predict(Xq[:1])
    sd = np.sqrt(np.diag(cov[0]))
    # 4000 draws: standard error of a mean is sd / 63, of a correlation ~0.016
    np.testing.assert_allclose((s.mean(0) - mean[0]) / sd, 0.0, atol=0.08)
    np.testing.assert_allclose(np.cov(s.T) / np.outer(sd, sd), cov[0] / np.outer(sd, sd),
                               atol=0.08)


def test_bad_arrays_are_rejected(models):
    d = models["exact"].to_arrays()
    with pytest.raises(ValueError, match="lack"):
        SLFMPredictor.from_arrays({k: v for k, v in d.items() if k != "mw"})
    bad = dict(d, lengthscales=d["lengthscales"][:, :2])
    with pytest.raises(ValueError, match="'lengthscales' has shape"):
        SLFMPredictor.from_arrays(bad)
    with pytest.raises(ValueError, match="format"):
        SLFMPredictor.from_arrays(dict(d, format=np.array("other/9")))
    p = SLFMPredictor.from_arrays(d)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        p.predict(np.zeros((2, 4)))


def test_runtime_imports_numpy_only():
    code = ("import sys; import varimo.runtime.predictor; "
            "print(any(m == 'scipy' or m.startswith('scipy.') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
