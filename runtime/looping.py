"""Clips that loop seamlessly, the form game engines play a cyclic action in.

A variant a little longer than wanted is cut between two frames ``i`` and ``j`` where the pose
and its velocity agree best (``j - i`` within ``tolerance`` of the asked length, so a walk loops
on whole cycles), and the remaining difference is spread over the clip's last ``blend`` frames:
each joint's rotation is turned, by a smoothly growing share of ``q_i q_j^-1``, into the frame
that follows the clip, which is its first. The root's height does the same; its ground-plane
travel is kept (an engine's root motion carries it from one loop to the next), so a loop's
displacement is ``root[j] - root[i]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rotations import quat_conj, quat_from_yaw, quat_mul, quat_slerp, quat_yaw
from .skeleton import Motion

__all__ = ["TOLERANCE", "SEARCH_S", "LoopCut", "find_loop", "make_loop", "source_frames"]

#: how far a loop's length may move from the asked one (so a walk loops on whole cycles)
TOLERANCE = 0.15
#: seconds at the start of the source within which the loop may begin
SEARCH_S = 1.5


@dataclass(frozen=True)
class LoopCut:
    """Where a loop was cut: frames ``start:stop`` of the source, and the seam's pose cost
    (mean squared quaternion difference per joint, velocity included) before blending."""

    start: int
    stop: int
    cost: float


def _features(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Heading-free pose features (F, D) and their per-second velocities (F, D)."""
    q = np.array(motion.rotations, dtype=np.float64)
    yaw = quat_yaw(q[:, 0])
    q[:, 0] = quat_mul(quat_conj(quat_from_yaw(yaw)), q[:, 0])
    # one hemisphere per joint (q and -q are the same rotation)
    sign = np.sign(np.einsum("fjc,jc->fj", q, q[0]))
    q *= np.where(sign == 0, 1.0, sign)[..., None]
    height = motion.root_translation[:, 1:2] / max(motion.skeleton.height(), 1e-6)
    feats = np.concatenate([q.reshape(len(q), -1), height], axis=1)
    vel = np.gradient(feats, axis=0) * (motion.fps / 10.0)  # velocities over a tenth second
    return feats, vel


def source_frames(n_frames: int, fps: float) -> int:
    """Frames a source variant needs for a loop of about ``n_frames`` with the defaults: the
    longest allowed length after the latest allowed start."""
    return int(n_frames * (1 + TOLERANCE)) + int(SEARCH_S * fps) + 2


def find_loop(motion: Motion, n_frames: int, tolerance: float = TOLERANCE,
              search_s: float = SEARCH_S) -> LoopCut:
    """The cut ``start:stop`` whose ends agree best, ``stop - start`` within ``tolerance`` of
    ``n_frames`` and ``start`` within the first ``search_s`` seconds.

    Raises ValueError when ``motion`` is too short to hold such a cut.
    """
    n = int(n_frames)
    if n < 2:
        raise ValueError(f"a loop needs at least 2 frames; got {n}")
    lo, hi = max(2, int(np.floor(n * (1 - tolerance)))), int(np.ceil(n * (1 + tolerance)))
    last = motion.n_frames - 1
    if last < lo:
        raise ValueError(f"a {motion.n_frames}-frame motion cannot hold a loop of {n} frames")
    feats, vel = _features(motion)
    starts = np.arange(0, max(1, min(int(search_s * motion.fps), last - lo + 1)))
    best = LoopCut(0, min(n, last), np.inf)
    for length in range(lo, hi + 1):
        ok = starts[starts + length <= last]
        if not len(ok):
            break
        d = feats[ok] - feats[ok + length]
        dv = vel[ok] - vel[ok + length]
        cost = (d * d).sum(1) + (dv * dv).sum(1)
        # a mild preference for the asked length, so equal seams keep the user's choice
        cost = cost * (1 + 0.1 * abs(length - n) / n)
        k = int(np.argmin(cost))
        if cost[k] < best.cost:
            best = LoopCut(int(ok[k]), int(ok[k] + length), float(cost[k]))
    return best


def make_loop(motion: Motion, n_frames: int, blend_s: float = 0.3,
              tolerance: float = TOLERANCE) -> tuple[Motion, LoopCut]:
    """A clip of about ``n_frames`` frames whose last frame runs into its first.

    Args:
        motion: a variant at least ``n_frames * (1 + tolerance)`` frames long.
        n_frames: the wanted loop length; the loop has ``stop - start`` frames of the cut.
        blend_s: seconds over which the seam's difference is spread (at most half the loop).
        tolerance: how far the length may move to loop on whole cycles.

    Returns:
        (the loop, the cut it was taken from).
    """
    cut = find_loop(motion, n_frames, tolerance)
    i, j = cut.start, cut.stop
    loop = motion.slice(i, j)
    rot = np.array(loop.rotations, dtype=np.float64)
    root = np.array(loop.root_translation, dtype=np.float64)
    k = loop.n_frames
    b = int(np.clip(round(blend_s * motion.fps), 1, k // 2))
    # turn frame j into frame i: err = q_i q_j^-1 per joint, applied in growing shares
    err = quat_mul(motion.rotations[i], quat_conj(motion.rotations[j]))
    # the root keeps its travel direction: only its heading-free part is blended
    yaw_err = quat_yaw(err[0:1])
    err[0] = quat_mul(quat_conj(quat_from_yaw(yaw_err)), err[0:1])[0]
    s = (np.arange(1, b + 1) / (b + 1))
    w = s * s * (3 - 2 * s)  # smoothstep: no velocity jump where the blend begins
    ident = np.zeros_like(err)
    ident[:, 0] = 1.0
    for m, wt in zip(range(k - b, k), w, strict=True):
        # frame m is followed by m + 1; the blend's share reaches 1 at frame k (= source j)
        step = quat_slerp(ident, err, np.full(len(err), wt))
        rot[m] = quat_mul(step, rot[m])
    root[k - b:, 1] += w * (motion.root_translation[i, 1] - motion.root_translation[j, 1])
    out = Motion(skeleton=loop.skeleton, fps=loop.fps, root_translation=root, rotations=rot,
                 name=loop.name, source=loop.source,
                 meta={**loop.meta, "loop": {"start": i, "stop": j,
                                             "displacement": (motion.root_translation[j]
                                                              - motion.root_translation[i]
                                                              ).tolist()}})
    return out, cut
