"""USD export: every stage passes all registered UsdValidation validators and our own array-length
check, and reads back through the official UsdSkel API to our own forward kinematics.

Tolerances: joint positions to 1e-4 of the skeleton height (USD stores translations and
rotations as float32, about 1e-7 relative; composing 20 joints deep stays far below 1e-4 h).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.exporters.helpers import (
    real_amc_take,
    real_bvh_take,
    synthetic_motion,
    usd_joint_world_positions,
    usd_skinned_points,
)
from varimo.exporters.mesh import agent_translations, capsule_body, skin_vertices

pxr = pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
from pxr import Sdf, Usd, UsdSkel, UsdValidation  # noqa: E402

from varimo.exporters.usd import joint_paths, write_usd  # noqa: E402


def validator_issues(stage) -> list[str]:
    """Every issue of every registered validator (usd-core has no usdchecker binary)."""
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert len(validators) > 10, "the validator registry did not load its plugins"
    errs = UsdValidation.ValidationContext(validators).Validate(stage)
    return [f"{e.GetType()} {e.GetName()}: {e.GetMessage()}" for e in errs if not e.HasNoError()]


def skel_array_problems(stage) -> list[str]:
    """Our own check the validators miss: every Skeleton's and SkelAnimation's per-joint arrays,
    at every time sample, have one entry per joint, and mesh influences are in range and
    normalised. (A short array makes UsdSkel silently fall back to the rest pose.)"""
    out: list[str] = []
    for prim in Usd.PrimRange.Stage(stage, Usd.PrimAllPrimsPredicate):
        if prim.IsA(UsdSkel.Skeleton):
            skel = UsdSkel.Skeleton(prim)
            joints = list(skel.GetJointsAttr().Get())
            n = len(joints)
            for name in ("restTransforms", "bindTransforms", "jointNames"):
                v = prim.GetAttribute(name).Get()
                if v is None or len(v) != n:
                    out.append(f"{prim.GetPath()}.{name}: {None if v is None else len(v)} != {n}")
            src = UsdSkel.BindingAPI(prim).GetAnimationSourceRel().GetTargets()
            for target in src:
                anim = UsdSkel.Animation(stage.GetPrimAtPath(target))
                if not anim:
                    out.append(f"{prim.GetPath()}: animationSource {target} is no SkelAnimation")
                    continue
                if list(anim.GetJointsAttr().Get()) != joints:
                    out.append(f"{target}.joints differ from {prim.GetPath()}.joints")
                for attr in (anim.GetTranslationsAttr(), anim.GetRotationsAttr(),
                             anim.GetScalesAttr()):
                    samples = attr.GetTimeSamples()
                    if not samples:
                        out.append(f"{attr.GetPath()} has no time samples")
                    for t in samples:
                        if len(attr.Get(t)) != n:
                            out.append(f"{attr.GetPath()} at {t}: {len(attr.Get(t))} != {n}")
        if prim.IsA(UsdSkel.Root) or not prim.HasAPI(UsdSkel.BindingAPI):
            continue
        api = UsdSkel.BindingAPI(prim)
        ji, jw = api.GetJointIndicesPrimvar(), api.GetJointWeightsPrimvar()
        if not ji.GetAttr().HasAuthoredValue():
            continue
        idx, w = np.array(ji.Get()), np.array(jw.Get())
        npts = len(prim.GetAttribute("points").Get())
        k = ji.GetElementSize()
        tgt = api.GetSkeletonRel().GetTargets()
        nj = len(stage.GetPrimAtPath(tgt[0]).GetAttribute("joints").Get()) if tgt else 0
        if len(idx) != npts * k or len(w) != npts * k:
            out.append(f"{prim.GetPath()}: influences for {len(idx) / k} points, not {npts}")
        if idx.size and (idx.min() < 0 or idx.max() >= nj):
            out.append(f"{prim.GetPath()}: joint index out of range [0, {nj})")
        if not np.allclose(w.reshape(-1, k).sum(1), 1.0, atol=1e-6):
            out.append(f"{prim.GetPath()}: weights not normalised")
    return out


@pytest.mark.parametrize("suffix", [".usda", ".usdc", ".usd"])
@pytest.mark.parametrize("crowd", [False, True])
def test_synthetic_stage_is_valid(tmp_path, suffix, crowd):
    m = synthetic_motion()
    arg = [m, synthetic_motion(seed=3, n_frames=25)] if crowd else m
    path = write_usd(arg, tmp_path / f"take{suffix}")
    if suffix in (".usdc", ".usd"):
        assert path.read_bytes()[:8] == b"PXR-USDC"  # binary crate
    else:
        assert path.read_text()[:10] == "#usda 1.0\n"
    stage = Usd.Stage.Open(str(path))
    assert validator_issues(stage) == []
    assert skel_array_problems(stage) == []
    assert stage.GetTimeCodesPerSecond() == m.fps == stage.GetFramesPerSecond()
    assert stage.GetStartTimeCode() == 0 and stage.GetEndTimeCode() == m.n_frames - 1
    from pxr import UsdGeom

    assert UsdGeom.GetStageUpAxis(stage) == "Y" and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetDefaultPrim().GetName() == ("Crowd" if crowd else "Character")
    data = stage.GetRootLayer().customLayerData
    assert data["varimo:sourceUnit"] == "cm" and data["varimo:sourceMetersPerUnit"] == 0.01


def test_our_array_check_catches_short_arrays(tmp_path):
    """A negative control: a SkelAnimation with one rotation too few passes the validators but
    not our check (so the check is not vacuous)."""
    m = synthetic_motion(n_frames=3)
    path = write_usd(m, tmp_path / "t.usda")
    stage = Usd.Stage.Open(str(path))
    attr = UsdSkel.Animation(stage.GetPrimAtPath("/Character/Anim")).GetRotationsAttr()
    attr.Set(attr.Get(1)[:-1], 1)
    problems = skel_array_problems(stage)
    assert len(problems) == 1 and "rotations at 1.0" in problems[0]
    # the validators do flag a missing defaultPrim (their plugins really run)
    stage.GetRootLayer().ClearDefaultPrim()
    assert any("MissingDefaultPrim" in s for s in validator_issues(stage))


def test_joint_paths_are_valid_and_unique():
    from dataclasses import replace

    m = synthetic_motion(n_frames=2)
    names = list(m.skeleton.names)
    names[5], names[7] = "l shoulder:1", "l_shoulder_1"  # sanitise to the same identifier
    skel = replace(m.skeleton, names=tuple(names))
    paths = joint_paths(skel)
    assert len(set(paths)) == len(paths)
    for p in paths:
        assert Sdf.Path(p).IsPrimPath()
    assert paths[5] != paths[7] and paths[6].startswith(paths[5] + "/")


def _check_readback(stage, root: str, motion, translation=(0.0, 0.0, 0.0), frames=None):
    skel = motion.skeleton
    frames = np.arange(motion.n_frames) if frames is None else np.asarray(frames)
    got = usd_joint_world_positions(stage, root, frames)
    want = motion.positions()[frames] + np.asarray(translation)
    tol = 1e-4 * max(skel.height(), 1.0)  # 1 m scale for a skeleton of no height
    err = np.abs(got - want).max()
    assert err < tol, f"USD joints differ from FK by {err:.3g} m (tolerance {tol:.3g} m)"
    return err


def test_real_bvh_take_every_frame(tmp_path):
    """CMU 07_01 (43 joints, 312 frames): every frame's world joints from UsdSkel equal FK, and
    the skinned body from UsdSkel's own LBS equals skin_vertices at several time codes."""
    m = real_bvh_take()
    path = write_usd(m, tmp_path / "07_01.usdc")
    stage = Usd.Stage.Open(str(path))
    assert validator_issues(stage) == []
    assert skel_array_problems(stage) == []
    assert stage.GetEndTimeCode() == m.n_frames - 1
    _check_readback(stage, "/Character", m)
    frames = [0, 1, m.n_frames // 2, m.n_frames - 1]
    got = usd_skinned_points(stage, "/Character", frames)
    body = capsule_body(m.skeleton)
    want = skin_vertices(body, m.skeleton, m.rotations[frames], m.root_translation[frames])
    assert np.abs(got - want).max() < 1e-4 * m.skeleton.height()


def test_real_amc_take_every_frame(tmp_path):
    m = real_amc_take()
    path = write_usd(m, tmp_path / "07_01_amc.usda")
    stage = Usd.Stage.Open(str(path))
    assert validator_issues(stage) == []
    assert skel_array_problems(stage) == []
    _check_readback(stage, "/Character", m)


def test_crowd_places_agents_and_shares_one_character(tmp_path):
    a, b, c = (synthetic_motion(seed=s, n_frames=n) for s, n in ((0, 40), (1, 31), (2, 12)))
    offsets = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.5, -3.0]])
    path = write_usd([a, b, c], tmp_path / "crowd.usdc", offsets=offsets)
    stage = Usd.Stage.Open(str(path))
    assert validator_issues(stage) == []
    assert skel_array_problems(stage) == []
    assert stage.GetEndTimeCode() == 39
    place = agent_translations([a, b, c], offsets)
    for i, m in enumerate((a, b, c)):
        root = f"/Crowd/Agent_{i:03d}"
        prim = stage.GetPrimAtPath(root)
        assert prim.HasAuthoredReferences()
        # its own animation, bound to its own skeleton
        src = UsdSkel.BindingAPI(stage.GetPrimAtPath(f"{root}/Skel")).GetAnimationSourceRel()
        assert src.GetTargets() == [Sdf.Path(f"{root}/Anim")]
        _check_readback(stage, root, m, place[i])
        start = usd_joint_world_positions(stage, root, [0])[0, 0]
        np.testing.assert_allclose(start[[0, 2]], offsets[i, [0, 2]], atol=1e-5)
        np.testing.assert_allclose(start[1], m.root_translation[0, 1] + offsets[i, 1], atol=1e-5)
    # the prototype is an `over`: traversal (what viewers and importers see) finds the agents only
    roots = [p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]
    assert [str(p.GetPath()) for p in roots] == [f"/Crowd/Agent_{i:03d}" for i in range(3)]
    # one shared mesh and skeleton in the layer: the prototype holds the only points
    layer = stage.GetRootLayer()
    assert layer.GetPrimAtPath("/_Character/Body").attributes["points"] is not None
    assert layer.GetPrimAtPath("/Crowd/Agent_001/Body") is None  # nothing authored per agent
    # the agents' skinned bodies
    got = usd_skinned_points(stage, "/Crowd/Agent_001", [0, 30])
    body = capsule_body(b.skeleton)
    want = skin_vertices(body, b.skeleton, b.rotations[[0, 30]], b.root_translation[[0, 30]])
    assert np.abs(got - (want + place[1])).max() < 1e-4 * b.skeleton.height()


