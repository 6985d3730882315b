"""The stepper: one frame of agents, from the model's prediction to the placed root.

``advance`` samples the next config of agents in one case (``Plan.predict_units``, or a phase
model's ``phase_state``) and updates their dynamic features; ``root_pose`` integrates the root
(``features.integrate_root``), ``place`` puts it at a given heading and ground point; ``step``
does all three over the plan's threads. ``Crowd`` and ``clips.sample_raw`` drive these.

Letters: N agents, J joints, Dc config entries.
"""

from __future__ import annotations

import numpy as np

from . import features as ft
from . import phase_state
from .model_data import ModelData
from .plan import Plan
from .rotations import expmap_to_quat, quat_from_yaw, quat_mul
from .state import State

__all__ = ["advance", "place", "root_pose", "step"]


def advance(plan: Plan, s: State, case: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample the next frame of agents that are all in ``case`` (any frame indices in case 4,
    or in a phase model's ``PHASE_CASE``), updating the state in place (so ``s`` may hold
    views of larger buffers). The root is not moved (``root_pose`` integrates it). Returns the
    new config (N, Dc) and the local rotations (N, J, 4) it gives (the root's entry is its
    tilt only)."""
    m = plan.model
    if m.phase is not None and plan.frame is not None:  # the whole frame compiled
        return plan.frame.advance(plan, s, case)
    if m.phase is not None:
        if case == phase_state.START_CASE:
            phase_state.start(plan, s)
        else:
            phase_state.advance(plan, s)
        cfg = phase_state.config(plan, s)
        q, pos = plan.pose(cfg)
        s.pos[...] = pos
        s.t += 1
        return cfg, q
    ds = ft.state_size(m.n_joints)
    dc = m.config_mean.size
    s.hist[:, ds:] = s.hist[:, :2 * ds]
    s.hist[:, :dc] = m.config_mean
    if case == 1:
        plan.first_frame(s.hist, s.keys, s.variation)
    else:
        plan.predict_units(case, s.hist, s.keys, s.t, s.variation)
    cfg = s.hist[:, :dc]
    q, pos = plan.pose(cfg)
    if case == 1:
        s.hist[:, dc:ds] = 0.0
    else:
        s.hist[:, dc:ds] = ((pos - s.pos) * m.fps).reshape(len(pos), -1)
    s.pos[...] = pos
    s.t += 1
    return cfg, q


def place(s: State, cfg: np.ndarray, plan: Plan | None = None
          ) -> tuple[np.ndarray, np.ndarray]:
    """World root translations (N, 3) and rotations (N, 4) of agents at ``s.yaw`` and
    ``s.ground`` with the height and tilt of their configs ``cfg`` (N, Dc) (the formula of
    ``features.integrate_root``, so a placed root is bit for bit an integrated one; compiled
    when ``plan`` has the compiled frame)."""
    if plan is not None and plan.frame is not None:
        return plan.frame.root(s, cfg, False)
    q = quat_mul(quat_from_yaw(s.yaw), expmap_to_quat(cfg[:, 4:7]))
    trans = np.stack([s.ground[:, 0], cfg[:, 3], s.ground[:, 1]], axis=-1)
    return trans, q


def root_pose(model: ModelData, s: State, cfg: np.ndarray, first: bool,
              plan: Plan | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the root (``features.integrate_root``; at t = 0 place it), updating ``s.yaw``,
    ``s.ground`` and, for a repeated one-shot action, ``s.turn`` in place; returns world root
    translations (N, 3) and rotations (N, 4). ``plan``: as in ``place``."""
    if first:
        return place(s, cfg, plan)
    # only a repetition's start reads the turn (``phase_state._after_the_end``)
    before = s.yaw.copy() if phase_state.repeats(model) else None
    if plan is not None and plan.frame is not None:
        trans, q = plan.frame.root(s, cfg, True)
    else:
        yaw, ground, q, trans = ft.integrate_root(cfg[:, :ft.ROOT_DIMS], s.yaw, s.ground,
                                                  model.fps)
        s.yaw[...] = yaw
        s.ground[...] = ground
    if before is not None:
        s.turn += s.yaw - before
    return trans, q


def step(plan: Plan, s: State, case: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One frame for agents all in ``case`` (the reference sampler's ``step``): root
    translations (N, 3), world root rotations (N, 4), local rotations (N, J, 4) (the root's
    entry is the world rotation).
    The whole frame runs in ``plan.threads`` threads over contiguous rows (``map_rows``)."""
    n = len(s.keys)
    trans, q = np.empty((n, 3)), np.empty((n, 4))
    rots = np.empty((n, plan.model.n_joints, 4))

    def work(lo: int, hi: int) -> None:
        part = s.rows(lo, hi)
        cfg, rots[lo:hi] = advance(plan, part, case)
        trans[lo:hi], q[lo:hi] = root_pose(plan.model, part, cfg, case == 1, plan)
        rots[lo:hi, 0] = q[lo:hi]

    plan.map_rows(n, work)
    return trans, q, rots

