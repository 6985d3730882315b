"""BVH writer: read-write-read round trips on real takes of both BVH families, channel layout
rules, continuous Euler angles, and rotations near gimbal lock."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import MOCAP, manifest_rows, mocap_path
from varimo.formats import continuous_euler, read_amc, read_bvh, resolve_channels, write_bvh
from varimo.runtime import rotations as rot
from varimo.runtime.kinematics import end_site_positions, forward_kinematics
from varimo.runtime.skeleton import Motion, Skeleton

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def _positions(m: Motion) -> np.ndarray:
    """Joint and end-site world positions (F, J + E, 3)."""
    pos, wr = forward_kinematics(m.skeleton, m.rotations, m.root_translation)
    return np.concatenate([pos, end_site_positions(m.skeleton, wr, pos)], axis=1)


def _assert_round_trip(a: Motion, b: Motion, tol_rel: float = 1e-6) -> float:
    assert a.skeleton.same_as(b.skeleton, tol=0.0) is None
    np.testing.assert_array_equal(a.skeleton.end_site_offsets, b.skeleton.end_site_offsets)
    assert b.n_frames == a.n_frames and b.fps == a.fps
    h = a.skeleton.height()
    err = float(np.abs(_positions(a) - _positions(b)).max()) / h
    assert err < tol_rel, f"joint positions differ by {err:.3g} of the skeleton height"
    return err


@pytest.mark.parametrize("family,take", [("cmu-daz-bvh/07", "07_01.bvh"),
                                         ("cmu-daz-bvh/09", "09_10.bvh"),
                                         ("cmu-3dsmax-bvh", "131_01.bvh"),
                                         ("cmu-3dsmax-bvh", "131_03.bvh")])
def test_round_trip_real_takes(tmp_path, family, take):
    src = mocap_path(*family.split("/"), take)
    unit = "inch/0.45" if "3dsmax" in family else "cm"
    a = read_bvh(src, unit=unit)
    b = read_bvh(write_bvh(a, tmp_path / take), unit=unit)
    # every frame to 1e-6 of the height: 6 decimals of degrees (<= 5e-7 deg per angle) along
    # chains of at most ~10 joints and ~2 m of lever arm give at most ~5e-7 of the height
    err = _assert_round_trip(a, b)
    assert b.skeleton.channels == a.skeleton.channels
    assert b.skeleton.source_unit == a.skeleton.source_unit
    print(f"{take}: round-trip joint error {err:.2e} of height")


BVH_FILES = [r["file"] for r in manifest_rows() if r["file"].endswith(".bvh")]


@pytest.mark.parametrize("file", BVH_FILES)
def test_round_trip_every_real_bvh_take(tmp_path, file):
    """Every BVH take of the manifest (33: Daz 43-joint and 3dsMax 31-joint), every frame."""
    a = read_bvh(MOCAP / file)
    b = read_bvh(write_bvh(a, tmp_path / "rt.bvh"))
    _assert_round_trip(a, b)
    assert b.skeleton.channels == a.skeleton.channels


def test_round_trip_of_an_amc_take(tmp_path):
    """An ASF/AMC take (inch/0.45 units, ZYX channel records) written as BVH and read back."""
    a = read_amc(mocap_path("cmu-asfamc", "07_02.amc"))
    b = read_bvh(write_bvh(a, tmp_path / "amc.bvh"), unit="inch/0.45")
    _assert_round_trip(a, b)


def test_round_trip_other_unit_and_channel_order(tmp_path):
    a = read_bvh(mocap_path("cmu-daz-bvh", "07", "07_02.bvh"))
    p = write_bvh(a, tmp_path / "m.bvh", channels="XYZ", unit="m")
    b = read_bvh(p, unit="m")
    _assert_round_trip(a, b)
    assert all(c[-3:] == ("Xrotation", "Yrotation", "Zrotation") for c in b.skeleton.channels)
    # the abdomen offset in metres, written with the digits that read back to the same float64
    line = p.read_text().splitlines()[7].split()
    assert line[0] == "OFFSET"
    np.testing.assert_allclose([float(x) for x in line[1:]], [0, 0.206881, -0.0073152],
                               rtol=1e-15)


def _toy_skeleton(channels=()) -> Skeleton:
    return Skeleton(names=("root", "a", "b"), parents=[-1, 0, 1],
                    offsets=[[0, 0.9, 0], [0, 0.2, 0.01], [0.3, 0, 0]],
                    end_site_parents=[2], end_site_offsets=[[0.1, 0, 0]], channels=channels)


def test_gimbal_lock_round_trip(tmp_path):
    """Rotations through and next to the singular middle angle of every order."""
    rng = np.random.default_rng(7)
    n = 60
    mids = 90.0 + np.concatenate([np.linspace(-1e-3, 1e-3, n // 2), np.linspace(-3, 3, n // 2)])
    for order in ORDERS:
        ang = np.stack([rng.uniform(-180, 180, n), mids * rng.choice([-1, 1], n),
                        rng.uniform(-180, 180, n)], axis=-1)
        q = rot.euler_to_quat(ang, order, degrees=True)
        rots = np.stack([q, q[::-1], rot.quat_identity((n,))], axis=1)
        m = Motion(_toy_skeleton(), fps=30, root_translation=rng.normal(size=(n, 3)),
                   rotations=rots)
        b = read_bvh(write_bvh(m, tmp_path / f"{order}.bvh", channels=order), unit="m")
        _assert_round_trip(m, b)
        # rotation angle between written and original rotations: 6 decimals of degrees, so
        # each angle is off by <= 5e-7 deg and the rotation by <= 1.5e-6 deg = 2.6e-8 rad
        d = rot.quat_mul(rot.quat_conj(m.rotations), b.rotations)
        angle = 2 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))
        assert angle.max() < 3e-8


def test_continuous_euler_removes_turns_and_branch_flips():
    t = np.linspace(0, 1, 400)
    for order in ORDERS:
        # a smooth path: two full turns about the first axis, a swing of the middle axis
        # through +-89 degrees, a slow turn about the last
        ang = np.stack([720 * t, 89 * np.sin(6 * t), -300 * t], axis=-1)
        q = rot.euler_to_quat(ang, order, degrees=True)
        raw = rot.quat_to_euler(q, order, degrees=True)
        assert np.abs(np.diff(raw, axis=0)).max() > 300  # the raw angles do wrap
        out = continuous_euler(raw, order)
        assert np.abs(np.diff(out, axis=0)).max() < 5.0  # ~2 deg per step on this path
        back = rot.euler_to_quat(out, order, degrees=True)
        assert np.abs(np.abs(np.sum(back * q, axis=-1)) - 1).max() < 1e-12  # same rotations
        np.testing.assert_allclose(out, ang + (out[0] - ang[0]), atol=1e-6)


@pytest.mark.parametrize("order", ORDERS)
def test_alternative_euler_triple_is_the_same_rotation(order):
    """(a, b, c) and (a + 180, 180 - b, c + 180) give one rotation for every order."""
    a = np.random.default_rng(3).uniform(-180, 180, size=(50, 3))
    alt = np.stack([a[:, 0] + 180, 180 - a[:, 1], a[:, 2] + 180], axis=-1)
    q1 = rot.euler_to_quat(a, order, degrees=True)
    q2 = rot.euler_to_quat(alt, order, degrees=True)
    assert np.abs(np.abs(np.sum(q1 * q2, axis=-1)) - 1).max() < 1e-12


def test_channel_layout_rules():
    skel = _toy_skeleton(channels=(("Yposition", "Xrotation"), ("Xrotation", "Zrotation"), ()))
    ch = resolve_channels(skel)
    # the root gets all three positions; incomplete rotation sets keep their axes first and
    # append the missing ones in Z, X, Y order; no rotation channels -> Z, X, Y
    assert ch[0] == ("Xposition", "Yposition", "Zposition", "Xrotation", "Zrotation", "Yrotation")
    assert ch[1] == ("Xrotation", "Zrotation", "Yrotation")
    assert ch[2] == ("Zrotation", "Xrotation", "Yrotation")
    assert resolve_channels(_toy_skeleton())[1] == ("Zrotation", "Xrotation", "Yrotation")
    by_name = resolve_channels(skel, {"b": ("Yrotation", "Xrotation", "Zrotation")})
    assert by_name[2] == ("Yrotation", "Xrotation", "Zrotation") and by_name[1] == ch[1]
    for bad in ({"b": ("Xrotation", "Yrotation")}, {"nope": ("Xrotation",)}, "XXY",
                [("Xrotation", "Yrotation", "Zrotation")] * 2,
                {"root": ("Xrotation", "Yrotation", "Zrotation")}):
        with pytest.raises(ValueError):
            resolve_channels(skel, bad)


def test_incomplete_source_channels_round_trip(tmp_path):
    """A joint read from 2 rotation channels is written with 3 and reads back the same."""
    rng = np.random.default_rng(11)
    n = 20
    ang = rng.uniform(-170, 170, size=(n, 2))
    q1 = rot.quat_mul(rot.quat_about_axis(0, np.deg2rad(ang[:, 0])),
                      rot.quat_about_axis(2, np.deg2rad(ang[:, 1])))
    skel = _toy_skeleton(channels=(("Xposition", "Yposition", "Zposition", "Zrotation",
                                    "Yrotation", "Xrotation"), ("Xrotation", "Zrotation"), ()))
    rots = np.stack([rot.quat_identity((n,)), q1, rot.quat_identity((n,))], axis=1)
    m = Motion(skel, fps=120, root_translation=np.zeros((n, 3)), rotations=rots)
    b = read_bvh(write_bvh(m, tmp_path / "x.bvh", unit="cm"))
    _assert_round_trip(m, b)


def test_non_root_position_channels_round_trip(tmp_path):
    skel = _toy_skeleton(channels=(
        ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
        ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
        ("Zrotation", "Xrotation", "Yrotation")))
    n = 5
    rots = rot.quat_normalize(np.random.default_rng(5).normal(size=(n, 3, 4)))
    m = Motion(skel, fps=24, root_translation=np.ones((n, 3)), rotations=rots)
    b = read_bvh(write_bvh(m, tmp_path / "p.bvh", unit="mm"), unit="mm")
    _assert_round_trip(m, b)
    assert b.skeleton.channels == skel.channels


def test_bad_precision(tmp_path):
    m = Motion(_toy_skeleton(), fps=30, root_translation=np.zeros((2, 3)),
               rotations=rot.quat_identity((2, 3)))
    for bad in (-1, 2.5, True, 99):
        with pytest.raises(ValueError):
            write_bvh(m, tmp_path / "x.bvh", precision=bad)
    # coarse precision is honoured (and then the round trip is only that good)
    text = write_bvh(m, tmp_path / "x.bvh", precision=2).read_text().splitlines()
    assert text[-1].split()[3] == "0.00"


@pytest.mark.parametrize("order", ORDERS)
def test_quat_to_euler_is_exact_near_gimbal_lock(order):
    """runtime.rotations.matrix_to_euler reproduces rotations to rounding error also within
    1e-12..1e-1 degrees of the lock and at it (the writer relies on it; an arcsin middle angle
    and a hard lock switch at 1 - 1e-10 lost up to 1.4e-5 rad there)."""
    rng = np.random.default_rng(17)
    delta = np.concatenate([[0.0], np.logspace(-12, -1, 40)])
    sign = rng.choice([-1.0, 1.0], delta.size)
    ang = np.stack([rng.uniform(-180, 180, delta.size), sign * (90.0 - delta),
                    rng.uniform(-180, 180, delta.size)], axis=-1)
    q = rot.euler_to_quat(ang, order, degrees=True)
    back = rot.euler_to_quat(rot.quat_to_euler(q, order, degrees=True), order, degrees=True)
    d = rot.quat_mul(rot.quat_conj(q), back)
    angle = 2 * np.arctan2(np.linalg.norm(d[..., 1:], axis=-1), np.abs(d[..., 0]))
    # a few double roundings of unit-size products, plus at most pi * 1e-12 where the last
    # angle is set to 0 by convention (within 1e-12 rad of the lock)
    assert angle.max() < 5e-12
