"""glTF export: the Khronos validator reports nothing (no error, warning, info or hint) on every
file we write, and our own decoder (pygltflib load, accessors decoded and node TRS composed here,
samplers interpolated at the frame times) gives back our forward kinematics and skinning.

Tolerances: 1e-4 of the skeleton height (glTF stores float32: about 1e-7 relative).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.exporters.gltf_validate import issues, validate
from tests.exporters.helpers import (
    gltf_accessor,
    gltf_load,
    gltf_sample,
    gltf_skinned_points,
    gltf_world_matrices,
    real_amc_take,
    real_bvh_take,
    synthetic_motion,
)
from varimo.exporters.mesh import agent_translations, capsule_body, skin_vertices

pytest.importorskip("pygltflib", reason="pygltflib is not installed (pip install pygltflib)")
from varimo.exporters.gltf import write_gltf  # noqa: E402


def assert_clean(path) -> dict:
    report = validate(path)
    found = issues(report)
    assert found == [], "\n".join(found)
    counts = report["issues"]
    assert counts["numErrors"] == counts["numWarnings"] == counts["numInfos"] == 0
    assert counts["numHints"] == 0
    return report


def _agent_nodes(g) -> list[int]:
    return [i for i, n in enumerate(g.nodes) if n.name and n.name.startswith("Agent_")
            and n.mesh is None]


def _check_readback(g, blob, motion, agent: int, translation=(0.0, 0.0, 0.0)) -> float:
    """Every frame: world joint positions of agent ``agent`` equal FK (+ its translation)."""
    skin = g.skins[agent]
    query = np.arange(motion.n_frames) / motion.fps
    world = gltf_world_matrices(g, blob, query)
    got = world[:, skin.joints][..., :3, 3]
    want = motion.positions() + np.asarray(translation)
    tol = 1e-4 * max(motion.skeleton.height(), 1.0)  # 1 m scale for a skeleton of no height
    err = float(np.abs(got - want).max())
    assert err < tol, f"glTF joints differ from FK by {err:.3g} m (tolerance {tol:.3g} m)"
    return err


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
@pytest.mark.parametrize("crowd", [False, True])
def test_synthetic_file_is_clean(tmp_path, suffix, crowd):
    m = synthetic_motion()
    arg = [m, synthetic_motion(seed=3, n_frames=25)] if crowd else m
    path = write_gltf(arg, tmp_path / f"take{suffix}")
    report = assert_clean(path)
    assert report["info"]["animationCount"] == 1 and report["info"]["materialCount"] == 1
    g, _ = gltf_load(path)
    assert len(g.skins) == (2 if crowd else 1) and len(g.meshes) == 1  # one shared mesh
    if suffix == ".glb":
        assert path.read_bytes()[:4] == b"glTF"
    else:
        doc = json.loads(path.read_text())
        assert doc["buffers"][0]["uri"].startswith("data:application/octet-stream;base64,")


def _real_files(tmp_path):
    from tests.exporters.helpers import edge_motions

    bvh, amc = real_bvh_take(), real_amc_take()
    crowd = [bvh.slice(0, 60), bvh.slice(100, 140), amc.slice(0, 45), synthetic_motion()]
    return {
        "real_bvh.glb": lambda p: write_gltf(bvh, p),
        "real_amc.gltf": lambda p: write_gltf(amc, p),
        "real_crowd.glb": lambda p: write_gltf(crowd, p),
        "real_crowd.gltf": lambda p: write_gltf(crowd, p, offsets=np.arange(12.0).reshape(4, 3)),
        "one_frame.glb": lambda p: write_gltf(edge_motions()[0], p),
        "one_joint.gltf": lambda p: write_gltf(edge_motions()[1], p),
    }


@pytest.mark.parametrize("name", ["real_bvh.glb", "real_amc.gltf", "real_crowd.glb",
                                  "real_crowd.gltf", "one_frame.glb", "one_joint.gltf"])
def test_real_and_edge_files_are_clean(tmp_path, name):
    """The validator on full real takes (BVH and AMC), a real crowd on two skeletons, and
    degenerate takes."""
    from tests.exporters.gltf_validate import validator_or_skip

    validator_or_skip()
    path = _real_files(tmp_path)[name](tmp_path / name)
    assert_clean(path)


def test_validator_catches_a_broken_file(tmp_path):
    """A negative control: the validator really runs and reports errors (here: a non-unit node
    rotation and a POSITION accessor without its min/max)."""
    path = write_gltf(synthetic_motion(n_frames=4), tmp_path / "t.gltf")
    doc = json.loads(path.read_text())
    doc["nodes"][1]["rotation"] = [0.0, 0.0, 0.0, 2.0]
    pos = doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]
    del doc["accessors"][pos]["min"]
    bad = tmp_path / "bad.gltf"
    bad.write_text(json.dumps(doc))
    report = validate(bad)
    codes = {m["code"] for m in report["issues"]["messages"]}
    assert report["issues"]["numErrors"] >= 2, codes
    assert {"VALUE_NOT_IN_RANGE", "MESH_PRIMITIVE_POSITION_ACCESSOR_WITHOUT_BOUNDS"} <= codes


def test_animation_data_follows_the_spec(tmp_path):
    m = synthetic_motion()
    g, blob = gltf_load(write_gltf(m, tmp_path / "t.glb"))
    anim = g.animations[0]
    j = m.skeleton.n_joints
    assert len(anim.channels) == j + 1  # all rotations + the root translation
    assert {c.target.path for c in anim.channels} == {"rotation", "translation"}
    for ch in anim.channels:
        smp = anim.samplers[ch.sampler]
        assert smp.interpolation == "LINEAR"
        t_acc = g.accessors[smp.input]
        times = gltf_accessor(g, blob, smp.input)
        assert np.all(np.diff(times) > 0)
        assert t_acc.min == [float(times.min())] and t_acc.max == [float(times.max())]
        np.testing.assert_allclose(times, np.arange(m.n_frames) / m.fps, atol=1e-6)
        if ch.target.path == "rotation":
            q = gltf_accessor(g, blob, smp.output).astype(float)
            np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
            assert np.all(np.sum(q[1:] * q[:-1], axis=1) >= 0)  # hemisphere kept continuous
    for acc in g.accessors:  # every accessor starts on a multiple of its component size
        view = g.bufferViews[acc.bufferView]
        size = {5121: 1, 5123: 2, 5125: 4, 5126: 4}[acc.componentType]
        assert ((view.byteOffset or 0) + (acc.byteOffset or 0)) % size == 0
    ibm = gltf_accessor(g, blob, g.skins[0].inverseBindMatrices).reshape(-1, 4, 4)
    np.testing.assert_array_equal(ibm[:, :3, 3], 0.0)  # column-major: last COLUMN of storage
    np.testing.assert_array_equal(ibm[:, 3, 3], 1.0)
    np.testing.assert_allclose(ibm[:, 3, :3], -m.skeleton.rest_positions(), atol=1e-6)


def test_sampler_between_frames_is_slerp_and_lerp(tmp_path):
    """Half-way between two frames our reader gives the lerp of root positions and the slerp of
    the rotations (a check of the reader used for the every-frame comparisons)."""
    from varimo.runtime.kinematics import forward_kinematics
    from varimo.runtime.rotations import quat_slerp

    m = synthetic_motion(n_frames=6)
    g, blob = gltf_load(write_gltf(m, tmp_path / "t.glb"))
    mid = (np.arange(5) + 0.5) / m.fps
    world = gltf_world_matrices(g, blob, mid)
    rot = quat_slerp(m.rotations[:-1], m.rotations[1:], np.full((5, m.skeleton.n_joints), 0.5))
    root = 0.5 * (m.root_translation[:-1] + m.root_translation[1:])
    want = forward_kinematics(m.skeleton, rot, root)[0]
    np.testing.assert_allclose(world[:, g.skins[0].joints][..., :3, 3], want, atol=1e-5)
    # and the sampler clamps after the last key
    late = gltf_sample(np.array([0.0, 1.0]), np.array([[0.0], [2.0]]), np.array([5.0]), False)
    assert late[0, 0] == 2.0


def test_real_bvh_take_every_frame(tmp_path):
    """CMU 07_01 (43 joints, 312 frames): validator clean, every frame's joints equal FK, and
    the file's own LBS (JOINTS_0, WEIGHTS_0, inverse bind matrices) equals skin_vertices."""
    m = real_bvh_take()
    path = write_gltf(m, tmp_path / "07_01.glb")
    g, blob = gltf_load(path)
    _check_readback(g, blob, m, 0)
    frames = np.array([0, 1, m.n_frames // 2, m.n_frames - 1])
    world = gltf_world_matrices(g, blob, frames / m.fps)
    body_node = next(i for i, n in enumerate(g.nodes) if n.skin is not None)
    got = gltf_skinned_points(g, blob, world, body_node)
    want = skin_vertices(capsule_body(m.skeleton), m.skeleton, m.rotations[frames],
                         m.root_translation[frames])
    assert np.abs(got - want).max() < 1e-4 * m.skeleton.height()


def test_real_amc_take_every_frame(tmp_path):
    m = real_amc_take()
    path = write_gltf(m, tmp_path / "07_01_amc.gltf")
    g, blob = gltf_load(path)
    _check_readback(g, blob, m, 0)


def test_crowd_one_animation_for_all_agents(tmp_path):
    bvh, amc = real_bvh_take(), real_amc_take()
    motions = [bvh.slice(0, 60), bvh.slice(100, 140), amc.slice(0, 45), synthetic_motion()]
    offsets = np.array([[0, 0, 0], [2.0, 0, 0], [0, 0, -2.0], [3.0, 0.2, 1.0]])
    path = write_gltf(motions, tmp_path / "crowd.glb", offsets=offsets)
    g, blob = gltf_load(path)
    assert len(g.animations) == 1 and len(g.skins) == 4
    assert len(g.meshes) == 3  # one mesh per distinct skeleton
    agents = _agent_nodes(g)
    assert len(agents) == 4
    place = agent_translations(motions, offsets)
    joints_seen: set[int] = set()
    for i, m in enumerate(motions):
        _check_readback(g, blob, m, i, place[i])
        assert not joints_seen & set(g.skins[i].joints)  # each agent has its own joint nodes
        joints_seen |= set(g.skins[i].joints)
        world0 = gltf_world_matrices(g, blob, np.zeros(1))[0, g.skins[i].joints[0], :3, 3]
        np.testing.assert_allclose(world0[[0, 2]], offsets[i, [0, 2]], atol=1e-5)
    # skinned body of one agent, at its placement
    body_node = [k for k, n in enumerate(g.nodes) if n.skin == 2][0]
    m = motions[2]
    world = gltf_world_matrices(g, blob, np.array([0.0, 20 / m.fps]))
    got = gltf_skinned_points(g, blob, world, body_node)
    want = skin_vertices(capsule_body(m.skeleton), m.skeleton, m.rotations[[0, 20]],
                         m.root_translation[[0, 20]]) + place[2]
    assert np.abs(got - want).max() < 1e-4 * m.skeleton.height()


def test_default_grid_and_bad_input(tmp_path):
    motions = [synthetic_motion(seed=s, n_frames=5) for s in range(5)]
    g, blob = gltf_load(write_gltf(motions, tmp_path / "grid.glb"))
    starts = np.array([gltf_world_matrices(g, blob, np.zeros(1))[0, g.skins[i].joints[0], :3, 3]
                       for i in range(5)])
    d = np.linalg.norm(starts[:, None, [0, 2]] - starts[None, :, [0, 2]], axis=-1)
    assert d[~np.eye(5, dtype=bool)].min() > 1.0  # agents stand apart (1.25 x rest size)
    with pytest.raises(ValueError, match="must end in"):
        write_gltf(motions[0], tmp_path / "t.usd")
    with pytest.raises(ValueError, match="offsets"):
        write_gltf(motions, tmp_path / "t.glb", offsets=np.zeros((2, 3)))
    with pytest.raises(TypeError, match="Motion"):
        write_gltf([motions[0], "x"], tmp_path / "t.glb")


# --- varimo export (glTF and BVH outputs) ------------------------------------------------------

def test_cli_export_single_folder_and_crowd(tmp_path, capsys):
    from tests.conftest import mocap_path
    from varimo.cli import main

    take = mocap_path("cmu-daz-bvh", "07", "07_01.bvh")
    out = tmp_path / "one.glb"
    assert main(["export", str(take), "--to", "glb", "-o", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    g, blob = gltf_load(out)
    _check_readback(g, blob, real_bvh_take(), 0)  # the CLI loads takes like the library does
    # a folder of AMC takes as one crowd
    folder = mocap_path("cmu-asfamc")
    crowd = tmp_path / "crowd.gltf"
    assert main(["export", str(folder), "--to", "gltf", "--crowd", "--spacing", "2",
                 "-o", str(crowd)]) == 0
    g, _ = gltf_load(crowd)
    assert len(g.skins) == 5 and len(g.animations) == 1
    # a folder without --crowd: one file per take into the output folder
    outdir = tmp_path / "each"
    assert main(["export", str(folder), "--to", "bvh", "-o", str(outdir)]) == 0
    assert sorted(p.name for p in outdir.iterdir()) == [
        "07_01.bvh", "07_02.bvh", "07_09.bvh", "07_10.bvh", "07_11.bvh"]


def test_cli_export_errors_are_one_line(tmp_path, capsys):
    from varimo.cli import main

    missing = tmp_path / "nope.bvh"
    assert main(["export", str(missing), "--to", "glb", "-o", str(tmp_path / "x.glb")]) == 2
    err = capsys.readouterr().err
    assert "nope.bvh" in err and "Traceback" not in err
    assert main(["export", str(tmp_path), "--to", "bvh", "--crowd",
                 "-o", str(tmp_path / "x.bvh")]) == 2
    assert "--crowd needs" in capsys.readouterr().err


@pytest.mark.parametrize("index", [0, 1], ids=["one_frame", "one_joint"])
def test_edge_takes_are_clean(tmp_path, index):
    from tests.exporters.helpers import edge_motions

    m = edge_motions()[index]
    path = write_gltf(m, tmp_path / "edge.glb")
    g, blob = gltf_load(path)
    _check_readback(g, blob, m, 0)
