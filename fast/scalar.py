"""Scalar math the compiled kernels share: clip, 3-vectors, quaternions (as tuples).

Each is the NumPy function it names (``np.clip``, ``cycle.basis``, ``rotations.quat_mul``,
``quat_apply``,
``quat_conj``, ``quat_from_axis_angle``, ``expmap_to_quat``, ``quat_normalize``,
``quat_slerp``, ``ik._unit``, ``ik._angle``) for one
value, term by term in the same order, so a kernel built from them agrees with NumPy to an ulp
or so per operation.
"""

from __future__ import annotations

import math

from numba import njit

__all__ = ["OPT", "angle", "axis_angle", "basis_into", "clip", "conj", "cross", "expmap_into",
           "norm", "normalize", "q", "qapply", "qmul", "slerp", "sub", "unit", "v"]

#: the kernels' compile options: no GIL, cached on disk, NumPy's error model (a division by
#: 0 gives an inf or NaN, which the runtime's NumericalError checks catch, as on NumPy)
OPT = dict(nogil=True, cache=True, error_model="numpy")
_TWO_PI = 2.0 * math.pi  # as NumPy evaluates theta / (2.0 * np.pi): the constant first
_QUAT_EPS = 1e-12  # rotations._EPS


@njit(**OPT)
def qmul(a, b):
    """``rotations.quat_mul`` of two quaternions (tuples)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


@njit(**OPT)
def qapply(q, v):
    """``rotations.quat_apply``: v + w t + u x t with t = 2 u x v."""
    w, x, y, z = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz),
            vz + w * tz + (x * ty - y * tx))


@njit(**OPT)
def conj(q):
    """``rotations.quat_conj``."""
    return (q[0], -q[1], -q[2], -q[3])


@njit(**OPT)
def q(a, i):
    """Row i of a quaternion array (K, 4) as a tuple."""
    return (a[i, 0], a[i, 1], a[i, 2], a[i, 3])


@njit(**OPT)
def v(a, i):
    """Row i of a vector array (K, 3) as a tuple."""
    return (a[i, 0], a[i, 1], a[i, 2])


@njit(**OPT)
def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@njit(**OPT)
def norm(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


@njit(**OPT)
def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(**OPT)
def normalize(a):
    """``rotations.quat_normalize`` of one quaternion."""
    n = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2] + a[3] * a[3])
    if not n > _QUAT_EPS:  # a NaN too, as NumPy's where
        return (1.0, 0.0, 0.0, 0.0)
    return (a[0] / n, a[1] / n, a[2] / n, a[3] / n)


@njit(**OPT)
def slerp(a, b, t):
    """``rotations.quat_slerp`` from ``a`` to ``b`` at ``t``, term by term."""
    a = normalize(a)
    b = normalize(b)
    d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3]
    if d < 0.0:
        b = (-b[0], -b[1], -b[2], -b[3])
    d = abs(d)
    omega = math.acos(clip(d, -1.0, 1.0))
    so = math.sin(omega)
    if so < 1e-8:
        wa, wb = 1.0 - t, t
    else:
        wa, wb = math.sin((1.0 - t) * omega) / so, math.sin(t * omega) / so
    return normalize((wa * a[0] + wb * b[0], wa * a[1] + wb * b[1], wa * a[2] + wb * b[2],
                      wa * a[3] + wb * b[3]))


@njit(**OPT)
def clip(v, lo, hi):
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@njit(**OPT)
def unit(v):
    """``ik._unit``: v / max(|v|, 1e-9)."""
    n = max(norm(v), 1e-9)
    return (v[0] / n, v[1] / n, v[2] / n)


@njit(**OPT)
def angle(u, v):
    a, b = unit(u), unit(v)
    return math.acos(clip(a[0] * b[0] + a[1] * b[1] + a[2] * b[2], -1.0, 1.0))


@njit(**OPT)
def axis_angle(axis, angle):
    half = 0.5 * angle
    s = math.sin(half)
    return (math.cos(half), s * axis[0], s * axis[1], s * axis[2])


@njit(**OPT)
def expmap_into(vx, vy, vz, out):
    """``rotations.expmap_to_quat`` of one exponential map into ``out`` (4,)."""
    theta = math.sqrt(vx * vx + vy * vy + vz * vz)
    # 0.5 sinc(theta / 2 pi) as np.sinc computes it (1e-20 for 0: smooth, no 0 / 0)
    y = math.pi * (theta / _TWO_PI if theta != 0.0 else 1e-20)
    k = 0.5 * (math.sin(y) / y)
    out[0] = math.cos(0.5 * theta)
    out[1] = k * vx
    out[2] = k * vy
    out[3] = k * vz


@njit(**OPT)
def basis_into(cyclic, ph, out):
    """``cycle.basis`` (B,) at phase ``ph`` into ``out``: 1, cos(k ph), sin(k ph) for k = 1..H
    (cyclic, B = 2 H + 1), else cos(k ph) for k = 0..H with ph clipped to [0, pi]."""
    nb = out.shape[0]
    if cyclic:
        h = (nb - 1) // 2
        out[0] = 1.0
        for k in range(1, h + 1):
            out[k] = math.cos(ph * k)
            out[h + k] = math.sin(ph * k)
    else:
        pc = clip(ph, 0.0, math.pi)
        for k in range(nb):
            out[k] = math.cos(pc * k)
