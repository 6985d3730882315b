"""Lau et al. 2009 baseline: kernel regression against naive references, known answers on a sine,
and the whole model on real CMU 07 walks."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from tests.conftest import mocap_path
from varimo.trainer.baselines.kernel_regression import (
    NEIGHBOURS,
    RIDGES,
    WIDTHS,
    KernelRegression,
    cross_validate,
    gaussian_nlpd,
    weighted_gaussian,
)
from varimo.trainer.baselines.lau import LauModel, difference_rows


def test_weighted_gaussian_matches_a_naive_loop() -> None:
    rng = np.random.default_rng(0)
    d2 = np.sort(rng.uniform(0, 2, size=(4, 6)), axis=1)
    yk = rng.normal(size=(4, 6, 3))
    ridge = np.array([0.1, 0.2, 0.3])
    mean, cov = weighted_gaussian(d2, yk, 0.7, ridge)
    for q in range(4):
        w = np.exp(-d2[q] / (2 * 0.7**2))  # the shift by d_min cancels in the normalisation
        w /= w.sum()
        m = sum(w[i] * yk[q, i] for i in range(6))
        c = sum(w[i] * np.outer(yk[q, i] - m, yk[q, i] - m) for i in range(6)) + np.diag(ridge)
        np.testing.assert_allclose(mean[q], m, rtol=1e-12, atol=1e-12)  # exact arithmetic
        np.testing.assert_allclose(cov[q], c, rtol=1e-12, atol=1e-12)


def test_narrow_kernel_is_the_nearest_neighbour_and_never_nan() -> None:
    d2 = np.array([[1e3, 1e3 + 1.0, 1e3 + 5.0]])  # far from everything: exp(-d2/2h2) = 0
    yk = np.array([[[1.0], [2.0], [3.0]]])
    mean, cov = weighted_gaussian(d2, yk, 1e-3, np.array([1e-6]))
    assert mean[0, 0] == pytest.approx(1.0)
    assert cov[0, 0, 0] == pytest.approx(1e-6)


def test_nlpd_matches_scipy() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(5, 3, 3))
    cov = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(3)
    mean, y = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    ref = [-multivariate_normal(mean[i], cov[i]).logpdf(y[i]) for i in range(5)]
    np.testing.assert_allclose(gaussian_nlpd(y, mean, cov), ref, rtol=1e-10)


def test_predict_uses_the_k_nearest_rows_only() -> None:
    x = np.arange(10.0)[:, None]
    y = np.arange(10.0)[:, None] ** 2
    reg = KernelRegression(width=100.0, neighbours=3, ridge=1e-6).fit(x, y)
    # a wide kernel over the 3 nearest rows (4, 5, 6 around 5.1) is their plain mean
    mean, _ = reg.predict(np.array([[5.1]]))
    assert mean[0, 0] == pytest.approx((16 + 25 + 36) / 3, rel=1e-4)


def _sine_takes(n_takes: int = 4, n_frames: int = 200, period: float = 40.0):
    """Noiseless sine takes with different phases: rows [y(t-1), y(t-2)], targets
    y(t) - y(t-1) (a second-order model of a sine is exact: y(t) = 2 cos(w) y(t-1) - y(t-2))."""
    xs, ys, groups = [], [], []
    w = 2 * np.pi / period
    for g in range(n_takes):
        y = np.sin(w * np.arange(n_frames) + 0.7 * g)
        xs.append(np.stack([y[1:-1], y[:-2]], axis=1))
        ys.append((y[2:] - y[1:-1])[:, None])
        groups.append(np.full(n_frames - 2, g))
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(groups), w


def test_kernel_regression_of_a_sine_recovers_the_next_frame() -> None:
    x, y, groups, w = _sine_takes()
    reg = cross_validate(x, y, groups)
    assert reg.width in WIDTHS and reg.neighbours in NEIGHBOURS and reg.ridge in RIDGES
    assert len(reg.cv) == len(WIDTHS) * len(NEIGHBOURS) * len(RIDGES)
    # a phase no take has: the exact next frame follows from the two previous ones
    y_new = np.sin(w * np.arange(60) + 0.35)
    xq = np.stack([y_new[1:-1], y_new[:-2]], axis=1)
    mean, cov = reg.predict(xq)
    truth = y_new[2:] - y_new[1:-1]
    # 4 takes x 40 phases of a period-40 sine: 160 distinct states per cycle, 2 pi / 160 rad
    # apart. The step changes by at most 0.157 per radian of phase, so a prediction from the
    # nearest states is off by at most about 0.157 * 2 pi / 160 = 0.0062 (measured 0.0043 max,
    # 0.0024 RMS, against steps of RMS 0.11)
    assert np.max(np.abs(mean[:, 0] - truth)) < 0.0062
    assert np.sqrt(np.mean((mean[:, 0] - truth) ** 2)) < 0.004
    assert np.all(np.isfinite(gaussian_nlpd(truth[:, None], mean, cov)))
    # persistence (predicting no change) is far worse: the regression is doing the work
    assert np.sqrt(np.mean(truth**2)) > 20 * np.sqrt(np.mean((mean[:, 0] - truth) ** 2))


def test_cross_validation_is_leave_one_take_out() -> None:
    # each score equals a naive loop that fits on the other takes in the global units
    x, y, groups, _ = _sine_takes(n_takes=3, n_frames=40, period=17.0)
    grid = ((0.1, 0.5), (3, 8), (1e-3,))
    reg = cross_validate(x, y, groups, *grid)
    full = KernelRegression().fit(x, y)
    for (h, k, r), score in reg.cv.items():
        total = 0.0
        for g in range(3):
            m = KernelRegression(h, k, r).fit(x[groups != g], y[groups != g])
            m.mu_, m.scale_ = full.mu_, full.scale_
            m.x_ = (x[groups != g] - full.mu_) / full.scale_
            m.ridge_diag_ = r * y.var(axis=0)
            total += m.nlpd(x[groups == g], y[groups == g]) * np.sum(groups == g)
        assert score == pytest.approx(total / len(x), rel=1e-9)
    assert reg.cv[(reg.width, reg.neighbours, reg.ridge)] == min(reg.cv.values())


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="two takes"):
        cross_validate(np.zeros((5, 2)), np.zeros((5, 1)), np.zeros(5))
    with pytest.raises(ValueError, match="positive"):
        KernelRegression(width=0.0).fit(np.zeros((3, 1)), np.zeros((3, 1)))


# ---------------------------------------------------------------------------- real walks
@pytest.fixture(scope="module")
def walks():
    from varimo.trainer.takes import load_takes

    return load_takes([mocap_path("cmu-daz-bvh", "07", f"07_{i:02d}.bvh") for i in (1, 2, 3, 6)])


@pytest.fixture(scope="module")
def lau(walks):
    return LauModel(fps=30).fit(walks[:3])


def test_lau_chooses_kernels_from_the_grid_and_scores_heldout_rows(lau, walks) -> None:
    chosen = lau.chosen()
    assert len(chosen) == len(lau.units) >= 10
    for h, k, r in chosen.values():
        assert h in WIDTHS and k in NEIGHBOURS and r in RIDGES
    nlpd = lau.heldout_nlpd(walks[3:])
    assert set(nlpd) == set(chosen)
    assert all(np.isfinite(v) for v in nlpd.values())


def test_lau_predicts_the_frame_difference_better_than_persistence(lau, walks) -> None:
    # on the held-out walk, y(t-1) + predicted difference is closer to y(t) than y(t-1) is
    from varimo.trainer.dataset import prepare

    ts = lau.ts
    ho = prepare(walks[3:], fps=ts.fps, partitions=ts.partitions, **lau.prepare_kw)
    legs = set(ts.partitions.members("right_leg") + ts.partitions.members("left_leg"))
    for u, lay in zip(lau.units, ts.layouts, strict=True):
        x, y, prev, _ = difference_rows(ts, lay, 4, takes=ho.takes)
        mean, _ = u.regs[4].predict(x)
        ratio = np.sqrt(np.mean((prev + mean - y) ** 2)) / np.sqrt(np.mean((prev - y) ** 2))
        # never worse than standing still; the legs, which move most in a walk, far better
        # (measured: legs 0.19-0.37, arms 0.48-0.74, neck and head 0.90-0.95)
        assert ratio < (0.5 if u.unit in legs else 1.0), (u.name, ratio)


def test_lau_samples_are_finite_deterministic_and_per_variant(lau, walks) -> None:
    j = walks[0].skeleton.n_joints
    roots, rots = lau.sample(3, 45, seed=4)
    assert roots.shape == (3, 45, 3) and rots.shape == (3, 45, j, 4)
    assert np.isfinite(roots).all() and np.isfinite(rots).all()
    np.testing.assert_allclose(np.linalg.norm(rots, axis=-1), 1.0, atol=1e-9)
    again = lau.sample(3, 45, seed=4)
    np.testing.assert_array_equal(roots, again[0])
    np.testing.assert_array_equal(rots, again[1])
    one = lau.sample(1, 45, seed=4)  # variant 0 does not depend on its batch
    np.testing.assert_allclose(one[1][0], rots[0], atol=1e-12)
    other = lau.sample(3, 45, seed=5)
    assert np.abs(other[1] - rots).max() > 1e-3
    # variation 0 is the kernel-weighted mean path: the same for every seed and variant
    m0 = lau.sample(2, 20, seed=1, variation=0.0)[1]
    m1 = lau.sample(2, 20, seed=2, variation=0.0)[1]
    np.testing.assert_allclose(m0, m1, atol=1e-12)
    np.testing.assert_allclose(m0[0], m0[1], atol=1e-12)
    # the first frame's height is that of a walker (levelled takes: hips about 0.8-1.1 m up)
    assert 0.6 < float(np.median(roots[:, :, 1])) < 1.3
    motions = lau.to_motions(roots, rots)
    assert len(motions) == 3 and motions[0].fps == pytest.approx(30.0)


def test_lau_needs_two_takes(walks) -> None:
    from varimo.runtime.errors import VarimoError

    with pytest.raises(VarimoError, match="two takes"):
        LauModel(fps=30).fit(walks[:1])
    with pytest.raises(ValueError, match="stride"):
        LauModel(stride=0)
    with pytest.raises(RuntimeError, match="fit"):
        LauModel().sample(1, 5)
