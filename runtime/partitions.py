"""The five body partitions of the paper's Figure 1 and the ancestor sets A_i of section 4.1.

Partitions: right arm, left arm, right leg, left leg, torso and head. The root joint is not in any
partition: its outputs (ground-plane translation, yaw rate, height, tilt; section 4.2) are
modelled by a predictor of its own, and the partitions' top joints (collars, hips, the first spine
joint) have no ancestors (A_i is empty), as in the paper's example of the right clavicle.

Partitions are found from the hierarchy and the rest pose:

1. The spine is the path from the root that always steps to the child whose subtree reaches
   highest (largest rest-pose y). Subtrees that branch off the spine are limb candidates.
2. A branch attached to the lower third of the spine whose subtree reaches below the root is a
   leg; one attached higher that reaches further than a fifth of the figure's size from its
   attachment point is an arm (whatever the rest pose: T-pose or arms hanging); anything else
   (eyes, a jaw) is torso and head.
3. The side comes from the joint names (``left``/``right`` prefixes, or ``l``/``r`` followed by
   an upper-case letter, digit or ``_``, or the CMU ASF bone names such as ``lfemur``); when the
   names do not tell, from the sign of the lateral offset: +x is the figure's left (a y-up figure
   facing +z, as CMU, HDM05 and most BVH files are).

An explicit mapping (a JSON object from partition name to joint names) overrides all of this for
unusual skeletons. Letters: J joints.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import FormatError, VarimoError
from .kinematics import end_site_positions, forward_kinematics
from .rotations import quat_identity
from .skeleton import Skeleton

__all__ = ["PARTITIONS", "AncestorSets", "Partitions", "ROOT", "find_partitions", "load_mapping",
           "name_side", "partitions_from_mapping"]

PARTITIONS = ("right_arm", "left_arm", "right_leg", "left_leg", "torso_head")
ROOT = "root"

_ASF_LIMB_BONES = {
    "hipjoint", "femur", "tibia", "foot", "toes", "clavicle", "humerus", "radius", "wrist",
    "hand", "fingers", "thumb",
}


@dataclass(frozen=True)
class Partitions:
    """Partition membership and ancestor sets of a skeleton.

    Attributes:
        label: per joint (J,), a name from ``PARTITIONS`` or ``"root"``.
        ancestors: per joint, A_i: the joint's ancestors in the same partition, top first
            (an ``AncestorSets``: each tuple is built when indexed).
    """

    label: tuple[str, ...]
    ancestors: Sequence[tuple[int, ...]]

    def members(self, partition: str) -> list[int]:
        """Joint indices of ``partition`` in topological order."""
        return [j for j, p in enumerate(self.label) if p == partition]

    def parent_joints(self, j: int) -> tuple[int, ...]:
        """J_pi = A_i + {j_i} (section 4.2): the joints that influence joint j."""
        return self.ancestors[j] + (j,)

    def as_mapping(self) -> dict[str, list[int]]:
        return {p: self.members(p) for p in PARTITIONS}


def name_side(name: str) -> str | None:
    """``"left"``, ``"right"`` or None from a joint name's prefix."""
    n = name.strip()
    low = n.lower()
    if low.startswith("left"):
        return "left"
    if low.startswith("right"):
        return "right"
    if re.match(r"^[lL](?=[A-Z0-9_])", n) or re.match(r"^L(?=[a-z])", n):
        return "left"
    if re.match(r"^[rR](?=[A-Z0-9_])", n) or re.match(r"^R(?=[a-z])", n):
        return "right"
    if low[:1] in "lr" and low[1:] in _ASF_LIMB_BONES:
        return "left" if low[0] == "l" else "right"
    return None


def _children(skeleton: Skeleton) -> list[list[int]]:
    """Children of every joint, ascending (one pass: ``Skeleton.children`` scans all joints)."""
    kids: list[list[int]] = [[] for _ in range(skeleton.n_joints)]
    for j in range(1, skeleton.n_joints):
        kids[int(skeleton.parents[j])].append(j)
    return kids


def _subtree(kids: list[list[int]], j: int) -> list[int]:
    """``j`` and its descendants, pre-order with children by descending index (the order the
    branch's points were always listed in, so means come out bit for bit the same)."""
    out: list[int] = []
    stack = [j]
    while stack:
        k = stack.pop()
        out.append(k)
        stack.extend(kids[k])
    return out


def _points(skeleton: Skeleton) -> tuple[np.ndarray, list[list[np.ndarray]]]:
    """Rest joint positions (J, 3) and, per joint, its own point plus its end sites."""
    pos, wr = forward_kinematics(skeleton, quat_identity((skeleton.n_joints,)), np.zeros(3))
    ends = end_site_positions(skeleton, wr, pos)
    pts = [[pos[j]] for j in range(skeleton.n_joints)]
    for e, j in enumerate(skeleton.end_site_parents):
        pts[int(j)].append(ends[e])
    return pos, pts


