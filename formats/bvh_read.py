"""BVH reader: one BVH file to a :class:`~varimo.runtime.skeleton.Motion` (metres, y-up), every
frame of the file.

What the reader accepts (each one covered by ``tests/formats/test_bvh_read.py``):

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
- frame rate: :func:`~varimo.formats.units.snap_fps` of the frame time (``.0083333`` -> 120.0).
- units: BVH states none; ``unit`` names the source unit (default ``"cm"``: the CMU hip height
  of 81-89 units), see :data:`~varimo.formats.units.UNITS`, or gives metres per unit as a number.
- a file with more than one ROOT is refused.
- limits (:mod:`varimo.formats.limits`): regular files of at most 256 MiB, at most 1 024 joints
  and depth 256, 1 to 10 000 000 frames (the ``Frames:`` count must match the frame lines), a
  ``Frame Time`` from 1e-4 s to 10 s; every value finite, also after scaling to metres; every
  joint and End Site ``OFFSET`` at most 1 000 m long and every root position (root ``OFFSET``
  plus position channels) within 100 km of the origin on each axis.

Every problem with the file is a :class:`~varimo.runtime.errors.FormatError` naming the file, the
1-based line and what was expected. The reader keeps every frame: dropping a synthetic T-pose
lead is the trainer's take policy (``varimo.trainer.takes``).

Letters: F frames, J joints, C channels.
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

from .bvh_hierarchy import Hierarchy, parse_hierarchy
from .limits import (
    MAX_FRAME_TIME,
    MAX_FRAMES,
    MAX_OFFSET_M,
    MAX_POSITION_M,
    MIN_FRAME_TIME,
    first_far,
    first_long,
    read_regular,
    short,
)
from .units import resolve_unit, snap_fps

__all__ = ["read_bvh"]

_FRAMES_RE = re.compile(r"^\s*frames\s*:\s*(\S*)\s*$", re.IGNORECASE)
_FRAME_TIME_RE = re.compile(r"^\s*frame\s+time\s*:\s*(\S*)\s*$", re.IGNORECASE)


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
        raise FormatError(path, fln, f"expected a whole number of frames, found "
                          f"{short(ftok)}") from None
    # a Motion needs a frame (varimo info indexes frame 0); the upper bound is checked before
    # the frame lines are gathered, so a huge count cannot make the reader allocate for it
    if not 1 <= frames <= MAX_FRAMES:
        raise FormatError(path, fln, f"Frames must be from 1 to {MAX_FRAMES}, found "
                          f"{short(ftok)}")
    try:
        ft = float(ttok)
    except ValueError:
        raise FormatError(path, tln, f"expected a frame time in seconds, found "
                          f"{short(ttok)}") from None
    # nan fails both comparisons; denormals, 0 and inf are outside the range, so 1 / ft and
    # snap_fps stay finite
    if not MIN_FRAME_TIME <= ft <= MAX_FRAME_TIME:
        raise FormatError(path, tln, f"Frame Time must be from {MIN_FRAME_TIME:g} to "
                          f"{MAX_FRAME_TIME:g} s ({1 / MAX_FRAME_TIME:g} to "
                          f"{1 / MIN_FRAME_TIME:g} fps), found {short(ttok)}")
    return frames, ft, i


def _frame_rows(path: Path, lines: list[str], start: int, frames: int, n_ch: int,
                frames_line: int) -> tuple[list[int], list[list[str]]]:
    """Line indices and tokens of the frame lines, checked for count and width."""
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
    return idx, rows


def _parse_frames(path: Path, lines: list[str], start: int, frames: int, n_ch: int,
                  frames_line: int) -> tuple[list[int], np.ndarray]:
    """The 0-based line index of every frame and the (F, C) channel values; every frame is one
    line (blank lines are skipped)."""
    idx, rows = _frame_rows(path, lines, start, frames, n_ch, frames_line)
    try:
        values = np.array(list(chain.from_iterable(rows)), dtype=np.float64)
    except ValueError:
        # the fast path failed: find the first token that is not a number, for the message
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
    return idx, values


def _compose_rotations(values: np.ndarray, h: Hierarchy, col0: list[int]) -> np.ndarray:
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


def _positions(values: np.ndarray, h: Hierarchy, col0: list[int], mpu: float
               ) -> tuple[np.ndarray, np.ndarray, list[tuple[str, float]]]:
    """Joint offsets (J, 3) and root translation (F, 3) in metres from OFFSETs and position
    channels, and (joint, spread in metres) of every non-root joint with position channels."""
    frames = values.shape[0]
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
    return offsets, root_translation, varying


def _check_sizes(path: Path, h: Hierarchy, offsets: np.ndarray, es_offsets: np.ndarray,
                 root_translation: np.ndarray, frame_lines: list[int]) -> None:
    """Refuse bones longer than ``MAX_OFFSET_M`` and root positions beyond ``MAX_POSITION_M``
    (metres): finite but huge values (``OFFSET 1e300 0 0``) overflow forward kinematics and
    exports downstream. The root's own OFFSET is a position, checked with the root track."""
    bad = first_long(offsets[1:])
    if bad is not None:
        j = bad[0] + 1
        raise FormatError(path, h.offset_lines[j], f"joint {h.names[j]!r}: OFFSET is "
                          f"{bad[1]:g} m long; expected a bone of at most {MAX_OFFSET_M:g} m")
    bad = first_long(es_offsets)
    if bad is not None:
        raise FormatError(path, h.es_offset_lines[bad[0]], f"End Site OFFSET is {bad[1]:g} m "
                          f"long; expected at most {MAX_OFFSET_M:g} m")
    bad = first_far(root_translation)
    if bad is not None:
        raise FormatError(path, frame_lines[bad[0]] + 1, f"root position of frame {bad[0] + 1} "
                          f"(OFFSET plus position channels) is {bad[1]:g} m from the origin; "
                          f"expected at most {MAX_POSITION_M:g} m on each axis")


