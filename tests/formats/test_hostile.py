"""Hostile and broken input (issue 17): every failure is a FormatError naming the file and the
line, within the limits of :mod:`varimo.formats.limits`, and no read can hang or exhaust memory.

Reads that could hang (a FIFO, /dev/zero) run in a subprocess with a timeout, so a regression
fails the test instead of blocking the suite."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tests.formats.samples import SMALL, TINY_AMC, TINY_ASF
from varimo.formats import parse_asf, read_amc, read_bvh, snap_fps, write_bvh
from varimo.formats.limits import (
    MAX_DEPTH,
    MAX_FILE_BYTES,
    MAX_FRAMES,
    MAX_JOINTS,
    MAX_OFFSET_M,
    MAX_POSITION_M,
)
from varimo.runtime.errors import FormatError
from varimo.runtime.partitions import find_partitions
from varimo.runtime.rotations import quat_identity
from varimo.runtime.skeleton import Motion, Skeleton

ROOT_DIR = Path(__file__).resolve().parents[2]


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _line_of(text: str, start: str) -> int:
    return next(i for i, s in enumerate(text.splitlines(), 1) if s.startswith(start))


# ------------------------------------------------------------------ 1. frame time


@pytest.mark.parametrize("ft", ["1e-310", "5e-324", "0", "-0.01", "inf", "nan", "1e-5", "11"])
def test_frame_time_outside_range_is_a_format_error(tmp_path: Path, ft: str) -> None:
    text = SMALL.replace("Frame Time: 0.00833333", f"Frame Time: {ft}")
    with pytest.raises(FormatError, match="from 0.0001 to 10 s") as ei:
        read_bvh(_write(tmp_path, "t.bvh", text))
    assert ei.value.line == _line_of(text, "Frame Time")


@pytest.mark.parametrize("ft", [1e-310, 0.0, -1.0, float("nan")])
def test_snap_fps_refuses_a_frame_time_without_a_finite_rate(ft: float) -> None:
    with pytest.raises(ValueError, match="finite rate"):  # it raised OverflowError on 1e-310
        snap_fps(ft)


def test_frame_time_at_the_limits_reads(tmp_path: Path) -> None:
    for ft, fps in (("0.0001", 10000.0), ("10", 0.1)):
        text = SMALL.replace("Frame Time: 0.00833333", f"Frame Time: {ft}")
        assert read_bvh(_write(tmp_path, "t.bvh", text)).fps == pytest.approx(fps)


# ------------------------------------------------------------------ 2. frame count


@pytest.mark.parametrize("count", ["0", str(MAX_FRAMES + 1), "10" + "0" * 30])
def test_frames_count_outside_range_is_refused(tmp_path: Path, count: str) -> None:
    text = SMALL.replace("Frames: 2", f"Frames: {count}")
    with pytest.raises(FormatError, match=f"from 1 to {MAX_FRAMES}") as ei:
        read_bvh(_write(tmp_path, "f.bvh", text))
    assert ei.value.line == _line_of(text, "Frames")
    assert len(str(ei.value)) < 300  # a 31-digit (or 5 001-digit) count is quoted cut short


@pytest.mark.parametrize("count", ["1", "3"])
def test_frames_count_must_match_the_frame_lines(tmp_path: Path, count: str) -> None:
    text = SMALL.replace("Frames: 2", f"Frames: {count}")
    with pytest.raises(FormatError, match="Frames"):
        read_bvh(_write(tmp_path, "f.bvh", text))


# ------------------------------------------------------------------ 3. deep and wide hierarchies


def _chain_bvh(depth: int) -> str:
    """A BVH chain: the root and ``depth`` nested joints (the deepest at ``depth``), one frame."""
    head = ["HIERARCHY", "ROOT J0", "{", "OFFSET 0 0 0",
            "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation"]
    for j in range(1, depth + 1):
        head += [f"JOINT J{j}", "{", "OFFSET 0 1 0", "CHANNELS 3 Zrotation Xrotation Yrotation"]
    head += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * (depth + 1)
    values = " ".join(["0"] * (6 + 3 * depth))
    return "\n".join(head + ["MOTION", "Frames: 1", "Frame Time: 0.01", values]) + "\n"


def test_deep_chain_is_refused_naming_the_limit(tmp_path: Path) -> None:
    text = _chain_bvh(10_000)  # the 760 KB file of the issue
    with pytest.raises(FormatError, match=f"at most {MAX_DEPTH} joints deep") as ei:
        read_bvh(_write(tmp_path, "deep.bvh", text))
    assert ei.value.line == _line_of(text, f"JOINT J{MAX_DEPTH + 1}")


def test_too_many_joints_are_refused_naming_the_limit(tmp_path: Path) -> None:
    lines = ["HIERARCHY", "ROOT R", "{", "OFFSET 0 0 0", "CHANNELS 3 Xposition Yposition Zposition"]
    for j in range(MAX_JOINTS + 5):
        lines += [f"JOINT J{j}", "{", "OFFSET 0 1 0", "}"]
    lines += ["}", "MOTION", "Frames: 1", "Frame Time: 0.01", "0 0 0"]
    with pytest.raises(FormatError, match=f"at most {MAX_JOINTS} joints"):
        read_bvh(_write(tmp_path, "wide.bvh", "\n".join(lines)))


def test_chain_at_the_depth_limit_reads_partitions_and_writes_back(tmp_path: Path) -> None:
    m = read_bvh(_write(tmp_path, "ok.bvh", _chain_bvh(MAX_DEPTH)), unit="m")
    assert m.skeleton.n_joints == MAX_DEPTH + 1
    assert int(m.skeleton.depth().max()) == MAX_DEPTH
    find_partitions(m.skeleton)  # linear enough at the limit
    back = read_bvh(write_bvh(m, tmp_path / "back.bvh"), unit="m")
    assert back.skeleton.same_as(m.skeleton, tol=1e-9) is None
    np.testing.assert_allclose(back.root_translation, m.root_translation, atol=1e-9)


def test_writer_emits_a_1000_level_chain_without_recursion(tmp_path: Path) -> None:
    n = 1001
    offsets = np.zeros((n, 3))
    offsets[1:, 1] = 0.01
    skel = Skeleton(names=tuple(f"J{j}" for j in range(n)), parents=np.arange(-1, n - 1),
                    offsets=offsets, end_site_parents=np.array([n - 1]),
                    end_site_offsets=np.array([[0.0, 0.01, 0.0]]), meters_per_unit=0.01)
    motion = Motion(skel, 30.0, np.zeros((1, 3)), quat_identity((1, n)))
    out = write_bvh(motion, tmp_path / "chain.bvh")
    text = out.read_text()
    assert text.count("JOINT ") == n - 1 and text.count("{") == text.count("}") == n + 1
    # and the reader refuses it at its depth limit rather than handing it downstream
    with pytest.raises(FormatError, match=f"at most {MAX_DEPTH} joints deep"):
        read_bvh(out)


# ------------------------------------------------------------------ 4. AMC frame numbers


@pytest.mark.parametrize("number", ["\u00b2", "1" * 5001, "1234567890"])
def test_amc_frame_number_not_ascii_or_too_long_is_a_format_error(tmp_path: Path,
                                                                   number: str) -> None:
    asf = _write(tmp_path, "tiny.asf", TINY_ASF)
    text = TINY_AMC.replace("\n2\n", f"\n{number}\n")
    amc = tmp_path / "tiny_01.amc"
    amc.write_bytes(text.encode("latin-1"))  # byte 0xb2: '²' as the reader decodes it
    with pytest.raises(FormatError) as ei:
        read_amc(amc, asf)
    assert ei.value.line == 7


# ------------------------------------------------------------------ 5. ASF offsets


@pytest.mark.parametrize("direction,length", [("1e308 1e308 0", "100"), ("0 -1 0", "1e308"),
                                              ("0 -1 0", "1e9")])
def test_asf_absurd_bone_is_a_format_error_naming_bone_and_line(tmp_path: Path, direction: str,
                                                                length: str) -> None:
    text = TINY_ASF.replace("direction 0 -1 0\n     length 7.5",
                            f"direction {direction}\n     length {length}")
    assert text != TINY_ASF
    with pytest.raises(FormatError, match="bone 'ltibia'.*at most 1000 m") as ei:
        parse_asf(_write(tmp_path, "bad.asf", text))
    assert ei.value.line == _line_of(text, "  begin") + text.split("  begin", 2)[1].count("\n")


@pytest.mark.parametrize("old,new,match", [
    ("OFFSET 0 10 0", "OFFSET 0 1e300 0", r"joint 'Chest': OFFSET is 1e\+298 m long"),
    ("OFFSET 0 -10 0", "OFFSET 0 -100001 0", r"joint 'Foot': OFFSET is 1000.01 m long"),
    ("OFFSET 0 0 3", "OFFSET 0 0 1e200", r"End Site OFFSET is 1e\+198 m long"),
])
def test_bvh_offsets_longer_than_the_bone_limit_are_refused(tmp_path: Path, old: str, new: str,
                                                           match: str) -> None:
    """A finite but huge OFFSET (centimetres here) is refused on its own line, naming the
    limit, instead of overflowing forward kinematics downstream."""
    text = SMALL.replace(old, new)
    with pytest.raises(FormatError, match=f"{match}; expected .*at most {MAX_OFFSET_M:g} m") as ei:
        read_bvh(_write(tmp_path, "o.bvh", text))
    assert ei.value.line == next(i for i, s in enumerate(text.splitlines(), 1) if new in s)


def test_bvh_root_positions_beyond_the_limit_are_refused(tmp_path: Path) -> None:
    frames = SMALL.splitlines()
    frames[-1] = "-1 2e9 2 " + frames[-1].split(" ", 3)[3]  # 2e7 m up on frame 2
    text = "\n".join(frames) + "\n"
    with pytest.raises(FormatError, match=rf"root position of frame 2 .* at most {MAX_POSITION_M:g}"
                       ) as ei:
        read_bvh(_write(tmp_path, "r.bvh", text))
    assert ei.value.line == len(frames)
    root = SMALL.replace("OFFSET 1 2 3", "OFFSET 1e8 2 3")  # the root OFFSET is a position
    with pytest.raises(FormatError, match="root position of frame 1"):
        read_bvh(_write(tmp_path, "ro.bvh", root))


def test_amc_root_positions_beyond_the_limit_are_refused(tmp_path: Path) -> None:
    asf = _write(tmp_path, "tiny.asf", TINY_ASF)
    text = TINY_AMC.replace("root 1.1 15 2.2", "root 1.1 1e12 2.2")  # 0.45e10 m up
    with pytest.raises(FormatError, match=rf"root position of frame 2 .* at most {MAX_POSITION_M:g}"
                       ) as ei:
        read_amc(_write(tmp_path, "r.amc", text), asf)
    assert ei.value.line == _line_of(text, "root 1.1")


def test_bones_and_positions_at_the_limits_read(tmp_path: Path) -> None:
    text = SMALL.replace("OFFSET 0 10 0", f"OFFSET 0 {MAX_OFFSET_M * 100:g} 0")  # cm
    assert read_bvh(_write(tmp_path, "ok.bvh", text)).skeleton.offsets[1, 1] == MAX_OFFSET_M


# ------------------------------------------------------------------ 6. non-regular and huge files


_READ_SCRIPT = textwrap.dedent("""
    import sys
    from varimo.formats import parse_asf, read_amc, read_bvh
    from varimo.runtime.errors import VarimoError
    kind, path, asf = sys.argv[1], sys.argv[2], sys.argv[3]
    try:
        if kind == "bvh":
            read_bvh(path)
        elif kind == "asf":
            parse_asf(path)
        else:
            read_amc(path, asf)
    except VarimoError as exc:
        print("REFUSED", type(exc).__name__, exc)
