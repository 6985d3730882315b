"""Tracks: the clips of a streamed crowd whose agents join and leave (NumPy only).

A crowd driven by a simulator (``jupedsim.py``) has agents that exist only part of the run: a
pedestrian spawns, walks and reaches the exit. ``TrackRecorder`` collects the frames a crowd
returns, each with the ids of its rows, and ``finish`` turns them into one clip per agent plus
the frame at which it appears on the run's shared timeline, which is what the crowd writers
need to show it only while it exists (``write_usd(..., first_frames=...)``,
``write_gltf(..., first_frames=...)``).

The recorder keeps every ``every``-th frame of the run (a 120 Hz crowd written at 30 Hz keeps
every 4th): a run of 200 agents for two minutes at 120 Hz is about 2 GB of float64 frames, a
quarter of that at 30 Hz. Frames are copied when added, so the crowd may reuse its buffers.

Letters: A agents recorded, N agents in a frame, F frames, J joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varimo.runtime.crowd import Frame
from varimo.runtime.skeleton import Motion, Skeleton

__all__ = ["TrackRecorder", "Tracks"]


@dataclass
class Tracks:
    """One clip per agent of a run whose agents come and go.

    Attributes:
        skeleton: the crowd's skeleton.
        fps: frame rate of the recorded timeline (the crowd's rate divided by ``every``).
        n_frames: frames F of the shared timeline (from the first recorded frame to the last).
        ids: (A,) the caller's id of each agent (a JuPedSim agent id, say), ascending.
        first: (A,) frame of the shared timeline at which each agent's clip starts.
        root_translation: A arrays (F_a, 3): the root's world position, metres, y-up.
        rotations: A arrays (F_a, J, 4): local rotations (the root's entry is its world
            rotation), unit quaternions (w, x, y, z).
    """

    skeleton: Skeleton
    fps: float
    n_frames: int
    ids: np.ndarray
    first: np.ndarray
    root_translation: list[np.ndarray]
    rotations: list[np.ndarray]

    @property
    def n_agents(self) -> int:
        return len(self.ids)

    @property
    def counts(self) -> np.ndarray:
        """(A,) frames each agent exists for."""
        return np.array([len(t) for t in self.root_translation], dtype=np.int64)

    def motions(self, prefix: str = "agent") -> list[Motion]:
        """The clips as Motions named ``{prefix}_{id}`` (frame 0 = the agent's first frame)."""
        return [Motion(self.skeleton, self.fps, t, r, name=f"{prefix}_{int(i)}")
                for i, t, r in zip(self.ids, self.root_translation, self.rotations, strict=True)]

    def offsets(self) -> np.ndarray:
        """(A, 3) crowd-writer offsets that leave every agent where it was recorded: its
        first-frame ground position (the writers move a clip's first-frame root onto its
        offset; ``exporters.mesh.agent_translations``)."""
        out = np.zeros((self.n_agents, 3))
        for a, t in enumerate(self.root_translation):
            out[a, [0, 2]] = t[0, [0, 2]]
        return out

    def present(self, frame: int) -> np.ndarray:
        """(A,) bool: which agents exist at ``frame`` of the shared timeline."""
        return (self.first <= frame) & (frame < self.first + self.counts)


class TrackRecorder:
    """Collects crowd frames (with the ids of their rows) into per-agent ``Tracks``.

    Args:
        skeleton: the crowd's skeleton (``model.skeleton``).
        fps: the crowd's frame rate (``model.fps``).
        every: keep frames whose index is a multiple of this (1 keeps all).
    """

    def __init__(self, skeleton: Skeleton, fps: float, every: int = 1) -> None:
        if isinstance(every, bool) or not isinstance(every, int | np.integer) or every < 1:
            raise ValueError(f"every must be an integer >= 1; got {every!r}")
        if not (np.isfinite(fps) and fps > 0):
            raise ValueError(f"fps must be a positive number; got {fps!r}")
        self.skeleton = skeleton
        self.fps = float(fps)
        self.every = int(every)
        self._parts: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        self._last = -1

    def add(self, index: int, ids: np.ndarray, frame: Frame) -> bool:
        """Record frame ``index`` (frames in increasing order) whose rows belong to agents
        ``ids`` (N,); returns whether it was kept (``index % every == 0``)."""
        index = int(index)
        if index <= self._last:
            raise ValueError(f"frames must be added in increasing order; got {index} after "
                             f"{self._last}")
        self._last = index
        if index % self.every:
            return False
        ids = np.asarray(ids, dtype=np.int64)
        n, j = len(ids), self.skeleton.n_joints
        if frame.root_positions.shape != (n, 3) or frame.rotations.shape != (n, j, 4):
            raise ValueError(f"a frame of {n} ids needs root_positions ({n}, 3) and rotations "
                             f"({n}, {j}, 4); got {frame.root_positions.shape} and "
                             f"{frame.rotations.shape}")
        self._parts.append((index // self.every, ids.copy(), np.array(frame.root_positions),
                            np.array(frame.rotations)))
        return True

    def finish(self) -> Tracks:
        """The recorded frames as ``Tracks`` (the shared timeline starts at the first kept
        frame). An agent must exist in consecutive kept frames: one that leaves and comes
        back under the same id raises ValueError naming it."""
        j = self.skeleton.n_joints
        if not self._parts:
            return Tracks(self.skeleton, self.fps / self.every, 0, np.zeros(0, np.int64),
                          np.zeros(0, np.int64), [], [])
        start = self._parts[0][0]
        frames = np.concatenate([np.full(len(p[1]), p[0] - start) for p in self._parts])
        ids = np.concatenate([p[1] for p in self._parts])
        trans = np.concatenate([p[2] for p in self._parts]).reshape(-1, 3)
        rots = np.concatenate([p[3] for p in self._parts]).reshape(-1, j, 4)
        order = np.lexsort((frames, ids))  # by agent, then by frame
        ids, frames, trans, rots = ids[order], frames[order], trans[order], rots[order]
        uniq, begin = np.unique(ids, return_index=True)
        ends = np.append(begin[1:], len(ids))
        for a, (b, e) in enumerate(zip(begin, ends, strict=True)):
            if np.any(np.diff(frames[b:e]) != 1):
                raise ValueError(f"agent {int(uniq[a])} is missing from some frames between "
                                 "its first and its last: give a returning agent a new id")
        n_frames = self._parts[-1][0] - start + 1
        return Tracks(self.skeleton, self.fps / self.every, int(n_frames), uniq,
                      frames[begin].astype(np.int64),
                      [trans[b:e] for b, e in zip(begin, ends, strict=True)],
                      [rots[b:e] for b, e in zip(begin, ends, strict=True)])
