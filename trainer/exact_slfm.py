"""Exact SLFM inference: log marginal likelihood, its analytic gradient, and prediction.

The semiparametric latent factor model (paper Section 5; Teh, Seeger & Jordan 2005) is
f(x) = W u(x) with L independent unit-variance latent GPs u_l (kernel ``kernels.rbf``), so

    Cov(y_p(x), y_q(x')) = sum_l W[p,l] W[q,l] k_l(x, x') + delta_pq delta_xx' noise_p

(the full cross-covariance; the paper's equation (3) writes its diagonal p = q). The data vector is
stacked output-major, y[p*N + n] = Y[n, p], and the (N P) x (N P) covariance is
K = sum_l (w_l w_l^T) kron K_l + diag(noise) kron I_N. Cost O((N P)^3): use for small N (the
t = 1, 2, 3 cases of equation (2) train on one row per take).

Shapes: X (N, D), Y (N, P), W (P, L), ell (L, D), noise (P,).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_solve, lapack, solve_triangular

from varimo.runtime.errors import NumericalError

from .kernels import LikelihoodGrad, cholesky, rbf, rbf_grad_log_lengthscales

__all__ = ["joint_covariance", "exact_lml", "exact_predict", "exact_arrays"]

_LOG2PI = float(np.log(2.0 * np.pi))


def joint_covariance(X: np.ndarray, W: np.ndarray, ell: np.ndarray, noise: np.ndarray | None
                     ) -> tuple[np.ndarray, list[np.ndarray]]:
    """The (N P) x (N P) covariance of the stacked outputs and the latent kernels K_l (N, N)."""
    N = X.shape[0]
    P, L = W.shape
    Ks = [rbf(X, X, ell[l]) for l in range(L)]
    K = np.zeros((P * N, P * N))
    for l in range(L):
        K += np.kron(np.outer(W[:, l], W[:, l]), Ks[l])
    if noise is not None:
        K[np.diag_indices_from(K)] += np.repeat(noise, N)
    return K, Ks


def exact_lml(X: np.ndarray, Y: np.ndarray, W: np.ndarray, ell: np.ndarray, noise: np.ndarray,
              grad: bool = True) -> LikelihoodGrad:
    """Log marginal likelihood log N(vec Y | 0, K) and (if ``grad``) its gradient.

    With alpha = K^-1 y and G = alpha alpha^T - K^-1 (blocks G_pq, N x N):
    dL/dW[:, l] = S_l W[:, l] with S_l[p, q] = <G_pq, K_l>; dL/dlog ell_l contracts
    0.5 sum_pq W_pl W_ql G_pq with dK_l; dL/dlog noise_p = 0.5 noise_p tr G_pp.
    """
    N, P = Y.shape
    L = W.shape[1]
    if P > 1 and _is_diagonal(W):
        # independent GPs: K is block diagonal, so the likelihood is a sum over outputs
        parts = [exact_lml(X, Y[:, p:p + 1], W[p:p + 1, p:p + 1], ell[p:p + 1],
                           noise[p:p + 1], grad) for p in range(P)]
        value = float(sum(g.value for g in parts))
        if not grad:
            return parts[0]._replace(value=value)
        return LikelihoodGrad(value, np.diag([g.dW[0, 0] for g in parts]),
                         np.vstack([g.dlog_ell for g in parts]),
                         np.concatenate([g.dlog_noise for g in parts]))
    K, Ks = joint_covariance(X, W, ell, noise)
    Lc, _ = cholesky(K, "SLFM covariance")
    y = Y.T.reshape(-1)
    alpha = cho_solve((Lc, True), y)
    value = -0.5 * y @ alpha - np.log(np.diag(Lc)).sum() - 0.5 * N * P * _LOG2PI
    if not grad:
        z = np.zeros(0)
        return LikelihoodGrad(float(value), z, z, z)
    Kinv, info = lapack.dpotri(Lc, lower=1)  # K^-1 from its Cholesky factor (lower half)
    if info != 0:
        raise NumericalError(f"inverting the SLFM covariance failed (LAPACK dpotri info {info})")
    Kinv = np.tril(Kinv)
    Kinv += np.tril(Kinv, -1).T
    G4 = (np.outer(alpha, alpha) - Kinv).reshape(P, N, P, N)
    dW = np.zeros_like(W)
    dlog_ell = np.zeros_like(ell)
    for l in range(L):
        S = np.einsum("pnqm,nm->pq", G4, Ks[l])
        dW[:, l] = S @ W[:, l]
        Gbar = np.einsum("p,q,pnqm->nm", W[:, l], W[:, l], G4)
        dlog_ell[l] = 0.5 * rbf_grad_log_lengthscales(Gbar, Ks[l], X, X, ell[l])
    dlog_noise = 0.5 * noise * np.einsum("pnpn->p", G4)
    return LikelihoodGrad(float(value), dW, dlog_ell, dlog_noise)


def _is_diagonal(W: np.ndarray) -> bool:
    return W.shape[0] == W.shape[1] and not np.any(W[~np.eye(W.shape[0], dtype=bool)])


def _cross_cov(Xq: np.ndarray, X: np.ndarray, W: np.ndarray, ell: np.ndarray) -> np.ndarray:
    """Cov(f(Xq), y): shape (Q, P, P N), entry [q, p, r*N + n] = sum_l W_pl W_rl k_l(xq, x_n)."""
    Q, N = Xq.shape[0], X.shape[0]
    P, L = W.shape
    out = np.zeros((Q, P, P, N))
    for l in range(L):
        Kq = rbf(Xq, X, ell[l])
        out += np.einsum("p,r,qn->qprn", W[:, l], W[:, l], Kq)
    return out.reshape(Q, P, P * N)


def exact_predict(X: np.ndarray, Y: np.ndarray, W: np.ndarray, ell: np.ndarray,
                  noise: np.ndarray, Xq: np.ndarray, chunk: int = 256
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Posterior of f at Xq (Q, D): mean (Q, P) and covariance across outputs (Q, P, P).

    Computed directly (K_qf K^-1 y and W W^T - K_qf K^-1 K_fq by triangular solves), independently
    of the precomputed arrays of ``exact_arrays`` that the runtime uses. Noise is not included.
    """
    K, _ = joint_covariance(X, W, ell, noise)
    Lc, _ = cholesky(K, "SLFM covariance")
    alpha = cho_solve((Lc, True), Y.T.reshape(-1))
    P = W.shape[0]
    Q = Xq.shape[0]
    mean = np.empty((Q, P))
    cov = np.empty((Q, P, P))
    prior = W @ W.T
    for s in range(0, Q, chunk):
        Kqf = _cross_cov(Xq[s:s + chunk], X, W, ell)  # (q, P, PN)
        q = Kqf.shape[0]
        mean[s:s + q] = Kqf @ alpha
        V = solve_triangular(Lc, Kqf.reshape(q * P, -1).T, lower=True).T.reshape(q, P, -1)
        cov[s:s + q] = prior - np.einsum("qpi,qri->qpr", V, V)
    return mean, cov


