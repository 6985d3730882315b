"""Section 6 post-processing and its IK (runtime/ik.py, runtime/postprocess.py) against their
definitions: two-bone IK puts the ankle on reachable targets (easing in those near full
reach) and keeps every bone; the offline
foot cleanup holds a sliding contact still on the floor, keeps toes above it, and leaves
frames away from contacts bit for bit; the blend smooths jitter and stays continuous where
exponential maps wrap (a heading through 180 degrees, a joint turned by about pi)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.runtime.helpers import standing
from varimo.runtime import postprocess
from varimo.runtime import rotations as rot
from varimo.runtime.ik import SOFT_REACH, soft_reach, two_bone_ik
from varimo.runtime.kinematics import end_site_positions, forward_kinematics
from varimo.runtime.rotations import quat_about_axis, quat_apply, quat_mul


def test_two_bone_ik_reaches_targets_and_keeps_bones(crowd_model):
    m = crowd_model
    rots, root, lock, leg = standing(m)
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


def test_soft_reach_eases_a_target_in_towards_full_reach():
    length = 0.9
    d = np.linspace(0.5, 1.0, 5001)  # to 10 cm past full reach
    start = length * (1 - SOFT_REACH)
    for d0 in (0.6, start, 0.885, 0.895):  # the leg's own reach: inside and in the soft zone
        g = soft_reach(d, np.full_like(d, d0), length)
        p = max(start, d0)
        np.testing.assert_array_equal(g[d <= p], d[d <= p])  # exact up to the zone
        assert np.all(g < length) and np.all(np.diff(g) > 0)  # never straight, monotone
        # slope 1 where the zone begins, falling inside it (finite differences over the
        # 1e-4 m grid: the slope changes by 1e-4 / s there)
        slope = np.diff(g) / np.diff(d)
        k = np.searchsorted(d, p)
        assert abs(slope[k] - 1.0) < 1e-4 / (length - p) + 1e-9
        assert np.all(np.diff(slope[k:]) <= 1e-12)
        # a target where the ankle is gives the ankle's own reach
        np.testing.assert_allclose(soft_reach(np.array(d0), np.array(d0), length), d0,
                                   rtol=0, atol=0)
    np.testing.assert_array_equal(soft_reach(d, d, length, 0.0), d)


def test_a_leg_reaching_past_the_soft_zone_bends_no_faster_than_at_its_start():
    """A target swept out through full reach along a line: with the soft reach the knee's
    bend changes no faster per millimetre than where the zone begins; reached exactly (soft
    0) it straightens as fast as the law of cosines allows (the planted knee snap)."""
    n = 4001
    a, b, c, aw, bw, al, bl = _planar_leg(np.full(n, -40.0))  # a knee bent 40 degrees
    length = 0.9
    d = np.linspace(0.85, 0.92, n)
    target = a + d[:, None] * np.array([0.0, -1.0, 0.0])
    bend = np.tile([1.0, 0.0, 0.0], (n, 1))
    rate = {}
    for soft in (SOFT_REACH, 0.0):
        _, knee = two_bone_ik(a, b, c, target, aw, bw, al, bl, bend, soft=soft)
        angle = 2 * np.arccos(np.clip(np.abs(knee[:, 0]), 0, 1))
        rate[soft] = np.abs(np.diff(angle)) / np.diff(d)
    start = np.searchsorted(d, length * (1 - SOFT_REACH))
    assert rate[SOFT_REACH].max() <= 1.001 * rate[SOFT_REACH][start]
    assert rate[0.0].max() > 5 * rate[SOFT_REACH][start]


def _planar_leg(hyper_deg: np.ndarray):
    """A hip-knee-ankle chain along -y (bones 0.45 m), the knee bent by ``hyper_deg`` degrees
    (F,) backwards (negative: forwards, the toes along +z), all as world = local rotations."""
    a = np.zeros((len(hyper_deg), 3))
    # the thigh turned by +h/2 about x, the shank by -h relative to it: the knee moves to -z
    h = np.radians(hyper_deg)
    aw = quat_about_axis(0, 0.5 * h)
    bl = quat_about_axis(0, -h)
    bw = quat_mul(aw, bl)
    b = a + quat_apply(aw, np.array([0.0, -0.45, 0.0]))
    c = b + quat_apply(bw, np.array([0.0, -0.45, 0.0]))
    return a, b, c, aw, bw, aw.copy(), bl


def test_a_straight_or_hyperextended_knee_bends_towards_the_toes():
    """The sampled knee going from 3 degrees forward through straight to 3 degrees backward
    (a take-off); the target 5 cm nearer the hip needs ~30 degrees of flexion. Bent in the
    chain's own plane, the knee flipped from front to back in one frame (20-cm knee pops on
    HDM05 hops); with ``forward`` (the toes, +z) it stays in front and moves continuously,
    the ankle on its target, in both backends."""
    hyper = np.linspace(-3.0, 3.0, 61)
    a, b, c, aw, bw, al, bl = _planar_leg(hyper)
    target = a + np.array([0.0, -0.85, 0.0])
    fwd = np.broadcast_to([0.0, 0.0, 1.0], a.shape)
    bend = np.broadcast_to([1.0, 0.0, 0.0], a.shape)

    def knees(an, bn):
        knee = a + quat_apply(an, np.array([0.0, -0.45, 0.0]))  # hip's parent: identity
        ankle = knee + quat_apply(quat_mul(an, bn), np.array([0.0, -0.45, 0.0]))
        return knee, ankle

    plain = knees(*two_bone_ik(a, b, c, target, aw, bw, al, bl, bend))[0]
    assert plain[0, 2] > 0.1 and plain[-1, 2] < -0.1  # the flip this mends
    knee, ankle = knees(*two_bone_ik(a, b, c, target, aw, bw, al, bl, bend, fwd))
    np.testing.assert_allclose(ankle, target, atol=1e-9)
    assert np.all(knee[:, 2] > 0.1)  # in front: towards the toes
    # continuous: the sampled knee moves 0.1 degree a frame; 1 mm is far below a pop
    assert np.abs(np.diff(knee, axis=0)).max() < 1e-3
    try:
        from varimo.fast import feet as ff
    except ImportError:  # the compiled backend is optional
        return
    for k in range(len(hyper)):
        an, bn = ff._two_bone(tuple(a[k]), tuple(b[k]), tuple(c[k]), tuple(target[k]),
                              tuple(aw[k]), tuple(bw[k]), tuple(al[k]), tuple(bl[k]),
                              tuple(bend[k]), tuple(fwd[k]), *ff.feet_shape()[2:])
        want = two_bone_ik(a[k], b[k], c[k], target[k], aw[k], bw[k], al[k], bl[k],
                           bend[k], fwd[k])
        # 1e-9: the same terms through libm instead of NumPy's loops (test_compiled_frame)
        np.testing.assert_allclose(np.array(an), want[0], atol=1e-9)
        np.testing.assert_allclose(np.array(bn), want[1], atol=1e-9)


def test_prebend_leaves_clearly_bent_knees_and_toes_along_the_leg_alone():
    """Only a nearly straight knee is pre-bent: one bent 30 degrees away from where the toes
    point (toes turned out, a foot pointing down) keeps its own plane, as does any knee when
    the toes point along the leg; the turn tapers in between, so it never jumps."""
    from varimo.runtime.ik import FLIP, prebend

    a, b, c, aw, bw, al, bl = _planar_leg(np.array([-30.0, 1.0, 1.0]))
    fwd = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    c2, bw2, bl2 = prebend(a, b, c, bw, bl, fwd)
    np.testing.assert_array_equal(c2[:2], c[:2])  # bent away from the toes; toes down
    assert not np.allclose(c2[2], c[2])  # hyperextended 1 degree, toes ahead: pre-bent
    # the taper: the pre-bend shrinks to nothing between FLIP and 2 FLIP backwards
    hyper = np.degrees(np.linspace(FLIP, 2.2 * FLIP, 200))
    a, b, c, aw, bw, al, bl = _planar_leg(hyper)
    c2 = prebend(a, b, c, bw, bl, np.broadcast_to([0.0, 0.0, 1.0], a.shape))[0]
    moved = np.linalg.norm(c2 - c, axis=-1)
    assert moved[-1] == 0.0 and np.abs(np.diff(moved)).max() < 2e-3  # continuous


def test_clean_feet_holds_a_sliding_contact_and_leaves_the_rest(crowd_model):
    m = crowd_model
    rots, root, lock, leg = standing(m)
    f = 60
    trans = np.repeat(root[None], f, axis=1)  # (1, F, 3)
    t = np.arange(f)
    trans[0, :, 2] = 0.1 * t / m.fps  # the standing foot slides at 0.1 m/s (slow: contact)
    trans[0, 30:, 1] += 3 * m.contact_height  # then the body is lifted: no foot low
    r = np.repeat(rots[None], f, axis=1)  # (1, F, J, 4)
    legs = list(lock.legs)  # as the pipeline builds them: with their stance reach measured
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


def _steps_deg(q: np.ndarray) -> np.ndarray:
    """Rotation (degrees) between consecutive frames of quaternions (V, F, J, 4)."""
    rel = rot.quat_mul(rot.quat_conj(q[:, :-1]), q[:, 1:])
    return np.degrees(np.linalg.norm(rot.quat_to_expmap(rel), axis=-1))


def _apart_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation (degrees) between two sets of quaternions [..., 4]."""
    return np.degrees(np.linalg.norm(rot.quat_to_expmap(rot.quat_mul(rot.quat_conj(a), b)),
                                     axis=-1))


