"""The five partitions of the paper's Figure 1 and the ancestor sets A_i, joint by joint, for
all four skeleton families in ../shared/mocap, plus the explicit mapping override."""

from __future__ import annotations

import hashlib
import json
import tracemalloc

import numpy as np
import pytest

from tests.conftest import manifest_rows, mocap_path
from varimo.formats import find_asf, read_asf, read_bvh
from varimo.runtime import rotations as rot
from varimo.runtime.errors import VarimoError
from varimo.runtime.partitions import (
    PARTITIONS,
    find_partitions,
    load_mapping,
    name_side,
    partitions_from_mapping,
)
from varimo.runtime.skeleton import Skeleton

DAZ_FINGERS = [f"{f}{i}" for f in ("Thumb", "Index", "Mid", "Ring", "Pinky") for i in (1, 2)]
ASF_EXPECTED = {
    "torso_head": ["lowerback", "upperback", "thorax", "lowerneck", "upperneck", "head"],
    "right_arm": ["rclavicle", "rhumerus", "rradius", "rwrist", "rhand", "rfingers", "rthumb"],
    "left_arm": ["lclavicle", "lhumerus", "lradius", "lwrist", "lhand", "lfingers", "lthumb"],
    "right_leg": ["rhipjoint", "rfemur", "rtibia", "rfoot", "rtoes"],
    "left_leg": ["lhipjoint", "lfemur", "ltibia", "lfoot", "ltoes"],
}
FAMILIES = {
    "cmu-daz-bvh": (("cmu-daz-bvh", "07", "07_01.bvh"), {
        "torso_head": ["abdomen", "chest", "neck", "head", "leftEye", "rightEye"],
        "right_arm": ["rCollar", "rShldr", "rForeArm", "rHand"] + ["r" + f for f in DAZ_FINGERS],
        "left_arm": ["lCollar", "lShldr", "lForeArm", "lHand"] + ["l" + f for f in DAZ_FINGERS],
        "right_leg": ["rButtock", "rThigh", "rShin", "rFoot"],
        "left_leg": ["lButtock", "lThigh", "lShin", "lFoot"],
    }),
    "cmu-3dsmax-bvh": (("cmu-3dsmax-bvh", "131_01.bvh"), {
        "torso_head": ["lowerback", "Chest", "Chest2", "lowerneck", "Neck", "Head"],
        "right_arm": ["RightCollar", "RightShoulder", "RightElbow", "RightWrist", "rhand",
                      "RFingers", "RThumb"],
        "left_arm": ["LeftCollar", "LeftShoulder", "LeftElbow", "LeftWrist", "lhand", "LFingers",
                     "LThumb"],
        "right_leg": ["RHipJoint", "RightHip", "RightKnee", "RightAnkle", "RightToe"],
        "left_leg": ["LHipJoint", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe"],
    }),
    "cmu-asf": (("cmu-asfamc", "07-walk.asf"), ASF_EXPECTED),
    "hdm05-asf": (("hdm05", "HDM_bd.asf"), ASF_EXPECTED),
}


def _skeleton(parts: tuple[str, ...]):
    path = mocap_path(*parts)
    if path.suffix == ".asf":
        return read_asf(path)
    return read_bvh(path).skeleton


@pytest.mark.parametrize("family", list(FAMILIES))
def test_partitions_joint_by_joint(family: str) -> None:
    parts, expected = FAMILIES[family]
    skel = _skeleton(parts)
    p = find_partitions(skel)
    assert p.label[0] == "root"
    for name, joints in expected.items():
        assert [skel.names[j] for j in p.members(name)] == joints, name
    assert sum(len(v) for v in expected.values()) == skel.n_joints - 1


@pytest.mark.parametrize("family", list(FAMILIES))
def test_ancestors_are_the_same_partition_joints_above(family: str) -> None:
    parts, expected = FAMILIES[family]
    skel = _skeleton(parts)
    p = find_partitions(skel)
    for name, joints in expected.items():
        top = skel.index(joints[0])
        assert p.ancestors[top] == ()  # the top joint of a partition has A_i empty
        for j in (skel.index(n) for n in joints[1:]):
            chain, k = [], int(skel.parents[j])
            while k > 0 and p.label[k] == name:
                chain.append(k)
                k = int(skel.parents[k])
            assert p.ancestors[j] == tuple(reversed(chain))
            assert p.parent_joints(j) == p.ancestors[j] + (j,)


def test_paper_example_right_wrist() -> None:
    # Section 4.1: the right wrist's ancestors are the right elbow, shoulder and clavicle.
    skel = _skeleton(("cmu-asfamc", "07-walk.asf"))
    p = find_partitions(skel)
    a = [skel.names[j] for j in p.ancestors[skel.index("rwrist")]]
    assert a == ["rclavicle", "rhumerus", "rradius"]


def test_geometry_decides_when_names_do_not() -> None:
    skel = _skeleton(("cmu-asfamc", "07-walk.asf"))
    from varimo.runtime.skeleton import Skeleton

    anon = Skeleton([f"j{k}" for k in range(skel.n_joints)], skel.parents, skel.offsets,
                    skel.end_site_parents, skel.end_site_offsets)
    p = find_partitions(anon)
    ref = find_partitions(skel)
    assert p.label == ref.label  # +x is the figure's left in a y-up figure facing +z


def test_name_side_rules() -> None:
    assert name_side("lFoot") == "left" and name_side("RightHip") == "right"
    assert name_side("lfemur") == "left" and name_side("rthumb") == "right"
    assert name_side("lowerback") is None and name_side("lowerneck") is None
    assert name_side("LHipJoint") == "left" and name_side("RThumb") == "right"


def test_mapping_file_overrides_and_is_validated(tmp_path) -> None:
    skel = _skeleton(("cmu-asfamc", "07-walk.asf"))
    mapping = {k: list(v) for k, v in ASF_EXPECTED.items()}
    # an unusual choice: the thumbs count as torso (just to see the override win)
    mapping["right_arm"].remove("rthumb")
    mapping["torso_head"].append("rthumb")
    f = tmp_path / "map.json"
    f.write_text(json.dumps(mapping))
    p = load_mapping(f, skel)
    assert p.label[skel.index("rthumb")] == "torso_head"
    # A_i is every higher joint of the same partition: here the spine above the clavicle
    anc = [skel.names[j] for j in p.ancestors[skel.index("rthumb")]]
    assert anc == ["lowerback", "upperback", "thorax"]
    del mapping["left_leg"]
    with pytest.raises(VarimoError, match="missing from every partition"):
        partitions_from_mapping(skel, mapping)
    with pytest.raises(VarimoError, match="unknown partition"):
        partitions_from_mapping(skel, {"tail": ["root"]})
    f.write_text("{ not json")
    with pytest.raises(VarimoError, match="map.json:1"):
        load_mapping(f, skel)
    assert set(PARTITIONS) == set(ASF_EXPECTED)


def _shared_takes() -> list:
    from tests.conftest import manifest_rows

    return [r["file"] for r in manifest_rows()]


@pytest.mark.parametrize("rel", _shared_takes() or ["cmu-daz-bvh/07/07_01.bvh"])
def test_expmap_continuity_on_every_shared_take(rel: str) -> None:
    from varimo.trainer.takes import load_take

    m = load_take(mocap_path(*rel.split("/")))
    ex, resets = rot.expmap_continuous(rot.quat_to_expmap(m.rotations), return_resets=True)
    assert np.abs(1 - np.abs(np.sum(rot.expmap_to_quat(ex) * m.rotations, -1))).max() < 1e-9
    jump = np.linalg.norm(np.diff(ex, axis=0), axis=-1)
    # Jumps are allowed only where the pass resets to the principal map: where the capture
    # itself turns a joint by more than 1 radian in 1/120 s (HDM05 dg squats' lfemur and
    # 131_0x's RThumb flip by 179 degrees in one frame: solver glitches in the source files),
    # or where a joint turns past pi + 0.5 (the 09_10 knee while running; Grassia's
    # reparameterisation). Everywhere else no jump reaches 1 radian.
    # Frames where the joint itself turns faster than 0.5 rad per frame (60 rad/s, well beyond
    # human joints) are capture glitches too and are not held to the bound.
    step = 2 * np.arccos(np.clip(np.abs(np.sum(m.rotations[1:] * m.rotations[:-1], -1)), 0, 1))
    free = ~resets[1:] & (step < 0.5)
    assert jump[free].max(initial=0.0) < 1.0, (rel, float(jump[free].max()))
    # and resets are rare: at most 0.3 % of the joint-frames of a take
    assert resets.sum() <= 3e-3 * resets.size, (rel, int(resets.sum()))
    # on the CMU 07 walks (what the bundled model is trained on) no joint ever needs one
    if rel.startswith("cmu-daz-bvh/07"):
        assert not resets.any()


#: sha256 (first 16 hex digits) of repr((labels, ancestors as tuples)) of every skeleton in the
#: manifest (one file per skeleton hash), recorded with ``find_partitions`` before it was made
#: linear in depth: the rewrite must not move a joint or change an A_i on a real skeleton
RECORDED = {
    "max31:5cda7fcd73/8462346805": "ea9287614a2fb52f",
    "07-walk.asf": "ea9287614a2fb52f",
    "daz43:6cbd0bfb6c/403d9a8807": "463e040d883e5c9e",
    **{f"HDM_{a}.asf": "ea9287614a2fb52f" for a in ("bd", "bk", "dg", "mm", "tr")},
}


def _walk_ancestors(skel, label) -> list[tuple[int, ...]]:
    """A_i by definition: every ancestor with the joint's label, top first."""
    out = []
    for j in range(skel.n_joints):
        chain, p = [], int(skel.parents[j])
        while p >= 0:
            if label[p] == label[j] != "root":
                chain.append(p)
            p = int(skel.parents[p])
        out.append(tuple(reversed(chain)))
    return out


def test_partitions_of_every_shared_skeleton_are_unchanged() -> None:
    mocap_path("MANIFEST.tsv")  # skips without the shared mocap (its rows would be empty)
    files = {}
    for r in manifest_rows():
        files.setdefault(r["skeleton"], r["file"])
    assert set(files) == set(RECORDED)
    for key, f in files.items():
        path = mocap_path(*f.split("/"))
        skel = read_asf(find_asf(path)) if path.suffix == ".amc" else read_bvh(path).skeleton
        p = find_partitions(skel)
        anc = tuple(p.ancestors)
        assert list(anc) == _walk_ancestors(skel, p.label), f
        digest = hashlib.sha256(repr((p.label, anc)).encode()).hexdigest()[:16]
        assert digest == RECORDED[key], f


#: a 5 000-level chain's A_i hold 12.5 million entries as tuples (about 400 MB traced before
#: the rewrite); linear work is the rest pose and a link per joint, a few MB
CHAIN_PEAK_BYTES = 50 * 1024 * 1024


def test_find_partitions_of_a_5000_level_chain_is_linear() -> None:
    n = 5000
    off = np.zeros((n, 3))
    off[1:, 1] = 0.01
    skel = Skeleton(names=tuple(f"j{i}" for i in range(n)), parents=np.arange(-1, n - 1),
                    offsets=off)
    tracemalloc.start()
    try:
        p = find_partitions(skel)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < CHAIN_PEAK_BYTES
    assert set(p.label[1:]) == {"torso_head"}  # a chain is all spine
    assert p.ancestors[n - 1] == tuple(range(1, n - 1))  # A_i is built on demand, in full
    assert p.parent_joints(3) == (1, 2, 3)
