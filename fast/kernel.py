"""The predictor step of one bucket, compiled: ``Plan._predict_rows`` agent by agent.

For each chunk of agents and each unit of a bucket (``varimo.runtime.buckets``): the gather of
the inputs from the history, the log kernel of equation (1) as ``x G + c + x^2 S``, its
exponential, the whitened rows ``a_l = R_l h_l``, the mean and the covariance of section 5's
SLFM (Gamma from the blocks of ``C = B^T B``, then the W sandwich, plus noise), a phase model's
low-passed innovations and trace cap, the written-out Cholesky draw with the counter-based
normals, the guard, and the write-back into the history: ``kernels.predict``, ``draw`` and
``guard`` with no NumPy call in between.

Every loop runs over one agent's own numbers (no BLAS, no sum across agents), so an agent's
bits do not depend on which or how many agents share its chunk, block or thread. The agents of
a chunk go through a matrix one row at a time (the row is loaded once per chunk), and the
innermost loops run over a contiguous row of M or L M entries, which LLVM vectorises; no
fast-math, so no reassociation and no contraction into FMAs that could differ between the
vectorised body and its remainder.

Letters: U units, C agents of a chunk, D inputs, L latents, M inducing, P outputs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .rng import normals_into

__all__ = ["predict_bucket"]

#: kernel exponents below this give 0 (``kernels.predict``: their products would be subnormal)
_TINY_LOG = -300.0


@njit(nogil=True, cache=True)
def _kernel_rows(x, G, S, c, nc, h):
    """h[k] (L M,) = exp(min(x G + c + (x^2 S) over m, 0)) for agents k < nc of x (C, D):
    the SE kernel rows of equation (1) against every latent's inducing inputs."""
    D, LM = G.shape
    L = S.shape[1]
    M = LM // L
    h[:nc] = 0.0
    for d in range(D):
        row = G[d]
        for k in range(nc):
            xd = x[k, d]
            hk = h[k]
            for j in range(LM):
                hk[j] += xd * row[j]
    for k in range(nc):
        hk = h[k]
        for l in range(L):
            sq = 0.0
            for d in range(D):
                sq += (x[k, d] * x[k, d]) * S[d, l]
            for m in range(l * M, (l + 1) * M):
                e = (hk[m] + c[m]) + sq
                if e > 0.0:  # not e = min(e, 0): a NaN must stay a NaN
                    e = 0.0
                hk[m] = 0.0 if e < _TINY_LOG else math.exp(e)


@njit(nogil=True, cache=True)
def _whiten(h, RT, nc, a):
    """a[k, l] = R_l h[k, l] (M,) from RT (L, M, M) = R^T, row j of R^T at a time."""
    L, M = RT.shape[:2]
    a[:nc] = 0.0
    for l in range(L):
        for j in range(M):
            row = RT[l, j]
            for k in range(nc):
                hj = h[k, l * M + j]
                if hj != 0.0:  # most inducing inputs are far from a query
                    ak = a[k, l]
                    for i in range(M):
                        ak[i] += hj * row[i]


@njit(nogil=True, cache=True)
def _gamma(a, CF, s_K, s_V, nc, w, gam):
    """Gamma[k] (L, L) = I - s_K diag_l |a_l|^2 + s_V V^T V, the upper triangle as
    a_l^T C_lm a_m through CF (L, M, L M) (row i of [C_l0 ... C_l(L-1)], used from m = l)."""
    L, M = CF.shape[:2]
    LM = L * M
    for l in range(L):
        w[:nc, l * M:] = 0.0
        for i in range(M):
            row = CF[l, i]
            for k in range(nc):
                ai = a[k, l, i]
                wk = w[k]
                for j in range(l * M, LM):
                    wk[j] += ai * row[j]
        for k in range(nc):
            for m2 in range(l, L):
                s = 0.0
                for m in range(M):
                    s += w[k, m2 * M + m] * a[k, m2, m]
                gam[k, l, m2] = s * s_V
                gam[k, m2, l] = s * s_V
    for k in range(nc):
        for l in range(L):
            aa = 0.0
            for m in range(M):
                aa += a[k, l, m] * a[k, l, m]
            gam[k, l, l] += 1.0 - s_K * aa


