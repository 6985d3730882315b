"""Loading takes: dispatch on the extension, folders, one-skeleton / one-rate checks that name
the file that differs, the dropped-lead report, Motion.meta, and the synthetic T-pose lead
dropped from real Daz takes (the readers keep it)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import mocap_path
from tests.formats.samples import SMALL
from varimo.formats import read_bvh
from varimo.runtime.errors import SkeletonMismatchError
from varimo.runtime.skeleton import Motion, Skeleton
from varimo.trainer.takes import (
    OFFSET_TOL,
    describe_takes,
    detect_synthetic_lead,
    drop_lead,
    expand_take_paths,
    load_take,
    load_takes,
)


def _bvh(folder, name, text=SMALL):
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / name
    p.write_text(text)
    return p


def test_folder_of_daz_walks():
    folder = mocap_path("cmu-daz-bvh", "07")
    takes = load_takes(folder)
    names = [m.name for m in takes]
    assert names == sorted(names) and len(names) == 12 and names[0] == "07_01"
    assert all(m.skeleton.same_as(takes[0].skeleton) is None for m in takes)
    dropped = {m.name: m.meta["dropped_lead_frames"] for m in takes}
    assert all(n >= 4 for n in dropped.values()), dropped  # T-pose + blend on every Daz take
    report = describe_takes(takes).splitlines()
    assert len(report) == 12
    assert report[0] == (f"07_01: {takes[0].n_frames} frames at 120 fps, dropped "
                         f"{dropped['07_01']} synthetic lead frame(s)")


def test_files_and_folders_mixed(tmp_path):
    a = _bvh(tmp_path / "set", "b.bvh")
    _bvh(tmp_path / "set", "a.BVH")
    (tmp_path / "set" / "notes.txt").write_text("not a take")
    c = _bvh(tmp_path, "c.bvh")
    files = expand_take_paths([c, tmp_path / "set"])
    assert files == [c, tmp_path / "set" / "a.BVH", a]
    takes = load_takes([c, tmp_path / "set"], drop_tpose=False)
    assert [m.name for m in takes] == ["c", "a", "b"]
    assert describe_takes(takes).splitlines()[0] == "c: 2 frames at 120 fps"


def test_skeleton_mismatch_names_the_file():
    daz = mocap_path("cmu-daz-bvh", "07", "07_01.bvh")
    mx = mocap_path("cmu-3dsmax-bvh", "131_01.bvh")
    with pytest.raises(SkeletonMismatchError) as ei:
        load_takes([daz, mx])
    msg = str(ei.value)
    assert msg.startswith(str(mx)) and str(daz) in msg and "different joints" in msg


def test_offset_tolerance(tmp_path):
    ref = _bvh(tmp_path, "ref.bvh")
    # 0.5 um off (text rounding): the same skeleton; 1 cm off: a different one, named
    near = _bvh(tmp_path, "near.bvh", SMALL.replace("OFFSET 5 -10 0", "OFFSET 5.00005 -10 0"))
    far = _bvh(tmp_path, "far.bvh", SMALL.replace("OFFSET 5 -10 0", "OFFSET 6 -10 0"))
    assert len(load_takes([ref, near], drop_tpose=False)) == 2
    with pytest.raises(SkeletonMismatchError) as ei:
        load_takes([ref, near, far], drop_tpose=False)
    msg = str(ei.value)
    assert msg.startswith(str(far)) and "'Leg'" in msg and "1 cm" in msg
    assert OFFSET_TOL == 1e-4
    # a looser tolerance accepts it
    assert len(load_takes([ref, far], drop_tpose=False, offset_tol=0.02)) == 2


def test_fps_mismatch_names_the_file(tmp_path):
    a = _bvh(tmp_path, "a.bvh")
    b = _bvh(tmp_path, "b.bvh", SMALL.replace("0.00833333", "0.0166667"))
    with pytest.raises(SkeletonMismatchError) as ei:
        load_takes([a, b], drop_tpose=False)
    msg = str(ei.value)
    assert msg.startswith(str(b)) and "60 fps" in msg and "120 fps" in msg
    # an explicit fps overrides every BVH file's frame time
    assert {m.fps for m in load_takes([a, b], drop_tpose=False, fps=100)} == {100.0}


def test_bad_paths(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such"):
        load_takes(tmp_path / "missing.bvh")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no .bvh or .amc"):
        load_takes(tmp_path / "empty")
    other = tmp_path / "x.fbx"
    other.write_text("")
    with pytest.raises(ValueError, match="unknown take format"):
        load_take(other)
    with pytest.raises(ValueError, match="no takes"):
        load_takes([])


def test_amc_dispatch():
    m = load_take(mocap_path("cmu-asfamc", "07_01.amc"))
    assert m.n_frames == 316 and m.fps == 120.0 and m.skeleton.n_joints == 31
    assert m.meta["dropped_lead_frames"] == 0  # AMC takes carry no synthetic T-pose


def test_daz_bvh_and_amc_of_one_take_agree_in_length():
    """The Daz BVH is the AMC plus one T-pose frame (README); the walk's length agrees."""
    bvh = load_take(mocap_path("cmu-daz-bvh", "07", "07_01.bvh"), drop_tpose=False)
    amc = load_take(mocap_path("cmu-asfamc", "07_01.amc"))
    assert bvh.n_frames == amc.n_frames + 1


