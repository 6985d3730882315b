"""resample(motion, fps): slerp for rotations, linear root, time span preserved."""

from __future__ import annotations

import numpy as np
import pytest

from varimo.runtime import Motion, Skeleton
from varimo.runtime import rotations as R
from varimo.runtime.resample import resample, resample_times


def _skeleton() -> Skeleton:
    return Skeleton(names=("root", "a", "b"), parents=np.array([-1, 0, 1]),
                    offsets=np.array([[0, 1, 0], [0, 0.5, 0], [0, 0.4, 0]], dtype=float))


def _uniform_motion(fps: float, seconds: float) -> Motion:
    """Joint rotations turning at constant rates about fixed axes and a root moving at constant
    velocity: any correct resampler reproduces them exactly at every new time."""
    n = int(round(seconds * fps)) + 1
    t = np.arange(n) / fps
    axes = np.array([[0, 1, 0], [1, 0, 0], [0.6, 0.0, 0.8]])
    rates = np.array([0.7, 2.0, -1.3])  # rad/s
    rot = R.quat_from_axis_angle(axes[None], rates[None] * t[:, None])
    root = np.stack([1.2 * t, 0.9 + 0.0 * t, -0.3 * t], axis=-1)
    return Motion(_skeleton(), fps, root, rot, name="uniform")


@pytest.mark.parametrize("src,dst", [(120.0, 30.0), (30.0, 120.0), (120.0, 50.0), (60.0, 24.0)])
def test_resample_reproduces_uniform_motion(src: float, dst: float) -> None:
    m = _uniform_motion(src, 2.0)
    r = resample(m, dst)
    expect = _uniform_motion(dst, 2.0)
    assert r.fps == dst
    assert r.n_frames == expect.n_frames
    # slerp between two rotations about one axis is exact up to rounding: 1e-9
    dots = np.abs(np.sum(r.rotations * expect.rotations, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)
    np.testing.assert_allclose(r.root_translation, expect.root_translation, atol=1e-9)


def test_resample_same_rate_is_identity_and_frames_kept() -> None:
    m = _uniform_motion(30.0, 1.0)
    assert resample(m, 30.0) is m
    # 120 -> 30 keeps every 4th frame exactly
    m120 = _uniform_motion(120.0, 1.0)
    r = resample(m120, 30.0)
    np.testing.assert_allclose(r.rotations, m120.rotations[::4], atol=1e-12)


def test_resample_handles_sign_flipped_quaternions() -> None:
    m = _uniform_motion(120.0, 1.0)
    rot = m.rotations.copy()
    rot[1::2] *= -1.0  # same rotations, alternating signs
    flipped = Motion(m.skeleton, m.fps, m.root_translation, rot)
    r = resample(flipped, 50.0)
    ref = resample(m, 50.0)
    dots = np.abs(np.sum(r.rotations * ref.rotations, axis=-1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-9)


def test_resample_times_and_errors() -> None:
    np.testing.assert_allclose(resample_times(9, 120.0, 30.0), [0, 4, 8])
    assert resample_times(1, 120.0, 30.0).shape == (1,)
    with pytest.raises(ValueError, match="positive"):
        resample(_uniform_motion(30.0, 1.0), 0.0)
