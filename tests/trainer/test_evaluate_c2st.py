"""Classifier two-sample test (varimo.trainer.evaluate.c2st)."""

from __future__ import annotations

import numpy as np
import pytest

from varimo.trainer.evaluate.c2st import (
    _logistic_fit,
    c2st_accuracy,
    grouped_windows,
    logistic_loss,
    window_views,
)
from varimo.trainer.evaluate.features import features_of
from varimo.trainer.evaluate.synthetic import noise_motion, toy_walks

W = 15  # 0.5 s at 30 Hz


def _walks(n: int, seed: int) -> list[np.ndarray]:
    return features_of(toy_walks(n, seed))


def test_noise_is_told_apart_from_walks() -> None:
    noise = features_of([noise_motion(3.0, seed=s) for s in range(6)])
    assert c2st_accuracy(_walks(6, 0), noise, W) >= 0.95


def test_walks_of_one_process_cannot_be_told_apart() -> None:
    # two independent draws of takes from the same generator: chance level. Single draws of 8
    # groups per class scatter by about +-0.15, so the mean of 5 draws is checked against 0.15
    accs = [c2st_accuracy(_walks(8, 10 + k), _walks(8, 20 + k), W, seed=k) for k in range(5)]
    assert abs(np.mean(accs) - 0.5) < 0.15


def test_jittered_walks_are_told_apart() -> None:
    # zero-mean jitter is invisible to a linear classifier on raw windows; the dynamics view
    # turns it into a shift
    real = _walks(6, 1)
    rng = np.random.default_rng(5)
    jitter = [f + rng.normal(scale=0.02, size=f.shape) for f in _walks(6, 2)]
    assert c2st_accuracy(real, jitter, W) >= 0.9


def test_grouped_windows_never_cross_groups() -> None:
    f = np.arange(40, dtype=float)[:, None] * np.ones((1, 2))
    x, g = grouped_windows([f], window=5, stride=2, chunk=10)
    assert x.shape[1:] == (5, 2)
    # every window lies inside one chunk of 10 frames: its first and last frames share a chunk
    first, last = x[:, 0, 0], x[:, -1, 0]
    np.testing.assert_array_equal(first // 10, last // 10)
    np.testing.assert_array_equal(g, first // 10)
    with pytest.raises(ValueError, match="chunk >= window"):
        grouped_windows([f], window=5, stride=1, chunk=4)


def test_single_sequence_classes_are_chunked() -> None:
    real = _walks(1, 3)
    noise = features_of([noise_motion(3.0, seed=1)])
    assert c2st_accuracy(real, noise, W) >= 0.95
    with pytest.raises(ValueError, match="two chunks"):
        c2st_accuracy([real[0][:20]], noise, W)


def test_logistic_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    xb = np.concatenate([rng.normal(size=(30, 4)), np.ones((30, 1))], axis=1)
    sign = np.where(rng.uniform(size=30) > 0.5, 1.0, -1.0)
    weight = rng.uniform(0.5, 1.5, size=30)
    w = rng.normal(size=5)
    _, g = logistic_loss(w, xb, sign, weight, 0.3)
    eps = 1e-6
    fd = [(logistic_loss(w + eps * e, xb, sign, weight, 0.3)[0]
           - logistic_loss(w - eps * e, xb, sign, weight, 0.3)[0]) / (2 * eps) for e in np.eye(5)]
    # central differences of a smooth function: error O(eps^2) plus rounding ~1e-9
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8)
    # separable 1D data is fitted with the right sign
    x = np.linspace(-1, 1, 40)[:, None]
    y = (x[:, 0] > 0).astype(np.int64)
    wf = _logistic_fit(x, y, np.full(40, 1 / 40), 1e-3)
    assert wf[0] > 0 and np.all(((x @ wf[:1] + wf[1]) > 0) == (y == 1))


def test_window_views_shapes_and_jitter_shift() -> None:
    w = np.zeros((3, 6, 4))
    pose, dyn = window_views(w)
    assert pose.shape == (3, 24) and dyn.shape == (3, 4)
    jittery = w + np.random.default_rng(0).normal(scale=0.1, size=w.shape)
    assert np.all(window_views(jittery)[1] > dyn + 5)  # log(0.02 + 1e-6) vs log(1e-6)
