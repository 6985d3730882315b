"""Steering: bend each agent's sampled root turn towards a target heading or point (NumPy only).

The model is never told about the target: its config history (and so the learned body motion,
the learned speed and the learned yaw rate, root config entries 0-2) stays exactly what it
sampled. Only the integration of the root into the world changes. After the learned step
(``features.integrate_root``) the figure is turned by an extra

    d_theta = clip(gain * wrap(target_yaw - yaw), -max_rate, max_rate) / fps

about a vertical axis through its supporting foot: the contact-weighted mean of the foot
joints (``model.feet``), weighting a foot by how close it is to its rest height above the floor
(1 at rest, 0 at ``contact_height`` above it). Turning about the stance foot instead of the root
keeps a planted foot where it is, so steering adds no foot skating; in flight (no foot near the
floor) the turn is about the root.

Letters: N agents, J joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model_data import ModelData

__all__ = ["FOLLOW", "HEADING", "NONE", "POINT", "Targets", "heading_to", "rotate_xz",
           "support_point", "turn"]

NONE, HEADING, POINT = 0, 1, 2
#: a simulator's commanded position and velocity (``follow.py``), which ``turn`` leaves alone
FOLLOW = 3


@dataclass
class Targets:
    """Per-agent steering targets (N,): ``mode`` (NONE, HEADING, POINT or FOLLOW), target
    ``yaw`` (radians, for HEADING), target ``point`` (N, 2) ground (x, z) for POINT (FOLLOW:
    the commanded position), the turn-rate limit ``max_rate`` (rad/s), the proportional
    ``gain`` (1/s) and, for FOLLOW, the commanded ground ``velocity`` (N, 2) (m/s)."""

    mode: np.ndarray
    yaw: np.ndarray
    point: np.ndarray
    max_rate: np.ndarray
    gain: np.ndarray
    velocity: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.velocity is None:
            self.velocity = np.zeros((len(self.mode), 2))

    @classmethod
    def empty(cls, n: int) -> Targets:
        return cls(np.zeros(n, dtype=np.int8), np.zeros(n), np.zeros((n, 2)),
                   np.full(n, 1.5), np.full(n, 2.0), np.zeros((n, 2)))

    def take(self, idx: slice | np.ndarray) -> Targets:
        return Targets(self.mode[idx], self.yaw[idx], self.point[idx], self.max_rate[idx],
                       self.gain[idx], self.velocity[idx])

    def put(self, idx: np.ndarray, other: Targets) -> None:
        for name in ("mode", "yaw", "point", "max_rate", "gain", "velocity"):
            getattr(self, name)[idx] = getattr(other, name)


def heading_to(ground: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Yaw (N,) that faces from ground (N, 2) towards point (N, 2): heading is measured from +z
    towards +x (``rotations.quat_yaw``)."""
    d = point - ground
    return np.arctan2(d[:, 0], d[:, 1])


def rotate_xz(v: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Ground vectors (N, 2) = (x, z) turned by ``angle`` (N,) about +y (as ``quat_from_yaw``)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1]], axis=-1)


def support_point(model: ModelData, yaw: np.ndarray, ground: np.ndarray,
                  pos: np.ndarray) -> np.ndarray:
    """World ground point (N, 2) the figure turns about: contact-weighted mean of the foot
    joints (heading-frame positions ``pos`` (N, J, 3) placed at ``yaw``, ``ground``), or the
    root when no foot is near the floor."""
    if not model.feet:
        return ground.copy()
    feet = pos[:, list(model.feet)]  # (N, F, 3)
    rest = np.asarray(model.foot_rest_height, dtype=float)
    rest = rest if rest.shape == (len(model.feet),) else np.zeros(len(model.feet))
    w = np.clip(1.0 - (feet[..., 1] - rest) / model.contact_height, 0.0, 1.0)  # (N, F)
    total = w.sum(-1)
    local = (w[..., None] * feet[..., [0, 2]]).sum(1) / np.maximum(total, 1e-12)[:, None]
    world = ground + rotate_xz(local, yaw)
    return np.where((total > 0)[:, None], world, ground)


def turn(model: ModelData, targets: Targets, yaw: np.ndarray, ground: np.ndarray,
         pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The steered heading (N,) and ground position (N, 2) of agents whose learned step left
    them at ``yaw``, ``ground`` with heading-frame joint positions ``pos`` (N, J, 3)."""
    on = (targets.mode == HEADING) | (targets.mode == POINT)
    if not on.any():
        return yaw, ground
    goal = np.where(targets.mode == POINT, heading_to(ground, targets.point), targets.yaw)
    err = np.angle(np.exp(1j * (goal - yaw)))
    rate = np.clip(targets.gain * err, -targets.max_rate, targets.max_rate)
    d = np.where(on, rate / model.fps, 0.0)
    pivot = support_point(model, yaw, ground, pos)
    # unsteered rows keep their bits: turning about a pivot by 0 rounds (an agent must not
    # change because another one in its batch is steered)
    return (np.where(on, yaw + d, yaw),
            np.where(on[:, None], pivot + rotate_xz(ground - pivot, d), ground))