""")


def _read_in_subprocess(kind: str, path: Path, asf: Path) -> str:
    """Run one read in a child with a timeout: a reader that blocks fails instead of hanging."""
    env = dict(os.environ, PYTHONPATH=str(ROOT_DIR))
    proc = subprocess.run([sys.executable, "-c", _READ_SCRIPT, kind, str(path), str(asf)],
                          capture_output=True, text=True, timeout=20, env=env, cwd=ROOT_DIR)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.parametrize("kind", ["bvh", "asf", "amc"])
def test_fifo_and_dev_zero_are_refused_without_reading(tmp_path: Path, kind: str) -> None:
    asf = _write(tmp_path, "tiny.asf", TINY_ASF)
    fifo = tmp_path / f"take.{kind}"
    os.mkfifo(fifo)
    zero = tmp_path / f"zero.{kind}"
    zero.symlink_to("/dev/zero")
    for path in (fifo, zero):
        out = _read_in_subprocess(kind, path, asf)
        assert "REFUSED FormatError" in out and "not a regular file" in out and str(path) in out


def test_file_over_the_size_limit_is_refused_before_reading(tmp_path: Path) -> None:
    big = tmp_path / "big.bvh"
    with open(big, "wb") as fh:  # sparse: no disk space or memory is used
        fh.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(FormatError, match=f"limit is {MAX_FILE_BYTES} bytes"):
        read_bvh(big)


def test_directory_is_refused_as_not_a_regular_file(tmp_path: Path) -> None:
    for read in (read_bvh, parse_asf):
        with pytest.raises(FormatError, match="not a regular file"):
            read(tmp_path)


def test_varimo_info_gives_one_clear_line_for_hostile_files(tmp_path: Path) -> None:
    """The two cases the issue saw through ``varimo info``: Frames: 0 (an IndexError) and an
    ASF bone of 1e308 (exit 0 with "rest height nan m")."""
    from tests.cli.helpers import assert_clear_error, varimo

    bvh = _write(tmp_path, "zero.bvh", SMALL.replace("Frames: 2", "Frames: 0"))
    assert_clear_error(varimo("info", bvh), str(bvh), "Frames must be from 1")
    asf = _write(tmp_path, "huge.asf", TINY_ASF.replace("direction 0 -1 0\n     length 7.5",
                                                        "direction 1e308 1e308 0\n     length 100"))
    assert_clear_error(varimo("info", asf), str(asf), "bone 'ltibia'")
