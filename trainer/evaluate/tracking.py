"""How well agents follow commanded paths (``Crowd.follow``): reference paths and figures.

A path is a function of time ``t`` (T,) seconds returning ground positions (T, 2) = (x, z) and
velocities (T, 2): ``line`` (straight, at a speed that may change with time), ``stop_and_go``
(walk, slow to a stand, stand, start again), ``u_turn`` (straight, a half circle, straight).
``follow_path`` drives a crowd along one; ``tracking_figures`` scores what it returned:

- ``err_p95_m``: 95th percentile of the root's ground distance to the commanded point over the
  frames where the command moves faster than ``moving`` m/s; ``err_max_m`` over all frames;
- ``heading_p95_deg``: 95th percentile of the root's heading error to the commanded velocity's
  direction over the same frames;
- ``floor_cm``: the lowest foot joint relative to its rest height over all frames (below the
  floor when negative);
- ``slower_foot_m_s``: median of the slower foot's ground speed over 0.1-s steps
  (``naturalness.slower_foot_speed``, as ``varimo evaluate``) while moving; ``standing_foot_m_s``
  the same while the command stands;
- ``cadence_steps_min`` and ``stride_m`` while moving: the phase's rate (two steps a cycle) and
  the commanded speed per cycle.

Letters: T frames, N agents, J joints.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from varimo.runtime import Crowd
from varimo.runtime.kinematics import forward_kinematics
from varimo.runtime.model_data import ModelData
from varimo.runtime.rotations import quat_yaw

from .naturalness import slower_foot_speed

__all__ = ["FollowRun", "follow_path", "line", "stop_and_go", "tracking_figures", "u_turn"]

Path = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def _from_velocity(velocity: Callable[[np.ndarray], np.ndarray], dt: float = 1 / 480) -> Path:
    """A path from its velocity (T, 2) as a function of time, integrated from (0, 0)."""
    def path(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=float)
        grid = np.arange(0.0, float(t.max(initial=0.0)) + 2 * dt, dt)
        v = velocity(grid)
        p = np.concatenate([np.zeros((1, 2)), np.cumsum(0.5 * (v[1:] + v[:-1]) * dt, axis=0)])
        pos = np.stack([np.interp(t, grid, p[:, k]) for k in range(2)], axis=-1)
        return pos, velocity(t)
    return path


def _heading_velocity(speed: np.ndarray, heading: np.ndarray) -> np.ndarray:
    return np.stack([speed * np.sin(heading), speed * np.cos(heading)], axis=-1)


def line(speeds: tuple[float, ...] = (1.2,), times: tuple[float, ...] = (0.0,)) -> Path:
    """Along +z at the speed interpolated between ``speeds`` (m/s) at ``times`` (s)."""
    return _from_velocity(lambda t: _heading_velocity(np.interp(t, times, speeds), 0 * t))


def stop_and_go(speed: float = 1.2, walk_s: float = 3.0, ramp_s: float = 0.8,
                stand_s: float = 3.0) -> Path:
    """Walk ``walk_s`` at ``speed``, slow to a stand over ``ramp_s``, stand ``stand_s``, start
    again over ``ramp_s`` and walk on."""
    knots = np.cumsum([0.0, walk_s, ramp_s, stand_s, ramp_s, 1e6])
    return _from_velocity(lambda t: _heading_velocity(
        np.interp(t, knots, [speed, speed, 0.0, 0.0, speed, speed]), 0 * t))


def u_turn(speed: float = 1.1, straight_s: float = 3.0, turn_s: float = 3.0) -> Path:
    """Straight for ``straight_s``, a half circle over ``turn_s`` (radius speed turn_s / pi),
    straight back."""
    return _from_velocity(lambda t: _heading_velocity(
        np.full_like(t, speed), np.pi * np.clip((t - straight_s) / turn_s, 0.0, 1.0)))


class FollowRun(NamedTuple):
    """What ``follow_path`` recorded: root positions (T, N, 3), local rotations (T, N, J, 4)
    (root entry world), commanded points and velocities (T, N, 2), phases (T, N)."""

    root: np.ndarray
    rotations: np.ndarray
    command: np.ndarray
    velocity: np.ndarray
    phase: np.ndarray


def follow_path(model: ModelData, path: Path, seconds: float, n_agents: int = 4,
                seed: int = 0, backend: str | None = "auto",
                spacing: float = 2.0) -> FollowRun:
    """N agents side by side (``spacing`` metres apart along x) following ``path`` for
    ``seconds`` at the model's frame rate, with the commanded velocities given."""
    f = int(round(seconds * model.fps))
    t = np.arange(f + 1) / model.fps
    pos, vel = path(t)
    offset = np.stack([spacing * np.arange(n_agents), np.zeros(n_agents)], axis=-1)
    crowd = Crowd(model, 0, seed=seed, backend=backend)
    crowd.add(n_agents, positions=pos[0] + offset,
              headings=float(np.arctan2(vel[0, 0], vel[0, 1])))
    root, rots = np.empty((f, n_agents, 3)), np.empty((f, n_agents, model.n_joints, 4))
    phase = np.empty((f, n_agents))
    for k in range(f):
        crowd.follow(pos[k + 1] + offset, np.broadcast_to(vel[k + 1], (n_agents, 2)))
        fr = crowd.step()
        root[k], rots[k] = fr.root_positions, fr.rotations
        phase[k] = crowd.phase
    cmd = pos[1:, None] + offset
    return FollowRun(root, rots, cmd, np.broadcast_to(vel[1:, None], cmd.shape).copy(), phase)


