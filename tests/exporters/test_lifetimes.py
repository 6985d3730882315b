"""Crowds whose agents exist only part of the time (``first_frames``): USD hides an agent with
an animated ``visibility`` outside its frames, glTF scales its node to 0; both files pass the
validators the other exporter tests use, and read back to the agent's own frames shifted to
its first frame.

Tolerances: 1e-4 of the skeleton height, as in test_usd.py and test_gltf.py (float32 storage).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.exporters.helpers import (
    gltf_load,
    gltf_world_matrices,
    synthetic_motion,
    usd_joint_world_positions,
)
from varimo.exporters.mesh import agent_translations

FIRST = np.array([0, 10, 25])


def _crowd():
    # lengths chosen so that agent 0 ends before the last frame and agent 2 lasts to it
    return [synthetic_motion(seed=s, n_frames=n) for s, n in ((0, 30), (1, 12), (2, 20))]


def test_usd_visibility_follows_each_lifetime(tmp_path):
    pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
    from pxr import Usd, UsdGeom

    from tests.exporters.test_usd import skel_array_problems, validator_issues
    from varimo.exporters.usd import write_usd

    motions = _crowd()
    path = write_usd(motions, tmp_path / "life.usda", first_frames=FIRST)
    stage = Usd.Stage.Open(str(path))
    assert validator_issues(stage) == []
    assert skel_array_problems(stage) == []
    end = int(max(FIRST + [m.n_frames for m in motions])) - 1
    assert stage.GetEndTimeCode() == end == 44
    place = agent_translations(motions, None)
    for i, m in enumerate(motions):
        root = f"/Crowd/Agent_{i:03d}"
        img = UsdGeom.Imageable(stage.GetPrimAtPath(root))
        body = UsdGeom.Imageable(stage.GetPrimAtPath(f"{root}/Body"))
        for t in range(end + 1):
            alive = FIRST[i] <= t < FIRST[i] + m.n_frames
            want = "inherited" if alive else "invisible"
            assert img.ComputeVisibility(t) == want, (i, t)
            assert body.ComputeVisibility(t) == want, (i, t)  # the body inherits it
        frames = np.arange(m.n_frames)
        got = usd_joint_world_positions(stage, root, FIRST[i] + frames)
        err = np.abs(got - (m.positions() + place[i])).max()
        assert err < 1e-4 * m.skeleton.height()


def test_gltf_scale_hides_each_agent_outside_its_frames(tmp_path):
    pytest.importorskip("pygltflib", reason="pygltflib is not installed (pip install pygltflib)")
    from tests.exporters.test_gltf import assert_clean
    from varimo.exporters.gltf import write_gltf

    motions = _crowd()
    path = write_gltf(motions, tmp_path / "life.glb", first_frames=FIRST)
    assert_clean(path)
    g, blob = gltf_load(path)
    fps = motions[0].fps
    end = int(max(FIRST + [m.n_frames for m in motions]))
    query = np.arange(end) / fps
    world = gltf_world_matrices(g, blob, query)
    agents = [k for k, n in enumerate(g.nodes) if n.name and n.name.startswith("Agent_")
              and n.mesh is None]
    place = agent_translations(motions, None)
    for i, m in enumerate(motions):
        alive = (FIRST[i] <= np.arange(end)) & (np.arange(end) < FIRST[i] + m.n_frames)
        det = np.linalg.det(world[:, agents[i], :3, :3])
        np.testing.assert_allclose(det, alive.astype(float), atol=1e-6)
        skin = g.skins[i]
        got = world[FIRST[i]:FIRST[i] + m.n_frames][:, skin.joints][..., :3, 3]
        err = np.abs(got - (m.positions() + place[i])).max()
        assert err < 1e-4 * m.skeleton.height()
    scale_channels = [c for c in g.animations[0].channels if c.target.path == "scale"]
    assert len(scale_channels) == 3
    assert {g.animations[0].samplers[c.sampler].interpolation for c in scale_channels} == \
        {"STEP"}


def test_without_first_frames_nothing_is_hidden(tmp_path):
    """No lifetimes given: no visibility, no scale channel (the writers as before)."""
    pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
    pytest.importorskip("pygltflib", reason="pygltflib is not installed (pip install pygltflib)")
    from pxr import Usd, UsdGeom

    from varimo.exporters.gltf import write_gltf
    from varimo.exporters.usd import write_usd

    motions = _crowd()
    stage = Usd.Stage.Open(str(write_usd(motions, tmp_path / "all.usda")))
    vis = UsdGeom.Imageable(stage.GetPrimAtPath("/Crowd/Agent_001")).GetVisibilityAttr()
    assert not vis.HasAuthoredValue() and not vis.GetTimeSamples()
    g, _ = gltf_load(write_gltf(motions, tmp_path / "all.glb"))
    assert all(c.target.path != "scale" for c in g.animations[0].channels)


@pytest.mark.parametrize("bad, why", [([0, 1], "one entry per motion"),
                                      ([0, -1, 2], ">= 0"), ([0, 1.5, 2], "whole frame")])
def test_bad_first_frames_are_named(tmp_path, bad, why):
    pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
    pytest.importorskip("pygltflib", reason="pygltflib is not installed (pip install pygltflib)")
    from varimo.exporters.gltf import write_gltf
    from varimo.exporters.usd import write_usd

    for write, name in ((write_usd, "x.usda"), (write_gltf, "x.glb")):
        with pytest.raises(ValueError, match="first_frames.*" + why.replace("(", r"\(")):
            write(_crowd(), tmp_path / name, first_frames=bad)
        assert not (tmp_path / name).exists()
