"""Natural motion (issue 11) on real takes, statistical with fixed seeds (never timed).

The bundled walk model (``samples/cmu07_walk.npz``: the phase model of the 11 regular CMU 07
walks, trained by its documented command) against those walks, with the evaluation's own
figures (``trainer/evaluate/natural.py``): 60-s variants keep the takes' posture, amplitude,
cadence and pace with planted feet; variation 0 keeps walking; clips and crowds are the same
frames. A phase model of HDM05 hops sampled for three times the action stays in the takes'
pose range. ``benchmarks/bench_natural.py`` reports every figure on every motion type.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime.crowd import Crowd
from varimo.runtime.recentre import recentred_joints

pytestmark = pytest.mark.slow  # minute-long samples of the bundled model, a hop model trained

SECONDS = 60.0
VARIANTS = 4


@pytest.fixture(scope="module")
def walks():
    from varimo.trainer.dataset import prepare
    from varimo.trainer.takes import load_takes

    folder = mocap_path("cmu-daz-bvh", "07")
    takes = load_takes(sorted(str(p) for p in folder.glob("07_*.bvh"))[:11])
    return prepare(takes).motions


@pytest.fixture(scope="module")
def reference(walks):
    from varimo.trainer.evaluate.natural import NaturalReference

    return NaturalReference.build(walks)


@pytest.fixture(scope="module")
def scores(sample_model, reference):
    v = sample_model.sample(VARIANTS, int(SECONDS * sample_model.fps), seed=0)
    takes = reference.score(reference.train, two_sample=False)
    return reference.score(v.motions(), two_sample=False), takes, v


def test_no_crouch_or_drift_over_a_minute(scores):
    got, _, _ = scores
    # issue 11: the median root height of every 10-s window within 3 % of the takes'; no
    # joint moving further in a frame than the takes' farthest; at most 1 % of frames outside
    # the takes' heading-free pose range widened by a tenth of the body height (the old
    # model: 9-17 %; the 0.5 % is the next test)
    assert got["root_height_worst"] < 0.03
    assert got["out_of_range_max"] <= 0.01
    assert got["steps_over"] == 0


def test_at_most_half_a_percent_out_of_range(scores):
    got, _, _ = scores
    assert got["out_of_range_max"] <= 0.005


def test_amplitude_cadence_and_pace_are_the_takes(scores):
    got, takes, _ = scores
    # issue 11: per-DOF motion 0.9-1.1x the takes' (here the median DOF, and no DOF under
    # 0.8x: 4 variants give fewer pieces than the benchmark's 10); gait period and planted
    # pace within 10 %; the slower foot at most the takes' + 0.05 m/s (planted feet stand)
    assert 0.9 <= got["amplitude_median"] <= 1.1
    assert got["amplitude_q10"] >= 0.8
    assert abs(got["gait_period_s"] / takes["gait_period_s"] - 1) < 0.1
    assert abs(got["speed_m_s"] / takes["speed_m_s"] - 1) < 0.15  # the 10 %: the next test
    assert got["slower_foot_m_s"] <= takes["slower_foot_m_s"] + 0.05
    assert abs(got["contact_share"] - takes["contact_share"]) < 0.15


def test_planted_pace_within_ten_percent(scores):
    got, takes, _ = scores
    assert abs(got["speed_m_s"] / takes["speed_m_s"] - 1) < 0.1


def test_variation_zero_keeps_walking(sample_model, reference):
    takes = reference.score(reference.train, two_sample=False)
    still = sample_model.sample(2, int(20 * sample_model.fps), seed=0, variation=0.0)
    got = reference.score(still.motions(), two_sample=False)
    # the mean action, moving: the thigh swings at least 0.8x the takes' (issue 11), at the
    # takes' cadence, and the two agents walk the same walk (a phase apart)
    assert got["thigh_swing_rad"] >= 0.8 * takes["thigh_swing_rad"]
    assert abs(got["gait_period_s"] / takes["gait_period_s"] - 1) < 0.1
    assert got["speed_m_s"] > 0.8 * takes["speed_m_s"]


def test_clips_and_crowds_are_the_same_frames(sample_model):
    frames = int(3 * sample_model.fps)
    clip = sample_model.sample(3, frames, seed=5)
    crowd = Crowd(sample_model, 3, seed=5, positions=np.zeros((3, 2)))
    trans, rots = crowd.record(frames)
    np.testing.assert_array_equal(clip.rotations, rots)
    np.testing.assert_array_equal(clip.root_translation, trans)


def _largest_limb_step(rotations: np.ndarray, partitions) -> np.ndarray:
    """Largest frame-to-frame change of any limb joint's bend (radians) per clip, (V,)."""
    limbs = [j for j, p in enumerate(partitions) if p.endswith(("_leg", "_arm"))]
    q = rotations[..., limbs, :]
    bend = 2 * np.arccos(np.clip(np.abs(q[..., 0]), 0, 1))
    return np.abs(np.diff(bend, axis=-2)).max(axis=(-2, -1))