@njit(nogil=True, cache=True)
def _sandwich(gam, WW, noise, nc, flat, cov):
    """cov[k] (P, P) = sum_lm Ws_pl Gamma_lm Ws_rm (through WW (L L, P P)), symmetrised, with
    the noise variances (P,) on the diagonal."""
    LL, PP = WW.shape
    L = gam.shape[1]
    P = noise.shape[0]
    flat[:nc] = 0.0
    for q in range(LL):
        row = WW[q]
        for k in range(nc):
            g = gam[k, q // L, q % L]
            fk = flat[k]
            for r in range(PP):
                fk[r] += g * row[r]
    for k in range(nc):
        for p in range(P):
            for r in range(P):
                cov[k, p, r] = 0.5 * (flat[k, p * P + r] + flat[k, r * P + p])
            cov[k, p, p] += noise[p]


@njit(nogil=True, cache=True)
def _chol_draw(cov, z, chol, out):
    """out (P,) = L z with L the lower Cholesky factor of cov (P, P) (``kernels.chol_lower``:
    negative pivots clipped to 0, the columns under a zero pivot 0)."""
    P = z.shape[0]
    chol[:] = 0.0
    for j in range(P):
        s = 0.0
        for q in range(j):
            s += chol[j, q] * chol[j, q]
        d = cov[j, j] - s
        ljj = math.sqrt(0.0 if d < 0.0 else d)  # a NaN stays a NaN
        chol[j, j] = ljj
        for i in range(j + 1, P):
            v = cov[i, j]
            for q in range(j):
                v -= chol[i, q] * chol[j, q]
            chol[i, j] = v / ljj if ljj > 0.0 else 0.0
    for p in range(P):
        s = 0.0
        for q in range(p + 1):
            s += chol[p, q] * z[q]
        out[p] = s


@njit(nogil=True, cache=True)
def _clip(v, lo, hi):
    """v clipped to [lo, hi], a NaN kept (as ``np.clip``)."""
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@njit(nogil=True, cache=True)
def _guard(y, whiten, unwhiten, limit, pull, soft, w):
    """A phase model's residual y (P,) pulled back in place (``kernels.guard``); True when
    pulled."""
    P = y.shape[0]
    over = False
    for q in range(P):
        s = y[0] * whiten[0, q]
        for p in range(1, P):
            s += y[p] * whiten[p, q]
        w[q] = s
        if abs(s) / limit[q] > soft:
            over = True
    if not over:
        return False
    for q in range(P):
        ex = _clip((abs(w[q]) / limit[q] - soft) / (1.0 - soft), 0.0, 1.0)
        w[q] = _clip(w[q] * (1.0 - pull * ex * ex), -limit[q], limit[q])
    for r in range(P):
        s = w[0] * unwhiten[0, r]
        for q in range(1, P):
            s += w[q] * unwhiten[q, r]
        y[r] = s
    return True


@njit(nogil=True, cache=True)
def _scale(cov, scale, cap, out):
    """A phase model's innovation scale (P,) with the trace cap: scale sqrt(min(1, cap / tr))."""
    P = scale.shape[0]
    tr = 0.0
    for p in range(P):
        tr += cov[p, p]
    if tr < 1e-300:
        tr = 1e-300
    f = cap / tr
    if f > 1.0:
        f = 1.0
    for p in range(P):
        out[p] = scale[p] * math.sqrt(f)


@njit(nogil=True, cache=True)
def predict_bucket(idx, G, S, c, RT, mw, CF, Ws, WW, y_mean, noise, s_K, s_V, outputs,
                   streams, rho, scale, whiten, unwhiten, limit, cov_cap, keep, base, pull,
                   soft, chunk, hist, keys, frame, variation, innov, hits, lo, hi):
    """Sample every unit of a bucket for agents [lo, hi) into ``hist`` (N, H) in place.

    The bucket's arrays are ``Bucket``'s (``CF`` (U, L, M, L M) the dense form of its ``CT``);
    a paper model passes zero-sized ``rho`` ... ``cov_cap`` and ``innov`` (no low-passed
    innovations and no guard) and ``base`` < 0. ``keys`` (N,) uint64, ``frame`` (N,) int64,
    ``variation`` (N,), ``innov`` (N, Dc) a phase model's innovations and ``hits`` (N,) its
    guard counts, both updated in place.
    """
    U, D = idx.shape
    L, M = mw.shape[1:]
    P = outputs.shape[1]
    lowpass = rho.shape[0] > 0
    guarded = limit.shape[0] > 0
    x = np.empty((U, chunk, D))
    prev = np.empty((U, chunk, P))
    ys = np.empty((U, chunk, P))
    h = np.empty((chunk, L * M))
    a = np.empty((chunk, L, M))
    w = np.empty((chunk, L * M))
    gam = np.empty((chunk, L, L))
    flat = np.empty((chunk, P * P))
    cov = np.empty((chunk, P, P))
    mean = np.empty(P)
    z = np.empty(P)
    lz = np.empty(P)
    sc = np.empty(P)
    chol = np.empty((P, P))
    for a0 in range(lo, hi, chunk):
        nc = min(chunk, hi - a0)
        # every input is read before any output is written, as the NumPy step does
        for u in range(U):
            for k in range(nc):
                for d in range(D):
                    x[u, k, d] = hist[a0 + k, idx[u, d]]
                if base >= 0:  # a phase model predicts the change of the previous residual
                    for p in range(P):
                        prev[u, k, p] = hist[a0 + k, base + outputs[u, p]]
        for u in range(U):
            _kernel_rows(x[u], G[u], S[u], c[u], nc, h)
            _whiten(h, RT[u], nc, a)
            _gamma(a, CF[u], s_K[u], s_V[u], nc, w, gam)
            _sandwich(gam, WW[u], noise[u], nc, flat, cov)
            for k in range(nc):
                n = a0 + k
                for p in range(P):
                    s = 0.0
                    for l in range(L):
                        g = 0.0
                        for m in range(M):
                            g += a[k, l, m] * mw[u, l, m]
                        s += g * Ws[u, p, l]
                    mean[p] = y_mean[u, p] + s
                    if base >= 0:
                        mean[p] += keep * prev[u, k, p]
                normals_into(keys[n], frame[n], streams[u], z)
                if lowpass:  # z <- rho z + (1 - rho) n (phase_state.py)
                    for p in range(P):
                        z[p] = rho[u, p] * innov[n, outputs[u, p]] + (1.0 - rho[u, p]) * z[p]
                        innov[n, outputs[u, p]] = z[p]
                    _scale(cov[k], scale[u], cov_cap[u], sc)
                _chol_draw(cov[k], z, chol, lz)
                sv = math.sqrt(variation[n])
                for p in range(P):
                    ys[u, k, p] = mean[p] + sv * (lz[p] * sc[p] if lowpass else lz[p])
                if guarded and _guard(ys[u, k], whiten[u], unwhiten[u], limit[u], pull, soft,
                                      lz):
                    hits[n] += 1
        for u in range(U):
            for k in range(nc):
                for p in range(P):
                    hist[a0 + k, outputs[u, p]] = ys[u, k, p]
