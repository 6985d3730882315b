"""The crowd's feet, compiled: ``footlock.FootLock.apply`` and ``root_from_feet``, agent by agent.

``lock_apply`` is one frame of the causal foot lock: FK of the legs and their ancestors
(``kinematics.forward_kinematics``), the per-leg state machine (contact, anchor, reach, weight,
target), then ``postprocess.solve_legs``: the toe cleared of the floor (``_lift_toe``) and
two-bone IK (``ik.two_bone_ik``). ``root_step`` is ``FootLock.stance_step`` and
``root_from_feet``: the root's ground step blended towards the one that keeps the stance foot
still, low-passed. The formulas are the NumPy ones term by term (see those functions for the
reasons); every sum runs over one agent's legs in order, so an agent's bits do not depend on
the batch.

Letters: N agents, G legs, J joints, K joints of the legs' FK.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from varimo.runtime import ik, postprocess

from . import scalar as sc

__all__ = ["feet_shape", "lock_apply", "root_step"]


def feet_shape() -> np.ndarray:
    """``lock_apply``'s ``shape``: ``postprocess.STEEP``, ``ik.MIN_FLEX``, ``FLIP``,
    ``ACROSS``, ``SOFT_REACH``, read when called (once per ``CompiledFeet``)."""
    return np.array([*postprocess.STEEP, ik.MIN_FLEX, ik.FLIP, ik.ACROSS, ik.SOFT_REACH],
                    dtype=np.float64)


@njit(**sc.OPT)
def _prebend(a, b, c, b_world, b_local, fwd, min_flex, flip, across_min):
    """``ik.prebend`` of one leg: the ankle and the knee's world and local rotations with a
    nearly straight knee flexed to ``min_flex`` (``ik.MIN_FLEX``; ``flip``, ``across_min``:
    ``ik.FLIP``, ``ik.ACROSS``) towards ``fwd``."""
    u = sc.unit(sc.sub(c, a))
    fu = sc.unit(fwd)
    n = sc.cross(fu, u)
    across = sc.norm(n)
    m = max(across, 1e-9)
    n = (n[0] / m, n[1] / m, n[2] / m)
    th, sh = sc.unit(sc.sub(b, a)), sc.unit(sc.sub(c, b))
    x = sc.cross(th, sh)
    flex = math.atan2(x[0] * n[0] + x[1] * n[1] + x[2] * n[2],
                      th[0] * sh[0] + th[1] * sh[1] + th[2] * sh[2])
    amount = (sc.clip((flex + 2.0 * flip) / flip, 0.0, 1.0)
              * sc.clip((across - 0.5 * across_min) / (0.5 * across_min), 0.0, 1.0)
              * max(min_flex - flex, 0.0))
    if not amount > 0.0:
        return c, b_world, b_local
    turn = sc.axis_angle(n, amount)
    d = sc.qapply(turn, sc.sub(c, b))
    bw = sc.qmul(turn, b_world)
    bl = sc.qmul(b_local, sc.qmul(sc.conj(b_world), bw))
    return (b[0] + d[0], b[1] + d[1], b[2] + d[2]), bw, bl


@njit(**sc.OPT)
def _soft_reach(d, d0, length, soft):
    """``ik.soft_reach`` of one chain."""
    if soft <= 0.0 or d0 != d0:  # NumPy's maximum keeps a NaN, and d > NaN is False
        return d
    p = min(max(length * (1.0 - soft), d0), length * (1.0 - 1e-4))
    if not d > p:
        return d
    s = length - p
    return length - s * math.exp(-(d - p) / s)


@njit(**sc.OPT)
def _two_bone(a, b, c, t, a_world, b_world, a_local, b_local, bend, fwd, min_flex, flip,
              across_min, soft):
    """``ik.two_bone_ik`` of one leg (with ``forward`` ``fwd`` and ``soft``; the rest
    ``_prebend``'s): new local rotations of hip and knee."""
    c, b_world, b_local = _prebend(a, b, c, b_world, b_local, fwd, min_flex, flip, across_min)
    lab = sc.norm(sc.sub(b, a))
    lcb = sc.norm(sc.sub(c, b))
    lat = sc.clip(_soft_reach(sc.norm(sc.sub(t, a)), sc.norm(sc.sub(c, a)), lab + lcb, soft),
                  1e-4, (lab + lcb) * (1 - 1e-4))
    ca, ba, ab, cb, ta = sc.sub(c, a), sc.sub(b, a), sc.sub(a, b), sc.sub(c, b), sc.sub(t, a)
    ac_ab0 = sc.angle(ca, ba)
    ba_bc0 = sc.angle(ab, cb)
    ac_ab1 = math.acos(sc.clip((lcb * lcb - lab * lab - lat * lat) / (-2 * lab * lat), -1, 1))
    ba_bc1 = math.acos(sc.clip((lat * lat - lab * lab - lcb * lcb) / (-2 * lab * lcb), -1, 1))
    axis0 = sc.cross(ca, ba)
    lim = max(lab, 1e-9)
    if sc.norm(axis0) < 1e-6 * (lim * lim):
        axis0 = bend
    axis0 = sc.unit(axis0)
    r0 = sc.axis_angle(axis0, ac_ab1 - ac_ab0)
    r1 = sc.axis_angle(axis0, ba_bc1 - ba_bc0)
    axis1 = sc.cross(ca, ta)
    n1 = sc.norm(axis1)
    if n1 > 1e-12:
        axis1 = (axis1[0] / n1, axis1[1] / n1, axis1[2] / n1)
    else:
        axis1 = axis0
    r2 = sc.axis_angle(axis1, sc.angle(ca, ta))
    swing = sc.qmul(r2, r0)
    a_new = sc.qmul(a_local, sc.qmul(sc.conj(a_world), sc.qmul(swing, a_world)))
    b_new = sc.qmul(b_local, sc.qmul(sc.conj(b_world), sc.qmul(r1, b_world)))
    return a_new, b_new


@njit(**sc.OPT)
def _lift_toe(target, foot, off, stance, steep_hi, steep_lo):
    """``postprocess._lift_toe`` of one leg: the ankle target ``target`` (3,) raised in place
    and the foot's world rotation returned, with the toe tip (at ``off`` from the ankle) at or
    above the floor (``stance``: the leg's stance reach; ``steep_hi``, ``steep_lo``:
    ``postprocess.STEEP``)."""
    length = sc.norm(off)
    d = sc.qapply(foot, off)
    if not (target[1] + d[1] < 0.0 and length > 1e-6):
        return foot
    fn = math.sqrt(d[0] * d[0] + d[2] * d[2])
    reach = fn / length / max(stance, 1e-3)
    pitch = sc.clip((reach - steep_lo) / (steep_hi - steep_lo), 0.0, 1.0)
    deficit = -(target[1] + d[1])
    target[1] = target[1] + (1.0 - pitch) * deficit
    if not pitch > 0.0:
        return foot
    y_new = sc.clip(-target[1], -length, length)
    hx, hz = d[0] / max(fn, 1e-9), d[2] / max(fn, 1e-9)
    r = math.sqrt(max(length * length - y_new * y_new, 0.0))
    a = (d[0] / length, d[1] / length, d[2] / length)
    b = (hx * r / length, y_new / length, hz * r / length)
    c = sc.cross(a, b)
    q = (1.0 + (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]), c[0], c[1], c[2])
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    q = (q[0] / n, q[1] / n, q[2] / n, q[3] / n) if n > 1e-12 else (1.0, 0.0, 0.0, 0.0)
    return sc.qmul(q, foot)


