"""Foot locking for streamed frames: section 6's foot cleanup, one frame at a time (NumPy only).

``postprocess.clean_feet`` sees a whole clip: it finds each contact from its first to its last
frame and ramps the lock in before the foot lands. A crowd streams frames, so the lock here is
causal, a small state machine per agent and leg:

- contact: the sampled ankle is within the model's ``contact_height`` of its rest height and
  moves over the ground slower than ``contact_speed`` (the thresholds learned from the takes,
  as offline; the speed is measured against the previous frame's sampled ankle);
- when a contact starts, the lock's anchor is set where the foot is shown at that frame (so a
  foot that lands again while still blending out does not jump), on the floor; the lock holds
  while the contact lasts;
- the lock weight w ramps up by 1 / ``blend_frames`` a frame while in contact and down by
  1 / ``release_frames`` after it (longer: a foot let go at take-off lags where the model has
  its swing leg, and a short release snapped the knee across the gap); two-bone IK puts the
  ankle on the anchor (``postprocess.solve_legs``: bone lengths unchanged, the foot keeps its
  sampled world orientation, toe above the floor, a target nearing the leg's full reach eased
  in by ``ik.soft_reach``) and, for the free leg, on its sampled place never below its rest
  height, and the shown hip, knee and ankle rotations are the two solutions blended by w
  (slerp);
- a lock is let go early when the anchor is out of the leg's reach (the root walked on faster
  than the stride), as the IK could only drag the foot; it is not taken again before the next
  contact;
- a foot the takes stand on at the agent's phase (``stands``, ``floor.Floor.stands``) is in
  contact near the floor whatever its speed; a lock held only by that lets go once the
  sampled foot is ``HOLD_HEIGHTS`` contact heights from its anchor, and once it has faded out
  the foot is anchored afresh where it is sampled.

Root from the feet (``root_from_feet``, on by default in ``Crowd``): the model samples the root's
ground velocity and the legs with separate predictors, and on the CMU walks they disagree (the
root goes ~1.3 m/s while the legs' strides carry ~0.6 m/s), so sampled feet glide and no lock
can hold them. Each frame the root's ground step is therefore blended
towards the step that keeps the stance foot still in the world:
``g' = g + R(yaw) p_prev - R(yaw') p_now`` for the heading-frame positions of the point foot k
stands on (the model's turn included): its ankle, its toe tip, or between them in proportion to
how low each is. A point's ``low`` is 1 up to half the ``contact_height`` above its standing
height (the ankle's rest height, the toe's measured on the mean action) and falls to 0 at it;
the toe's counts only while the heel rises slower than the ``contact_speed`` (a squat stands on
its toes, a stride's push-off is left to the ankle), and the foot's ``low_k`` is the larger of
the two. The stance foot is picked softly: foot k weighs
``low_k * exp(-(u_k - u_min) / stance_speed)``, normalised over the feet, where ``u_k`` is
the ground speed foot k would have with the sampled root step (the stance foot is the one that
would move least); the blend is the picked feet's ``low`` times the model's ``root_grip``
(the takes' mean stance weight: 1 on a walk, ~0.5 on a run), so in flight (no foot low) the
root moves as sampled. The heading stays the model's (steering turns it separately, about the same
stance foot).

Only the displayed rotations and the root path change: the model's state, and so the agent's
future, is what it sampled. Every operation is elementwise over agents, so an agent's locked
frames do not depend on the crowd it is stepped in.

Letters: N agents, G legs, J joints.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from . import backend as bk
from .kinematics import forward_kinematics, with_ancestors
from .model_data import ModelData
from .postprocess import Leg, legs_of, solve_legs, stance_legs, toe_offset
from .rotations import quat_apply, quat_mul, quat_slerp
from .steering import rotate_xz

__all__ = ["HOLD_HEIGHTS", "STANCE_SPEED", "FootLock", "LockState"]

#: how far (in contact heights) a standing foot's sampled place may drift from its lock's
#: anchor before the lock lets go (``FootLock.apply``)
HOLD_HEIGHTS = 1.0
#: the stance pick's speed scale, m/s (``stance_step``'s ``stance_speed``)
STANCE_SPEED = 0.3


def _on_floor(p: np.ndarray, rest: np.ndarray) -> np.ndarray:
    """Positions ``p`` (N, G, 3) raised to at least each leg's ``rest`` height (G,)."""
    out = p.copy()
    out[..., 1] = np.maximum(p[..., 1], rest)
    return out


