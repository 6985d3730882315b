"""Rotation conversions, batched over leading axes (NumPy only).

Conventions used everywhere in varimo:

- Quaternions are unit quaternions stored scalar first, ``[..., 4] = (w, x, y, z)``.
  (USD is also scalar first; glTF is ``(x, y, z, w)``: the glTF exporter converts.)
- Matrices are ``[..., 3, 3]`` and act on column vectors: ``v_world = R @ v_local``.
- Euler angles are intrinsic, named by an order string of three distinct axes such as ``"ZXY"``:
  ``R = R_Z(a0) @ R_X(a1) @ R_Y(a2)``. This is how BVH channel lists read (and what SciPy calls
  ``Rotation.from_euler("ZXY", ...)`` with capital letters).
- Exponential maps are rotation vectors ``[..., 3]``: axis times angle in radians (Grassia 1998).

Shapes use ``...`` for any leading axes (frames F, joints J, agents N).
"""

from __future__ import annotations

import numpy as np

__all__ = ["euler_to_quat", "expmap_continuous", "expmap_reparameterize", "expmap_to_quat",
           "matrix_to_euler", "matrix_to_quat", "quat_about_axis", "quat_apply", "quat_conj",
           "quat_continuous", "quat_from_axis_angle", "quat_from_yaw", "quat_identity", "quat_mean",
           "quat_mul", "quat_normalize", "quat_slerp", "quat_to_6d", "quat_to_euler",
           "quat_to_expmap", "quat_to_matrix", "quat_yaw"]

_AXES = {"X": 0, "Y": 1, "Z": 2}
_EPS = 1e-12


