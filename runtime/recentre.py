"""Reference rotations for the config's exponential maps (NumPy only).

A joint's DOFs in the config are the exponential map of its local rotation q. The map is
singular at an angle of pi: a joint whose rotation hovers near pi (the HDM05 wrists, whose
rest rotation is a half turn; a deep squat's knees) switches between branches from frame to
frame, a mean over takes averages +pi with -pi, and the sampled joint spins. Measured from a
reference rotation r, the joint's map is that of r^-1 q (so q = r exp(v)); with r the joint's
mean rotation over the takes the maps stay small and smooth. ``features.motion_config`` and
``features.config_to_pose`` apply it; the model file stores it (``config/reference``).

Letters: F frames, J joints, K recentred joints.
"""

from __future__ import annotations

import numpy as np

from . import rotations as rot

__all__ = ["MODES", "RECENTRE_MARGIN", "absolute", "recentre_reference", "recentred_joints",
           "relative"]

#: ``TrainOptions.recentre``: which joints get a reference rotation
MODES = ("none", "auto", "all")
#: a joint whose rotation comes this near pi in the takes is measured from its mean rotation
#: (``recentre_reference``): beyond it ``rotations.expmap_continuous`` may carry a map past pi
#: (its ``beyond_pi`` margin) and switch branches
RECENTRE_MARGIN = 0.5


def recentred_joints(reference: np.ndarray | None) -> np.ndarray:
    """Joints (K,) whose reference rotation (``reference`` (J, 4)) is not the identity."""
    if reference is None:
        return np.zeros(0, dtype=np.int64)
    ident = np.all(reference == np.array([1.0, 0.0, 0.0, 0.0]), axis=-1)
    ident[0] = True  # the root's tilt is never recentred
    return np.flatnonzero(~ident)


def recentre_reference(rotations: np.ndarray, mode: str = "auto") -> np.ndarray | None:
    """Reference rotations (J, 4) for configs of takes whose local rotations, all frames of
    all takes, are ``rotations`` (F, J, 4): each recentred joint's mean rotation
    (``rotations.quat_mean``), the identity elsewhere; None when no joint is recentred.
    ``mode``: ``"none"``, ``"all"`` (every joint but the root) or ``"auto"`` (the joints whose
    rotation comes within ``RECENTRE_MARGIN`` of pi in some frame and, measured from their
    mean, stays further than that from it: a joint whose takes spread over the whole circle,
    such as an HDM05 wrist that sits at 0 in some takes and at a half turn in others, has no
    centre to measure from)."""
    if mode not in MODES:
        raise ValueError(f"recentre must be 'none', 'auto' or 'all'; got {mode!r}")
    q = rot.quat_normalize(np.asarray(rotations, dtype=float))
    angle = 2.0 * np.arccos(np.clip(np.abs(q[..., 0]), 0.0, 1.0)).max(0)
    pick = np.zeros(q.shape[1], dtype=bool)
    if mode == "all":
        pick[1:] = True
    elif mode == "auto":
        pick = angle > np.pi - RECENTRE_MARGIN
    pick[0] = False
    if not pick.any():
        return None
    ref = np.tile([1.0, 0.0, 0.0, 0.0], (q.shape[1], 1))
    ref[pick] = rot.quat_mean(q[:, pick])
    if mode == "auto":
        rel = rot.quat_mul(rot.quat_conj(ref)[None], q)
        spread = 2.0 * np.arccos(np.clip(np.abs(rel[..., 0]), 0.0, 1.0)).max(0)
        ref[spread > np.pi - RECENTRE_MARGIN] = [1.0, 0.0, 0.0, 0.0]
        if np.all(ref[1:] == [1.0, 0.0, 0.0, 0.0]):
            return None
    return ref


def relative(q: np.ndarray, reference: np.ndarray | None) -> np.ndarray:
    """Local rotations ``[..., J, 4]`` as the config measures them: ``r^-1 q`` for the
    recentred joints (``reference`` (J, 4)), the others as they are."""
    k = recentred_joints(reference)
    if not k.size:
        return q
    out = np.array(q, dtype=float)
    out[..., k, :] = rot.quat_mul(rot.quat_conj(reference[k]), out[..., k, :])
    return out


def absolute(q: np.ndarray, reference: np.ndarray | None) -> np.ndarray:
    """The inverse of ``relative``: ``r q`` for the recentred joints, in place in ``q``
    ``[..., J, 4]`` (returned)."""
    k = recentred_joints(reference)
    if k.size:
        q[..., k, :] = rot.quat_mul(reference[k], q[..., k, :])
    return q
