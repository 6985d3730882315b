"""BVH writer: a :class:`~varimo.runtime.skeleton.Motion` to a BVH file.

Defaults restore the source file's layout: its unit (``Skeleton.meters_per_unit``) and its
channel order (``Skeleton.channels``). Rules for the channels of each joint:

- position channels come first, then rotation channels;
- the root always has ``Xposition Yposition Zposition`` (the source's order when it had all
  three); a non-root joint keeps position channels only if its source had them (their value is
  the joint's offset on every frame: varimo keeps no per-joint translation track);
- rotation channels are always a complete triple, so any rotation can be written: a source
  order of three distinct axes is kept; an incomplete one (fewer channels or a repeated axis)
  keeps its axes first and appends the missing axes in Z, X, Y order; a joint with no rotation
  channels (or a skeleton without channel records) gets ``Zrotation Xrotation Yrotation``.

Euler angles come from :func:`varimo.runtime.rotations.quat_to_euler` and are then made
continuous over time: each frame takes whichever of the two equivalent angle triples,
``(a, b, c)`` or ``(a + 180, 180 - b, c + 180)``, each shifted by multiples of 360 degrees, lies
closest to the previous frame, so that angles never jump by 360 (or flip branch near gimbal
lock). Writing then reading reproduces the skeleton and the joint positions to well within 1e-6
of the skeleton height (``tests/formats/test_bvh_write.py``).

Letters: F frames, J joints, C channels.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from varimo.runtime import rotations as rot
from varimo.runtime.atomic import replacing
from varimo.runtime.skeleton import Motion, Skeleton

from .units import resolve_unit

__all__ = ["continuous_euler", "resolve_channels", "write_bvh"]

_ROT = {a: f"{a}rotation" for a in "XYZ"}
_POS = {a: f"{a}position" for a in "XYZ"}
_VALID = set(_ROT.values()) | set(_POS.values())
_DEFAULT_ORDER = "ZXY"


def _complete(src: Sequence[str], is_root: bool) -> tuple[str, ...]:
    """The default channel list for a joint whose source channels were ``src``."""
    pos = [c for c in src if c.endswith("position")]
    if is_root and sorted(pos) != sorted(_POS.values()):
        pos = list(_POS.values())
    axes: list[str] = []
    for c in src:
        if c.endswith("rotation") and c[0] not in axes:
            axes.append(c[0])
    axes += [a for a in _DEFAULT_ORDER if a not in axes]
    return tuple(pos) + tuple(_ROT[a] for a in axes)


def _check(name: str, chans: Sequence[str], is_root: bool) -> tuple[str, ...]:
    chans = tuple(str(c) for c in chans)
    bad = [c for c in chans if c not in _VALID]
    if bad:
        raise ValueError(f"joint {name!r}: unknown channels {bad}; use Xposition..Zposition and "
                         "Xrotation..Zrotation")
    axes = [c[0] for c in chans if c.endswith("rotation")]
    if sorted(axes) != ["X", "Y", "Z"]:
        raise ValueError(f"joint {name!r}: rotation channels must be X, Y and Z once each in "
                         f"some order; got {list(chans)}")
    pos = [c for c in chans if c.endswith("position")]
    if len(set(pos)) != len(pos) or (is_root and len(pos) != 3):
        raise ValueError(f"joint {name!r}: position channels must be distinct"
                         + (" and the root needs all three" if is_root else ""))
    first_rot = next(i for i, c in enumerate(chans) if c.endswith("rotation"))
    if any(c.endswith("position") for c in chans[first_rot:]):
        raise ValueError(f"joint {name!r}: list position channels before rotation channels")
    return chans


def resolve_channels(skeleton: Skeleton,
                     channels: str | Sequence[Sequence[str]] | Mapping[str, Sequence[str]]
                     | None = None) -> tuple[tuple[str, ...], ...]:
    """Channel names per joint (J tuples) that :func:`write_bvh` will write.

    ``channels`` may be None (the source layout, completed as the module docstring says), a
    rotation order string such as ``"ZYX"`` for every joint (the root also gets positions), a
    sequence of J channel lists, or a mapping from joint name to channel list (others default).
    """
    n = skeleton.n_joints
    src = skeleton.channels if skeleton.channels else ((),) * n
    default = [_complete(src[j], j == 0) for j in range(n)]
    if channels is None:
        return tuple(default)
    if isinstance(channels, str):
        rot._check_order(channels)
        rots = tuple(_ROT[a] for a in channels.upper())
        out = [tuple(c for c in default[j] if c.endswith("position")) + rots for j in range(n)]
        return tuple(out)
    if isinstance(channels, Mapping):
        unknown = sorted(set(channels) - set(skeleton.names))
        if unknown:
            raise ValueError(f"channels name unknown joints {unknown}")
        out = list(default)
        for name, ch in channels.items():
            j = skeleton.index(name)
            out[j] = _check(name, ch, j == 0)
        return tuple(out)
    seq = list(channels)
    if len(seq) != n:
        raise ValueError(f"channels must list {n} joints, got {len(seq)}")
    return tuple(_check(skeleton.names[j], seq[j], j == 0) for j in range(n))


def continuous_euler(angles: np.ndarray, order: str) -> np.ndarray:
    """Make Euler angles ``(F, ..., 3)`` in degrees continuous over time (axis 0).

    Each frame picks, of the two angle triples of the same rotation, ``(a, b, c)`` and
    ``(a + 180, 180 - b, c + 180)``, each moved by whole turns to the previous frame, the one
    nearest the previous frame. The rotations are unchanged.
    """
    rot._check_order(order)
    a = np.array(angles, dtype=float)
    if a.shape[0] == 0:
        return a
    alt = np.stack([a[..., 0] + 180.0, 180.0 - a[..., 1], a[..., 2] + 180.0], axis=-1)
    out = np.empty_like(a)
    out[0] = a[0]
    for t in range(1, a.shape[0]):
        prev = out[t - 1]
        c1 = a[t] + 360.0 * np.round((prev - a[t]) / 360.0)
        c2 = alt[t] + 360.0 * np.round((prev - alt[t]) / 360.0)
        d1 = np.abs(c1 - prev).sum(-1, keepdims=True)
        d2 = np.abs(c2 - prev).sum(-1, keepdims=True)
        out[t] = np.where(d2 < d1 - 1e-9, c2, c1)
    return out


def _exact_length(x_m: float, mpu: float) -> str:
    """Fewest decimals (no exponent) whose value times ``mpu`` reads back as ``x_m`` metres."""
    x = x_m / mpu + 0.0
    for p in range(0, 18):
        s = np.format_float_positional(x, precision=p, unique=False, trim="-")
        if float(s) * mpu == x_m:
            return s
    return np.format_float_positional(x, unique=True, trim="-")


def _dfs_order(skeleton: Skeleton) -> list[int]:
    """Joints in the order BVH lists them: depth first, children in index order."""
    order: list[int] = []
    stack = [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(skeleton.children(j)))
    return order


def _decimals(mpu: float, precision: int | None) -> tuple[int, int]:
    """Decimal places ``(angles, lengths)``: see :func:`write_bvh`'s ``precision``."""
    if precision is None:
        return 6, int(min(12, max(3, math.ceil(math.log10(mpu / 1e-8) - 1e-9))))
    if (isinstance(precision, bool) or not isinstance(precision, int)
            or not 0 <= precision <= 15):
        raise ValueError(f"precision must be an int of decimal places in [0, 15]; "
                         f"got {precision!r}")
    return precision, precision


