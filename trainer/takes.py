"""Loading takes: one file or a set of files on one skeleton, and synthetic-lead detection.

The take policies live here, on top of the file readers of :mod:`varimo.formats` (which keep
every frame):

- :func:`load_take` reads a ``.bvh`` or ``.amc`` file into a Motion (metres, y-up) and drops a
  synthetic lead (:func:`drop_lead`).
- :func:`load_takes` reads files and folders and checks that every take shares one skeleton and
  one frame rate (:class:`~varimo.runtime.errors.SkeletonMismatchError` names the file that
  differs and how).
- :func:`detect_synthetic_lead` finds the synthetic T-pose frame(s) and the fast blend out of them
  that Daz-style BVH conversions put at the start of a take; :func:`describe_takes` reports what
  was dropped from each take.

Letters: F frames, J joints.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path

import numpy as np

from varimo.formats import read_amc, read_bvh
from varimo.runtime.errors import SkeletonMismatchError
from varimo.runtime.kinematics import forward_kinematics
from varimo.runtime.skeleton import Motion

log = logging.getLogger(__name__)

#: File extensions :func:`load_take` reads.
TAKE_EXTENSIONS = (".bvh", ".amc")

#: Default offset tolerance (metres) for "the same skeleton": 0.1 mm. Offsets printed with 6
#: significant digits in centimetres are off by at most 5e-7 m, while two different people's
#: bones differ by millimetres to centimetres, so 1e-4 m separates the two cases with margin.
OFFSET_TOL = 1e-4


def detect_synthetic_lead(motion: Motion, *, rest_tol_deg: float = 15.0,
                          jump_factor: float = 4.0, blend_factor: float = 2.5,
                          teleport: float = 0.25, window_s: float = 0.1) -> int:
    """Number of synthetic leading frames (0 when the take does not start with a T-pose).

    Daz-style BVH conversions add a rest-pose frame 1, sometimes more synthetic frames after it
    (``07_12``: two, ``09_10``: five, with the root far from the take's own track and a jump
    back to it), followed by a fast blend into the captured motion. The rule, measured on FK
    joint positions ``p (F, J, 3)`` with per-frame displacements ``d[t, j] = |p[t+1, j] - p[t, j]|``
    and the take's typical speed ``s = median_t(median_j d[t, j])`` (the median over joints
    ignores a few glitchy finger or eye joints):

    1. frame 0 is near the rest pose: every non-root joint rotation within ``rest_tol_deg`` of
       the identity (the Daz T-pose frame has up to 10.3 degrees on finger joints);
    2. frame 0 is an outlier: ``max_j d[0, j] > jump_factor * s``;
    3. synthetic frames: the lead runs at least to the last "teleport" within the first
       ``window_s`` seconds, a frame whose median joint moves more than ``teleport`` times the
       skeleton height in one frame (no body does that; it is the root jumping back to the
       take's own track);
    4. blend: from there the lead extends while ``median_j d[t, j] > blend_factor * s``
       (the blend moves joints 10-30 cm per frame against a typical 1-3 cm).

    The speed thresholds of 2 and 4 are at least 0.5 % of the skeleton height per 1/120 s, so a
    standing-still take does not turn ordinary small moves into a blend. On the CMU Daz takes
    this drops 5 frames of the 07 walks, 4 of most 09 runs, 5 of the 13 jumps, 4 of 07_12 and 8
    of 09_10; it never triggers on the 3dsMax takes (their frame 0 is not a rest pose).

    Returns the number of frames to drop from the start (``0 <= n < F``).
    """
    n_frames = motion.n_frames
    if n_frames < 3:
        return 0
    q0 = motion.rotations[0, 1:]
    w = np.clip(np.abs(q0[:, 0]) / np.maximum(np.linalg.norm(q0, axis=-1), 1e-12), 0.0, 1.0)
    if q0.size and np.degrees(2.0 * np.arccos(w)).max() > rest_tol_deg:
        return 0
    pos, _ = forward_kinematics(motion.skeleton, motion.rotations, motion.root_translation)
    d = np.linalg.norm(np.diff(pos, axis=0), axis=-1)  # (F-1, J)
    d_med = np.median(d, axis=-1)
    s = float(np.median(d_med))
    height = motion.skeleton.height()
    floor = 0.005 * height * 120.0 / motion.fps
    if d[0].max() <= jump_factor * max(s, floor):
        return 0
    window = int(min(n_frames - 2, max(2, round(window_s * motion.fps))))
    jumps = np.nonzero(d_med[:window] > teleport * height)[0]
    n = int(jumps.max()) + 1 if jumps.size else 1
    thr = max(blend_factor * s, floor)
    while n < n_frames - 2 and d_med[n] > thr:
        n += 1
    return n


def drop_lead(motion: Motion, drop_tpose: str | bool | int = "auto") -> Motion:
    """``motion`` without its synthetic lead: ``"auto"``/True detects it
    (:func:`detect_synthetic_lead`), False keeps every frame, an int drops that many frames.
    The count is added to ``meta["dropped_lead_frames"]``."""
    if isinstance(drop_tpose, bool) or drop_tpose is None:
        n = detect_synthetic_lead(motion) if drop_tpose else 0
    elif isinstance(drop_tpose, str):
        if drop_tpose != "auto":
            raise ValueError(f"drop_tpose must be 'auto', True, False or a frame count; "
                             f"got {drop_tpose!r}")
        n = detect_synthetic_lead(motion)
    elif isinstance(drop_tpose, (int, np.integer)) and 0 <= drop_tpose <= motion.n_frames:
        n = int(drop_tpose)
    else:
        raise ValueError(f"drop_tpose must be 'auto', True, False or a frame count in "
                         f"[0, {motion.n_frames}]; got {drop_tpose!r}")
    before = int(motion.meta.get("dropped_lead_frames", 0))
    if n == 0:
        return replace(motion, meta={**motion.meta, "dropped_lead_frames": before})
    return replace(motion.slice(n), meta={**motion.meta, "dropped_lead_frames": before + n})


def load_take(path: str | Path, *, asf: str | Path | None = None, fps: float | None = None,
              unit: str | float = "cm", drop_tpose: str | bool | int = "auto") -> Motion:
    """Read one take, dispatching on the extension.

    Args:
        path: a ``.bvh`` or ``.amc`` file.
        asf: the skeleton file for ``.amc`` takes (passed to ``read_amc``).
        fps: frame rate. AMC files do not state one; for BVH it overrides the file's Frame Time.
        unit: BVH length unit (see ``varimo.formats.UNITS``); AMC units come from the ASF.
        drop_tpose: ``"auto"`` drops a detected synthetic lead (:func:`detect_synthetic_lead`),
            False keeps every frame, an int drops that many frames. The count is
            ``motion.meta["dropped_lead_frames"]``.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".bvh":
        # the lead is detected at the file's own rate; an fps given overrides it afterwards
        motion = drop_lead(read_bvh(path, unit=unit), drop_tpose)
        if fps is not None:
            motion = _with_fps(motion, fps)
        return motion
    if ext == ".amc":
        return drop_lead(read_amc(path, asf=asf, fps=fps), drop_tpose)
    raise ValueError(f"{path}: unknown take format {path.suffix!r}; expected one of "
                     f"{', '.join(TAKE_EXTENSIONS)}")


def _with_fps(motion: Motion, fps: float) -> Motion:
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number; got {fps}")
    return replace(motion, fps=fps)


def expand_take_paths(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    """Files as given, folders replaced by their ``.bvh`` / ``.amc`` files (sorted by name)."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(f for f in p.iterdir()
                           if f.is_file() and f.suffix.lower() in TAKE_EXTENSIONS)
            if not found:
                raise FileNotFoundError(f"{p}: folder holds no {' or '.join(TAKE_EXTENSIONS)} "
                                        "takes")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise FileNotFoundError(f"{p}: no such take file or folder")
    if not out:
        raise ValueError("no takes given")
    return out


def load_takes(paths: str | Path | Iterable[str | Path], *, asf: str | Path | None = None,
               fps: float | None = None, unit: str | float = "cm",
               drop_tpose: str | bool | int = "auto",
               offset_tol: float = OFFSET_TOL) -> list[Motion]:
    """Read a set of takes that must share one skeleton and one frame rate.

    Args:
        paths: files and/or folders (a folder stands for its .bvh/.amc files, sorted).
        asf, fps, unit, drop_tpose: as for :func:`load_take`, applied to every take.
        offset_tol: metres two takes' joint offsets may differ by (see :data:`OFFSET_TOL`).

    Returns:
        The Motions in input order; each ``meta["dropped_lead_frames"]`` says how many synthetic
        lead frames were dropped (:func:`describe_takes` formats that for people).

    Raises:
        SkeletonMismatchError: naming the first file whose skeleton or frame rate differs from
            the first take's, and how.
    """
    files = expand_take_paths(paths)
    motions: list[Motion] = []
    for f in files:
        m = load_take(f, asf=asf, fps=fps, unit=unit, drop_tpose=drop_tpose)
        if motions:
            ref, ref_file = motions[0], files[0]
            why = ref.skeleton.same_as(m.skeleton, tol=offset_tol)
            if why is not None:
                raise SkeletonMismatchError(
                    f"{f}: its skeleton differs from that of {ref_file} ({why}); all takes of "
                    "one training set must share one skeleton")
            if abs(m.fps - ref.fps) > 1e-6 * ref.fps:
                raise SkeletonMismatchError(
                    f"{f}: frame rate {m.fps:g} fps differs from {ref.fps:g} fps of {ref_file}; "
                    "resample the takes to one rate first")
        n = int(m.meta.get("dropped_lead_frames", 0))
        if n:
            log.info("%s: dropped %d synthetic lead frame(s)", f, n)
        motions.append(m)
    return motions


def describe_takes(motions: Iterable[Motion]) -> str:
    """One line per take: name, frames kept, frame rate and dropped synthetic lead frames."""
    lines = []
    for m in motions:
        n = int(m.meta.get("dropped_lead_frames", 0))
        lead = f", dropped {n} synthetic lead frame(s)" if n else ""
        lines.append(f"{m.name}: {m.n_frames} frames at {m.fps:g} fps{lead}")
    return "\n".join(lines)
