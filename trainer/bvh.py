"""BVH reader: one BVH file to a :class:`~varimo.runtime.skeleton.Motion` (metres, y-up).

What the reader accepts (each one covered by ``tests/trainer/test_bvh.py``):

- any number and order of channels per joint. Rotation channels are composed in the order listed
  (``Zrotation Xrotation Yrotation`` is the intrinsic order ``"ZXY"``, ``R = Rz Rx Ry``, degrees);
  joints with fewer than three rotation channels (or a repeated axis) compose what is there.
- position channels on the root: ``root_translation = position channels + root OFFSET``.
- position channels on other joints: in BVH they replace the joint's offset. ``Motion`` has no
  per-joint translation track, so the value on the first frame becomes the joint's offset; when
  it varies over time by more than 1e-6 of the skeleton height a ``warnings.warn`` names the joint
  (the motion keeps the first frame's value).
- End Sites (kept as ``Skeleton.end_site_parents`` / ``end_site_offsets``), CRLF or LF line ends,
  tabs, blank lines, numbers with exponents, ``Frame Time: .0083333`` and ``0.00833333``.
- frame rate: ``fps = 1 / frame_time`` snapped to the nearest integer when within 0.01 % of it
  (``.0083333`` -> 120.0), else to an NTSC rate ``n * 1000 / 1001`` within 0.01 %, else kept.
- units: BVH states none; ``unit`` names the source unit (default ``"cm"``: the CMU hip height
  of 81-89 units), see :data:`UNITS`, or gives metres per unit as a number.
- a file with more than one ROOT is refused.

Every problem with the file is a :class:`~varimo.runtime.errors.FormatError` naming the file, the
1-based line and what was expected.

Daz-style conversions start with a synthetic T-pose frame (and a fast blend out of it):
``drop_tpose="auto"`` detects and drops those frames with
:func:`varimo.trainer.takes.detect_synthetic_lead`; the count lands in
``motion.meta["dropped_lead_frames"]``.

Letters: F frames, J joints, C channels, E end sites.
"""

from __future__ import annotations

import re
import warnings
from itertools import chain
from pathlib import Path

import numpy as np

from varimo.runtime import rotations as rot
from varimo.runtime.errors import FormatError
from varimo.runtime.skeleton import Motion, Skeleton

from .takes import drop_lead

#: Metres per unit for the unit names ``read_bvh`` / ``write_bvh`` accept. ``"inch/0.45"`` is the
#: CMU ASF length unit (``:length 0.45`` of inches), used by the cgspeed 3dsMax conversions.
UNITS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "inch/0.45": 0.0254 / 0.45,
}

_CHANNEL_NAMES = {f"{a}{k}".lower(): f"{a}{k}" for a in "XYZ" for k in ("position", "rotation")}
_FRAMES_RE = re.compile(r"^\s*frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^\s*frame\s+time\s*:\s*(\S*)\s*$", re.IGNORECASE)


def resolve_unit(unit: str | float) -> tuple[str, float]:
    """``(source_unit label, metres per unit)`` for a unit name from :data:`UNITS` or a number."""
    if isinstance(unit, str):
        key = unit.strip().lower()
        if key not in UNITS:
            raise ValueError(f"unknown unit {unit!r}; use one of {sorted(UNITS)} or metres per "
                             "unit as a number")
        return key, UNITS[key]
    if isinstance(unit, bool) or not isinstance(unit, (int, float, np.floating, np.integer)):
        raise ValueError(f"unit must be a name from {sorted(UNITS)} or a number; got {unit!r}")
    mpu = float(unit)
    if not (np.isfinite(mpu) and mpu > 0):
        raise ValueError(f"metres per unit must be a positive number; got {unit!r}")
    return f"{mpu:g}m", mpu


def snap_fps(frame_time: float) -> float:
    """Frames per second from a BVH frame time, snapped as the module docstring says."""
    fps = 1.0 / frame_time
    n = round(fps)
    if n >= 1 and abs(fps - n) <= 1e-4 * fps:
        return float(n)
    m = round(fps * 1001.0 / 1000.0)
    ntsc = m * 1000.0 / 1001.0
    if m >= 1 and abs(fps - ntsc) <= 1e-4 * fps:
        return ntsc
    return fps


