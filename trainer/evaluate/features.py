"""Frame features for evaluation, and the window distances every fidelity metric builds on.

Frame feature (one row per frame, after resampling to a common rate, 30 Hz by default, so that
windows defined in seconds mean the same at 120 Hz and 30 Hz):

- the 6D rotation feature (first two matrix columns, ``rotations.quat_to_6d``) of every joint's
  local rotation; for the root, the rotation with its heading removed,
  ``q_root' = yaw(-psi_t) * q_root`` where ``psi_t = rotations.quat_yaw(q_root)``, so the feature
  does not depend on which way the take walks;
- the root velocity: ground-plane velocity expressed in the heading frame (``R_y(-psi_t) v_xz``,
  2 values, m/s), vertical velocity (m/s) and yaw rate (rad/s), by central differences
  (``np.gradient``), each multiplied by ``velocity_weight``.

So a skeleton of J joints gives ``D = 6 J + 4`` values per frame. Two frames are compared by the
Euclidean distance of their features; two windows of L aligned frames by the MEAN of the L
per-frame distances (so a window distance is in the same units as a frame distance).

``body_frames`` gives another view of a frame, for the two-sample test and the pose range:
root-relative, heading-free joint positions and velocities in units of body height.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from varimo.runtime import Motion
from varimo.runtime import rotations as R
from varimo.runtime.resample import resample

DEFAULT_FPS = 30.0


def frame_features(motion: Motion, fps: float | None = DEFAULT_FPS,
                   velocity_weight: float = 1.0) -> np.ndarray:
    """Per-frame features ``(F, 6 J + 4)`` of ``motion`` resampled to ``fps`` (None: as is)."""
    m = motion if fps is None else resample(motion, fps)
    rot = R.quat_normalize(m.rotations)
    yaw = np.unwrap(R.quat_yaw(rot[:, 0]))
    root_rot = R.quat_mul(R.quat_from_yaw(-yaw), rot[:, 0])
    six = R.quat_to_6d(np.concatenate([root_rot[:, None], rot[:, 1:]], axis=1))
    f = m.n_frames
    if f >= 2:
        vel = np.gradient(m.root_translation, axis=0) * m.fps
        yaw_rate = np.gradient(yaw) * m.fps
    else:
        vel = np.zeros((f, 3))
        yaw_rate = np.zeros(f)
    # ground-plane velocity rotated into the heading frame: R_y(-psi) applied to (vx, 0, vz)
    c, s = np.cos(yaw), np.sin(yaw)
    v_side = c * vel[:, 0] - s * vel[:, 2]
    v_fwd = s * vel[:, 0] + c * vel[:, 2]
    root_vel = np.stack([v_side, v_fwd, vel[:, 1], yaw_rate], axis=-1) * velocity_weight
    return np.concatenate([six.reshape(f, -1), root_vel], axis=-1)


def features_of(motions: Sequence[Motion], fps: float | None = DEFAULT_FPS,
                velocity_weight: float = 1.0) -> list[np.ndarray]:
    """``frame_features`` of each motion; all must have the same number of joints."""
    motions = list(motions)
    if not motions:
        raise ValueError("need at least one motion")
    j = motions[0].skeleton.n_joints
    for m in motions:
        if m.skeleton.n_joints != j:
            raise ValueError(
                f"all motions must share one skeleton: {m.name or 'a motion'} has "
                f"{m.skeleton.n_joints} joints, {motions[0].name or 'the first'} has {j}")
    return [frame_features(m, fps, velocity_weight) for m in motions]


def seconds_to_frames(seconds: float, fps: float) -> int:
    """Window length in frames for ``seconds`` at ``fps`` (at least 1)."""
    if not (np.isfinite(seconds) and seconds > 0):
        raise ValueError(f"a window length must be a positive number of seconds; got {seconds}")
    return max(1, int(round(seconds * fps)))


def frame_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances ``(Fa, Fb)`` between the rows of ``a (Fa, D)`` and ``b (Fb, D)``."""
    sq = (np.sum(a * a, axis=1)[:, None] + np.sum(b * b, axis=1)[None, :] - 2.0 * a @ b.T)
    return np.sqrt(np.maximum(sq, 0.0))