@njit(**sc.OPT)
def lock_apply(trans, rots, anchor, weight, locked, contact, prev, stands, fk, fk_parents,
               offsets, hip, knee, ankle, hip_parent, rest, reach, toe, a, fps, height, speed_max,
               blend_frames, release_frames, stance, shape, hold):
    """``FootLock.apply`` for agents (N,): world root translations ``trans`` (N, 3), local
    rotations ``rots`` (N, J, 4) (root entry world) changed in place, the lock state
    (``anchor`` (N, G, 2), ``weight``, ``locked``, ``contact`` (N, G), ``prev`` (N, G, 3))
    advanced; ``stands`` (N, G): legs in contact near the floor whatever their speed, a lock
    held only by that let go ``hold`` contact heights from its anchor
    (``footlock.HOLD_HEIGHTS``). ``fk``
    (K,) the joints to FK after the root, parents ``fk_parents``; per leg ``hip``, ``knee``,
    ``ankle``, ``hip_parent``, ``rest`` height, ``reach``, ``toe`` offset (G, 3); ``a`` the
    ankle filter's gain; the weight ramps in over ``blend_frames`` and out over
    ``release_frames``; ``stance`` (G,) the legs' stance reach; ``shape`` (6,) the toe
    lift's, knee pre-bend's and soft reach's constants (``feet_shape``), passed in rather
    than read as globals, which Numba's disk cache would keep from before a change."""
    n_j = rots.shape[1]
    n_g = hip.shape[0]
    pos = np.empty((n_j, 3))
    wr = np.empty((n_j, 4))
    target = np.empty((n_g, 3))
    held = np.empty((n_g, 3))
    for n in range(trans.shape[0]):
        for i in range(4):
            wr[0, i] = rots[n, 0, i]
        for i in range(3):
            pos[0, i] = trans[n, i]
        for k in range(fk.shape[0]):
            _fk_step(rots[n], offsets, fk[k], fk_parents[k], pos, wr)
        for g in range(n_g):
            ank = sc.v(pos, ankle[g])
            dx, dz = ank[0] - prev[n, g, 0], ank[2] - prev[n, g, 2]
            speed = math.sqrt(dx * dx + dz * dz) * a * fps
            slow = speed < speed_max
            stood = stands[n, g] and speed == speed  # NaN: no speed yet
            con = ank[1] < rest[g] + height and (slow or stood)
            w = weight[n, g]
            # a contact begins, or a standing foot let go is shown where it is sampled again
            start = con and (not contact[n, g] or (stands[n, g] and not locked[n, g]
                                                   and w == 0.0))
            if start:  # anchor where the foot is shown
                anchor[n, g, 0] = (1.0 - w) * ank[0] + w * anchor[n, g, 0]
                anchor[n, g, 1] = (1.0 - w) * ank[2] + w * anchor[n, g, 1]
            an3 = (anchor[n, g, 0], rest[g], anchor[n, g, 1])
            in_reach = sc.norm(sc.sub(an3, sc.v(pos, hip[g]))) < reach[g]
            ax, az = ank[0] - anchor[n, g, 0], ank[2] - anchor[n, g, 1]
            drifted = stood and not slow and math.sqrt(ax * ax + az * az) >= hold * height
            locked[n, g] = con and in_reach and not drifted and (locked[n, g] or start)
            contact[n, g] = con
            w = sc.clip(w + (1.0 / blend_frames if locked[n, g] else -1.0 / release_frames),
                        0.0, 1.0)
            weight[n, g] = w
            for i in range(3):  # the free foot's target (never below the floor) and the lock's
                target[g, i] = ank[i]
                held[g, i] = an3[i]
            if target[g, 1] < rest[g]:
                target[g, 1] = rest[g]
            for i in range(3):
                pv = prev[n, g, i]
                prev[n, g, i] = ank[i] if math.isnan(pv) else pv + a * (ank[i] - pv)
        for g in range(n_g):  # postprocess.solve_legs: the legs are disjoint chains
            w = weight[n, g]
            free = _solve_leg(n, g, target, rots, pos, wr, hip, knee, ankle, hip_parent, toe,
                              stance, shape, w < 1.0)
            lock = _solve_leg(n, g, held, rots, pos, wr, hip, knee, ankle, hip_parent, toe,
                              stance, shape, w > 0.0)
            for k, j in enumerate((hip[g], knee[g], ankle[g])):
                # the two solutions blended by the lock's weight (FootLock.apply)
                q = free[k] if w <= 0.0 else lock[k] if w >= 1.0 else sc.slerp(free[k],
                                                                                 lock[k], w)
                for i in range(4):
                    rots[n, j, i] = q[i]
            if 0.0 < w < 1.0:
                _floor_blend(n, g, rots, pos, wr, offsets, hip, knee, ankle, hip_parent, rest,
                             toe, stance, shape, target)