def _float(path: Path, line: int, tok: str, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise FormatError(path, line, f"expected a number for {what}, found {tok!r}") from None
    if not np.isfinite(v):
        raise FormatError(path, line, f"{what} is {tok!r}; expected a finite number")
    return v


class _Hierarchy:
    """The parsed HIERARCHY block: joints in file order (depth first, parents first)."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float] | None] = []
        self.channels: list[tuple[str, ...]] = []
        self.lines: list[int] = []
        self.es_parents: list[int] = []
        self.es_offsets: list[list[float] | None] = []


def _parse_hierarchy(path: Path, lines: list[str]) -> tuple[_Hierarchy, int]:
    """Parse up to the MOTION keyword; returns the hierarchy and the index of the MOTION line."""
    h = _Hierarchy()
    # stack of open blocks: (kind "joint"/"end", index into names or es_*, line opened)
    stack: list[tuple[str, int, int]] = []
    pending: tuple[str, int, int] | None = None  # a block waiting for its "{"
    seen_header = False
    root_done = False
    for i, text in enumerate(lines):
        ln = i + 1
        toks = text.split()
        k = 0
        while k < len(toks):
            t = toks[k]
            up = t.upper()
            if not seen_header:
                if up != "HIERARCHY":
                    raise FormatError(path, ln, f"expected 'HIERARCHY' to start a BVH file, "
                                      f"found {t!r}")
                seen_header = True
                k += 1
                continue
            if pending is not None:
                if t != "{":
                    kind, idx, pl = pending
                    what = (f"JOINT {h.names[idx]!r}" if kind == "joint" else "End Site")
                    raise FormatError(path, ln, f"expected '{{' to open {what} (line {pl}), "
                                      f"found {t!r}")
                stack.append(pending)
                pending = None
                k += 1
                continue
            if up in ("ROOT", "JOINT"):
                if up == "ROOT" and (root_done or stack):
                    raise FormatError(path, ln, "a second ROOT: files with more than one "
                                      "skeleton hierarchy are not supported (split the file)")
                if up == "JOINT" and not (stack and stack[-1][0] == "joint"):
                    where = "inside an End Site" if stack else "outside the ROOT block"
                    raise FormatError(path, ln, f"JOINT {where}; expected '}}' or 'MOTION'")
                rest = toks[k + 1:]
                name_toks = rest[:rest.index("{")] if "{" in rest else rest
                if not name_toks:
                    raise FormatError(path, ln, f"{t} needs a joint name")
                name = " ".join(name_toks)
                if name in h.names:
                    raise FormatError(path, ln, f"joint name {name!r} is used twice "
                                      f"(first at line {h.lines[h.names.index(name)]})")
                h.names.append(name)
                h.parents.append(stack[-1][1] if stack else -1)
                h.offsets.append(None)
                h.channels.append(())
                h.lines.append(ln)
                pending = ("joint", len(h.names) - 1, ln)
                k += 1 + len(name_toks)
                continue
            if up == "END":
                if k + 1 >= len(toks) or toks[k + 1].upper() != "SITE":
                    raise FormatError(path, ln, f"expected 'End Site', found {text.strip()!r}")
                if not (stack and stack[-1][0] == "joint"):
                    raise FormatError(path, ln, "End Site outside a JOINT block")
                h.es_parents.append(stack[-1][1])
                h.es_offsets.append(None)
                pending = ("end", len(h.es_parents) - 1, ln)
                k += 2
                continue
            if up == "OFFSET":
                if not stack:
                    raise FormatError(path, ln, "OFFSET outside a JOINT or End Site block")
                if len(toks) < k + 4:
                    raise FormatError(path, ln, f"OFFSET needs 3 numbers on its line, found "
                                      f"{len(toks) - k - 1}")
                off = [_float(path, ln, toks[k + 1 + a], f"OFFSET {'xyz'[a]}") for a in range(3)]
                kind, idx, _ = stack[-1]
                store = h.offsets if kind == "joint" else h.es_offsets
                if store[idx] is not None:
                    raise FormatError(path, ln, "a second OFFSET in the same block")
                store[idx] = off
                k += 4
                continue
            if up == "CHANNELS":
                if not (stack and stack[-1][0] == "joint"):
                    raise FormatError(path, ln, "CHANNELS outside a JOINT block")
                if k + 1 >= len(toks):
                    raise FormatError(path, ln, "CHANNELS needs a count and channel names")
                try:
                    n = int(toks[k + 1])
                except ValueError:
                    raise FormatError(path, ln, f"expected a channel count after CHANNELS, "
                                      f"found {toks[k + 1]!r}") from None
                names = toks[k + 2:k + 2 + n]
                if n < 0 or len(names) != n or len(toks) > k + 2 + n:
                    raise FormatError(path, ln, f"CHANNELS says {n} channels but lists "
                                      f"{len(toks) - k - 2}")
                canon = []
                for c in names:
                    if c.lower() not in _CHANNEL_NAMES:
                        raise FormatError(path, ln, f"unknown channel {c!r}; expected "
                                          "Xposition..Zposition or Xrotation..Zrotation")
                    canon.append(_CHANNEL_NAMES[c.lower()])
                idx = stack[-1][1]
                if h.channels[idx]:
                    raise FormatError(path, ln, "a second CHANNELS line in the same joint")
                h.channels[idx] = tuple(canon)
                k += 2 + n
                continue
            if t == "}":
                if not stack:
                    raise FormatError(path, ln, "unexpected '}': no block is open (an extra "
                                      "closing brace?)")
                kind, idx, pl = stack.pop()
                if kind == "joint" and h.offsets[idx] is None:
                    raise FormatError(path, ln, f"joint {h.names[idx]!r} (line {pl}) has no "
                                      "OFFSET")
                if kind == "end" and h.es_offsets[idx] is None:
                    raise FormatError(path, ln, f"End Site (line {pl}) has no OFFSET")
                if not stack:
                    root_done = True
                k += 1
                continue
            if up == "MOTION":
                if stack:
                    kind, idx, pl = stack[-1]
                    what = f"joint {h.names[idx]!r}" if kind == "joint" else "End Site"
                    raise FormatError(path, ln, f"MOTION found but {len(stack)} block(s) are "
                                      f"still open: missing '}}' for {what} opened at line {pl}")
                if not root_done:
                    raise FormatError(path, ln, "MOTION before any ROOT joint")
                if len(toks) > k + 1:
                    raise FormatError(path, ln, "expected 'MOTION' alone on its line")
                return h, i
            if root_done:
                raise FormatError(path, ln, f"expected 'MOTION' after the ROOT block, "
                                  f"found {t!r}")
            raise FormatError(path, ln, f"unknown keyword {t!r}; expected one of JOINT, "
                              "End Site, OFFSET, CHANNELS, '{', '}'")
    if not seen_header:
        raise FormatError(path, 1, "empty file; expected 'HIERARCHY'")
    if pending is not None or stack:
        raise FormatError(path, len(lines), "file ends inside the HIERARCHY block (missing "
                          "'}' and the MOTION block)")
    raise FormatError(path, len(lines), "file ends after the HIERARCHY; expected 'MOTION'")


def _parse_header(path: Path, lines: list[str], start: int) -> tuple[int, float, int]:
    """``Frames:`` and ``Frame Time:`` after MOTION; returns (frames, frame_time, next index)."""
    vals = []
    i = start
    for pattern, what in ((_FRAMES_RE, "Frames: <count>"), (_FRAME_TIME_RE, "Frame Time: <s>")):
        while i < len(lines) and not lines[i].strip():
            i += 1
        if i >= len(lines):
            raise FormatError(path, len(lines), f"file ends after MOTION; expected '{what}'")
        m = pattern.match(lines[i])
        if not m or not m.group(1):
            raise FormatError(path, i + 1, f"expected '{what}', found {lines[i].strip()!r}")
        vals.append((m.group(1), i + 1))
        i += 1
    (ftok, fln), (ttok, tln) = vals
    try:
        frames = int(ftok)
    except ValueError:
        raise FormatError(path, fln, f"expected a whole number of frames, found {ftok!r}") \
            from None
    if frames < 0:
        raise FormatError(path, fln, f"Frames must be >= 0, found {frames}")
    try:
        ft = float(ttok)
    except ValueError:
        raise FormatError(path, tln, f"expected a frame time in seconds, found {ttok!r}") \
            from None
    if not (np.isfinite(ft) and ft > 0):
        raise FormatError(path, tln, f"Frame Time must be a positive number of seconds, "
                          f"found {ttok!r}")
    return frames, ft, i


def _parse_frames(path: Path, lines: list[str], start: int, frames: int, n_ch: int,
                  frames_line: int) -> np.ndarray:
    """The (F, C) channel values; every frame is one line (blank lines are skipped)."""
    idx = [i for i in range(start, len(lines)) if lines[i].strip()]
    if len(idx) < frames:
        last = idx[-1] + 1 if idx else start
        raise FormatError(path, last + 1, f"MOTION block is truncated: found {len(idx)} "
                          f"frames, expected {frames} (Frames: at line {frames_line})")
    if len(idx) > frames:
        raise FormatError(path, idx[frames] + 1, f"more frame lines than 'Frames: {frames}' "
                          f"(line {frames_line}) states")
    rows = [lines[i].split() for i in idx]
    counts = np.fromiter(map(len, rows), dtype=np.int64, count=len(rows))
    bad = np.nonzero(counts != n_ch)[0]
    if bad.size:
        b = int(bad[0])
        raise FormatError(path, idx[b] + 1, f"frame {b + 1} has {counts[b]} values, expected "
                          f"{n_ch} (one per channel)")
    if frames == 0:
        return np.zeros((0, n_ch))
    try:
        values = np.array(list(chain.from_iterable(rows)), dtype=np.float64)
    except ValueError:
        for b, row in enumerate(rows):
            for c, tok in enumerate(row):
                try:
                    float(tok)
                except ValueError:
                    raise FormatError(path, idx[b] + 1, f"value {c + 1} of frame {b + 1} is "
                                      f"{tok!r}; expected a number") from None
        raise
    values = values.reshape(frames, n_ch)
    bad_v = ~np.isfinite(values)
    if bad_v.any():
        b, c = (int(x[0]) for x in np.nonzero(bad_v))
        raise FormatError(path, idx[b] + 1, f"value {c + 1} of frame {b + 1} is "
                          f"{rows[b][c]!r}; expected a finite number")
    return values


def _compose_rotations(values: np.ndarray, h: _Hierarchy, col0: list[int]) -> np.ndarray:
    """Local quaternions (F, J, 4) from the rotation channels, vectorised over frames."""
    n_frames = values.shape[0]
    n_joints = len(h.names)
    out = rot.quat_identity((n_frames, n_joints))
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    for j, chans in enumerate(h.channels):
        cols = [col0[j] + c for c, name in enumerate(chans) if name.endswith("rotation")]
        axes = "".join(chans[c - col0[j]][0] for c in cols)
        if len(axes) == 3 and len(set(axes)) == 3:
            groups.setdefault(axes, ([], []))
            groups[axes][0].append(j)
            groups[axes][1].append(cols)
        elif axes:  # incomplete or repeated axes: compose what is there, in the listed order
            q = rot.quat_identity((n_frames,))
            for a, c in zip(axes, cols, strict=True):
                q = rot.quat_mul(q, rot.quat_about_axis("XYZ".index(a),
                                                        np.deg2rad(values[:, c])))
            out[:, j] = q
    for order, (joints, cols) in groups.items():
        ang = values[:, np.asarray(cols)]  # (F, Jg, 3)
        out[:, joints] = rot.euler_to_quat(ang, order, degrees=True)
    return out


def read_bvh(path: str | Path, unit: str | float = "cm",
             drop_tpose: str | bool | int = "auto") -> Motion:
    """Read a BVH file.

    Args:
        path: the .bvh file.
        unit: the file's length unit (a name from :data:`UNITS`) or metres per unit.
        drop_tpose: ``"auto"`` (or True) drops a detected synthetic T-pose lead
            (:func:`varimo.trainer.takes.detect_synthetic_lead`); False keeps every frame; an int
            drops exactly that many leading frames.

    Returns:
        A Motion with ``rotations`` (F, J, 4), ``root_translation`` (F, 3) in metres, y-up, and
        ``meta`` holding ``dropped_lead_frames``, ``file_frames``, ``frame_time``.
    """
    path = Path(path)
    source_unit, mpu = resolve_unit(unit)
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    lines = text.splitlines()
    if not any(s.strip() for s in lines):
        raise FormatError(path, 1, "empty file; expected 'HIERARCHY'")
    h, motion_i = _parse_hierarchy(path, lines)
    frames, frame_time, data_i = _parse_header(path, lines, motion_i + 1)
    widths = [len(c) for c in h.channels]
    col0 = list(np.cumsum([0] + widths[:-1]))
    values = _parse_frames(path, lines, data_i, frames, sum(widths), data_i - 1)

    offsets = np.asarray(h.offsets, dtype=float) * mpu
    root_translation = np.repeat(offsets[:1], frames, axis=0)
    varying: list[tuple[str, float]] = []
    for j, chans in enumerate(h.channels):
        for c, name in enumerate(chans):
            if not name.endswith("position"):
                continue
            a = "XYZ".index(name[0])
            track = values[:, col0[j] + c] * mpu
            if j == 0:
                root_translation[:, a] += track
            elif frames:
                offsets[j, a] = track[0]
                spread = float(np.ptp(track))
                varying.append((h.names[j], spread))
    skeleton = Skeleton(
        names=tuple(h.names), parents=np.asarray(h.parents), offsets=offsets,
        end_site_parents=np.asarray(h.es_parents, dtype=np.int64),
        end_site_offsets=np.asarray(h.es_offsets, dtype=float).reshape(-1, 3) * mpu,
        channels=tuple(h.channels), source_unit=source_unit, meters_per_unit=mpu, up_axis="Y")
    if varying:
        tol = 1e-6 * max(skeleton.height(), 1e-9)
        for name, spread in varying:
            if spread > tol:
                warnings.warn(f"{path}: position channels of joint {name!r} vary over time by "
                              f"{spread:.3g} m; varimo keeps one offset per joint and uses the "
                              "first frame's value", stacklevel=2)
    rotations = _compose_rotations(values, h, col0)
    motion = Motion(skeleton=skeleton, fps=snap_fps(frame_time),
                    root_translation=root_translation, rotations=rotations,
                    name=path.stem, source=str(path),
                    meta={"file_frames": frames, "frame_time": frame_time,
                          "dropped_lead_frames": 0})
    return drop_lead(motion, drop_tpose)