def quat_identity(shape: tuple[int, ...] = ()) -> np.ndarray:
    """Identity quaternions of shape ``shape + (4,)``."""
    q = np.zeros(tuple(shape) + (4,))
    q[..., 0] = 1.0
    return q


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[..., 4]``; a zero quaternion becomes the identity."""
    q = np.asarray(q, dtype=float)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    out = np.where(n > _EPS, q / np.where(n > _EPS, n, 1.0), 0.0)
    out[..., 0] = np.where(n[..., 0] > _EPS, out[..., 0], 1.0)
    return out


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion), ``[..., 4]``."""
    q = np.asarray(q, dtype=float)
    return np.concatenate([q[..., :1], -q[..., 1:]], axis=-1)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` (apply ``b`` first, then ``a``), broadcast over ``...``."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def quat_mean(q: np.ndarray) -> np.ndarray:
    """The mean rotation ``[..., 4]`` of rotations ``[F, ..., 4]`` (axis 0 the samples): the
    unit quaternion maximising the sum of squared dots with them (the principal eigenvector of
    the sum of ``q q^T``; Markley et al. 2007), so a quaternion and its negative count alike;
    its sign is chosen with w >= 0."""
    q = quat_normalize(np.asarray(q, dtype=float))
    m = np.einsum("f...i,f...k->...ik", q, q)
    _, v = np.linalg.eigh(m)
    out = v[..., :, -1]
    return np.where(out[..., :1] < 0, -out, out)


def quat_apply(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v [..., 3]`` by unit quaternions ``q [..., 4]``:
    ``v + w t + u x t`` with ``t = 2 u x v`` (u the vector part), written out by component
    (the same arithmetic as ``np.cross``, at half its call overhead on small arrays)."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    out = np.empty(np.broadcast_shapes(q.shape[:-1] + (3,), v.shape))
    out[..., 0] = vx + w * tx + (y * tz - z * ty)
    out[..., 1] = vy + w * ty + (z * tx - x * tz)
    out[..., 2] = vz + w * tz + (x * ty - y * tx)
    return out


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``[..., 3, 3]`` from unit quaternions ``[..., 4]``."""
    q = quat_normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (y * y + z * z)
    m[..., 0, 1] = 2 * (x * y - w * z)
    m[..., 0, 2] = 2 * (x * z + w * y)
    m[..., 1, 0] = 2 * (x * y + w * z)
    m[..., 1, 1] = 1 - 2 * (x * x + z * z)
    m[..., 1, 2] = 2 * (y * z - w * x)
    m[..., 2, 0] = 2 * (x * z - w * y)
    m[..., 2, 1] = 2 * (y * z + w * x)
    m[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def matrix_to_quat(m: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[..., 4]`` (w >= 0) from rotation matrices ``[..., 3, 3]``.

    Shepperd's method: the largest of the four diagonal combinations is used as pivot, so no
    branch divides by a small number.
    """
    m = np.asarray(m, dtype=float)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cand = np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], axis=-1)
    pivot = np.argmax(cand, axis=-1)
    q = np.empty(m.shape[:-2] + (4,))
    # pivot 0: w largest
    r = np.sqrt(np.maximum(1.0 + tr, _EPS))
    q0 = np.stack(
        [0.5 * r, (m[..., 2, 1] - m[..., 1, 2]) / (2 * r),
         (m[..., 0, 2] - m[..., 2, 0]) / (2 * r), (m[..., 1, 0] - m[..., 0, 1]) / (2 * r)], -1)
    r = np.sqrt(np.maximum(1.0 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2], _EPS))
    q1 = np.stack(
        [(m[..., 2, 1] - m[..., 1, 2]) / (2 * r), 0.5 * r,
         (m[..., 0, 1] + m[..., 1, 0]) / (2 * r), (m[..., 0, 2] + m[..., 2, 0]) / (2 * r)], -1)
    r = np.sqrt(np.maximum(1.0 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2], _EPS))
    q2 = np.stack(
        [(m[..., 0, 2] - m[..., 2, 0]) / (2 * r), (m[..., 0, 1] + m[..., 1, 0]) / (2 * r),
         0.5 * r, (m[..., 1, 2] + m[..., 2, 1]) / (2 * r)], -1)
    r = np.sqrt(np.maximum(1.0 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2], _EPS))
    q3 = np.stack(
        [(m[..., 1, 0] - m[..., 0, 1]) / (2 * r), (m[..., 0, 2] + m[..., 2, 0]) / (2 * r),
         (m[..., 1, 2] + m[..., 2, 1]) / (2 * r), 0.5 * r], -1)
    for k, qk in enumerate((q0, q1, q2, q3)):
        sel = pivot == k
        q[sel] = qk[sel]
    q = quat_normalize(q)
    return np.where(q[..., :1] < 0, -q, q)


def _check_order(order: str) -> tuple[int, int, int]:
    order_u = order.upper()
    if len(order_u) != 3 or set(order_u) != {"X", "Y", "Z"}:
        raise ValueError(
            f"Euler order must be three distinct axes from X, Y, Z such as 'ZXY'; got {order!r}"
        )
    return tuple(_AXES[c] for c in order_u)  # type: ignore[return-value]


def quat_from_axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Quaternions ``[..., 4]``: ``angle [...]`` radians about unit ``axis [..., 3]``."""
    axis = np.asarray(axis, dtype=float)
    half = 0.5 * np.asarray(angle, dtype=float)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)


def quat_about_axis(axis_index: int, angle: np.ndarray) -> np.ndarray:
    """Quaternions for rotations of ``angle [...]`` radians about the x (0), y (1) or z (2) axis."""
    angle = np.asarray(angle, dtype=float)
    q = np.zeros(angle.shape + (4,))
    q[..., 0] = np.cos(0.5 * angle)
    q[..., 1 + axis_index] = np.sin(0.5 * angle)
    return q


def euler_to_quat(angles: np.ndarray, order: str, degrees: bool = False) -> np.ndarray:
    """Quaternions ``[..., 4]`` from intrinsic Euler angles ``[..., 3]`` in ``order``.

    ``angles[..., k]`` is the angle about axis ``order[k]``;
    ``R = R_order[0] R_order[1] R_order[2]``.
    """
    axes = _check_order(order)
    a = np.asarray(angles, dtype=float)
    if degrees:
        a = np.deg2rad(a)
    q = quat_about_axis(axes[0], a[..., 0])
    q = quat_mul(q, quat_about_axis(axes[1], a[..., 1]))
    return quat_mul(q, quat_about_axis(axes[2], a[..., 2]))


def matrix_to_euler(m: np.ndarray, order: str, degrees: bool = False) -> np.ndarray:
    """Intrinsic Euler angles ``[..., 3]`` in ``order`` from rotation matrices ``[..., 3, 3]``.

    The middle angle lies in [-pi/2, pi/2]. At gimbal lock (middle angle +-pi/2, to 1e-12 rad)
    the last angle is set to 0 and the first absorbs the whole rotation about the shared axis.

    The middle angle is taken with ``arctan2`` (not ``arcsin``, which loses half the digits near
    +-pi/2), the last from the small entries, and the first from what remains of the matrix once
    the other two are undone, so the angles reproduce the rotation to rounding error also close
    to gimbal lock.
    """
    i, j, k = _check_order(order)
    m = np.asarray(m, dtype=float)
    s = 1.0 if (j - i) % 3 == 1 else -1.0  # +1 for cyclic orders (XYZ, YZX, ZXY)
    cos_b = np.hypot(m[..., i, i], m[..., i, j])
    b = np.arctan2(s * m[..., i, k], cos_b)
    lock = cos_b < 1e-12  # forcing c = 0 there costs at most pi * 1e-12 rad
    c = np.where(lock, 0.0, np.arctan2(-s * m[..., i, j], np.where(lock, 1.0, m[..., i, i])))
    # residual R_i(a) = M R_k(c)^T R_j(b)^T; its (k, j) and (j, j) entries are s sin a, cos a
    rk = quat_to_matrix(quat_about_axis(k, c))
    rj = quat_to_matrix(quat_about_axis(j, b))
    res = m @ np.swapaxes(rk, -1, -2) @ np.swapaxes(rj, -1, -2)
    a = np.arctan2(s * res[..., k, j], res[..., j, j])
    out = np.stack([a, b, c], axis=-1)
    return np.rad2deg(out) if degrees else out


def quat_to_euler(q: np.ndarray, order: str, degrees: bool = False) -> np.ndarray:
    """Intrinsic Euler angles ``[..., 3]`` in ``order`` from quaternions ``[..., 4]``."""
    return matrix_to_euler(quat_to_matrix(q), order, degrees=degrees)


def expmap_to_quat(v: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[..., 4]`` from exponential maps ``[..., 3]`` (exact near 0)."""
    v = np.asarray(v, dtype=float)
    theta = np.linalg.norm(v, axis=-1, keepdims=True)
    # sin(theta/2)/theta = 0.5 * sinc(theta / (2 pi)), smooth at theta = 0
    k = 0.5 * np.sinc(theta / (2.0 * np.pi))
    return np.concatenate([np.cos(0.5 * theta), k * v], axis=-1)


def quat_to_expmap(q: np.ndarray) -> np.ndarray:
    """Exponential maps ``[..., 3]`` with angle in [0, pi] from quaternions ``[..., 4]``."""
    q = quat_normalize(q)
    q = np.where(q[..., :1] < 0, -q, q)
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    theta = 2.0 * np.arctan2(s, q[..., :1])
    # theta / s -> 2 / w as s -> 0 (Taylor); safe because w ~ 1 there
    scale = np.where(s > 1e-8, theta / np.where(s > 1e-8, s, 1.0), 2.0 / q[..., :1])
    return scale * q[..., 1:]


def expmap_reparameterize(v: np.ndarray) -> np.ndarray:
    """Grassia's reparameterisation: the equivalent exponential map with angle at most pi.

    ``v`` with ``|v| > pi`` is replaced by ``v (1 - 2 pi / |v|)``, the same rotation turned the
    other way, so that maps never approach the singular shell ``|v| = 2 pi``.
    """
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    wrapped = np.mod(n + np.pi, 2 * np.pi) - np.pi  # the angle modulo 2 pi, in [-pi, pi)
    unit = np.where(n > _EPS, v / np.where(n > _EPS, n, 1.0), 0.0)
    return unit * wrapped


def expmap_continuous(v: np.ndarray, beyond_pi: float = 0.5, glitch: float = 1.0,
                      return_resets: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Continuity pass over time for exponential maps ``[F, ..., 3]`` (axis 0 is time).

    Each frame is replaced by the equivalent map ``n (theta + 2 pi k)`` nearest the previous
    (already corrected) frame, so that a training target never jumps by 2 pi. Two exceptions
    return to the principal map (angle <= pi), as Grassia's reparameterisation does: when the
    nearest map's angle would exceed pi by more than ``beyond_pi`` (towards the singular shell
    ``|v| = 2 pi`` the map is ill-conditioned: small turns become large jumps; the margin is a
    hysteresis so a joint hovering at pi does not switch back and forth), and when the rotation
    itself turns by more than ``glitch`` radians in one frame (a capture glitch: the map jumps
    there anyway, and restarting keeps it from staying on a far branch). The rotations are
    unchanged. With ``return_resets`` the flags ``[F, ...]`` of the frames that were reset are
    returned too.
    """
    v = np.array(v, dtype=float)
    resets = np.zeros(v.shape[:-1], dtype=bool)
    for t in range(1, v.shape[0]):
        prev = v[t - 1]
        principal = v[t].copy()
        theta = np.linalg.norm(v[t], axis=-1, keepdims=True)
        small = theta < 1e-9
        pn = np.linalg.norm(prev, axis=-1, keepdims=True)
        own = v[t] / np.where(small, 1.0, theta)
        axis = np.where(small, prev / np.where(pn > _EPS, pn, 1.0), own)
        proj = np.sum(axis * prev, axis=-1, keepdims=True)
        k = np.round((proj - theta) / (2.0 * np.pi))
        near = axis * (theta + 2.0 * np.pi * k)
        turn = np.linalg.norm(quat_to_expmap(quat_mul(quat_conj(expmap_to_quat(prev)),
                                                      expmap_to_quat(principal))), axis=-1)
        reset = (np.linalg.norm(near, axis=-1) > np.pi + beyond_pi) | (turn > glitch)
        v[t] = np.where(reset[..., None], principal, near)
        resets[t] = reset
    return (v, resets) if return_resets else v


def quat_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along time (axis 0) of ``[F, ..., 4]`` so consecutive dots are >= 0."""
    q = np.array(q, dtype=float)
    for t in range(1, q.shape[0]):
        flip = np.sum(q[t] * q[t - 1], axis=-1, keepdims=True) < 0
        q[t] = np.where(flip, -q[t], q[t])
    return q


def quat_slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation from ``a`` to ``b`` (``[..., 4]``) at fractions ``t [...]``."""
    a = quat_normalize(a)
    b = quat_normalize(b)
    t = np.asarray(t, dtype=float)[..., None]
    d = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(d < 0, -b, b)
    d = np.abs(d)
    omega = np.arccos(np.clip(d, -1.0, 1.0))
    so = np.sin(omega)
    near = so < 1e-8
    wa = np.where(near, 1.0 - t, np.sin((1.0 - t) * omega) / np.where(near, 1.0, so))
    wb = np.where(near, t, np.sin(t * omega) / np.where(near, 1.0, so))
    return quat_normalize(wa * a + wb * b)


def quat_yaw(q: np.ndarray) -> np.ndarray:
    """Heading angle ``[...]`` (radians, about +y) of rotations ``[..., 4]`` in a y-up world.

    The heading is the direction of the rotated local +z axis projected onto the ground plane,
    measured from +z towards +x.
    """
    f = quat_apply(q, np.array([0.0, 0.0, 1.0]))
    return np.arctan2(f[..., 0], f[..., 2])


def quat_from_yaw(yaw: np.ndarray) -> np.ndarray:
    """Rotations ``[..., 4]`` of ``yaw [...]`` radians about +y."""
    return quat_about_axis(1, yaw)


def quat_to_6d(q: np.ndarray) -> np.ndarray:
    """The continuous 6D rotation feature ``[..., 6]``: the first two matrix columns."""
    m = quat_to_matrix(q)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)