def _euler_by_joint(motion: Motion, chans: tuple[tuple[str, ...], ...]) -> dict[int, np.ndarray]:
    """Continuous Euler angles (F, 3) in degrees per joint, in its rotation channels' order;
    joints sharing an order are converted in one call."""
    by_order: dict[str, list[int]] = {}
    for j in range(motion.skeleton.n_joints):
        axes = "".join(c[0] for c in chans[j] if c.endswith("rotation"))
        by_order.setdefault(axes, []).append(j)
    euler: dict[int, np.ndarray] = {}
    for axes, joints in by_order.items():
        ang = rot.quat_to_euler(motion.rotations[:, joints], axes, degrees=True)
        ang = continuous_euler(ang, axes)
        for k, j in enumerate(joints):
            euler[j] = ang[:, k]
    return euler


def _frame_table(motion: Motion, chans: tuple[tuple[str, ...], ...], order: list[int],
                 mpu: float, ang_dec: int, len_dec: int) -> tuple[np.ndarray, str]:
    """The numeric channel values (F, C') and the line format of one frame: constant
    positions of non-root joints are literals in the format, the rest ``%`` fields."""
    skel = motion.skeleton
    root_u = (motion.root_translation - skel.offsets[0]) / mpu
    euler = _euler_by_joint(motion, chans)
    cols: list[np.ndarray] = []
    fmts: list[str] = []
    for j in order:
        axes = [c[0] for c in chans[j] if c.endswith("rotation")]
        for c in chans[j]:
            a = "XYZ".index(c[0])
            if c.endswith("position") and j == 0:
                v = root_u[:, a]
                fmts.append(f"%.{len_dec}f")
            elif c.endswith("position"):  # constant: the offset, written exactly
                literal = _exact_length(float(skel.offsets[j, a]), mpu)
                fmts.append(literal)
                continue
            else:
                v = euler[j][:, axes.index(c[0])]
                fmts.append(f"%.{ang_dec}f")
            cols.append(v)
    data = np.stack(cols, axis=-1) if cols else np.zeros((motion.n_frames, 0))
    return data + 0.0, " ".join(fmts)  # + 0.0: no "-0.0" from negative zeros