def test_motion_meta_is_copied_and_carried_by_slice():
    skel = Skeleton(names=("r",), parents=[-1], offsets=np.zeros((1, 3)))
    info = {"dropped_lead_frames": 2}
    m = Motion(skel, 30, np.zeros((4, 3)), np.tile([1.0, 0, 0, 0], (4, 1, 1)), meta=info)
    assert m.meta == info and m.meta is not info  # copied on construction
    s = m.slice(1)
    assert s.meta == info and s.meta is not m.meta  # carried, not shared
    assert Motion(skel, 30, np.zeros((4, 3)), np.tile([1.0, 0, 0, 0], (4, 1, 1))).meta == {}


def test_drop_lead_counts_accumulate_and_apply_to_amc():
    amc = load_take(mocap_path("cmu-asfamc", "07_01.amc"), drop_tpose=3)
    assert amc.n_frames == 313 and amc.meta["dropped_lead_frames"] == 3
    again = drop_lead(amc, 2)
    assert again.n_frames == 311 and again.meta["dropped_lead_frames"] == 5
    assert drop_lead(amc, False).meta["dropped_lead_frames"] == 3
    with pytest.raises(ValueError):
        drop_lead(amc, 10_000)


# ---- the synthetic T-pose lead on real Daz takes ------------------------------------------


def _first_displacements(m, n=10):
    d = np.linalg.norm(np.diff(m.positions(), axis=0), axis=-1).max(-1)
    return d[:n], float(np.median(d))


def test_tpose_lead_dropped_on_daz_07_01():
    p = mocap_path("cmu-daz-bvh", "07", "07_01.bvh")
    full = read_bvh(p)
    m = load_take(p)
    n = m.meta["dropped_lead_frames"]
    # README: frame 1 is a T-pose, the next 3-4 frames a fast blend out of it
    assert 4 <= n <= 5 and m.n_frames == full.n_frames - n == 317 - n
    assert detect_synthetic_lead(full) == n
    first, median = _first_displacements(full)
    assert first[:3].min() > 5 * median  # the dropped frames really are the fast blend...
    kept, median_kept = _first_displacements(m)
    assert kept.max() < 2.0 * median_kept  # ...and what is left starts like the rest of the take
    np.testing.assert_array_equal(m.rotations, full.rotations[n:])


def test_two_synthetic_leading_frames_on_daz_07_12():
    full = read_bvh(mocap_path("cmu-daz-bvh", "07", "07_12.bvh"))
    n = detect_synthetic_lead(full)
    root_y = full.root_translation[:, 1]
    take_y = np.median(root_y)
    # frames 1 and 2 are synthetic: their root sits 80-95 cm from the take's median height,
    # every other frame within 21 cm (the track itself climbs over the take)
    assert np.all(np.abs(root_y[:2] - take_y) > 0.6) and np.all(np.abs(root_y[2:] - take_y) < 0.3)
    assert n >= 2
    kept, median_kept = _first_displacements(full.slice(n))
    assert kept.max() < 3.0 * median_kept


@pytest.mark.parametrize("take", ["131_01.bvh", "131_02.bvh", "131_03.bvh"])
def test_no_tpose_detected_on_3dsmax_takes(take):
    m = load_take(mocap_path("cmu-3dsmax-bvh", take))
    assert m.meta["dropped_lead_frames"] == 0


def test_drop_tpose_options():
    p = mocap_path("cmu-daz-bvh", "07", "07_01.bvh")
    assert load_take(p, drop_tpose=False).n_frames == 317
    assert load_take(p, drop_tpose=3).n_frames == 314
    assert load_take(p, drop_tpose=True).n_frames == load_take(p).n_frames
    with pytest.raises(ValueError):
        load_take(p, drop_tpose="always")
