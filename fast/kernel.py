"""The predictor step of one bucket, compiled: ``Plan._predict_rows`` agent by agent.

For each chunk of agents and each unit of a bucket (``varimo.runtime.buckets``): the gather of
the inputs from the history, the log kernel of equation (1) as ``x G + c + x^2 S``, its
exponential, the whitened rows ``a_l = R_l h_l``, the mean and the covariance of section 5's
SLFM (Gamma from the blocks of ``C = B^T B``, then the W sandwich, plus noise), a phase model's
low-passed innovations and trace cap, the written-out Cholesky draw with the counter-based
normals, the guard, and the write-back into the history: ``kernels.predict``, ``draw`` and
``guard`` with no NumPy call in between.

Every sum runs over one agent's own numbers in a fixed order (no BLAS, no sum across agents),
so an agent's bits do not depend on which or how many agents share its chunk, block or thread.
The agents of a chunk are the LANES lanes of every product (``_rows``): a matrix row is read
once per chunk and multiplies all lanes, whose sums stay in registers; the lanes are
contiguous, so LLVM vectorises across them. No fast-math: no reassociation, and no contraction
into FMAs, so a lane computes exactly what a scalar loop would.

Letters: U units, LANES agents of a chunk, D inputs, L latents, M inducing, P outputs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import scalar as sc
from .rng import normals_into

__all__ = ["predict_bucket"]

#: kernel exponents below this give 0 (``kernels.predict``: their products would be subnormal)
_TINY_LOG = -300.0
#: agents a chunk computes at once (the eight accumulators of ``_rows``); any number of agents
#: goes through, in chunks of LANES
LANES = 8
#: chunks a block of ``predict_bucket`` holds: each unit's matrices are read once per block
CHUNKS = 16


@njit(nogil=True, cache=True)
def _rows(A, AT, X, out, r0, W):
    """out[r, :W] = sum_j A[r, j] X[j, :W] for rows r >= r0 of A (R, J) (AT = A^T, (J, R)
    contiguous), X (J, LANES), out (R, LANES): the products of the step, for the W <= LANES
    agents of a chunk at once. Each
    lane's sum runs over j in order from 0, whatever the other lanes hold, so a full chunk
    (eight accumulators in registers, two AVX vectors, one row of A read once per chunk) and a
    short one (the tail of a batch, a lone variant: no work for lanes without an agent) give a
    lane the same bits."""
    R, J = A.shape
    if W < LANES:
        # a short chunk: per lane, eight rows at a time, so eight independent sums hide the
        # adds' latency (one lane's sum alone is a chain of dependent adds), read from A^T so
        # the eight are one contiguous load; each (row, lane) sum still runs over j in order
        # from 0, the bits of the full-chunk loop below
        for k in range(W):
            r = r0
            while r + 8 <= R:
                s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
                for j in range(J):
                    x = X[j, k]
                    v = AT[j]
                    s0 += v[r] * x
                    s1 += v[r + 1] * x
                    s2 += v[r + 2] * x
                    s3 += v[r + 3] * x
                    s4 += v[r + 4] * x
                    s5 += v[r + 5] * x
                    s6 += v[r + 6] * x
                    s7 += v[r + 7] * x
                out[r, k], out[r + 1, k], out[r + 2, k], out[r + 3, k] = s0, s1, s2, s3
                out[r + 4, k], out[r + 5, k], out[r + 6, k], out[r + 7, k] = s4, s5, s6, s7
                r += 8
            for rr in range(r, R):
                s = 0.0
                for j in range(J):
                    s += A[rr, j] * X[j, k]
                out[rr, k] = s
        return
    for r in range(r0, R):
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
        for j in range(J):
            v = A[r, j]
            x = X[j]
            s0 += v * x[0]
            s1 += v * x[1]
            s2 += v * x[2]
            s3 += v * x[3]
            s4 += v * x[4]
            s5 += v * x[5]
            s6 += v * x[6]
            s7 += v * x[7]
        o = out[r]
        o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7] = s0, s1, s2, s3, s4, s5, s6, s7


@njit(nogil=True, cache=True)
def _kernel_rows(x, GT, G, ST, S, c, x2, sq, h, W):
    """h (L M, LANES) = exp(min(x G + c + (x^2 S) over m, 0)) for x (D, LANES): the SE
    kernel rows of equation (1) against every latent's inducing inputs (GT = G^T, ST = S^T)."""
    L = ST.shape[0]
    M = GT.shape[0] // L
    for d in range(x.shape[0]):
        for k in range(W):
            x2[d, k] = x[d, k] * x[d, k]
    _rows(GT, G, x, h, 0, W)
    _rows(ST, S, x2, sq, 0, W)
    for l in range(L):
        for m in range(l * M, (l + 1) * M):
            for k in range(W):
                e = (h[m, k] + c[m]) + sq[l, k]
                if e > 0.0:  # not e = min(e, 0): a NaN must stay a NaN
                    e = 0.0
                h[m, k] = 0.0 if e < _TINY_LOG else math.exp(e)