@njit(**sc.OPT)
def _fk_step(local, offsets, j, p, pos, wr):
    """Joint j's world rotation and position (``pos`` (J, 3), ``wr`` (J, 4), in place) from its
    parent p's and its local rotation ``local[j]``."""
    qp = sc.q(wr, p)
    wr[j, 0], wr[j, 1], wr[j, 2], wr[j, 3] = sc.qmul(qp, sc.q(local, j))
    d = sc.qapply(qp, sc.v(offsets, j))
    pos[j, 0], pos[j, 1], pos[j, 2] = pos[p, 0] + d[0], pos[p, 1] + d[1], pos[p, 2] + d[2]


@njit(**sc.OPT)
def _floor_blend(n, g, rots, pos, wr, offsets, hip, knee, ankle, hip_parent, rest, toe, stance,
                 shape, target):
    """A blended leg g of agent n whose ankle dips under its rest height lifted onto it
    (``FootLock.apply``): the leg's FK from its hip, then one more solve (``target`` (G, 3)
    scratch; ``pos``, ``wr`` updated for the leg)."""
    h, kn, an = hip[g], knee[g], ankle[g]
    for j, p in ((h, hip_parent[g]), (kn, h), (an, kn)):
        _fk_step(rots[n], offsets, j, p, pos, wr)
    if not pos[an, 1] < rest[g]:
        return
    target[g, 0], target[g, 1], target[g, 2] = pos[an, 0], rest[g], pos[an, 2]
    lifted = _solve_leg(n, g, target, rots, pos, wr, hip, knee, ankle, hip_parent, toe, stance,
                        shape, True)
    for k, j in enumerate((h, kn, an)):
        for i in range(4):
            rots[n, j, i] = lifted[k][i]


