"""Analytic two-bone inverse kinematics, batched (NumPy only).

For a chain hip (a) -> knee (b) -> ankle (c) and a target t for the ankle: the knee angle is set
by the law of cosines so that |t - a| is reachable, the chain is swung about the hip so that the
ankle lands on t (a target nearing full reach eased in, ``soft_reach``: then the ankle stops on
the hip-target line short of it, by at most ``SOFT_REACH / e`` of the leg for a target within
reach), and (optionally) the ankle keeps its world orientation. Rotations are applied
to the local rotations of the hip and the knee, so the result is still a pose of the same
skeleton (bone lengths unchanged).

Letters: ... any leading axes (frames, agents).
"""

from __future__ import annotations

import numpy as np

from .rotations import quat_apply, quat_conj, quat_from_axis_angle, quat_mul

__all__ = ["ACROSS", "FLIP", "MIN_FLEX", "SOFT_REACH", "prebend", "soft_reach", "two_bone_ik"]

_EPS = 1e-9


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, _EPS)


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(np.sum(_unit(u) * _unit(v), axis=-1), -1.0, 1.0))


#: the least forward flexion (radians) a knee is given before the IK bends it: a leg straight
#: or hyperextended by a degree or two has no reliable bend plane, and the IK bent such knees
#: backwards (20-cm knee pops in one frame on HDM05 hop take-offs)
MIN_FLEX = 0.05
#: a knee bent backwards (relative to the toes) by up to this is pre-bent in full, by twice
#: this not at all: a knee clearly bent in its own plane keeps it (toes turned out or pointing
#: down say little about where the knee points)
FLIP = 0.15
#: the share of the toes' direction across the leg from which it is trusted in full (half of
#: it: not at all): a foot pointing along the shank gives no direction
ACROSS = 0.4
#: the share of a chain's length over which a target nearing full reach is eased in
#: (``soft_reach``): near full reach the law of cosines turns a millimetre of target into
#: degrees of knee, and a planted knee snapped straight in one frame where a lock's anchor
#: neared the leg's reach
SOFT_REACH = 0.03


def soft_reach(d: np.ndarray, d0: np.ndarray, length: np.ndarray,
               soft: float = SOFT_REACH) -> np.ndarray:
    """The hip-to-ankle distance ``[...]`` the IK reaches for when its target is ``d`` away,
    for a chain of ``length`` whose ankle is now ``d0`` from its hip: ``d`` itself up to
    ``p = max(length (1 - soft), d0)``, then ``length - s exp(-(d - p) / s)`` with
    ``s = length - p``, continuous with slope 1 at p and never quite straight. A target at the
    ankle's own distance (after ``prebend``) is reached exactly, so a leg left as sampled and a
    leg solved for where it is agree. ``soft`` 0, or ``d0`` NaN: ``d``."""
    if soft <= 0:
        return d
    p = np.minimum(np.maximum(length * (1.0 - soft), d0), length * (1.0 - 1e-4))
    s = length - p
    return np.where(d > p, length - s * np.exp(-(np.maximum(d, p) - p) / s), d)


