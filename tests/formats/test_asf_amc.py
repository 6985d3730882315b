"""ASF/AMC reader: synthetic files for every quirk against a naive per-bone reference of the
Acclaim semantics, malformed files, and every real CMU / HDM05 take in ../shared/mocap."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.conftest import MOCAP, manifest_rows, mocap_path
from varimo.formats import find_asf, fps_from_name, parse_asf, read_amc, read_asf
from varimo.runtime.errors import FormatError, VarimoError
from varimo.runtime.kinematics import end_site_positions, forward_kinematics

INCH = 0.0254

# ---------------------------------------------------------------- naive reference (matrices)


def _axis_matrix(axis: str, a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    i = "xyz".index(axis.lower())
    m = np.eye(3)
    j, k = [(1, 2), (2, 0), (0, 1)][i]
    m[j, j], m[j, k], m[k, j], m[k, k] = c, -s, s, c
    return m


def _apply_in_order(axes: list[str], angles: list[float]) -> np.ndarray:
    """The listed rotations applied one after another to column vectors: R = Rn ... R1."""
    m = np.eye(3)
    for ax, a in zip(axes, angles, strict=True):
        m = _axis_matrix(ax, a) @ m
    return m


def reference_positions(spec: dict, frame: dict[str, list[float]]) -> dict[str, tuple]:
    """Classic Acclaim recursion: global = parent_global C M C^-1, end = start + L global dir.

    Returns per bone (start, end) in metres; 'root' maps to (position, position)."""
    scale = INCH / spec["length"]
    to_rad = np.deg2rad if spec["angle"] == "deg" else (lambda v: np.asarray(v, float))
    vals = dict(zip(spec["root_order"], frame["root"], strict=True))
    trans = np.array([vals.get(c, 0.0) for c in ("TX", "TY", "TZ")])
    rang = to_rad([vals.get(c, 0.0) for c in ("RX", "RY", "RZ")])
    order = list(spec["root_axis"])
    ca = to_rad(spec["orientation"])
    c_root = _apply_in_order(order, [ca["XYZ".index(o)] for o in order])
    m_root = _apply_in_order(order, [rang["XYZ".index(o)] for o in order])
    glob = {"root": c_root @ m_root @ c_root.T}
    pos0 = (np.asarray(spec["position"], float) + trans) * scale
    out = {"root": (pos0, pos0)}
    for name, parent in spec["order"]:
        b = spec["bones"][name]
        axes_o = list(b["axis_order"])
        ang = to_rad(b["axis"])
        c = _apply_in_order(axes_o, [ang["XYZ".index(o)] for o in axes_o])
        m = _apply_in_order([d[1] for d in b["dof"]], list(to_rad(frame[name]))) \
            if b["dof"] else np.eye(3)
        glob[name] = glob[parent] @ c @ m @ c.T
        start = out[parent][1]
        end = start + b["length"] * scale * glob[name] @ np.asarray(b["direction"], float)
        out[name] = (start, end)
    return out


# ---------------------------------------------------------------- synthetic files


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


SPEC = {
    "length": 0.45, "angle": "deg",
    "root_order": ("RZ", "TX", "TY", "RX", "TZ", "RY"), "root_axis": "ZXY",
    "position": (1.0, 2.0, -3.0), "orientation": (10.0, -20.0, 30.0),
    "bones": {
        "hip": {"direction": _unit([1, -1, 0.2]), "length": 2.5, "axis": (0, 0, 0),
                "axis_order": "XYZ", "dof": ()},
        "femur": {"direction": _unit([0.3, -1, 0]), "length": 7.0, "axis": (5, 10, 20),
                  "axis_order": "XYZ", "dof": ("rx", "ry", "rz")},
        "tibia": {"direction": _unit([0.3, -1, 0.1]), "length": 7.4, "axis": (0, 0, 20),
                  "axis_order": "XYZ", "dof": ("rx",)},
        "foot": {"direction": _unit([0.1, -0.2, 1]), "length": 2.0, "axis": (-90, 7, 20),
                 "axis_order": "ZXY", "dof": ("rz", "rx")},
        "spine": {"direction": _unit([0, 1, -0.1]), "length": 2.2, "axis": (3, -4, 5),
                  "axis_order": "YZX", "dof": ("ry", "rz", "rx")},
        "arm": {"direction": _unit([1, 0, 0]), "length": 5.0, "axis": (180, -30, -90),
                "axis_order": "XYZ", "dof": ("ry",)},
        "head": {"direction": _unit([0, 1, 0]), "length": 1.5, "axis": (0, 0, 0),
                 "axis_order": "XYZ", "dof": ("rz", "ry", "rx")},
    },
    # (bone, parent) in a valid order for the reference recursion
    "order": [("hip", "root"), ("femur", "hip"), ("tibia", "femur"), ("foot", "tibia"),
              ("spine", "root"), ("arm", "spine"), ("head", "spine")],
}


def in_radians(spec: dict) -> dict:
    """The same skeleton with its angles written in radians (``angle rad``)."""
    bones = {n: dict(b, axis=tuple(np.deg2rad(b["axis"]))) for n, b in spec["bones"].items()}
    return dict(spec, angle="rad", orientation=tuple(np.deg2rad(spec["orientation"])),
                bones=bones)


def asf_text(spec: dict) -> str:
    lines = ["# synthetic ASF", ":version 1.10", ":name TEST", ":units", "  mass 1.0",
             f"  length {spec['length']}", f"  angle {spec['angle']}", ":documentation",
             "   free text: begin end : nothing here is parsed", ":root",
             f"   order {' '.join(spec['root_order'])}", f"   axis {spec['root_axis']}",
             f"   position {' '.join(map(str, spec['position']))}",
             "   orientation " + " ".join(repr(float(a)) for a in spec["orientation"]),
             ":bonedata"]
    for i, (name, b) in enumerate(spec["bones"].items(), start=1):
        ax = " ".join(repr(float(a)) for a in b["axis"])
        lines += ["  begin", f"     id {i}", f"     name {name}",
                  "     direction " + " ".join(repr(float(x)) for x in b["direction"]),
                  f"     length {b['length']!r}", f"     axis {ax}  {b['axis_order']}"]
        if b["dof"]:
            lines.append("    dof " + " ".join(b["dof"]))
            lines.append("    limits " + "\n           ".join("(-180.0 180.0)" for _ in b["dof"]))
        lines.append("  end")
    kids: dict[str, list[str]] = {}
    for name, parent in spec["order"]:
        kids.setdefault(parent, []).append(name)
    lines += [":hierarchy", "  begin"] + [f"    {p} {' '.join(c)}" for p, c in kids.items()]
    lines.append("  end")
    return "\n".join(lines) + "\n"


def random_frames(spec: dict, n: int, seed: int = 0) -> list[dict[str, list[float]]]:
    rng = np.random.default_rng(seed)
    big = 170.0 if spec["angle"] == "deg" else np.deg2rad(170.0)
    frames = []
    for _ in range(n):
        f = {"root": [rng.uniform(-20, 20) if c.startswith("T") else rng.uniform(-big, big)
                      for c in spec["root_order"]]}
        for name, b in spec["bones"].items():
            if b["dof"]:
                f[name] = list(rng.uniform(-big, big, len(b["dof"])))
        frames.append(f)
    return frames


def amc_text(frames: list[dict], header: str = ":FULLY-SPECIFIED\n:DEGREES\n",
             seed: int = 1) -> str:
    rng = np.random.default_rng(seed)
    out = ["#!OML:ASF synthetic.asf", header.rstrip("\n")]
    for i, f in enumerate(frames, start=1):
        out.append(str(i))
        names = list(f)
        rng.shuffle(names)  # AMC lines are matched by name, not position
        out += [f"{n} " + " ".join(repr(float(v)) for v in f[n]) for n in names]
    return "\n".join(out) + "\n"


def write(tmp: Path, name: str, text: str | bytes) -> Path:
    p = tmp / name
    p.write_bytes(text if isinstance(text, bytes) else text.encode("ascii"))
    return p


def check_against_reference(spec, frames, motion, tol=1e-9):
    """FK positions and end sites equal the naive recursion. Tolerance 1e-9 m: both are exact
    float64 evaluations of the same rotations (errors ~1e-15 relative on metre-size values)."""
    skel = motion.skeleton
    pos, wr = forward_kinematics(skel, motion.rotations, motion.root_translation)
    ends = end_site_positions(skel, wr, pos)
    for t, f in enumerate(frames):
        ref = reference_positions(spec, f)
        for j, name in enumerate(skel.names):
            np.testing.assert_allclose(pos[t, j], ref[name][0], rtol=0, atol=tol, err_msg=name)
        for e, j in enumerate(skel.end_site_parents):
            np.testing.assert_allclose(ends[t, e], ref[skel.names[j]][1], rtol=0, atol=tol)


# ---------------------------------------------------------------- synthetic quirks


def test_axis_frames_dof_orders_and_root_match_naive_reference(tmp_path):
    frames = random_frames(SPEC, 25)
    asf = write(tmp_path, "syn.asf", asf_text(SPEC))
    m = read_amc(write(tmp_path, "syn_01.amc", amc_text(frames)), asf=asf)
    assert m.n_frames == 25 and m.skeleton.names[0] == "root"
    assert set(m.skeleton.names) == {"root", *SPEC["bones"]}
    # the leaves foot, arm, head carry end sites; no other joint does
    leaves = {m.skeleton.names[j] for j in m.skeleton.end_site_parents}
    assert leaves == {"foot", "arm", "head"}
    check_against_reference(SPEC, frames, m)


def test_rest_pose_offsets_are_parent_segments(tmp_path):
    skel = read_asf(write(tmp_path, "syn.asf", asf_text(SPEC)))
    s = INCH / 0.45
    np.testing.assert_allclose(skel.offsets[0], np.array(SPEC["position"]) * s)
    b = SPEC["bones"]
    np.testing.assert_allclose(skel.offsets[skel.index("hip")], 0.0)  # root's child: at the root
    np.testing.assert_allclose(skel.offsets[skel.index("femur")],
                               b["hip"]["direction"] * b["hip"]["length"] * s, atol=1e-12)
    assert skel.meters_per_unit == pytest.approx(INCH / 0.45)
    assert skel.source_unit == "inch/0.45" and skel.up_axis == "Y"
    assert skel.channels[0] == ("Xposition", "Yposition", "Zposition",
                                "Zrotation", "Yrotation", "Xrotation")
    assert all(ch == ("Zrotation", "Yrotation", "Xrotation") for ch in skel.channels[1:])


def test_radians_and_length_scale(tmp_path):
    spec = in_radians(dict(SPEC, length=1.0))
    frames = random_frames(spec, 8, seed=3)
    asf = write(tmp_path, "rad.asf", asf_text(spec))
    m = read_amc(write(tmp_path, "rad_01.amc", amc_text(frames, header=":FULLY-SPECIFIED\n")),
                 asf=asf)
    assert m.skeleton.meters_per_unit == pytest.approx(INCH)
    check_against_reference(spec, frames, m)
    # the same motion in degrees gives the same poses
    deg_frames = [{k: [np.rad2deg(v) if not (k == "root" and spec["root_order"][i][0] == "T")
                       else v for i, v in enumerate(vals)] for k, vals in f.items()}
                  for f in frames]
    asf_d = write(tmp_path, "deg.asf", asf_text(dict(SPEC, length=1.0)))
    md = read_amc(write(tmp_path, "deg_01.amc", amc_text(deg_frames)), asf=asf_d)
    np.testing.assert_allclose(md.positions(), m.positions(), atol=1e-9)


def test_amc_radians_header_overrides_asf_degrees(tmp_path):
    frames = random_frames(in_radians(SPEC), 3, seed=4)
    asf = write(tmp_path, "syn.asf", asf_text(SPEC))  # ASF in degrees
    m = read_amc(write(tmp_path, "s_01.amc", amc_text(frames, header=":RADIANS\n")), asf=asf)
    # reference: ASF angles in degrees, AMC values in radians
    deg = [{k: [np.rad2deg(v) if not (k == "root" and SPEC["root_order"][i][0] == "T")
                else v for i, v in enumerate(vals)] for k, vals in f.items()} for f in frames]
    check_against_reference(SPEC, deg, m)


def test_bone_without_dof_is_identity_and_absent_from_frames(tmp_path):
    asf = parse_asf(write(tmp_path, "syn.asf", asf_text(SPEC)))
    m = read_amc(write(tmp_path, "s_01.amc", amc_text(random_frames(SPEC, 4))), asf=asf)
    np.testing.assert_allclose(m.rotations[:, m.skeleton.index("hip")], [[1, 0, 0, 0]] * 4)
    assert [b.dof for b in asf.bones if b.name == "tibia"] == [("rx",)]
    assert [b.dof for b in asf.bones if b.name == "foot"] == [("rz", "rx")]


def test_latin1_comment_crlf_and_nel_byte_keep_line_numbers(tmp_path):
    frames = random_frames(SPEC, 3)
    asf = write(tmp_path, "syn.asf", asf_text(SPEC).replace("\n", "\r\n"))
    text = amc_text(frames).replace("\n", "\r\n").encode("ascii")
    # 0xFC (u-umlaut, as in HDM05) and 0x85 (NEL, a line break for str.splitlines) in comments
    text = text.replace(b"#!OML:ASF", b"#!OML:ASF X:\\F\xfcr Bonn \x85 ")
    m = read_amc(write(tmp_path, "l_01.amc", text), asf=asf)
    check_against_reference(SPEC, frames, m)
    bad = text.replace(b"\r\nfemur ", b"\r\nfemurX ", 1)
    line = bad.split(b"\r\n").index(next(x for x in bad.split(b"\r\n") if x.startswith(b"femurX")))
    with pytest.raises(FormatError) as e:
        read_amc(write(tmp_path, "bad_01.amc", bad), asf=asf)
    assert e.value.line == line + 1 and "femurX" in e.value.message


# ---------------------------------------------------------------- malformed files


def _amc_lines(frames=2):
    return amc_text(random_frames(SPEC, frames)).splitlines()


def _line_of(lines, prefix, nth=0):
    return [i for i, s in enumerate(lines) if s.startswith(prefix)][nth]


def _amc_error(tmp_path, lines) -> FormatError:
    asf = write(tmp_path, "syn.asf", asf_text(SPEC))
    with pytest.raises(FormatError) as e:
        read_amc(write(tmp_path, "m_01.amc", "\n".join(lines) + "\n"), asf=asf)
    return e.value


def test_amc_unknown_bone(tmp_path):
    lines = _amc_lines()
    i = _line_of(lines, "tibia ")
    lines[i] = lines[i].replace("tibia", "shin")
    err = _amc_error(tmp_path, lines)
    assert err.line == i + 1 and "unknown bone 'shin'" in err.message


def test_amc_wrong_value_count(tmp_path):
    lines = _amc_lines()
    i = _line_of(lines, "foot ", 1)
    lines[i] += " 1.0"
    err = _amc_error(tmp_path, lines)
    assert err.line == i + 1 and "3 values; expected 2" in err.message


def test_amc_nan(tmp_path):
    lines = _amc_lines()
    i = _line_of(lines, "femur ", 1)
    lines[i] = "femur 1.0 nan 2.0"
    err = _amc_error(tmp_path, lines)
    assert err.line == i + 1 and "finite" in err.message


def test_amc_truncated_frame_middle_and_end(tmp_path):
    lines = _amc_lines(3)
    i = _line_of(lines, "arm ", 0)
    del lines[i]
    err = _amc_error(tmp_path, lines)
    assert err.line == lines.index("1") + 1 and "['arm']" in err.message
    lines = _amc_lines(3)
    cut = lines.index("3") + 3  # the last frame keeps 2 of its 7 lines
    err = _amc_error(tmp_path, lines[:cut])
    assert err.line == lines.index("3") + 1 and "end of the file" in err.message


def test_amc_frame_numbers_must_increase(tmp_path):
    lines = _amc_lines(3)
    i = lines.index("3")
    lines[i] = "2"
    err = _amc_error(tmp_path, lines)
    assert err.line == i + 1 and "increase" in err.message
    lines[i] = "5"
    err = _amc_error(tmp_path, lines)
    assert err.line == i + 1 and "expected frame 3" in err.message


def test_amc_bone_before_frame_and_no_frames_and_empty(tmp_path):
    err = _amc_error(tmp_path, [":FULLY-SPECIFIED", "root 1 2 3 4 5 6"])
    assert err.line == 2 and "frame number" in err.message
    err = _amc_error(tmp_path, ["# only a comment", ":FULLY-SPECIFIED", ":DEGREES"])
    assert "at least one frame" in err.message
    err = _amc_error(tmp_path, ["", "   ", "# nothing"])
    assert "empty" in err.message


def _asf_error(tmp_path, text) -> FormatError:
    with pytest.raises(FormatError) as e:
        read_asf(write(tmp_path, "bad.asf", text))
    return e.value


def test_asf_errors(tmp_path):
    good = asf_text(SPEC)
    lines = good.splitlines()
    err = _asf_error(tmp_path, good.split(":bonedata")[0])
    assert err.line is None and ":bonedata" in err.message
    i = lines.index("  begin", _line_of(lines, ":bonedata"))  # first bone's begin
    err = _asf_error(tmp_path, "\n".join(lines[:i] + lines[i + 1:]))
    assert err.line == i + 1 and "'begin'" in err.message
    j = lines.index("  end", i)
    err = _asf_error(tmp_path, "\n".join(lines[:j] + lines[j + 1:]))
    assert err.line == j + 1 and "'end'" in err.message  # the next bone's begin
    k = _line_of(lines, "    spine ")
    err = _asf_error(tmp_path, "\n".join(lines[:k] + ["    spline arm head"] + lines[k + 1:]))
    assert err.line == k + 1 and "unknown hierarchy parent 'spline'" in err.message
    err = _asf_error(tmp_path, "")
    assert "empty" in err.message
    m = _line_of(lines, "    dof rx ry rz")
    err = _asf_error(tmp_path, "\n".join(lines[:m] + ["    dof rx tx"] + lines[m + 1:]))
    assert err.line == m + 1 and "dof" in err.message
    h = _line_of(lines, ":hierarchy")
    err = _asf_error(tmp_path, "\n".join(lines[:h]))
    assert ":hierarchy" in err.message


# ---------------------------------------------------------------- discovery and frame rate


def test_find_asf_rules(tmp_path):
    (tmp_path / "cmu").mkdir()
    a = write(tmp_path / "cmu", "07-walk.asf", asf_text(SPEC))
    write(tmp_path / "cmu", "08-run.asf", asf_text(SPEC))
    amc = write(tmp_path / "cmu", "07_01.amc", amc_text(random_frames(SPEC, 1)))
    assert find_asf(amc) == a.resolve()
    # HDM05 layout: per-actor ASFs in the parent folder
    hdm = tmp_path / "hdm"
    (hdm / "hop").mkdir(parents=True)
    bd = write(hdm, "HDM_bd.asf", asf_text(SPEC))
    write(hdm, "HDM_bk.asf", asf_text(SPEC))
    take = write(hdm / "hop", "HDM_bd_hop_001_120.amc", amc_text(random_frames(SPEC, 1)))
    assert find_asf(take) == bd.resolve()
    # a folder's only ASF is taken when no name matches
    (tmp_path / "lone").mkdir()
    lone = write(tmp_path / "lone", "skeleton.asf", asf_text(SPEC))
    assert find_asf(write(tmp_path / "lone", "take.amc", "")) == lone.resolve()


def test_find_asf_ambiguous_lists_candidates(tmp_path):
    write(tmp_path, "07-walk.asf", asf_text(SPEC))
    write(tmp_path, "07-run.asf", asf_text(SPEC))
    amc = write(tmp_path, "07_01.amc", amc_text(random_frames(SPEC, 1)))
    with pytest.raises(VarimoError) as e:
        read_amc(amc)
    assert "07-walk.asf" in str(e.value) and "07-run.asf" in str(e.value)
    (tmp_path / "none").mkdir()
    with pytest.raises(VarimoError, match="no ASF"):
        find_asf(write(tmp_path / "none", "x.amc", ""))


def test_fps_from_name_and_argument(tmp_path):
    assert fps_from_name("HDM_bd_hopBothLegs1hops_001_120.amc") == 120
    assert fps_from_name("HDM_bd_squat1Reps_001_60.amc") == 60
    assert fps_from_name("07_01.amc") is None  # CMU subject_trial is not a rate
    asf = parse_asf(write(tmp_path, "syn.asf", asf_text(SPEC)))
    text = amc_text(random_frames(SPEC, 2))
    assert read_amc(write(tmp_path, "t_003_60.amc", text), asf=asf).fps == 60
    assert read_amc(write(tmp_path, "t_003_60.amc", text), asf=asf, fps=30).fps == 30
    assert read_amc(write(tmp_path, "07_01.amc", text), asf=asf).fps == 120
    with pytest.raises(ValueError, match="fps"):
        read_amc(write(tmp_path, "07_01.amc", text), asf=asf, fps=0)
    with pytest.raises(TypeError, match="axis frames"):
        read_amc(write(tmp_path, "07_01.amc", text), asf=asf.skeleton)


# ---------------------------------------------------------------- real takes

REAL_ASF = sorted(MOCAP.glob("cmu-asfamc/*.asf")) + sorted(MOCAP.glob("hdm05/*.asf"))
REAL_AMC = [r for r in manifest_rows() if r["file"].endswith(".amc")]


@pytest.mark.mocap
@pytest.mark.parametrize("path", REAL_ASF, ids=lambda p: p.name)
def test_real_asf_loads_with_plausible_lengths(path):
    asf = parse_asf(path)
    skel = asf.skeleton
    assert skel.n_joints == 31 and len(asf.root_order) + sum(len(b.dof) for b in asf.bones) == 62
    assert {b.name for b in asf.bones if not b.dof} == {"lhipjoint", "rhipjoint"}
    femur = next(b for b in asf.bones if b.name == "lfemur")
    assert femur.dof == ("rx", "ry", "rz") and femur.axis_order == "XYZ"
    assert 0.33 < femur.length * skel.meters_per_unit < 0.50  # a thigh, in metres
    assert 1.3 < skel.height() < 1.9  # rest pose extent along y (feet to top of head)


@pytest.mark.mocap
@pytest.mark.parametrize("row", REAL_AMC, ids=lambda r: Path(r["file"]).name)
def test_real_amc_loads_and_discovers_its_skeleton(row):
    path = mocap_path(row["file"])
    assert find_asf(path).name == row["skeleton"]
    m = read_amc(path)
    assert m.n_frames == int(row["frames"]) and m.fps == float(row["fps"])
    assert np.all(np.isfinite(m.rotations)) and np.all(np.isfinite(m.root_translation))
    # metres, y-up: the hips reach standing height (0.93-1.42 m measured over all takes, hops
    # included) and the feet touch a floor near y = 0 (lowest point -0.08 to 0.03 m measured)
    assert 0.8 < m.root_translation[:, 1].max() < 1.6
    pos, wr = forward_kinematics(m.skeleton, m.rotations, m.root_translation)
    lowest = min(pos[..., 1].min(), end_site_positions(m.skeleton, wr, pos)[..., 1].min())
    assert -0.12 < lowest < 0.1


@pytest.mark.mocap
def test_hdm05_fps_from_name():
    p = mocap_path("hdm05", "hopBothLegs1hops", "HDM_bd_hopBothLegs1hops_001_120.amc")
    m = read_amc(p)
    assert m.fps == 120 and m.meta["fps_from"] == "file name"
    assert read_amc(mocap_path("cmu-asfamc", "07_01.amc")).meta["fps_from"] == "default"


def _naive_amc(path: Path, n: int) -> list[dict[str, list[float]]]:
    """Minimal independent AMC reader for the first n frames (numbers as written)."""
    frames: list[dict[str, list[float]]] = []
    for raw in path.read_bytes().decode("latin-1").splitlines():
        t = raw.split()
        if not t or t[0].startswith(("#", ":")):
            continue
        if len(t) == 1 and t[0].isdigit():
            if len(frames) == n:
                break
            frames.append({})
        else:
            frames[-1][t[0]] = [float(x) for x in t[1:]]
    return frames


@pytest.mark.mocap
def test_real_take_matches_naive_reference():
    path = mocap_path("cmu-asfamc", "07_01.amc")
    asf = parse_asf(path.parent / "07-walk.asf")
    assert asf.root_order == ("TX", "TY", "TZ", "RX", "RY", "RZ") and asf.root_axis == "XYZ"
    rad = next(b for b in asf.bones if b.name == "rradius")
    assert rad.dof == ("rx",) and rad.length == pytest.approx(3.36504)
    np.testing.assert_allclose(np.rad2deg(rad.axis), [180, 30, 90])
    spec = {"length": asf.length_scale, "angle": "rad", "root_order": asf.root_order,
            "root_axis": asf.root_axis, "position": asf.root_position,
            "orientation": (0.0, 0.0, 0.0),
            "bones": {b.name: {"direction": b.direction, "length": b.length, "axis": b.axis,
                               "axis_order": b.axis_order, "dof": b.dof} for b in asf.bones},
            "order": [(n, asf.skeleton.names[p]) for n, p in
                      zip(asf.skeleton.names[1:], asf.skeleton.parents[1:], strict=True)]}
    frames = _naive_amc(path, 40)
    for f in frames:  # degrees in the file; the spec above reads angles as radians
        for k, v in f.items():
            f[k] = v[:3] + list(np.deg2rad(v[3:])) if k == "root" else list(np.deg2rad(v))
    m = read_amc(path, asf=asf).slice(0, 40)
    check_against_reference(spec, frames, m)


@pytest.mark.mocap
def test_a_parsed_skeleton_serves_every_take():
    # one parse_asf for many takes (speed is the benchmarks' business, never a timed test)
    path = mocap_path("cmu-asfamc", "07_01.amc")  # 316 frames
    asf = parse_asf(path.parent / "07-walk.asf")
    a, b = read_amc(path, asf=asf), read_amc(path)
    assert a.n_frames == 316
    np.testing.assert_array_equal(a.rotations, b.rotations)
