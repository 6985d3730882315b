"""Fidelity and diversity of variants against the training takes, after GANimator (Li et al.
2022) and GenMM (Li et al. 2023): coverage, local diversity, global diversity.

All three work on frame features (``features.frame_features``) at one frame rate and on the window
distance of ``features.window_distances`` (mean per-frame Euclidean distance over L aligned
frames). Formulas, with T the training takes and V the variants:

- coverage(tau) = share of the training windows w (length L_c) with min_{w' in V} d(w, w') <= tau;
- local diversity = mean over all variant windows w (length L_l) of min_{w' in T} d(w, w');
- global diversity: each variant is cut into consecutive segments of at least L_g frames, each
  matched frame to frame to a same-length segment of one training take; the segmentation and
  matches minimise  sum_frames d(frame, matched frame) + lambda * (number of segments)  (a dynamic
  programme, ``global_patched_nn``); the metric is the mean matched frame distance of the optimum
  (the penalty itself excluded), averaged over variants.

The coverage threshold tau is calibrated from the training takes when not given
(``natural_window_distance``): the ``quantile`` (default 0.5, the median) of the distances from
each training window to its nearest window in the OTHER training takes (with a single take: in the
same take at least one window length away). tau is then "as close as another real take typically
is": an exact copy covers everything, and as many held-out takes of the same motion as there are
training takes cover about half of the windows (more variants cover more). The median rather than a
high quantile because small training sets are often heterogeneous: with CMU 07 walks 01, 05 (a slow
walk) and 09 as training takes, the 0.9 quantile is 1.15, which counts Perlin-noised copies (window
distance ~1.0) as covering 100 % of the windows, while the median (0.75) gives them 0 % and four
held-out real walks 92 %.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .features import TakeBank, frame_distances, window_distances


def _check_lengths(feats: Sequence[np.ndarray], length: int, what: str) -> None:
    short = [i for i, f in enumerate(feats) if len(f) < length]
    if len(short) == len(feats):
        raise ValueError(
            f"every {what} is shorter than the window of {length} frames (longest "
            f"{max(len(f) for f in feats)}); use a shorter window")


def natural_window_distance(train: Sequence[np.ndarray], length: int,
                            quantile: float = 0.5) -> float:
    """Calibrated coverage threshold: the ``quantile`` of nearest-other-take window distances.

    Args:
        train: per-take frame features, each ``(F_s, D)``.
        length: window length L in frames.
        quantile: in [0, 1].
    """
    if not 0.0 <= quantile <= 1.0:
        raise ValueError(f"quantile must be in [0, 1]; got {quantile}")
    train = [f for f in train if len(f) >= length]
    if not train:
        raise ValueError(f"no training take has {length} frames for a window")
    nearest: list[np.ndarray] = []
    if len(train) >= 2:
        for s in range(len(train)):
            others = TakeBank([f for k, f in enumerate(train) if k != s])
            nearest.append(others.windows_against(train[s], length).min(axis=1))
    else:
        w = window_distances(frame_distances(train[0], train[0]), length)
        i = np.arange(len(w))
        w[np.abs(i[:, None] - i[None, :]) < length] = np.inf
        if not np.isfinite(w).any():
            raise ValueError("a single training take needs at least two non-overlapping windows "
                             "to calibrate the coverage threshold; pass it explicitly")
        nearest.append(w.min(axis=1))
    d = np.concatenate(nearest)
    return float(np.quantile(d[np.isfinite(d)], quantile))


def window_matches(train: Sequence[np.ndarray], variants: Sequence[np.ndarray],
                   length: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """Nearest-window distances both ways.

    Returns:
        per training window (valid windows of the stacked takes, ``(N_w,)``) its distance to the
        nearest variant window, and per variant ``(F_v - L + 1,)`` each window's distance to the
        nearest training window.
    """
    _check_lengths(train, length, "training take")
    _check_lengths(variants, length, "variant")
    bank = TakeBank(train)
    valid = bank.window_valid(length)
    to_variants = np.full(int(valid.sum()), np.inf)
    to_train: list[np.ndarray] = []
    for f in variants:
        if len(f) < length:
            continue
        w = bank.windows_against(f, length)
        to_train.append(w.min(axis=1))
        to_variants = np.minimum(to_variants, w[:, valid].min(axis=0))
    return to_variants, to_train


def coverage(train_to_variant: np.ndarray, threshold: float) -> float:
    """Share of training windows whose nearest variant window is within ``threshold``."""
    return float(np.mean(train_to_variant <= threshold))


def local_diversity(variant_to_train: Sequence[np.ndarray]) -> float:
    """Mean over all variant windows of the distance to the nearest training window."""
    return float(np.mean(np.concatenate(list(variant_to_train))))


def global_patched_nn(d: np.ndarray, seq: np.ndarray, min_length: int,
                      penalty: float) -> tuple[float, int]:
    """The global patched nearest neighbour of one variant: dynamic programme over segmentations.

    Args:
        d: (F, N) frame distances from the F variant frames to the N stacked training frames.
        seq: (N,) training sequence index of each stacked frame (a segment never crosses takes).
        min_length: L, the minimum segment length in frames.
        penalty: lambda, the cost added per segment (units: frame distance).

    Returns:
        (mean matched frame distance of the optimum, number of segments); (inf, 0) when no
        segmentation exists (variant or every take shorter than L).

    State after frame i: ``c[r, j]``, the least cost with frame i matched to training frame j in a
    segment that has run ``min(r + 1, L)`` frames. Moves: continue (j -> j + 1 in the same take,
    r -> min(r + 1, L - 1)) or, once a segment has L frames, start a new one anywhere at +lambda.
    The number of segments is carried alongside, so the penalty can be removed from the total.
    """
    f, n = d.shape
    big = np.inf
    L = int(min_length)
    if f < L or L < 1:
        return big, 0
    cont_ok = np.zeros(n, dtype=bool)  # frame j may be followed by j + 1
    cont_ok[:-1] = seq[1:] == seq[:-1]
    c = np.full((L, n), big)
    k = np.zeros((L, n), dtype=np.int64)
    c[0] = d[0] + penalty
    k[0] = 1
    for i in range(1, f):
        new = np.full((L, n), big)
        nk = np.zeros((L, n), dtype=np.int64)
        # continue the current segment: from (r, j) to (min(r + 1, L - 1), j + 1)
        prev = np.where(cont_ok[None, :], c, big)
        new[1:, 1:] = prev[:-1, :-1]
        nk[1:, 1:] = k[:-1, :-1]
        stay = prev[L - 1, :-1]  # already complete segments keep running
        better = stay < new[L - 1, 1:]
        new[L - 1, 1:] = np.where(better, stay, new[L - 1, 1:])
        nk[L - 1, 1:] = np.where(better, k[L - 1, :-1], nk[L - 1, 1:])
        # or start a new segment after a complete one
        jbest = int(np.argmin(c[L - 1]))
        if np.isfinite(c[L - 1, jbest]):
            new[0] = c[L - 1, jbest] + penalty
            nk[0] = k[L - 1, jbest] + 1
        c = new + d[i][None, :]
        k = nk
    jbest = int(np.argmin(c[L - 1]))
    total = c[L - 1, jbest]
    if not np.isfinite(total):
        return big, 0
    segs = int(k[L - 1, jbest])
    return float((total - penalty * segs) / f), segs


def global_diversity(train: Sequence[np.ndarray], variants: Sequence[np.ndarray],
                     min_length: int, penalty: float) -> tuple[float, float]:
    """Mean over variants of the global patched nearest-neighbour distance, and the mean number
    of segments per variant frame (how often the optimum jumps between training segments)."""
    if penalty < 0:
        raise ValueError(f"the segment penalty must be >= 0; got {penalty}")
    _check_lengths(train, min_length, "training take")
    bank = TakeBank(train)
    dists, rates = [], []
    for f in variants:
        g, segs = global_patched_nn(frame_distances(f, bank.frames), bank.seq, min_length,
                                    penalty)
        if not np.isfinite(g):
            # no path of segments of at least min_length frames covers the variant: it is
            # shorter than one segment, or no training take is long enough to hold one
            why = (f"it is shorter than the minimum segment of {min_length} frames"
                   if len(f) < min_length else
                   f"no path of training-take segments of at least {min_length} frames "
                   f"covers it (longest take {max(len(t) for t in train)} frames)")
            raise ValueError(f"cannot score a variant of {len(f)} frames: {why}; use a shorter "
                             "minimum segment")
        dists.append(g)
        rates.append(segs / len(f))
    return float(np.mean(dists)), float(np.mean(rates))
