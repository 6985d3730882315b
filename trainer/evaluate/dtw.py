"""Dynamic time warping between feature sequences, by anti-diagonals in NumPy.

Symmetric DTW (Sakoe & Chiba 1978): with frame distances d(i, j),

    g(0, 0) = 2 d(0, 0)
    g(i, j) = min(g(i-1, j) + d(i, j), g(i, j-1) + d(i, j), g(i-1, j-1) + 2 d(i, j))
    DTW(a, b) = g(Fa - 1, Fb - 1) / (Fa + Fb)

so a constant frame distance c gives DTW = c and identical sequences give 0: the value is a mean
frame distance along the best alignment, comparable with the window distances of
``features.window_distances``. The path is constrained to a Sakoe-Chiba band around the diagonal of
the (Fa, Fb) grid: cell (i, j) is allowed when |i / (Fa - 1) - j / (Fb - 1)| <= ``band``
(a fraction of the sequence, 1 = unconstrained). The recursion runs over anti-diagonals
k = i + j, each a vector operation, and is batched over pairs of sequences of equal shapes.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .features import frame_distances


def _band_mask(fa: int, fb: int, band: float) -> np.ndarray:
    ia = np.arange(fa)[:, None] / max(fa - 1, 1)
    ib = np.arange(fb)[None, :] / max(fb - 1, 1)
    # half a cell of slack so that the diagonal itself stays connected for any shape
    slack = 0.5 / max(fa - 1, 1) + 0.5 / max(fb - 1, 1)
    return np.abs(ia - ib) <= band + slack


def dtw_batch(d: np.ndarray, band: float = 0.2) -> np.ndarray:
    """Normalised symmetric DTW ``(P,)`` for frame distance matrices ``d (P, Fa, Fb)``."""
    d = np.asarray(d, dtype=float)
    if d.ndim != 3 or d.shape[1] < 1 or d.shape[2] < 1:
        raise ValueError(f"frame distances must be (P, Fa, Fb) with Fa, Fb >= 1; got {d.shape}")
    if not 0.0 < band <= 1.0:
        raise ValueError(f"band must be in (0, 1]; got {band}")
    p, fa, fb = d.shape
    d = np.where(_band_mask(fa, fb, band)[None], d, np.inf)
    # g stored by anti-diagonal k, indexed by i (row); j = k - i
    inf = np.inf
    g_km2 = np.full((p, fa), inf)  # anti-diagonal k - 2
    g_km1 = np.full((p, fa), inf)  # anti-diagonal k - 1
    g_km1[:, 0] = 2.0 * d[:, 0, 0]
    rows = np.arange(fa)
    for k in range(1, fa + fb - 1):
        i = rows[max(0, k - fb + 1):min(fa, k + 1)]
        j = k - i
        dk = d[:, i, j]
        g = np.full((p, fa), inf)
        # from (i - 1, j): anti-diagonal k - 1 at row i - 1
        up = np.where(i >= 1, g_km1[:, np.maximum(i - 1, 0)], inf)
        # from (i, j - 1): anti-diagonal k - 1 at row i (valid when j >= 1)
        left = np.where(j >= 1, g_km1[:, i], inf)
        # from (i - 1, j - 1): anti-diagonal k - 2 at row i - 1
        diag = np.where((i >= 1) & (j >= 1), g_km2[:, np.maximum(i - 1, 0)], inf)
        g[:, i] = np.minimum(np.minimum(up, left) + dk, diag + 2.0 * dk)
        g_km2, g_km1 = g_km1, g
    out = g_km1[:, fa - 1]  # the last anti-diagonal holds the single cell (Fa - 1, Fb - 1)
    return out / (fa + fb)


def dtw(a: np.ndarray, b: np.ndarray, band: float = 0.2) -> float:
    """Normalised symmetric DTW between feature sequences ``a (Fa, D)`` and ``b (Fb, D)``."""
    return float(dtw_batch(frame_distances(a, b)[None], band)[0])


def dtw_many(pairs: Sequence[tuple[np.ndarray, np.ndarray]], band: float = 0.2,
             batch: int = 256) -> np.ndarray:
    """DTW for many pairs ``(P,)``, batching up to ``batch`` pairs whose sequences have the same
    lengths (the batch's frame distances are held at once: thousands of 3-s chunk pairs would
    take gigabytes)."""
    if batch < 1:
        raise ValueError(f"batch must be >= 1; got {batch}")
    out = np.empty(len(pairs))
    groups: dict[tuple[int, int], list[int]] = {}
    for n, (a, b) in enumerate(pairs):
        groups.setdefault((len(a), len(b)), []).append(n)
    for same in groups.values():
        for k in range(0, len(same), batch):
            idx = same[k:k + batch]
            d = np.stack([frame_distances(pairs[n][0], pairs[n][1]) for n in idx])
            out[idx] = dtw_batch(d, band)
    return out


def pairwise_dtw(variants: Sequence[np.ndarray], band: float = 0.2) -> float:
    """Mean DTW over all unordered pairs of variants (nan with fewer than two)."""
    v = list(variants)
    pairs = [(v[a], v[b]) for a in range(len(v)) for b in range(a + 1, len(v))]
    if not pairs:
        return float("nan")
    return float(np.mean(dtw_many(pairs, band)))


def feature_chunks(feats: np.ndarray, length: int, hop: int | None = None) -> list[np.ndarray]:
    """Pieces ``(L, D)`` of a feature sequence ``(F, D)``: ``length`` frames every ``hop``
    (default ``length``: consecutive); none when the sequence is shorter than one."""
    hop = length if hop is None else hop
    if length < 1 or hop < 1:
        raise ValueError(f"need length >= 1 and hop >= 1; got {length}, {hop}")
    return [feats[k:k + length] for k in range(0, len(feats) - length + 1, hop)]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Frame distances ``(A, B, L, L')`` between every chunk of ``a (A, L, D)`` and every chunk of
    ``b (B, L', D)``, in one matrix product."""
    (na, la, d), (nb, lb, _) = a.shape, b.shape
    dist = frame_distances(a.reshape(na * la, d), b.reshape(nb * lb, d))
    return dist.reshape(na, la, nb, lb).transpose(0, 2, 1, 3)


