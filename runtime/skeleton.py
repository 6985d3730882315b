"""Skeleton and Motion: the flat-array data model every part of varimo shares (NumPy only).

Internally everything is in metres with +y up. What the source file used (its unit, its up axis,
its channel layout) is recorded so that exporters can restore it.

Letters: F frames, J joints, E end sites.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from . import rotations as rot
from .kinematics import end_site_positions, forward_kinematics

__all__ = ["Motion", "Skeleton"]


@dataclass(frozen=True)
class Skeleton:
    """A joint hierarchy in topological order (every parent before its children).

    Attributes:
        names: joint names, length J.
        parents: int array (J,), ``parents[0] == -1`` for the root, ``parents[j] < j`` otherwise.
        offsets: (J, 3) rest offset of each joint from its parent, metres, y-up. ``offsets[0]`` is
            the root's offset as the source file stated it (kept for round trips; the root's world
            position is the motion's root translation).
        end_site_parents: int array (E,), the joint each end site hangs from.
        end_site_offsets: (E, 3) end-site offsets from that joint, metres, y-up.
        channels: per joint, the source channel names (BVH style, for example
            ``("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")``).
        source_unit: the source's length unit, for example ``"cm"`` or ``"inch/0.45"``.
        meters_per_unit: metres per source unit (positions in metres = source values * this).
        up_axis: the source's up axis, ``"Y"`` or ``"Z"``.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    end_site_parents: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    end_site_offsets: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    channels: tuple[tuple[str, ...], ...] = ()
    source_unit: str = "m"
    meters_per_unit: float = 1.0
    up_axis: str = "Y"

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        parents = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        offsets = np.asarray(self.offsets, dtype=float).reshape(-1, 3)
        esp = np.asarray(self.end_site_parents, dtype=np.int64).reshape(-1)
        eso = np.asarray(self.end_site_offsets, dtype=float).reshape(-1, 3)
        n = len(names)
        if n == 0:
            raise ValueError("a skeleton needs at least one joint")
        if parents.shape != (n,) or offsets.shape != (n, 3):
            raise ValueError(
                f"skeleton with {n} names needs parents ({n},) and offsets ({n}, 3); "
                f"got {parents.shape} and {offsets.shape}"
            )
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, n)):
            raise ValueError("parents must be topological: parents[0] == -1, 0 <= parents[j] < j")
        if len(set(names)) != n:
            dup = sorted({x for x in names if names.count(x) > 1})
            raise ValueError(f"joint names must be unique; repeated: {dup}")
        if esp.shape[0] != eso.shape[0] or np.any((esp < 0) | (esp >= n)):
            raise ValueError("end_site_parents must index joints and match end_site_offsets")
        channels = tuple(tuple(str(c) for c in ch) for ch in self.channels)
        if channels and len(channels) != n:
            raise ValueError(f"channels must list {n} joints, got {len(channels)}")
        for name, value in (("parents", parents), ("offsets", offsets),
                            ("end_site_parents", esp), ("end_site_offsets", eso)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "channels", channels)

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of joint ``name``; a KeyError lists the joints when it is unknown."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint {name!r}; joints are {list(self.names)}") from None

    def children(self, j: int) -> list[int]:
        return [int(c) for c in np.nonzero(self.parents == j)[0]]

    def depth(self) -> np.ndarray:
        """Depth of each joint in the tree, (J,), root 0."""
        d = np.zeros(self.n_joints, dtype=np.int64)
        for j in range(1, self.n_joints):
            d[j] = d[self.parents[j]] + 1
        return d

    def rest_positions(self) -> np.ndarray:
        """World joint positions (J, 3) of the rest pose with the root at the origin."""
        pos, _ = forward_kinematics(self, rot.quat_identity((self.n_joints,)), np.zeros(3))
        return pos

    def height(self) -> float:
        """Extent of the rest pose along y (metres), with end sites: a scale for tolerances."""
        pos = self.rest_positions()
        ends = end_site_positions(self, rot.quat_identity((self.n_joints,)), pos)
        allp = np.concatenate([pos, ends], axis=0)
        return float(allp[:, 1].max() - allp[:, 1].min())

    def same_as(self, other: Skeleton, tol: float = 1e-4) -> str | None:
        """None when ``other`` has the same joints, parents and offsets (within ``tol`` metres),
        else a sentence saying how they differ."""
        if self.names != other.names:
            a, b = set(self.names), set(other.names)
            if a == b:
                return "the same joints in a different order"
            return (f"different joints: only in the first {sorted(a - b)[:6]}, "
                    f"only in the second {sorted(b - a)[:6]}")
        if not np.array_equal(self.parents, other.parents):
            j = int(np.nonzero(self.parents != other.parents)[0][0])
            return f"joint {self.names[j]!r} has a different parent"
        d = np.linalg.norm(self.offsets[1:] - other.offsets[1:], axis=-1)
        if d.size and d.max() > tol:
            j = int(np.argmax(d)) + 1
            return (f"offset of joint {self.names[j]!r} differs by {d.max() * 100:.3g} cm "
                    f"(tolerance {tol * 100:.3g} cm)")
        return None


@dataclass(frozen=True)
class Motion:
    """A take: root translation and local joint rotations sampled at ``fps``.

    Attributes:
        skeleton: the joint hierarchy.
        fps: frames per second.
        root_translation: (F, 3) world position of the root joint, metres, y-up.
        rotations: (F, J, 4) local joint rotations, unit quaternions (w, x, y, z).
        name: a label (usually the file stem).
        source: the path it was read from, if any.
        meta: free-form facts about how the take was read (for example the BVH reader's
            ``dropped_lead_frames``, ``file_frames``, ``frame_time``); copied on construction,
            carried by :meth:`slice`, ignored by ``==``.
    """

    skeleton: Skeleton
    fps: float
    root_translation: np.ndarray
    rotations: np.ndarray
    name: str = ""
    source: str = ""
    meta: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        rt = np.asarray(self.root_translation, dtype=float)
        r = np.asarray(self.rotations, dtype=float)
        j = self.skeleton.n_joints
        if r.ndim != 3 or r.shape[1:] != (j, 4):
            raise ValueError(f"rotations must be (F, {j}, 4); got {r.shape}")
        if rt.shape != (r.shape[0], 3):
            raise ValueError(f"root_translation must be ({r.shape[0]}, 3); got {rt.shape}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be a positive number; got {self.fps}")
        object.__setattr__(self, "root_translation", rt)
        object.__setattr__(self, "rotations", r)
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "meta", dict(self.meta or {}))

    @property
    def n_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the end of the last."""
        return self.n_frames / self.fps

    def slice(self, start: int, stop: int | None = None) -> Motion:
        """Frames ``start:stop`` as a new Motion."""
        return replace(self, root_translation=self.root_translation[start:stop],
                       rotations=self.rotations[start:stop])

    def positions(self) -> np.ndarray:
        """World joint positions (F, J, 3) by forward kinematics."""
        return forward_kinematics(self.skeleton, self.rotations, self.root_translation)[0]
