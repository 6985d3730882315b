"""How a motion moves over the ground and swings its legs: gait period, thigh swing, ground
speed and the slower foot's glide, sequence by sequence.

- The *thigh flexion* of a leg is one exponential-map DOF of its top moving joint (the first
  joint of the leg partition whose DOFs move over the reference takes; an ASF ``hipjoint`` has
  none): the DOF with the largest standard deviation over those takes (``thigh_dofs``). Its
  index is a column of ``naturalness.dof_values`` (exponential maps, 3 per joint).
- *Gait period* (``gait_period``): the dominant cycle of the legs, the period of the sinusoid
  (plus an offset, least squares, both thighs) that explains most of the thighs' flexion. Exact
  for a sinusoidal gait whatever the number of cycles in the take; an autocorrelation's peak
  (or trough) is not, when a take holds one and a half cycles (a CMU run) or two and a half
  (a CMU walk): it reads long on such a synthetic gait.
- *Thigh swing* (``thigh_swing``): peak-to-peak of the thigh flexion, mean over the legs (the
  median over pieces of a long sample).
- *Ground speed* (``ground_speed``): the root's mean ground speed over ``window_s`` steps (per
  frame the sampled frames' jitter would count as distance).
- *Slower foot* (``slower_foot``): median over frames of ``naturalness.slower_foot_speed`` of the
  foot joints (``trainer.levelling.foot_joints``): how much the stance foot glides.

``chunks`` cuts a long sample into pieces as long as the takes, so that figures which depend on
the span they are measured over (a peak-to-peak, a standard deviation) compare like with like.

Letters: F frames, K foot joints.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from varimo.runtime import Motion
from varimo.runtime import rotations as R
from varimo.runtime.partitions import Partitions, find_partitions

from ..levelling import foot_joints
from .naturalness import dof_values, slower_foot_speed

__all__ = ["chunks", "foot_joints_of", "gait_period", "ground_speed", "piece_bounds",
           "slower_foot", "thigh_dofs", "thigh_swing"]

#: A joint moves when one of its DOFs varies more than this over the takes (radians; as the
#: trainer's ``dataset.CONSTANT_STD``).
MOVING_STD = 1e-3


def thigh_dofs(takes: Sequence[Motion], partitions: Partitions | None = None) -> list[int]:
    """``dof_values`` column of each leg's thigh flexion (right leg first)."""
    takes = list(takes)
    parts = partitions or find_partitions(takes[0].skeleton)
    std = np.concatenate([dof_values(m) for m in takes]).std(axis=0)
    out = []
    for leg in ("right_leg", "left_leg"):
        for j in parts.members(leg):
            if std[3 * j:3 * j + 3].max() >= MOVING_STD:
                out.append(3 * j + int(np.argmax(std[3 * j:3 * j + 3])))
                break
        else:
            raise ValueError(f"no joint of the {leg.replace('_', ' ')} moves in the takes")
    return out