@njit(**sc.OPT)
def _solve_leg(n, g, target, rots, pos, wr, hip, knee, ankle, hip_parent, toe, stance, shape,
               needed):
    """``postprocess.solve_legs`` for leg g of agent n towards ``target[g]`` (raised in place
    by the toe lift): the new local rotations of its hip, knee and ankle (the current ones when
    its ankle is on the target and its toe clear, or when not ``needed``)."""
    keep = (sc.q(rots[n], hip[g]), sc.q(rots[n], knee[g]), sc.q(rots[n], ankle[g]))
    if not needed:
        return keep
    ank = sc.v(pos, ankle[g])
    foot0 = sc.q(wr, ankle[g])
    foot = _lift_toe(target[g], foot0, sc.v(toe, g), stance[g], shape[0], shape[1])
    tg = sc.v(target, g)
    moved = sc.norm(sc.sub(tg, ank)) > 1e-7
    for i in range(4):
        moved = moved or abs(foot[i] - foot0[i]) > 1e-9
    if not moved:
        return keep
    hip_w = sc.q(wr, hip[g])
    bend = sc.qapply(hip_w, (1.0, 0.0, 0.0))
    a_new, b_new = _two_bone(sc.v(pos, hip[g]), sc.v(pos, knee[g]), ank, tg, hip_w,
                             sc.q(wr, knee[g]), keep[0], keep[1], bend,
                             sc.qapply(foot0, sc.v(toe, g)), shape[2], shape[3], shape[4],
                             shape[5])
    knee_w = sc.qmul(sc.qmul(sc.q(wr, hip_parent[g]), a_new), b_new)
    return (a_new, b_new, sc.qmul(sc.conj(knee_w), foot))


@njit(**sc.OPT)
def _low(height, standing, contact_height):
    """``FootLock._low``: how low a point at ``height`` is against its ``standing`` one."""
    return sc.clip((standing + contact_height - height) / (0.5 * contact_height), 0.0, 1.0)