def _chains(parents: np.ndarray, legs: tuple[Leg, ...]
            ) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """``FootLock.chains``: the legs' joints from the root down to each ankle, grouped by
    length so each group is one array."""
    by_depth: dict[int, list[tuple[int, list[int]]]] = {}
    for k, g in enumerate(legs):
        chain, j = [], g.ankle
        while j >= 0:
            chain.append(j)
            j = int(parents[j])
        by_depth.setdefault(len(chain), []).append((k, chain[::-1]))
    return tuple((np.array([k for k, _ in group]), np.array([c for _, c in group]))
                 for group in by_depth.values())


@dataclass
class LockState:
    """Per agent and leg: ``anchor`` (N, G, 2) ground (x, z) of the lock, ``weight`` (N, G)
    in [0, 1], ``locked`` (N, G), the previous frame's ``contact`` (N, G) and the low-passed
    sampled ankle ``prev`` (N, G, 3) (NaN
    before an agent's first shown frame: no speed, so no contact); per agent the root's
    smoothed ground ``velocity`` (N, 2) (m/s, NaN before its first step) and the previous
    sampled frame's heading-frame toe tips ``toe`` (N, G, 3) (NaN before it)."""

    anchor: np.ndarray
    weight: np.ndarray
    locked: np.ndarray
    contact: np.ndarray
    prev: np.ndarray
    velocity: np.ndarray
    toe: np.ndarray

    @classmethod
    def empty(cls, n: int, g: int) -> LockState:
        return cls(np.zeros((n, g, 2)), np.zeros((n, g)), np.zeros((n, g), dtype=bool),
                   np.zeros((n, g), dtype=bool), np.full((n, g, 3), np.nan),
                   np.full((n, 2), np.nan), np.full((n, g, 3), np.nan))

    def take(self, idx) -> LockState:
        """Rows ``idx``: copies for an index array, views for a slice."""
        return LockState(self.anchor[idx], self.weight[idx], self.locked[idx],
                         self.contact[idx], self.prev[idx], self.velocity[idx],
                         self.toe[idx])

    def put(self, idx, other: LockState, n: int | None = None) -> None:
        """Write the first ``n`` rows of ``other`` (all by default) into rows ``idx``."""
        for name in ("anchor", "weight", "locked", "contact", "prev", "velocity", "toe"):
            getattr(self, name)[idx] = getattr(other, name)[:n]

    def release(self, rows: np.ndarray) -> None:
        """Forget rows ``rows`` (a mask or indices): locks let go, no speed history (an agent
        re-placed elsewhere starts its feet afresh)."""
        self.weight[rows] = 0.0
        self.locked[rows] = False
        self.contact[rows] = False
        self.prev[rows] = np.nan
        self.velocity[rows] = np.nan
        self.toe[rows] = np.nan