def pairwise_chunk_dtw(chunked: Sequence[Sequence[np.ndarray]], band: float = 0.2) -> float:
    """Mean DTW between chunks of DIFFERENT sequences at the same position (chunk k of one
    against chunk k of another), over all pairs of sequences and positions; ``chunked`` holds
    each sequence's chunks (equal lengths). NaN with fewer than two sequences."""
    values = []
    for k in range(max((len(c) for c in chunked), default=0)):
        here = np.stack([c[k] for c in chunked if len(c) > k])
        a, b = np.triu_indices(len(here), 1)
        if len(a):
            values.append(dtw_batch(_cross(here, here)[a, b], band))
    return float(np.mean(np.concatenate(values))) if values else float("nan")


def nearest_chunk_dtw(bank: Sequence[np.ndarray], queries: Sequence[np.ndarray],
                      band: float = 0.2, batch: int = 512) -> np.ndarray:
    """Per query chunk ``(Q,)`` the DTW to its nearest chunk of the ``bank`` (equal lengths),
    about ``batch`` chunk pairs at a time."""
    stacked = np.stack(list(bank))
    step = max(1, batch // len(stacked))
    out = []
    for k in range(0, len(queries), step):
        q = np.stack(list(queries[k:k + step]))
        d = _cross(q, stacked)
        out.append(dtw_batch(d.reshape(-1, *d.shape[2:]), band).reshape(len(q), -1).min(1))
    return np.concatenate(out) if out else np.zeros(0)


def nearest_take_dtw(train: Sequence[np.ndarray], variants: Sequence[np.ndarray],
                     band: float = 0.2) -> np.ndarray:
    """Per variant ``(V,)`` the DTW to its nearest training take (the whole take, end to end)."""
    t, v = list(train), list(variants)
    pairs = [(v[a], t[b]) for a in range(len(v)) for b in range(len(t))]
    return dtw_many(pairs, band).reshape(len(v), len(t)).min(axis=1)