def _smoothed(vel: np.ndarray, frames: int) -> np.ndarray:
    """Velocities (T, N, 2) averaged over a centred window of ``frames`` (edges: what is
    there)."""
    if frames <= 1:
        return vel
    kernel = np.ones(frames)
    count = np.convolve(np.ones(len(vel)), kernel, mode="same")[:, None, None]
    out = np.apply_along_axis(lambda x: np.convolve(x, kernel, mode="same"), 0, vel)
    return out / count


def tracking_figures(model: ModelData, run: FollowRun, moving: float = 0.3,
                     heading_smooth_s: float = 0.0) -> dict[str, float]:
    """The figures of the module docstring for a ``FollowRun``; with ``heading_smooth_s`` the
    heading is scored against the commanded velocity averaged over that many seconds (a
    simulator's velocities in a jam flick about from step to step, which no walker faces)."""
    root, rots, cmd, vel = run.root, run.rotations, run.command, run.velocity
    f, n = root.shape[:2]
    err = np.hypot(root[..., 0] - cmd[..., 0], root[..., 2] - cmd[..., 1])
    speed = np.hypot(vel[..., 0], vel[..., 1])
    on = speed > moving
    hv = _smoothed(vel, int(round(heading_smooth_s * model.fps)))
    h_on = np.hypot(hv[..., 0], hv[..., 1]) > moving
    goal = np.arctan2(hv[..., 0], hv[..., 1])
    head = np.degrees(np.abs(np.angle(np.exp(1j * (quat_yaw(rots[:, :, 0]) - goal)))))
    pos, _ = forward_kinematics(model.skeleton, rots.reshape(f * n, -1, 4), root.reshape(-1, 3))
    feet = pos.reshape(f, n, -1, 3)[:, :, list(model.feet)]
    rest = np.asarray(model.foot_rest_height, dtype=float)
    slow = slower_foot_speed(np.moveaxis(feet, 1, 0), model.fps)  # (N, T - k)
    k = f - slow.shape[1]
    slow_on, slow_off = on[k:].T, ~on[k:].T
    rate = np.diff(np.unwrap(run.phase, axis=0), axis=0) * model.fps / (2 * np.pi)
    nan = float("nan")
    cycles = float(np.median(rate[on[1:]])) if on[1:].any() else nan
    cycles = cycles if cycles > 0 else nan  # phases not recorded (all 0): no cadence
    return {
        "err_p95_m": float(np.percentile(err[on], 95)) if on.any() else nan,
        "err_max_m": float(err.max()),
        "heading_p95_deg": float(np.percentile(head[h_on], 95)) if h_on.any() else nan,
        "floor_cm": float((feet[..., 1] - rest).min() * 100),
        "slower_foot_m_s": float(np.median(slow[slow_on])) if slow_on.any() else nan,
        "standing_foot_m_s": float(np.median(slow[slow_off])) if slow_off.any() else nan,
        "cadence_steps_min": 120.0 * cycles,
        "stride_m": float(np.median(speed[on])) / cycles if on.any() else nan,
    }
