"""Reference rotations for the config's exponential maps (``runtime/recentre.py``): the mean
rotation, which joints are recentred, the round trip through the config, the model file, and
both backends' pose. Synthetic rotations for the maths; the HDM05 wrist (a half turn at rest)
is in ``tests/trainer/test_recentre_real.py``.

Tolerances: 1e-12 where the same rotation goes through a few products and a log/exp pair of
order-1 values (a few ulps each); 1e-9 between backends (``test_compiled_frame``'s reason).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from tests.runtime.hostile_files import SAMPLE, members, npy, refused, zip_members
from varimo.runtime import features as ft
from varimo.runtime import rotations as rot
from varimo.runtime.model import load
from varimo.runtime.plan import Plan
from varimo.runtime.recentre import recentre_reference, recentred_joints


def _about_x(angles: np.ndarray) -> np.ndarray:
    return rot.quat_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.asarray(angles))


def _same_rotation(a: np.ndarray, b: np.ndarray, tol: float) -> None:
    np.testing.assert_allclose(np.abs(np.sum(a * b, axis=-1)), 1.0, atol=tol, rtol=0)


def test_quat_mean_of_symmetric_spread_is_its_centre_and_ignores_signs():
    q = _about_x(2.8 + np.array([-0.3, -0.1, 0.1, 0.3]))
    want = _about_x(np.array(2.8))
    _same_rotation(rot.quat_mean(q), want, 1e-12)
    q[1::2] *= -1.0  # the same rotations
    _same_rotation(rot.quat_mean(q), want, 1e-12)
    assert rot.quat_mean(q)[0] >= 0


def _hovering_at_pi(f: int = 200, j: int = 4) -> np.ndarray:
    """(F, J, 4): joint 2 swings about a half turn (2.8 to 3.5 rad about x, through pi),
    joint 1 between 0 and 0.6 rad, the others still."""
    t = np.linspace(0, 4 * np.pi, f)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (f, j, 1))
    q[:, 1] = _about_x(0.3 + 0.3 * np.sin(t))
    q[:, 2] = _about_x(3.15 + 0.35 * np.sin(t))
    return q


def test_auto_recentres_only_the_joint_near_pi_and_all_every_joint_but_the_root():
    q = _hovering_at_pi()
    assert recentre_reference(q, "none") is None
    assert list(recentred_joints(recentre_reference(q, "auto"))) == [2]
    # joint 3 never moves: its mean is the identity, so it stays as it was
    assert list(recentred_joints(recentre_reference(q, "all"))) == [1, 2]
    assert recentre_reference(q[:, [0, 1]], "auto") is None  # nothing near pi
    # a joint whose takes turn it all the way round (HDM05 actor bk's right wrist: 0 to a
    # half turn either way) has no centre: measured from its mean it still reaches pi, so
    # auto leaves it
    split = q.copy()
    split[:, 3] = _about_x(np.linspace(-3.1, 3.1, len(q)))
    assert list(recentred_joints(recentre_reference(split, "auto"))) == [2]
    with pytest.raises(ValueError, match="'none', 'auto' or 'all'; got 'some'"):
        recentre_reference(q, "some")


def test_config_round_trip_with_a_reference_and_small_continuous_maps():
    q = _hovering_at_pi()
    f = q.shape[0]
    trans = np.zeros((f, 3))
    trans[:, 1] = 1.0
    ref = recentre_reference(q, "auto")
    cfg = ft.motion_config(q, trans, 120.0, reference=ref)
    back, _ = ft.config_to_pose(cfg, q.shape[1], ref)
    _same_rotation(back[:, 1:], q[:, 1:], 1e-12)
    wrist = cfg[:, ft.config_slice(2)]
    assert np.abs(wrist).max() < 0.36  # the swing about the mean, 0.35 rad
    # smooth: the swing's largest step is 0.35 rad x 4 pi / 199 frames = 0.0221
    assert np.abs(np.diff(wrist, axis=0)).max() < 0.0222
    # the failure it mends: measured from the identity, a take that starts just past the half
    # turn stays on the other branch of the map (about -x), one that starts just before it on
    # +x, and the mean of their maps, what a cycle or a GP's prior mean is, is no rotation the
    # takes hold (all 2.65 rad or more): here near 0
    other = q.copy()
    other[:, 2] = _about_x(3.0 + 0.35 * np.sin(np.linspace(0, 4 * np.pi, f)))
    both = np.concatenate([q, other])
    plain = np.concatenate([ft.motion_config(x, trans, 120.0) for x in (q, other)])
    assert np.linalg.norm(plain[:, ft.config_slice(2)].mean(0)) < 1.0
    ref = recentre_reference(both, "auto")
    cfg = np.concatenate([ft.motion_config(x, trans, 120.0, reference=ref) for x in (q, other)])
    mean, _ = ft.config_to_pose(cfg.mean(0), q.shape[1], ref)
    angle = 2 * np.arccos(abs(mean[2, 0]))
    assert 2.65 < angle <= np.pi


def _with_reference(tmp_path, ref: np.ndarray):
    m = members()
    m["config/reference.npy"] = npy(ref)
    return zip_members(tmp_path / "ref.npz", m)


def test_the_model_file_keeps_the_reference_and_refuses_broken_ones(tmp_path):
    base = load(SAMPLE)
    assert base.reference is None  # files before the reference: the identity
    j = base.n_joints
    ref = np.tile([1.0, 0.0, 0.0, 0.0], (j, 1))
    ref[5] = _about_x(np.array(2.9))
    got = load(_with_reference(tmp_path, ref))
    np.testing.assert_array_equal(got.reference, ref)
    assert list(recentred_joints(got.reference)) == [5]
    bad = ref.copy()
    bad[5] *= 0.9
    refused(_with_reference(tmp_path, bad), r"config/reference.*unit quaternions")
    refused(_with_reference(tmp_path, ref[:-1]), r"config/reference.*shape")


def test_pose_measures_recentred_joints_from_their_reference_in_both_backends(sample_model):
    pytest.importorskip("numba", reason="the compiled backend needs numba")
    j = sample_model.n_joints
    ref = np.tile([1.0, 0.0, 0.0, 0.0], (j, 1))
    knee = sample_model.skeleton.names.index("lShin")
    ref[knee] = rot.quat_normalize(np.array([0.2, 0.9, -0.3, 0.2]))
    model = dataclasses.replace(sample_model, reference=ref)
    cfg = np.tile(sample_model.config_mean, (3, 1))
    cfg[:, ft.config_slice(knee)] += [[0.0, 0.0, 0.0], [0.1, -0.2, 0.3], [1.0, 0.5, 0.0]]
    pn = Plan.build(model, backend="numpy")
    pc = Plan.build(model, backend="compiled")
    qn, posn = pn.pose(cfg)
    qc, posc = pc.pose(cfg)
    np.testing.assert_allclose(qc, qn, atol=1e-9, rtol=0)
    np.testing.assert_allclose(posc, posn, atol=1e-9, rtol=0)
    plain, _ = ft.config_to_pose(cfg, j)
    want = rot.quat_mul(ref[knee], plain[:, knee])
    np.testing.assert_allclose(qn[:, knee], want, atol=1e-12, rtol=0)
    others = np.arange(j) != knee
    np.testing.assert_array_equal(qn[:, others], plain[:, others])  # untouched, same bits
