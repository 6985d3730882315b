"""Frame features and window distances (varimo.trainer.evaluate.features)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from varimo.runtime import Motion
from varimo.runtime import rotations as R
from varimo.trainer.evaluate.features import (
    TakeBank,
    features_of,
    frame_distances,
    frame_features,
    seconds_to_frames,
    window_distances,
)
from varimo.trainer.evaluate.synthetic import noise_motion, toy_walk


def test_feature_layout_and_root_velocity() -> None:
    m = toy_walk(2.0, 30.0, speed=1.25)
    f = frame_features(m)
    j = m.skeleton.n_joints
    assert f.shape == (m.n_frames, 6 * j + 4)
    # the toy walk moves straight ahead at 1.25 m/s: forward 1.25, sideways 0, yaw rate 0
    # (central differences of a linear track are exact: 1e-9)
    np.testing.assert_allclose(f[:, -4], 0.0, atol=1e-9)
    np.testing.assert_allclose(f[:, -3], 1.25, atol=1e-9)
    np.testing.assert_allclose(f[:, -1], 0.0, atol=1e-9)


def test_features_ignore_heading_and_position() -> None:
    a = toy_walk(2.0, 30.0, heading=0.0)
    b = toy_walk(2.0, 30.0, heading=2.1)
    b = replace(b, root_translation=b.root_translation + np.array([3.0, 0.0, -7.0]))
    np.testing.assert_allclose(frame_features(a), frame_features(b), atol=1e-9)


def test_features_agree_across_frame_rates() -> None:
    # the same walk captured at 120 Hz and at 30 Hz gives the same 30 Hz features: slerp between
    # 120 Hz samples of smooth sinusoids is within ~1e-4 of the true curve, velocities likewise
    hi = frame_features(toy_walk(3.0, 120.0))
    lo = frame_features(toy_walk(3.0, 30.0))
    n = min(len(hi), len(lo))
    np.testing.assert_allclose(hi[:n], lo[:n], atol=2e-3)


def test_features_of_rejects_mixed_skeletons() -> None:
    walk = toy_walk(1.0)
    other = Motion(replace(walk.skeleton, names=walk.skeleton.names[:3], parents=[-1, 0, 1],
                           offsets=walk.skeleton.offsets[:3], end_site_parents=[],
                           end_site_offsets=np.zeros((0, 3))),
                   30.0, walk.root_translation, walk.rotations[:, :3])
    with pytest.raises(ValueError, match="one skeleton"):
        features_of([walk, other])


def test_window_distances_match_naive_loop() -> None:
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(12, 5)), rng.normal(size=(9, 5))
    d = frame_distances(a, b)
    naive_d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    np.testing.assert_allclose(d, naive_d, atol=1e-10)
    w = window_distances(d, 4)
    naive = np.array([[np.mean([naive_d[i + k, j + k] for k in range(4)]) for j in range(6)]
                      for i in range(9)])
    np.testing.assert_allclose(w, naive, atol=1e-10)
    with pytest.raises(ValueError, match="longer"):
        window_distances(d, 10)


def test_take_bank_masks_windows_across_takes() -> None:
    rng = np.random.default_rng(0)
    feats = [rng.normal(size=(5, 3)), rng.normal(size=(4, 3))]
    bank = TakeBank(feats)
    valid = bank.window_valid(3)
    # starts 0..6 over 9 frames; 3 and 4 straddle the boundary between the takes
    np.testing.assert_array_equal(valid, [1, 1, 1, 0, 0, 1, 1])
    w = bank.windows_against(feats[1], 3)
    assert np.isinf(w[:, ~valid]).all()
    assert w[0, 5] == pytest.approx(0.0, abs=1e-7)  # take 1 against itself


def test_seconds_to_frames() -> None:
    assert seconds_to_frames(0.5, 30.0) == 15
    assert seconds_to_frames(1.0, 30.0) == 30
    with pytest.raises(ValueError):
        seconds_to_frames(0.0, 30.0)


def test_noise_features_are_far_from_walk_features() -> None:
    walk = frame_features(toy_walk(2.0))
    noise = frame_features(noise_motion(2.0))
    # the walk is periodic (1 Hz): its second second repeats the first almost exactly, while no
    # noise frame comes anywhere near a walk frame
    assert frame_distances(noise, walk).min() > 5 * frame_distances(walk[:30], walk[30:]).min()


def test_single_frame_motion_has_zero_velocity() -> None:
    skel = toy_walk(1.0).skeleton
    one = Motion(skel, 30.0, np.zeros((1, 3)), R.quat_identity((1, skel.n_joints)))
    f = frame_features(one)
    assert f.shape == (1, 6 * skel.n_joints + 4)
    np.testing.assert_array_equal(f[0, -4:], 0.0)