@njit(nogil=True, cache=True)
def _covariance(h, R, RT, CFT, CF, WWT, WW, s_K, s_V, a, w, gam, cov, W):
    """The whitened rows a (L M, LANES), a_l = R_l h_l, and cov (P P, LANES) = W Gamma W^T
    (through WWT (P P, L L)) with Gamma = I - s_K diag_l |a_l|^2 + s_V V^T V, its upper
    triangle as a_l^T C_lm a_m through CFT (L, L M, M) (rows m M + j of C_lm^T, m >= l);
    gam (L L, LANES) is Gamma."""
    L, M = R.shape[:2]
    for l in range(L):
        _rows(R[l], RT[l], h[l * M:(l + 1) * M], a[l * M:(l + 1) * M], 0, W)
    for l in range(L):
        _rows(CFT[l], CF[l], a[l * M:(l + 1) * M], w, l * M, W)
        for m2 in range(l, L):
            for k in range(W):
                s = 0.0
                for m in range(M):
                    s += w[m2 * M + m, k] * a[m2 * M + m, k]
                gam[l * L + m2, k] = s * s_V
                gam[m2 * L + l, k] = s * s_V
        for k in range(W):
            aa = 0.0
            for m in range(M):
                aa += a[l * M + m, k] * a[l * M + m, k]
            gam[l * L + l, k] += 1.0 - s_K * aa
    _rows(WWT, WW, gam, cov, 0, W)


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
        ex = sc.clip((abs(w[q]) / limit[q] - soft) / (1.0 - soft), 0.0, 1.0)
        w[q] = sc.clip(w[q] * (1.0 - pull * ex * ex), -limit[q], limit[q])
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
def predict_bucket(idx, GT, ST, c, R, mw, CFT, Ws, WWT, y_mean, noise, s_K, s_V, outputs,
                   streams, rho, scale, whiten, unwhiten, limit, cov_cap, keep, base, pull,
                   soft, G, S, RT, CF, WW, hist, keys, frame, variation, innov, hits, lo, hi):
    """Sample every unit of a bucket for agents [lo, hi) into ``hist`` (N, H) in place.

    The bucket's arrays are ``Bucket``'s, transposed for ``_rows`` (``bucket.prepare``):
    GT (U, L M, D), ST (U, L, D), R (U, L, M, M), CFT (U, L, L M, M), WWT (U, P P, L L),
    and their transposes G, S, RT, CF, WW (for short chunks, ``_rows``);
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
    x = np.empty((CHUNKS, U, D, LANES))
    x2 = np.empty((D, LANES))
    sq = np.empty((L, LANES))
    prev = np.empty((CHUNKS, U, LANES, P))
    ys = np.empty((CHUNKS, U, LANES, P))
    h = np.empty((L * M, LANES))
    a = np.empty((L * M, LANES))
    w = np.empty((L * M, LANES))
    gam = np.empty((L * L, LANES))
    flat = np.empty((P * P, LANES))
    cov = np.empty((P, P))
    mean = np.empty(P)
    g = np.empty(L)
    z = np.empty(P)
    lz = np.empty(P)
    scl = np.empty(P)
    chol = np.empty((P, P))
    for b0 in range(lo, hi, CHUNKS * LANES):
        b1 = min(hi, b0 + CHUNKS * LANES)
        n_ch = (b1 - b0 + LANES - 1) // LANES
        # every input of the block is read before any output is written, as the NumPy step
        # does; a short last chunk computes only its own lanes
        for ch in range(n_ch):
            a0 = b0 + ch * LANES
            for u in range(U):
                for k in range(min(LANES, b1 - a0)):
                    n = a0 + k
                    for d in range(D):
                        x[ch, u, d, k] = hist[n, idx[u, d]]
                    if base >= 0:  # a phase model predicts the change of the previous residual
                        for p in range(P):
                            prev[ch, u, k, p] = hist[n, base + outputs[u, p]]
        # unit by unit over the block's chunks: a unit's matrices stay in cache for CHUNKS
        # chunks instead of being read again for every chunk
        for u in range(U):
            for ch in range(n_ch):
                a0 = b0 + ch * LANES
                nc = min(LANES, b1 - a0)
                _kernel_rows(x[ch, u], GT[u], G[u], ST[u], S[u], c[u], x2, sq, h, nc)
                _covariance(h, R[u], RT[u], CFT[u], CF[u], WWT[u], WW[u], s_K[u], s_V[u], a,
                            w, gam, flat, nc)
                for k in range(nc):
                    n = a0 + k
                    for l in range(L):
                        s = 0.0
                        for m in range(M):
                            s += a[l * M + m, k] * mw[u, l, m]
                        g[l] = s
                    for p in range(P):
                        s = 0.0
                        for l in range(L):
                            s += g[l] * Ws[u, p, l]
                        mean[p] = y_mean[u, p] + s
                        if base >= 0:
                            mean[p] += keep * prev[ch, u, k, p]
                        for r in range(P):
                            cov[p, r] = 0.5 * (flat[p * P + r, k] + flat[r * P + p, k])
                        cov[p, p] += noise[u, p]
                    normals_into(keys[n], frame[n], streams[u], z)
                    if lowpass:  # z <- rho z + (1 - rho) n (phase_state.py)
                        for p in range(P):
                            o = outputs[u, p]
                            z[p] = rho[u, p] * innov[n, o] + (1.0 - rho[u, p]) * z[p]
                            innov[n, o] = z[p]
                        _scale(cov, scale[u], cov_cap[u], scl)
                    _chol_draw(cov, z, chol, lz)
                    sv = math.sqrt(variation[n])
                    for p in range(P):
                        ys[ch, u, k, p] = mean[p] + sv * (lz[p] * scl[p] if lowpass else lz[p])
                    if guarded and _guard(ys[ch, u, k], whiten[u], unwhiten[u], limit[u],
                                          pull, soft, lz):
                        hits[n] += 1
        for ch in range(n_ch):
            a0 = b0 + ch * LANES
            for u in range(U):
                for k in range(min(LANES, b1 - a0)):
                    for p in range(P):
                        hist[a0 + k, outputs[u, p]] = ys[ch, u, k, p]
