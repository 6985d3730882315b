"""Forward kinematics against a naive per-joint 4x4 matrix recursion."""

from __future__ import annotations

import numpy as np
import pytest

from varimo.runtime import rotations as rot
from varimo.runtime.kinematics import (
    bone_lengths,
    end_site_positions,
    forward_kinematics,
    local_to_world_matrices,
)
from varimo.runtime.skeleton import Motion, Skeleton


def _random_skeleton(n: int, seed: int) -> Skeleton:
    rng = np.random.default_rng(seed)
    parents = [-1] + [int(rng.integers(0, j)) for j in range(1, n)]
    leaves = [j for j in range(n) if j not in parents]
    return Skeleton(
        names=[f"j{j}" for j in range(n)], parents=parents, offsets=rng.normal(size=(n, 3)),
        end_site_parents=leaves, end_site_offsets=rng.normal(size=(len(leaves), 3)))


def _naive_fk(skel: Skeleton, q: np.ndarray, root: np.ndarray) -> np.ndarray:
    """World 4x4 per joint by explicit matrix products, one frame."""
    out = []
    for j in range(skel.n_joints):
        local = np.eye(4)
        local[:3, :3] = rot.quat_to_matrix(q[j])
        local[:3, 3] = root if j == 0 else skel.offsets[j]
        out.append(local if j == 0 else out[skel.parents[j]] @ local)
    return np.array(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fk_matches_naive_reference(seed: int) -> None:
    skel = _random_skeleton(12, seed)
    rng = np.random.default_rng(seed + 10)
    q = rng.normal(size=(5, 12, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    root = rng.normal(size=(5, 3))
    pos, wr = forward_kinematics(skel, q, root)
    mats = local_to_world_matrices(skel, q, root)
    for f in range(5):
        ref = _naive_fk(skel, q[f], root[f])
        # Products of ~12 rotations in float64: round-off far below 1e-12.
        np.testing.assert_allclose(pos[f], ref[:, :3, 3], atol=1e-12)
        np.testing.assert_allclose(rot.quat_to_matrix(wr[f]), ref[:, :3, :3], atol=1e-12)
        np.testing.assert_allclose(mats[f], ref, atol=1e-12)
        ends = end_site_positions(skel, wr[f], pos[f])
        ref_ends = [ref[p, :3, :3] @ o + ref[p, :3, 3]
                    for p, o in zip(skel.end_site_parents, skel.end_site_offsets, strict=True)]
        np.testing.assert_allclose(ends, ref_ends, atol=1e-12)


def test_fk_batches_over_agents_and_frames_and_keeps_bone_lengths() -> None:
    skel = _random_skeleton(9, 3)
    rng = np.random.default_rng(4)
    q = rng.normal(size=(3, 7, 9, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    root = rng.normal(size=(3, 7, 3))
    pos, _ = forward_kinematics(skel, q, root)
    single, _ = forward_kinematics(skel, q[2, 5], root[2, 5])
    np.testing.assert_allclose(pos[2, 5], single, atol=1e-14)
    lengths = bone_lengths(pos, skel.parents)
    np.testing.assert_allclose(lengths, np.broadcast_to(
        np.linalg.norm(skel.offsets[1:], axis=-1), lengths.shape), atol=1e-12)


def test_skeleton_validation_and_motion_shapes() -> None:
    with pytest.raises(ValueError, match="topological"):
        Skeleton(names=["a", "b"], parents=[-1, 1], offsets=np.zeros((2, 3)))
    with pytest.raises(ValueError, match="unique"):
        Skeleton(names=["a", "a"], parents=[-1, 0], offsets=np.zeros((2, 3)))
    skel = _random_skeleton(4, 5)
    with pytest.raises(ValueError, match=r"\(F, 4, 4\)"):
        Motion(skel, 120.0, np.zeros((3, 3)), np.zeros((3, 5, 4)))
    m = Motion(skel, 120.0, np.zeros((3, 3)), rot.quat_identity((3, 4)))
    assert m.n_frames == 3 and m.duration == pytest.approx(3 / 120)
    assert m.slice(1).n_frames == 2
    assert skel.same_as(skel) is None
    moved = Skeleton(skel.names, skel.parents, skel.offsets + [0, 0.01, 0])
    assert "differs by" in skel.same_as(moved)
    with pytest.raises(KeyError, match="joints are"):
        skel.index("nope")
