"""Naturalness proxies: jerk, foot skating, floor penetration, joint angles out of range.

All are computed at one common frame rate (30 Hz by default, via ``runtime.resample``) so that
120 Hz takes and 30 Hz variants are comparable; every threshold is derived from the training takes.

- Jerk: ``|d^3 x / dt^3|`` of every joint's world position x (forward kinematics), by third
  differences times fps^3, averaged over joints and frames; ``jerk_ratio`` = variants / training.
- Feet: the joints named like foot/toe/ankle (else the lowest joints of the rest pose) and the end
  sites hanging from them (toe tips). Per foot point j, from the training takes: floor_j = median
  over takes of the take's minimum height of j; range_j = q99 - q01 of its height, at least a
  tenth of the leg L (the rest height of the root over the lowest joint); fast_j = q95 of its
  speed, at least sqrt(g L) (the speed scale of a leg swinging under gravity); contact when
  height < floor_j + ``contact_height`` * range_j AND speed < ``contact_speed`` * fast_j.
  The floors matter only where the feet never travel (a squat): there the takes' own range
  and speed are capture noise, and thresholds of a fifth and a tenth of them read planted
  feet as lifted; every foot that steps, hops or jumps clears both floors by far.
- Foot skating (cm/s): mean horizontal speed of the feet over the contact frames.
- Floor penetration: depth_j(t) = max(0, floor_j - height_j(t)); reported as the mean depth over all
  foot-frames (cm), the share of foot-frames with depth > 0, and the maximum depth (cm).
- Out of range: DOFs are the exponential maps (radians) of every joint's local rotation (the root
  with its heading removed); the share of a variant's DOF-frames outside
  ``[min - margin, max + margin]`` of that DOF over the training frames.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from varimo.runtime import Motion, Skeleton, end_site_positions, forward_kinematics
from varimo.runtime import rotations as R
from varimo.runtime.resample import resample

_FOOT = re.compile(r"foot|toe|ankle", re.IGNORECASE)
#: m/s^2, for the speed scale of a swinging leg
GRAVITY = 9.81


def _at(motions: Sequence[Motion], fps: float | None) -> list[Motion]:
    return [m if fps is None else resample(m, fps) for m in motions]


def foot_joints(skeleton: Skeleton) -> list[int]:
    """Indices of the contact joints: names containing foot/toe/ankle, else the joints whose
    rest height is within 5 % of the figure's height of the lowest joint."""
    idx = [j for j, n in enumerate(skeleton.names) if _FOOT.search(n)]
    if idx:
        return idx
    y = skeleton.rest_positions()[:, 1]
    return [int(j) for j in np.nonzero(y <= y.min() + 0.05 * skeleton.height())[0]]


def slower_foot_speed(feet: np.ndarray, fps: float, step_s: float = 0.1) -> np.ndarray:
    """Ground speed (m/s) of the slower of the feet, frame by frame: ``feet`` (..., F, K, 3)
    world positions of K foot joints -> (..., F - k), over steps of k = ``step_s`` seconds (per
    frame the sampled frames' jitter would read as speed). In a walk one foot stands at a time,
    so its median is how much the stance foot glides."""
    k = max(int(round(step_s * fps)), 1)
    d = np.linalg.norm(feet[..., k:, :, :][..., [0, 2]] - feet[..., :-k, :, :][..., [0, 2]],
                       axis=-1)
    return d.min(-1) * fps / k


def mean_jerk(motions: Sequence[Motion], fps: float | None = 30.0) -> float:
    """Mean magnitude of the third time derivative of joint positions (m/s^3), over all joints and
    frames of all ``motions`` (frame-weighted)."""
    total, count = 0.0, 0
    for m in _at(motions, fps):
        if m.n_frames < 4:
            continue
        j3 = np.diff(m.positions(), n=3, axis=0) * m.fps ** 3
        mag = np.linalg.norm(j3, axis=-1)
        total += float(mag.sum())
        count += mag.size
    if count == 0:
        raise ValueError("jerk needs motions of at least 4 frames")
    return total / count


def _leg_length(skeleton: Skeleton) -> float:
    """Rest height (metres) of the root over the lowest joint."""
    y = skeleton.rest_positions()[:, 1]
    return float(y[0] - y.min())


