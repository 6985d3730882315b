"""Sparse variational SLFM: Titsias' collapsed bound for mixed outputs, gradients, prediction.

Each latent u_l has its own M inducing inputs Z_l; u = [u_1(Z_1); ...; u_L(Z_L)] (L M). Because the
latents are independent, K_uu = blockdiag_l K_l(Z_l, Z_l); the cross-covariance of the stacked
outputs with u has blocks K_fu[p, l] = W[p, l] K_l(X, Z_l); noise is per output (heteroscedastic
across outputs). The collapsed bound (Titsias 2009) is

    F = log N(y | 0, Q_ff + Lambda) - 0.5 tr(Lambda^-1 (K_ff - Q_ff)),  Q_ff = K_fu K_uu^-1 K_uf,

F <= log p(y), with equality when every Z_l holds the training inputs. Everything is computed in the
whitened basis Phi_l = chol(K_l)^-1 K_l(Z_l, X): with C = W^T diag(1/noise) W (L, L) the
L M x L M matrix I + (C kron 1_{MxM}) o (Phi Phi^T) replaces the (N P) x (N P) covariance, so a
bound and its gradient cost O(N (L M)^2), never O((N P)^3).

Shapes: X (N, D), Y (N, P), W (P, L), ell (L, D), noise (P,), Z (L, M, D).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.linalg import cho_solve, solve_triangular

from .kernels import LikelihoodGrad, cholesky, rbf, rbf_grad_log_lengthscales, rbf_grad_x1

__all__ = ["sparse_bound", "sparse_predict", "sparse_arrays", "greedy_inducing"]

_LOG2PI = float(np.log(2.0 * np.pi))


class _State(NamedTuple):
    Kuu: list[np.ndarray]  # L x (M, M)
    Lu: list[np.ndarray]  # L x (M, M) lower Cholesky of K_uu_l (+ jitter if needed)
    Phi: list[np.ndarray]  # L x (M, N) = K_l(Z_l, X)
    Phiw: np.ndarray  # (L M, N) whitened
    C: np.ndarray  # (L, L)
    LA: np.ndarray  # (L M, L M) Cholesky of I + S~
    c: np.ndarray  # (L M,)


def _blocks(M: int, L: int) -> list[slice]:
    return [slice(l * M, (l + 1) * M) for l in range(L)]


def _state(X, Y, W, ell, noise, Z) -> _State:
    L, M = Z.shape[0], Z.shape[1]
    Kuu, Lu, Phi, Phiw = [], [], [], []
    for l in range(L):
        K = rbf(Z[l], Z[l], ell[l])
        Lk, _ = cholesky(K, f"inducing covariance K_uu of latent {l}")
        F = rbf(Z[l], X, ell[l])
        Kuu.append(K)
        Lu.append(Lk)
        Phi.append(F)
        Phiw.append(solve_triangular(Lk, F, lower=True))
    Phiw_a = np.vstack(Phiw)
    C = W.T @ (W / noise[:, None])
    St = np.kron(C, np.ones((M, M))) * (Phiw_a @ Phiw_a.T)
    St[np.diag_indices_from(St)] += 1.0
    LA, _ = cholesky(St, "sparse SLFM matrix I + C o (Phi Phi^T)")
    Yt = (Y / noise) @ W  # (N, L)
    c = np.concatenate([Phiw[l] @ Yt[:, l] for l in range(L)])
    return _State(Kuu, Lu, Phi, Phiw_a, C, LA, c)


def sparse_bound(X: np.ndarray, Y: np.ndarray, W: np.ndarray, ell: np.ndarray,
                 noise: np.ndarray, Z: np.ndarray, grad: bool = True, grad_Z: bool = False
                 ) -> LikelihoodGrad:
    """The collapsed bound F and (if ``grad``) its gradient in W, log ell, log noise (and Z).

    With m = A^-1 K_uf Lambda^-1 y (A = K_uu + K_uf Lambda^-1 K_fu), E = K_uu^-1 - A^-1,
    H[:, l] = Phi_l^T m_l, residual R = Y - H W^T and T[l, l'] = <E_ll', Phi_l Phi_l'^T>:
    dF/dW = diag(1/noise) (R^T H + W T - N W),
    dF/dnoise_p = -N / (2 noise_p) + (|R_p|^2 + N (W W^T)_pp - (W T W^T)_pp) / (2 noise_p^2),
    and the kernel matrices receive dF/dK_l = 0.5 E_ll - 0.5 m_l m_l^T - 0.5 K_l^-1 S_ll K_l^-1,
    dF/dPhi_l = m_l (R diag(1/noise) W)[:, l]^T + sum_l' C_ll' E_ll' Phi_l', which
    ``kernels.rbf_grad_log_lengthscales`` / ``rbf_grad_x1`` contract with dK/dtheta.
    """
    N, P = Y.shape
    L, M = Z.shape[0], Z.shape[1]
    s = _state(X, Y, W, ell, noise, Z)
    v = solve_triangular(s.LA, s.c, lower=True)
    phi2 = (s.Phiw ** 2).reshape(L, M * N).sum(1)  # |Phi_l|_F^2 = tr(K_l^-1 Q_l) per latent
    trace_term = np.sum(np.diag(s.C) * (N - phi2))  # tr(Lambda^-1 (K_ff - Q_ff))
    value = (-0.5 * N * P * _LOG2PI - 0.5 * N * np.log(noise).sum()
             - np.log(np.diag(s.LA)).sum()
             - 0.5 * (np.sum(Y * Y / noise) - v @ v) - 0.5 * trace_term)
    if not grad:
        z = np.zeros(0)
        return LikelihoodGrad(float(value), z, z, z, z)
    blk = _blocks(M, L)
    Ainv_w = cho_solve((s.LA, True), np.eye(L * M))
    Ew = -Ainv_w
    Ew[np.diag_indices_from(Ew)] += 1.0  # whitened E = I - A~^-1
    mw = cho_solve((s.LA, True), s.c)
    m = [solve_triangular(s.Lu[l], mw[b], lower=True, trans="T") for l, b in enumerate(blk)]
    H = np.stack([s.Phi[l].T @ m[l] for l in range(L)], axis=1)  # (N, L)
    R = Y - H @ W.T
    Psiw = s.Phiw @ s.Phiw.T
    T = (Ew * Psiw).reshape(L, M, L, M).sum(axis=(1, 3))
    dW = ((R.T @ H) + W @ T - N * W) / noise[:, None]
    dnoise = (-0.5 * N / noise + 0.5 / noise ** 2 * (np.sum(R * R, axis=0)
                                                        + N * np.sum(W * W, axis=1)
                                                        - np.einsum("pl,lk,pk->p", W, T, W)))
    Rt = (R / noise) @ W  # (N, L)
    Chat = (np.kron(s.C, np.ones((M, M))) * Ew) @ s.Phiw  # (L M, N), whitened
    St = np.kron(s.C, np.ones((M, M))) * Psiw
    dlog_ell = np.zeros_like(ell)
    dZ = np.zeros_like(Z) if grad_Z else np.zeros(0)
    for l, b in enumerate(blk):
        Li = s.Lu[l]
        inner = 0.5 * (Ew[b, b] - St[b, b])
        GK = solve_triangular(Li, solve_triangular(Li, inner, lower=True, trans="T").T,
                              lower=True, trans="T")  # Lu^-T inner Lu^-1 (symmetric)
        GK = 0.5 * (GK + GK.T) - 0.5 * np.outer(m[l], m[l])
        GF = np.outer(m[l], Rt[:, l]) + solve_triangular(Li, Chat[b], lower=True, trans="T")
        dlog_ell[l] = (rbf_grad_log_lengthscales(GK, s.Kuu[l], Z[l], Z[l], ell[l])
                       + rbf_grad_log_lengthscales(GF, s.Phi[l], Z[l], X, ell[l]))
        if grad_Z:
            dZ[l] = (rbf_grad_x1(2.0 * GK, s.Kuu[l], Z[l], Z[l], ell[l])
                     + rbf_grad_x1(GF, s.Phi[l], Z[l], X, ell[l]))
    return LikelihoodGrad(float(value), dW, dlog_ell, noise * dnoise, dZ)


def _whitened_query(Xq, Z, ell, Lu) -> np.ndarray:
    """Whitened cross-covariances a[l] = chol(K_l)^-1 K_l(Z_l, Xq), shape (L, M, Q)."""
    return np.stack([solve_triangular(Lu[l], rbf(Z[l], Xq, ell[l]), lower=True)
                     for l in range(Z.shape[0])])


def sparse_predict(X: np.ndarray, Y: np.ndarray, W: np.ndarray, ell: np.ndarray,
                   noise: np.ndarray, Z: np.ndarray, Xq: np.ndarray, chunk: int = 256
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Approximate posterior of f at Xq (Q, D): mean (Q, P), covariance across outputs (Q, P, P).

    mean = K_qu m; cov = W W^T - W (Gamma_K - Gamma_A) W^T with Gamma_K the K_uu^-1 term and
    Gamma_A the A^-1 term, computed by triangular solves (independently of ``sparse_arrays``).
    Noise is not included.
    """
    L, M = Z.shape[0], Z.shape[1]
    P = W.shape[0]
    s = _state(X, Y, W, ell, noise, Z)
    mw = cho_solve((s.LA, True), s.c)  # whitened m
    Q = Xq.shape[0]
    mean = np.empty((Q, P))
    cov = np.empty((Q, P, P))
    prior = W @ W.T
    for a0 in range(0, Q, chunk):
        a = _whitened_query(Xq[a0:a0 + chunk], Z, ell, s.Lu)  # (L, M, q)
        q = a.shape[2]
        g = np.einsum("lmq,lm->ql", a, mw.reshape(L, M))
        mean[a0:a0 + q] = g @ W.T
        GK = np.einsum("lmq,lmq->ql", a, a)  # diagonal in (l, l')
        emb = np.zeros((L * M, L, q))
        for l in range(L):
            emb[l * M:(l + 1) * M, l, :] = a[l]
        V = solve_triangular(s.LA, emb.reshape(L * M, L * q), lower=True).reshape(L * M, L, q)
        GA = np.einsum("ilq,ikq->qlk", V, V)
        Gam = -GA
        Gam[:, np.arange(L), np.arange(L)] += GK
        cov[a0:a0 + q] = prior - np.einsum("pl,qlk,rk->qpr", W, Gam, W)
    return mean, cov


def sparse_arrays(X: np.ndarray, Y: np.ndarray, W: np.ndarray, ell: np.ndarray,
                  noise: np.ndarray, Z: np.ndarray) -> dict[str, np.ndarray]:
    """Query-independent predictor arrays in the runtime form (``runtime/predictor.py``).

    With a_l = chol(K_l)^-1 k_l(Z_l, x) (whitened): mean = sum_l W[:, l] a_l . mw_l with
    mw = chol(A~)^-1-solved whitened posterior mean, and covariance
    W (I - diag|a_l|^2 + V V^T) W^T with V_l = chol(A~)^-1[:, block l] a_l. So
    R_l = chol(K_l)^-1 (M, M), B_l (L M, M), s_K = 1, s_V = +1.
    """
    L, M = Z.shape[0], Z.shape[1]
    s = _state(X, Y, W, ell, noise, Z)
    mw = cho_solve((s.LA, True), s.c).reshape(L, M)
    R = np.stack([solve_triangular(s.Lu[l], np.eye(M), lower=True) for l in range(L)])
    LAinv = solve_triangular(s.LA, np.eye(L * M), lower=True)
    B = np.stack([LAinv[:, l * M:(l + 1) * M] for l in range(L)])  # (L, L M, M)
    return {"Z": np.array(Z, dtype=float), "R": R, "B": B, "mw": mw,
            "s_K": np.array(1.0), "s_V": np.array(1.0)}


def greedy_inducing(X: np.ndarray, M: int, ell: np.ndarray,
                    rng: np.random.Generator) -> np.ndarray:
    """Indices of up to M rows of X chosen by greedy variance reduction (pivoted Cholesky).

    The first row is drawn with ``rng`` (so the choice is deterministic given the seed); each next
    row is the one whose conditional variance given those chosen is largest. Stops early when all
    remaining variance is below 1e-10 (e.g. duplicated inputs), so fewer than M may come back.
    Cost O(N M^2).
    """
    N = X.shape[0]
    M = min(M, N)
    d = np.ones(N)
    Cr = np.zeros((M, N))
    idx = [int(rng.integers(N))]
    for i in range(M):
        j = idx[-1]
        k = rbf(X, X[j:j + 1], ell)[:, 0]
        e = (k - Cr[:i].T @ Cr[:i, j]) / np.sqrt(max(d[j], 1e-300))
        Cr[i] = e
        d = np.maximum(d - e * e, 0.0)
        d[idx] = 0.0
        if i == M - 1:
            break
        nxt = int(np.argmax(d))
        if d[nxt] < 1e-10:
            break
        idx.append(nxt)
    return np.array(idx, dtype=int)
