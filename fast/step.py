"""A plan's frame on the compiled kernels: what ``stepper.py`` and ``Plan.pose`` call.

``prepare_frame`` packs a model's constants (the cycle's coefficients, the clock, the texture,
the FK order) once per plan; ``CompiledFrame`` then steps a phase model's agents in a handful
of calls whatever the batch: the clock (``frame.clock_step``), one per predictor bucket
(``Plan.predict_units``), the config with its velocity (``frame.phase_config``), the pose
(``frame.pose``) and the root (``frame.root``); ``CompiledFeet`` runs the crowd's foot lock
and root-from-feet step (``feet.py``); a one-shot action's end is ``oneshot.py``'s. Frame 0
(``phase_state.start``) stays NumPy.

Letters: N agents, J joints, Dc config entries.
"""

from __future__ import annotations

import numpy as np

from varimo.runtime import cycle as cy
from varimo.runtime import phase_state as ps
from varimo.runtime.footlock import HOLD_HEIGHTS
from varimo.runtime.model_data import ModelData
from varimo.runtime.recentre import recentred_joints

from . import feet as fr_feet
from . import frame as fr
from .oneshot import OneShotEnd

__all__ = ["CompiledFeet", "CompiledFrame", "prepare_feet", "prepare_frame"]

_NO_TEXTURE = np.zeros(0)


