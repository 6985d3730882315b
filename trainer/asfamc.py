"""Acclaim ASF (skeleton) and AMC (motion) reader: CMU and HDM05 takes as varimo Skeleton/Motion.

Semantics implemented (the Acclaim format as CMU and HDM05 write it):

- Units. ``:units length s`` says file lengths are inches times ``s`` (both CMU and HDM05 write
  ``length 0.45``), so metres = value / s * 0.0254; ``source_unit`` is ``"inch/0.45"`` and
  ``meters_per_unit`` 0.0254 / 0.45 = 0.0564. Checked on the real files: CMU 07's femur (6.92)
  and tibia (7.41) come out as 0.39 m and 0.42 m, its standing hip height (root TY about 15.75)
  as 0.89 m. ``angle deg|rad`` is the unit of ``axis``/``orientation``/``limits`` and of the AMC
  values (an AMC ``:DEGREES``/``:RADIANS`` header overrides it for the AMC). The world is y-up.
- Rotation orders. An order such as ``XYZ`` (a bone's ``axis ax ay az XYZ``, the root's
  ``axis XYZ``) and a dof list such as ``rx ry rz`` apply their rotations in the listed order to
  column vectors: ``R = R3 R2 R1`` (``XYZ`` -> ``Rz Ry Rx``). Any order and any subset of
  ``rx ry rz`` is allowed per bone (``rz rx``, a single ``rx``); a bone without a dof line is
  fixed (identity) and absent from AMC frames.
- Bone frames. C is the bone's axis rotation; the bone's motion rotation is ``C R(dof) C^-1``, so
  ``global_b = global_parent C_b R_b C_b^-1`` and ``end_b = start_b + length_b global_b
  direction_b`` (directions are in the global frame of the rest pose). The root is treated the
  same way with its ``orientation`` as C and its ``axis`` as the order of ``RX RY RZ``; its world
  position is ``position`` plus the AMC ``TX TY TZ`` (named by the root ``order`` line).

Mapping to varimo's joint model (rest local rotations are identity, offsets parent-relative in
the rest frame): joint 0 is ``root``; every bone becomes a joint at the bone's start, with offset
the parent bone's ``direction * length`` (zero for the root's children, which start at the root),
local rotation ``C R C^-1``; a leaf bone's own segment end becomes an end site. Joints are in
depth-first order of ``:hierarchy``. Channels recorded for a BVH export: root ``Xposition
Yposition Zposition Zrotation Yrotation Xrotation``, every bone ``Zrotation Yrotation Xrotation``
(the writer re-expresses the quaternions in that order; ZYX is the order ``rx ry rz`` composes to).

Frame rate: ``fps`` when given, else an HDM05-style suffix ``<take>_<fps>`` (the last of two
trailing ``_<digits>`` groups, ``HDM_bd_hop..._001_120`` -> 120; CMU's ``07_01`` has one such
group and is not read as a rate), else 120 (CMU AMC files state no rate).

Skeleton discovery (``find_asf``): see its docstring.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..runtime import rotations as rot
from ..runtime.errors import FormatError, VarimoError
from ..runtime.skeleton import Motion, Skeleton

INCH = 0.0254
DEFAULT_FPS = 120.0
_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
_ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
_BONE_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")
_ROOT_ASF = ("TX", "TY", "TZ", "RX", "RY", "RZ")


@dataclass(frozen=True)
class AsfBone:
    """One ASF bone: ``direction`` (3,) unit vector in the rest-pose world frame, ``length`` in
    file units, ``axis`` (3,) radians about x, y, z applied in ``axis_order``, ``dof`` such as
    ``("rx", "ry", "rz")`` in AMC value order, ``limits`` per dof (file angle unit), ``line``."""

    name: str
    direction: np.ndarray
    length: float
    axis: np.ndarray
    axis_order: str
    dof: tuple[str, ...]
    limits: tuple[tuple[float, float], ...]
    line: int


@dataclass(frozen=True)
class AsfSkeleton:
    """A parsed ASF: the varimo ``skeleton`` (J = bones + 1 joints) and what AMC reading needs.

    ``bones[j - 1]`` is joint j's bone; ``axis_quats`` (J, 4) is C per joint (root: orientation);
    ``root_order`` names the AMC root values (``("TX", "TY", "TZ", "RX", "RY", "RZ")``),
    ``root_axis`` the order their rotations apply in; positions are in file units.
    """

    path: str
    skeleton: Skeleton
    bones: tuple[AsfBone, ...]
    axis_quats: np.ndarray
    root_order: tuple[str, ...]
    root_axis: str
    root_position: np.ndarray
    length_scale: float
    angle_unit: str

    @property
    def meters_per_unit(self) -> float:
        return self.skeleton.meters_per_unit


def _read_lines(path: Path) -> list[tuple[int, list[str]]]:
    """Non-empty lines as (1-based line number, tokens), comments (``#`` on) removed.

    Bytes are decoded as Latin-1 (HDM05 comments hold 0xFC), CRLF/CR/LF all end a line; only
    ``\\n`` and ``\\r`` split (``str.splitlines`` would also split at Latin-1 byte 0x85).
    """
    text = path.read_bytes().decode("latin-1").replace("\r\n", "\n").replace("\r", "\n")
    out = []
    for i, raw in enumerate(text.split("\n"), start=1):
        toks = raw.split("#", 1)[0].split()
        if toks:
            out.append((i, toks))
    if not out:
        raise FormatError(path, None, "empty file: expected ASF/AMC content")
    return out


def _floats(path: Path, line: int, toks: list[str], n: int, what: str) -> np.ndarray:
    if len(toks) < n:
        raise FormatError(path, line, f"{what}: expected {n} numbers, found {len(toks)}")
    try:
        v = np.array([float(t) for t in toks[:n]])
    except ValueError:
        raise FormatError(path, line, f"{what}: expected {n} numbers, got {' '.join(toks)!r}") \
            from None
    if not np.all(np.isfinite(v)):
        raise FormatError(path, line, f"{what}: expected finite numbers, got {' '.join(toks)!r}")
    return v


def _order(path: Path, line: int, s: str) -> str:
    o = s.upper()
    if len(o) != 3 or set(o) != {"X", "Y", "Z"}:
        raise FormatError(path, line, f"expected a rotation order such as XYZ, got {s!r}")
    return o


def _ordered_quat(angles_by_axis: np.ndarray, order: str) -> np.ndarray:
    """``R = R_{order[2]} R_{order[1]} R_{order[0]}`` from angles (..., 3) about x, y, z."""
    o = order.upper()
    idx = [_AXIS_INDEX[c.lower()] for c in o[::-1]]
    return rot.euler_to_quat(angles_by_axis[..., idx], o[::-1])


def parse_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF file into an :class:`AsfSkeleton` (FormatError: file, line, expectation)."""
    path = Path(path)
    lines = _read_lines(path)
    section = ""
    seen: set[str] = set()
    units = {"length": 1.0, "angle": "deg"}
    root: dict[str, tuple[int, list[str]]] = {}
    raw_bones: list[dict] = []
    bone: dict | None = None
    hier: list[tuple[int, list[str]]] = []
    hier_state = "none"  # none -> open -> closed
    last_key = ""
    for ln, toks in lines:
        head = toks[0]
        if head.startswith(":"):
            if bone is not None:
                raise FormatError(path, ln, f"expected 'end' closing the bone begun on line "
                                  f"{bone['line']} before {head}")
            if hier_state == "open":
                raise FormatError(path, ln, f"expected 'end' closing :hierarchy before {head}")
            section = head[1:].lower()
            seen.add(section)
            continue
        key = head.lower()
        if section == "units":
            if key == "length":
                units["length"] = float(_floats(path, ln, toks[1:], 1, "length")[0])
                if units["length"] <= 0:
                    raise FormatError(path, ln, "length: expected a positive scale")
            elif key == "angle":
                a = toks[1].lower() if len(toks) > 1 else ""
                if a not in ("deg", "rad"):
                    raise FormatError(path, ln, f"angle: expected 'deg' or 'rad', got {a!r}")
                units["angle"] = a
        elif section == "root":
            root[key] = (ln, toks[1:])
        elif section == "bonedata":
            if key == "begin":
                if bone is not None:
                    raise FormatError(path, ln, f"expected 'end' closing the bone begun on line "
                                      f"{bone['line']} before a new 'begin'")
                bone = {"line": ln, "limits": []}
            elif key == "end":
                if bone is None:
                    raise FormatError(path, ln, "'end' without a matching 'begin' in :bonedata")
                raw_bones.append(bone)
                bone = None
            elif bone is None:
                raise FormatError(path, ln, f"expected 'begin' before bone data, got {head!r}")
            elif key == "limits" or (head.startswith("(") and last_key == "limits"):
                body = " ".join(toks[1:] if key == "limits" else toks)
                vals = _floats(path, ln, body.replace("(", " ").replace(")", " ").split(), 2,
                               "limits")
                bone["limits"].append((float(vals[0]), float(vals[1])))
                key = "limits"
            else:
                bone[key] = (ln, toks[1:])
            last_key = key
        elif section == "hierarchy":
            if key == "begin":
                hier_state = "open"
            elif key == "end":
                hier_state = "closed"
            elif hier_state != "open":
                raise FormatError(path, ln, f"expected 'begin' in :hierarchy, got {head!r}")
            else:
                hier.append((ln, toks))
    last = lines[-1][0]
    if bone is not None:
        raise FormatError(path, last, f"expected 'end' closing the bone begun on line "
                          f"{bone['line']}; the file ended")
    if "bonedata" not in seen:
        raise FormatError(path, None, "expected a :bonedata section (none found)")
    if not raw_bones:
        raise FormatError(path, None, "expected at least one begin ... end bone in :bonedata")
    if hier_state != "closed":
        what = "expected an 'end' closing :hierarchy" if hier_state == "open" else \
            "expected a :hierarchy section with begin ... end"
        raise FormatError(path, last if hier_state == "open" else None, what)
    deg = units["angle"] == "deg"
    to_rad = np.deg2rad if deg else (lambda v: np.asarray(v, dtype=float))

    bones: dict[str, AsfBone] = {}
    for b in raw_bones:
        for req in ("name", "direction", "length"):
            if req not in b:
                raise FormatError(path, b["line"], f"bone begun here has no '{req}' line")
        name = b["name"][1][0] if b["name"][1] else ""
        if not name or name == "root" or name in bones:
            raise FormatError(path, b["name"][0], f"expected a new bone name, got {name!r}")
        direction = _floats(path, *b["direction"], 3, "direction")
        length = float(_floats(path, *b["length"], 1, "length")[0])
        axis, order = np.zeros(3), "XYZ"
        if "axis" in b:
            aln, atoks = b["axis"]
            axis = to_rad(_floats(path, aln, atoks, 3, "axis"))
            order = _order(path, aln, atoks[3]) if len(atoks) > 3 else "XYZ"
        dof: tuple[str, ...] = ()
        if "dof" in b:
            dln, dtoks = b["dof"]
            dof = tuple(t.lower() for t in dtoks)
            bad = [t for t in dof if len(t) != 2 or t[0] != "r" or t[1] not in _AXIS_INDEX]
            if bad or len(set(dof)) != len(dof):
                raise FormatError(path, dln, f"dof: expected distinct rotation dofs from rx ry rz "
                                  f"(translation/length dofs are not supported), got {dtoks}")
        bones[name] = AsfBone(name, direction, length, axis, order, dof, tuple(b["limits"]),
                              b["line"])

    children: dict[str, list[str]] = {"root": []}
    parent_of: dict[str, str] = {}
    for ln, toks in hier:
        par = toks[0]
        if par != "root" and par not in bones:
            raise FormatError(path, ln, f"unknown hierarchy parent {par!r}: expected 'root' or a "
                              "bone from :bonedata")
        for ch in toks[1:]:
            if ch not in bones:
                raise FormatError(path, ln, f"unknown hierarchy child {ch!r}: expected a bone "
                                  "from :bonedata")
            if ch in parent_of:
                raise FormatError(path, ln, f"bone {ch!r} already has parent {parent_of[ch]!r}")
            parent_of[ch] = par
            children.setdefault(par, []).append(ch)
    order_names: list[str] = []
    stack = ["root"]
    while stack:  # depth-first, children in :hierarchy order
        n = stack.pop()
        order_names.append(n)
        stack.extend(reversed(children.get(n, [])))
        if len(order_names) > len(bones) + 1:
            break
    missing = [n for n in bones if n not in order_names]
    if missing:
        raise FormatError(path, bones[missing[0]].line,
                          f"bones not attached to the root by :hierarchy: {missing}")

    def root_vec(key: str) -> np.ndarray:
        return _floats(path, *root[key], 3, key) if key in root else np.zeros(3)

    root_axis = "XYZ"
    if "axis" in root:
        aln, atoks = root["axis"]
        root_axis = _order(path, aln, atoks[0] if atoks else "")
    root_order: tuple[str, ...] = ("TX", "TY", "TZ", "RX", "RY", "RZ")
    if "order" in root:
        oln, otoks = root["order"]
        root_order = tuple(t.upper() for t in otoks)
        if not set(root_order) <= set(_ROOT_ASF) or len(set(root_order)) != len(root_order):
            raise FormatError(path, oln, f"order: expected distinct items of TX TY TZ RX RY RZ, "
                              f"got {otoks}")
    position = root_vec("position")
    orientation = to_rad(root_vec("orientation"))

    mpu = INCH / units["length"]
    index = {n: j for j, n in enumerate(order_names)}
    seq = [bones[n] for n in order_names[1:]]
    parents = np.array([-1] + [index[parent_of[b.name]] for b in seq])
    offsets = np.zeros((len(order_names), 3))
    offsets[0] = position * mpu
    for j, b in enumerate(seq, start=1):
        par = parent_of[b.name]
        if par != "root":
            offsets[j] = bones[par].direction * bones[par].length * mpu
    leaves = [j for j, b in enumerate(seq, start=1) if not children.get(b.name)]
    skel = Skeleton(
        names=tuple(order_names), parents=parents, offsets=offsets,
        end_site_parents=np.array(leaves, dtype=np.int64),
        end_site_offsets=np.array([seq[j - 1].direction * seq[j - 1].length * mpu
                                   for j in leaves]).reshape(-1, 3),
        channels=(_ROOT_CHANNELS,) + (_BONE_CHANNELS,) * len(seq),
        source_unit=f"inch/{units['length']:g}", meters_per_unit=mpu, up_axis="Y",
    )
    axes = np.stack([orientation] + [b.axis for b in seq])
    cq = np.stack([_ordered_quat(axes[0], root_axis)] +
                  [_ordered_quat(axes[j], seq[j - 1].axis_order) for j in range(1, len(axes))])
    return AsfSkeleton(str(path), skel, tuple(seq), cq, root_order, root_axis, position,
                       units["length"], units["angle"])


def read_asf(path: str | Path) -> Skeleton:
    """The varimo :class:`Skeleton` (metres, y-up) of an ASF file; see :func:`parse_asf`."""
    return parse_asf(path).skeleton


def _subject_key(asf_stem: str) -> str:
    """The part of an ASF stem an AMC stem must start with: up to the first ``-``
    (CMU ``07-walk`` -> ``07``), else the whole stem (HDM05 ``HDM_bd``)."""
    return asf_stem.split("-", 1)[0].lower()


def _matches(asf: Path, amc_stem: str) -> bool:
    key = _subject_key(asf.stem)
    s = amc_stem.lower()
    return s == key or (s.startswith(key) and s[len(key)] in "_-")


def find_asf(amc_path: str | Path) -> Path:
    """The ASF file an AMC take is on.

    Rule: an ASF *matches* when the AMC stem equals, or starts with followed by ``_``/``-``, the
    ASF's subject key (its stem up to the first ``-``: CMU ``07-walk.asf`` for ``07_01.amc``;
    HDM05 ``HDM_bd.asf`` for ``HDM_bd_hopBothLegs1hops_001_120.amc``). Looked for in this order:
    matching ASFs in the AMC's folder, matching ASFs in its parent folder, the only ASF of the
    AMC's folder, the only ASF of the parent. Two or more matches at the first level that has any
    raise a VarimoError listing them; none at all raises one listing what was seen.
    """
    amc_path = Path(amc_path)
    folders = [amc_path.parent.resolve(), amc_path.parent.resolve().parent]
    found = {f: sorted(p for p in f.glob("*") if p.suffix.lower() == ".asf" and p.is_file())
             for f in dict.fromkeys(folders)}
    for f in found:
        hits = [p for p in found[f] if _matches(p, amc_path.stem)]
        if len(hits) == 1:
            return hits[0]
        if hits:
            raise VarimoError(f"{amc_path}: several skeletons match this take: "
                              f"{[str(h) for h in hits]}; pass the ASF explicitly")
    for f in found:
        if len(found[f]) == 1:
            return found[f][0]
    seen = [str(p) for f in found for p in found[f]]
    raise VarimoError(f"{amc_path}: no ASF skeleton found beside it or in its parent folder "
                      f"(expected a name starting like '{amc_path.stem.split('_')[0]}'; "
                      f"ASF files seen: {seen or 'none'}); pass the ASF explicitly")


def fps_from_name(path: str | Path) -> float | None:
    """The rate in an HDM05-style name ``..._<take>_<fps>`` (``_001_120`` -> 120), else None."""
    m = re.fullmatch(r".+_\d+_(\d+)", Path(path).stem)
    if m and 1 <= int(m.group(1)) <= 10000:
        return float(m.group(1))
    return None


def _layout(asf: AsfSkeleton) -> tuple[dict[str, tuple[int, int]], int]:
    """Column (start, count) per AMC line name (root first) and the total value count D."""
    cols: dict[str, tuple[int, int]] = {"root": (0, len(asf.root_order))}
    d = len(asf.root_order)
    for b in asf.bones:
        cols[b.name] = (d, len(b.dof))
        d += len(b.dof)
    return cols, d


def _parse_amc(path: Path, asf: AsfSkeleton) -> tuple[np.ndarray, str | None, int]:
    """AMC values (F, D) in the :func:`_layout` columns, the header's angle unit if any, and
    the first frame number."""
    lines = _read_lines(path)
    cols, d = _layout(asf)
    required = [n for n, (_, k) in cols.items() if k > 0]
    angle = None
    rows: list[np.ndarray] = []
    where: list[np.ndarray] = []  # line number of every value, to report NaNs
    present: dict[str, int] = {}
    frame_no = None
    frame_line = 0
    first = 0

    def close_frame(at: int) -> None:
        missing = [n for n in required if n not in present]
        if missing:
            raise FormatError(path, frame_line, f"frame {frame_no} is truncated: expected lines "
                              f"for {missing} before line {at}" if at else
                              f"frame {frame_no} is truncated at the end of the file: "
                              f"expected lines for {missing}")

    for ln, toks in lines:
        head = toks[0]
        if head.startswith(":"):
            if rows:
                raise FormatError(path, ln, f"header {head} after the first frame")
            if head.upper() in (":DEGREES", ":RADIANS"):
                angle = "deg" if head.upper() == ":DEGREES" else "rad"
            continue
        if len(toks) == 1 and head.isdigit():
            n = int(head)
            if frame_no is not None:
                close_frame(ln)
                if n <= frame_no:
                    raise FormatError(path, ln, f"frame numbers must increase: frame {n} "
                                      f"after frame {frame_no}")
                if n != frame_no + 1:
                    raise FormatError(path, ln, f"expected frame {frame_no + 1} after frame "
                                      f"{frame_no}, got {n} (missing frames)")
            if frame_no is None:
                first = n
            frame_no, frame_line = n, ln
            rows.append(np.zeros(d))
            where.append(np.zeros(d, dtype=np.int64))
            present = {}
            continue
        if frame_no is None:
            raise FormatError(path, ln, f"expected a frame number before bone data, got {head!r}")
        if head not in cols:
            raise FormatError(path, ln, f"unknown bone {head!r} in frame {frame_no}: expected "
                              f"one of the ASF's bones ({asf.path})")
        if head in present:
            raise FormatError(path, ln, f"bone {head!r} appears twice in frame {frame_no} "
                              f"(first on line {present[head]})")
        s, k = cols[head]
        if len(toks) - 1 != k:
            raise FormatError(path, ln, f"bone {head!r} has {len(toks) - 1} values; expected "
                              f"{k} for its dof {'root order' if head == 'root' else 'list'}")
        try:
            rows[-1][s:s + k] = [float(t) for t in toks[1:]]
        except ValueError:
            raise FormatError(path, ln, f"bone {head!r}: expected {k} numbers, got "
                              f"{' '.join(toks[1:])!r}") from None
        where[-1][s:s + k] = ln
        present[head] = ln
    if frame_no is None:
        raise FormatError(path, None, "expected at least one frame (a frame number line "
                          "followed by bone lines)")
    close_frame(0)
    values = np.stack(rows)
    bad = ~np.isfinite(values)
    if bad.any():
        f, c = np.argwhere(bad)[0]
        raise FormatError(path, int(np.stack(where)[f, c]), f"expected finite numbers, found "
                          f"{values[f, c]} in frame {f + 1} of the file")
    return values, angle, first


def _dof_quat(names: tuple[str, ...], angles: np.ndarray) -> np.ndarray:
    """(F, 4) rotation of dofs applied in listed order: ``R = R_dk ... R_d1`` (angles (F, k))."""
    q = rot.quat_about_axis(_AXIS_INDEX[names[0][-1]], angles[:, 0])
    for i in range(1, len(names)):
        q = rot.quat_mul(rot.quat_about_axis(_AXIS_INDEX[names[i][-1]], angles[:, i]), q)
    return q


def read_amc(path: str | Path, asf: str | Path | AsfSkeleton | None = None,
             fps: float | None = None) -> Motion:
    """Read an AMC take as a :class:`Motion` (F frames, J = bones + 1 joints, metres, y-up).

    Args:
        path: the .amc file.
        asf: its skeleton (an ASF path or a parsed :class:`AsfSkeleton`); None finds it with
            :func:`find_asf`.
        fps: frame rate; None takes it from an HDM05 ``_<fps>`` name suffix, else 120.

    Raises FormatError (file, 1-based line, what was expected) for unknown bones, wrong value
    counts, non-finite values, truncated frames and non-consecutive frame numbers.
    """
    path = Path(path)
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number; got {fps}")
    if asf is None:
        asf = find_asf(path)
    if isinstance(asf, Skeleton):
        raise TypeError("read_amc needs the ASF path or parse_asf(...): a Skeleton lacks the "
                        "bones' axis frames and dof lists")
    if not isinstance(asf, AsfSkeleton):
        asf = parse_asf(asf)
    named = fps_from_name(path)
    rate = float(fps) if fps is not None else (named or DEFAULT_FPS)
    fps_from = "argument" if fps is not None else ("file name" if named else "default")
    values, angle, first = _parse_amc(path, asf)
    if (angle or asf.angle_unit) == "deg":
        values = values.copy()
        cols, _ = _layout(asf)
        for name, (s, k) in cols.items():
            if name != "root":
                values[:, s:s + k] = np.deg2rad(values[:, s:s + k])
        for i, ch in enumerate(asf.root_order):
            if ch.startswith("R"):
                values[:, i] = np.deg2rad(values[:, i])
    f = values.shape[0]
    skel = asf.skeleton
    mpu = skel.meters_per_unit
    # root: translation by name; rotation about x, y, z applied in the root's axis order
    rv = {ch: values[:, i] for i, ch in enumerate(asf.root_order)}
    zero = np.zeros(f)
    trans = np.stack([rv.get(c, zero) for c in ("TX", "TY", "TZ")], axis=-1)
    root_angles = np.stack([rv.get(c, zero) for c in ("RX", "RY", "RZ")], axis=-1)
    rotations = np.empty((f, skel.n_joints, 4))
    motion_q = [_ordered_quat(root_angles, asf.root_axis)]
    s = len(asf.root_order)
    for b in asf.bones:
        k = len(b.dof)
        motion_q.append(_dof_quat(b.dof, values[:, s:s + k]) if k else rot.quat_identity((f,)))
        s += k
    c = asf.axis_quats  # (J, 4)
    m = np.stack(motion_q, axis=1)  # (F, J, 4)
    rotations = rot.quat_mul(rot.quat_mul(c, m), rot.quat_conj(c))  # C R C^-1 per joint
    root_translation = (asf.root_position + trans) * mpu
    meta = {"asf": asf.path, "fps_from": fps_from, "first_frame_number": first}
    return Motion(skel, rate, root_translation, rotations, name=path.stem, source=str(path),
                  meta=meta)
