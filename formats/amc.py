"""Acclaim AMC motion reader: CMU and HDM05 takes on their ASF skeleton as a varimo Motion.

The values' meaning (units, rotation orders, bone frames ``C R C^-1``) is the ASF's; see
:mod:`varimo.formats.asf`. An AMC ``:DEGREES``/``:RADIANS`` header overrides the ASF's angle
unit for the AMC's values.

Frame rate: ``fps`` when given, else an HDM05-style suffix ``<take>_<fps>`` (the last of two
trailing ``_<digits>`` groups, ``HDM_bd_hop..._001_120`` -> 120; CMU's ``07_01`` has one such
group and is not read as a rate), else 120 (CMU AMC files state no rate).

Skeleton discovery (:func:`find_asf`): see its docstring.

Letters: F frames, J joints, D values per frame.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from varimo.runtime import rotations as rot
from varimo.runtime.errors import FormatError, VarimoError
from varimo.runtime.skeleton import Motion, Skeleton

from .asf import AXIS_INDEX, AsfSkeleton, ordered_quat, parse_asf, read_lines
from .limits import MAX_FRAME_NUMBER_DIGITS, MAX_POSITION_M, first_far

__all__ = ["DEFAULT_FPS", "find_asf", "fps_from_name", "read_amc"]

DEFAULT_FPS = 120.0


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


class _Frames:
    """The frames of one AMC file as they are read: values (D,) and the line of every value
    per frame, and which bone lines the current frame has had."""

    def __init__(self, path: Path, asf: AsfSkeleton) -> None:
        self.path, self.asf = path, asf
        self.cols, self.d = _layout(asf)
        self.required = [n for n, (_, k) in self.cols.items() if k > 0]
        self.rows: list[np.ndarray] = []
        self.where: list[np.ndarray] = []  # line number of every value, to report NaNs
        self.present: dict[str, int] = {}
        self.frame_no: int | None = None
        self.frame_line = 0
        self.first = 0

    def close_frame(self, at: int) -> None:
        """Check the current frame is complete (``at``: the line after it, 0 at the end)."""
        missing = [n for n in self.required if n not in self.present]
        if missing:
            raise FormatError(self.path, self.frame_line, f"frame {self.frame_no} is truncated: "
                              f"expected lines for {missing} before line {at}" if at else
                              f"frame {self.frame_no} is truncated at the end of the file: "
                              f"expected lines for {missing}")

    def frame_number(self, ln: int, n: int) -> None:
        if self.frame_no is not None:
            self.close_frame(ln)
            if n <= self.frame_no:
                raise FormatError(self.path, ln, f"frame numbers must increase: frame {n} "
                                  f"after frame {self.frame_no}")
            if n != self.frame_no + 1:
                raise FormatError(self.path, ln, f"expected frame {self.frame_no + 1} after "
                                  f"frame {self.frame_no}, got {n} (missing frames)")
        if self.frame_no is None:
            self.first = n
        self.frame_no, self.frame_line = n, ln
        self.rows.append(np.zeros(self.d))
        self.where.append(np.zeros(self.d, dtype=np.int64))
        self.present = {}

    def bone_line(self, ln: int, toks: list[str]) -> None:
        head, path = toks[0], self.path
        if self.frame_no is None:
            raise FormatError(path, ln, f"expected a frame number before bone data, got {head!r}")
        if head not in self.cols:
            raise FormatError(path, ln, f"unknown bone {head!r} in frame {self.frame_no}: "
                              f"expected one of the ASF's bones ({self.asf.path})")
        if head in self.present:
            raise FormatError(path, ln, f"bone {head!r} appears twice in frame {self.frame_no} "
                              f"(first on line {self.present[head]})")
        s, k = self.cols[head]
        if len(toks) - 1 != k:
            raise FormatError(path, ln, f"bone {head!r} has {len(toks) - 1} values; expected "
                              f"{k} for its dof {'root order' if head == 'root' else 'list'}")
        try:
            self.rows[-1][s:s + k] = [float(t) for t in toks[1:]]
        except ValueError:
            raise FormatError(path, ln, f"bone {head!r}: expected {k} numbers, got "
                              f"{' '.join(toks[1:])!r}") from None
        self.where[-1][s:s + k] = ln
        self.present[head] = ln

    def values(self) -> np.ndarray:
        """The (F, D) values once the file has ended, checked finite."""
        if self.frame_no is None:
            raise FormatError(self.path, None, "expected at least one frame (a frame number "
                              "line followed by bone lines)")
        self.close_frame(0)
        values = np.stack(self.rows)
        bad = ~np.isfinite(values)
        if bad.any():
            f, c = np.argwhere(bad)[0]
            raise FormatError(self.path, int(np.stack(self.where)[f, c]), f"expected finite "
                              f"numbers, found {values[f, c]} in frame {f + 1} of the file")
        return values


def _parse_amc(path: Path, asf: AsfSkeleton
               ) -> tuple[np.ndarray, str | None, int, np.ndarray]:
    """AMC values (F, D) in the :func:`_layout` columns, the header's angle unit if any, the
    first frame number and the line of each value (F, D)."""
    frames = _Frames(path, asf)
    angle = None
    for ln, toks in read_lines(path):
        head = toks[0]
        if head.startswith(":"):
            if frames.rows:
                raise FormatError(path, ln, f"header {head} after the first frame")
            if head.upper() in (":DEGREES", ":RADIANS"):
                angle = "deg" if head.upper() == ":DEGREES" else "rad"
        elif len(toks) == 1 and head.isascii() and head.isdigit():
            # ASCII only: str.isdigit also accepts '²', which int() refuses; and a bounded
            # length, since int() refuses (or takes quadratic time on) thousands of digits
            if len(head) > MAX_FRAME_NUMBER_DIGITS:
                raise FormatError(path, ln, f"frame number has {len(head)} digits; expected at "
                                  f"most {MAX_FRAME_NUMBER_DIGITS}")
            frames.frame_number(ln, int(head))
        else:
            frames.bone_line(ln, toks)
    return frames.values(), angle, frames.first, np.stack(frames.where)


def _dof_quat(names: tuple[str, ...], angles: np.ndarray) -> np.ndarray:
    """(F, 4) rotation of dofs applied in listed order: ``R = R_dk ... R_d1`` (angles (F, k))."""
    q = rot.quat_about_axis(AXIS_INDEX[names[0][-1]], angles[:, 0])
    for i in range(1, len(names)):
        q = rot.quat_mul(rot.quat_about_axis(AXIS_INDEX[names[i][-1]], angles[:, i]), q)
    return q


def _to_radians(values: np.ndarray, asf: AsfSkeleton) -> np.ndarray:
    """A copy of the AMC values with every angle (bone dofs, root R*) in radians."""
    values = values.copy()
    cols, _ = _layout(asf)
    for name, (s, k) in cols.items():
        if name != "root":
            values[:, s:s + k] = np.deg2rad(values[:, s:s + k])
    for i, ch in enumerate(asf.root_order):
        if ch.startswith("R"):
            values[:, i] = np.deg2rad(values[:, i])
    return values


def _asf_of(path: Path, asf: str | Path | AsfSkeleton | None) -> AsfSkeleton:
    """The parsed skeleton ``read_amc`` was given (or found beside the take)."""
    if asf is None:
        asf = find_asf(path)
    if isinstance(asf, Skeleton):
        raise TypeError("read_amc needs the ASF path or parse_asf(...): a Skeleton lacks the "
                        "bones' axis frames and dof lists")
    if not isinstance(asf, AsfSkeleton):
        asf = parse_asf(asf)
    return asf


def read_amc(path: str | Path, asf: str | Path | AsfSkeleton | None = None,
             fps: float | None = None) -> Motion:
    """Read an AMC take as a :class:`Motion` (F frames, J = bones + 1 joints, metres, y-up).

    Args:
        path: the .amc file.
        asf: its skeleton (an ASF path or a parsed :class:`AsfSkeleton`); None finds it with
            :func:`find_asf`.
        fps: frame rate; None takes it from an HDM05 ``_<fps>`` name suffix, else 120.

    Raises FormatError (file, 1-based line, what was expected) for unknown bones, wrong value
    counts, non-finite values, truncated frames, non-consecutive frame numbers, frame numbers
    of more than 9 ASCII digits and root positions beyond
    :data:`~varimo.formats.limits.MAX_POSITION_M` (100 km) on an axis; files are read as
    :func:`~varimo.formats.asf.read_lines` says.
    """
    path = Path(path)
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number; got {fps}")
    asf = _asf_of(path, asf)
    named = fps_from_name(path)
    rate = float(fps) if fps is not None else (named or DEFAULT_FPS)
    fps_from = "argument" if fps is not None else ("file name" if named else "default")
    values, angle, first, where = _parse_amc(path, asf)
    if (angle or asf.angle_unit) == "deg":
        values = _to_radians(values, asf)
    f = values.shape[0]
    skel = asf.skeleton
    # root: translation by name; rotation about x, y, z applied in the root's axis order
    rv = {ch: values[:, i] for i, ch in enumerate(asf.root_order)}
    zero = np.zeros(f)
    trans = np.stack([rv.get(c, zero) for c in ("TX", "TY", "TZ")], axis=-1)
    root_angles = np.stack([rv.get(c, zero) for c in ("RX", "RY", "RZ")], axis=-1)
    motion_q = [ordered_quat(root_angles, asf.root_axis)]
    s = len(asf.root_order)
    for b in asf.bones:
        k = len(b.dof)
        motion_q.append(_dof_quat(b.dof, values[:, s:s + k]) if k else rot.quat_identity((f,)))
        s += k
    c = asf.axis_quats  # (J, 4)
    m = np.stack(motion_q, axis=1)  # (F, J, 4)
    rotations = rot.quat_mul(rot.quat_mul(c, m), rot.quat_conj(c))  # C R C^-1 per joint
    with np.errstate(over="ignore"):  # finite values can still overflow when added
        root_translation = (asf.root_position + trans) * skel.meters_per_unit
    if not np.isfinite(root_translation).all():
        f_bad = int(np.nonzero(~np.isfinite(root_translation).all(axis=1))[0][0])
        raise FormatError(path, None, f"root translation of frame {f_bad + 1} overflows to "
                          "infinity in metres; expected finite TX TY TZ values")
    bad = first_far(root_translation)
    if bad is not None:  # finite but far: squared distances downstream overflow
        line = int(where[bad[0], 0]) if asf.root_order else None
        raise FormatError(path, line, f"root position of frame {bad[0] + 1} is "
                          f"{bad[1]:g} m from the origin; expected at most {MAX_POSITION_M:g} m "
                          "on each axis")
    meta = {"asf": asf.path, "fps_from": fps_from, "first_frame_number": first}
    return Motion(skel, rate, root_translation, rotations, name=path.stem, source=str(path),
                  meta=meta)