def _flexion(motion: Motion, dofs: Sequence[int]) -> np.ndarray:
    """Thigh flexion (F, 2) of both legs: ``dof_values`` columns, computed for their joints
    only (a 60-s sample's 43 joints would cost 20 times as much)."""
    dofs = list(dofs)
    joints = sorted({d // 3 for d in dofs})
    if 0 in joints:  # the root's DOFs need its heading removed first
        return dof_values(motion)[:, dofs]
    ex = R.quat_to_expmap(motion.rotations[:, joints])
    return np.stack([ex[:, joints.index(d // 3), d % 3] for d in dofs], axis=1)


def _fit_power(x: np.ndarray, t: np.ndarray, freq: np.ndarray) -> np.ndarray:
    """Per frequency (Q,), the variance of the thighs ``x`` (F, L) that a sinusoid of that
    frequency plus an offset explains (least squares), summed over the legs: with the basis
    B = [1, cos, sin], the normal equations G b = r (G = B^T B, r = B^T x), and the explained
    part |B b - mean|^2 = b . r - F mean^2 (the offset column keeps the mean in B b)."""
    w = 2.0 * np.pi * freq[:, None] * t[None, :]
    c, s = np.cos(w), np.sin(w)
    f = float(len(t))
    g = np.empty((len(freq), 3, 3))
    g[:, 0, 0] = f
    g[:, 0, 1] = g[:, 1, 0] = c.sum(1)
    g[:, 0, 2] = g[:, 2, 0] = s.sum(1)
    g[:, 1, 1] = (c * c).sum(1)
    g[:, 1, 2] = g[:, 2, 1] = (c * s).sum(1)
    g[:, 2, 2] = (s * s).sum(1)
    r = np.stack([np.broadcast_to(x.sum(0), (len(freq), x.shape[1])), c @ x, s @ x], axis=1)
    b = np.linalg.solve(g, r)
    return np.sum(b * r, axis=(1, 2)) - f * float(np.sum(x.mean(0) ** 2))


def gait_period(motion: Motion, dofs: Sequence[int], shortest_s: float = 0.25,
                longest_s: float = 4.0) -> float:
    """Seconds per gait cycle: the period, between ``shortest_s`` and ``longest_s`` (and at most
    the motion's duration), of the sinusoid that best fits the thighs' flexion; NaN when the
    thighs do not move."""
    x = _flexion(motion, dofs)
    t = np.arange(len(x)) / motion.fps
    longest = min(longest_s, motion.duration)
    if len(x) < 4 or not np.all(x.std(axis=0) > 1e-9) or longest <= shortest_s:
        return float("nan")
    # a geometric grid (1 % steps), then three finer grids around the best
    freq = np.geomspace(1.0 / longest, 1.0 / shortest_s, 1 + int(np.log(longest / shortest_s)
                                                                 / np.log(1.01)))
    for _ in range(3):
        best = int(np.argmax(_fit_power(x, t, freq)))
        lo, hi = freq[max(best - 1, 0)], freq[min(best + 1, len(freq) - 1)]
        freq = np.linspace(lo, hi, 21)
    return float(1.0 / freq[int(np.argmax(_fit_power(x, t, freq)))])


def thigh_swing(motion: Motion, dofs: Sequence[int], piece_s: float | None = None) -> float:
    """Peak-to-peak thigh flexion (radians), mean over the legs; with ``piece_s``, the median
    over the motion's consecutive pieces of that length (``piece_bounds``)."""
    x = _flexion(motion, dofs)
    return float(np.median([np.ptp(x[a:b], axis=0).mean()
                            for a, b in piece_bounds(len(x), motion.fps, piece_s)]))


def ground_speed(motion: Motion, window_s: float = 0.25) -> float:
    """Mean ground speed of the root (m/s) over ``window_s`` steps."""
    step = max(int(round(window_s * motion.fps)), 1)
    p = motion.root_translation[::step, [0, 2]]
    if len(p) < 2:
        return float("nan")
    return float(np.linalg.norm(np.diff(p, axis=0), axis=-1).mean() * motion.fps / step)


def foot_joints_of(motion: Motion) -> list[int]:
    """The foot joints the trainer finds (``trainer.levelling.foot_joints``)."""
    return foot_joints(motion.skeleton, find_partitions(motion.skeleton))


def slower_foot(motion: Motion, feet: Sequence[int] | None = None,
                positions: np.ndarray | None = None) -> float:
    """Median ground speed of the slower foot (m/s), over 0.1-s steps; ``positions`` (F, J, 3)
    are the motion's own when already computed."""
    idx = list(feet) if feet is not None else foot_joints_of(motion)
    pos = motion.positions() if positions is None else positions
    return float(np.median(slower_foot_speed(pos[:, idx], motion.fps)))


def piece_bounds(n_frames: int, fps: float, seconds: float | None) -> list[tuple[int, int]]:
    """(start, stop) frames of consecutive pieces of ``seconds`` (the remainder dropped; one
    piece, the whole, when shorter than a piece or ``seconds`` is None)."""
    n = n_frames if seconds is None else max(int(round(seconds * fps)), 1)
    if n_frames < n:
        return [(0, n_frames)]
    return [(k, k + n) for k in range(0, n_frames - n + 1, n)]


def chunks(motion: Motion, seconds: float) -> list[Motion]:
    """Consecutive pieces of ``seconds`` (``piece_bounds``) as Motions."""
    return [motion.slice(a, b) for a, b in piece_bounds(motion.n_frames, motion.fps, seconds)]
