"""A planted crowd's steady frames in one compiled call: ``Crowd.step`` and ``record`` without
a Python step per kernel.

``planted_frames`` runs, for every frame and over all its agents, the kernels a planted phase
model's frame calls one by one from Python (``stepper.advance`` through ``step.CompiledFrame``,
then ``Crowd._advance_group``): the clock (``frame.clock_step``), every predictor bucket in the
plan's order (``kernel.predict_bucket``), the config (``frame.phase_config``), the pose
(``frame.pose``), a model's floor (``floor.floor_step``), the integrated root
(``frame.root``), the root moved with the stance foot (``feet.root_step``) and placed there,
and the foot lock (``feet.lock_apply``), with a one-shot action's end after the buckets
(``oneshot.after_the_end``) and its own turn after the root. The same kernels on the same
arrays in the same order: the frames are the same bits as stepping them one call at a time,
and an agent's bits still do not depend on the crowd. What it leaves to Python
(``runtime/fused.py``'s ``applies``) is what it does not do: the first frame, steering and
following.

A lone 10-s variant at 120 Hz called ~15 kernels per frame from Python, whose dispatch and
glue were half its time.

Letters: N agents, F frames, J joints, G legs, Dc config entries.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numba.typed import List

from varimo.runtime import phase_state as ps
from varimo.runtime.floor import STAND_SHARE, Floor
from varimo.runtime.footlock import HOLD_HEIGHTS, STANCE_SPEED

from . import feet as fr_feet
from . import frame as fr
from .floor import floor_step
from .kernel import predict_bucket
from .oneshot import NO_END, after_the_end

__all__ = ["PlantedRun", "planted_frames", "prepare_planted"]


@njit(nogil=True, cache=True)
def _buckets(buckets, hist, keys, t, variation, noise, hits):
    """Every bucket of the plan (``Plan.predict_units``) for all agents, in order."""
    n = hist.shape[0]
    for b in buckets:
        predict_bucket(b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], b[8], b[9], b[10],
                       b[11], b[12], b[13], b[14], b[15], b[16], b[17], b[18], b[19], b[20],
                       b[21], b[22], b[23], b[24], b[25], b[26], b[27], b[28], b[29], b[30],
                       b[31], b[32], b[33], b[34], hist, keys, t, variation, noise, hits, 0, n)


@njit(nogil=True, cache=True, error_model="numpy")
def planted_frames(n_frames, buckets, clock, kind, dc, ds, coef, texture, modelled,
                   config_mean, offsets, order, parents, reference, recentred, stand, weight,
                   feet_i, feet_f, feet_s, toe_off, fk, fk_parents, skel_offsets, shape,
                   hold, floored, f_coef, f_cyclic, f_feet, f_rest, f_band, f_legs, f_share,
                   e_keep, e_step, e_turn_s, e_coef, e_index, e_root, e_off, e_out, e_whiten,
                   e_unwhiten, e_limit, e_soft,
                   hist, pos, yaw, ground, keys, variation, t, phase, log_rate, rate_mean,
                   noise, guard, carry, blend, turn, shift, amp,
                   anchor, lweight, locked, contact, prev, velocity, toe,
                   trans_out, q_out, rots_out):
    """``n_frames`` steady planted frames of agents (N,) whose state (``State``'s fields) and
    lock state (``LockState``'s) are advanced in place; frame f goes to ``trans_out[f]``
    (N, 3), ``q_out[f]`` (N, 4) and ``rots_out[f]`` (N, J, 4) (root entry world). ``clock``
    is ``CompiledFrame.clock``; the lock's legs are ``feet_i`` (4, G: hip, knee, ankle, hip's
    parent), ``feet_f`` (4, G: rest height, reach, toe height, stance reach), ``toe_off``
    (G, 3) and the constants ``feet_s`` (``PlantedRun``); with ``floored``, the floor
    (``floor.floor_step``'s arguments ``f_*``); a one-shot action's end takes ``e_*``
    (``oneshot.OneShotEnd.args``). Returns ``n_frames``, or the index
    of the first frame with a non-finite value (written; the run stops there)."""
    n, jn = pos.shape[0], pos.shape[1]
    a, wz, lr_min, lr_max, lr_mean, fps = clock
    hip, knee, ankle, hip_parent = feet_i[0], feet_i[1], feet_i[2], feet_i[3]
    rest, reach, toe_height, stance = feet_f[0], feet_f[1], feet_f[2], feet_f[3]
    (a_ankle, a_root, height, speed_max, blend_frames, release_frames, gain, grip,
     stance_speed) = feet_s
    g = hip.shape[0]
    before = np.empty(n)
    pos0 = np.empty_like(pos)
    yaw0 = np.empty(n)
    ground0 = np.empty((n, 2))
    cfg = np.empty((n, dc))
    rots = np.empty((n, jn, 4))
    trans = np.empty((n, 3))
    qr = np.empty((n, 4))
    moved = np.empty((n, 2))
    stands = np.zeros((n, g), dtype=np.bool_)
    lower = np.zeros(n)  # the floor's shift of the shown root (``shift`` is the clock's)
    for f in range(n_frames):
        pos0[...] = pos
        yaw0[...] = yaw
        ground0[...] = ground
        fr.clock_step(hist, phase, log_rate, rate_mean, shift, variation, keys, t, before, kind,
                      a, wz, lr_min, lr_max, lr_mean, fps, dc, ds, ps.STREAM_CLOCK)
        _buckets(buckets, hist, keys, t, variation, noise, guard)
        if kind != fr.CYCLIC:
            after_the_end(hist, phase, before, variation, keys, t, blend, carry, turn, kind,
                          e_keep, e_step, e_turn_s, e_coef, e_index, e_root, e_off, e_out,
                          e_whiten, e_unwhiten, e_limit, e_soft, dc, ds)
        fr.phase_config(hist, phase, log_rate, shift, amp, stand, weight, carry, blend, keys, t,
                        variation, coef, kind, texture, modelled, config_mean, True, fps, dc,
                        ds, ps.STREAM_TEXTURE, cfg)
        fr.pose(cfg, offsets, order, parents, reference, recentred, rots, pos)
        for i in range(n):
            t[i] += 1
        if floored:  # the shown heights onto the floor, before the stance foot is picked
            floor_step(phase, pos, f_coef, f_cyclic, f_feet, f_rest, f_band, f_legs, f_share,
                       lower, stands)
        fr.root(cfg, yaw, ground, fps, True, trans, qr)
        if kind == fr.REPEAT:  # the action's own turn (``stepper.root_pose``)
            for i in range(n):
                turn[i] += yaw[i] - yaw0[i]
        fr_feet.root_step(velocity, toe, yaw0, ground0, yaw, ground, pos0, pos, rots, fk,
                          fk_parents, skel_offsets, ankle, rest, toe_off, toe_height, height,
                          speed_max, fps, stance_speed, gain, grip, a_root, moved)
        ground[...] = moved
        fr.root(cfg, yaw, ground, fps, False, trans, qr)
        for i in range(n):
            for c in range(4):
                rots[i, 0, c] = qr[i, c]
            trans[i, 1] -= lower[i]  # the shown root only
        fr_feet.lock_apply(trans, rots, anchor, lweight, locked, contact, prev, stands, fk,
                           fk_parents, skel_offsets, hip, knee, ankle, hip_parent, rest, reach,
                           toe_off, a_ankle, fps, height, speed_max, blend_frames, release_frames,
                           stance, shape, hold)
        trans_out[f] = trans
        q_out[f] = qr
        rots_out[f] = rots
        if not (np.isfinite(trans).all() and np.isfinite(rots).all()):
            return f
    return n_frames


class PlantedRun:
    """``planted_frames`` of one plan's phase model and foot lock, its constants packed once
    (``prepare_planted``)."""

    def __init__(self, plan) -> None:
        frame, feet = plan.frame, plan.footlock.compiled
        self.plan = plan
        self.frame = frame
        # a typed list: the dispatcher types it by its type alone, where a tuple of the buckets'
        # ~170 arrays took 40 us to type on every call
        self.buckets = List([k.args for stage in plan.compiled[ps.PHASE_CASE] for k in stage])
        self.feet_i = np.ascontiguousarray(
            np.stack([feet.hip, feet.knee, feet.ankle, feet.hip_parent]), dtype=np.int64)
        self.feet_f = np.ascontiguousarray(
            np.stack([feet.rest, feet.reach, feet.toe_height, feet.stance]), dtype=np.float64)
        m, lock = plan.model, plan.footlock
        self.feet_s = (feet.a_ankle, feet.a_root, float(m.contact_height),
                       float(m.contact_speed), float(lock.blend_frames),
                       float(lock.release_frames), float(m.stride_gain),
                       float(m.root_grip), float(STANCE_SPEED))
        self.feet = feet
        floor = Floor.of(m)
        self.floor = (False, np.zeros((0, 1)), False, np.zeros(0, dtype=np.int64), np.zeros(0),
                      0.0, np.zeros(0, dtype=np.int64), float(STAND_SHARE)) if floor is None else (
            True, *floor.kernel_args(lock.leg_feet))
        self.end = NO_END if frame.end is None else frame.end.args

    def run(self, s, lk, n_frames: int, trans_out: np.ndarray, q_out: np.ndarray,
            rots_out: np.ndarray) -> int:
        """``n_frames`` steady frames of agents ``s`` (a ``State``) with lock state ``lk``
        (both in place) into ``trans_out`` (F, N, 3), ``q_out`` (F, N, 4) and ``rots_out``
        (F, N, J, 4); returns ``n_frames``, or the index of the first frame with a non-finite
        value (``planted_frames``)."""
        f, feet, plan = self.frame, self.feet, self.plan
        told = np.any(s.amp != 1.0)  # else the stand and weight are not read
        stand = plan.stand if told else f.config_mean
        weight = plan.stride_weight if told else f.config_mean
        return planted_frames(
            int(n_frames), self.buckets, f.clock, f.kind, f.dc, f.ds, f.coef, f.texture,
            f.modelled, f.config_mean, f.offsets, f.order, f.parents, f.reference,
            f.recentred, stand, weight, self.feet_i, self.feet_f, self.feet_s, feet.toe,
            feet.fk, feet.fk_parents, feet.offsets, feet.shape, float(HOLD_HEIGHTS), *self.floor,
            *self.end,
            s.hist, s.pos, s.yaw, s.ground, s.keys, s.variation, s.t, s.phase, s.log_rate,
            s.rate_mean, s.noise, s.guard, s.carry, s.blend, s.turn, s.shift, s.amp,
            lk.anchor, lk.weight, lk.locked, lk.contact, lk.prev, lk.velocity, lk.toe,
            trans_out, q_out, rots_out)


def prepare_planted(plan) -> PlantedRun | None:
    """The planted run of ``plan`` (compiled, a phase model with legs), else None."""
    if (plan.frame is None or plan.model.phase is None
            or plan.footlock.compiled is None or not plan.footlock.legs):
        return None
    return PlantedRun(plan)
