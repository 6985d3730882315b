"""The equation (2) feature builder on hand-computed examples, and the root decomposition."""

from __future__ import annotations

import numpy as np
import pytest

from varimo.runtime import features as ft
from varimo.runtime import rotations as rot
from varimo.runtime.skeleton import Skeleton


def _chain() -> Skeleton:
    return Skeleton(names=["root", "a", "b"], parents=[-1, 0, 1],
                    offsets=[[0, 0, 0], [0, 0.5, 0], [0, 0.4, 0]])


def _history(f: int = 5) -> tuple[np.ndarray, np.ndarray]:
    # Values that encode (frame, index) so any wrong gather shows: config[t, k] = 100 t + k
    config = 100.0 * np.arange(f)[:, None] + np.arange(ft.config_size(3))[None, :]
    dynamic = 1000.0 * np.arange(f)[:, None] + np.arange(9)[None, :]
    return config, dynamic


def test_each_case_of_equation_2_gathers_the_hand_computed_inputs() -> None:
    config, dynamic = _history()
    b = ft.UnitLayout(unit=2, ancestors=(1,), parents=(1, 2))
    # t = 1: A_i(t) = config of joint a at frame 0 -> entries 7, 8, 9
    np.testing.assert_array_equal(ft.unit_inputs(b, 1, config, dynamic, 0), [7, 8, 9])
    # t = 2: J_pi(t-1) = a and b at frame 0 -> 7..12
    np.testing.assert_array_equal(ft.unit_inputs(b, 2, config, dynamic, 1), np.arange(7, 13))
    # t = 3: J_pi(t-1), J_pi(t-2), dynamic of J_pi at t-1 (dynamic entries 3..8 of frame 1)
    want3 = np.concatenate([100 + np.arange(7, 13), np.arange(7, 13), 1000 + np.arange(3, 9)])
    np.testing.assert_array_equal(ft.unit_inputs(b, 3, config, dynamic, 2), want3)
    # t > 3 (frame index 4): J_pi(t-1), J_pi(t-2), dynamic(t-1), dynamic(t-2)
    want4 = np.concatenate([300 + np.arange(7, 13), 200 + np.arange(7, 13),
                            3000 + np.arange(3, 9), 2000 + np.arange(3, 9)])
    np.testing.assert_array_equal(ft.unit_inputs(b, 4, config, dynamic, 4), want4)
    assert [b.input_dims(c) for c in ft.CASES] == [3, 6, 18, 24]
    # the same gather for many frames at once (trainer) and many agents (runtime)
    rows = ft.unit_inputs(b, 4, config, dynamic, np.array([3, 4]))
    np.testing.assert_array_equal(rows[1], want4)
    agents = ft.unit_inputs(b, 4, np.stack([config, config + 1]), np.stack([dynamic, dynamic]), 4)
    assert agents.shape == (2, 24)
    np.testing.assert_array_equal(agents[0], want4)


def test_top_joint_has_no_case_1_inputs_and_root_unit_is_seven_wide() -> None:
    config, dynamic = _history()
    a = ft.UnitLayout(unit=1, ancestors=(), parents=(1,))
    assert ft.unit_inputs(a, 1, config, dynamic, 0).shape == (0,)
    root = ft.UnitLayout(unit=0, ancestors=(), parents=(0,))
    np.testing.assert_array_equal(ft.unit_inputs(root, 2, config, dynamic, 1), np.arange(7))
    assert root.input_dims(4) == 2 * 7 + 2 * 3
    assert [ft.case_of_frame(t) for t in range(6)] == [1, 2, 3, 4, 4, 4]


def _random_take(f: int = 60, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(rng.normal(0, 0.05, f))
    tilt = rng.normal(0, 0.1, (f, 3))
    q = rot.quat_mul(rot.quat_from_yaw(yaw), rot.expmap_to_quat(tilt))
    trans = np.cumsum(rng.normal(0, 0.02, (f, 3)), axis=0) + [0, 0.9, 0]
    rots = np.concatenate([q[:, None], rot.expmap_to_quat(rng.normal(0, 0.3, (f, 2, 3)))], 1)
    return rots, trans


def test_root_config_integrates_back_to_the_take() -> None:
    rots, trans = _random_take()
    fps = 120.0
    cfg = ft.motion_config(rots, trans, fps)
    # start one step before frame 1 so that its copied velocity lands on frame 0's position
    yaw0 = ft.split_root(rots[:1, 0])[0][0]
    back_t, back_q = ft.config_to_motion(cfg[1:], fps, yaw0=yaw0, ground0=trans[0, [0, 2]])
    # float64 round-off accumulated over 60 integration steps stays below 1e-9
    np.testing.assert_allclose(back_t, trans[1:], atol=1e-9)
    d = 1 - np.abs(np.sum(back_q * rots[1:], axis=-1))
    assert d.max() < 1e-12


def test_dynamic_step_matches_take_features_and_ignores_heading() -> None:
    rots, trans = _random_take(seed=1)
    skel = _chain()
    fps = 30.0
    cfg = ft.motion_config(rots, trans, fps)
    dyn = ft.dynamic_features(skel, cfg, fps)
    prev = ft.heading_positions(skel, cfg[9:10])
    step, _ = ft.dynamic_step(skel, cfg[10:11], prev, fps)
    np.testing.assert_allclose(step[0], dyn[10], atol=1e-12)
    # positions are in the heading frame: turning the whole take changes nothing
    turned = rot.quat_mul(rot.quat_from_yaw(np.full(len(rots), 1.3)), rots[:, 0])
    rots2 = rots.copy()
    rots2[:, 0] = turned
    cfg2 = ft.motion_config(rots2, trans, fps)
    np.testing.assert_allclose(cfg2[:, 3:], cfg[:, 3:], atol=1e-12)
    np.testing.assert_allclose(ft.dynamic_features(skel, cfg2, fps), dyn, atol=1e-12)


@pytest.mark.parametrize("j", [0, 1, 5])
def test_config_slices_tile_the_vector(j: int) -> None:
    s = ft.config_slice(j)
    assert s.stop - s.start == (7 if j == 0 else 3)
