"""BVH reader: every quirk of the format on small hand-written files, malformed files (each error
names the file and the right line), and every frame of real takes kept."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.conftest import mocap_path
from tests.formats.samples import ORDERS, SMALL
from varimo.formats import read_bvh, snap_fps
from varimo.runtime.errors import FormatError
from varimo.runtime.kinematics import forward_kinematics


def _write(tmp_path, text: str, name: str = "take.bvh", newline: str = "\n"):
    p = tmp_path / name
    p.write_bytes(text.replace("\n", newline).encode("latin-1"))
    return p


def _line_of(text: str, needle: str, nth: int = 0) -> int:
    """1-based line number of the nth line containing ``needle``."""
    hits = [i + 1 for i, s in enumerate(text.split("\n")) if needle in s]
    return hits[nth]


def _error(tmp_path, text: str) -> FormatError:
    p = _write(tmp_path, text)
    with pytest.raises(FormatError) as ei:
        read_bvh(p)
    assert str(p) in str(ei.value), "the message names the file"
    return ei.value


def _same_rotation(q: np.ndarray, r: Rotation) -> None:
    ref = r.as_quat(scalar_first=True)
    # q and -q are the same rotation; 1e-12 is double rounding of a few products
    assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-12


def test_structure_units_end_sites(tmp_path):
    m = read_bvh(_write(tmp_path, SMALL))
    s = m.skeleton
    assert s.names == ("Hips", "Chest", "Leg", "Foot")
    assert list(s.parents) == [-1, 0, 0, 2]
    np.testing.assert_allclose(s.offsets, [[0.01, 0.02, 0.03], [0, 0.1, 0], [0.05, -0.1, 0],
                                           [0, -0.1, 0]], rtol=0, atol=1e-15)
    assert list(s.end_site_parents) == [1, 3]
    np.testing.assert_allclose(s.end_site_offsets, [[0, 0.05, 0], [0, 0, 0.03]], atol=1e-15)
    assert s.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation",
                             "Xrotation")
    assert s.channels[3] == ("Yrotation", "Zrotation", "Xrotation")
    assert (s.source_unit, s.meters_per_unit, s.up_axis) == ("cm", 0.01, "Y")
    assert m.n_frames == 2 and m.fps == 120.0
    # root translation = position channels + root offset, in metres
    np.testing.assert_allclose(m.root_translation, [[0.11, 0.22, 0.33], [0.0, 0.025, 0.05]],
                               atol=1e-15)
    assert m.meta == {"file_frames": 2, "frame_time": 0.00833333}


def test_rotations_match_scipy_from_euler(tmp_path):
    m = read_bvh(_write(tmp_path, SMALL))
    frame = [[10, -20, 30], [40, 50, 60], [-70, 80, -90], [15, -25, 35]]
    for j, name in enumerate(m.skeleton.names):
        _same_rotation(m.rotations[0, j], Rotation.from_euler(ORDERS[name], frame[j],
                                                              degrees=True))
        _same_rotation(m.rotations[1, j], Rotation.identity())
    # the FK of frame 0 agrees with a matrix product written out by hand (Chest's End Site)
    pos, wr = forward_kinematics(m.skeleton, m.rotations[0], m.root_translation[0])
    r_hips = Rotation.from_euler("ZYX", frame[0], degrees=True)
    np.testing.assert_allclose(pos[1], m.root_translation[0] + r_hips.apply([0, 0.1, 0]),
                               atol=1e-14)


@pytest.mark.parametrize("units,mpu", [("cm", 0.01), ("m", 1.0), ("mm", 0.001),
                                       ("inch", 0.0254), (0.5, 0.5)])
def test_units(tmp_path, units, mpu):
    m = read_bvh(_write(tmp_path, SMALL), unit=units)
    assert m.skeleton.meters_per_unit == mpu
    np.testing.assert_allclose(m.skeleton.offsets[1], [0, 10 * mpu, 0], rtol=1e-15)
    np.testing.assert_allclose(m.root_translation[0], np.array([11, 22, 33]) * mpu, rtol=1e-15)


@pytest.mark.parametrize("bad", ["feet", -1.0, 0, float("nan")])
def test_bad_unit(tmp_path, bad):
    with pytest.raises(ValueError):
        read_bvh(_write(tmp_path, SMALL), unit=bad)


def test_crlf_tabs_blank_lines_exponents(tmp_path):
    ref = read_bvh(_write(tmp_path, SMALL, "ref.bvh"))
    text = "\n".join("\t" * (len(s) - len(s.lstrip())) + s.strip() + " "
                     for s in SMALL.split("\n"))
    text = text.replace("Frames: 2", "Frames:\t2").replace("Frame Time: ", "Frame Time:\t")
    text = text.replace("10 20 30 10 -20", "1e1 2.0E+01 300e-1 1.0e1 -2e1")
    text = text.replace("-1 0.5 2 0 0 0 0", "\n-1 0.5 2 2.91706e-15 0 0 -0.0")
    m = read_bvh(_write(tmp_path, text, "quirky.bvh", newline="\r\n"))
    assert m.skeleton.same_as(ref.skeleton, tol=0) is None
    np.testing.assert_allclose(m.root_translation, ref.root_translation, atol=1e-15)
    np.testing.assert_allclose(m.rotations, ref.rotations, atol=1e-15)


@pytest.mark.parametrize("spelling,fps", [(".0083333", 120.0), ("0.00833333", 120.0),
                                          ("0.008333333333", 120.0), ("0.0333333", 30.0),
                                          ("0.04", 25.0), ("0.0333667", 30000 / 1001),
                                          ("0.007", 1 / 0.007)])
def test_frame_time_spellings(tmp_path, spelling, fps):
    m = read_bvh(_write(tmp_path, SMALL.replace("0.00833333", spelling)))
    assert m.fps == pytest.approx(fps, rel=1e-12)


def test_snap_fps_rule():
    assert snap_fps(1 / 120.0 * (1 + 0.9e-4)) == 120.0  # within 0.01 %: snapped
    assert snap_fps(1 / 120.0 * (1 + 2e-4)) != 120.0  # outside: kept


SIX = SMALL.replace("""    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation""", """    OFFSET 0 10 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation""")


def test_six_channel_non_root_joint_positions_replace_offset(tmp_path):
    text = SIX.replace("10 20 30 10 -20 30 40 50 60", "10 20 30 10 -20 30 1 12 3 40 50 60")
    text = text.replace("-1 0.5 2 0 0 0 0 0 0", "-1 0.5 2 0 0 0 1 12 3 0 0 0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # constant positions: no warning
        m = read_bvh(_write(tmp_path, text))
    np.testing.assert_allclose(m.skeleton.offsets[1], [0.01, 0.12, 0.03], atol=1e-15)
    _same_rotation(m.rotations[0, 1], Rotation.from_euler("ZXY", [40, 50, 60], degrees=True))


def test_six_channel_non_root_varying_positions_warn_and_use_first_frame(tmp_path):
    text = SIX.replace("10 20 30 10 -20 30 40 50 60", "10 20 30 10 -20 30 1 12 3 40 50 60")
    text = text.replace("-1 0.5 2 0 0 0 0 0 0", "-1 0.5 2 0 0 0 1 14 3 0 0 0")
    with pytest.warns(UserWarning, match="'Chest'"):
        m = read_bvh(_write(tmp_path, text))
    np.testing.assert_allclose(m.skeleton.offsets[1], [0.01, 0.12, 0.03], atol=1e-15)


@pytest.mark.parametrize("chans,order", [("Xrotation Zrotation", "XZ"), ("Yrotation", "Y"),
                                         ("Zrotation Xrotation Zrotation", "ZXZ")])
def test_incomplete_rotation_channel_sets_compose_what_is_there(tmp_path, chans, order):
    n = len(chans.split())
    angles = [33.0, -71.0, 12.0][:n]
    text = SMALL.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                         f"CHANNELS {n} {chans}")
    text = text.replace("10 20 30 10 -20 30 40 50 60",
                        "10 20 30 10 -20 30 " + " ".join(map(str, angles)))
    text = text.replace("-1 0.5 2 0 0 0 0 0 0", "-1 0.5 2 0 0 0" + " 0" * n)
    m = read_bvh(_write(tmp_path, text))
    _same_rotation(m.rotations[0, 1], Rotation.from_euler(order, angles, degrees=True))
    _same_rotation(m.rotations[0, 2], Rotation.from_euler("XYZ", [-70, 80, -90], degrees=True))


def test_joint_without_channels_and_root_without_positions(tmp_path):
    text = SMALL.replace("CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation",
                         "CHANNELS 3 Zrotation Yrotation Xrotation")
    text = text.replace("CHANNELS 3 Zrotation Xrotation Yrotation", "CHANNELS 0")
    text = text.replace("10 20 30 10 -20 30 40 50 60", "10 -20 30")
    text = text.replace("-1 0.5 2 0 0 0 0 0 0", "0 0 0")
    m = read_bvh(_write(tmp_path, text))
    assert m.skeleton.channels[1] == ()
    np.testing.assert_allclose(m.root_translation, [[0.01, 0.02, 0.03]] * 2, atol=1e-15)
    _same_rotation(m.rotations[0, 1], Rotation.identity())
    _same_rotation(m.rotations[0, 2], Rotation.from_euler("XYZ", [-70, 80, -90], degrees=True))


def test_multiple_roots_refused(tmp_path):
    text = SMALL.replace("MOTION", "ROOT Other\n{\n  OFFSET 0 0 0\n  CHANNELS 0\n}\nMOTION")
    err = _error(tmp_path, text)
    assert err.line == _line_of(text, "ROOT Other") and "ROOT" in err.message


# ---- malformed files: each error names the file and the 1-based line ---------------------------


def test_empty_and_blank_files(tmp_path):
    for text in ("", "\n  \n\t\n"):
        err = _error(tmp_path, text)
        assert err.line == 1 and "empty" in err.message


def test_truncated_motion_block(tmp_path):
    text = SMALL.rstrip("\n").rsplit("\n", 1)[0] + "\n"  # drop the last frame
    err = _error(tmp_path, text)
    assert err.line == len(text.split("\n"))  # the line where frame 2 should be
    assert "found 1 frames, expected 2" in err.message


def test_truncated_mid_frame(tmp_path):
    text = SMALL.rstrip("\n")[:-6]  # cut the last frame line short
    err = _error(tmp_path, text)
    assert err.line == len(text.split("\n"))
    assert "frame 2 has 12 values, expected 15" in err.message


def test_wrong_value_count(tmp_path):
    text = SMALL.replace("10 20 30 10 -20 30", "10 20 30 10 -20 30 7")
    err = _error(tmp_path, text)
    assert err.line == _line_of(text, "10 20 30 10 -20")
    assert "16 values, expected 15" in err.message


def test_extra_frames(tmp_path):
    text = SMALL + "0 0 0 0 0 0 0 0 0 0 0 0 0 0 0\n"
    err = _error(tmp_path, text)
    assert err.line == len(text.split("\n")) - 1 and "Frames: 2" in err.message


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-inf"])
def test_non_finite_values(tmp_path, bad):
    text = SMALL.replace("-1 0.5 2 0 0 0 0 0 0 0", f"-1 0.5 2 0 0 0 0 {bad} 0 0")
    err = _error(tmp_path, text)
    assert err.line == _line_of(text, "-1 0.5 2") and "value 8 of frame 2" in err.message


def test_non_number_in_frame(tmp_path):
    text = SMALL.replace("-1 0.5 2", "-1 zero 2")
    err = _error(tmp_path, text)
    assert err.line == _line_of(text, "-1 zero 2") and "'zero'" in err.message


def test_missing_closing_brace(tmp_path):
    lines = SMALL.split("\n")
    del lines[_line_of(SMALL, "}", 1) - 1]  # the brace closing Chest
    text = "\n".join(lines)
    err = _error(tmp_path, text)
    assert err.line == _line_of(text, "MOTION") and "missing '}'" in err.message


def test_missing_opening_brace(tmp_path):
    lines = SMALL.split("\n")
    n = _line_of(SMALL, "JOINT Leg")
    del lines[n]  # the "{" after JOINT Leg
    text = "\n".join(lines)
    err = _error(tmp_path, text)
    assert err.line == n + 1 and "expected '{'" in err.message and "'Leg'" in err.message


def test_extra_closing_brace(tmp_path):
    text = SMALL.replace("}\nMOTION", "}\n}\nMOTION")
    err = _error(tmp_path, text)
    assert err.line == _line_of(text, "MOTION") - 1


def test_unknown_keyword_and_channel(tmp_path):
    text = SMALL.replace("    OFFSET 0 10 0", "    OFFSET 0 10 0\n    SCALE 1 1 1")
    err = _error(tmp_path, text)
    assert err.line == _line_of(text, "SCALE") and "unknown keyword 'SCALE'" in err.message
    text = SMALL.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation", 1)
    err = _error(tmp_path, text)
    assert err.line == _line_of(text, "Wrotation") and "'Wrotation'" in err.message


@pytest.mark.parametrize("ft", ["0", "-0.01", "abc", "nan", ""])
def test_bad_frame_time(tmp_path, ft):
    text = SMALL.replace("Frame Time: 0.00833333", f"Frame Time: {ft}")
    err = _error(tmp_path, text)
    assert err.line == _line_of(text, "Frame Time")


def test_bad_frames_header(tmp_path):
    text = SMALL.replace("Frames: 2", "Frames: two")
    assert _error(tmp_path, text).line == _line_of(text, "Frames")
    text = SMALL.replace("Frames: 2\n", "")
    assert _error(tmp_path, text).line == _line_of(text, "Frame Time")


def test_channel_count_mismatch_and_missing_offset(tmp_path):
    text = SMALL.replace("CHANNELS 3 Zrotation Xrotation Yrotation",
                         "CHANNELS 4 Zrotation Xrotation Yrotation")
    assert _error(tmp_path, text).line == _line_of(text, "CHANNELS 4")
    text = SMALL.replace("    OFFSET 5 -10 0\n", "")
    err = _error(tmp_path, text)
    assert "'Leg'" in err.message and "no OFFSET" in err.message


def test_file_ends_in_hierarchy(tmp_path):
    text = SMALL.split("MOTION")[0]
    err = _error(tmp_path, text)
    assert err.line == len(text.rstrip("\n").split("\n")) and "MOTION" in err.message


# ---- real takes -----------------------------------------------------------------------------


def test_every_frame_of_a_daz_take_is_kept():
    """Frame 1 of a Daz take is a synthetic T-pose; the reader keeps it (dropping it is the
    trainer's take policy, tests/trainer/test_takes.py)."""
    m = read_bvh(mocap_path("cmu-daz-bvh", "07", "07_01.bvh"))
    assert m.n_frames == m.meta["file_frames"] == 317
    assert "dropped_lead_frames" not in m.meta
    np.testing.assert_allclose(m.rotations[0, 1:, 0], 1.0, atol=0.02)  # near the rest pose


def test_reads_the_longest_walk_whole():
    # speed is the benchmarks' business (never a timed assertion); this checks the frames
    m = read_bvh(mocap_path("cmu-daz-bvh", "07", "07_05.bvh"))  # 518 frames, 43 joints
    assert m.skeleton.n_joints == 43 and m.n_frames == 518
    assert np.isfinite(m.rotations).all() and np.isfinite(m.root_translation).all()


def test_random_corruptions_give_format_errors_only(tmp_path):
    """Deleted, duplicated or replaced tokens and lines and cut files: a valid Motion or a
    FormatError with a line number, never an IndexError/ValueError from inside the parser."""
    import random

    rng = random.Random(0)
    words = ["{", "}", "x", "-1", "1e999", "End", "JOINT", "ROOT", "MOTION", "CHANNELS",
             "OFFSET", "3", "Frames:", "Zrotation"]
    p = tmp_path / "fuzz.bvh"
    n_errors = 0
    for _ in range(400):
        lines = SMALL.split("\n")
        i = rng.randrange(len(lines))
        toks = lines[i].split()
        op = rng.randrange(5)
        if op == 0:
            del lines[i]
        elif op == 1:
            lines.insert(i, lines[rng.randrange(len(lines))])
        elif op in (2, 3) and toks:
            k = rng.randrange(len(toks))
            if op == 2:
                del toks[k]
            else:
                toks[k] = rng.choice(words)
            lines[i] = " ".join(toks)
        text = "\n".join(lines)
        if op == 4:
            text = text[:rng.randrange(len(text))]
        p.write_text(text)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                read_bvh(p)
        except FormatError as e:
            assert e.line is not None and 1 <= e.line <= max(1, len(text.split("\n")) + 1)
            n_errors += 1
    assert n_errors > 200  # most corruptions are caught (some, e.g. a changed angle, are valid)