def prebend(a: np.ndarray, b: np.ndarray, c: np.ndarray, b_world: np.ndarray,
            b_local: np.ndarray, forward: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ankle ``c``, knee world and local rotations with a nearly straight knee flexed to
    ``MIN_FLEX`` towards ``forward`` ``[..., 3]`` (where the knee should point: the toes'
    direction), turning the shank about the axis normal to the hip-ankle line and
    ``forward``. The flexion is the signed angle from the thigh's direction to the shank's
    about that axis; the turn tapers to nothing for knees bent backwards by ``FLIP`` to
    ``2 FLIP`` and for toes within ``ACROSS`` of the leg's line, so it is continuous in the
    pose, and a knee already flexed forward never moves."""
    u = _unit(c - a)
    fu = _unit(forward)
    n = np.cross(fu, u)
    across = np.linalg.norm(n, axis=-1)
    n = n / np.maximum(across, _EPS)[..., None]
    th, sh = _unit(b - a), _unit(c - b)
    flex = np.arctan2(np.sum(np.cross(th, sh) * n, axis=-1), np.sum(th * sh, axis=-1))
    amount = (np.clip((flex + 2.0 * FLIP) / FLIP, 0.0, 1.0)
              * np.clip((across - 0.5 * ACROSS) / (0.5 * ACROSS), 0.0, 1.0)
              * np.maximum(MIN_FLEX - flex, 0.0))
    need = amount > 0.0
    if not np.any(need):
        return c, b_world, b_local
    turn = quat_from_axis_angle(n, amount)
    c_new = b + quat_apply(turn, c - b)
    bw = quat_mul(turn, b_world)
    bl = quat_mul(b_local, quat_mul(quat_conj(b_world), bw))
    sel = need[..., None]
    return np.where(sel, c_new, c), np.where(sel, bw, b_world), np.where(sel, bl, b_local)


def two_bone_ik(a: np.ndarray, b: np.ndarray, c: np.ndarray, t: np.ndarray,
                a_world: np.ndarray, b_world: np.ndarray, a_local: np.ndarray,
                b_local: np.ndarray, bend_axis: np.ndarray, forward: np.ndarray | None = None,
                soft: float = SOFT_REACH) -> tuple[np.ndarray, np.ndarray]:
    """New local rotations of the hip and knee that put the ankle on the target (near full
    reach: towards it, ``soft``).

    Args:
        a, b, c, t: ``[..., 3]`` world positions of hip, knee, ankle and the ankle's target.
        a_world, b_world: ``[..., 4]`` world rotations of hip and knee.
        a_local, b_local: ``[..., 4]`` their local rotations.
        bend_axis: ``[..., 3]`` fallback knee axis (world) for a straight leg, where the chain's
            own plane is undefined.
        forward: ``[..., 3]`` where the knee should point (``prebend``: a nearly straight knee
            is first flexed that way); None: the chain's own plane, whatever its side.
        soft: the share of the chain's length over which a target nearing full reach is
            eased in (``soft_reach``; 0: reached exactly up to full reach).

    Returns:
        new local rotations of the hip and the knee, ``[..., 4]`` each. With the knee rotation
        ``R1`` about the bend axis and the hip swing ``R2 R0``, the new world rotations are
        ``A' = R2 R0 A`` and ``B' = R2 R0 R1 B``, i.e. ``a' = a (A^-1 R2 R0 A)`` and
        ``b' = b (B^-1 R1 B)``.
    """
    if forward is not None:
        c, b_world, b_local = prebend(a, b, c, b_world, b_local, forward)
    lab = np.linalg.norm(b - a, axis=-1)
    lcb = np.linalg.norm(c - b, axis=-1)
    lat = np.clip(soft_reach(np.linalg.norm(t - a, axis=-1), np.linalg.norm(c - a, axis=-1),
                             lab + lcb, soft), 1e-4, (lab + lcb) * (1 - 1e-4))
    ac_ab0 = _angle(c - a, b - a)
    ba_bc0 = _angle(a - b, c - b)
    ac_ab1 = np.arccos(np.clip((lcb ** 2 - lab ** 2 - lat ** 2) / (-2 * lab * lat), -1, 1))
    ba_bc1 = np.arccos(np.clip((lat ** 2 - lab ** 2 - lcb ** 2) / (-2 * lab * lcb), -1, 1))
    axis0 = np.cross(c - a, b - a)
    straight = np.linalg.norm(axis0, axis=-1, keepdims=True) < 1e-6 * np.maximum(
        lab, 1e-9)[..., None] ** 2
    axis0 = _unit(np.where(straight, bend_axis, axis0))
    r0 = quat_from_axis_angle(axis0, ac_ab1 - ac_ab0)
    r1 = quat_from_axis_angle(axis0, ba_bc1 - ba_bc0)
    axis1 = np.cross(c - a, t - a)
    n1 = np.linalg.norm(axis1, axis=-1, keepdims=True)
    axis1 = np.where(n1 > 1e-12, axis1 / np.maximum(n1, 1e-12), axis0)
    r2 = quat_from_axis_angle(axis1, _angle(c - a, t - a))
    swing = quat_mul(r2, r0)
    a_new = quat_mul(a_local, quat_mul(quat_conj(a_world), quat_mul(swing, a_world)))
    b_new = quat_mul(b_local, quat_mul(quat_conj(b_world), quat_mul(r1, b_world)))
    return a_new, b_new
