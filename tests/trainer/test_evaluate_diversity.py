"""Coverage, local and global diversity (varimo.trainer.evaluate.diversity) on cases with known
answers, and the global dynamic programme against brute-force enumeration."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from varimo.trainer.evaluate.diversity import (
    coverage,
    global_diversity,
    global_patched_nn,
    local_diversity,
    natural_window_distance,
    window_matches,
)
from varimo.trainer.evaluate.features import TakeBank, features_of, frame_distances
from varimo.trainer.evaluate.synthetic import noise_motion, toy_walk

L_LOCAL, L_GLOBAL = 15, 30  # 0.5 s and 1 s at 30 Hz


def _walks(n: int, seed: int) -> list:
    rng = np.random.default_rng(seed)
    return [toy_walk(3.0, 30.0, amplitude=rng.uniform(0.4, 0.6), frequency=rng.uniform(0.9, 1.1),
                     phase=rng.uniform(0, 6), speed=rng.uniform(1.0, 1.3)) for _ in range(n)]


@pytest.fixture(scope="module")
def train() -> list[np.ndarray]:
    return features_of(_walks(4, 0))


def test_identical_motions_cover_everything_with_zero_diversity(train) -> None:
    tau = natural_window_distance(train, L_LOCAL)
    to_var, to_train = window_matches(train, train, L_LOCAL)
    assert coverage(to_var, tau) == 1.0
    assert coverage(to_var, 1e-6) == 1.0  # exact copies: distance 0 up to rounding (sqrt of 1e-14)
    assert local_diversity(to_train) == pytest.approx(0.0, abs=1e-6)
    g, rate = global_diversity(train, train, L_GLOBAL, penalty=tau)
    assert g == pytest.approx(0.0, abs=1e-6)
    assert rate == pytest.approx(1.0 / 90.0)  # one segment per 3 s variant


def test_time_shifted_copy_has_zero_local_and_global_diversity(train) -> None:
    shifted = [f[7:] for f in train]  # each variant is a take with its first 7 frames dropped
    _, to_train = window_matches(train, shifted, L_LOCAL)
    assert local_diversity(to_train) == pytest.approx(0.0, abs=1e-6)
    g, _ = global_diversity(train, shifted, L_GLOBAL, penalty=1.0)
    assert g == pytest.approx(0.0, abs=1e-6)
    # ... but a copy shifted by 7 frames still covers only the windows it contains
    to_var, _ = window_matches(train, shifted, L_LOCAL)
    n_windows = sum(len(f) - L_LOCAL + 1 for f in train)
    assert coverage(to_var, 1e-6) == pytest.approx(1.0 - 7 * len(train) / n_windows, abs=1e-9)


def test_noise_covers_nothing_and_is_far(train) -> None:
    tau = natural_window_distance(train, L_LOCAL)
    noise = features_of([noise_motion(3.0, seed=s) for s in range(3)])
    to_var, to_train = window_matches(train, noise, L_LOCAL)
    assert coverage(to_var, tau) == 0.0
    held = features_of(_walks(3, 1))
    _, held_to_train = window_matches(train, held, L_LOCAL)
    # noise is an order of magnitude further from the takes than other walks are
    assert local_diversity(to_train) > 10 * local_diversity(held_to_train)
    g_noise, _ = global_diversity(train, noise, L_GLOBAL, tau)
    g_held, _ = global_diversity(train, held, L_GLOBAL, tau)
    assert g_noise > 10 * g_held


def test_heldout_walks_cover_about_the_calibrated_share(train) -> None:
    # tau is the 0.9 quantile of nearest-other-take distances, so takes from the same process
    # cover most windows (not exactly 0.9: few takes; the bound 0.5 is loose on purpose)
    tau = natural_window_distance(train, L_LOCAL, quantile=0.9)
    held = features_of(_walks(6, 2))
    to_var, _ = window_matches(train, held, L_LOCAL)
    assert 0.5 < coverage(to_var, tau) <= 1.0
    assert natural_window_distance(train, L_LOCAL, 0.1) < tau


def test_natural_distance_with_a_single_take_looks_a_window_away() -> None:
    one = features_of([toy_walk(3.0)])
    # a perfectly periodic walk repeats itself one period (30 frames) later: distance ~0
    assert natural_window_distance(one, L_LOCAL, 0.5) == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match="two non-overlapping"):
        natural_window_distance([one[0][:20]], L_LOCAL)


def _brute_force(d: np.ndarray, seq: np.ndarray, min_len: int, penalty: float) -> float:
    """Least total cost (distance sum + penalty per segment) by exhaustive recursion."""
    f, n = d.shape

    @functools.cache
    def best(a: int) -> float:
        if a == f:
            return 0.0
        out = np.inf
        for b in range(a + min_len, f + 1):
            for c in range(n - (b - a) + 1):
                if seq[c] != seq[c + b - a - 1]:
                    continue
                cost = sum(d[a + k, c + k] for k in range(b - a)) + penalty
                out = min(out, cost + best(b))
        return out

    return best(0)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("penalty", [0.0, 0.7, 5.0])
def test_global_dynamic_programme_matches_brute_force(seed: int, penalty: float) -> None:
    rng = np.random.default_rng(seed)
    takes = [rng.normal(size=(5, 2)), rng.normal(size=(4, 2))]
    variant = rng.normal(size=(7, 2))
    bank = TakeBank(takes)
    d = frame_distances(variant, bank.frames)
    mean_dist, segs = global_patched_nn(d, bank.seq, 2, penalty)
    total = mean_dist * len(variant) + penalty * segs
    assert total == pytest.approx(_brute_force(d, bank.seq, 2, penalty), rel=1e-10)
    assert segs >= 2  # 7 frames cannot be one segment of a take of at most 5 frames


def test_global_needs_segments_that_fit() -> None:
    rng = np.random.default_rng(0)
    bank = TakeBank([rng.normal(size=(4, 2))])
    d = frame_distances(rng.normal(size=(3, 2)), bank.frames)
    assert global_patched_nn(d, bank.seq, 5, 1.0) == (np.inf, 0)
    with pytest.raises(ValueError, match="shorter than the window"):
        global_diversity([np.zeros((4, 2))], [np.zeros((10, 2))], 5, 1.0)
    with pytest.raises(ValueError, match="penalty"):
        global_diversity([np.zeros((4, 2))], [np.zeros((10, 2))], 2, -1.0)
    # issue 16: the message says which of the two reasons holds
    with pytest.raises(ValueError, match="3 frames: it is shorter than the minimum segment"):
        global_diversity([np.zeros((6, 2))], [np.zeros((3, 2))], 5, 1.0)
    # 7 frames need segments of 5+ frames summing to 7: none exists, however long the variant
    with pytest.raises(ValueError, match="no path of training-take segments"):
        global_diversity([np.zeros((6, 2))], [np.zeros((7, 2))], 5, 1.0)