def _wrapping_clip(seed: int = 0, jitter_deg: float = 1.0):
    """Clean and jittered rotations (1, F, 3, 4) at 120 Hz whose exponential maps wrap: the
    root's heading swings through +-180 degrees (and spins through a full turn) with a 10
    degree tilt; joint 1 turns about a wandering axis by pi +- 0.3 rad, so its principal map
    flips to the opposite axis; joint 2 moves a little. ``jitter_deg``: white noise per axis
    and frame, as independent per-frame draws leave it. Quaternion signs are random."""
    rng = np.random.default_rng(seed)
    fps, f = 120.0, 480
    t = np.arange(f) / fps
    heading = np.pi + np.radians(120.0) * np.sin(np.pi * t) + np.where(t > 2.0, 2 * np.pi * (
        t - 2.0) / 2.0, 0.0)  # a swing through 180 degrees, then one full turn in 2 s
    root = rot.quat_mul(rot.quat_from_yaw(heading), rot.quat_about_axis(0, np.radians(10.0)))
    axis = np.stack([np.cos(0.5 * t), 0.3 * np.sin(t), np.sin(0.5 * t)], axis=-1)
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    twist = rot.quat_from_axis_angle(axis, np.pi + 0.3 * np.sin(2 * np.pi * t))
    small = rot.expmap_to_quat(0.3 * np.stack([np.sin(3 * t), np.cos(2 * t), 0 * t], -1))
    clean = np.stack([root, twist, small], axis=1)[None]  # (1, F, 3, 4)
    noise = rot.expmap_to_quat(np.radians(jitter_deg) * rng.standard_normal(clean.shape[:-1]
                                                                            + (3,)))
    noisy = rot.quat_mul(clean, noise)
    noisy *= rng.choice([-1.0, 1.0], size=noisy.shape[:-1] + (1,))
    trans = np.zeros(clean.shape[:2] + (3,))
    return fps, clean, noisy, trans


