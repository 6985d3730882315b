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
The agents of a chunk are the LANES lanes of every product (``lanes.py``): a matrix row is
read once per chunk and multiplies all lanes, whose sums stay in registers, and the kernel's
exponential is plain arithmetic (``vexp.py``), so LLVM vectorises both across the lanes. Nothing
is reassociated and a lane computes exactly what a scalar loop would, which a short chunk (the
tail of a batch, a lone variant) runs.

Letters: U units, LANES agents of a chunk, D inputs, L latents, M inducing, P outputs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import scalar as sc
from .lanes import LANES, lane_dots, lane_vec, rows
from .rng import normals_into
from .vexp import exp_parts, exp_scale

__all__ = ["predict_bucket"]

#: chunks a block of ``predict_bucket`` holds: each unit's matrices are read once per block
CHUNKS = 16
#: the fewest agents of a short chunk computed as a full one: a lone lane's products run at a
#: third of a full chunk's rate per lane, so three lanes cost a full chunk and more cost more
FULL_FROM = 4


@njit(nogil=True, cache=True)
def _kernel_rows(x, GT, G, ST, S, c, x2, sq, h, tb, W):
    """h (L M, LANES) = exp(min(x G + c + (x^2 S) over m, 0)) for x (D, LANES): the SE
    kernel rows of equation (1) against every latent's inducing inputs (GT = G^T, ST = S^T);
    tb (L M, LANES) is scratch."""
    L = ST.shape[0]
    M = GT.shape[0] // L
    for d in range(x.shape[0]):
        for k in range(W):
            x2[d, k] = x[d, k] * x[d, k]
    rows(GT, G, x, h, 0, W)
    rows(ST, S, x2, sq, 0, W)
    if W == LANES:
        # the whole block at once (contiguous, so the loops vectorise)
        for l in range(L):
            q = sq[l]
            for m in range(l * M, (l + 1) * M):
                hm = h[m]
                cm = c[m]
                for k in range(LANES):
                    hm[k] = (hm[k] + cm) + q[k]
        hf = h.reshape(-1)
        tf = tb.reshape(-1)
        for i in range(hf.shape[0]):
            hf[i], tf[i] = exp_parts(hf[i])
        exp_scale(hf, tf)
        return
    # a short chunk: lane by lane through contiguous scratch, the same operations per value
    flat = tb.reshape(-1)
    col = flat[:L * M]
    tcol = flat[L * M:2 * L * M]
    for k in range(W):
        for l in range(L):
            for m in range(l * M, (l + 1) * M):
                col[m] = (h[m, k] + c[m]) + sq[l, k]
        for i in range(L * M):
            col[i], tcol[i] = exp_parts(col[i])
        exp_scale(col, tcol)
        for m in range(L * M):
            h[m, k] = col[m]


