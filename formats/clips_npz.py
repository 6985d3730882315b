"""The clip file: a batch of sampled clips of one skeleton as one pickle-free ``.npz``.

For engines and pipelines that load baked variants in bulk (``varimo bake --format npz``)
rather than one BVH per clip. Members (every one a plain array, read with
``allow_pickle=False``):

- ``format`` () str ``"varimo.clips"``, ``version`` () int;
- ``fps`` (), ``first`` (): the library index of the first clip;
- ``root_translation`` (N, F, 3) metres, y-up; ``rotations`` (N, F, J, 4) local joint
  rotations as unit quaternions (w, x, y, z), the root's entry its world rotation;
- ``joint_names`` (J,) and ``parents`` (J,) of the skeleton (-1 for the root).

Letters: N clips, F frames, J joints.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from varimo.runtime.atomic import replacing
from varimo.runtime.errors import FormatError
from varimo.runtime.skeleton import Skeleton

__all__ = ["CLIPS_FORMAT", "CLIPS_VERSION", "Clips", "read_clips", "write_clips"]

CLIPS_FORMAT = "varimo.clips"
CLIPS_VERSION = 1


class Clips(NamedTuple):
    """A clip file's contents (see the module docstring for the shapes)."""

    fps: float
    first: int
    root_translation: np.ndarray
    rotations: np.ndarray
    joint_names: list[str]
    parents: np.ndarray


def write_clips(path: str | Path, skeleton: Skeleton, fps: float, root_translation: np.ndarray,
                rotations: np.ndarray, first: int = 0) -> Path:
    """Write clips (N, F, 3), (N, F, J, 4) of ``skeleton`` at ``fps`` to ``path`` atomically
    (``runtime.atomic``); ``first`` is the library index of clip 0."""
    path = Path(path)
    with replacing(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, format=np.array(CLIPS_FORMAT), version=np.array(CLIPS_VERSION),
                 fps=np.array(float(fps)), first=np.array(int(first)),
                 root_translation=np.asarray(root_translation, dtype=np.float64),
                 rotations=np.asarray(rotations, dtype=np.float64),
                 joint_names=np.array(list(skeleton.names)),
                 parents=np.asarray(skeleton.parents, dtype=np.int64))
    return path


def read_clips(path: str | Path) -> Clips:
    """Read a clip file; a file that is not one, or whose arrays disagree in shape, is a
    ``FormatError`` naming the file and what was expected."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            if "format" not in z.files or str(z["format"]) != CLIPS_FORMAT:
                raise FormatError(f"{path}: not a varimo clip file (no format "
                                  f"{CLIPS_FORMAT!r} member)")
            if int(z["version"]) > CLIPS_VERSION:
                raise FormatError(f"{path}: clip file version {int(z['version'])}; this "
                                  f"varimo reads up to {CLIPS_VERSION}")
            out = Clips(float(z["fps"]), int(z["first"]), z["root_translation"],
                        z["rotations"], [str(n) for n in z["joint_names"]], z["parents"])
    except (OSError, ValueError, KeyError) as exc:
        if isinstance(exc, FormatError):
            raise
        raise FormatError(f"{path}: not a readable clip file ({exc})") from exc
    n, f = out.root_translation.shape[:2]
    j = len(out.joint_names)
    if (out.root_translation.shape != (n, f, 3) or out.rotations.shape != (n, f, j, 4)
            or out.parents.shape != (j,)):
        raise FormatError(f"{path}: expected root_translation (N, F, 3), rotations "
                          f"(N, F, {j}, 4) and parents ({j},); got "
                          f"{out.root_translation.shape}, {out.rotations.shape}, "
                          f"{out.parents.shape}")
    return out
