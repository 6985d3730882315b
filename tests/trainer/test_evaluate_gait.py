"""Gait and posture figures of issue 11 (varimo.trainer.evaluate.gait, .posture)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime import Motion
from varimo.runtime import rotations as R
from varimo.trainer.evaluate.gait import (
    chunks,
    foot_joints_of,
    gait_period,
    ground_speed,
    slower_foot,
    thigh_dofs,
    thigh_swing,
)
from varimo.trainer.evaluate.posture import (
    PoseRange,
    amplitude_ratios,
    dof_amplitude,
    largest_joint_step,
    root_height_ratios,
)
from varimo.trainer.evaluate.synthetic import toy_walk


def test_thigh_dofs_are_the_thighs_swinging_axis() -> None:
    walk = toy_walk(3.0)
    names = walk.skeleton.names
    # dof_values columns: 3 per joint, the thighs swing about x
    assert thigh_dofs([walk]) == [3 * names.index("rThigh"), 3 * names.index("lThigh")]
    still = replace(walk, rotations=R.quat_identity(walk.rotations.shape[:2]))
    with pytest.raises(ValueError, match="moves"):
        thigh_dofs([still])


@pytest.mark.parametrize("frequency, seconds", [(0.85, 3.0), (1.4, 1.1), (0.6, 12.0)])
def test_gait_period_of_a_sinusoidal_gait(frequency: float, seconds: float) -> None:
    # 2.55, 1.54 and 7.2 cycles: a pure sinusoid plus an offset is the fitted model, so the
    # period is exact up to the search grid's last step (0.001 %); 1e-4 leaves room for that
    walk = toy_walk(seconds, 30.0, frequency=frequency, phase=0.3)
    assert gait_period(walk, thigh_dofs([walk])) == pytest.approx(1.0 / frequency, rel=1e-4)


def test_gait_period_of_still_legs_is_nan() -> None:
    walk = toy_walk(3.0)
    dofs = thigh_dofs([walk])
    still = replace(walk, rotations=R.quat_identity(walk.rotations.shape[:2]))
    assert np.isnan(gait_period(still, dofs))


def test_thigh_swing_speed_and_chunks() -> None:
    # phase pi/2: the thighs' sin(w) peaks fall on frames, so the peak to peak is exactly 2 a
    walk = toy_walk(4.0, 30.0, amplitude=0.45, phase=np.pi / 2, speed=1.2)
    assert thigh_swing(walk, thigh_dofs([walk])) == pytest.approx(0.9, rel=1e-9)
    assert ground_speed(walk) == pytest.approx(1.2, rel=1e-9)  # a straight line at 1.2 m/s
    pieces = chunks(walk, 1.5)  # 120 frames: two pieces of 45, the remainder dropped
    assert [p.n_frames for p in pieces] == [45, 45]
    assert [p.n_frames for p in chunks(walk, 10.0)] == [120]  # shorter than a piece: whole
    # the swing of a long sample is the median over its pieces: a 1-s piece of a 1 Hz gait
    # holds a whole cycle, so every piece swings 2 a
    assert thigh_swing(walk, thigh_dofs([walk]), 1.0) == pytest.approx(0.9, rel=1e-9)


def test_slower_foot_of_a_sliding_figure() -> None:
    walk = toy_walk(2.0)
    feet = foot_joints_of(walk)
    assert sorted(walk.skeleton.names[j] for j in feet) == ["lFoot", "rFoot"]
    t = np.arange(60) / 30.0
    frozen = replace(walk, rotations=R.quat_identity(walk.rotations.shape[:2]),
                     root_translation=np.stack([0.3 * t, 0.9 + 0 * t, 0 * t], axis=1))
    # the whole figure slides at 0.3 m/s, so both feet do
    assert slower_foot(frozen, feet) == pytest.approx(0.3, rel=1e-9)


def test_amplitude_ratio_of_a_smaller_gait() -> None:
    take = toy_walk(3.0, 30.0, amplitude=0.5)
    half = toy_walk(3.0, 30.0, amplitude=0.25)
    # every leg and spine DOF of the toy is a single-axis angle proportional to the amplitude,
    # so its standard deviation halves; the root's tilt (0.05 rad, independent of it) stays
    r = np.sort(amplitude_ratios([take], [half]))
    np.testing.assert_allclose(r, [0.5] * 5 + [1.0], rtol=1e-9)
    # a 12-s sample of the same gait in pieces as long as the 3-s take: the same amplitude
    # (1 Hz: each piece holds three whole cycles, as the take does)
    long = toy_walk(12.0, 30.0, amplitude=0.5)
    np.testing.assert_allclose(amplitude_ratios([take], [long], 3.0), 1.0, rtol=1e-9)
    # a slow drift of the spine adds amplitude the take never showed: a whole 12-s sample
    # counts it, pieces count little of it. The ramp turns the spine about x, which the toy's
    # spine does not otherwise use: a 0.5 rad ramp has a standard deviation of 0.144 rad over
    # 12 s and 0.036 over 3 s, a factor of 4 (3 leaves room for the exponential map's coupling
    # of the ramp with the spine's swing about y)
    rot = long.rotations.copy()
    rot[:, 7] = R.quat_mul(R.quat_about_axis(0, np.linspace(0, 0.5, long.n_frames)), rot[:, 7])
    drift = replace(long, rotations=rot)
    spine = 3 * 7
    assert dof_amplitude([drift])[spine] > 3 * dof_amplitude([drift], 3.0)[spine]


def test_pose_range_is_heading_free_and_counts_frames() -> None:
    takes = [toy_walk(3.0, amplitude=a) for a in (0.4, 0.5)]
    pose = PoseRange.from_takes(takes)
    assert pose.share_outside(takes[0]) == 0.0
    assert pose.share_outside(toy_walk(3.0, amplitude=0.45, heading=2.5)) == 0.0
    # one frame with a leg raised sideways by 90 degrees: the foot moves 0.8 m, far beyond the
    # 10 % of body height margin; every other frame is a take's own
    rot = takes[0].rotations.copy()
    rot[10, 1] = R.quat_about_axis(2, np.pi / 2)
    assert pose.share_outside(replace(takes[0], rotations=rot)) == pytest.approx(1 / 90)
    with pytest.raises(ValueError, match="margin"):
        PoseRange.from_takes(takes, margin=-0.1)


def test_root_height_ratios_per_window_and_largest_step() -> None:
    take = toy_walk(3.0)
    ref = np.median(take.root_translation[:, 1])
    long = toy_walk(25.0)  # two 10-s windows and a 5-s remainder (dropped)
    low = replace(long, root_translation=long.root_translation - [0, 0.09, 0])
    # the median of a shifted track is the shifted median: (median - 0.09) / take's median
    med = [np.median(p.root_translation[:, 1]) for p in chunks(long, 10.0)]
    np.testing.assert_allclose(root_height_ratios([take], low), (np.array(med) - 0.09) / ref,
                               rtol=1e-12)
    assert len(root_height_ratios([take], take)) == 1  # shorter than a window: the whole take
    jump = take.root_translation.copy()
    jump[40:] += [0.5, 0.0, 0.0]  # every joint moves 0.5 m more between frames 39 and 40
    pos = take.positions()
    expected = np.linalg.norm(pos[40] - pos[39] + [0.5, 0.0, 0.0], axis=-1).max()
    assert largest_joint_step(replace(take, root_translation=jump)) == pytest.approx(expected,
                                                                                     rel=1e-9)
    natural = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max()
    # the toy's fastest point, a foot, moves below 4 m/s: under 0.2 m per frame at 30 Hz
    assert largest_joint_step(take) == pytest.approx(natural, rel=1e-12) and natural < 0.2


def _footfall_intervals(motion: Motion, foot: int) -> np.ndarray:
    """Seconds between successive footfalls of one foot: the foot's ground speed (over 0.1-s
    steps) falls below 0.3 m/s after a swing above 1 m/s (hysteresis, so stance jitter does not
    count as steps)."""
    p = motion.positions()[:, foot]
    k = int(round(0.1 * motion.fps))
    v = np.linalg.norm(p[k:, [0, 2]] - p[:-k, [0, 2]], axis=-1) * motion.fps / k
    swing, falls = False, []
    for i, x in enumerate(v):
        if not swing and x > 1.0:
            swing = True
        elif swing and x < 0.3:
            swing = False
            falls.append(i)
    return np.diff(falls) / motion.fps


@pytest.mark.mocap
def test_gait_period_of_real_walks_matches_their_footfalls() -> None:
    from varimo.trainer.dataset import prepare
    from varimo.trainer.takes import load_takes

    takes = prepare(load_takes([mocap_path("cmu-daz-bvh", "07", f"07_{k:02d}.bvh")
                                for k in (1, 3, 4, 6, 8, 11)])).motions  # 07_04: a slow walk
    dofs = thigh_dofs(takes)
    names = takes[0].skeleton.names
    for m in takes:
        steps = np.concatenate([_footfall_intervals(m, names.index(f))
                                for f in ("rFoot", "lFoot")])
        # an independent reading: a cycle runs from one footfall of a foot to its next. A take
        # holds one or two such intervals per foot, and its cadence changes by several per cent
        # from cycle to cycle (the sinusoid fit averages its 2.5 cycles): 10 %
        assert gait_period(m, dofs) == pytest.approx(float(np.median(steps)), rel=0.1), m.name
