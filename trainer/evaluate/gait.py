"""How a motion moves over the ground and swings its legs: gait period, thigh swing, ground
speed and the slower foot's glide, sequence by sequence.

- The *thigh flexion* of a leg is one exponential-map DOF of its top moving joint (the first
  joint of the leg partition whose DOFs move over the reference takes; an ASF ``hipjoint`` has
  none): the DOF with the largest standard deviation over those takes (``thigh_dofs``). Its
  index is a column of ``naturalness.dof_values`` (exponential maps, 3 per joint).
- *Gait period* (``gait_period``): the dominant cycle of the legs, the period of the sinusoid
  (plus an offset, least squares, both thighs) that explains most of the thighs' flexion. Exact
  for a sinusoidal gait whatever the number of cycles in the take; an autocorrelation's peak
  (or trough) is not, when a take holds 1.5 cycles (a CMU run) or 2.5 (a CMU walk): its
  estimate was 2 % long on a synthetic 2.5-cycle gait.
- *Thigh swing* (``thigh_swing``): peak-to-peak of the thigh flexion, mean over the legs.
- *Ground speed* (``ground_speed``): the root's mean ground speed over ``window_s`` steps (per
  frame the sampled frames' jitter would count as distance).
- *Slower foot* (``slower_foot``): median over frames of ``naturalness.slower_foot_speed`` of the
  foot joints (``trainer.prepare.foot_joints``): how much the stance foot glides.

``chunks`` cuts a long sample into pieces as long as the takes, so that figures which depend on
the span they are measured over (a peak-to-peak, a standard deviation) compare like with like.

Letters: F frames, K foot joints.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from varimo.runtime import Motion
from varimo.runtime.partitions import Partitions, find_partitions

from .naturalness import dof_values, slower_foot_speed

__all__ = ["chunks", "foot_joints_of", "gait_period", "ground_speed", "slower_foot",
           "thigh_dofs", "thigh_swing"]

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
    """Thigh flexion (F, 2) of both legs."""
    return dof_values(motion)[:, list(dofs)]


def _fit_power(x: np.ndarray, t: np.ndarray, freq: np.ndarray) -> np.ndarray:
    """Per frequency (Q,), the variance of the thighs ``x`` (F, 2) that a sinusoid of that
    frequency plus an offset explains (least squares), summed over the legs."""
    out = np.empty(len(freq))
    for q, f in enumerate(freq):
        w = 2.0 * np.pi * f * t
        basis = np.stack([np.ones_like(t), np.cos(w), np.sin(w)], axis=1)
        coef, *_ = np.linalg.lstsq(basis, x, rcond=None)
        out[q] = float(np.sum((basis @ coef - x.mean(axis=0)) ** 2))
    return out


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
    # a geometric grid (1 % steps), then two finer grids around the best
    freq = np.geomspace(1.0 / longest, 1.0 / shortest_s, 1 + int(np.log(longest / shortest_s)
                                                                 / np.log(1.01)))
    for _ in range(3):
        best = int(np.argmax(_fit_power(x, t, freq)))
        lo, hi = freq[max(best - 1, 0)], freq[min(best + 1, len(freq) - 1)]
        freq = np.linspace(lo, hi, 21)
    return float(1.0 / freq[int(np.argmax(_fit_power(x, t, freq)))])


def thigh_swing(motion: Motion, dofs: Sequence[int]) -> float:
    """Peak-to-peak thigh flexion (radians), mean over the legs."""
    return float(np.ptp(_flexion(motion, dofs), axis=0).mean())


def ground_speed(motion: Motion, window_s: float = 0.25) -> float:
    """Mean ground speed of the root (m/s) over ``window_s`` steps."""
    step = max(int(round(window_s * motion.fps)), 1)
    p = motion.root_translation[::step, [0, 2]]
    if len(p) < 2:
        return float("nan")
    return float(np.linalg.norm(np.diff(p, axis=0), axis=-1).mean() * motion.fps / step)


def foot_joints_of(motion: Motion) -> list[int]:
    """The foot joints the trainer finds (``trainer.prepare.foot_joints``)."""
    from varimo.trainer.prepare import foot_joints

    return foot_joints(motion.skeleton, find_partitions(motion.skeleton))


def slower_foot(motion: Motion, feet: Sequence[int] | None = None) -> float:
    """Median ground speed of the slower foot (m/s), over 0.1-s steps."""
    idx = list(feet) if feet is not None else foot_joints_of(motion)
    return float(np.median(slower_foot_speed(motion.positions()[:, idx], motion.fps)))


def chunks(motion: Motion, seconds: float) -> list[Motion]:
    """Consecutive pieces of ``seconds`` (the remainder dropped; the whole motion when it is
    shorter than one piece)."""
    n = max(int(round(seconds * motion.fps)), 1)
    if motion.n_frames < n:
        return [motion]
    return [motion.slice(k, k + n) for k in range(0, motion.n_frames - n + 1, n)]