@dataclass(frozen=True)
class FootLock:
    """A model's legs and thresholds, built once (``FootLock.build``)."""

    model: ModelData
    legs: tuple[Leg, ...]
    joints: tuple[int, ...]
    reach: np.ndarray
    #: the legs' toe tip offsets (G, 3) in their ankles' frames (0 without a toe)
    toes: np.ndarray
    #: the legs grouped by depth: per group its legs (G',) and their chains (G', D) of joints
    #: from the root to the ankle
    chains: tuple[tuple[np.ndarray, np.ndarray], ...]
    blend_frames: int
    release_frames: int
    speed_s: float
    root_s: float
    #: with the compiled backend, ``varimo.fast.CompiledFeet``, which ``apply`` and
    #: ``root_from_feet`` hand the work to
    compiled: Any = None

    @classmethod
    def build(cls, model: ModelData, backend: str = "numpy", blend_s: float = 0.05,
              speed_s: float = 0.08, root_s: float = 0.03, release_s: float = 0.15) -> FootLock:
        """``backend``: ``"numpy"`` or ``"compiled"`` (``backend.resolve``'s answer; the
        trainer's NumPy by default); ``blend_s``: the ramp in, in seconds
        (``postprocess.clean_feet`` ramps in and out over it), ``release_s`` the ramp out
        (rounded to whole frames, at least one); ``speed_s``: the time
        constant of the ankle speed estimate; ``root_s``: that of the root's ground velocity
        in ``root_from_feet``."""
        legs = tuple(stance_legs(model, legs_of(model.skeleton, model.feet,
                                                 model.foot_rest_height)))
        off = np.asarray(model.skeleton.offsets, dtype=float)
        reach = np.array([np.linalg.norm(off[g.knee]) + np.linalg.norm(off[g.ankle])
                          for g in legs])
        need = [j for g in legs for j in (g.hip, g.knee, g.ankle)]
        joints = tuple(with_ancestors(model.skeleton, need)) if legs else ()
        toes = np.array([toe_offset(model.skeleton, g.ankle) for g in legs]).reshape(-1, 3)
        lock = cls(model, legs, joints, reach, toes, _chains(model.skeleton.parents, legs),
                   max(int(round(blend_s * model.fps)), 1),
                   max(int(round(release_s * model.fps)), 1), float(speed_s), float(root_s))
        if backend == "compiled" and legs:
            lock = replace(lock, compiled=bk.compiled_module().prepare_feet(lock))
        return lock

    @property
    def n_legs(self) -> int:
        return len(self.legs)

    def apply(self, state: LockState, trans: np.ndarray, rots: np.ndarray,
              stands: np.ndarray | None = None) -> None:
        """Lock the feet of one frame of N agents in place: world root translations ``trans``
        (N, 3), local rotations ``rots`` (N, J, 4) whose root entry is the world rotation;
        ``state`` (N rows) is advanced to this frame. ``stands`` (N, G): legs whose foot is
        in contact near the floor whatever its speed (``floor.Floor.stands``)."""
        if not self.legs or len(trans) == 0:
            return
        shape = (len(trans), len(self.legs))
        if stands is None:
            stands = np.zeros(shape, dtype=bool)
        elif np.shape(stands) != shape:  # the compiled lock would read past a smaller array
            raise ValueError(f"stands must have shape {shape} (agents, legs); got "
                             f"{np.shape(stands)}")
        if self.compiled is not None:
            self.compiled.apply(state, trans, rots, stands)
            return
        m = self.model
        pos, wr = forward_kinematics(m.skeleton, rots, trans, joints=self.joints)
        ankles = [g.ankle for g in self.legs]
        ank = pos[:, ankles]  # (N, G, 3)
        rest = np.array([g.rest_height for g in self.legs])
        # ground speed from a one-pole low-pass of the ankle (f <- f + a (x - f), time constant
        # tau): at a steady velocity v the new ankle leads the filter by v dt / a, so
        # |ankle - filter| a fps reads v exactly while frame-to-frame jitter is damped
        tau = max(self.speed_s, 1.0 / m.fps)
        a = 1.0 - np.exp(-1.0 / (tau * m.fps))
        with np.errstate(invalid="ignore"):
            speed = (np.linalg.norm(ank[..., [0, 2]] - state.prev[..., [0, 2]], axis=-1)
                     * a * m.fps)
            slow = speed < m.contact_speed
            # a foot the takes stand on at this phase is in contact near the floor whatever
            # its speed (floor.Floor.stands)
            stood = stands & np.isfinite(speed)
            contact = (ank[..., 1] < rest + m.contact_height) & (slow | stood)
        w = state.weight
        shown = (1.0 - w)[..., None] * ank[..., [0, 2]] + w[..., None] * state.anchor
        # a contact begins: anchor where the foot is shown; a standing foot whose lock was let
        # go is anchored again once it is shown where it is sampled (the fade is over)
        start = contact & (~state.contact | (stands & ~state.locked & (w == 0)))
        state.anchor[...] = np.where(start[..., None], shown, state.anchor)
        hips = pos[:, [g.hip for g in self.legs]]
        anchor3 = np.stack([state.anchor[..., 0], np.broadcast_to(rest, w.shape),
                            state.anchor[..., 1]], axis=-1)
        in_reach = np.linalg.norm(anchor3 - hips, axis=-1) < self.reach
        # a standing foot held only by the phase is let go once its sampled place is
        # HOLD_HEIGHTS contact heights from the anchor: further, the fade would slide it
        drifted = stood & ~slow & (np.linalg.norm(ank[..., [0, 2]] - state.anchor, axis=-1)
                                   >= HOLD_HEIGHTS * m.contact_height)
        # a lock lasts while the contact does and the anchor is in reach; once let go out of
        # reach it stays released until the next contact (re-locking at once made a hitch)
        state.locked[...] = contact & in_reach & ~drifted & (state.locked | start)
        state.contact[...] = contact
        w = np.clip(w + np.where(state.locked, 1.0 / self.blend_frames,
                                 -1.0 / self.release_frames), 0.0, 1.0)
        state.weight[...] = w
        state.prev[...] = np.where(np.isnan(state.prev), ank, state.prev + a * (ank - state.prev))
        legs = list(self.legs)
        # only the agents with a lock fading in or out need a second solution (elementwise:
        # an agent's frames do not depend on which others are fading); it starts from the
        # sampled pose, so their rows are taken before the first solve
        mixing = (w > 0.0) & (w < 1.0)
        rows = np.nonzero(mixing.any(-1))[0]
        sampled_rows = rots[rows]
        # one solve gives each leg the solution it shows at w = 0 or 1 (its sampled place,
        # never below the floor, or the anchor); a leg whose lock is fading also needs the
        # anchor's, blended with the first by w in rotation (a blend of the two ankle targets
        # put a take-off foot's target out of reach behind the rising body: the leg
        # straightened, then snapped back bent as the lock let go, 10-12 cm knee pops on
        # HDM05 hops)
        solve_legs(m.skeleton, legs, pos, wr, rots,
                   np.where((w >= 1.0)[..., None], anchor3, _on_floor(ank, rest)))
        if not len(rows):
            return
        r = rots[rows]
        solve_legs(m.skeleton, legs, pos[rows], wr[rows], sampled_rows, anchor3[rows])
        mix = mixing[rows]
        for k, g in enumerate(legs):
            j = [g.hip, g.knee, g.ankle]
            r[:, j] = np.where(mix[:, k, None, None],
                               quat_slerp(r[:, j], sampled_rows[:, j], w[rows, k, None]), r[:, j])
        # between two solutions above the floor the blend can dip below it (6 mm measured):
        # a blended ankle under its rest height is lifted onto it
        pos, wr = forward_kinematics(m.skeleton, r, trans[rows], joints=self.joints)
        ank = pos[:, ankles]
        low = mix & (ank[..., 1] < rest)
        if np.any(low):
            lifted = r.copy()
            solve_legs(m.skeleton, legs, pos, wr, lifted, _on_floor(ank, rest))
            for k, g in enumerate(legs):
                j = [g.hip, g.knee, g.ankle]
                r[:, j] = np.where(low[:, k, None, None], lifted[:, j], r[:, j])
        rots[rows] = r

    @property
    def leg_feet(self) -> np.ndarray:
        """Per leg (G,), the index of its ankle among the model's ``feet``."""
        feet = list(self.model.feet)
        return np.array([feet.index(g.ankle) for g in self.legs], dtype=np.int64)

    def stance_step(self, yaw0: np.ndarray, ground0: np.ndarray, yaw1: np.ndarray,
                    ground1: np.ndarray, ankle0: np.ndarray, ankle1: np.ndarray,
                    toe0: np.ndarray, toe1: np.ndarray, stance_speed: float = STANCE_SPEED
                    ) -> tuple[np.ndarray, np.ndarray]:
        """The ground step (N, 2) that keeps the stance foot still, and how much a foot is on
        the floor (N,) (0 in flight, 1 on the floor), from the legs' heading-frame ankles and
        toe tips (N, G, 3) of both frames (``root_from_feet``).

        A foot is on the floor by its ankle or by its toe tip, whichever is nearer its standing
        height, and stands on the two in proportion to how low each is: on its toe with the
        heel up (a squat's, a push-off's), on its ankle at a heel strike, between them flat.
        With the ankle alone a rising heel weighed a standing foot 0.8, and the sampled root's
        back-and-forth leaked past the feet."""
        m = self.model
        low_a = self._low(ankle1[..., 1], [g.rest_height for g in self.legs])
        # a toe stands while its heel rises slower than a standing foot moves (the contact
        # speed): a squat's heels lift at a few cm/s, a stride's push-off at 0.5-1 m/s
        rise = (ankle1[..., 1] - ankle0[..., 1]) * m.fps
        gate = (np.clip(1.0 - rise / m.contact_speed, 0.0, 1.0) if m.contact_speed > 0
                else np.zeros_like(rise))
        low_t = self._low(toe1[..., 1], [g.toe_height for g in self.legs]) * gate
        share = np.where(low_t > 0, low_t / np.maximum(low_a + low_t, 1e-300), 0.0)[..., None]
        p0 = ankle0 + share * (toe0 - ankle0)
        p1 = ankle1 + share * (toe1 - ankle1)
        # g' = g + R(yaw0) p0 - R(yaw1) p1 for each foot (N, G, 2): the step keeping it still
        y0 = np.broadcast_to(yaw0[:, None], p0.shape[:2]).reshape(-1)
        y1 = np.broadcast_to(yaw1[:, None], p1.shape[:2]).reshape(-1)
        step = (rotate_xz(p0[..., [0, 2]].reshape(-1, 2), y0)
                - rotate_xz(p1[..., [0, 2]].reshape(-1, 2), y1)).reshape(p0.shape[:2] + (2,))
        u = np.linalg.norm((ground1 - ground0)[:, None] - step, axis=-1) * m.fps
        low = np.maximum(low_a, low_t)
        # softmin of u over the low feet: the stance foot is the one that would move least
        u_min = np.where(low > 0, u, np.inf).min(-1, keepdims=True)
        u_min = np.where(np.isfinite(u_min), u_min, 0.0)
        # lifted feet weigh 0 (and their u, maybe far below u_min, must not overflow the exp)
        e = low * np.exp(-(np.where(low > 0, u, u_min) - u_min) / stance_speed)
        total = e.sum(-1)
        pick = e / np.maximum(total, 1e-300)[:, None]
        return (pick[..., None] * step).sum(1), (pick * low).sum(-1)

    def _low(self, height: np.ndarray, standing: list[float]) -> np.ndarray:
        """How low points (N, G) at ``height`` are against their ``standing`` heights (G,):
        1 within half the contact height of them, 0 from the contact height up."""
        h = self.model.contact_height
        return np.clip((np.asarray(standing) + h - height) / (0.5 * h), 0.0, 1.0)

    def toe_tips(self, ankles: np.ndarray, rots: np.ndarray) -> np.ndarray:
        """The legs' heading-frame toe tips (N, G, 3) from their ankles (N, G, 3) and the
        frame's local rotations ``rots`` (N, J, 4), the root's entry its tilt: each ankle's
        rotation is the product down its chain (``forward_kinematics`` of the legs took twice
        as long, on a lone agent's frame)."""
        world = np.empty(ankles.shape[:-1] + (4,))
        for legs, chain in self.chains:
            q = rots[:, chain[:, 0]]
            for d in range(1, chain.shape[1]):
                q = quat_mul(q, rots[:, chain[:, d]])
            world[:, legs] = q
        return ankles + quat_apply(world, self.toes)

    def root_from_feet(self, state: LockState, yaw0: np.ndarray, ground0: np.ndarray,
                       yaw1: np.ndarray, ground1: np.ndarray, pos0: np.ndarray,
                       pos1: np.ndarray, rots1: np.ndarray, stance_speed: float = STANCE_SPEED
                       ) -> np.ndarray:
        """The ground position (N, 2) of the new frame with the root step blended towards the
        stance foot (module docstring): heading ``yaw0`` and ground ``ground0`` (N, 2) of the
        previous frame, the sampled ``yaw1`` and ``ground1`` of the new one, heading-frame
        joint positions ``pos0`` and ``pos1`` (N, J, 3) of both frames, the new frame's local
        rotations ``rots1`` (N, J, 4), the root's entry its tilt (for its toe tips, which
        ``state`` keeps for the next frame; ``stance_step``). The stance foot's step is scaled by
        the model's ``stride_gain`` (how much further the takes' roots travel than their stance
        feet carry them) and the blend by its ``root_grip`` (the takes' mean stance weight: where
        half the frames are in flight, as on a run, the stance foot's step, jerky at a run's short
        contacts, is blended in half). The blended ground velocity goes through a one-pole low-pass
        of time constant ``root_s`` (``state``'s ``velocity``): the stance pick follows the sampled
        frames' jitter, and unfiltered the root path's jerk rose 6-fold on the CMU walk model
        (root_s = 0.03 s: 2-fold); the lock absorbs the lag."""
        if not self.legs:
            return ground1
        if self.compiled is not None:
            return self.compiled.root_from_feet(state, yaw0, ground0, yaw1, ground1, pos0,
                                                pos1, rots1, stance_speed)
        m = self.model
        ankles = [g.ankle for g in self.legs]
        a0, a1 = pos0[:, ankles], pos1[:, ankles]
        toe1 = self.toe_tips(a1, rots1)
        # before an agent's first step its toes moved with its ankles
        toe0 = np.where(np.isnan(state.toe).any(-1, keepdims=True), toe1 - a1 + a0, state.toe)
        state.toe[...] = toe1
        step, c = self.stance_step(yaw0, ground0, yaw1, ground1, a0, a1, toe0, toe1,
                                   stance_speed)
        c = c[:, None] * m.root_grip
        feet = ground0 + m.stride_gain * step
        v = ((1.0 - c) * ground1 + c * feet - ground0) * m.fps
        a = 1.0 - np.exp(-1.0 / (self.root_s * m.fps)) if self.root_s > 0 else 1.0
        prev = state.velocity
        v = np.where(np.isnan(prev), v, prev + a * (v - np.nan_to_num(prev)))
        state.velocity[...] = v
        return ground0 + v / m.fps
