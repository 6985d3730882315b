"""Classifier two-sample test (C2ST; Lopez-Paz & Oquab 2017): can a classifier tell windows of
real takes from windows of variants? Balanced accuracy near 0.5 means it cannot.

Samples are windows of ``window`` frames of the frame features (``features.frame_features``),
flattened, taken every ``stride`` frames. Overlapping windows are near copies of each other, and
windows of one take share its idiosyncrasies (speed, style), so the cross-validation splits by
GROUPS, never by window: a group is a whole sequence (take or variant) when the class has at least
two sequences; a class with a single sequence has it cut into chunks of ``chunk`` frames (only
windows lying inside one chunk are used). Whole groups are dealt to the folds (per class, shuffled
with ``seed``, round robin). In each fold the classifier is fitted on the other folds: each of two
views of a window (``window_views``: the pose view, the flattened window, and the dynamics view,
log mean squared second differences) is centred and projected on its leading ``n_components``
principal components (scores scaled to unit variance), and an L2-regularised logistic regression
with class-balanced weights is fitted to the concatenated scores (L-BFGS, SciPy). The result is
the balanced accuracy (mean of the two per-class recalls) of the pooled out-of-fold predictions.

With few groups per class the estimate is noisy (on CMU 07 walks, 4 real takes against 4 other
real takes: mean 0.49, standard deviation 0.14 over 12 random splits) and leave-groups-out
cross-validation is biased slightly below 0.5 for exchangeable groups; read values within about
0.5 +- 0.2 as "cannot tell" unless there are many groups.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import minimize


def grouped_windows(feats: Sequence[np.ndarray], window: int, stride: int,
                    chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """Windows ``(N, window, D)`` and their group ids ``(N,)`` (one per chunk)."""
    if window < 1 or stride < 1 or chunk < window:
        raise ValueError(f"need window >= 1, stride >= 1 and chunk >= window; got "
                         f"{window}, {stride}, {chunk}")
    xs, gs = [], []
    group = 0
    for f in feats:
        for c0 in range(0, len(f) - window + 1, chunk):
            c1 = min(c0 + chunk, len(f))
            starts = np.arange(c0, c1 - window + 1, stride)
            if len(starts) == 0:
                continue
            idx = starts[:, None] + np.arange(window)[None, :]
            xs.append(f[idx])
            gs.append(np.full(len(starts), group))
            group += 1
    if not xs:
        raise ValueError(f"no sequence has a window of {window} frames")
    return np.concatenate(xs), np.concatenate(gs)


def logistic_loss(w: np.ndarray, xb: np.ndarray, sign: np.ndarray, weight: np.ndarray,
                  l2: float) -> tuple[float, np.ndarray]:
    """Weighted logistic loss and gradient: sum_n weight_n log(1 + exp(-sign_n xb_n . w))
    + l2/2 |w[:-1]|^2 (the bias, last, is not penalised)."""
    z = sign * (xb @ w)
    nll = np.logaddexp(0.0, -z)  # log(1 + exp(-z)), stable
    s = np.exp(-np.logaddexp(0.0, z))  # sigmoid(-z), the derivative's magnitude
    grad = -(xb * (weight * s * sign)[:, None]).sum(axis=0)
    grad[:-1] += l2 * w[:-1]
    return float(weight @ nll) + 0.5 * l2 * float(w[:-1] @ w[:-1]), grad


def _logistic_fit(x: np.ndarray, y: np.ndarray, weight: np.ndarray, l2: float) -> np.ndarray:
    """Weights ``(D + 1,)`` (bias last) minimising ``logistic_loss`` by L-BFGS."""
    xb = np.concatenate([x, np.ones((len(x), 1))], axis=1)
    sign = 2.0 * y - 1.0
    res = minimize(logistic_loss, np.zeros(xb.shape[1]), args=(xb, sign, weight, l2), jac=True,
                   method="L-BFGS-B", options={"maxiter": 500})
    return res.x


def _principal_directions(a: np.ndarray, k: int, n_iter: int = 4) -> np.ndarray:
    """The k leading principal directions ``(k, D)`` of centred rows ``a (N, D)``.

    Randomised subspace iteration (Halko, Martinsson & Tropp 2011) with a fixed seed: a range of
    k + 8 random directions refined by ``n_iter`` power iterations, then an exact SVD inside it.
    Only matrix products of (N, D) by (D, k + 8), so it stays cheap for wide windows; the
    classifier only needs the leading subspace approximately.
    """
    n, d = a.shape
    m = min(k + 8, n, d)
    q = np.random.default_rng(0).normal(size=(d, m))
    q, _ = np.linalg.qr(a @ q)
    for _ in range(n_iter):
        z, _ = np.linalg.qr(a.T @ q)
        q, _ = np.linalg.qr(a @ z)
    _, _, vt = np.linalg.svd(q.T @ a, full_matrices=False)
    return vt[:k]


def window_views(w: np.ndarray) -> list[np.ndarray]:
    """The two views of windows ``(N, L, D)`` the classifier sees: the pose view (the flattened
    window, ``(N, L D)``) and the dynamics view ``(N, D)``, the log mean squared second difference
    of each feature over the window. A linear classifier cannot see zero-mean jitter in the pose
    view (it averages out); the dynamics view shows it as a shift."""
    n = len(w)
    if w.shape[1] >= 3:
        acc = np.mean(np.diff(w, n=2, axis=1) ** 2, axis=1)
    else:
        acc = np.zeros((n, w.shape[2]))
    return [w.reshape(n, -1), np.log(acc + _ACC_EPS)]


#: Floor added to the squared second differences (6D units per frame^2) before the log, so that
#: constant DOFs (fingers, eyes) give one constant value instead of amplified rounding noise.
_ACC_EPS = 1e-6


def _project(xtr: np.ndarray, xte: np.ndarray, n_components: int) -> tuple[np.ndarray, ...]:
    # centred, not standardised: the features share units (6D entries, m/s), and standardising
    # would blow near-constant DOFs (fingers, eyes) up into unit-variance noise that swamps PCA
    mu = xtr.mean(axis=0)
    a = xtr - mu
    b = xte - mu
    k = max(1, min(n_components, a.shape[0] - 1, a.shape[1]))
    vt = _principal_directions(a, k)
    pa = a @ vt.T
    pb = b @ vt.T
    # principal component scores scaled to unit variance, so l2 acts evenly on them
    scale = pa.std(axis=0)
    scale = np.where(scale > 1e-12, scale, 1.0)
    return pa / scale, pb / scale


def _fit_predict(xtr: list[np.ndarray], ytr: np.ndarray, xte: list[np.ndarray],
                 n_components: int, l2: float) -> np.ndarray:
    proj = [_project(a, b, n_components) for a, b in zip(xtr, xte, strict=True)]
    pa = np.concatenate([p[0] for p in proj], axis=1)
    pb = np.concatenate([p[1] for p in proj], axis=1)
    n1 = max(int(ytr.sum()), 1)
    n0 = max(int(len(ytr) - ytr.sum()), 1)
    weight = np.where(ytr == 1, 0.5 / n1, 0.5 / n0)
    w = _logistic_fit(pa, ytr, weight, l2 / len(ytr))
    return (pb @ w[:-1] + w[-1] > 0).astype(np.int64)


def c2st_accuracy(real: Sequence[np.ndarray], fake: Sequence[np.ndarray], window: int,
                  stride: int = 3, chunk: int | None = None, n_folds: int = 5,
                  n_components: int = 8, l2: float = 10.0, seed: int = 0,
                  n_repeats: int = 3) -> float:
    """Balanced out-of-fold accuracy of telling ``real`` windows from ``fake`` ones.

    Args:
        real, fake: per-sequence frame features ``(F_s, D)``.
        window: window length in frames; stride: frames between window starts.
        chunk: group length in frames; None: whole sequences, or 2 windows for a class that has
            a single sequence. n_folds: at most this many folds.
        n_components: principal components kept; l2: ridge strength (per sample);
        seed: shuffles the groups into folds; n_repeats: the cross-validation is repeated with
            this many fold assignments and the accuracies averaged (less fold-assignment noise).
    """
    real, fake = list(real), list(fake)
    if n_repeats < 1:
        raise ValueError(f"n_repeats must be >= 1; got {n_repeats}")

    def windows(feats: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        if chunk is None and len(feats) >= 2:
            return grouped_windows(feats, window, stride, max(len(f) for f in feats))
        return grouped_windows(feats, window, stride, 2 * window if chunk is None else chunk)

    xr, gr = windows(real)
    xf, gf = windows(fake)
    k = min(n_folds, len(np.unique(gr)), len(np.unique(gf)))
    if k < 2:
        raise ValueError("the classifier test needs at least two chunks of each class; "
                         "use longer sequences or a shorter chunk")
    views = window_views(np.concatenate([xr, xf]))
    y = np.concatenate([np.zeros(len(xr), dtype=np.int64), np.ones(len(xf), dtype=np.int64)])
    accs = []
    for r in range(n_repeats):
        rng = np.random.default_rng([seed, r])
        fold = np.concatenate([_deal(g, k, rng) for g in (gr, gf)])
        pred = np.empty_like(y)
        for i in range(k):
            te = fold == i
            pred[te] = _fit_predict([v[~te] for v in views], y[~te], [v[te] for v in views],
                                    n_components, l2)
        accs.append(0.5 * (np.mean(pred[y == 0] == 0) + np.mean(pred[y == 1] == 1)))
    return float(np.mean(accs))


def _deal(groups: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """Fold index per sample: the distinct groups shuffled and dealt round robin to k folds."""
    ids = np.unique(groups)
    fold_of = np.empty(len(ids), dtype=np.int64)
    fold_of[rng.permutation(len(ids))] = np.arange(len(ids)) % k
    return fold_of[np.searchsorted(ids, groups)]
