"""Jerk, feet (skating, penetration) and joint ranges (varimo.trainer.evaluate.naturalness)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from varimo.runtime import Motion, Skeleton
from varimo.runtime import rotations as R
from varimo.trainer.evaluate.naturalness import (
    FootReference,
    _foot_tracks,
    dof_values,
    foot_joints,
    mean_jerk,
    out_of_range_fraction,
)
from varimo.trainer.evaluate.synthetic import toy_skeleton, toy_walk


def _standing(root: np.ndarray, fps: float = 30.0) -> Motion:
    skel = toy_skeleton()
    return Motion(skel, fps, root, R.quat_identity((len(root), skel.n_joints)))


def test_jerk_of_a_cubic_track_is_exact() -> None:
    # every joint rides on the root: x(t) = a t^3 has third derivative 6 a everywhere, and third
    # differences of a cubic are exact (rounding only: 1e-6 relative)
    t = np.arange(60) / 30.0
    root = np.stack([0.4 * t ** 3, 0.9 + 0 * t, 0 * t], axis=1)
    assert mean_jerk([_standing(root)], fps=None) == pytest.approx(6 * 0.4, rel=1e-6)
    assert mean_jerk([_standing(root)], fps=30.0) == pytest.approx(6 * 0.4, rel=1e-6)
    with pytest.raises(ValueError, match="4 frames"):
        mean_jerk([_standing(root[:3])])


def test_jerk_is_rate_independent_for_smooth_motion() -> None:
    a = mean_jerk([toy_walk(3.0, 120.0)])
    b = mean_jerk([toy_walk(3.0, 30.0)])
    # both evaluated at 30 Hz; the 120 Hz take is slerped down, so only tiny differences remain
    assert a == pytest.approx(b, rel=0.02)


def test_foot_joints_by_name_and_by_height() -> None:
    skel = toy_skeleton()
    assert [skel.names[j] for j in foot_joints(skel)] == ["lFoot", "rFoot"]
    anon = Skeleton(names=tuple(f"j{k}" for k in range(skel.n_joints)), parents=skel.parents,
                    offsets=skel.offsets)
    assert foot_joints(anon) == [3, 6]  # the lowest joints of the rest pose


def _reference() -> FootReference:
    # four foot points: lFoot, rFoot, then their toe end sites; floor at 0 for all
    return FootReference(feet=(3, 6), floor=np.zeros(4), height_threshold=np.full(4, 0.05),
                         speed_threshold=np.full(4, 1.0), fps=30.0)


def test_sliding_feet_skate_at_the_slide_speed() -> None:
    # standing pose: feet 0.87 m below the root, toes 0.03 m lower. Root at 0.90: toes at 0,
    # ankles at 0.03, all below the 5 cm threshold; sliding at 0.5 m/s < 1 m/s speed threshold
    t = np.arange(45) / 30.0
    root = np.stack([0.5 * t, 0.90 + 0 * t, 0 * t], axis=1)
    fm = _reference().measure([_standing(root)])
    assert fm["contact_fraction"] == pytest.approx(1.0)
    assert fm["foot_skate_cm_s"] == pytest.approx(50.0, rel=1e-9)
    assert fm["floor_penetration_cm"] == pytest.approx(0.0, abs=1e-9)
    still = _reference().measure([_standing(root * [0, 1, 0])])
    assert still["foot_skate_cm_s"] == pytest.approx(0.0, abs=1e-9)


def test_sunken_feet_penetrate_by_the_depth() -> None:
    t = np.arange(30) / 30.0
    root = np.stack([0 * t, 0.85 + 0 * t, 0 * t], axis=1)  # 5 cm lower than the case above
    fm = _reference().measure([_standing(root)])
    # ankles 2 cm and toes 5 cm below the floor: mean 3.5 cm over the four points
    assert fm["floor_penetration_cm"] == pytest.approx(3.5, rel=1e-9)
    assert fm["floor_penetration_fraction"] == pytest.approx(1.0)
    assert fm["floor_penetration_max_cm"] == pytest.approx(5.0, rel=1e-9)


def test_reference_from_takes_uses_the_median_take_floor() -> None:
    takes = [toy_walk(3.0, 30.0, amplitude=a) for a in (0.4, 0.5, 0.6)]
    ref = FootReference.from_takes(takes)
    lfoot = [m.positions()[:, 3, 1].min() for m in takes]
    assert ref.floor[0] == pytest.approx(np.median(lfoot), abs=1e-12)
    assert np.all(ref.height_threshold > ref.floor) and np.all(ref.speed_threshold > 0)
    # the takes themselves reach below the median floor only in the frames of the lowest take
    fm = ref.measure(takes)
    assert fm["floor_penetration_fraction"] < 0.34
    lifted = [replace(m, root_translation=m.root_translation + [0, 0.2, 0]) for m in takes]
    assert ref.measure(lifted)["contact_fraction"] == 0.0  # floating feet never touch down


def test_feet_that_never_travel_read_as_planted() -> None:
    # a squat's feet stay put but for capture jitter: the root (and so every foot point) moves
    # 2 mm per frame at random, about 0.1 m/s at 30 Hz, and bobs 5 mm. Relative to the feet's
    # own range and speed (a fifth and a tenth of capture noise) contact read 0-10 %; with the
    # floors (a tenth of the leg, 0.87 m, and sqrt(g L) = 2.9 m/s) every frame is contact
    rng = np.random.default_rng(0)
    takes = []
    for _ in range(3):
        root = np.array([0.0, 0.87, 0.0]) + np.cumsum(rng.normal(0, 0.001, (90, 3)), axis=0)
        root[:, 1] = 0.87 + 0.005 * np.sin(np.arange(90) / 10.0)
        takes.append(_standing(root))
    ref = FootReference.from_takes(takes)
    assert ref.measure(takes)["contact_fraction"] > 0.95
    # feet that step keep thresholds of their own motion (the floors do not bind): a tenth of
    # their q95 speed
    walks = [toy_walk(3.0, 30.0, amplitude=a) for a in (0.4, 0.5, 0.6)]
    wref = FootReference.from_takes(walks)
    speeds = np.concatenate([_foot_tracks(m, list(wref.feet))[1] for m in walks])
    np.testing.assert_allclose(wref.speed_threshold, 0.1 * np.quantile(speeds, 0.95, axis=0))


def test_out_of_range_counts_dof_frames() -> None:
    train = [toy_walk(2.0, amplitude=a) for a in (0.4, 0.5)]
    assert out_of_range_fraction(train, train) == 0.0
    # an extra 1 rad about y at the spine pushes exactly one DOF (spine y) out of range
    m = train[0]
    rot = m.rotations.copy()
    rot[:, 7] = R.quat_mul(R.quat_about_axis(1, np.full(m.n_frames, 1.0)), rot[:, 7])
    bent = replace(m, rotations=rot)
    assert out_of_range_fraction(train, [bent]) == pytest.approx(1.0 / (3 * 9))
    # the spine's y DOF reaches 0.2 * 0.5 = 0.1 rad in the training walks; holding it 0.5 deg
    # beyond is out of range with a 0.25 deg margin, inside with a 1 deg margin
    hi = dof_values(train[1])[:, 3 * 7 + 1].max()
    rot[:, 7] = R.quat_about_axis(1, np.full(m.n_frames, hi + np.deg2rad(0.5)))
    near = replace(m, rotations=rot)
    assert out_of_range_fraction(train, [near], margin=np.deg2rad(0.25)) == pytest.approx(1 / 27)
    assert out_of_range_fraction(train, [near], margin=np.deg2rad(1.0)) == 0.0
    assert out_of_range_fraction(train, [m], margin=0.0) == 0.0
    with pytest.raises(ValueError, match="margin"):
        out_of_range_fraction(train, [m], margin=-1.0)


def test_dof_values_remove_heading() -> None:
    a = dof_values(toy_walk(1.0, heading=0.0))
    b = dof_values(toy_walk(1.0, heading=1.0))
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_slower_foot_speed_reads_the_standing_foot():
    from varimo.trainer.evaluate.naturalness import slower_foot_speed

    fps, f = 30.0, 40
    t = np.arange(f) / fps
    feet = np.zeros((f, 2, 3))
    feet[:, 0, 0] = 0.5 * t  # one foot slides along x at 0.5 m/s
    feet[:, 1, 2] = 2.0 * t  # the other swings along z at 2 m/s
    feet[:, :, 1] = 0.1 * np.sin(9 * t)[:, None]  # height changes count for nothing
    np.testing.assert_allclose(slower_foot_speed(feet, fps), 0.5, rtol=1e-12)
    feet[:, 0, 0] = 0.0  # now it stands
    assert np.all(slower_foot_speed(feet, fps) == 0.0)
    assert slower_foot_speed(feet[None].repeat(3, 0), fps).shape == (3, f - 3)