@njit(nogil=True, cache=True)
def _covariance(h, R, RT, CFT, CF, WWT, WW, s_K, s_V, a, w, gam, cov, dots, W):
    """The whitened rows a (L M, LANES), a_l = R_l h_l, and cov (P P, LANES) = W Gamma W^T
    (through WWT (P P, L L)) with Gamma = I - s_K diag_l |a_l|^2 + s_V V^T V, its upper
    triangle as a_l^T C_lm a_m through CFT (L, L M, M) (rows m M + j of C_lm^T, m >= l);
    gam (L L, LANES) is Gamma."""
    L, M = R.shape[:2]
    for l in range(L):
        rows(R[l], RT[l], h[l * M:(l + 1) * M], a[l * M:(l + 1) * M], 0, W)
    for l in range(L):
        rows(CFT[l], CF[l], a[l * M:(l + 1) * M], w, l * M, W)
        for m2 in range(l, L):
            lane_dots(w, a, m2 * M, M, dots, W)
            for k in range(W):
                gam[l * L + m2, k] = dots[k] * s_V
                gam[m2 * L + l, k] = dots[k] * s_V
        lane_dots(a, a, l * M, M, dots, W)
        for k in range(W):
            gam[l * L + l, k] += 1.0 - s_K * dots[k]
    rows(WWT, WW, gam, cov, 0, W)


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
def _guard(y, whiten, unwhiten, limit, pull, soft, prev, step, w, wp):
    """A phase model's residual y (P,) pulled back in place (``kernels.guard``), then its
    change from ``prev`` (P,) clamped to ``step`` (P,; zero-sized: none); True when either
    acted."""
    P = y.shape[0]
    over = False
    for q in range(P):
        s = y[0] * whiten[0, q]
        for p in range(1, P):
            s += y[p] * whiten[p, q]
        w[q] = s
        if abs(s) / limit[q] > soft:
            over = True
    if over:
        for q in range(P):
            ex = sc.clip((abs(w[q]) / limit[q] - soft) / (1.0 - soft), 0.0, 1.0)
            w[q] = sc.clip(w[q] * (1.0 - pull * ex * ex), -limit[q], limit[q])
    stepped = False
    if step.shape[0] > 0:
        for q in range(P):
            s = prev[0] * whiten[0, q]
            for p in range(1, P):
                s += prev[p] * whiten[p, q]
            wp[q] = s
            if abs(w[q] - s) > step[q]:
                stepped = True
        if stepped:
            for q in range(P):
                w[q] = wp[q] + sc.clip(w[q] - wp[q], -step[q], step[q])
    if not (over or stepped):
        return False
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
def _phase_basis(cyclic, c, s, out):
    """``cycle.basis`` (B,) into ``out`` at the phase of cos ``c`` and sin ``s``: by the
    angle-addition (cyclic) or Chebyshev (one-shot) recurrences instead of a cosine per
    harmonic."""
    B = out.shape[0]
    out[0] = 1.0
    if cyclic:
        H = (B - 1) // 2
        ck, sk = c, s
        for k in range(1, H + 1):
            out[k], out[H + k] = ck, sk
            ck, sk = ck * c - sk * s, sk * c + ck * s
    else:
        t0, t1 = 1.0, c
        for k in range(1, B):
            out[k] = t1
            t0, t1 = t1, 2.0 * c * t1 - t0


@njit(nogil=True, cache=True)
def _profile_at(coef, cyclic, b, f_lo, f_hi):
    """``cycle.profile_factor`` of one unit's coefficients (B,) on basis values ``b`` (B,):
    exp(f / 2), f clipped to [f_lo, f_hi]."""
    B = coef.shape[0]
    f = coef[0]
    if cyclic:
        H = (B - 1) // 2
        for k in range(1, H + 1):
            f += coef[k] * b[k] + coef[H + k] * b[H + k]
    else:
        for k in range(1, B):
            f += coef[k] * b[k]
    return math.exp(0.5 * sc.clip(f, f_lo, f_hi))


