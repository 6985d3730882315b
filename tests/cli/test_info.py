"""``varimo --help`` and ``varimo info`` on real takes, a skeleton file and malformed files.

Malformed input must give one clear line on stderr naming the file (and the line where it
applies), exit code 2 and no traceback; that is checked by running the real console entry point
in a subprocess.
"""

from __future__ import annotations

import json
import os

import pytest

from tests.cli.helpers import assert_clear_error, varimo
from tests.conftest import mocap_path
from varimo.cli import main

#: every module of varimo/commands is a subcommand; these six must be among them
REQUIRED = ("demo", "export", "info", "preview", "sample", "train")


def subcommands() -> list[str]:
    import pkgutil

    from varimo import commands

    return sorted(m.name for m in pkgutil.iter_modules(commands.__path__))


def test_help_lists_every_subcommand():
    r = varimo("--help")
    assert r.returncode == 0, r.stderr
    found = subcommands()
    assert set(REQUIRED) <= set(found), found
    for cmd in found:
        assert cmd in r.stdout
    for cmd in found:
        r = varimo(cmd, "--help")
        assert r.returncode == 0, (cmd, r.stderr)
        assert f"varimo {cmd}" in r.stdout


def _joint_rows(out: str) -> dict[str, list[str]]:
    """The joint table of ``varimo info`` as {joint: [parent, ..., partition, A_i text]}."""
    rows = {}
    block = out.split("joints:\n", 1)[1].split("partitions", 1)[0]
    for line in block.splitlines()[1:]:
        parts = line.split()
        if parts and parts[0].isdigit():
            rows[parts[1]] = parts[2:]
    return rows


def test_info_bvh_prints_tree_frames_and_partitions(capsys):
    path = mocap_path("cmu-daz-bvh", "07", "07_01.bvh")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    # 317 frames in the file (MANIFEST), the Daz T-pose frame and 4 blend frames dropped
    assert "frames: 312 kept of 317 in the file; dropped 5 synthetic lead frame(s)" in out
    assert "120 fps" in out and "duration 2.600 s" in out
    assert "43 joints, 132 channels" in out and "unit cm" in out
    rows = _joint_rows(out)
    assert len(rows) == 43
    # parent, channels, partition, A_i (the joint's ancestors inside its partition)
    assert rows["rForeArm"] == ["rShldr", "Zrot", "Xrot", "Yrot", "right_arm", "rCollar,",
                                "rShldr"]
    assert rows["lShin"] == ["lThigh", "Zrot", "Xrot", "Yrot", "left_leg", "lButtock,", "lThigh"]
    assert rows["rCollar"][-2:] == ["right_arm", "{}"]  # a partition's top joint: A_i empty
    assert rows["hip"][-3:] == ["root", "(own", "predictor)"]
    for part, n in (("right_arm", 14), ("left_arm", 14), ("right_leg", 4), ("left_leg", 4),
                    ("torso_head", 6)):
        assert f"{part:<11} {n:>2} joints:" in out


def test_info_amc_finds_its_asf_and_prints_partitions(capsys):
    path = mocap_path("cmu-asfamc", "07_01.amc")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "07-walk.asf" in out
    assert "120 fps (from the default)" in out
    assert "31 joints" in out
    rows = _joint_rows(out)
    # ASF dof lists are shown per bone: rradius has only rx, the hip joints none
    assert rows["rradius"][:2] == ["rhumerus", "rx"]
    assert rows["lhipjoint"][:2] == ["root", "-"]
    assert "right_leg    5 joints: rhipjoint, rfemur, rtibia, rfoot, rtoes" in out
    assert "left_arm     7 joints: lclavicle" in out


def test_info_asf_alone(capsys):
    path = mocap_path("hdm05", "HDM_bd.asf")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "ASF skeleton" in out and "31 joints" in out and "torso_head" in out