class CompiledFrame:
    """The compiled non-predictor steps of one model's frame (``prepare_frame``)."""

    def __init__(self, model: ModelData, levels: tuple[tuple[np.ndarray, np.ndarray], ...],
                 offsets: np.ndarray, start_root: np.ndarray | None = None) -> None:
        self.model = model
        self.n_joints = model.n_joints
        self.dc = model.config_mean.size
        self.offsets = np.ascontiguousarray(offsets, dtype=np.float64)
        self.order = np.concatenate([js for js, _ in levels] or [np.zeros(0)]).astype(np.int64)
        self.parents = np.concatenate([p for _, p in levels] or [np.zeros(0)]).astype(np.int64)
        ref = model.reference
        self.reference = np.ascontiguousarray(
            np.tile([1.0, 0.0, 0.0, 0.0], (self.n_joints, 1)) if ref is None else ref,
            dtype=np.float64)
        self.recentred = recentred_joints(ref).astype(np.int64)
        spec = model.phase
        self.end: OneShotEnd | None = None
        if spec is None:
            return
        clock = spec.clock
        self.kind = (fr.CYCLIC if clock.kind == cy.CYCLIC else
                     fr.HOLD if clock.end == "hold" else fr.REPEAT)
        fps = float(model.fps)
        # as Clock.advance computes them, so the OU step has the same constants
        a = float(np.exp(-1.0 / (clock.within_tau_s * fps))) if clock.within_tau_s > 0 else 0.0
        self.clock = (a, float(clock.within_sd * np.sqrt(1.0 - a * a)),
                      float(clock.log_rate_min), float(clock.log_rate_max),
                      float(clock.log_rate_mean), fps)
        self.coef = np.ascontiguousarray(spec.cycle.coef, dtype=np.float64)
        tex = spec.texture
        self.texture = (np.ascontiguousarray(tex, dtype=np.float64)
                        if tex is not None and np.any(tex > 0) else _NO_TEXTURE)
        self.modelled = np.ascontiguousarray(model.modelled, dtype=np.bool_)
        self.config_mean = np.ascontiguousarray(model.config_mean, dtype=np.float64)
        self.ds = 2 * self.dc + cy.PHASE_INPUTS
        #: a one-shot action's end (``oneshot.py``), None for a cyclic one
        self.end = (None if self.kind == fr.CYCLIC else
                    OneShotEnd(model, np.zeros((0, 0)) if start_root is None else start_root))

    def pose(self, config: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Plan.pose``: local rotations (N, J, 4) and heading positions (N, J, 3)."""
        cfg = np.ascontiguousarray(config, dtype=np.float64)
        n = cfg.shape[0]
        q, pos = np.empty((n, self.n_joints, 4)), np.empty((n, self.n_joints, 3))
        fr.pose(cfg, self.offsets, self.order, self.parents, self.reference, self.recentred, q, pos)
        return q, pos

    def advance(self, plan, s, case: int) -> tuple[np.ndarray, np.ndarray]:
        """``stepper.advance`` of a phase model's agents ``s`` (a ``State``, in place):
        the new config (N, Dc) and local rotations (N, J, 4)."""
        n, dc, ds = len(s.keys), self.dc, self.ds
        first = case == ps.START_CASE
        if first:
            ps.start(plan, s)
        else:
            before = np.empty(n)
            a, wz, lo, hi, mean, fps = self.clock
            fr.clock_step(s.hist, s.phase, s.log_rate, s.rate_mean, s.shift, s.variation,
                          s.keys, s.t, before, self.kind, a, wz, lo, hi, mean, fps, dc, ds,
                          ps.STREAM_CLOCK)
            plan.predict_units(ps.PHASE_CASE, s.hist, s.keys, s.t, s.variation, s.noise,
                               s.guard)
            if self.end is not None:
                self.end(s, before, self.kind, dc, ds)
        cfg = np.empty((n, dc))
        told = np.any(s.amp != 1.0)  # else the stand and weight are not read
        stand = plan.stand if told else self.config_mean
        weight = plan.stride_weight if told else self.config_mean
        fr.phase_config(s.hist, s.phase, s.log_rate, s.shift, s.amp, stand, weight, s.carry,
                        s.blend,
                        s.keys, s.t, s.variation, self.coef, self.kind, self.texture,
                        self.modelled,
                        self.config_mean, not first, self.clock[5], dc, ds,
                        ps.STREAM_TEXTURE, cfg)
        q = np.empty((n, self.n_joints, 4))
        fr.pose(cfg, self.offsets, self.order, self.parents, self.reference, self.recentred, q,
                s.pos)
        s.t += 1
        return cfg, q

    def root(self, s, cfg: np.ndarray, integrate: bool) -> tuple[np.ndarray, np.ndarray]:
        """``stepper.root_pose`` (``integrate``) or ``stepper.place``: world root translations
        (N, 3) and rotations (N, 4); ``s.yaw`` and ``s.ground`` move in place when
        integrating."""
        n = cfg.shape[0]
        trans, q = np.empty((n, 3)), np.empty((n, 4))
        fr.root(np.ascontiguousarray(cfg), s.yaw, s.ground, float(self.model.fps), integrate,
                trans, q)
        return trans, q


def prepare_frame(model: ModelData, levels: tuple[tuple[np.ndarray, np.ndarray], ...],
                  offsets: np.ndarray, start_root: np.ndarray | None = None) -> CompiledFrame:
    """The compiled frame of ``model`` with ``Plan``'s FK ``levels``, ``offsets`` (J, 3) and
    a phase model's ``start_root`` (``Plan.start_root``; a one-shot action's end draws it)."""
    return CompiledFrame(model, levels, offsets, start_root)


class CompiledFeet:
    """``footlock.FootLock``'s two steps on the compiled kernels (``feet.py``), with the
    lock's legs and constants packed once."""

    def __init__(self, lock) -> None:
        m = lock.model
        legs = lock.legs
        i64 = lambda v: np.asarray(v, dtype=np.int64)  # noqa: E731
        self.lock = lock
        self.fk = i64(lock.joints[1:])
        self.fk_parents = i64([int(m.skeleton.parents[j]) for j in lock.joints[1:]])
        self.offsets = np.ascontiguousarray(m.skeleton.offsets, dtype=np.float64)
        self.hip, self.knee = i64([g.hip for g in legs]), i64([g.knee for g in legs])
        self.ankle = i64([g.ankle for g in legs])
        self.hip_parent = i64([int(m.skeleton.parents[g.hip]) for g in legs])
        self.rest = np.array([g.rest_height for g in legs], dtype=np.float64)
        self.stance = np.array([g.stance_reach for g in legs], dtype=np.float64)
        self.shape = fr_feet.feet_shape()
        self.reach = np.ascontiguousarray(lock.reach, dtype=np.float64)
        self.toe = np.ascontiguousarray(lock.toes, dtype=np.float64)
        self.toe_height = np.array([g.toe_height for g in legs], dtype=np.float64)
        fps = float(m.fps)
        # the filter gains as FootLock computes them
        tau = max(lock.speed_s, 1.0 / fps)
        self.a_ankle = float(1.0 - np.exp(-1.0 / (tau * fps)))
        self.a_root = float(1.0 - np.exp(-1.0 / (lock.root_s * fps))) if lock.root_s > 0 else 1.0

    def apply(self, state, trans: np.ndarray, rots: np.ndarray, stands: np.ndarray) -> None:
        """``FootLock.apply``: ``rots`` (N, J, 4) and ``state`` changed in place."""
        m = self.lock.model
        fr_feet.lock_apply(np.ascontiguousarray(trans), rots, state.anchor, state.weight,
                           state.locked, state.contact, state.prev,
                           np.ascontiguousarray(stands, dtype=np.bool_), self.fk,
                           self.fk_parents,
                           self.offsets, self.hip, self.knee, self.ankle, self.hip_parent,
                           self.rest, self.reach, self.toe, self.a_ankle, float(m.fps),
                           float(m.contact_height), float(m.contact_speed),
                           float(self.lock.blend_frames), float(self.lock.release_frames),
                           self.stance, self.shape,
                           HOLD_HEIGHTS)

    def root_from_feet(self, state, yaw0, ground0, yaw1, ground1, pos0, pos1, rots1,
                       stance_speed: float) -> np.ndarray:
        """``FootLock.root_from_feet``: the new ground (N, 2)."""
        m = self.lock.model
        out = np.empty((len(yaw0), 2))
        f = np.ascontiguousarray
        fr_feet.root_step(state.velocity, state.toe, f(yaw0), f(ground0), f(yaw1),
                          f(ground1), f(pos0), f(pos1), f(rots1, dtype=np.float64), self.fk,
                          self.fk_parents,
                          self.offsets, self.ankle, self.rest, self.toe, self.toe_height,
                          float(m.contact_height), float(m.contact_speed), float(m.fps),
                          float(stance_speed),
                          float(m.stride_gain), float(m.root_grip), self.a_root, out)
        return out


def prepare_feet(lock) -> CompiledFeet:
    """The compiled steps of a ``footlock.FootLock`` with legs."""
    return CompiledFeet(lock)
