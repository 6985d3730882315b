"""Limits the readers enforce on hostile or broken input, and the one way they open a file.

A motion file is user input: it may be a FIFO, a link to ``/dev/zero``, gigabytes long, a
10 000-level joint chain or a header that asks for a billion frames. Each limit below is checked
before the memory it guards is allocated, and a file past one is refused with a
:class:`~varimo.runtime.errors.FormatError` naming the file (and the line, when there is one)
and the limit. The limits are far above any real capture (CMU and HDM05 takes: 31 joints, depth
under 12, under 50 MB, 120 fps):

- :data:`MAX_FILE_BYTES`: 256 MiB per file; only regular files are read (after links resolve),
  so a FIFO or a device is refused at once instead of blocking or reading forever.
- :data:`MAX_JOINTS` 1 024 joints and :data:`MAX_DEPTH` depth 256 (the root is depth 0): the
  hierarchy code downstream (partitions, forward kinematics) walks ancestor chains.
- :data:`MAX_FRAMES` 10 000 000 frames (a BVH ``Frames:`` count above it is refused before any
  frame is read).
- :data:`MIN_FRAME_TIME` .. :data:`MAX_FRAME_TIME`: a BVH ``Frame Time`` from 1e-4 s to 10 s
  (10 000 fps down to 0.1 fps).
- :data:`MAX_FRAME_NUMBER_DIGITS`: an AMC frame number has at most 9 ASCII digits.
- :data:`MAX_OFFSET_M`: a bone is at most 1 000 m long: an ASF bone (direction times length),
  a BVH joint's or End Site's ``OFFSET`` (in metres, after the unit).
- :data:`MAX_POSITION_M`: a root position (BVH root ``OFFSET`` plus its position channels, AMC
  root ``TX TY TZ`` plus the ASF root position) is within 100 km of the origin on every axis.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np

from varimo.runtime.errors import FormatError

__all__ = ["MAX_DEPTH", "MAX_FILE_BYTES", "MAX_FRAMES", "MAX_FRAME_NUMBER_DIGITS",
           "MAX_FRAME_TIME", "MAX_JOINTS", "MAX_OFFSET_M", "MAX_POSITION_M", "MIN_FRAME_TIME",
           "BoneRecord", "check_bones", "first_far", "first_long", "read_regular", "short"]

MAX_FILE_BYTES = 256 * 1024 * 1024
MAX_JOINTS = 1024
MAX_DEPTH = 256
MAX_FRAMES = 10_000_000
MIN_FRAME_TIME = 1e-4
MAX_FRAME_TIME = 10.0
MAX_FRAME_NUMBER_DIGITS = 9
MAX_OFFSET_M = 1000.0
#: capture volumes are tens of metres and a long open-world track a few km; at 1e5 m float64
#: still resolves 1e-11 m, and squared distances (1e10) stay far from overflow
MAX_POSITION_M = 1e5


def read_regular(path: Path, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of ``path`` if it is a regular file (links followed) of at most ``limit`` bytes.

    The file is opened non-blocking and checked with ``fstat`` on the open descriptor, so a FIFO
    neither blocks the open nor can be swapped in between a check and the read; at most
    ``limit + 1`` bytes are read, so a file that grows while read is refused too. A missing file
    raises FileNotFoundError as before.
    """
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    try:
        # fstat before fdopen: fdopen itself refuses a directory with IsADirectoryError
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FormatError(path, None, "not a regular file (a FIFO, device or directory); "
                              "motion files are read from regular files only")
        if st.st_size > limit:
            raise FormatError(path, None, f"file is {st.st_size} bytes; the limit is {limit} "
                              f"bytes ({limit // (1024 * 1024)} MiB)")
    except BaseException:
        os.close(fd)
        raise
    with os.fdopen(fd, "rb") as fh:
        data = fh.read(limit + 1)
    if len(data) > limit:
        raise FormatError(path, None, f"file grew past the limit of {limit} bytes while read")
    return data


def short(token: str, keep: int = 40) -> str:
    """``repr(token)``, cut to about ``keep`` characters: a message quoting a hostile token (a
    5 001-digit number) stays one readable line."""
    if len(token) <= keep:
        return repr(token)
    return f"{token[:keep]!r}... ({len(token)} characters)"


#: one ASF bone for :func:`check_bones`: (name, parent name, line, direction (3,), length)
BoneRecord = tuple[str, str, int, np.ndarray, float]


def check_bones(path: Path, mpu: float, bones: list[BoneRecord]) -> None:
    """Refuse an ASF skeleton past the limits: more than :data:`MAX_JOINTS` joints (the bones
    and the root), deeper than :data:`MAX_DEPTH`, or a bone whose ``direction * length`` in
    metres (``mpu`` metres per file unit) is not finite or longer than :data:`MAX_OFFSET_M`
    (``direction 1e308 1e308 0`` gives inf offsets and a nan rest height downstream).
    ``bones`` are in depth-first order, parents before children."""
    if len(bones) + 1 > MAX_JOINTS:
        raise FormatError(path, bones[MAX_JOINTS - 1][2], f"more than {MAX_JOINTS} joints "
                          f"(root and bones); varimo reads at most {MAX_JOINTS}")
    depth = {"root": 0}
    for name, parent, line, direction, length in bones:
        depth[name] = depth[parent] + 1
        if depth[name] > MAX_DEPTH:
            raise FormatError(path, line, f"bone {name!r} is at depth {depth[name]}; varimo "
                              f"reads skeletons at most {MAX_DEPTH} joints deep")
        with np.errstate(over="ignore", invalid="ignore"):
            size = float(np.linalg.norm(np.asarray(direction) * (length * mpu)))
        if not size <= MAX_OFFSET_M:  # also refuses nan
            raise FormatError(path, line, f"bone {name!r}: direction * length is {size:g} m; "
                              f"expected a finite bone of at most {MAX_OFFSET_M:g} m")


def first_long(vectors: np.ndarray, limit: float = MAX_OFFSET_M) -> tuple[int, float] | None:
    """(row, length in metres) of the first row of ``vectors`` (n, 3) longer than ``limit``
    (or not finite), or None when every row is within it."""
    v = np.asarray(vectors, dtype=float).reshape(-1, 3)
    # scaled by the largest component first, so 1e300 is reported as itself, not as inf
    big = np.abs(v).max(axis=-1, initial=0.0)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        size = big * np.linalg.norm(v / np.where(big > 0, big, 1.0)[:, None], axis=-1)
    bad = np.nonzero(~(size <= limit))[0]  # ~(<=) also catches nan
    return None if bad.size == 0 else (int(bad[0]), float(size[bad[0]]))


def first_far(positions: np.ndarray, limit: float = MAX_POSITION_M
              ) -> tuple[int, float] | None:
    """(row, largest absolute coordinate) of the first row of ``positions`` (F, 3) with a
    coordinate beyond +-``limit`` metres (or not finite), or None."""
    big = np.abs(np.asarray(positions, dtype=float)).max(axis=-1, initial=0.0)
    bad = np.nonzero(~(big <= limit))[0]
    return None if bad.size == 0 else (int(bad[0]), float(big[bad[0]]))