def window_distances(d: np.ndarray, length: int) -> np.ndarray:
    """Window distances ``(Fa - L + 1, Fb - L + 1)`` from frame distances ``d (Fa, Fb)``.

    ``W[i, j] = (1 / L) sum_{k < L} d[i + k, j + k]``: the window of L frames starting at frame i of
    the first sequence against the one starting at j of the second, frames aligned one to one.
    """
    fa, fb = d.shape
    if length > fa or length > fb:
        raise ValueError(f"window of {length} frames is longer than a sequence ({fa}, {fb})")
    na, nb = fa - length + 1, fb - length + 1
    w = np.zeros((na, nb))
    for k in range(length):
        w += d[k:k + na, k:k + nb]
    return w / length


class TakeBank:
    """The frames of several sequences stacked, with the bookkeeping to reject windows that
    would straddle two sequences.

    Attributes:
        frames: (N, D) all frames, sequence after sequence.
        seq: (N,) the sequence index of each frame.
        starts: (S + 1,) offsets of the sequences in ``frames``.
    """

    def __init__(self, features: Sequence[np.ndarray]):
        feats = [np.asarray(f, dtype=float) for f in features]
        if not feats:
            raise ValueError("need at least one sequence")
        self.frames = np.concatenate(feats, axis=0)
        self.lengths = np.array([len(f) for f in feats], dtype=np.int64)
        self.starts = np.concatenate([[0], np.cumsum(self.lengths)])
        self.seq = np.repeat(np.arange(len(feats)), self.lengths)

    def window_valid(self, length: int) -> np.ndarray:
        """(N - L + 1,) True where a window of L frames starting there stays in one sequence."""
        n = len(self.frames)
        if length > n:
            return np.zeros(0, dtype=bool)
        i = np.arange(n - length + 1)
        return self.seq[i] == self.seq[i + length - 1]

    def windows_against(self, other: np.ndarray, length: int) -> np.ndarray:
        """Window distances ``(Fo - L + 1, N - L + 1)`` of ``other (Fo, D)`` against the bank;
        columns of windows straddling two sequences are +inf."""
        w = window_distances(frame_distances(other, self.frames), length)
        w[:, ~self.window_valid(length)] = np.inf
        return w


def body_frames(motion: Motion, fps: float | None = DEFAULT_FPS,
                positions: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The body as the two-sample test and the pose range see it, frame by frame, in units of
    the body height H (``Skeleton.height``, the rest pose's extent), so one threshold fits
    every skeleton.

    ``positions`` (F, J, 3), the motion's world joint positions when already computed, are used
    when no resampling is needed.

    Returns:
        positions (F, J, 3): root-relative, heading-free joint positions,
        ``R_y(-psi_t) (p_j(t) - p_root(t)) / H``; velocities (F, J, 3): the joints' world
        velocities in the same heading frame, ``R_y(-psi_t) dp_j/dt / H`` (per second, central
        differences): world rather than root-relative, so the root's travel and a gliding
        stance foot show; root height (F,): ``y_root / H`` above the floor y = 0 (levelled
        takes and the models trained on them share it).
    """
    m = motion if fps is None else resample(motion, fps)
    pos = positions if positions is not None and m is motion else m.positions()
    h = m.skeleton.height()
    back = R.quat_from_yaw(-R.quat_yaw(R.quat_normalize(m.rotations[:, 0])))[:, None]
    rel = R.quat_apply(back, pos - m.root_translation[:, None]) / h
    if m.n_frames >= 2:
        vel = R.quat_apply(back, np.gradient(pos, axis=0) * m.fps) / h
    else:
        vel = np.zeros_like(rel)
    return rel, vel, m.root_translation[:, 1] / h
