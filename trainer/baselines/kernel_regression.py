"""Nadaraya-Watson kernel regression with a kernel-weighted Gaussian predictive (the conditional
model of Lau, Bar-Joseph & Kuffner 2009), and its leave-one-take-out cross-validation.

For a query x the k training rows nearest to it (Euclidean distance of standardised inputs, divided
by sqrt(D) so a width means the same for any input size) get Gaussian kernel weights

    w_i = exp(-(d_i^2 - d_min^2) / (2 h^2)) / sum_j (...),     i in the k nearest rows,

(subtracting the nearest distance d_min changes nothing after normalisation and keeps a narrow
kernel from underflowing to 0/0: as h -> 0 the model becomes the nearest neighbour). The
predictive distribution of the target is the weighted Gaussian

    mean m(x) = sum_i w_i y_i,
    cov  C(x) = sum_i w_i (y_i - m)(y_i - m)^T + r diag(var(Y)),

where the ridge r (a fraction of each target's variance over all training rows) keeps C positive
definite when the weight sits on one row or the neighbours agree.

``cross_validate`` scores a grid of (h, k, r) by the mean negative log predictive density of every
row predicted from the rows of the OTHER takes only (leave one take out) and keeps the best.

Letters: N training rows, Q queries, D inputs, P outputs, K neighbours.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Default grids of the cross-validation (widths are RMS standardised distances per input).
WIDTHS = (0.03, 0.06, 0.12, 0.25, 0.5, 1.0)
NEIGHBOURS = (4, 8, 16, 32, 64)
RIDGES = (1e-4, 1e-3, 1e-2, 1e-1)

_CHUNK = 1024  # query rows per distance block (bounds memory at Q x N doubles per block)


def _standardiser(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (D,) and scale (D,) that map inputs to unit spread, divided by sqrt(D)."""
    mu = x.mean(axis=0)
    sd = x.std(axis=0)
    sd = np.where(sd > 1e-12, sd, 1.0)  # constant inputs carry no distance
    return mu, sd * np.sqrt(max(x.shape[1], 1))


def _sq_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared distances (Q, N) between rows of a (Q, D) and b (N, D)."""
    d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
    return np.maximum(d2, 0.0)


def _nearest(d2: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices (Q, K) of the k smallest entries of each row of d2, sorted, and their values."""
    k = min(k, d2.shape[1])
    idx = np.argpartition(d2, k - 1, axis=1)[:, :k] if k < d2.shape[1] else np.tile(
        np.arange(d2.shape[1]), (d2.shape[0], 1))
    vals = np.take_along_axis(d2, idx, axis=1)
    order = np.argsort(vals, axis=1, kind="stable")
    return np.take_along_axis(idx, order, axis=1), np.take_along_axis(vals, order, axis=1)