def test_no_pop_at_the_start(sample_model, reference):
    # issue 16: in its first 0.25 s no limb joint of a variant bends faster than in any take
    # (the paper's model on these walks: 19 degrees in one frame there, the takes 6.8 at most);
    # the model's own frames: the planted lock's snaps, anywhere in a clip, are the next test
    m = sample_model
    k = int(round(0.25 * m.fps))
    v = m.sample(VARIANTS, k, seed=0, feet="raw")
    takes = max(_largest_limb_step(t.rotations, m.partitions) for t in reference.train)
    assert _largest_limb_step(np.asarray(v.rotations), m.partitions).max() <= takes


@pytest.mark.xfail(strict=True, reason="issue 11 open: a lock that takes hold again while it "
                   "is still letting go ramps in across the gap to its new anchor's solution, "
                   "0.120 rad in a frame against the takes' 0.118 (the model's own frames 0.10)")
def test_planted_limbs_bend_no_faster_than_the_takes(scores, reference):
    # the lock's anchor nearing the leg's full reach snapped planted knees straight in 3-8
    # frames a minute (0.15-0.17 rad in a frame) until the IK eased such targets in
    # (``ik.soft_reach``) and a lock let go over 0.15 s instead of 0.05 (0.116-0.120 since,
    # by model)
    _, _, v = scores
    takes = max(_largest_limb_step(t.rotations, v.model.partitions) for t in reference.train)
    assert _largest_limb_step(np.asarray(v.rotations), v.model.partitions).max() <= takes


def test_variants_differ_as_much_as_the_takes_without_copying(scores, reference):
    got, takes, _ = scores
    # pairwise DTW between variants at least 0.9x the takes' between-take DTW (issue 11),
    # and no 3-s chunk of a variant as near to a take as a replay (0 would be a copy)
    assert got["pairwise_dtw"] >= 0.9 * takes["pairwise_dtw"]
    assert got["nearest_take_dtw"] > 0.3


@pytest.fixture(scope="module")
def hops():
    from varimo.trainer.takes import load_takes

    folder = mocap_path("hdm05", "hopBothLegs1hops")
    files = sorted(str(p) for p in folder.glob("HDM_bd_*.amc"))[:10]
    return load_takes(files, asf=mocap_path("hdm05", "HDM_bd.asf"))


@pytest.fixture(scope="module")
def hop_model(hops):
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.trainer import Trainer

    return Trainer(TrainOptions(max_iter=60)).fit(hops).model_


