"""Every motion file listed in ../shared/mocap/MANIFEST.tsv loads with the frame count, frame rate
and joint count the manifest states, and takes with one skeleton hash share one Skeleton."""

from __future__ import annotations

import re
from collections import defaultdict
from functools import cache

import pytest

from tests.conftest import MOCAP, manifest_rows
from varimo.runtime.skeleton import Motion
from varimo.trainer.takes import load_take

ROWS = manifest_rows()


@cache
def _load(file: str) -> Motion:
    # drop_tpose=False: the manifest counts the Daz T-pose frame
    return load_take(MOCAP / file, drop_tpose=False)


def _expected_joints(col: str) -> int | None:
    """Joint count the `joints` column states: 'N joints / C ch' or 'B bones+root / D dof'."""
    if m := re.match(r"\s*(\d+) joints", col):
        return int(m.group(1))
    if m := re.match(r"\s*(\d+) bones\+root", col):
        return int(m.group(1)) + 1
    return None


@pytest.mark.parametrize("row", ROWS, ids=[r["file"] for r in ROWS])
def test_manifest_take_loads(row):
    m = _load(row["file"])
    assert m.n_frames == int(row["frames"]), "frame count (the T-pose frame included)"
    assert m.fps == float(row["fps"])
    assert m.meta["dropped_lead_frames"] == 0
    joints = _expected_joints(row["joints"])
    if joints is not None:
        assert m.skeleton.n_joints == joints
    if ch := re.search(r"/ (\d+) ch", row["joints"]):  # BVH rows also state the channel count
        assert sum(len(c) for c in m.skeleton.channels) == int(ch.group(1))


def test_manifest_lists_both_formats():
    if not ROWS:
        pytest.skip(f"real mocap not available: {MOCAP / 'MANIFEST.tsv'} is absent")
    kinds = {r["file"].lower().rsplit(".", 1)[1] for r in ROWS}
    assert kinds == {"bvh", "amc"}


def test_manifest_skeleton_hash_groups_share_one_skeleton():
    """The manifest's `skeleton` column: equal value = identical hierarchy and offsets."""
    groups: dict[str, list[str]] = defaultdict(list)
    for r in ROWS:
        if r["file"].lower().endswith(".bvh"):
            groups[r["skeleton"]].append(r["file"])
    if not groups:
        pytest.skip("real mocap not available")
    firsts = []
    for files in groups.values():
        ref = _load(files[0]).skeleton
        firsts.append(ref)
        for f in files[1:]:
            assert ref.same_as(_load(f).skeleton, tol=0.0) is None, f
    for a in range(len(firsts)):  # and different hashes are different skeletons
        for b in range(a + 1, len(firsts)):
            assert firsts[a].same_as(firsts[b]) is not None