def find_partitions(skeleton: Skeleton) -> Partitions:
    """Partitions of ``skeleton`` found from its hierarchy, rest pose and joint names."""
    n = skeleton.n_joints
    kids = _children(skeleton)
    pos, pts = _points(skeleton)
    # highest point of every subtree, bottom-up (parents come before children): linear in J,
    # where a point list per subtree grew with J times the depth (3.5 GB for a 10 000 chain)
    top = np.array([max(float(q[1]) for q in pts[j]) for j in range(n)])
    for j in range(n - 1, 0, -1):
        par = int(skeleton.parents[j])
        top[par] = max(top[par], top[j])
    all_pts = np.array([q for k in range(n) for q in pts[k]])
    spine = [0]
    while kids[spine[-1]]:
        spine.append(max(kids[spine[-1]], key=lambda c: top[c]))
    on_spine = set(spine)
    label = ["torso_head"] * n
    label[0] = ROOT
    root_y = pos[0, 1]
    top_y = max(float(top[spine[-1]]), root_y + 1e-9)
    spine_x = pos[spine, 0].mean()
    size = max(float(np.ptp(all_pts, axis=0).max()), 1e-9)
    for s in spine:
        # height of the attachment point along the spine: 0 at the root, 1 at the top
        h = (pos[s, 1] - root_y) / (top_y - root_y)
        for c in kids[s]:
            if c in on_spine:
                continue
            branch = _subtree(kids, c)  # branches are disjoint: all of them together are O(J)
            p = np.array([q for k in branch for q in pts[k]])
            reach = float(np.linalg.norm(p - pos[s], axis=-1).max())
            if h < 0.35 and p[:, 1].min() < root_y - 0.15 * size:
                kind = "leg"
            elif h >= 0.35 and reach > 0.2 * size:
                kind = "arm"
            else:
                continue  # eyes, jaw, a tail: torso and head
            votes = [name_side(skeleton.names[k]) for k in branch]
            left, right = votes.count("left"), votes.count("right")
            if left != right:
                side = "left" if left > right else "right"
            else:
                side = "left" if float(np.mean(p[:, 0]) - spine_x) > 0 else "right"
            for k in branch:
                label[k] = f"{side}_{kind}"
    return _with_ancestors(skeleton, label)


class AncestorSets(Sequence):
    """A_i of every joint, each a tuple (top first) built when it is asked for.

    Stored as one link per joint, its nearest ancestor in the same partition (-1: none), so
    the sets take O(J) memory and time to build: as tuples they hold the sum of all depths
    (12.5 million entries for a 5 000-level chain). ``sets[j]`` walks the links, O(len(A_j)).
    """

    def __init__(self, up: np.ndarray) -> None:
        self.up = np.asarray(up, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.up)

    def __getitem__(self, j):  # type: ignore[override]
        if isinstance(j, slice):
            return tuple(self[k] for k in range(*j.indices(len(self))))
        chain: list[int] = []
        p = int(self.up[j])
        while p >= 0:
            chain.append(p)
            p = int(self.up[p])
        return tuple(reversed(chain))

    def __eq__(self, other: object) -> bool:
        if isinstance(other, AncestorSets):
            return bool(np.array_equal(self.up, other.up))
        return isinstance(other, Sequence) and len(other) == len(self) and all(
            tuple(a) == b for a, b in zip(other, self, strict=True))

    def __hash__(self) -> int:
        return hash(self.up.tobytes())

    def __repr__(self) -> str:
        return f"AncestorSets({list(self)!r})"


def _with_ancestors(skeleton: Skeleton, label: list[str]) -> Partitions:
    """The partitions with their A_i: one pass, parents before children, carrying each joint's
    nearest ancestor per partition (at most six labels, so O(J))."""
    n = skeleton.n_joints
    nearest: list[dict[str, int]] = [{} for _ in range(n)]
    up = np.full(n, -1, dtype=np.int64)
    for j in range(1, n):
        p = int(skeleton.parents[j])
        near = dict(nearest[p])
        near[label[p]] = p
        nearest[j] = near
        if label[j] != ROOT:
            up[j] = near.get(label[j], -1)
    return Partitions(label=tuple(label), ancestors=AncestorSets(up))


def partitions_from_mapping(skeleton: Skeleton, mapping: dict[str, list[str]],
                            source: str = "mapping") -> Partitions:
    """Partitions from an explicit ``{partition: [joint names]}`` mapping.

    Every non-root joint must appear exactly once; unknown partitions or joints are errors that
    name them.
    """
    label: list[str | None] = [None] * skeleton.n_joints
    label[0] = ROOT
    for part, names in mapping.items():
        if part not in PARTITIONS:
            raise VarimoError(f"{source}: unknown partition {part!r}; expected one of {PARTITIONS}")
        for name in names:
            if name not in skeleton.names:
                raise VarimoError(f"{source}: partition {part!r} names joint {name!r}, which the "
                                  f"skeleton does not have (joints: {list(skeleton.names)})")
            j = skeleton.names.index(name)
            if j == 0:
                raise VarimoError(f"{source}: {name!r} is the root, which has its own predictor "
                                  "and belongs to no partition")
            if label[j] is not None:
                raise VarimoError(f"{source}: joint {name!r} is in both {label[j]!r} and {part!r}")
            label[j] = part
    missing = [skeleton.names[j] for j, p in enumerate(label) if p is None]
    if missing:
        raise VarimoError(f"{source}: joints missing from every partition: {missing}")
    return _with_ancestors(skeleton, [str(p) for p in label])


def load_mapping(path: str | Path, skeleton: Skeleton) -> Partitions:
    """Partitions from a JSON mapping file (see ``partitions_from_mapping``)."""
    text = Path(path).read_text(encoding="utf-8")
    try:
        mapping = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FormatError(path, exc.lineno, f"not valid JSON: {exc.msg}") from None
    if not isinstance(mapping, dict) or not all(isinstance(v, list) for v in mapping.values()):
        raise FormatError(path, None, "expected a JSON object mapping partition names to lists "
                                      "of joint names")
    return partitions_from_mapping(skeleton, mapping, source=str(path))