def exact_arrays(X: np.ndarray, Y: np.ndarray, W: np.ndarray, ell: np.ndarray,
                 noise: np.ndarray) -> dict[str, np.ndarray]:
    """Query-independent arrays of the predictor in the runtime form (``runtime/predictor.py``).

    With h_l = k_l(x, X): the mean is sum_l W[:, l] h_l . m_l with m_l = A W[:, l],
    A[n, p] = (K^-1 y)[p N + n]; the covariance is W (I - V V^T) W^T with
    V_l = chol(K)^-1 (W[:, l] kron I_N) h_l. So Z_l = X, R_l = I, B_l = chol(K)^-1 (w_l kron I_N)
    (P N, N), s_K = 0 (no inducing term) and s_V = -1.
    """
    N, P = Y.shape
    L = W.shape[1]
    K, _ = joint_covariance(X, W, ell, noise)
    Lc, _ = cholesky(K, "SLFM covariance")
    alpha = cho_solve((Lc, True), Y.T.reshape(-1)).reshape(P, N).T  # (N, P)
    Linv = solve_triangular(Lc, np.eye(P * N), lower=True).reshape(P * N, P, N)
    B = np.einsum("ipn,pl->lin", Linv, W)  # (L, P N, N)
    return {
        "Z": np.broadcast_to(X, (L,) + X.shape).copy(),
        "R": np.broadcast_to(np.eye(N), (L, N, N)).copy(),
        "B": B,
        "mw": (alpha @ W).T.copy(),
        "s_K": np.array(0.0),
        "s_V": np.array(-1.0),
    }
