"""Dynamic time warping with the alignment path, for aligning the takes of a one-shot action.

``trainer/evaluate/dtw.py`` scores sequences (a distance, batched, no path); aligning takes to
each other needs the path itself: which frame of one take corresponds to which frame of the
other. Symmetric DTW (Sakoe & Chiba 1978) with unit steps, the recursion row by row (one vector
operation per row of the cost grid, a Python loop over the shorter of the two cumulative
passes), then a backtrack.

Letters: Fa, Fb frames of the two sequences, D features.
"""

from __future__ import annotations

import numpy as np

__all__ = ["dtw_path", "warp_to"]


def dtw_path(a: np.ndarray, b: np.ndarray) -> tuple[float, np.ndarray]:
    """Normalised DTW distance and the path (K, 2) of frame pairs (i, j), from (0, 0) to
    (Fa - 1, Fb - 1), of sequences ``a`` (Fa, D) and ``b`` (Fb, D).

    The distance is the cumulative Euclidean frame distance along the path (diagonal steps
    counted twice) divided by Fa + Fb, so a constant frame distance c gives c.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or not len(a) or not len(b):
        raise ValueError(f"need (Fa, D) and (Fb, D) sequences; got {a.shape} and {b.shape}")
    d = np.sqrt(np.maximum(((a * a).sum(1)[:, None] + (b * b).sum(1)[None, :]
                            - 2.0 * a @ b.T), 0.0))
    fa, fb = d.shape
    g = np.full((fa, fb), np.inf)
    g[0] = 2 * d[0, 0] + np.concatenate([[0.0], np.cumsum(d[0, 1:])])
    for i in range(1, fa):
        diag = np.concatenate([[np.inf], g[i - 1, :-1] + 2 * d[i, 1:]])
        up = g[i - 1] + d[i]
        row = np.minimum(diag, up)
        # the horizontal move g(i, j-1) + d(i, j) is a running minimum along the row
        row[0] = up[0]
        for_scan = row - np.concatenate([[0.0], np.cumsum(d[i, 1:])])
        best = np.minimum.accumulate(for_scan)
        g[i] = best + np.concatenate([[0.0], np.cumsum(d[i, 1:])])
    path = [(fa - 1, fb - 1)]
    i, j = fa - 1, fb - 1
    while i > 0 or j > 0:
        if i == 0:
            j -= 1
        elif j == 0:
            i -= 1
        else:
            moves = (g[i - 1, j - 1] + 2 * d[i, j], g[i - 1, j] + d[i, j], g[i, j - 1] + d[i, j])
            k = int(np.argmin(moves))
            i, j = (i - 1, j - 1) if k == 0 else (i - 1, j) if k == 1 else (i, j - 1)
        path.append((i, j))
    return float(g[-1, -1] / (fa + fb)), np.array(path[::-1], dtype=np.int64)


def warp_to(path: np.ndarray, n_frames: int) -> np.ndarray:
    """For each frame i of the first sequence (``n_frames`` of them), the mean frame j of the
    second that the path pairs it with (n_frames,) float: a non-decreasing time map."""
    i, j = path[:, 0], path[:, 1]
    total = np.bincount(i, weights=j, minlength=n_frames)
    count = np.bincount(i, minlength=n_frames)
    return total / np.maximum(count, 1)