def test_crowd_of_real_slices_and_two_skeletons(tmp_path):
    """Real BVH and AMC slices on two different skeletons: two shared classes, default grid."""
    bvh, amc = real_bvh_take(), real_amc_take()
    motions = [bvh.slice(0, 60), bvh.slice(100, 130), amc.slice(0, 45)]
    path = write_usd(motions, tmp_path / "mixed.usda")
    stage = Usd.Stage.Open(str(path))
    assert validator_issues(stage) == []
    assert skel_array_problems(stage) == []
    assert stage.GetPrimAtPath("/_Character_0") and stage.GetPrimAtPath("/_Character_1")
    place = agent_translations(motions)
    for i, m in enumerate(motions):
        _check_readback(stage, f"/Crowd/Agent_{i:03d}", m, place[i])


def test_bad_input_is_rejected(tmp_path):
    from dataclasses import replace

    m = synthetic_motion(n_frames=3)
    with pytest.raises(ValueError, match="must end in"):
        write_usd(m, tmp_path / "t.glb")
    with pytest.raises(ValueError, match="one frame rate"):
        write_usd([m, replace(m, fps=24.0)], tmp_path / "t.usda")
    with pytest.raises(ValueError, match="no motions"):
        write_usd([], tmp_path / "t.usda")
    with pytest.raises(ValueError, match="offsets"):
        write_usd([m, m], tmp_path / "t.usda", offsets=np.zeros((3, 3)))