@njit(**sc.OPT)
def root_step(velocity, toe_prev, yaw0, ground0, yaw1, ground1, pos0, pos1, rots1, fk,
              fk_parents, offsets, ankle, rest, toe, toe_height, height, speed_max, fps,
              stance_speed, gain, grip, a, out):
    """``FootLock.root_from_feet`` for agents (N,): the new ground ``out`` (N, 2); the
    smoothed ``velocity`` (N, 2) and the previous toe tips ``toe_prev`` (N, G, 3) updated in
    place. ``rots1`` (N, J, 4) the new frame's local rotations (root entry its tilt), whose FK
    over ``fk`` (parents ``fk_parents``) places the toes; per leg ``ankle``, ``rest``, ``toe``
    offset (G, 3) and ``toe_height``; ``height`` and ``speed_max`` the model's contact
    height and speed; ``gain`` and ``grip`` the model's stride gain and root grip, ``a`` the
    velocity filter's gain."""
    n_g = ankle.shape[0]
    step = np.empty((n_g, 2))
    u = np.empty(n_g)
    low = np.empty(n_g)
    n_j = rots1.shape[1]
    pos = np.zeros((n_j, 3))
    wr = np.empty((n_j, 4))
    for n in range(yaw0.shape[0]):
        for i in range(4):
            wr[0, i] = rots1[n, 0, i]
        for k in range(fk.shape[0]):
            _fk_step(rots1[n], offsets, fk[k], fk_parents[k], pos, wr)
        c0, s0 = math.cos(yaw0[n]), math.sin(yaw0[n])
        c1, s1 = math.cos(yaw1[n]), math.sin(yaw1[n])
        mx, mz = ground1[n, 0] - ground0[n, 0], ground1[n, 1] - ground0[n, 1]
        u_min = math.inf
        for g in range(n_g):
            k = ankle[g]
            d = sc.qapply(sc.q(wr, k), sc.v(toe, g))
            t1 = (pos1[n, k, 0] + d[0], pos1[n, k, 1] + d[1], pos1[n, k, 2] + d[2])
            t0 = (toe_prev[n, g, 0], toe_prev[n, g, 1], toe_prev[n, g, 2])
            if math.isnan(t0[0]) or math.isnan(t0[1]) or math.isnan(t0[2]):
                # before the first step the toe moved with the ankle
                t0 = (t1[0] - pos1[n, k, 0] + pos0[n, k, 0], t1[1] - pos1[n, k, 1]
                      + pos0[n, k, 1], t1[2] - pos1[n, k, 2] + pos0[n, k, 2])
            for i in range(3):
                toe_prev[n, g, i] = t1[i]
            low_a = _low(pos1[n, k, 1], rest[g], height)
            rise = (pos1[n, k, 1] - pos0[n, k, 1]) * fps
            gate = sc.clip(1.0 - rise / speed_max, 0.0, 1.0) if speed_max > 0 else 0.0
            low_t = _low(t1[1], toe_height[g], height) * gate
            share = low_t / max(low_a + low_t, 1e-300) if low_t > 0 else 0.0
            # FootLock.stance_step: the point the foot stands on, between ankle and toe
            x0 = pos0[n, k, 0] + share * (t0[0] - pos0[n, k, 0])
            z0 = pos0[n, k, 2] + share * (t0[2] - pos0[n, k, 2])
            x1 = pos1[n, k, 0] + share * (t1[0] - pos1[n, k, 0])
            z1 = pos1[n, k, 2] + share * (t1[2] - pos1[n, k, 2])
            # steering.rotate_xz of both frames' points: the step that keeps the foot still
            step[g, 0] = (c0 * x0 + s0 * z0) - (c1 * x1 + s1 * z1)
            step[g, 1] = (-s0 * x0 + c0 * z0) - (-s1 * x1 + c1 * z1)
            ex, ez = mx - step[g, 0], mz - step[g, 1]
            u[g] = math.sqrt(ex * ex + ez * ez) * fps
            # np.maximum's: a NaN kept
            low[g] = low_t if (low_t > low_a or math.isnan(low_t)) else low_a
            if low[g] > 0 and not u[g] >= u_min:  # min, a NaN kept
                u_min = u[g]
        if not math.isfinite(u_min):
            u_min = 0.0
        total = 0.0
        for g in range(n_g):  # a softmin of u over the low feet
            uu = u[g] if low[g] > 0 else u_min
            u[g] = low[g] * math.exp(-(uu - u_min) / stance_speed)
            total += u[g]
        total = max(total, 1e-300)
        sx = sz = c = 0.0
        for g in range(n_g):
            pick = u[g] / total
            sx += pick * step[g, 0]
            sz += pick * step[g, 1]
            c += pick * low[g]
        c = c * grip
        for i, s in ((0, sx), (1, sz)):
            feet = ground0[n, i] + gain * s
            v = ((1.0 - c) * ground1[n, i] + c * feet - ground0[n, i]) * fps
            pv = velocity[n, i]
            if not math.isnan(pv):
                v = pv + a * (v - pv)
            velocity[n, i] = v
            out[n, i] = ground0[n, i] + v / fps
