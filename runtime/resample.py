"""Resampling a Motion to another frame rate (NumPy only).

Frame ``k`` of the result lies at time ``k / fps``; the result covers the source's time span
``[0, (F - 1) / fps_source]``, so it has ``floor((F - 1) * fps / fps_source + eps) + 1`` frames.
Between two source frames, rotations are interpolated by slerp (``rotations.quat_slerp``, which
takes the shorter arc) and the root translation linearly.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .rotations import quat_slerp
from .skeleton import Motion

__all__ = ["resample", "resample_times"]


def resample_times(n_frames: int, fps_source: float, fps: float) -> np.ndarray:
    """Fractional source frame indices ``(F',)`` at which a resampled motion samples its source."""
    if n_frames < 1:
        raise ValueError("cannot resample a motion with no frames")
    span = (n_frames - 1) / fps_source  # seconds from the first to the last source frame
    n_out = int(np.floor(span * fps + 1e-9)) + 1
    return np.arange(n_out) * (fps_source / fps)


def resample(motion: Motion, fps: float) -> Motion:
    """``motion`` resampled to ``fps`` frames per second (slerp for rotations, linear for root).

    Args:
        motion: the source take (F frames at ``motion.fps``).
        fps: the target frame rate, positive.

    Returns:
        A Motion with F' frames (see the module docstring) at ``fps``; the same object when the
        rates already agree.
    """
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"target fps must be a positive number; got {fps}")
    if abs(fps - motion.fps) <= 1e-9 * motion.fps:
        return motion
    t = resample_times(motion.n_frames, motion.fps, fps)
    last = motion.n_frames - 1
    i0 = np.minimum(np.floor(t + 1e-9).astype(np.int64), last)
    i1 = np.minimum(i0 + 1, last)
    frac = np.clip(t - i0, 0.0, 1.0)
    root = motion.root_translation
    new_root = root[i0] * (1.0 - frac)[:, None] + root[i1] * frac[:, None]
    rot = motion.rotations
    j = rot.shape[1]
    new_rot = quat_slerp(rot[i0], rot[i1], np.repeat(frac[:, None], j, axis=1))
    return replace(motion, fps=fps, root_translation=new_root, rotations=new_rot)