def test_rewriting_an_open_file_updates_it(tmp_path):
    """Writing over a file whose layer is open in this process works and is seen by readers."""
    path = tmp_path / "t.usdc"
    write_usd(synthetic_motion(n_frames=5), path)
    first = Usd.Stage.Open(str(path))
    write_usd(synthetic_motion(n_frames=9), path)
    assert Usd.Stage.Open(str(path)).GetEndTimeCode() == 8
    assert first.GetEndTimeCode() == 8


def test_cli_export_usd_formats(tmp_path, capsys):
    from tests.conftest import mocap_path
    from varimo.cli import main

    take = mocap_path("cmu-daz-bvh", "07", "07_01.bvh")
    for fmt, magic in (("usd", b"PXR-USDC"), ("usdc", b"PXR-USDC"), ("usda", b"#usda 1.")):
        out = tmp_path / f"t.{fmt}"
        assert main(["export", str(take), "--to", fmt, "-o", str(out)]) == 0
        assert out.read_bytes()[:8] == magic
        stage = Usd.Stage.Open(str(out))
        assert validator_issues(stage) == [] and skel_array_problems(stage) == []
    _check_readback(stage, "/Character", real_bvh_take(), frames=[0, 100, 311])
    # a folder to a crowd; -o a folder names the file after the input folder
    folder = mocap_path("cmu-asfamc")
    assert main(["export", str(folder), "--to", "usdc", "--crowd", "-o", str(tmp_path)]) == 0
    stage = Usd.Stage.Open(str(tmp_path / "cmu-asfamc.usdc"))
    assert validator_issues(stage) == [] and skel_array_problems(stage) == []
    assert len([p for p in stage.Traverse() if p.IsA(UsdSkel.Root)]) == 5
    assert main(["export", str(take), "--to", "usda", "-o", str(tmp_path / "x.glb")]) == 2
    assert "wants a .usda file" in capsys.readouterr().err


@pytest.mark.parametrize("index", [0, 1], ids=["one_frame", "one_joint"])
def test_edge_takes_are_valid(tmp_path, index):
    from tests.exporters.helpers import edge_motions

    m = edge_motions()[index]
    stage = Usd.Stage.Open(str(write_usd(m, tmp_path / "edge.usda")))
    assert validator_issues(stage) == [] and skel_array_problems(stage) == []
    _check_readback(stage, "/Character", m)
