"""Helpers several runtime test modules share (a test module importing another's private
helpers would run that module's imports and tie their edits together)."""

from __future__ import annotations

import numpy as np

from varimo.runtime import features as ft
from varimo.runtime.crowd import Crowd
from varimo.runtime.footlock import FootLock
from varimo.runtime.kinematics import forward_kinematics

__all__ = ["run_around", "standing"]


def run_around(model, plan, steer, n=8, seconds=10.0, seed=4, feet="raw"):
    """``n`` agents from the origin, steered (if ``steer``) to targets (n, 2) all around, 4 m
    away: root translations (n, F, 3), rotations (n, F, J, 4) and the targets."""
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    targets = 4.0 * np.stack([np.sin(ang), np.cos(ang)], 1)
    c = Crowd(model, n, seed=seed, positions=np.zeros((n, 2)), headings=np.zeros(n), plan=plan,
              feet=feet)
    if steer:
        c.steer_to(targets)
    t, r = c.record(int(seconds * model.fps))
    return t, r, targets


def standing(model):
    """The mean pose (1, J, 4) and a root translation (1, 3) that puts the first leg's ankle
    exactly at its rest height, with the model's FootLock and that leg."""
    rots = ft.config_to_pose(model.config_mean[None], model.n_joints)[0]
    lock = FootLock.build(model)
    leg = lock.legs[0]
    pos, _ = forward_kinematics(model.skeleton, rots, np.zeros((1, 3)))
    root = np.array([[0.0, leg.rest_height - pos[0, leg.ankle, 1], 0.0]])
    return rots, root, lock, leg
