"""Products across the lanes of a chunk: the compiled predictor's matrix arithmetic.

A chunk holds up to LANES agents side by side, one lane each, in arrays (rows, LANES). Every
product here runs each lane's sum over its terms in a fixed order from the first, so a lane
gets the same bits whether its chunk is full (the lanes are vectorised together) or short (the
tail of a batch, a lone variant: lane by lane), and whatever the other lanes hold. Multiply-adds
are fused (``fastmath={'contract'}``: one rounding instead of two), which a vector lane and a
scalar loop do alike; nothing is reassociated.

Letters: R rows, J terms, LANES agents of a chunk, W of them used.
"""

from __future__ import annotations

from numba import njit

__all__ = ["LANES", "lane_dots", "lane_vec", "rows"]

#: agents a chunk computes at once: eight doubles are two AVX vectors
LANES = 8
_OPT = dict(nogil=True, cache=True, fastmath={"contract"})


@njit(**_OPT)
def _rows_lane(A, AT, X, out, r0, k):
    """out[r, k] = sum_j A[r, j] X[j, k] for one lane k: sixteen rows at a time, so as many
    independent sums hide the adds' latency, read from A^T so they are one contiguous load
    (the predictor's matrices have multiples of 16 rows but for the smallest)."""
    R, J = A.shape
    r = r0
    while r + 16 <= R:
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
        t0 = t1 = t2 = t3 = t4 = t5 = t6 = t7 = 0.0
        for j in range(J):
            x = X[j, k]
            # constant indices into a slice: no negative-index wraparound per load, so the
            # SLP vectoriser sees sixteen adjacent loads (3x faster than v[r + i])
            v = AT[j, r:r + 16]
            s0, s1, s2, s3 = s0 + v[0] * x, s1 + v[1] * x, s2 + v[2] * x, s3 + v[3] * x
            s4, s5, s6, s7 = s4 + v[4] * x, s5 + v[5] * x, s6 + v[6] * x, s7 + v[7] * x
            t0, t1, t2, t3 = t0 + v[8] * x, t1 + v[9] * x, t2 + v[10] * x, t3 + v[11] * x
            t4, t5, t6, t7 = t4 + v[12] * x, t5 + v[13] * x, t6 + v[14] * x, t7 + v[15] * x
        out[r, k], out[r + 1, k], out[r + 2, k], out[r + 3, k] = s0, s1, s2, s3
        out[r + 4, k], out[r + 5, k], out[r + 6, k], out[r + 7, k] = s4, s5, s6, s7
        out[r + 8, k], out[r + 9, k], out[r + 10, k], out[r + 11, k] = t0, t1, t2, t3
        out[r + 12, k], out[r + 13, k], out[r + 14, k], out[r + 15, k] = t4, t5, t6, t7
        r += 16
    for rr in range(r, R):
        s = 0.0
        for j in range(J):
            s = s + A[rr, j] * X[j, k]
        out[rr, k] = s