def _hierarchy_lines(skel: Skeleton, chans: tuple[tuple[str, ...], ...], mpu: float
                     ) -> list[str]:
    """The HIERARCHY block, two spaces of indent per level, offsets written exactly."""
    out: list[str] = ["HIERARCHY"]
    es_by_parent: dict[int, list[int]] = {}
    for e, p in enumerate(skel.end_site_parents):
        es_by_parent.setdefault(int(p), []).append(e)

    def vec(v_m: np.ndarray) -> str:
        return " ".join(_exact_length(float(x), mpu) for x in v_m)

    # an explicit stack, not recursion: a deep chain (a Motion built in code, 1 000 levels and
    # more) must not hit Python's recursion limit. A joint is pushed as "open" (its header and
    # children) and then "close" (its End Sites and brace), children above it in index order.
    stack: list[tuple[str, int, int]] = [("open", 0, 0)]
    while stack:
        what, j, depth = stack.pop()
        ind = "  " * depth
        if what == "close":
            for e in es_by_parent.get(j, []):
                out.append(f"{ind}  End Site")
                out.append(f"{ind}  {{")
                out.append(f"{ind}    OFFSET {vec(skel.end_site_offsets[e])}")
                out.append(f"{ind}  }}")
            out.append(f"{ind}}}")
            continue
        out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {skel.names[j]}")
        out.append(f"{ind}{{")
        out.append(f"{ind}  OFFSET {vec(skel.offsets[j])}")
        out.append(f"{ind}  CHANNELS {len(chans[j])} {' '.join(chans[j])}".rstrip())
        stack.append(("close", j, depth))
        stack.extend(("open", c, depth + 1) for c in reversed(skel.children(j)))
    return out


def write_bvh(motion: Motion, path: str | Path,
              channels: str | Sequence[Sequence[str]] | Mapping[str, Sequence[str]]
              | None = None,
              unit: str | float | None = None, precision: int | None = None) -> Path:
    """Write ``motion`` as a BVH file.

    Args:
        motion: F frames of a J-joint skeleton.
        path: the file to write.
        channels: see :func:`resolve_channels` (default: the source layout).
        unit: length unit of the file (a name such as ``"cm"`` or metres per unit); default the
            source skeleton's ``meters_per_unit``.
        precision: decimal places of every value. Default: 6 for angles (5e-7 degrees) and, for
            lengths, enough for 1e-8 m (6 in centimetres, 8 in metres).

    Returns:
        The path written.
    """
    path = Path(path)
    skel = motion.skeleton
    mpu = float(skel.meters_per_unit) if unit is None else resolve_unit(unit)[1]
    ang_dec, len_dec = _decimals(mpu, precision)
    chans = resolve_channels(skel, channels)
    data, row = _frame_table(motion, chans, _dfs_order(skel), mpu, ang_dec, len_dec)
    out = _hierarchy_lines(skel, chans, mpu)
    out += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {1.0 / motion.fps:.10g}"]
    with replacing(path) as tmp, open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(out) + "\n")
        for r in data:
            fh.write(row % tuple(r) + "\n")
    return path
