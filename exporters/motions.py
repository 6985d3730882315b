"""What the crowd-capable writers (USD, glTF) share about their input: one Motion or many, and
which of them share a skeleton (so the file stores that skeleton and its body mesh once)."""

from __future__ import annotations

from collections.abc import Sequence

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
