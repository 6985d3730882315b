"""Batched SLFM prediction from flat arrays (NumPy only).

A trained ``varimo.trainer.SLFM`` (exact or sparse) exports ``to_arrays()``; this module predicts
from them for many queries at once, without SciPy and without the training data. Both kinds share
one form (paper Section 5, the SLFM f = W u), with x standardised as (x - x_mean) / x_scale:

    h_l(x)  = k_l(x, Z_l)  (M,) per latent, k_l squared exponential ARD, unit variance
    a_l     = R_l h_l       whitened kernel row (sparse: R_l = chol(K_l(Z_l, Z_l))^-1; exact: I)
    mean(x) = y_mean + y_scale * sum_l W[:, l] (a_l . mw_l)
    V_l     = B_l a_l       (K,) per latent
    cov(x)  = diag(y_scale) W (I - s_K diag_l |a_l|^2 + s_V V V^T) W^T diag(y_scale)  [+ noise]

Sparse (Titsias): s_K = 1, s_V = +1 (the Nystrom term K_qu K_uu^-1 K_uq and the A^-1 term).
Exact: Z_l = X, s_K = 0, s_V = -1, B_l = chol(K_yy)^-1 (W[:, l] kron I_N). Everything that does not
depend on the query was computed at training time, so a query costs O(L M D) for the kernel rows
and O(L M^2 + L K M) = O((L M)^2) for the covariance (K = L M sparse, P N exact). The factors are
stored as triangular inverses rather than as one explicit K^-1 - A^-1, which would lose about
cond(K_uu) * 1e-16 of the covariance to cancellation.

All arithmetic is float64; arrays stored as float32 are promoted on load. Float32 storage rounds
every factor to ~6e-8 relative, and the kernel weights (R, mw) grow with the conditioning of
K_uu, so the error grows with it: measured on a 3-output model of 700 rows, M = 10 inducing inputs
per latent (max |R| ~ 6e4) moved the mean by 3e-4 of the output scale and the variances by 6%,
but M = 25 (max |R| ~ 2e7, K_uu jittered) moved the mean by 1.6e-2 and the variances by 150%.
To first order the error is the roundoff times the componentwise size of the factors a prediction
is computed from (|R| |h| against |R h|); tests/runtime/test_predictor.py computes that bound
and checks it on a model with cond(K_uu) = 805 (variances within 6e-5). Keep float64 unless the
model is small and well conditioned.

Shapes: N queries, D inputs, P outputs, L latents, M inducing inputs per latent.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

__all__ = ["FORMAT", "SLFMPredictor"]

FORMAT = "varimo.slfm/1"
_REQUIRED = ("W", "lengthscales", "noise", "Z", "R", "B", "mw", "s_K", "s_V", "x_mean",
             "x_scale", "y_mean", "y_scale")


@dataclass(frozen=True)
class SLFMPredictor:
    """Predictive distribution of an SLFM; build it with ``from_arrays``.

    Attributes (float64): W (P, L), lengthscales (L, D) and noise (P,) in standardised units,
    Z (L, M, D), R (L, M, M), B (L, K, M), mw (L, M), s_K and s_V (0-d), x_mean/x_scale (D,),
    y_mean/y_scale (P,).
    """

    W: np.ndarray
    lengthscales: np.ndarray
    noise: np.ndarray
    Z: np.ndarray
    R: np.ndarray
    B: np.ndarray
    mw: np.ndarray
    s_K: np.ndarray
    s_V: np.ndarray
    x_mean: np.ndarray
    x_scale: np.ndarray
    y_mean: np.ndarray
    y_scale: np.ndarray

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray]) -> SLFMPredictor:
        """Check shapes of the exported arrays (e.g. a loaded ``.npz``) and promote to float64."""
        missing = [k for k in _REQUIRED if k not in d]
        if missing:
            raise ValueError(f"SLFM arrays lack {missing}; expected the keys {list(_REQUIRED)}")
        if "format" in d and str(np.asarray(d["format"])) != FORMAT:
            raise ValueError(f"SLFM arrays have format {str(np.asarray(d['format']))!r}; "
                             f"this runtime reads {FORMAT!r}")
        a = {k: np.array(d[k], dtype=np.float64) for k in _REQUIRED}
        P, L = a["W"].shape
        if a["Z"].ndim != 3 or a["B"].ndim != 3:
            raise ValueError(f"SLFM arrays Z and B must be 3-D; got {a['Z'].shape} and "
                             f"{a['B'].shape}")
        M, D = a["Z"].shape[1:]
        Kd = a["B"].shape[1]
        expect = {"lengthscales": (L, D), "noise": (P,), "Z": (L, M, D), "R": (L, M, M),
                  "B": (L, Kd, M), "mw": (L, M), "s_K": (), "s_V": (), "x_mean": (D,),
                  "x_scale": (D,), "y_mean": (P,), "y_scale": (P,)}
        for k, shp in expect.items():
            if a[k].shape != shp:
                raise ValueError(f"SLFM array {k!r} has shape {a[k].shape}; with W {a['W'].shape}"
                                 f" and Z {a['Z'].shape} it must be {shp}")
        for k, v in a.items():
            if not np.all(np.isfinite(v)):
                raise ValueError(f"SLFM array {k!r} has NaN or infinite entries")
        return cls(**a)

    @property
    def n_inputs(self) -> int:
        return self.Z.shape[2]

    @property
    def n_outputs(self) -> int:
        return self.W.shape[0]

    def _kernel_rows(self, Xq: np.ndarray) -> np.ndarray:
        """h[l, n, :] = k_l(x_n, Z_l), shape (L, N, M)."""
        xs = (Xq - self.x_mean) / self.x_scale
        A = xs[None, :, :] / self.lengthscales[:, None, :]  # (L, N, D)
        B = self.Z / self.lengthscales[:, None, :]  # (L, M, D)
        d2 = ((A * A).sum(-1)[:, :, None] + (B * B).sum(-1)[:, None, :]
              - 2.0 * (A @ B.transpose(0, 2, 1)))
        return np.exp(-0.5 * np.maximum(d2, 0.0))

    def predict(self, Xq: np.ndarray, include_noise: bool = True, chunk: int = 128
                ) -> tuple[np.ndarray, np.ndarray]:
        """Mean (N, P) and covariance across outputs (N, P, P) for the queries Xq (N, D).

        ``include_noise`` adds the per-output observation noise (the distribution of y rather
        than of f). Queries are processed in blocks of ``chunk`` rows (vectorised within a
        block; blocks keep the (chunk, L, K) intermediate in cache).
        """
        Xq = np.asarray(Xq, dtype=np.float64)
        if Xq.ndim != 2 or Xq.shape[1] != self.n_inputs:
            raise ValueError(f"queries must have shape (N, {self.n_inputs}); got {Xq.shape}")
        N, P = Xq.shape[0], self.n_outputs
        mean = np.empty((N, P))
        cov = np.empty((N, P, P))
        for s in range(0, N, max(int(chunk), 1)):
            mean[s:s + chunk], cov[s:s + chunk] = self._predict_block(Xq[s:s + chunk])
        if include_noise:
            idx = np.arange(P)
            cov[:, idx, idx] += self.noise * self.y_scale ** 2
        return mean, cov

    def _predict_block(self, Xq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        L = self.W.shape[1]
        H = self._kernel_rows(Xq)  # (L, N, M)
        A = H @ self.R.transpose(0, 2, 1)  # (L, N, M) whitened rows a_l = R_l h_l
        g = np.einsum("lnm,lm->nl", A, self.mw)
        mean = self.y_mean + (g @ self.W.T) * self.y_scale
        V = (A @ self.B.transpose(0, 2, 1)).transpose(1, 0, 2)  # (N, L, K): V_l = B_l a_l
        Gam = float(self.s_V) * (V @ V.transpose(0, 2, 1))  # (N, L, L)
        idx = np.arange(L)
        Gam[:, idx, idx] -= float(self.s_K) * np.einsum("lnm,lnm->nl", A, A)
        inner = np.eye(L) + Gam
        Ws = self.W * self.y_scale[:, None]
        cov = np.einsum("pl,nlk,rk->npr", Ws, inner, Ws)
        return mean, 0.5 * (cov + cov.transpose(0, 2, 1))

    def sample(self, Xq: np.ndarray, rng: np.random.Generator | int | None = None,
               include_noise: bool = True) -> np.ndarray:
        """One draw per query from its predictive distribution (N, P); rows are independent.

        Uses a batched eigendecomposition with negative round-off eigenvalues clipped to zero, so a
        near-singular covariance still samples.
        """
        rng = np.random.default_rng(rng)
        mean, cov = self.predict(Xq, include_noise=include_noise)
        w, V = np.linalg.eigh(cov)
        z = rng.standard_normal(mean.shape) * np.sqrt(np.maximum(w, 0.0))
        return mean + np.einsum("npk,nk->np", V, z)
