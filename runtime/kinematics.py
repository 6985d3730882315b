"""Batched forward kinematics (NumPy only).

Pure functions over flat arrays: local rotations ``[..., J, 4]`` and root translations
``[..., 3]`` to world joint positions ``[..., J, 3]`` and world rotations ``[..., J, 4]``.
The leading axes ``...`` may be frames F, agents N, or both; J joints, E end sites.

The functions read only a hierarchy's arrays (``Hierarchy``: a ``skeleton.Skeleton``), so this
module does not import ``skeleton.py``, whose methods (``Skeleton.height``,
``Motion.positions``) call it: the dependency goes one way.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .rotations import quat_apply, quat_mul, quat_to_matrix

__all__ = ["Hierarchy", "bone_lengths", "end_site_positions", "forward_kinematics",
           "local_to_world_matrices", "with_ancestors"]


class Hierarchy(Protocol):
    """What forward kinematics reads of a ``skeleton.Skeleton``: parents (J,) (topological,
    ``parents[0] == -1``), rest offsets (J, 3), end-site parents (E,) and offsets (E, 3)."""

    @property
    def n_joints(self) -> int: ...
    @property
    def parents(self) -> np.ndarray: ...
    @property
    def offsets(self) -> np.ndarray: ...
    @property
    def end_site_parents(self) -> np.ndarray: ...
    @property
    def end_site_offsets(self) -> np.ndarray: ...


def forward_kinematics(
    skeleton: Hierarchy, rotations: np.ndarray, root_translation: np.ndarray,
    joints: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """World joint positions and rotations.

    Args:
        skeleton: parents and offsets (J joints).
        rotations: ``[..., J, 4]`` local rotations (w, x, y, z).
        root_translation: ``[..., 3]`` world position of the root joint.
        joints: optional joint indices to compute (with their ancestors, see
            ``with_ancestors``); the other entries are NaN. Default: all.

    Returns:
        positions ``[..., J, 3]`` and world rotations ``[..., J, 4]``, where for joint j with parent
        p: ``R_j = R_p * q_j`` and ``x_j = x_p + R_p offset_j``.
    """
    rotations = np.asarray(rotations, dtype=float)
    root_translation = np.asarray(root_translation, dtype=float)
    n = skeleton.n_joints
    if rotations.shape[-2:] != (n, 4):
        raise ValueError(f"rotations must be [..., {n}, 4]; got {rotations.shape}")
    lead = np.broadcast_shapes(rotations.shape[:-2], root_translation.shape[:-1])
    todo = range(1, n) if joints is None else with_ancestors(skeleton, joints)[1:]
    fill = np.empty if joints is None else (lambda shape: np.full(shape, np.nan))
    world_r = fill(lead + (n, 4))
    world_p = fill(lead + (n, 3))
    world_r[..., 0, :] = rotations[..., 0, :]
    world_p[..., 0, :] = root_translation
    parents = skeleton.parents
    offsets = skeleton.offsets
    for j in todo:
        p = parents[j]
        world_r[..., j, :] = quat_mul(world_r[..., p, :], rotations[..., j, :])
        world_p[..., j, :] = world_p[..., p, :] + quat_apply(world_r[..., p, :], offsets[j])
    return world_p, world_r


def with_ancestors(skeleton: Hierarchy, joints) -> list[int]:
    """Sorted joint indices (parents before children) of ``joints`` and all their ancestors,
    the root included."""
    keep = {0}
    for j in np.atleast_1d(np.asarray(joints, dtype=np.int64)).tolist():
        if not 0 <= j < skeleton.n_joints:
            raise ValueError(f"joint index {j} is outside 0..{skeleton.n_joints - 1}")
        while j > 0 and j not in keep:
            keep.add(j)
            j = int(skeleton.parents[j])
    return sorted(keep)


def end_site_positions(
    skeleton: Hierarchy, world_rotations: np.ndarray, world_positions: np.ndarray
) -> np.ndarray:
    """World positions ``[..., E, 3]`` of the end sites from the FK result."""
    esp = skeleton.end_site_parents
    return world_positions[..., esp, :] + quat_apply(
        world_rotations[..., esp, :], skeleton.end_site_offsets
    )


def bone_lengths(positions: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """Distances ``[..., J-1]`` from each non-root joint to its parent, from world positions."""
    parents = np.asarray(parents)
    return np.linalg.norm(positions[..., 1:, :] - positions[..., parents[1:], :], axis=-1)


def local_to_world_matrices(
    skeleton: Hierarchy, rotations: np.ndarray, root_translation: np.ndarray
) -> np.ndarray:
    """World 4x4 transforms ``[..., J, 4, 4]`` (column-vector convention) from the FK result."""
    pos, wr = forward_kinematics(skeleton, rotations, root_translation)
    m = np.zeros(pos.shape[:-1] + (4, 4))
    m[..., :3, :3] = quat_to_matrix(wr)
    m[..., :3, 3] = pos
    m[..., 3, 3] = 1.0
    return m
