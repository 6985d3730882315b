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


def _storage_error_bound(p: SLFMPredictor, Xq: np.ndarray, u: float
                         ) -> tuple[np.ndarray, np.ndarray]:
    """First-order bounds (N, P) on how far the mean and the variances of ``p`` at ``Xq`` move
    when its computed factors R, B and mw are stored rounded to relative precision ``u`` (every
    other array exact). Rounding is |dR| <= u |R| entry by entry, so with h the kernel row and
    a = R h: |da| <= u |R| |h|, |d(a . mw)| <= |da| . |mw| + u |a| . |mw|, |dV| <= u |B| |a| +
    |B| |da| for V = B a, and the covariance's inner matrix I - diag|a_l|^2 + V V^T moves by at
    most 2 |a_l| . |da_l| on its diagonal plus |dV_l| . |V_k| + |V_l| . |dV_k|; W and y_scale
    carry that to the outputs. |R| |h| against |R h| is where the conditioning of K_uu enters
    (the cancellation in whitening); products of two rounding errors are O(u^2) and dropped."""
    h = p._kernel_rows(Xq)  # (L, N, M)
    a = h @ p.R.transpose(0, 2, 1)
    da = u * (np.abs(h) @ np.abs(p.R).transpose(0, 2, 1))
    dg = np.einsum("lnm,lm->nl", da + u * np.abs(a), np.abs(p.mw))
    d_mean = (dg @ np.abs(p.W).T) * p.y_scale
    v = np.einsum("lkm,lnm->nlk", p.B, a)
    dv = np.einsum("lkm,lnm->nlk", np.abs(p.B), u * np.abs(a) + da)
    d_inner = np.einsum("nlk,njk->nlj", dv, np.abs(v))
    d_inner = d_inner + d_inner.transpose(0, 2, 1)
    idx = np.arange(p.W.shape[1])
    d_inner[:, idx, idx] += 2.0 * np.einsum("lnm,lnm->nl", np.abs(a), da)
    ws = np.abs(p.W) * p.y_scale[:, None]
    return d_mean, np.einsum("pl,nlk,pk->np", ws, d_inner, ws)


def _fixed_sparse_model() -> tuple[dict[str, np.ndarray], np.ndarray, float]:
    """Arrays of a sparse 3-output SLFM built without an optimiser (so no BLAS or L-BFGS path
    decides its conditioning), query inputs, and the largest condition number of its K_uu.

    Every hyperparameter is dyadic, so float16 and float32 store it exactly: W, unit
    lengthscales, noise 2^-6, y_mean, y_scale, x_mean 0, x_scale 1, and 27 inducing inputs per
    latent on the grid {-1, 0, 1}^3 (one lengthscale apart: cond(K_uu) = 805). Only the
    factors computed from them (R, B, mw) are rounded by storage."""
    from itertools import product

    from varimo.trainer.sparse_slfm import sparse_arrays

    rng = np.random.default_rng(3)
    x = rng.uniform(-1.5, 1.5, (300, 3))
    w = np.array([[1.0, 0.5, 0.0], [0.25, 1.0, -0.5], [0.0, -0.25, 1.0]])
    ell = np.ones((3, 3))
    noise = np.full(3, 2.0 ** -6)
    z = np.broadcast_to(np.array(list(product((-1.0, 0.0, 1.0), repeat=3))), (3, 27, 3)).copy()
    u = np.stack([np.sin(x[:, 0]) * np.cos(x[:, 1]), np.cos(x[:, 1] + x[:, 2]),
                  np.sin(x[:, 2]) * x[:, 0]], axis=1)
    y = u @ w.T + np.sqrt(noise) * rng.standard_normal((300, 3))
    arrays = {"W": w, "lengthscales": ell, "noise": noise, **sparse_arrays(x, y, w, ell, noise, z),
              "x_mean": np.zeros(3), "x_scale": np.ones(3), "y_mean": np.array([0.5, -1.0, 2.0]),
              "y_scale": np.array([0.25, 1.0, 4.0])}
    p = SLFMPredictor.from_arrays(arrays)
    kappa = max(float(np.linalg.cond(np.linalg.inv(r.T @ r))) for r in p.R)  # R = chol(K)^-1
    return arrays, rng.uniform(-1.5, 1.5, (200, 3)), kappa


def _storage_errors(arrays, xq, dtype) -> tuple[np.ndarray, ...]:
    """|mean| and |variance| differences (N, P) of ``dtype`` storage against float64, and the
    first-order float32 bounds on them."""
    p64 = SLFMPredictor.from_arrays(arrays)
    low = SLFMPredictor.from_arrays({k: np.asarray(v, dtype=dtype) for k, v in arrays.items()})
    assert low.R.dtype == np.float64  # promoted on load
    m64, c64 = p64.predict(xq)
    m, c = low.predict(xq)
    bound_mean, bound_var = _storage_error_bound(p64, xq, 2.0 ** -24)  # float32's unit roundoff
    d_var = np.abs(np.diagonal(c, 0, 1, 2) - np.diagonal(c64, 0, 1, 2))
    return np.abs(m - m64), d_var, bound_mean, bound_var


def test_float32_storage_on_a_well_conditioned_model():
    # The tolerance is float32's unit roundoff (2^-24) carried through the predictor by first-
    # order perturbation (``_storage_error_bound``): computed from the model's own factors, so
    # it scales with their conditioning and holds whatever BLAS built them (which moves the
    # factors by ~cond * 1e-16 only). The float64 arithmetic of both predictions adds ~1e-16
    # relative and the dropped second-order terms u times the bound: 1e-7 of it. Measured:
    # float32 errors reach 17 % (mean) and 24 % (variances) of the bound (rounding errors
    # partly cancel; the bound adds their sizes).
    arrays, xq, kappa = _fixed_sparse_model()
    assert 500 < kappa < 1000  # the design's conditioning, as stated in _fixed_sparse_model
    d_mean, d_var, bound_mean, bound_var = _storage_errors(arrays, xq, np.float32)
    assert np.all(d_mean <= bound_mean) and np.all(d_var <= bound_var)
    # the bound is tight enough to mean something: float32 storage keeps variances to 1e-4
    # (with noise) and the means to 1e-4 of each output's scale on this model
    _, c64 = SLFMPredictor.from_arrays(arrays).predict(xq)
    assert np.max(bound_var / np.diagonal(c64, 0, 1, 2)) < 1e-4
    assert np.max(bound_mean / arrays["y_scale"]) < 1e-4


def test_float32_storage_bound_rejects_a_coarser_storage():
    # The same check fails for float16 storage (unit roundoff 2^-11, 8192 times float32's):
    # measured, its errors are 800x (mean) and 1300x (variances) the float32 bound.
    arrays, xq, _ = _fixed_sparse_model()
    d_mean, d_var, bound_mean, bound_var = _storage_errors(arrays, xq, np.float16)
    assert np.any(d_mean > bound_mean) and np.any(d_var > bound_var)
    assert np.max(d_var / bound_var) > 100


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