def test_info_partition_mapping_overrides(tmp_path, capsys):
    path = mocap_path("cmu-daz-bvh", "07", "07_01.bvh")
    from varimo.formats import read_bvh

    skel = read_bvh(path).skeleton
    # a deliberately odd mapping: everything but the legs in torso_head, legs swapped
    legs_r = ["rButtock", "rThigh", "rShin", "rFoot"]
    legs_l = ["lButtock", "lThigh", "lShin", "lFoot"]
    rest = [n for n in skel.names[1:] if n not in legs_r + legs_l]
    mapping = {"torso_head": rest, "left_leg": legs_r, "right_leg": legs_l}
    f = tmp_path / "map.json"
    f.write_text(json.dumps(mapping))
    assert main(["info", str(path), "--partitions", str(f)]) == 0
    out = capsys.readouterr().out
    assert f"partitions (from {f}" in out
    assert "left_leg     4 joints: rButtock, rThigh, rShin, rFoot" in out
    assert "right_arm    0 joints: (none)" in out
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"torso_head": ["nope"]}))
    assert_clear_error(varimo("info", path, "--partitions", bad), "nope")


def _bvh_lines() -> list[str]:
    return mocap_path("cmu-daz-bvh", "07", "07_01.bvh").read_text().splitlines()


@pytest.mark.parametrize("case", ["truncated", "brace", "values", "nan", "empty"])
def test_info_malformed_bvh_gives_one_clear_line(tmp_path, case):
    lines = _bvh_lines()
    motion = lines.index("MOTION")
    if case == "truncated":
        text = "\n".join(lines[: motion + 50])  # fewer frames than 'Frames:' says
    elif case == "brace":
        k = next(i for i, s in enumerate(lines) if s.strip() == "}")
        text = "\n".join(lines[:k] + lines[k + 1:])
    elif case == "values":
        first = motion + 3
        text = "\n".join(lines[:first] + [lines[first] + " 1.0"] + lines[first + 1:])
    elif case == "nan":
        first = motion + 3
        vals = lines[first].split()
        vals[7] = "nan"
        text = "\n".join(lines[:first] + [" ".join(vals)] + lines[first + 1:])
    else:
        text = ""
    f = tmp_path / f"{case}.bvh"
    f.write_text(text)
    line = assert_clear_error(varimo("info", f), str(f))
    if case != "brace":  # a missing brace is noticed where the hierarchy stops making sense
        assert any(ch.isdigit() for ch in line.split(str(f), 1)[1][:8]), line


def test_info_malformed_amc_and_unknown_files(tmp_path):
    src = mocap_path("cmu-asfamc", "07_01.amc")
    asf = mocap_path("cmu-asfamc", "07-walk.asf")
    lines = src.read_text(encoding="latin-1").splitlines()
    k = next(i for i, s in enumerate(lines) if s.startswith("lfemur"))
    lines[k] = lines[k].replace("lfemur", "lfemurx", 1)
    f = tmp_path / "07_01.amc"
    f.write_text("\n".join(lines), encoding="latin-1")
    assert_clear_error(varimo("info", f, "--asf", asf), str(f), f":{k + 1}:", "lfemurx")
    # no ASF beside it and none given
    lone = tmp_path / "lone" / "07_01.amc"
    lone.parent.mkdir()
    lone.write_text("\n".join(lines[:20]), encoding="latin-1")
    assert_clear_error(varimo("info", lone), str(lone))
    other = tmp_path / "notes.txt"
    other.write_text("hello")
    assert_clear_error(varimo("info", other), "unknown file type")
    assert_clear_error(varimo("info", tmp_path / "missing.bvh"), "no such file")
    fifo = tmp_path / "pipe.bvh"
    os.mkfifo(fifo)  # never opened: reading one would block
    assert_clear_error(varimo("info", fifo), "not a regular file")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"PK\x03\x04 not really a zip")
    assert_clear_error(varimo("info", junk), str(junk), "not a varimo model file")
