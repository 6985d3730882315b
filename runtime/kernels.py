"""Kernel maths of one bucket: the SLFM predictive distribution and the draw from it.

``predict`` gives the mean and covariance of every unit of a bucket (``buckets.py``) for all
queries at once: one gather, one kernel matmul, the whitening, the covariance (the upper
triangle of V^T V from precomputed blocks of C = B^T B, then one small product for the W
sandwich); ``draw`` is the written-out Cholesky draw (``chol_lower``); ``guard`` pulls a phase
model's residuals back (``phase_state.py``). Every product whose summation order could depend on
the number of agents is written out, so an agent's bits do not depend on its batch.

Letters: U units, nc chunks of C agents, D inputs, L latents, M inducing, P outputs.
"""

from __future__ import annotations

import numpy as np

from . import phase_state
from .buckets import Bucket

__all__ = ["chol_lower", "draw", "guard", "predict", "small_matmul", "sym_sqrt"]


def predict(b: Bucket, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (U, nc, C, P) and covariance (U, nc, C, P, P) of every unit of ``b`` for inputs
    ``x`` (U, nc, C, D) (nc chunks of C agents): ``SLFMPredictor.predict`` for all at once."""
    U, _, L, M, K, P = b.shape
    nc, c = x.shape[1:3]
    e = (x @ b.G[:, None] + b.c[:, None, None, :]).reshape(U, nc, c, L, M)
    e += ((x * x) @ b.S[:, None])[..., None]
    np.minimum(e, 0.0, out=e)
    # kernel values below e^-300 are set to 0: they change nothing measurable, but their
    # products underflow to subnormal numbers, which make the matmuls very slow
    e[e < -300.0] = -np.inf
    h = np.exp(e).transpose(0, 3, 1, 2, 4)  # (U, L, nc, C, M), rows of C strided by L M
    a = h @ b.RT[:, :, None]  # whitened rows a_l = R_l h_l
    g = np.einsum("ulncm,ulm->ulnc", a, b.mw)
    mean = b.y_mean[:, None, None, :] + np.einsum("ulnc,upl->uncp", g, b.Ws)
    # Gamma = I - s_K diag_l |a_l|^2 + s_V V^T V with V_l = B_l a_l; its upper triangle
    # (V_l . V_m = a_l^T C_lm a_m, m >= l) costs L(L+1)/2 M^2 per query instead of L^2 K M
    # for V itself (K = L M sparse).
    # C = B^T B has norm <= 1 (B is the inverse Cholesky factor of I + ...), so this loses
    # nothing to cancellation.
    gam = np.empty((U, nc, c, L, L))
    for l in range(L):
        w = (a[:, l] @ b.CT[l][:, None]).reshape(U, nc, c, L - l, M)
        gam[..., l, l:] = np.einsum("uncjm,ujncm->uncj", w, a[:, l:])
        gam[..., l + 1:, l] = gam[..., l, l + 1:]
    gam *= b.s_V[:, None]
    il = np.arange(L)
    gam[..., il, il] += 1.0 - b.s_K[:, None] * np.einsum("ulncm,ulncm->uncl", a, a)
    # cov_pr = sum_lm Ws_pl Gamma_lm Ws_rm as one (C, L^2) @ (L^2, P^2) product per chunk:
    # a three-operand einsum is far slower
    cov = (gam.reshape(U, nc, c, L * L) @ b.WW[:, None]).reshape(U, nc, c, P, P)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    ip = np.arange(P)
    cov[..., ip, ip] += b.noise[:, None, None, :]
    return mean, cov


def draw(mean: np.ndarray, cov: np.ndarray, z: np.ndarray, variation: np.ndarray,
         scale: np.ndarray | None = None) -> np.ndarray:
    """A draw elementwise over leading axes: mean + sqrt(variation) S L z with L the lower
    Cholesky factor of cov (``chol_lower``: unique, so independent of the batch)
    and S = diag(``scale``) (a phase model's innovation scale; none for the paper's model).
    mean, z, scale (..., P); cov (..., P, P); variation (...)."""
    lz = np.einsum("...pk,...k->...p", chol_lower(cov), z)
    if scale is not None:
        lz *= scale
    return mean + np.sqrt(variation)[..., None] * lz


def guard(b: Bucket, y: np.ndarray, hits: np.ndarray | None, prev: np.ndarray | None = None
          ) -> np.ndarray:
    """A phase model's residuals ``y`` (U, nc, C, P) pulled back by the guard
    (``phase_state.py``): in the whitened basis of the takes' residuals, a component past
    ``GUARD_SOFT`` of its limit is pulled towards 0 by a fraction of itself that grows
    quadratically to ``b.pull`` at the limit, and clamped there; then, with ``b.step`` and the
    previous residuals ``prev`` (U, nc, C, P), its change from ``prev`` is clamped to
    ``b.step``. ``hits`` (nc, C) counts the units either acted on per agent, in place."""
    w = small_matmul(y, b.whiten)
    lim = b.limit[:, None, None]
    r = np.abs(w) / lim
    pulled = (r > phase_state.GUARD_SOFT).any(-1)
    if np.any(pulled):
        excess = np.clip((r - phase_state.GUARD_SOFT) / (1.0 - phase_state.GUARD_SOFT), 0.0,
                         1.0)
        w = np.where(pulled[..., None],
                     np.clip(w * (1.0 - b.pull * excess * excess), -lim, lim), w)
    stepped = np.zeros_like(pulled)
    if b.step is not None and prev is not None:
        # between prev and the pulled residual, component by component, so within the limits
        wp = small_matmul(prev, b.whiten)
        cap = b.step[:, None, None]
        stepped = (np.abs(w - wp) > cap).any(-1)
        if np.any(stepped):
            w = np.where(stepped[..., None], wp + np.clip(w - wp, -cap, cap), w)
    acted = pulled | stepped
    if not np.any(acted):
        return y
    if hits is not None:
        hits += acted.sum(0)
    # only the units acted on change: a round trip through the basis would round the others
    return np.where(acted[..., None], small_matmul(w, b.unwhiten), y)


def small_matmul(y: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``y @ m`` per unit, y (U, nc, C, P), m (U, P, Q), as P written-out multiply-adds: einsum
    and BLAS sum in an order that depends on nc, and an agent's bits must not."""
    out = y[..., 0, None] * m[:, None, None, 0, :]
    for p in range(1, y.shape[-1]):
        out += y[..., p, None] * m[:, None, None, p, :]
    return out



def sym_sqrt(cov: np.ndarray) -> np.ndarray:
    """Symmetric square roots ``[..., P, P]`` of covariances (negative round-off clipped).

    Unlike a Cholesky factor or ``V sqrt(w)``, the symmetric root does not depend on the signs
    LAPACK picks for eigenvectors, which can change with the batch a matrix is in: a draw
    ``S z`` is then the same whatever the batch.
    """
    w, vec = np.linalg.eigh(cov)
    return np.einsum("...ik,...k,...jk->...ij", vec, np.sqrt(np.maximum(w, 0.0)), vec)


def chol_lower(cov: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors ``[..., P, P]`` of covariances, elementwise over ``...``.

    Written out for the small P of a unit (3 DOFs, 7 for the root) instead of LAPACK: much
    faster than an eigendecomposition for a batch of small matrices, never fails (a pivot that
    round-off makes negative is clamped to 0, so a singular covariance still draws), and as the
    factor is unique, a draw ``L z`` cannot depend on the batch a matrix is in.
    """
    p = cov.shape[-1]
    out = np.zeros_like(cov)
    for j in range(p):  # column by column, all rows below the diagonal at once
        row = out[..., j, :j]
        ljj = np.sqrt(np.maximum(cov[..., j, j] - (row * row).sum(-1), 0.0))
        out[..., j, j] = ljj
        if j + 1 < p:
            v = cov[..., j + 1:, j] - (out[..., j + 1:, :j] * row[..., None, :]).sum(-1)
            pos = (ljj > 0.0)[..., None]
            out[..., j + 1:, j] = np.where(pos, v / np.where(pos, ljj[..., None], 1.0), 0.0)
    return out
