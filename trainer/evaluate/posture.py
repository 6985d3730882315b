"""Whether a motion keeps the takes' body: how much its joints move, whether its poses stay in
the takes' envelope, whether it keeps the takes' height, and whether a joint ever jumps.

All thresholds come from the reference takes (levelled, so the floor is y = 0):

- *Motion amplitude* (``dof_amplitude``): per DOF (``naturalness.dof_values``: the exponential
  maps of every joint, the root's without its heading), the standard deviation within a piece
  of motion, root-mean-squared over the pieces. Long samples are cut into pieces as long as the
  takes (``gait.piece_bounds``; the takes too, so the takes read 1), so a 60-s sample that drifts
  slowly is not credited with amplitude the takes never had time to show.
  ``amplitude_ratios`` divides a set's amplitude by the takes', for the DOFs that move in the
  takes (more than ``MOVING_RAD``: fingers, eyes and the DOFs a model holds at their mean have
  no ratio).
- *Pose range, heading-free* (``PoseRange``): per joint and axis, the range of the takes'
  root-relative, heading-free positions (``features.body_frames``, in body heights) widened by
  ``margin`` (0.1 body height) on either side; a frame is out of range when any joint leaves
  it. Positions rather than angles: a crouch or a limb folded through the body shows, the
  twist of a joint about its own bone (which no viewer sees) does not.
- *Root height* (``root_height_ratios``): the median root height of every ``window_s`` (10 s)
  window of a motion over the takes' median root height.
- *Largest joint step* (``largest_joint_step``): the largest distance (metres) any joint moves
  between two consecutive frames. Per frame, so compare motions at one frame rate.

Letters: F frames, J joints, D DOFs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from varimo.runtime import Motion

from .features import body_frames
from .gait import chunks, piece_bounds
from .naturalness import dof_values

__all__ = ["MOVING_RAD", "PoseRange", "amplitude_ratios", "dof_amplitude", "largest_joint_step",
           "root_height_ratios"]

#: A DOF whose amplitude over the takes is below this (radians, a degree) has no amplitude ratio.
MOVING_RAD = float(np.deg2rad(1.0))


def dof_amplitude(motions: Sequence[Motion], piece_s: float | None = None) -> np.ndarray:
    """Per DOF (D,), the standard deviation within each piece of ``piece_s`` seconds (None: each
    motion whole), root-mean-squared over all pieces of all ``motions``."""
    var = []
    for m in motions:
        v = dof_values(m)
        var += [v[a:b].var(axis=0) for a, b in piece_bounds(len(v), m.fps, piece_s)]
    return np.sqrt(np.mean(var, axis=0))


def amplitude_ratios(takes: Sequence[Motion], motions: Sequence[Motion],
                     piece_s: float | None = None) -> np.ndarray:
    """``dof_amplitude`` of ``motions`` over that of the ``takes`` (both in pieces of
    ``piece_s``), for the DOFs that move in the takes (``MOVING_RAD``)."""
    ref = dof_amplitude(takes, piece_s)
    moving = ref > MOVING_RAD
    return dof_amplitude(motions, piece_s)[moving] / ref[moving]


@dataclass(frozen=True)
class PoseRange:
    """The takes' per joint and axis range of heading-free positions, widened by ``margin``.

    Attributes:
        low, high: (J, 3) bounds in body heights; margin: the widening, body heights.
    """

    low: np.ndarray
    high: np.ndarray
    margin: float

    @classmethod
    def from_takes(cls, takes: Sequence[Motion], margin: float = 0.1) -> PoseRange:
        if margin < 0:
            raise ValueError(f"margin must be >= 0 body heights; got {margin}")
        rel = np.concatenate([body_frames(m, None)[0] for m in takes])
        return cls(rel.min(axis=0) - margin, rel.max(axis=0) + margin, float(margin))

    def outside(self, motion: Motion, positions: np.ndarray | None = None) -> np.ndarray:
        """(F,) True where some joint leaves the range (``positions``: the motion's world
        joint positions when already computed)."""
        rel = body_frames(motion, None, positions)[0]
        return np.any((rel < self.low) | (rel > self.high), axis=(1, 2))

    def share_outside(self, motion: Motion, positions: np.ndarray | None = None) -> float:
        """Share of ``motion``'s frames out of range."""
        return float(self.outside(motion, positions).mean())


def root_height_ratios(takes: Sequence[Motion], motion: Motion,
                       window_s: float = 10.0) -> np.ndarray:
    """Median root height of each consecutive ``window_s`` window of ``motion`` (the whole
    motion when shorter) over the takes' median root height."""
    ref = float(np.median(np.concatenate([m.root_translation[:, 1] for m in takes])))
    return np.array([np.median(p.root_translation[:, 1]) for p in chunks(motion, window_s)]) / ref


def largest_joint_step(motion: Motion, positions: np.ndarray | None = None) -> float:
    """The largest per-frame displacement of any joint (metres); ``positions`` (F, J, 3): the
    motion's own when already computed."""
    pos = motion.positions() if positions is None else positions
    if len(pos) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(pos, axis=0), axis=-1).max())
