"""Screening the takes before a fit: warnings for a take given twice and for AMC bone lengths
that do not fit the motion, and leaving out takes unlike the others (``dataset.split_odd``)."""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from varimo.runtime.errors import VarimoError
from varimo.runtime.kinematics import forward_kinematics
from varimo.runtime.partitions import Partitions
from varimo.runtime.skeleton import Motion

from .dataset import split_odd
from .options import TrainOptions

__all__ = ["SKELETON_FIT", "check_finite", "leave_out_odd", "warn_duplicates",
           "warn_skeleton_fit"]


def check_finite(motions: Sequence[Motion]) -> None:
    """Refuse a take with a NaN or infinite value (the readers refuse them in files; takes
    built in code reach the trainer directly), naming the take, joint and frame: one such
    value would spread through every fit it enters."""
    for m in motions:
        for what, a in (("root translation", m.root_translation), ("rotations", m.rotations)):
            bad = ~np.isfinite(np.asarray(a, dtype=float))
            if bad.any():
                where = np.argwhere(bad)[0]
                joint = "" if what != "rotations" else f" of joint {m.skeleton.names[where[1]]}"
                raise VarimoError(f"take {m.name or '(unnamed)'}: non-finite {what}{joint} at "
                                  f"frame {int(where[0])} ({int(bad.sum())} values in all)")


def warn_duplicates(motions: Sequence[Motion]) -> None:
    """Warn when two takes hold the same frames (one take given twice, under two names, would
    count double in every fit and in the held-out scores)."""
    seen: dict[str, str] = {}
    pairs = []
    for m in motions:
        h = hashlib.sha256()
        for a in (m.root_translation, m.rotations):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        key = h.hexdigest()
        if key in seen:
            pairs.append(f"{m.name} repeats {seen[key]}")
        else:
            seen[key] = m.name or "a take"
    if pairs:
        warnings.warn(f"the same take given twice: {'; '.join(pairs)} (the same frames); it "
                      "counts double in the fits: remove the copy", stacklevel=4)


# AMC floors are y = 0 (CMU, HDM05). On its own skeleton a take's lowest point (5th percentile
# over frames) stays within -0.8 % to +2.5 % of the rest height of it (93 shared takes); CMU 07
# on another subject's HDM05 skeleton sinks up to 10 % under it.
SKELETON_FIT = (-0.04, 0.08)  # fraction of the rest height: under the floor, above it


def warn_skeleton_fit(motions: Sequence[Motion]) -> None:
    """Warn when AMC takes' feet sit well under (or over) the floor their root path implies:
    the ASF's bone lengths do not fit the motion, as when a take is read with another
    subject's skeleton. BVH takes carry their own skeleton and are not checked."""
    misfit: dict[str, list[tuple[str, float]]] = {}
    for m in motions:
        if not m.meta.get("asf"):
            continue
        low = forward_kinematics(m.skeleton, m.rotations, m.root_translation)[0][..., 1]
        gap = float(np.quantile(low.min(axis=1), 0.05))
        height = m.skeleton.height()
        if not SKELETON_FIT[0] * height <= gap <= SKELETON_FIT[1] * height:
            misfit.setdefault(Path(m.meta["asf"]).name, []).append((m.name or "a take", gap))
    for asf, takes in misfit.items():
        names = ", ".join(n for n, _ in takes[:4]) + (f" and {len(takes) - 4} more"
                                                       if len(takes) > 4 else "")
        cm = sorted(abs(g) * 100 for _, g in takes)
        span = f"{cm[0]:.0f}" if round(cm[0]) == round(cm[-1]) else f"{cm[0]:.0f}-{cm[-1]:.0f}"
        where = "under" if takes[0][1] < 0 else "above"
        warnings.warn(f"bone lengths that do not fit the motion: on {asf}, the feet of {names} "
                      f"are {span} cm {where} the floor (y = 0 in AMC takes); is {asf} these "
                      "takes' own skeleton? Pass the right one with --asf", stacklevel=4)


def leave_out_odd(motions: Sequence[Motion], heldout: Sequence[Motion], options: TrainOptions,
                   partitions: Partitions | None
                   ) -> tuple[list[Motion], list[Motion], list[str], list[str]]:
    """(training takes, held-out takes, names left out, why) with the odd takes left out
    (none with ``options.keep_odd``); a warning names them, says why and how to keep them."""
    if options.keep_odd:
        return list(motions), list(heldout), [], []
    every = list(motions) + list(heldout)
    _, out, why = split_odd(every, level=options.level, partitions=partitions)
    if not out:
        return list(motions), list(heldout), [], []
    gone = {id(m) for m in out}
    names = [m.name for m in out]
    warnings.warn(f"left out {len(out)} of {len(every)} takes as unlike the others (another "
                  f"action, a wrong frame rate or a broken conversion?): {', '.join(why)}; "
                  "train on them anyway with --keep-odd (TrainOptions(keep_odd=True))",
                  stacklevel=4)
    return ([m for m in motions if id(m) not in gone], [m for m in heldout if id(m) not in gone],
            names, why)