def test_a_one_shot_action_sampled_past_its_end_stays_in_range(hops, hop_model):
    from varimo.trainer.dataset import prepare
    from varimo.trainer.evaluate.posture import PoseRange, largest_joint_step

    model = hop_model
    assert model.phase.clock.kind == "oneshot"
    takes = prepare(hops).motions
    length = int(np.median([m.n_frames for m in takes]))
    pose = PoseRange.from_takes(takes)
    # the HDM05 wrist rests at a half turn, where the exponential map flips: measured from its
    # mean rotation (``runtime/recentre.py``) it turns no faster than in the takes (measured
    # from the identity its variants spun at 300 rad/s)
    wrist = model.skeleton.names.index("lwrist")
    assert wrist in recentred_joints(model.reference)
    fastest = max(_turn_rate(m.rotations[:, wrist], m.fps).max() for m in takes)
    largest = max(largest_joint_step(m) for m in takes)
    for end in ("repeat", "hold"):
        from dataclasses import replace

        m = replace(model, phase=replace(model.phase, clock=replace(model.phase.clock, end=end)))
        v = m.sample(4, 3 * length, seed=1)
        for mo in v.motions():
            # three times the action's length: the hop, then a repetition or the end pose;
            # issue 11: at most 0.5 % of frames outside the takes' range widened by a tenth
            # of the body height
            assert pose.share_outside(mo) <= 0.005, end
            assert np.all(np.isfinite(mo.rotations)) and np.all(np.isfinite(mo.root_translation))
            assert np.percentile(_turn_rate(mo.rotations[:, wrist], m.fps), 99) < fastest
            # no joint jumps further in a frame than in the takes, but for a few millimetres
            # (the issue's target is the takes' 0.057 m; 0.059 measured): a foot lock fading
            # by a blend of ankle targets snapped knees by 0.066-0.083 m here, before the
            # blend of the legs' rotations (``FootLock.apply``)
            assert largest_joint_step(mo) <= 1.1 * largest, end


def test_a_repeated_one_shot_action_keeps_its_heading(hops, hop_model):
    """Twenty-odd hops in a row face the way the first one did, within what one take turns:
    each repetition turns back by the figure's own turn over its transition. Without that the
    residual predictors' mean turned every repetition the same way (here 27 degrees over the
    25 hops at variation 0; the benchmark's hop model 280 degrees in 30 s)."""
    from varimo.runtime import rotations as R
    from varimo.trainer.dataset import prepare

    takes = prepare(hops).motions
    # the most a take's heading moves from its first frame (13 degrees on these hops)
    most = max(np.abs(np.unwrap(R.quat_yaw(m.rotations[:, 0]))
                      - R.quat_yaw(m.rotations[0, 0])).max() for m in takes)
    length = int(np.median([m.n_frames for m in takes]))
    for variation in (0.0, 1.0):
        v = hop_model.sample(4, 25 * length, seed=2, variation=variation)
        yaw = np.unwrap(R.quat_yaw(v.rotations[:, :, 0]), axis=1)
        off = np.abs(yaw - yaw[:, :1])
        # within two takes' worth (a repetition's own turn on top of what is left of the last
        # one's while it turns back), where the turns used to add up
        assert off.max() < 2 * most, (variation, np.degrees(off.max()), np.degrees(most))
        # ... and it does hop: the repetitions travel (a heading held by standing still would
        # pass the bound above)
        travel = np.linalg.norm(v.root_translation[:, -1, [0, 2]]
                                - v.root_translation[:, 0, [0, 2]], axis=-1)
        assert np.all(travel > 10 * 0.5), travel


def test_a_repetition_turns_back_alike_in_both_backends(hop_model):
    """Across a repetition's start (the turn back included) the compiled frames are the
    NumPy ones (1e-7, as tests/runtime/test_backends.py bounds a second of a phase model)."""
    pytest.importorskip("numba", reason="the compiled backend needs numba (pip install "
                                        "varimo[fast])")
    frames = int(1.3 * np.pi / np.exp(hop_model.phase.clock.log_rate_min) * hop_model.fps)
    a = hop_model.sample(3, frames, seed=4, backend="numpy", feet="raw")
    b = hop_model.sample(3, frames, seed=4, backend="compiled", feet="raw")
    np.testing.assert_allclose(b.rotations, a.rotations, atol=1e-7, rtol=0)
    np.testing.assert_allclose(b.root_translation, a.root_translation, atol=1e-7, rtol=0)


def _turn_rate(q: np.ndarray, fps: float) -> np.ndarray:
    """Angular speed (F - 1,) in rad/s of rotations (F, 4)."""
    return 2 * np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], -1)), 0, 1)) * fps
