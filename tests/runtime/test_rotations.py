"""Rotation conversions against SciPy's Rotation (the reference), on random and edge cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as R

from varimo.runtime import rotations as rot

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]
# Float64 round-off through a handful of trig calls: 1e-12 is ~1e4 ulps of headroom.
TOL = 1e-12


def _random_quats(n: int, seed: int = 0) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _edge_quats() -> np.ndarray:
    """Identity, rotations by pi about each axis and a diagonal, tiny angles, near-pi."""
    axes = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1] / np.sqrt(3)])
    angles = [0.0, np.pi, np.pi - 1e-9, 1e-10, -np.pi / 2, np.pi / 2]
    return np.array([rot.quat_from_axis_angle(a, t) for a in axes for t in angles])


def _same_rotation(q1: np.ndarray, q2: np.ndarray) -> float:
    """Largest 1 - |<q1, q2>| (0 when the quaternions give the same rotation)."""
    return float(np.max(1.0 - np.abs(np.sum(q1 * q2, axis=-1))))


def _to_scipy(q: np.ndarray) -> R:
    return R.from_quat(q[..., [1, 2, 3, 0]])


@pytest.mark.parametrize("q", [_random_quats(500), _edge_quats()], ids=["random", "edge"])
def test_matrix_conversions_match_scipy(q: np.ndarray) -> None:
    np.testing.assert_allclose(rot.quat_to_matrix(q), _to_scipy(q).as_matrix(), atol=TOL)
    back = rot.matrix_to_quat(_to_scipy(q).as_matrix())
    assert _same_rotation(back, q) < TOL
    assert np.all(back[..., 0] >= 0)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.filterwarnings("ignore:Gimbal lock detected")
def test_euler_matches_scipy(order: str) -> None:
    q = np.concatenate([_random_quats(300, seed=1), _edge_quats()])
    ours = rot.quat_to_euler(q, order)
    ref = _to_scipy(q).as_euler(order)
    # Away from gimbal lock the angles themselves agree; everywhere the rotation round-trips.
    free = np.abs(np.abs(ref[:, 1]) - np.pi / 2) > 1e-3
    d = np.angle(np.exp(1j * (ours[free] - ref[free])))  # compare angles modulo 2 pi
    assert np.abs(d).max() < 1e-9
    assert _same_rotation(rot.euler_to_quat(ours, order), q) < TOL
    angles = np.random.default_rng(2).uniform(-np.pi, np.pi, size=(200, 3))
    np.testing.assert_allclose(
        rot.quat_to_matrix(rot.euler_to_quat(angles, order)),
        R.from_euler(order, angles).as_matrix(), atol=TOL)


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("middle", [np.pi / 2, -np.pi / 2])
def test_euler_gimbal_lock_round_trips(order: str, middle: float) -> None:
    angles = np.array([[0.3, middle, -0.7], [1.2, middle, 0.4], [-2.0, middle, 2.5]])
    q = rot.euler_to_quat(angles, order)
    back = rot.quat_to_euler(q, order)
    assert np.allclose(back[:, 2], 0.0)  # the documented convention at lock
    assert _same_rotation(rot.euler_to_quat(back, order), q) < 1e-10


def test_euler_degrees_and_bad_order() -> None:
    q = rot.euler_to_quat(np.array([90.0, 0.0, 0.0]), "ZXY", degrees=True)
    assert _same_rotation(q, rot.quat_about_axis(2, np.pi / 2)) < TOL
    with pytest.raises(ValueError, match="three distinct axes"):
        rot.euler_to_quat(np.zeros(3), "XXY")


def test_expmap_matches_scipy() -> None:
    v = np.random.default_rng(3).normal(size=(500, 3)) * 1.5
    v = np.concatenate([v, np.zeros((1, 3)), [[1e-12, 0, 0]], [[np.pi, 0, 0]]])
    q = rot.expmap_to_quat(v)
    assert _same_rotation(q, _to_scipy(q).as_quat()[..., [3, 0, 1, 2]]) < TOL
    assert _same_rotation(q, R.from_rotvec(v).as_quat()[..., [3, 0, 1, 2]]) < TOL
    qs = _random_quats(500, seed=4)
    np.testing.assert_allclose(rot.quat_to_expmap(qs), _to_scipy(qs).as_rotvec(), atol=1e-10)
    assert np.all(np.linalg.norm(rot.quat_to_expmap(qs), axis=-1) <= np.pi + 1e-12)


def test_expmap_reparameterize_keeps_rotation_and_bounds_angle() -> None:
    v = np.random.default_rng(5).normal(size=(300, 3)) * 6.0
    w = rot.expmap_reparameterize(v)
    assert np.all(np.linalg.norm(w, axis=-1) <= np.pi + 1e-12)
    assert _same_rotation(rot.expmap_to_quat(w), rot.expmap_to_quat(v)) < 1e-10


def test_expmap_continuity_removes_two_pi_jumps() -> None:
    # A rotation about a fixed axis sweeping past pi: the log map flips sign there.
    angles = np.linspace(0.0, np.pi + 0.45, 400)
    axis = np.array([0.3, -0.5, 0.81])
    axis /= np.linalg.norm(axis)
    q = rot.quat_from_axis_angle(axis, angles)
    raw = rot.quat_to_expmap(q)
    assert np.abs(np.diff(raw, axis=0)).max() > 5.0  # the jump that ruins a GP target
    smooth = rot.expmap_continuous(raw)
    assert np.abs(np.diff(smooth, axis=0)).max() < 0.05
    np.testing.assert_allclose(smooth, axis * angles[:, None], atol=1e-9)
    assert _same_rotation(rot.expmap_to_quat(smooth), q) < 1e-10


def test_expmap_continuity_resets_beyond_pi_and_after_glitches() -> None:
    axis = np.array([0.0, 1.0, 0.0])
    angles = np.linspace(0.0, 2.5 * np.pi, 500)
    q = rot.quat_from_axis_angle(axis, angles)
    smooth = rot.expmap_continuous(rot.quat_to_expmap(q))
    jumps = np.linalg.norm(np.diff(smooth, axis=0), axis=-1)
    assert (jumps > 1.0).sum() == 1  # one Grassia reset, at pi + 0.5
    assert np.linalg.norm(smooth, axis=-1).max() <= np.pi + 0.5 + 0.02
    # a one-frame 170 degree glitch restarts from the principal map instead of staying far
    qs = rot.quat_from_axis_angle(axis, np.r_[np.full(5, 0.2), np.full(5, 0.2 + 2.97)])
    out = rot.expmap_continuous(rot.quat_to_expmap(qs))
    np.testing.assert_allclose(out[5:], rot.quat_to_expmap(qs[5:]), atol=1e-12)
    assert _same_rotation(rot.expmap_to_quat(smooth), q) < 1e-10


def test_quat_mul_apply_and_slerp() -> None:
    a, b = _random_quats(100, 6), _random_quats(100, 7)
    ref = (_to_scipy(a) * _to_scipy(b)).as_quat()[..., [3, 0, 1, 2]]
    assert _same_rotation(rot.quat_mul(a, b), ref) < TOL
    v = np.random.default_rng(8).normal(size=(100, 3))
    np.testing.assert_allclose(rot.quat_apply(a, v), _to_scipy(a).apply(v), atol=TOL)
    mid = rot.quat_slerp(a, b, 0.5)
    # the midpoint is half way: equal angles to both ends
    da = np.abs(np.sum(mid * a, axis=-1))
    db = np.abs(np.sum(mid * b, axis=-1))
    np.testing.assert_allclose(da, db, atol=1e-10)
    assert _same_rotation(rot.quat_slerp(a, b, 0.0), a) < TOL
    assert _same_rotation(rot.quat_slerp(a, b, 1.0), b) < TOL


def test_quat_continuous_and_yaw() -> None:
    q = _random_quats(50, 9)
    signs = np.where(np.random.default_rng(10).random(50) < 0.5, -1.0, 1.0)[:, None]
    c = rot.quat_continuous(q * signs)
    assert _same_rotation(c, q) < TOL
    yaw = np.linspace(-3.0, 3.0, 13)
    np.testing.assert_allclose(rot.quat_yaw(rot.quat_from_yaw(yaw)), yaw, atol=1e-12)
