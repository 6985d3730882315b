"""Acclaim ASF skeleton reader: CMU and HDM05 skeleton files as a varimo Skeleton.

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

The helpers for Acclaim text (:func:`read_lines`, :func:`parse_floats`, :func:`ordered_quat`)
are shared with the AMC reader (:mod:`varimo.formats.amc`).

Limits (:mod:`varimo.formats.limits`): regular files of at most 256 MiB, at most 1 024 joints
(bones + root) and depth 256, and every bone's ``direction * length`` finite and at most 1 000 m
once in metres.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from varimo.runtime import rotations as rot
from varimo.runtime.errors import FormatError
from varimo.runtime.skeleton import Skeleton

from .limits import check_bones, read_regular

__all__ = ["AXIS_INDEX", "AsfBone", "AsfSkeleton", "ordered_quat", "parse_asf", "parse_floats",
           "read_asf", "read_lines"]

INCH = 0.0254
#: index of an axis letter of ``rx``/``ry``/``rz`` dofs and ``XYZ`` orders
AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
_ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation")
_BONE_CHANNELS = ("Zrotation", "Yrotation", "Xrotation")
_ROOT_ASF = ("TX", "TY", "TZ", "RX", "RY", "RZ")

#: one line of a file: (1-based line number, tokens)
Line = tuple[int, list[str]]
#: file angles (degrees or radians, as ``:units`` says) to radians
ToRadians = Callable[[np.ndarray], np.ndarray]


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


def read_lines(path: Path) -> list[Line]:
    """Non-empty lines as (1-based line number, tokens), comments (``#`` on) removed.

    Bytes are decoded as Latin-1 (HDM05 comments hold 0xFC), CRLF/CR/LF all end a line; only
    ``\\n`` and ``\\r`` split (``str.splitlines`` would also split at Latin-1 byte 0x85).
    Only regular files up to :data:`~varimo.formats.limits.MAX_FILE_BYTES` are read.
    """
    text = read_regular(path).decode("latin-1").replace("\r\n", "\n").replace("\r", "\n")
    out = []
    for i, raw in enumerate(text.split("\n"), start=1):
        toks = raw.split("#", 1)[0].split()
        if toks:
            out.append((i, toks))
    if not out:
        raise FormatError(path, None, "empty file: expected ASF/AMC content")
    return out


def parse_floats(path: Path, line: int, toks: list[str], n: int, what: str) -> np.ndarray:
    """The first ``n`` tokens as finite numbers (FormatError naming ``what`` otherwise)."""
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


def ordered_quat(angles_by_axis: np.ndarray, order: str) -> np.ndarray:
    """``R = R_{order[2]} R_{order[1]} R_{order[0]}`` from angles (..., 3) about x, y, z."""
    o = order.upper()
    idx = [AXIS_INDEX[c.lower()] for c in o[::-1]]
    return rot.euler_to_quat(angles_by_axis[..., idx], o[::-1])


@dataclass
class _Sections:
    """What one pass over an ASF's lines collects, section by section (values still text)."""

    path: Path
    section: str = ""
    seen: set[str] = field(default_factory=set)
    units: dict = field(default_factory=lambda: {"length": 1.0, "angle": "deg"})
    root: dict[str, Line] = field(default_factory=dict)
    raw_bones: list[dict] = field(default_factory=list)
    bone: dict | None = None
    hier: list[Line] = field(default_factory=list)
    hier_state: str = "none"  # none -> open -> closed
    last_key: str = ""

    def line(self, ln: int, toks: list[str]) -> None:
        head = toks[0]
        if head.startswith(":"):
            if self.bone is not None:
                raise FormatError(self.path, ln, f"expected 'end' closing the bone begun on "
                                  f"line {self.bone['line']} before {head}")
            if self.hier_state == "open":
                raise FormatError(self.path, ln, f"expected 'end' closing :hierarchy before "
                                  f"{head}")
            self.section = head[1:].lower()
            self.seen.add(self.section)
        elif self.section == "units":
            self.units_line(ln, toks)
        elif self.section == "root":
            self.root[head.lower()] = (ln, toks[1:])
        elif self.section == "bonedata":
            self.bonedata_line(ln, toks)
        elif self.section == "hierarchy":
            self.hierarchy_line(ln, toks)

    def units_line(self, ln: int, toks: list[str]) -> None:
        key = toks[0].lower()
        if key == "length":
            self.units["length"] = float(parse_floats(self.path, ln, toks[1:], 1, "length")[0])
            if self.units["length"] <= 0:
                raise FormatError(self.path, ln, "length: expected a positive scale")
        elif key == "angle":
            a = toks[1].lower() if len(toks) > 1 else ""
            if a not in ("deg", "rad"):
                raise FormatError(self.path, ln, f"angle: expected 'deg' or 'rad', got {a!r}")
            self.units["angle"] = a

    def bonedata_line(self, ln: int, toks: list[str]) -> None:
        head, key = toks[0], toks[0].lower()
        if key == "begin":
            if self.bone is not None:
                raise FormatError(self.path, ln, f"expected 'end' closing the bone begun on "
                                  f"line {self.bone['line']} before a new 'begin'")
            self.bone = {"line": ln, "limits": []}
        elif key == "end":
            if self.bone is None:
                raise FormatError(self.path, ln, "'end' without a matching 'begin' in "
                                  ":bonedata")
            self.raw_bones.append(self.bone)
            self.bone = None
        elif self.bone is None:
            raise FormatError(self.path, ln, f"expected 'begin' before bone data, got {head!r}")
        elif key == "limits" or (head.startswith("(") and self.last_key == "limits"):
            # a limits line holds the first dof's range; the others follow one per line
            body = " ".join(toks[1:] if key == "limits" else toks)
            vals = parse_floats(self.path, ln, body.replace("(", " ").replace(")", " ").split(),
                                2, "limits")
            self.bone["limits"].append((float(vals[0]), float(vals[1])))
            key = "limits"
        else:
            self.bone[key] = (ln, toks[1:])
        self.last_key = key

    def hierarchy_line(self, ln: int, toks: list[str]) -> None:
        key = toks[0].lower()
        if key == "begin":
            self.hier_state = "open"
        elif key == "end":
            self.hier_state = "closed"
        elif self.hier_state != "open":
            raise FormatError(self.path, ln, f"expected 'begin' in :hierarchy, got {toks[0]!r}")
        else:
            self.hier.append((ln, toks))

    def finish(self, last: int) -> None:
        """Checks once the file has ended (``last``: its last non-empty line)."""
        path = self.path
        if self.bone is not None:
            raise FormatError(path, last, f"expected 'end' closing the bone begun on line "
                              f"{self.bone['line']}; the file ended")
        if "bonedata" not in self.seen:
            raise FormatError(path, None, "expected a :bonedata section (none found)")
        if not self.raw_bones:
            raise FormatError(path, None, "expected at least one begin ... end bone in "
                              ":bonedata")
        if self.hier_state != "closed":
            what = "expected an 'end' closing :hierarchy" if self.hier_state == "open" else \
                "expected a :hierarchy section with begin ... end"
            raise FormatError(path, last if self.hier_state == "open" else None, what)


def _bone(path: Path, b: dict, to_rad: ToRadians, bones: dict[str, AsfBone]) -> AsfBone:
    """One ``begin ... end`` block of :bonedata (``bones``: those read so far)."""
    for req in ("name", "direction", "length"):
        if req not in b:
            raise FormatError(path, b["line"], f"bone begun here has no '{req}' line")
    name = b["name"][1][0] if b["name"][1] else ""
    if not name or name == "root" or name in bones:
        raise FormatError(path, b["name"][0], f"expected a new bone name, got {name!r}")
    direction = parse_floats(path, *b["direction"], 3, "direction")
    length = float(parse_floats(path, *b["length"], 1, "length")[0])
    axis, order = np.zeros(3), "XYZ"
    if "axis" in b:
        aln, atoks = b["axis"]
        axis = to_rad(parse_floats(path, aln, atoks, 3, "axis"))
        order = _order(path, aln, atoks[3]) if len(atoks) > 3 else "XYZ"
    dof: tuple[str, ...] = ()
    if "dof" in b:
        dln, dtoks = b["dof"]
        dof = tuple(t.lower() for t in dtoks)
        bad = [t for t in dof if len(t) != 2 or t[0] != "r" or t[1] not in AXIS_INDEX]
        if bad or len(set(dof)) != len(dof):
            raise FormatError(path, dln, f"dof: expected distinct rotation dofs from rx ry rz "
                              f"(translation/length dofs are not supported), got {dtoks}")
    return AsfBone(name, direction, length, axis, order, dof, tuple(b["limits"]), b["line"])


def _tree(path: Path, hier: list[Line], bones: dict[str, AsfBone]
          ) -> tuple[list[str], dict[str, str], dict[str, list[str]]]:
    """Joint names in depth-first order (root first), each bone's parent, each name's children."""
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
        if len(order_names) > len(bones) + 1:  # a cycle: stop, the check below names it
            break
    missing = [n for n in bones if n not in order_names]
    if missing:
        raise FormatError(path, bones[missing[0]].line,
                          f"bones not attached to the root by :hierarchy: {missing}")
    return order_names, parent_of, children


def _root(path: Path, root: dict[str, Line], to_rad: ToRadians
          ) -> tuple[str, tuple[str, ...], np.ndarray, np.ndarray]:
    """The :root section: axis order, AMC value order, position and orientation (radians)."""
    def root_vec(key: str) -> np.ndarray:
        return parse_floats(path, *root[key], 3, key) if key in root else np.zeros(3)

    root_axis = "XYZ"
    if "axis" in root:
        aln, atoks = root["axis"]
        root_axis = _order(path, aln, atoks[0] if atoks else "")
    root_order: tuple[str, ...] = _ROOT_ASF
    if "order" in root:
        oln, otoks = root["order"]
        root_order = tuple(t.upper() for t in otoks)
        if not set(root_order) <= set(_ROOT_ASF) or len(set(root_order)) != len(root_order):
            raise FormatError(path, oln, f"order: expected distinct items of TX TY TZ RX RY RZ, "
                              f"got {otoks}")
    return root_axis, root_order, root_vec("position"), to_rad(root_vec("orientation"))


def _skeleton(order_names: list[str], parent_of: dict[str, str],
              children: dict[str, list[str]], bones: dict[str, AsfBone],
              position: np.ndarray, length_scale: float) -> Skeleton:
    """The varimo Skeleton of the bones in joint order (see the module docstring's mapping)."""
    mpu = INCH / length_scale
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
    return Skeleton(
        names=tuple(order_names), parents=parents, offsets=offsets,
        end_site_parents=np.array(leaves, dtype=np.int64),
        end_site_offsets=np.array([seq[j - 1].direction * seq[j - 1].length * mpu
                                   for j in leaves]).reshape(-1, 3),
        channels=(_ROOT_CHANNELS,) + (_BONE_CHANNELS,) * len(seq),
        source_unit=f"inch/{length_scale:g}", meters_per_unit=mpu, up_axis="Y",
    )


def parse_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF file into an :class:`AsfSkeleton` (FormatError: file, line, expectation)."""
    path = Path(path)
    lines = read_lines(path)
    text = _Sections(path)
    for ln, toks in lines:
        text.line(ln, toks)
    text.finish(lines[-1][0])
    deg = text.units["angle"] == "deg"
    to_rad: ToRadians = np.deg2rad if deg else (lambda v: np.asarray(v, dtype=float))
    bones: dict[str, AsfBone] = {}
    for b in text.raw_bones:
        bone = _bone(path, b, to_rad, bones)
        bones[bone.name] = bone
    order_names, parent_of, children = _tree(path, text.hier, bones)
    check_bones(path, INCH / text.units["length"], [
        (n, parent_of[n], bones[n].line, bones[n].direction, bones[n].length)
        for n in order_names[1:]])
    root_axis, root_order, position, orientation = _root(path, text.root, to_rad)
    skel = _skeleton(order_names, parent_of, children, bones, position, text.units["length"])
    seq = [bones[n] for n in order_names[1:]]
    axes = np.stack([orientation] + [b.axis for b in seq])
    cq = np.stack([ordered_quat(axes[0], root_axis)] +
                  [ordered_quat(axes[j], seq[j - 1].axis_order) for j in range(1, len(axes))])
    return AsfSkeleton(str(path), skel, tuple(seq), cq, root_order, root_axis, position,
                       text.units["length"], text.units["angle"])


def read_asf(path: str | Path) -> Skeleton:
    """The varimo :class:`Skeleton` (metres, y-up) of an ASF file; see :func:`parse_asf`."""
    return parse_asf(path).skeleton
