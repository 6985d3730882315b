"""Section 6 post-processing and its IK (runtime/ik.py, runtime/postprocess.py) against their
definitions: two-bone IK puts the ankle on reachable targets and keeps every bone; the offline
foot cleanup holds a sliding contact still on the floor, keeps toes above it, and leaves
frames away from contacts bit for bit."""

from __future__ import annotations

import numpy as np

from tests.runtime.test_crowd import crowd_model, crowd_model_path  # noqa: F401
from tests.runtime.test_footlock import _standing
from varimo.runtime import postprocess
from varimo.runtime.ik import two_bone_ik
from varimo.runtime.kinematics import end_site_positions, forward_kinematics
from varimo.runtime.rotations import quat_apply


def test_two_bone_ik_reaches_targets_and_keeps_bones(crowd_model):  # noqa: F811
    m = crowd_model
    rots, root, lock, leg = _standing(m)
    rng = np.random.default_rng(0)
    n = 50
    rots = np.repeat(rots, n, axis=0)
    root = np.repeat(root, n, axis=0)
    pos, wr = forward_kinematics(m.skeleton, rots, root)
    hip, knee, ankle = pos[:, leg.hip], pos[:, leg.knee], pos[:, leg.ankle]
    reach = np.linalg.norm(m.skeleton.offsets[leg.knee]) + np.linalg.norm(
        m.skeleton.offsets[leg.ankle])
    # targets within the leg's reach (between 30 % and 95 % of full extension) in any direction
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    target = hip + d * reach * rng.uniform(0.3, 0.95, (n, 1))
    bend = quat_apply(wr[:, leg.hip], np.array([1.0, 0.0, 0.0]))
    a, b = two_bone_ik(hip, knee, ankle, target, wr[:, leg.hip], wr[:, leg.knee],
                       rots[:, leg.hip], rots[:, leg.knee], bend)
    out = rots.copy()
    out[:, leg.hip], out[:, leg.knee] = a, b
    p2, _ = forward_kinematics(m.skeleton, out, root)
    np.testing.assert_allclose(p2[:, leg.ankle], target, atol=1e-9)
    np.testing.assert_allclose(p2[:, leg.hip], hip, atol=1e-12)  # the hip itself stays
    bones = np.linalg.norm(p2[:, 1:] - p2[:, m.skeleton.parents[1:]], axis=-1)
    np.testing.assert_allclose(bones, np.broadcast_to(
        np.linalg.norm(m.skeleton.offsets[1:], axis=-1), bones.shape), atol=1e-9)
    # out of reach: the leg straightens towards the target (ankle on the hip-target line)
    far = hip + d * reach * 1.5
    a, b = two_bone_ik(hip, knee, ankle, far, wr[:, leg.hip], wr[:, leg.knee],
                       rots[:, leg.hip], rots[:, leg.knee], bend)
    out[:, leg.hip], out[:, leg.knee] = a, b
    p3, _ = forward_kinematics(m.skeleton, out, root)
    got = (p3[:, leg.ankle] - hip) / np.linalg.norm(p3[:, leg.ankle] - hip, axis=1)[:, None]
    np.testing.assert_allclose(got, d, atol=1e-6)


def test_clean_feet_holds_a_sliding_contact_and_leaves_the_rest(crowd_model):  # noqa: F811
    m = crowd_model
    rots, root, lock, leg = _standing(m)
    f = 60
    trans = np.repeat(root[None], f, axis=1)  # (1, F, 3)
    t = np.arange(f)
    trans[0, :, 2] = 0.1 * t / m.fps  # the standing foot slides at 0.1 m/s (slow: contact)
    trans[0, 30:, 1] += 3 * m.contact_height  # then the body is lifted: no foot low
    r = np.repeat(rots[None], f, axis=1)  # (1, F, J, 4)
    legs = postprocess.legs_of(m.skeleton, m.feet, m.foot_rest_height)
    out = postprocess.clean_feet(m.skeleton, legs, trans, r, m.fps, m.contact_height,
                                 m.contact_speed)
    pos, wr = forward_kinematics(m.skeleton, out, trans)
    ank = pos[0, :, leg.ankle]
    # locked where it landed, on the floor, for the whole contact (frames 0-29)
    np.testing.assert_allclose(ank[:30], np.broadcast_to(ank[0], (30, 3)), atol=1e-9)
    np.testing.assert_allclose(ank[:30, 1], leg.rest_height, atol=1e-9)
    # the ramp out lasts blend_s (0.05 s = 2 frames at 30 Hz); afterwards the sampled frames
    nb = max(int(round(0.05 * m.fps)), 1)
    np.testing.assert_array_equal(out[0, 30 + nb:], r[0, 30 + nb:])
    # toes never below the floor
    ends = end_site_positions(m.skeleton, wr, pos)
    tips = [e for e, p in enumerate(m.skeleton.end_site_parents) if p in m.feet]
    assert ends[..., tips, 1].min() >= -1e-9