def weighted_gaussian(d2: np.ndarray, yk: np.ndarray, width: float, ridge_diag: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Kernel-weighted mean (Q, P) and covariance (Q, P, P) from the neighbours' squared
    distances d2 (Q, K) (ascending) and targets yk (Q, K, P)."""
    w = np.exp(-(d2 - d2[:, :1]) / (2.0 * width * width))
    w /= w.sum(axis=1, keepdims=True)
    mean = (w[:, None, :] @ yk)[:, 0]
    r = yk - mean[:, None, :]
    cov = (r * w[:, :, None]).transpose(0, 2, 1) @ r
    cov += np.diag(ridge_diag)[None]
    return mean, cov


def gaussian_nlpd(y: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Negative log density (Q,) of rows y (Q, P) under N(mean (Q, P), cov (Q, P, P))."""
    chol = np.linalg.cholesky(cov)
    z = np.linalg.solve(chol, (y - mean)[..., None])[..., 0]
    logdet = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(1)
    return 0.5 * ((z * z).sum(1) + logdet + y.shape[1] * np.log(2.0 * np.pi))


@dataclass
class KernelRegression:
    """Nadaraya-Watson regression over the ``neighbours`` nearest rows (see the module text).

    Attributes after ``fit``: x (N, D) standardised inputs, y (N, P) targets, and the
    cross-validation table ``cv`` ({(h, k, r): mean NLPD}) when ``cross_validate`` chose them.
    """

    width: float = 0.25
    neighbours: int = 16
    ridge: float = 1e-3
    cv: dict[tuple[float, int, float], float] = field(default_factory=dict)

    def fit(self, x: np.ndarray, y: np.ndarray) -> KernelRegression:
        """Store rows x (N, D) and targets y (N, P)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if x.ndim != 2 or y.ndim != 2 or len(x) != len(y) or len(x) < 1:
            raise ValueError(f"need rows x (N, D) and targets y (N, P) with N >= 1; got "
                             f"{x.shape} and {y.shape}")
        if not (self.width > 0 and self.neighbours >= 1 and self.ridge > 0):
            raise ValueError(f"width and ridge must be positive and neighbours >= 1; got "
                             f"{self.width}, {self.neighbours}, {self.ridge}")
        self.mu_, self.scale_ = _standardiser(x)
        self.x_ = (x - self.mu_) / self.scale_
        self.y_ = y
        self.ridge_diag_ = self.ridge * np.maximum(y.var(axis=0), 1e-12)
        return self

    @property
    def n_rows(self) -> int:
        return int(self.x_.shape[0])

    def predict(self, xq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predictive mean (Q, P) and covariance (Q, P, P) at queries xq (Q, D)."""
        q = (np.atleast_2d(np.asarray(xq, dtype=float)) - self.mu_) / self.scale_
        means, covs = [], []
        for s in range(0, len(q), _CHUNK):
            idx, d2 = _nearest(_sq_dist(q[s:s + _CHUNK], self.x_), self.neighbours)
            m, c = weighted_gaussian(d2, self.y_[idx], self.width, self.ridge_diag_)
            means.append(m)
            covs.append(c)
        return np.concatenate(means), np.concatenate(covs)

    def nlpd(self, xq: np.ndarray, yq: np.ndarray) -> float:
        """Mean negative log predictive density (nats per row, joint over the P outputs)."""
        mean, cov = self.predict(xq)
        return float(np.mean(gaussian_nlpd(np.asarray(yq, dtype=float), mean, cov)))


def cross_validate(x: np.ndarray, y: np.ndarray, groups: np.ndarray,
                   widths: tuple[float, ...] = WIDTHS, neighbours: tuple[int, ...] = NEIGHBOURS,
                   ridges: tuple[float, ...] = RIDGES) -> KernelRegression:
    """Leave-one-group-out choice of (width, neighbours, ridge); returns the fitted regression.

    Args:
        x: rows (N, D); y: targets (N, P); groups: (N,) take of each row (at least two takes).

    Every row is predicted from the rows of the other takes only (the standardisation uses all
    rows, which only fixes the units of the distance). The score is the mean NLPD over all rows.
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    groups = np.asarray(groups)
    if len(np.unique(groups)) < 2:
        raise ValueError("leave-one-take-out cross-validation needs rows of at least two takes")
    if not widths or not neighbours or not ridges:
        raise ValueError("the cross-validation grids must not be empty")
    mu, scale = _standardiser(x)
    xs = (x - mu) / scale
    k_max = min(max(neighbours), int(np.min([np.sum(groups != g) for g in np.unique(groups)])))
    var = np.maximum(y.var(axis=0), 1e-12)
    scores = {(h, k, r): 0.0 for h in widths for k in neighbours for r in ridges}
    for s in range(0, len(xs), _CHUNK):
        d2 = _sq_dist(xs[s:s + _CHUNK], xs)
        d2[groups[s:s + _CHUNK, None] == groups[None, :]] = np.inf  # leave the take out
        idx, dk = _nearest(d2, k_max)
        yq = y[s:s + _CHUNK]
        for k in neighbours:
            kk = min(k, k_max)
            yk = y[idx[:, :kk]]
            for h in widths:
                m, c = weighted_gaussian(dk[:, :kk], yk, h, np.zeros_like(var))
                for r in ridges:
                    scores[(h, k, r)] += float(gaussian_nlpd(yq, m, c + np.diag(r * var)).sum())
    scores = {key: v / len(xs) for key, v in scores.items()}
    best = min(scores, key=lambda key: (scores[key], key))
    reg = KernelRegression(width=best[0], neighbours=best[1], ridge=best[2], cv=scores)
    return reg.fit(x, y)
