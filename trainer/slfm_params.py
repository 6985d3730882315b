"""Parameter vector, bounds and starting points of the SLFM hyperparameter search.

The optimiser sees theta = [log ell (L D), free entries of W, log noise (P), Z (L M D) if the
inducing inputs are optimised]. Bounds keep the problem well posed: log noise_p >= log(noise_floor)
(a noise that collapses to ~0 on nearly collinear outputs makes the model overconfident) and
length scales stay within [1e-3, 1e4] standardised units. Everything here is in the estimator's
standardised units (X and Y with zero mean and unit variance per column).

Shapes: W (P, L), ell (L, D), noise (P,), Z (L, M, D).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["Start", "ParamLayout", "initial_values", "random_start"]

LOG_ELL_BOUNDS = (float(np.log(1e-3)), float(np.log(1e4)))
LOG_NOISE_MAX = float(np.log(10.0))
_MIN_W = 1e-3  # a W column that starts at 0 never moves (its gradient is proportional to it)


class Start(NamedTuple):
    W: np.ndarray
    ell: np.ndarray
    noise: np.ndarray


class ParamLayout:
    """Packs (W, ell, noise[, Z]) into the optimiser's vector and back."""

    def __init__(self, P: int, L: int, D: int, independent: bool, M: int, noise_floor: float):
        self.P, self.L, self.D, self.M = P, L, D, M
        self.mask = np.eye(P, dtype=bool) if independent else np.ones((P, L), dtype=bool)
        self.n_w = int(self.mask.sum())
        self.floor = noise_floor

    @property
    def size(self) -> int:
        return self.L * self.D + self.n_w + self.P + self.L * self.M * self.D

    def pack(self, W: np.ndarray, ell: np.ndarray, noise: np.ndarray,
             Z: np.ndarray | None) -> np.ndarray:
        parts = [np.log(ell).ravel(), W[self.mask], np.log(noise)]
        if self.M:
            parts.append(np.asarray(Z).ravel())
        return np.concatenate(parts)

    def unpack(self, theta: np.ndarray, Z0: np.ndarray | None):
        i = self.L * self.D
        ell = np.exp(theta[:i]).reshape(self.L, self.D)
        W = np.zeros((self.P, self.L))
        W[self.mask] = theta[i:i + self.n_w]
        i += self.n_w
        noise = np.exp(theta[i:i + self.P])
        i += self.P
        Z = theta[i:].reshape(self.L, self.M, self.D) if self.M else Z0
        return W, ell, noise, Z

    def pack_grad(self, dW: np.ndarray, dlog_ell: np.ndarray, dlog_noise: np.ndarray,
                  dZ: np.ndarray | None) -> np.ndarray:
        parts = [dlog_ell.ravel(), dW[self.mask], dlog_noise]
        if self.M:
            parts.append(np.asarray(dZ).ravel())
        return np.concatenate(parts)

    def bounds(self) -> list[tuple[float | None, float | None]]:
        lo = float(np.log(self.floor))
        return ([LOG_ELL_BOUNDS] * (self.L * self.D) + [(None, None)] * self.n_w
                + [(lo, LOG_NOISE_MAX)] * self.P + [(None, None)] * (self.L * self.M * self.D))


def initial_values(Xs: np.ndarray, Ys: np.ndarray, L: int, independent: bool,
                   noise_floor: float) -> Start:
    """Deterministic start: W from a PCA of Y (W W^T = 90% of the output covariance), noise 10%
    of each output's variance, every length scale sqrt(D) times the input's spread (1 after
    standardisation) so that typical scaled distances are O(1)."""
    N, P = Ys.shape
    D = Xs.shape[1]
    spread = np.maximum(Xs.std(0), 1e-3)
    ell = np.tile(spread * np.sqrt(D), (L, 1))
    cov = Ys.T @ Ys / N
    var = np.diag(cov).copy()
    if independent:
        W = np.diag(np.maximum(np.sqrt(0.9 * var), _MIN_W))
    else:
        vals, vecs = np.linalg.eigh(cov)
        order = np.argsort(vals)[::-1]
        vals, vecs = np.maximum(vals[order], 0.0), vecs[:, order]
        W = np.zeros((P, L))
        k = min(L, P)
        W[:, :k] = vecs[:, :k] * np.maximum(np.sqrt(0.9 * vals[:k]), _MIN_W)
        for l in range(k, L):  # more latents than outputs: small distinct columns
            W[l % P, l] = 0.1
    noise = np.clip(0.1 * var, 10.0 * noise_floor, None)
    noise = np.where(var > 0, noise, 10.0 * noise_floor)
    return Start(W, ell, noise)


def random_start(init: Start, rng: np.random.Generator, noise_floor: float) -> Start:
    """A random restart around ``init``: W scaled and perturbed, log length scales jittered by
    N(0, 0.7^2), noise log-uniform in [max(10 floor, 1e-4), 0.5]."""
    W = init.W * np.exp(0.3 * rng.standard_normal(init.W.shape))
    W = W + 0.2 * rng.standard_normal(W.shape) * np.sqrt(np.mean(init.W ** 2) + 1e-12)
    ell = init.ell * np.exp(0.7 * rng.standard_normal(init.ell.shape))
    ell = np.clip(ell, 2e-3, 5e3)
    lo = np.log(max(10.0 * noise_floor, 1e-4))
    noise = np.exp(rng.uniform(lo, np.log(0.5), size=init.noise.shape))
    return Start(W, ell, noise)