@njit(**_OPT)
def _rows_full(A, AT, X, out, r0):
    """out[r, :] = sum_j A[r, j] X[j, :] for a full chunk: four rows by eight lanes at a time
    (32 sums in eight vector registers; each X row and four entries of A read once per j)."""
    R, J = A.shape
    r = r0
    while r + 4 <= R:
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = a7 = 0.0
        b0 = b1 = b2 = b3 = b4 = b5 = b6 = b7 = 0.0
        c0 = c1 = c2 = c3 = c4 = c5 = c6 = c7 = 0.0
        d0 = d1 = d2 = d3 = d4 = d5 = d6 = d7 = 0.0
        for j in range(J):
            x = X[j]
            x0, x1, x2, x3, x4, x5, x6, x7 = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
            v = AT[j]
            u = v[r]
            a0, a1, a2, a3 = a0 + u * x0, a1 + u * x1, a2 + u * x2, a3 + u * x3
            a4, a5, a6, a7 = a4 + u * x4, a5 + u * x5, a6 + u * x6, a7 + u * x7
            u = v[r + 1]
            b0, b1, b2, b3 = b0 + u * x0, b1 + u * x1, b2 + u * x2, b3 + u * x3
            b4, b5, b6, b7 = b4 + u * x4, b5 + u * x5, b6 + u * x6, b7 + u * x7
            u = v[r + 2]
            c0, c1, c2, c3 = c0 + u * x0, c1 + u * x1, c2 + u * x2, c3 + u * x3
            c4, c5, c6, c7 = c4 + u * x4, c5 + u * x5, c6 + u * x6, c7 + u * x7
            u = v[r + 3]
            d0, d1, d2, d3 = d0 + u * x0, d1 + u * x1, d2 + u * x2, d3 + u * x3
            d4, d5, d6, d7 = d4 + u * x4, d5 + u * x5, d6 + u * x6, d7 + u * x7
        o = out[r]
        o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7] = a0, a1, a2, a3, a4, a5, a6, a7
        o = out[r + 1]
        o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7] = b0, b1, b2, b3, b4, b5, b6, b7
        o = out[r + 2]
        o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7] = c0, c1, c2, c3, c4, c5, c6, c7
        o = out[r + 3]
        o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7] = d0, d1, d2, d3, d4, d5, d6, d7
        r += 4
    for rr in range(r, R):
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
        for j in range(J):
            u = A[rr, j]
            x = X[j]
            s0, s1, s2, s3 = s0 + u * x[0], s1 + u * x[1], s2 + u * x[2], s3 + u * x[3]
            s4, s5, s6, s7 = s4 + u * x[4], s5 + u * x[5], s6 + u * x[6], s7 + u * x[7]
        o = out[rr]
        o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7] = s0, s1, s2, s3, s4, s5, s6, s7


@njit(**_OPT)
def rows(A, AT, X, out, r0, W):
    """out[r, :W] = sum_j A[r, j] X[j, :W] for rows r >= r0 of A (R, J) (AT = A^T, (J, R)
    contiguous), X (J, LANES), out (R, LANES): the W <= LANES agents of a chunk at once."""
    if W == LANES:
        _rows_full(A, AT, X, out, r0)
        return
    for k in range(W):
        _rows_lane(A, AT, X, out, r0, k)


@njit(**_OPT)
def lane_dots(P, Q, off, M, out, W):
    """out[k] = sum_m P[off + m, k] Q[off + m, k] over m < M for the W lanes."""
    if W == LANES:
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
        for m in range(off, off + M):
            p = P[m]
            q = Q[m]
            s0, s1, s2, s3 = s0 + p[0] * q[0], s1 + p[1] * q[1], s2 + p[2] * q[2], s3 + p[3] * q[3]
            s4, s5, s6, s7 = s4 + p[4] * q[4], s5 + p[5] * q[5], s6 + p[6] * q[6], s7 + p[7] * q[7]
        out[0], out[1], out[2], out[3] = s0, s1, s2, s3
        out[4], out[5], out[6], out[7] = s4, s5, s6, s7
        return
    for k in range(W):
        s = 0.0
        for m in range(off, off + M):
            s = s + P[m, k] * Q[m, k]
        out[k] = s


@njit(**_OPT)
def lane_vec(P, off, v, out, W):
    """out[k] = sum_m P[off + m, k] v[m] over m < len(v) for the W lanes."""
    M = v.shape[0]
    if W == LANES:
        s0 = s1 = s2 = s3 = s4 = s5 = s6 = s7 = 0.0
        for m in range(M):
            p = P[off + m]
            q = v[m]
            s0, s1, s2, s3 = s0 + p[0] * q, s1 + p[1] * q, s2 + p[2] * q, s3 + p[3] * q
            s4, s5, s6, s7 = s4 + p[4] * q, s5 + p[5] * q, s6 + p[6] * q, s7 + p[7] * q
        out[0], out[1], out[2], out[3] = s0, s1, s2, s3
        out[4], out[5], out[6], out[7] = s4, s5, s6, s7
        return
    for k in range(W):
        s = 0.0
        for m in range(M):
            s = s + P[off + m, k] * v[m]
        out[k] = s