def test_blend_is_continuous_through_the_heading_and_expmap_wraps():
    fps, clean, noisy, trans = _wrapping_clip()
    # the clip does cross the wraps: the root's heading passes +-180 degrees and joint 1's
    # principal exponential map flips to the opposite axis (angle through pi)
    yaw = rot.quat_yaw(clean[0, :, 0])
    assert np.any(np.abs(np.diff(yaw)) > np.pi)
    ex = rot.quat_to_expmap(clean[0, :, 1])
    assert np.any(np.sum(ex[1:] * ex[:-1], axis=-1) < 0)
    _, out = postprocess.blend(trans, noisy, fps)
    # Continuity: away from normalisation the blended step is a kernel-weighted mean of the
    # input's steps, so it cannot exceed the largest input step (here 1-degree jitter plus
    # the motion: about 7 degrees); renormalising the chordal mean lengthens it by at most
    # 1/cos(half the spread under the kernel), under 2 % for 0.06 s of this motion. The
    # exponential-map smoothing failed this by turning through ~180 degrees in a few frames.
    assert _steps_deg(out).max() <= 1.02 * _steps_deg(noisy).max()
    # and it stays on the motion: away from the ends (which the odd reflection keeps as they
    # are, jitter included) the residual noise (1 degree per axis times the kernel's l2 norm,
    # 0.34 for sigma 2.4 frames: an angle of 1.4 degrees is 4 of its standard deviations) plus
    # the smoothing's lag on the curves (sigma^2 / 2 times the turn's acceleration: 0.24
    # degrees at the swing's peak) stays under 2 degrees on every frame; a wrapped blend is
    # tens of degrees off
    r = int(np.ceil(3 * 0.02 * fps))
    assert _apart_deg(out, clean)[:, r:-r].max() < 2.0


