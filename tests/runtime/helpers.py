"""Helpers several runtime test modules share (a test module importing another's private
helpers would run that module's imports and tie their edits together)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from varimo.runtime import cycle as cy
from varimo.runtime import features as ft
from varimo.runtime.crowd import Crowd
from varimo.runtime.footlock import FootLock
from varimo.runtime.kinematics import forward_kinematics

__all__ = ["one_shot", "run_around", "standing"]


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


def one_shot(model, end: str = "repeat"):
    """A made-up one-shot action from the bundled walk, for the mechanics of an action's end:
    its cycle, noise profiles and floor cut to the first H + 1 terms (a cosine series in place
    of the Fourier one, so the "action" is half a stride from phase 0 to pi), the clock a
    one-shot one with ``end``. Not a motion to judge: the walk's predictors see phase inputs of
    half a cycle only."""
    spec = model.phase
    h = spec.cycle.harmonics
    nb = cy.n_basis(cy.ONESHOT, h)
    cycle = replace(spec.cycle, kind=cy.ONESHOT, coef=spec.cycle.coef[:nb])
    clock = replace(spec.clock, kind=cy.ONESHOT, end=end)
    units = tuple(u if u.profile is None else replace(u, profile=u.profile[:nb])
                  for u in model.units)
    floor = None if model.floor is None else model.floor[:, :nb]
    return replace(model, phase=replace(spec, cycle=cycle, clock=clock), units=units,
                   floor=floor)