def _read_lines(path: Path) -> list[str]:
    """The file's lines: UTF-8, else Latin-1 (exporters write either); regular files up to
    :data:`~varimo.formats.limits.MAX_FILE_BYTES` only."""
    raw = read_regular(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return text.splitlines()


def read_bvh(path: str | Path, unit: str | float = "cm") -> Motion:
    """Read a BVH file, every frame of it.

    Args:
        path: the .bvh file.
        unit: the file's length unit (a name from :data:`~varimo.formats.units.UNITS`) or
            metres per unit.

    Returns:
        A Motion with ``rotations`` (F, J, 4), ``root_translation`` (F, 3) in metres, y-up, and
        ``meta`` holding ``file_frames`` and ``frame_time``.
    """
    path = Path(path)
    source_unit, mpu = resolve_unit(unit)
    lines = _read_lines(path)
    if not any(s.strip() for s in lines):
        raise FormatError(path, 1, "empty file; expected 'HIERARCHY'")
    h, motion_i = parse_hierarchy(path, lines)
    frames, frame_time, data_i = _parse_header(path, lines, motion_i + 1)
    widths = [len(c) for c in h.channels]
    col0 = list(np.cumsum([0] + widths[:-1]))
    frame_lines, values = _parse_frames(path, lines, data_i, frames, sum(widths), data_i - 1)
    offsets, root_translation, varying = _positions(values, h, col0, mpu)
    es_offsets = np.asarray(h.es_offsets, dtype=float).reshape(-1, 3) * mpu
    # finite numbers can still overflow when scaled or when a root position channel is added
    # to the root OFFSET (1e308 + 1e308)
    for what, arr in (("joint OFFSETs", offsets), ("End Site OFFSETs", es_offsets),
                      ("root positions (OFFSET + position channels)", root_translation)):
        if not np.isfinite(arr).all():
            raise FormatError(path, h.lines[0], f"{what} overflow to infinity in metres; "
                              "expected finite lengths")
    _check_sizes(path, h, offsets, es_offsets, root_translation, frame_lines)
    skeleton = Skeleton(
        names=tuple(h.names), parents=np.asarray(h.parents), offsets=offsets,
        end_site_parents=np.asarray(h.es_parents, dtype=np.int64),
        end_site_offsets=es_offsets,
        channels=tuple(h.channels), source_unit=source_unit, meters_per_unit=mpu, up_axis="Y")
    if varying:
        tol = 1e-6 * max(skeleton.height(), 1e-9)
        for name, spread in varying:
            if spread > tol:
                warnings.warn(f"{path}: position channels of joint {name!r} vary over time by "
                              f"{spread:.3g} m; varimo keeps one offset per joint and uses the "
                              "first frame's value", stacklevel=2)
    rotations = _compose_rotations(values, h, col0)
    return Motion(skeleton=skeleton, fps=snap_fps(frame_time),
                  root_translation=root_translation, rotations=rotations,
                  name=path.stem, source=str(path),
                  meta={"file_frames": frames, "frame_time": frame_time})