def _foot_tracks(m: Motion, feet: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heights (F, K), 3D speeds (F, K) and horizontal speeds (F, K) of the K foot points: the
    foot joints, then the end sites hanging from them (toe tips)."""
    skel = m.skeleton
    pos, wr = forward_kinematics(skel, m.rotations, m.root_translation)
    ends = [int(e) for e in np.nonzero(np.isin(skel.end_site_parents, feet))[0]]
    p = pos[:, feet]
    if ends:
        p = np.concatenate([p, end_site_positions(skel, wr, pos)[:, ends]], axis=1)
    if m.n_frames >= 2:
        v = np.gradient(p, axis=0) * m.fps
    else:
        v = np.zeros_like(p)
    return p[..., 1], np.linalg.norm(v, axis=-1), np.linalg.norm(v[..., [0, 2]], axis=-1)


@dataclass(frozen=True)
class FootReference:
    """Per foot joint thresholds derived from the training takes (see the module docstring).

    Attributes:
        feet: foot joint indices; the K foot points are these joints and then the end sites
            hanging from them.
        floor: (K,) floor height of each foot point, metres.
        height_threshold: (K,) contact when below this height, metres.
        speed_threshold: (K,) contact when slower than this, m/s.
        fps: the rate the tracks are evaluated at.
    """

    feet: tuple[int, ...]
    floor: np.ndarray
    height_threshold: np.ndarray
    speed_threshold: np.ndarray
    fps: float | None

    @classmethod
    def from_takes(cls, train: Sequence[Motion], fps: float | None = 30.0,
                   feet: Sequence[int] | None = None, contact_height: float = 0.2,
                   contact_speed: float = 0.1) -> FootReference:
        takes = _at(train, fps)
        if not takes:
            raise ValueError("need at least one training take")
        idx = list(feet) if feet is not None else foot_joints(takes[0].skeleton)
        if not idx:
            raise ValueError("no foot joints found; pass feet=[joint indices]")
        tracks = [_foot_tracks(m, idx) for m in takes]
        heights = np.concatenate([t[0] for t in tracks])
        speeds = np.concatenate([t[1] for t in tracks])
        floor = np.median(np.stack([t[0].min(axis=0) for t in tracks]), axis=0)
        lo, hi = np.quantile(heights, [0.01, 0.99], axis=0)
        leg = _leg_length(takes[0].skeleton)
        fast = np.maximum(np.quantile(speeds, 0.95, axis=0), np.sqrt(GRAVITY * leg))
        return cls(feet=tuple(int(j) for j in idx), floor=floor,
                   height_threshold=floor + contact_height * np.maximum(hi - lo, 0.1 * leg),
                   speed_threshold=contact_speed * fast, fps=fps)

    def measure(self, motions: Sequence[Motion]) -> dict[str, float]:
        """``foot_skate_cm_s``, ``contact_fraction``, ``floor_penetration_cm`` (mean depth over
        foot-frames), ``floor_penetration_fraction``, ``floor_penetration_max_cm``."""
        skate_sum, n_contact, n_frames = 0.0, 0, 0
        depth_sum, n_below, depth_max = 0.0, 0, 0.0
        for m in _at(motions, self.fps):
            h, s, sh = _foot_tracks(m, list(self.feet))
            contact = (h < self.height_threshold) & (s < self.speed_threshold)
            skate_sum += float(sh[contact].sum())
            n_contact += int(contact.sum())
            depth = np.maximum(0.0, self.floor - h)
            depth_sum += float(depth.sum())
            n_below += int((depth > 0).sum())
            depth_max = max(depth_max, float(depth.max(initial=0.0)))
            n_frames += h.size
        n_frames = max(n_frames, 1)
        return {
            "foot_skate_cm_s": 100.0 * skate_sum / n_contact if n_contact else 0.0,
            "contact_fraction": n_contact / n_frames,
            "floor_penetration_cm": 100.0 * depth_sum / n_frames,
            "floor_penetration_fraction": n_below / n_frames,
            "floor_penetration_max_cm": 100.0 * depth_max,
        }


def dof_values(motion: Motion) -> np.ndarray:
    """Exponential-map DOFs ``(F, 3 J)`` in radians, the root's heading removed."""
    rot = R.quat_normalize(motion.rotations)
    yaw = R.quat_yaw(rot[:, 0])
    rot = rot.copy()
    rot[:, 0] = R.quat_mul(R.quat_from_yaw(-yaw), rot[:, 0])
    return R.quat_to_expmap(rot).reshape(motion.n_frames, -1)


def dof_range(train: Sequence[Motion]) -> tuple[np.ndarray, np.ndarray]:
    """Per-DOF ``(min, max)`` over all training frames, each ``(3 J,)``."""
    v = np.concatenate([dof_values(m) for m in train], axis=0)
    return v.min(axis=0), v.max(axis=0)


def out_of_range_fraction(train: Sequence[Motion], variants: Sequence[Motion],
                          margin: float = np.deg2rad(1.0)) -> float:
    """Share of the variants' DOF-frames outside the training range widened by ``margin`` rad."""
    if margin < 0:
        raise ValueError(f"margin must be >= 0 radians; got {margin}")
    lo, hi = dof_range(train)
    v = np.concatenate([dof_values(m) for m in variants], axis=0)
    return float(np.mean((v < lo - margin) | (v > hi + margin)))