def test_blend_removes_jitter():
    fps, clean, noisy, trans = _wrapping_clip(seed=1)
    _, out = postprocess.blend(trans, noisy, fps)
    # Jitter is the part the motion does not explain: per frame, the rotation from the clean
    # pose. A Gaussian of sigma 2.4 frames passes white noise with gain ||k||_2 = 0.34;
    # below 0.5 leaves room for the lag and the unsmoothed end frames, and still fails an
    # identity (1) or a kernel of under a frame (sigma 0.9 frames: 0.56).
    before = np.sqrt(np.mean(_apart_deg(noisy, clean) ** 2))
    after = np.sqrt(np.mean(_apart_deg(out, clean) ** 2))
    assert after < 0.5 * before, (before, after)
    # the root path is smoothed as before: a straight line stays straight
    line = np.zeros((1, 50, 3))
    line[0, :, 2] = np.linspace(0.0, 1.0, 50)
    tr, _ = postprocess.blend(line, noisy[:, :50], fps)
    np.testing.assert_allclose(tr, line, atol=1e-12)


def test_blend_does_not_spin_the_bundled_models_variant(sample_model):
    """Issue 16's reproduction: where a variant's heading crosses +-180 degrees, the old blend
    averaged exponential maps across the wrap and spun the hip a full turn in 0.1 s. A variant
    of the bundled model is turned about the vertical by a growing angle (a walk circling once
    in 9.4 s, as a steered agent may), so its heading crosses the wrap whatever the model
    samples; the blended root must stay with the unsmoothed one."""
    m = sample_model
    raw = m.sample(1, 1130, seed=1, first_agent=3, smooth=False, feet=False)
    turn = rot.quat_from_yaw(np.linspace(0.0, 2 * np.pi, 1130))
    rots = raw.rotations.copy()
    rots[0, :, 0] = rot.quat_mul(turn, rots[0, :, 0])
    _, out = postprocess.blend(raw.root_translation, rots, m.fps)
    # the root's exponential map is re-parameterised across the wrap (what broke the old blend)
    ex = rot.expmap_continuous(rot.quat_to_expmap(rots[0, :, 0]))
    assert np.linalg.norm(np.diff(ex, axis=0), axis=-1).max() > np.pi
    # the blended root stays within 3 degrees of the unsmoothed one: the smoothing window
    # lags a turn of 0.32 degrees a frame by a few frames (1.6 measured); the old blend was
    # 150 degrees off here
    apart = 2 * np.arccos(np.clip(np.abs((out[0, :, 0] * rots[0, :, 0]).sum(-1)), 0, 1))
    assert np.degrees(apart[5:-5]).max() < 3.0, np.degrees(apart).max()
    # and no joint turns faster per frame than in the unsmoothed clip (a weighted mean of its
    # steps; 2 % for renormalisation, as in the synthetic test)
    assert _steps_deg(out).max() <= 1.02 * _steps_deg(raw.rotations).max()


