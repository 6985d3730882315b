"""What the crowd-capable writers (USD, glTF) share about their input: one Motion or many,
which of them share a skeleton (so the file stores that skeleton and its body mesh once), and
when each agent of a crowd whose agents come and go appears (``lifetimes``)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from varimo.runtime.skeleton import Motion


def as_motion_list(motion_or_motions: Motion | Sequence[Motion]) -> list[Motion]:
    """A non-empty list of Motions with at least one frame each (clear errors otherwise)."""
    motions = [motion_or_motions] if isinstance(motion_or_motions, Motion) else list(
        motion_or_motions)
    if not motions:
        raise ValueError("nothing to write: no motions given")
    for m in motions:
        if not isinstance(m, Motion):
            raise TypeError(f"expected Motion objects, got {type(m).__name__}")
        if m.n_frames < 1:
            raise ValueError(f"motion {m.name!r} has no frames")
    return motions


def skeleton_groups(motions: list[Motion]) -> list[int]:
    """For each motion, the index of the first motion with the same skeleton."""
    group: list[int] = []
    for i, m in enumerate(motions):
        for k in sorted(set(group)):
            if motions[k].skeleton.same_as(m.skeleton, tol=1e-9) is None:
                group.append(k)
                break
        else:
            group.append(i)
    return group


def lifetimes(motions: list[Motion], first_frames=None) -> np.ndarray:
    """(N,) int first frame of each motion on a crowd's shared timeline (zeros for None),
    checked: one whole number >= 0 per motion."""
    if first_frames is None:
        return np.zeros(len(motions), dtype=np.int64)
    f = np.asarray(first_frames)
    if f.shape != (len(motions),):
        raise ValueError(f"first_frames must have one entry per motion ({len(motions)},); "
                         f"got shape {f.shape}")
    if f.dtype.kind not in "iu" and not (f.dtype.kind == "f" and np.all(np.isfinite(f))
                                         and np.all(f == np.round(f))):
        raise ValueError(f"first_frames must be whole frame numbers; got {first_frames!r}")
    if np.any(f < 0):
        raise ValueError(f"first_frames must be >= 0; got {f.min()}")
    return f.astype(np.int64)