@njit(nogil=True, cache=True)
def predict_bucket(idx, GT, ST, c, R, mw, CFT, Ws, WWT, y_mean, noise, s_K, s_V, outputs,
                   streams, rho, scale, whiten, unwhiten, limit, cov_cap, step, prof, cyclic,
                   f_lo, f_hi, keep, base, pull, soft, G, S, RT, CF, WW, hist, keys, frame,
                   variation, innov, hits, lo, hi):
    """Sample every unit of a bucket for agents [lo, hi) into ``hist`` (N, H) in place.

    The bucket's arrays are ``Bucket``'s, transposed for ``lanes.rows`` (``bucket.prepare``):
    GT (U, L M, D), ST (U, L, D), R (U, L, M, M), CFT (U, L, L M, M), WWT (U, P P, L L),
    and their transposes G, S, RT, CF, WW (for short chunks); ``step`` (U, P) is zero-sized
    for a file without step limits;
    a paper model passes zero-sized ``rho`` ... ``step`` and ``innov`` (no low-passed
    innovations and no guard) and ``base`` < 0. ``keys`` (N,) uint64, ``frame`` (N,) int64,
    ``variation`` (N,), ``innov`` (N, Dc) a phase model's innovations and ``hits`` (N,) its
    guard counts, both updated in place. ``prof`` (U, B) is the noise profile (zero-sized
    without one, ``cyclic`` its basis) at the phase of the history's phase inputs (``base``
    - 3 and - 2), its log variance clipped to [``f_lo``, ``f_hi``].
    """
    U, D = idx.shape
    L, M = mw.shape[1:]
    P = outputs.shape[1]
    lowpass = rho.shape[0] > 0
    guarded = limit.shape[0] > 0
    stepped = step.shape[0] > 0  # files before format 4 have no step limits
    profiled = prof.shape[0] > 0  # files before format 5 have no noise profile
    pbasis = np.empty((CHUNKS, LANES, prof.shape[1]))
    no_step = np.empty(0)
    wp = np.empty(P)
    x = np.empty((CHUNKS, U, D, LANES))
    x2 = np.empty((D, LANES))
    sq = np.empty((L, LANES))
    prev = np.empty((CHUNKS, U, LANES, P))
    ys = np.empty((CHUNKS, U, LANES, P))
    h = np.empty((L * M, LANES))
    tb = np.empty((L * M, LANES))
    a = np.empty((L * M, LANES))
    w = np.empty((L * M, LANES))
    gam = np.empty((L * L, LANES))
    flat = np.empty((P * P, LANES))
    cov = np.empty((P, P))
    mean = np.empty(P)
    g = np.empty(L)
    gl = np.empty((L, LANES))
    dots = np.empty(LANES)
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
                if FULL_FROM <= b1 - a0 < LANES:  # the unused lanes: copies of the first
                    for k in range(b1 - a0, LANES):
                        for d in range(D):
                            x[ch, u, d, k] = x[ch, u, d, 0]
            if profiled:  # the agents' phase basis, once for all units
                for k in range(min(LANES, b1 - a0)):
                    _phase_basis(cyclic, hist[a0 + k, base - 3], hist[a0 + k, base - 2],
                                 pbasis[ch, k])
        # unit by unit over the block's chunks: a unit's matrices stay in cache for CHUNKS
        # chunks instead of being read again for every chunk
        for u in range(U):
            for ch in range(n_ch):
                a0 = b0 + ch * LANES
                nc = min(LANES, b1 - a0)
                # a short chunk of FULL_FROM agents or more costs less as a full one, and its
                # lanes get the same bits either way (lanes.py)
                nw = LANES if nc >= FULL_FROM else nc
                _kernel_rows(x[ch, u], GT[u], G[u], ST[u], S[u], c[u], x2, sq, h, tb, nw)
                _covariance(h, R[u], RT[u], CFT[u], CF[u], WWT[u], WW[u], s_K[u], s_V[u], a,
                            w, gam, flat, dots, nw)
                for l in range(L):
                    lane_vec(a, l * M, mw[u, l], gl[l], nw)
                for k in range(nc):
                    n = a0 + k
                    for l in range(L):
                        g[l] = gl[l, k]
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
                        if profiled:
                            pf = _profile_at(prof[u], cyclic, pbasis[ch, k], f_lo, f_hi)
                            for p in range(P):
                                scl[p] *= pf
                    _chol_draw(cov, z, chol, lz)
                    sv = math.sqrt(variation[n])
                    for p in range(P):
                        ys[ch, u, k, p] = mean[p] + sv * (lz[p] * scl[p] if lowpass else lz[p])
                    if guarded and _guard(ys[ch, u, k], whiten[u], unwhiten[u], limit[u],
                                          pull, soft, prev[ch, u, k],
                                          step[u] if stepped else no_step, lz, wp):
                        hits[n] += 1
        for ch in range(n_ch):
            a0 = b0 + ch * LANES
            for u in range(U):
                for k in range(min(LANES, b1 - a0)):
                    for p in range(P):
                        hist[a0 + k, outputs[u, p]] = ys[ch, u, k, p]