def _foot_leg():
    from varimo.runtime.skeleton import Skeleton

    skel = Skeleton(names=["hip", "knee", "ankle", "toe"], parents=[-1, 0, 1, 2],
                    offsets=np.array([[0, 1.0, 0], [0, -0.45, 0], [0, -0.45, 0],
                                      [0, -0.05, 0.12]]))
    leg = postprocess.Leg(hip=0, knee=1, ankle=2, rest_height=0.05)
    off = postprocess.toe_offset(skel, 2)
    return skel, leg, off, np.arctan2(-off[1], off[2])  # the toe's angle below horizontal


def test_a_toe_lifted_through_the_vertical_does_not_flip():
    """A foot pointing straight down into the floor (on tiptoe, as hop variants do) stands on
    its toe, the ankle raised; as the sampled toe passes the vertical, from a little forward
    to a little back, the toe must move a little, not swing from front to back (it did: 13 cm
    in one frame on an HDM05 hop)."""
    skel, leg, off, rest_pitch = _foot_leg()
    pitches = np.radians(np.linspace(85.0, 95.0, 41)) - rest_pitch
    feet = rot.quat_about_axis(0, pitches)[:, None]  # (F, 1, 4) about +x: toe goes down
    ankle = np.array([[[0.0, 0.08, 0.0]]]).repeat(len(pitches), axis=0)  # toe would be under
    target, lifted = postprocess._lift_toe(skel, [leg], ankle, feet)
    toe = target + rot.quat_apply(lifted, off)
    assert np.all(toe[..., 1] >= -1e-9)  # on or above the floor
    np.testing.assert_array_equal(lifted, feet)  # steep: the foot keeps its orientation
    step = np.linalg.norm(np.diff(toe[:, 0], axis=0), axis=-1)
    raw = ankle + rot.quat_apply(feet, off)
    # each step of the lifted toe no bigger than the raw toe's own (0.25 degrees of a 13-cm
    # foot: 0.6 mm) times a margin for the flattening's lever; the flip was 2 x 6 cm
    assert step.max() < 10 * np.linalg.norm(np.diff(raw[:, 0], axis=0), axis=-1).max()


@pytest.mark.parametrize("pitch_deg", [20.0, 60.0, 75.0, 85.0])
def test_the_toe_moves_continuously_as_the_ankle_rises_off_the_floor(pitch_deg):
    """A foot pitched down while its ankle rises (a push-off) must not pop when its toe comes
    clear of the floor: pitching a steep foot up onto the floor and then letting it go dropped
    the toe back by up to its length in one frame (18 cm on HDM05 hops). Flat feet (20 deg)
    are pitched up, steep ones (75, 85) raised, 60 deg blends the two."""
    skel, leg, off, rest_pitch = _foot_leg()
    length = np.linalg.norm(off)
    foot = rot.quat_about_axis(0, np.radians(pitch_deg) - rest_pitch)[None, None]
    heights = np.linspace(0.0, length + 0.02, 2001)  # 0.07 mm a step
    ankle = np.zeros((len(heights), 1, 3))
    ankle[:, 0, 1] = heights
    target, lifted = postprocess._lift_toe(skel, [leg], ankle,
                                           np.repeat(foot, len(heights), axis=0))
    toe = target + rot.quat_apply(lifted, off)
    assert np.all(toe[..., 1] >= -1e-9)
    step = np.linalg.norm(np.diff(toe[:, 0], axis=0), axis=-1)
    # a continuous map moves the toe by about the ankle's step (0.07 mm) times a lever of a
    # few; a pop is centimetres
    assert step.max() < 20 * (heights[1] - heights[0]), step.max()
    if pitch_deg <= 20.0:  # flat: pitched up, the ankle where it was meant to be
        np.testing.assert_array_equal(target, ankle)
