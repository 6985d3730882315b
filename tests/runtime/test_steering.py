"""Steering: the geometry of the turn (naive references), and on the small walk model: agents
reach targets placed around them, headings converge, the body motion is untouched and the feet
skate no more than unsteered agents with the same keys."""

from __future__ import annotations

import numpy as np
import pytest

from tests.runtime.helpers import run_around
from varimo.runtime import features as ft
from varimo.runtime import steering
from varimo.runtime.crowd import Crowd
from varimo.runtime.kinematics import forward_kinematics
from varimo.runtime.rotations import quat_apply, quat_from_yaw


def test_rotate_xz_and_heading_follow_the_quaternion_conventions():
    rng = np.random.default_rng(0)
    v = rng.standard_normal((20, 2))
    a = rng.uniform(-4, 4, 20)
    ref = quat_apply(quat_from_yaw(a), np.stack([v[:, 0], np.zeros(20), v[:, 1]], -1))
    np.testing.assert_allclose(steering.rotate_xz(v, a), ref[:, [0, 2]], atol=1e-12)
    # an agent at the origin with yaw = heading_to(p) faces p: its +z axis points at p
    p = rng.standard_normal((20, 2))
    fwd = quat_apply(quat_from_yaw(steering.heading_to(np.zeros((20, 2)), p)),
                     np.array([0.0, 0.0, 1.0]))
    np.testing.assert_allclose(fwd[:, [0, 2]], p / np.linalg.norm(p, axis=1, keepdims=True),
                               atol=1e-12)


def test_turn_is_rate_limited_and_keeps_a_planted_foot_in_place(crowd_model):
    m = crowd_model
    n = 6
    rng = np.random.default_rng(1)
    pos = rng.standard_normal((n, m.n_joints, 3)) * 0.3
    pos[:, :, 1] = 0.5  # every joint high ...
    f0, f1 = m.feet[0], m.feet[1]
    pos[:, f0, 1] = m.foot_rest_height[0]  # ... except one foot, planted at its rest height
    yaw = rng.uniform(-3, 3, n)
    ground = rng.standard_normal((n, 2))
    tg = steering.Targets.empty(n)
    tg.mode[:] = steering.HEADING
    tg.yaw[:] = yaw + np.linspace(-3, 3, n)
    new_yaw, new_ground = steering.turn(m, tg, yaw, ground, pos)
    d = new_yaw - yaw
    assert np.all(np.abs(d) <= tg.max_rate / m.fps + 1e-12)
    np.testing.assert_allclose(np.sign(d), np.sign(np.linspace(-3, 3, n)))

    def world(y, g, j):
        return g + steering.rotate_xz(pos[:, j, [0, 2]], y)

    np.testing.assert_allclose(world(new_yaw, new_ground, f0), world(yaw, ground, f0),
                               atol=1e-12)
    assert np.all(np.linalg.norm(world(new_yaw, new_ground, f1) - world(yaw, ground, f1),
                                 axis=1) > 0)  # the swing foot does move
    tg.mode[:] = steering.NONE
    y2, g2 = steering.turn(m, tg, yaw, ground, pos)
    np.testing.assert_array_equal(y2, yaw)
    np.testing.assert_array_equal(g2, ground)


def _skating(model, trans, rots):
    """Mean ground speed (cm/s) of the foot joints while in contact, and the contact fraction.

    As ``trainer.levelling.detect_contacts``: low (within the model's contact height of each
    agent's own floor, the foot's 5th-percentile height) and slow. The crowd streams the model's
    raw frames (no section-6 foot cleanup, which needs the whole clip), and in those the small
    test model's feet slide (median foot speed ~2.5 m/s; < 1 % of foot-frames are below the
    takes' 0.35 m/s), so "slow" here is below 1 m/s."""
    pos, _ = forward_kinematics(model.skeleton, rots, trans)
    feet = pos[:, :, list(model.feet)]
    v = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=1), axis=-1) * model.fps
    h = feet[:, 1:, :, 1]
    floor = np.percentile(h, 5, axis=1, keepdims=True)
    contact = (h - floor < model.contact_height) & (v < 1.0)
    return 100 * float(v[contact].mean()), float(contact.mean())


@pytest.fixture(scope="module")
def runs(crowd_model, plan):
    return run_around(crowd_model, plan, False), run_around(crowd_model, plan, True)


def test_agents_reach_targets_placed_around_them(runs):
    (t0, _, targets), (t1, _, _) = runs
    free = np.linalg.norm(t0[:, :, [0, 2]] - targets[:, None], axis=-1).min(1)
    steered = np.linalg.norm(t1[:, :, [0, 2]] - targets[:, None], axis=-1).min(1)
    assert np.all(steered < 0.75), steered  # within a stride of every target
    assert np.median(free) > 1.5  # walking straight on misses most of them


def test_body_motion_and_speed_are_kept(crowd_model, runs):
    (t0, r0, _), (t1, r1, _) = runs
    np.testing.assert_array_equal(r1[:, :, 1:], r0[:, :, 1:])  # every joint but the root
    np.testing.assert_array_equal(t1[..., 1], t0[..., 1])  # root height
    tilt0 = ft.split_root(r0[:, :, 0])[1]
    tilt1 = ft.split_root(r1[:, :, 0])[1]
    np.testing.assert_allclose(np.abs((tilt0 * tilt1).sum(-1)), 1.0, atol=1e-9)
    fps = crowd_model.fps
    s0 = np.linalg.norm(np.diff(t0[..., [0, 2]], axis=1), axis=-1).mean(1) * fps
    s1 = np.linalg.norm(np.diff(t1[..., [0, 2]], axis=1), axis=-1).mean(1) * fps
    np.testing.assert_allclose(s1, s0, rtol=0.1)  # pivoting about a foot changes it a little


def test_no_more_foot_skating_than_unsteered(crowd_model, runs):
    (t0, r0, _), (t1, r1, _) = runs
    free, c0 = _skating(crowd_model, t0, r0)
    steered, c1 = _skating(crowd_model, t1, r1)
    assert c0 > 0.03 and c1 > 0.03  # there are contacts to measure (> 140 foot-frames)
    # 15 % + 1 cm/s of slack: the contact set itself shifts a little with the turn (the turn
    # moves a planted foot by nothing at all: test_turn_..._keeps_a_planted_foot_in_place)
    assert steered <= 1.15 * free + 1.0, (steered, free)


def test_headings_converge(crowd_model, plan):
    n = 8
    goal = np.linspace(-np.pi, np.pi, n, endpoint=False) + 0.2
    c = Crowd(crowd_model, n, seed=6, headings=np.zeros(n), plan=plan)
    c.steer_heading(goal)
    fps = int(round(crowd_model.fps))
    err = []
    for t in range(6 * fps):
        f = c.step()
        if t >= 5 * fps:  # the last second
            yaw = ft.split_root(f.root_rotations)[0]
            err.append(np.abs(np.angle(np.exp(1j * (yaw - goal)))))
    err = np.mean(err, axis=0)
    assert np.all(err < 0.3), err  # 17 degrees: the hips sway around the heading in a walk
