"""The capsule body: closed, outward-facing, bound to the right joints, posed rigidly by FK."""

from __future__ import annotations

import numpy as np
import pytest

from tests.exporters.helpers import synthetic_motion, synthetic_skeleton
from varimo.exporters.mesh import (
    RADIUS_MAX_FRACTION,
    RADIUS_MIN_FRACTION,
    bone_radii,
    capsule_body,
    rest_size,
    skin_normals,
    skin_vertices,
)
from varimo.runtime.kinematics import forward_kinematics
from varimo.runtime.rotations import quat_identity, quat_to_matrix
from varimo.runtime.skeleton import Skeleton


def test_body_shapes_and_binding():
    skel = synthetic_skeleton()
    body = capsule_body(skel)
    v = body.n_vertices
    assert body.vertices.shape == (v, 3) and body.normals.shape == (v, 3)
    assert body.faces.ndim == 2 and body.faces.shape[1] == 3
    assert body.faces.min() == 0 and body.faces.max() == v - 1
    assert body.joint.shape == (v,) and body.joint.dtype.kind == "i"
    # joints with a bone of positive length own vertices; leaf joints without end sites do not
    owners = set(body.joint.tolist())
    assert owners == {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11}
    np.testing.assert_allclose(np.linalg.norm(body.normals, axis=1), 1.0, atol=1e-12)


def test_each_capsule_is_closed_and_outward():
    trimesh = pytest.importorskip("trimesh", reason="trimesh is a test-only dependency")
    skel = synthetic_skeleton()
    body = capsule_body(skel)
    mesh = trimesh.Trimesh(body.vertices, body.faces, process=False)
    parts = mesh.split(only_watertight=False)
    # 11 child bones + 5 end sites, minus the zero-length hips->rknee_zero bone
    assert len(parts) == 15
    for p in parts:
        assert p.is_watertight and p.is_winding_consistent
        assert p.volume > 0  # positive volume: faces wind counter-clockwise seen from outside
    # the stored normals point the same way as the face normals (outward)
    fn = mesh.face_normals
    vn = body.normals[body.faces].mean(axis=1)
    assert np.all(np.sum(fn * vn, axis=1) > 0.5)


def test_capsule_surface_is_at_radius_from_its_bone():
    skel = synthetic_skeleton()
    body = capsule_body(skel, radius=0.03)
    pos, wr = forward_kinematics(skel, quat_identity((skel.n_joints,)), np.zeros(3))
    # vertices of the lhip->lknee capsule: distance to the segment equals the radius
    a, b = pos[9], pos[10]
    sel = body.joint == 9
    p = body.vertices[sel]
    t = np.clip((p - a) @ (b - a) / np.dot(b - a, b - a), 0, 1)
    d = np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)
    np.testing.assert_allclose(d, 0.03, atol=1e-12)  # exact construction, float rounding only


def test_radius_rule_is_clipped_per_skeleton():
    skel = synthetic_skeleton()
    h = rest_size(skel)
    r = bone_radii(skel)
    assert np.all(r >= RADIUS_MIN_FRACTION * h - 1e-15)
    assert np.all(r <= RADIUS_MAX_FRACTION * h + 1e-15)
    assert r.min() < r.max()  # the rule depends on the bone length
    with pytest.raises(ValueError, match="radius"):
        capsule_body(skel, radius=-1.0)


def test_lone_joint_gets_a_sphere():
    skel = Skeleton(names=("root",), parents=np.array([-1]), offsets=np.zeros((1, 3)))
    body = capsule_body(skel)
    assert body.n_vertices > 0 and np.all(body.joint == 0)


def test_rest_pose_reproduces_the_body():
    skel = synthetic_skeleton()
    body = capsule_body(skel)
    out = skin_vertices(body, skel, quat_identity((skel.n_joints,)), np.zeros(3))
    np.testing.assert_allclose(out, body.vertices, atol=1e-12)


def test_skin_matches_naive_per_vertex_matrices():
    """Against a naive reference: world matrix of the bound joint times inverse rest matrix."""
    m = synthetic_motion(n_frames=5)
    skel = m.skeleton
    body = capsule_body(skel)
    out = skin_vertices(body, skel, m.rotations, m.root_translation)
    assert out.shape == (5, body.n_vertices, 3)
    pos, wr = forward_kinematics(skel, m.rotations, m.root_translation)
    rest = skel.rest_positions()
    for f in range(5):
        for v in range(0, body.n_vertices, 37):
            j = body.joint[v]
            expect = pos[f, j] + quat_to_matrix(wr[f, j]) @ (body.vertices[v] - rest[j])
            np.testing.assert_allclose(out[f, v], expect, atol=1e-12)
    # rigid: distances between vertices of one joint are preserved
    sel = np.nonzero(body.joint == 6)[0]
    d0 = np.linalg.norm(body.vertices[sel[0]] - body.vertices[sel[1:]], axis=1)
    d3 = np.linalg.norm(out[3, sel[0]] - out[3, sel[1:]], axis=1)
    np.testing.assert_allclose(d0, d3, atol=1e-12)
    n = skin_normals(body, skel, m.rotations)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-12)


def test_skin_rejects_wrong_rotations():
    skel = synthetic_skeleton()
    body = capsule_body(skel)
    with pytest.raises(ValueError, match="rotations"):
        skin_vertices(body, skel, np.zeros((3, 4)), np.zeros(3))


def test_mesh_module_needs_numpy_only():
    """The runtime-only install has no trimesh/scipy: importing the body must not pull them in."""
    import subprocess
    import sys

    code = ("import sys; import varimo.exporters.mesh; "
            "bad = [m for m in ('trimesh', 'scipy', 'pxr', 'pygltflib') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_grid_offsets_are_centred_and_apart():
    from varimo.exporters.mesh import grid_offsets

    g = grid_offsets(7, 2.0)  # 3 columns x 3 rows
    assert g.shape == (7, 3) and np.all(g[:, 1] == 0)
    np.testing.assert_allclose(sorted(set(g[:, 0])), [-2.0, 0.0, 2.0])
    np.testing.assert_allclose(sorted(set(g[:, 2])), [-2.0, 0.0, 2.0])
    d = np.linalg.norm(g[:, None] - g[None], axis=-1)
    assert d[~np.eye(7, dtype=bool)].min() == pytest.approx(2.0)
    with pytest.raises(ValueError):
        grid_offsets(0, 1.0)


def test_agent_translations_put_first_root_at_offset():
    from varimo.exporters.mesh import agent_translations

    a, b = synthetic_motion(seed=0), synthetic_motion(seed=1).slice(5)
    off = np.array([[1.0, 0.0, 2.0], [-3.0, 0.5, 0.0]])
    t = agent_translations([a, b], off)
    for m, o, tr in zip((a, b), off, t, strict=True):
        start = m.root_translation[0] + tr
        np.testing.assert_allclose(start[[0, 2]], o[[0, 2]], atol=1e-12)
        assert start[1] == pytest.approx(m.root_translation[0, 1] + o[1])
    with pytest.raises(ValueError, match="offsets"):
        agent_translations([a, b], np.zeros((2, 2)))
    with pytest.raises(ValueError, match="offsets"):
        agent_translations([a, b], np.full((2, 3), np.nan))
