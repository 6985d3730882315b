"""``Crowd``: many agents sampled on demand, streamed frame by frame, steered (NumPy only).

    crowd = Crowd(model, 1000, seed=7, variation=1.0)
    crowd.steer_to(points)                    # or steer_heading(yaws); per agent, any frame
    for _ in range(frames):
        f = crowd.step()                      # f.root_positions (N, 3), f.root_rotations (N, 4),
                                              # f.rotations (N, J, 4) local (root entry = world)

Every agent has its own random key (``random.agent_keys(seed, 1, index)`` for the index-th agent
a crowd creates, or a key or seed given to ``add``), variation, start position and heading.
Agents can be added and removed between steps. Each step groups the agents by the case of
equation (2) they are in (t = 1, 2, 3 or > 3; an agent that joined later is at an earlier
frame) and steps each group on the pipeline (``plan.py``, ``stepper.py``), whose arithmetic
per agent does not depend on the group's size or order: the same keys give the same agents, bit
for bit, whatever else is in the crowd or the order agents were added in
(tests/runtime/test_crowd.py).

Phase spreading: a cyclic action sampled from the same first-frame distribution would start
every agent near the same phase. ``warmup`` (seconds) runs each new agent for a number of frames
drawn uniformly from [0, warmup * fps) by its own key before it appears (then places it at its
start position and heading; the model's state is position- and heading-free), so agents added
together start spread over up to ``warmup`` seconds of the cycle. The default 1.2 s covers a
walk cycle; 0 disables it. A phase model (``phase_state.py``) draws each agent's start phase
itself, so its default warm-up is 0.

Feet: by default (``feet="plant"``) the frames ``step`` returns have each agent's root moved
with its stance foot and onto the floor (``floor.py``) and its contacts locked by two-bone IK
(``footlock.py``); the model's state is untouched (``pos`` holds the shown heights; the model
never reads it), so the agents sampled are the same with ``feet="lock"`` or ``"raw"``.

Buffers: ``step`` writes into the crowd's arrays (views of their first N rows are returned) or
the caller's ``out``. Compiled, a planted steady frame is one call (``fused.py``).

Letters: N agents, J joints, C capacity (a multiple of ``rows.CHUNK``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from . import backend as bk
from . import follow, fused, steering
from .commands import Commands
from .errors import NumericalError
from .floor import Floor
from .footlock import LockState
from .inputs import broadcast, check_memory, first_bad, integer, real, seed_int
from .model_data import ModelData
from .nonfinite import bad_unit
from .plan import Plan
from .random import _mix, agent_keys
from .rows import CHUNK, pad
from .state import State
from .stepper import advance, place, root_pose

__all__ = ["Crowd", "FEET", "Frame"]

FEET = ("plant", "lock", "raw")


class Frame(NamedTuple):
    """Root positions (N, 3), world root rotations (N, 4), local rotations (N, J, 4)."""

    root_positions: np.ndarray
    root_rotations: np.ndarray
    rotations: np.ndarray


def _grid(n: int, first: int, spacing: float = 1.5) -> np.ndarray:
    idx, side = np.arange(first, first + n), 8
    return np.stack([(idx % side) * spacing, (idx // side) * spacing], axis=-1).astype(float)


def _warmup_frames(keys: np.ndarray, frames: int) -> np.ndarray:
    """Per-key warm-up length in [0, frames), a pure function of the key."""
    if frames <= 0:
        return np.zeros(len(keys), dtype=np.int64)
    with np.errstate(over="ignore"):
        bits = _mix(keys ^ np.uint64(0x5851F42D4C957F2D))
    u = (bits >> np.uint64(11)).astype(np.float64) / 9007199254740992.0
    return np.minimum((u * frames).astype(np.int64), frames - 1)


class Crowd(Commands):
    """N agents of one model, stepped together.

    Args:
        model: a trained model (``model.load``).
        n_agents: agents to create now (more with ``add``).
        seed: crowd seed; the k-th agent the crowd creates without an explicit key gets
            ``agent_keys(seed, 1, k)`` (the key of variant k of ``model.sample(seed=seed)``).
        variation: covariance scale of every new agent (0 = mean motion).
        positions: (N, 2) ground (x, z) or (N, 3) start positions; default a grid 1.5 m apart.
        headings: (N,) start yaw (radians from +z towards +x); default 0.
        warmup: phase spread in seconds (see the module docstring).
        plan: a prebuilt ``plan.Plan`` (default: the model's own, ``Plan.for_model``).
        threads: step large crowds in this many threads (``plan.Plan.build``; ignored
            with ``plan``). The frames are the same bits for any value.
        backend: one of ``backend.BACKENDS`` (ignored with ``plan``); each gives an agent the
            same bits whatever the crowd, and the two agree to rounding.
        feet: what ``step`` does to the feet of the frames it returns (``footlock.py``; the
            model's own state is untouched either way): "plant" (default) moves the root with
            the stance foot and onto the floor and locks contacts with two-bone IK; "lock" only
            locks contacts (the root goes where the model samples it; planted feet may be
            dragged); "raw" returns the model's frames, those of ``clips.sample_raw``.
    """

    def __init__(self, model: ModelData, n_agents: int = 0, seed: int = 0,
                 variation: float | np.ndarray = 1.0, positions: np.ndarray | None = None,
                 headings: np.ndarray | float = 0.0, warmup: float | None = None,
                 plan: Plan | None = None, threads: int = 1, feet: str = "plant",
                 backend: str | None = "auto") -> None:
        if warmup is None:  # a phase model starts each agent at its own phase already
            warmup = 0.0 if model.phase is not None else 1.2
        warmup = real("warmup", warmup, 0.0)
        n_agents = integer("n_agents", n_agents, 0)
        threads = integer("threads", threads, 1)
        if feet not in FEET:
            raise ValueError(f"feet must be one of {FEET}; got {feet!r}")
        self.model = model
        self.plan = Plan.for_model(model, threads, backend) if plan is None else plan
        self.seed = seed_int(seed)
        self.warmup = float(warmup)
        self._created = 0
        self._next_id = 0
        self.ids = np.zeros(0, dtype=np.int64)
        self._state = State.start(model, np.zeros(0, dtype=np.uint64))
        self._targets = steering.Targets.empty(0)
        self.feet = feet
        self.footlock = self.plan.footlock if feet != "raw" else None
        self._floor = Floor.of(model) if feet != "raw" else None  # None where it never acts
        self._leg_feet = None if self._floor is None else self.footlock.leg_feet
        self._floor_kernel = (bk.compiled_module().floor_step  # as one-call frames' (fused.py)
                              if self._floor is not None and self.plan.frame is not None else None)
        self._lock = LockState.empty(0, self.footlock.n_legs if self.footlock else 0)
        self._out = Frame(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, model.n_joints, 4)))
        if n_agents:
            self.add(n_agents, variation=variation, positions=positions, headings=headings)

    @property
    def n_agents(self) -> int:
        return len(self.ids)

    def __len__(self) -> int:
        return self.n_agents

    @property
    def phase(self) -> np.ndarray:
        """Every agent's phase (N,) in radians (``cycle.py``; a gait's cycle is 2 pi): a phase
        model's; empty for the paper's."""
        return self._state.phase[: self.n_agents].copy()

    @property
    def frame_index(self) -> np.ndarray:
        """Next frame index of every agent (N,), counting its warm-up frames."""
        return self._state.t[: self.n_agents].copy()

    # ---- membership -------------------------------------------------------------------------
    def _grow(self, n: int) -> None:
        cap = len(self._state.keys)
        if n <= cap:
            return
        new_cap = max(n, 2 * cap) + (-max(n, 2 * cap)) % CHUNK
        big = State.start(self.model, np.zeros(new_cap, dtype=np.uint64))
        big.put(np.arange(cap), self._state, cap)
        self._state = big
        t = steering.Targets.empty(new_cap)
        t.put(np.arange(cap), self._targets)
        self._targets = t
        lk = LockState.empty(new_cap, self._lock.weight.shape[1])
        lk.put(np.arange(cap), self._lock)
        self._lock = lk
        j = self.model.n_joints
        self._out = Frame(np.zeros((new_cap, 3)), np.zeros((new_cap, 4)),
                          np.zeros((new_cap, j, 4)))

    def add(self, n: int = 1, *, keys: np.ndarray | None = None,
            seeds: np.ndarray | None = None, variation: float | np.ndarray = 1.0,
            positions: np.ndarray | None = None, headings: np.ndarray | float = 0.0
            ) -> np.ndarray:
        """Add ``n`` agents (or one per entry of ``keys`` / ``seeds``); returns their ids.

        ``keys`` (n,) uint64 are random keys as ``random.agent_keys`` makes; ``seeds`` (n,) ints
        give each agent the key of variant 0 of that seed. Without either, the crowd's seed and
        creation counter choose the keys. The new agents are warmed up (``warmup``) here.
        """
        if keys is not None and seeds is not None:
            raise ValueError("give keys or seeds, not both")
        if keys is not None:
            keys = np.atleast_1d(np.asarray(keys))
            if keys.dtype.kind not in "iu":
                raise TypeError(f"keys must be integers (uint64 as random.agent_keys makes); "
                                f"got dtype {keys.dtype}")
            keys = keys.astype(np.uint64)
        elif seeds is not None:
            keys = np.array([agent_keys(seed_int(s), 1)[0] for s in np.atleast_1d(seeds)],
                            dtype=np.uint64)
        else:
            n = integer("n", n, 0)
            check_memory(self.n_agents + n, 1, self.model.n_joints)  # before making the keys
            keys = agent_keys(self.seed, n, self._created)
        n = len(keys)
        if n == 0:
            return np.zeros(0, dtype=np.int64)
        check_memory(self.n_agents + n, 1, self.model.n_joints)
        var = real("variation", variation, 0.0)
        var = broadcast("variation", var, (n,))
        if positions is None:
            ground = _grid(n, self._created)
        else:
            p = real("positions", positions)
            if p.ndim != 2 or p.shape[0] != n or p.shape[1] not in (2, 3):
                raise ValueError(f"positions must be ({n}, 2) or ({n}, 3); got {p.shape}")
            ground = p if p.shape[1] == 2 else p[:, [0, 2]]
        yaw = broadcast("headings", real("headings", headings), (n,))
        if not np.all(np.isfinite(ground)):
            raise ValueError(f"positions must be finite; got {positions!r}")
        self._created += n
        sub = State.start(self.model, keys, var)
        self._warm(sub)
        sub.yaw[...] = yaw
        sub.ground[...] = ground
        start = self.n_agents
        self._grow(start + n)
        slots = np.arange(start, start + n)
        self._state.put(slots, sub, n)
        self._targets.put(slots, steering.Targets.empty(n))
        self._lock.put(slots, LockState.empty(n, self._lock.weight.shape[1]))
        ids = np.arange(self._next_id, self._next_id + n)
        self._next_id += n
        self.ids = np.concatenate([self.ids, ids])
        return ids

    def _warm(self, sub: State) -> None:
        """Run each agent of ``sub`` for its own warm-up frame count (by its key)."""
        w = _warmup_frames(sub.keys, int(round(self.warmup * self.model.fps)))
        for t in range(int(w.max(initial=0))):
            live = np.nonzero(w > t)[0]
            self._advance_group(sub, live, int(self.plan.frame_cases(np.array([t]))[0]), None,
                                len(sub.keys))

    def remove(self, ids: np.ndarray | int) -> None:
        """Remove agents by id (unknown ids raise ValueError)."""
        ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
        keep = ~np.isin(self.ids, ids)
        missing = np.setdiff1d(ids, self.ids)
        if missing.size:
            raise ValueError(f"no agents with ids {missing.tolist()}")
        src = np.nonzero(keep)[0]
        n = len(src)
        self._state.put(np.arange(n), self._state.take(src), n)
        self._targets.put(np.arange(n), self._targets.take(src))
        self._lock.put(np.arange(n), self._lock.take(src))
        self.ids = self.ids[keep]

    def slots(self, ids: np.ndarray | None) -> np.ndarray:
        """Rows (k,) of agents ``ids`` in the frame arrays (all rows for None)."""
        if ids is None:
            return np.arange(self.n_agents)
        ids = np.atleast_1d(np.asarray(ids, dtype=np.int64))
        order = np.argsort(self.ids)
        pos = np.searchsorted(self.ids, ids, sorter=order)
        pos = np.minimum(pos, len(order) - 1)
        rows = order[pos]
        if len(rows) and not np.array_equal(self.ids[rows], ids):
            raise ValueError("unknown agent ids")
        return rows

    # ---- stepping ---------------------------------------------------------------------------
    def _advance_group(self, s: State, idx: np.ndarray, case: int,
                       targets: steering.Targets | None, n_active: int,
                       out: Frame | None = None, lock: LockState | None = None) -> None:
        """Step rows ``idx`` (sorted) of ``s`` (all in ``case``; rows ``n_active`` on are
        free) on the batched path, in ``plan.threads`` threads over contiguous rows; writes
        their root translations, rotations and local rotations into rows ``idx`` of ``out``."""
        n = len(idx)
        if n == 0:
            return
        n_pad = n + (-n) % self.plan.chunk
        full = n == n_active and len(s.keys) >= n_pad  # every active row, in place
        if full:  # step the leading rows in place; rows n..n_pad-1 become copies of row 0
            for a in s.arrays() if n < n_pad else ():
                if len(a) == len(s.keys):
                    a[n:n_pad] = a[0]
            rows: slice | np.ndarray = slice(0, n_pad)  # state, targets, locks: all views
        else:
            rows = pad(idx, self.plan.chunk)
        sub = s.take(rows)
        j = self.model.n_joints
        direct = out is not None and full and len(out.root_positions) >= n_pad
        res = out if direct else Frame(np.empty((n_pad, 3)), np.empty((n_pad, 4)),
                                       np.empty((n_pad, j, 4)))
        tg = None if targets is None else targets.take(rows)
        lk = None if lock is None or self.footlock is None else lock.take(rows)
        plant = lk is not None and self.feet == "plant" and case != 1  # not a first frame
        gait = self._gait if tg is not None else None
        one_call = plant and fused.applies(self, case, tg)

        def work(lo: int, hi: int) -> None:
            part = sub if (lo, hi) == (0, n_pad) else sub.rows(lo, hi)
            if one_call:  # the frame below in one compiled call
                fused.step_rows(self.plan, part, lk.take(slice(lo, hi)), res, lo, hi)
                return
            own = None if tg is None else tg.take(slice(lo, hi))
            if gait is not None:  # a commanded pace is set before the frame is sampled
                follow.gait_controls(self.plan, gait, own, part)
            if plant or gait is not None:
                pos0, yaw0, ground0 = part.pos.copy(), part.yaw.copy(), part.ground.copy()
            cfg, r = advance(self.plan, part, case)
            shift = stands = None
            if lk is not None and self._floor is not None and self.feet == "plant":
                # to the floor before the stance foot is picked: ``pos`` holds shown heights
                shift, stands = self._floor.plant(part.phase, part.pos, self._leg_feet,
                                                  self._floor_kernel)
            elif lk is not None and self._floor is not None:
                stands = self._floor.stands(self._floor.profiles(part.phase))[:, self._leg_feet]
            trans, q = root_pose(self.model, part, cfg, case == 1, self.plan)
            if gait is not None and case != 1:
                follow.own_turn_off(gait, own, part, self.model.fps)
            moved = plant
            if plant:
                sampled = part.ground.copy() if gait is not None else None
                part.ground[...] = self.footlock.root_from_feet(
                    lk.take(slice(lo, hi)), yaw0, ground0, part.yaw, part.ground, pos0,
                    part.pos, r)
                if gait is not None and case != 1:
                    part.ground[...] = follow.sway(own, part.yaw, ground0, sampled, part.ground)
            if own is not None and case != 1 and np.any(own.mode != steering.NONE):
                if gait is not None and np.any(own.mode == steering.FOLLOW):
                    far = follow.track(self.model, gait, own, part, yaw0, ground0)
                    if lk is not None and far.any():
                        lk.take(slice(lo, hi)).release(far)
                part.yaw[...], part.ground[...] = steering.turn(
                    self.model, own, part.yaw, part.ground, part.pos)
                moved = True
            if moved:  # the root goes where the feet or the steering put it
                trans, q = place(part, cfg, self.plan)
            r[:, 0] = q
            if shift is not None:
                trans = trans.copy()  # the shown root only
                trans[:, 1] -= shift
            if lk is not None:
                self.footlock.apply(lk.take(slice(lo, hi)), trans, r, stands)
            res.root_positions[lo:hi] = trans
            res.root_rotations[lo:hi] = q
            res.rotations[lo:hi] = r

        self.plan.map_rows(n_pad, work)
        if not full:
            s.put(idx, sub, n)
        if lk is not None and not full:
            lock.put(idx, lk, n)
        if out is not None and not direct:
            for a, b in zip(out, res, strict=True):
                a[idx] = b[:n]

    def record(self, frames: int, on_frame: Callable[[], None] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Step ``frames`` times and return the clips: root positions (N, F, 3) and local
        rotations (N, F, J, 4) (the root's entry is the world rotation), for the agents
        present now (add or remove none in between: step frame by frame for that).
        ``on_frame`` is called once a frame (a progress bar; compiled, the steady frames come
        in blocks of ``fused.BLOCK_FRAMES``, so steer between steps, not from it)."""
        n, j = self.n_agents, self.model.n_joints
        frames = integer("frames", frames, 0)
        check_memory(n, frames, j)
        return fused.record(self, int(frames), on_frame)

    def step(self, out: Frame | None = None) -> Frame:
        """Advance every agent one frame; returns the frame (views of the crowd's buffers, or
        ``out``'s arrays, of N rows, in the order of ``ids``). A non-finite value raises
        ``errors.NumericalError`` naming the agent, the unit and the frame; the crowd is then
        unusable."""
        n, j = self.n_agents, self.model.n_joints
        if out is not None and (out.root_positions.shape != (n, 3) or
                                out.root_rotations.shape != (n, 4) or
                                out.rotations.shape != (n, j, 4)):
            raise ValueError(f"out arrays must be ({n}, 3), ({n}, 4), ({n}, {j}, 4)")
        buf = self._out if out is None else out
        cases = self.plan.frame_cases(self._state.t[:n])
        # most frames every agent is in one case (np.unique's sort is then wasted)
        one = n > 0 and cases.min() == cases.max()
        for case in (cases[:1] if one else np.unique(cases)):
            idx = np.nonzero(cases == case)[0]
            self._advance_group(self._state, idx, case, self._targets, n, buf, self._lock)
        frame = Frame(*(b[:n] for b in buf)) if out is None else out
        # one check of the whole frame (cheap); which agent is looked up only on failure
        if not all(np.isfinite(a).all() for a in frame):
            self._fail(frame)
        return frame

    def _fail(self, f: Frame) -> None:
        """Raise NumericalError naming the first bad agent, its fault's unit and the frame."""
        (r,) = first_bad(*f)
        unit = bad_unit(self.model, self._state.hist[r], f.root_positions[r], f.rotations[r])
        raise NumericalError(f"non-finite values from {unit} in agent {int(self.ids[r])}'s "
                             f"frame {int(self._state.t[r]) - 1} (counting its warm-up frames)")
