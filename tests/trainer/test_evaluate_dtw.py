"""Symmetric DTW by anti-diagonals (varimo.trainer.evaluate.dtw) against a naive double loop."""

from __future__ import annotations

import numpy as np
import pytest

from varimo.trainer.evaluate.dtw import (
    dtw,
    dtw_batch,
    dtw_many,
    feature_chunks,
    nearest_chunk_dtw,
    nearest_take_dtw,
    pairwise_chunk_dtw,
    pairwise_dtw,
)
from varimo.trainer.evaluate.features import frame_distances, frame_features
from varimo.trainer.evaluate.synthetic import toy_walk


def _naive(d: np.ndarray) -> float:
    fa, fb = d.shape
    g = np.full((fa, fb), np.inf)
    for i in range(fa):
        for j in range(fb):
            if i == 0 and j == 0:
                g[i, j] = 2 * d[0, 0]
                continue
            best = np.inf
            if i > 0:
                best = min(best, g[i - 1, j] + d[i, j])
            if j > 0:
                best = min(best, g[i, j - 1] + d[i, j])
            if i > 0 and j > 0:
                best = min(best, g[i - 1, j - 1] + 2 * d[i, j])
            g[i, j] = best
    return g[-1, -1] / (fa + fb)


@pytest.mark.parametrize("shape", [(1, 1), (1, 6), (6, 1), (7, 7), (9, 5), (4, 11)])
def test_unbanded_dtw_matches_naive_recursion(shape: tuple[int, int]) -> None:
    rng = np.random.default_rng(sum(shape))
    d = rng.uniform(0.0, 2.0, size=(3,) + shape)
    got = dtw_batch(d, band=1.0)
    for p in range(3):
        assert got[p] == pytest.approx(_naive(d[p]), rel=1e-12)


def test_band_only_raises_the_cost_and_keeps_the_diagonal() -> None:
    rng = np.random.default_rng(1)
    d = rng.uniform(size=(1, 20, 20))
    full, narrow = dtw_batch(d, 1.0)[0], dtw_batch(d, 0.05)[0]
    assert narrow >= full - 1e-12
    # the narrowest band still allows the diagonal path (cost = mean of the diagonal), and a
    # path exists for any shape
    tiny = dtw_batch(d, 1e-6)[0]
    assert full - 1e-12 <= tiny <= np.trace(d[0]) / 20 + 1e-12
    for shape in ((1, 13, 5), (1, 5, 13), (1, 2, 30)):
        assert np.isfinite(dtw_batch(rng.uniform(size=shape), 1e-6)[0])


def test_known_values_identical_constant_and_warped() -> None:
    a = frame_features(toy_walk(3.0))
    assert dtw(a, a) == pytest.approx(0.0, abs=1e-6)
    # a constant offset of c in one feature gives exactly c along any alignment
    b = a.copy()
    b[:, 0] += 0.3
    assert dtw(a, b) == pytest.approx(0.3, rel=1e-6)
    # the same walk with a time warp (fast, then slow: same start and end) aligns to ~0,
    # while frame-by-frame comparison sees a large difference
    t = np.linspace(0.0, 1.0, len(a))
    warp = t + 0.06 * np.sin(2 * np.pi * t)
    src = np.arange(len(a)) / (len(a) - 1)
    warped = np.stack([np.interp(warp, src, a[:, k]) for k in range(a.shape[1])], axis=1)
    euclid = float(np.mean(np.linalg.norm(warped - a, axis=1)))
    assert dtw(a, warped) < 0.1 * euclid


def test_time_shifted_copy_is_near() -> None:
    walk = frame_features(toy_walk(4.0))
    shifted = walk[3:]
    other = frame_features(toy_walk(4.0, amplitude=0.3))
    # dropping 3 of 120 frames costs only the unmatched ends
    assert dtw(walk, shifted) < 0.1 * dtw(walk, other)


def test_pairwise_and_nearest_take() -> None:
    rng = np.random.default_rng(0)
    seqs = [rng.normal(size=(n, 3)) for n in (10, 10, 12)]
    pw = pairwise_dtw(seqs, band=1.0)
    naive = np.mean([_naive(frame_distances(seqs[a], seqs[b]))
                     for a, b in ((0, 1), (0, 2), (1, 2))])
    assert pw == pytest.approx(naive, rel=1e-12)
    assert np.isnan(pairwise_dtw(seqs[:1]))
    near = nearest_take_dtw(seqs, [seqs[2], seqs[0] + 0.01], band=1.0)
    assert near[0] == pytest.approx(0.0, abs=1e-6)
    assert near[1] == pytest.approx(0.01 * np.sqrt(3), rel=1e-6)
    many = dtw_many([(seqs[0], seqs[1]), (seqs[0], seqs[2])], band=1.0)
    assert many[1] == pytest.approx(_naive(frame_distances(seqs[0], seqs[2])), rel=1e-12)


def test_dtw_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="band"):
        dtw_batch(np.zeros((1, 3, 3)), band=0.0)
    with pytest.raises(ValueError, match="P, Fa, Fb"):
        dtw_batch(np.zeros((3, 3)))


def test_chunk_dtw_matches_pair_by_pair() -> None:
    rng = np.random.default_rng(7)
    seqs = [rng.normal(size=(n, 3)) for n in (23, 30, 16)]
    chunked = [feature_chunks(s, 8) for s in seqs]  # 2, 3 and 2 consecutive chunks of 8
    assert [len(c) for c in chunked] == [2, 3, 2]
    assert len(feature_chunks(seqs[0], 8, hop=5)) == 4 and feature_chunks(seqs[0][:7], 8) == []
    # chunk k of each sequence against chunk k of every later one: 3 pairs at k = 0 and 1
    pairs = [(chunked[a][k], chunked[b][k]) for k in (0, 1) for a, b in ((0, 1), (0, 2), (1, 2))]
    want = np.mean([dtw(x, y) for x, y in pairs])
    assert pairwise_chunk_dtw(chunked) == pytest.approx(want, rel=1e-12)
    assert np.isnan(pairwise_chunk_dtw(chunked[:1]))
    bank = [c for cs in chunked[1:] for c in cs]
    near = nearest_chunk_dtw(bank, chunked[0], batch=3)  # batches of one query: 3 // 5 -> 1
    want = [min(dtw(q, b) for b in bank) for q in chunked[0]]
    np.testing.assert_allclose(near, want, rtol=1e-12)
    # batched many-pair DTW gives the same values whatever the batch size
    np.testing.assert_allclose(dtw_many(pairs, batch=2), dtw_many(pairs), rtol=1e-12)
    with pytest.raises(ValueError, match="batch"):
        dtw_many(pairs, batch=0)
