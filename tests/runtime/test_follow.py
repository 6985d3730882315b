"""Follow mode (runtime/follow.py, runtime/gait.py): synthetic paths, standing, teleports, bits.

The targets are issue 15's: the root within 0.15 m of the commanded point (95th percentile of
the moving frames), its heading within 15 degrees of the commanded velocity's, no foot below
the floor (1 cm: the IK keeps an ankle at its rest height, the toe's lift rounds), the slower
foot at most 0.05 m/s above the takes' (the tolerance ``varimo evaluate`` uses for natural
motion). The paths run on the bundled 120 Hz model and on the small 30 Hz test model, trained
on other takes at another rate, so the controller's time constants are not one model's.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime import Crowd
from varimo.runtime.features import heading_positions
from varimo.runtime.gait import CADENCE_EXPONENT
from varimo.runtime.plan import Plan
from varimo.trainer.evaluate import tracking as tk

PATHS = {"ramp 0.6-1.6 m/s": (tk.line((0.6, 1.6), (0.0, 10.0)), 10.0),
         "stop and go": (tk.stop_and_go(), 12.0),
         "U-turn": (tk.u_turn(), 9.0)}


@pytest.fixture(scope="module")
def takes_slower_foot() -> float:
    """The slower foot (m/s) of the CMU 07 walks the bundled model was trained on (the odd
    brisk 07_12 left out, as training leaves it out), median over the takes."""
    from varimo.trainer.evaluate.gait import slower_foot
    from varimo.trainer.takes import load_takes

    takes = [t for t in load_takes(mocap_path("cmu-daz-bvh", "07")) if "07_12" not in t.name]
    return float(np.median([slower_foot(t) for t in takes]))


@pytest.fixture(scope="module", params=["bundled", "small 30 Hz"])
def model(request, sample_model, crowd_model):
    return sample_model if request.param == "bundled" else crowd_model


@pytest.mark.parametrize("name", list(PATHS))
def test_synthetic_paths_are_tracked_with_planted_feet(model, name, takes_slower_foot):
    path, seconds = PATHS[name]
    run = tk.follow_path(model, path, seconds, n_agents=4, seed=1)
    f = tk.tracking_figures(model, run)
    assert np.isfinite(run.root).all() and np.isfinite(run.rotations).all()
    assert f["err_p95_m"] < 0.15, f
    assert f["heading_p95_deg"] < 15.0, f
    assert f["floor_cm"] > -1.0, f
    assert f["slower_foot_m_s"] <= takes_slower_foot + 0.05, (f, takes_slower_foot)


def test_a_standing_agent_stands(sample_model):
    m = sample_model
    run = tk.follow_path(m, tk.stop_and_go(walk_s=3.0, ramp_s=0.8, stand_s=3.0), 7.0,
                         n_agents=4, seed=2)
    still = slice(int(4.8 * m.fps), int(6.6 * m.fps))  # a second after the stop, to the start
    from varimo.runtime.kinematics import forward_kinematics
    f, n = run.root[still].shape[:2]
    pos, _ = forward_kinematics(m.skeleton, run.rotations[still].reshape(f * n, -1, 4),
                                run.root[still].reshape(-1, 3))
    feet = pos.reshape(f, n, -1, 3)[:, :, list(m.feet)]
    moved = np.hypot(*(feet[-1] - feet[0])[..., [0, 2]].T)  # (feet, N): how far over 1.8 s
    assert moved.max() < 0.05, moved  # no step on the spot
    drift = np.hypot(*(run.root[still][-1] - run.root[still][0])[:, [0, 2]].T)
    assert drift.max() < 0.1, drift
    assert (run.phase[still][-1] - run.phase[still][0]).max() < 2 * np.pi  # barely a cycle


def test_cadence_and_stride_both_grow_with_speed(sample_model):
    m = sample_model
    figs = [tk.tracking_figures(m, tk.follow_path(m, tk.line((v,)), 6.0, n_agents=4, seed=3))
            for v in (0.8, 1.5)]
    c = [f["cadence_steps_min"] for f in figs]
    s = [f["stride_m"] for f in figs]
    slope = np.log(c[1] / c[0]) / np.log(1.5 / 0.8)
    # the measured relation's exponent, within what the gait's feedback and the takes' own
    # pace spread move it by
    assert abs(slope - CADENCE_EXPONENT) < 0.15, (c, slope)
    assert s[1] > 1.1 * s[0], s


def test_the_standing_pose_stands_straight(sample_model):
    m = sample_model
    stand = Plan.for_model(m, backend="numpy").stand
    p = heading_positions(m.skeleton, stand[None])[0]
    from varimo.runtime.postprocess import legs_of
    for g in legs_of(m.skeleton, m.feet, m.foot_rest_height):
        thigh, shin = p[g.knee] - p[g.hip], p[g.ankle] - p[g.knee]
        knee = np.degrees(np.arccos(thigh @ shin / np.linalg.norm(thigh) / np.linalg.norm(shin)))
        assert knee < 25.0  # STRAIGHT = 0.985 of the leg's length: about 20 degrees
        assert np.hypot(*(p[g.ankle] - p[g.hip])[[0, 2]]) < 0.01  # under the hip
        assert abs(p[g.ankle, 1] - g.rest_height) < 0.01  # on the floor
    assert np.all(stand[:3] == 0.0)  # no velocity


def test_a_teleport_replaces_the_agent_without_a_glide(sample_model):
    m = sample_model
    crowd = Crowd(m, 2, seed=4, positions=np.array([[0.0, 0.0], [3.0, 0.0]]))
    jump = 300
    roots = []
    for k in range(1, 420):
        p = np.array([[0.0, 1.2 * k / m.fps], [3.0, 1.2 * k / m.fps]])
        if k >= jump:
            p[0] += [2.5, 1.0]
        crowd.follow(p, np.array([[0.0, 1.2], [0.0, 1.2]]))
        fr = crowd.step()
        roots.append(fr.root_positions.copy())
        if k == jump:
            assert np.hypot(*(fr.root_positions[0, [0, 2]] - p[0])) < 1e-9  # there at once
    r = np.array(roots)
    step = np.hypot(*np.diff(r[:, 0, [0, 2]], axis=0).T) * m.fps
    assert step[jump - 2] > 20.0  # the jump itself (2.7 m in one frame; roots[k - 1] is k)
    assert step[jump - 1:].max() < 3.0  # and no glide after it: walking speed, not a slide back
    np.testing.assert_array_equal(r[:, 1], _alone(m, 4, 1, 419))  # the other agent unmoved


def _alone(m, seed, index, frames):
    """Agent ``index`` of crowd seed ``seed`` walking the line alone (its key given)."""
    from varimo.runtime.random import agent_keys
    crowd = Crowd(m, 0, seed=seed)
    crowd.add(keys=agent_keys(seed, 1, index), positions=np.array([[3.0, 0.0]]))
    out = []
    for k in range(1, frames + 1):
        crowd.follow(np.array([[3.0, 1.2 * k / m.fps]]), np.array([[0.0, 1.2]]))
        out.append(crowd.step().root_positions[0].copy())
    return np.array(out)


def test_a_follower_has_the_same_bits_whatever_the_crowd(sample_model):
    m = sample_model
    alone = _alone(m, 6, 2, 150)
    crowd = Crowd(m, 3, seed=6, positions=np.array([[9.0, 9.0], [5.0, 0.0], [3.0, 0.0]]))
    crowd.remove(crowd.ids[1])  # the third agent now sits in the second row
    crowd.add(2, positions=np.zeros((2, 2)))
    got = []
    for k in range(1, 151):
        crowd.follow(np.array([[3.0, 1.2 * k / m.fps]]), np.array([[0.0, 1.2]]), ids=[2])
        crowd.steer_to(np.array([[-20.0, 5.0]]), ids=[3])  # others do other things
        got.append(crowd.step().root_positions[crowd.slots([2])[0]].copy())
    np.testing.assert_array_equal(np.array(got), alone)


def test_backends_agree_when_following(sample_model):
    pytest.importorskip("numba")
    m = sample_model
    out = {}
    for be in ("numpy", "compiled"):
        crowd = Crowd(m, 2, seed=5, backend=be, positions=np.zeros((2, 2)))
        frames = []
        for k in range(1, int(m.fps)):
            v = 1.4 * min(1.0, k / 60)
            z = 0.7 * k * min(1.0, k / 60) / m.fps  # roughly the ramp's path; any path will do
            crowd.follow(np.array([[0.0, z], [0.3 * np.sin(k / 40), z]]),
                         np.array([[0.0, v], [0.0, v]]))
            frames.append(tuple(a.copy() for a in crowd.step()))
        out[be] = frames
    for a, b in zip(out["numpy"], out["compiled"], strict=True):
        for x, y in zip(a, b, strict=True):
            # the backends round differently (libm vs NumPy's loops); a second of feedback
            # keeps the difference near 1e-8 (test_backends.CLIP_TOL)
            np.testing.assert_allclose(x, y, atol=1e-7, rtol=0)


def test_steer_off_gives_the_agent_its_own_pace_back(sample_model):
    crowd = Crowd(sample_model, 1, seed=1)
    crowd.follow(np.array([[0.0, 0.01]]), np.array([[0.0, 0.4]]))
    crowd.step()
    assert crowd._state.amp[0] != 1.0
    crowd.steer_off()
    assert crowd._state.amp[0] == 1.0 and crowd._state.shift[0] == 0.0


def test_follow_checks_its_inputs(sample_model, paper_model):
    crowd = Crowd(sample_model, 2, seed=1)
    with pytest.raises(ValueError, match="positions"):
        crowd.follow(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="positions"):
        crowd.follow(np.array([[0.0, np.nan], [0.0, 0.0]]))
    with pytest.raises(ValueError, match="velocities"):
        crowd.follow(np.zeros((2, 2)), np.full((2, 2), np.inf))
    with pytest.raises(ValueError, match="unknown agent ids"):
        crowd.follow(np.zeros((1, 2)), ids=[7])
    with pytest.raises(ValueError, match="cyclic phase model"):
        Crowd(paper_model, 1).follow(np.zeros((1, 2)))


def test_threads_change_no_bit_when_following(sample_model):
    # more agents than one block of rows (rows.BLOCK, 1 024), so two threads split them
    from varimo.runtime.rows import BLOCK
    m, n = sample_model, BLOCK + 64
    got = []
    for threads in (1, 2):
        crowd = Crowd(m, n, seed=3, threads=threads)
        start = crowd.step().root_positions[:, [0, 2]].copy()
        v = np.tile([0.3, 1.1], (n, 1))
        v[::3] = 0.0  # a third stand
        frames = []
        for k in range(1, 16):
            crowd.follow(start + k * v / m.fps, v)
            frames.append(crowd.step().rotations.copy())
        got.append(np.array(frames))
    np.testing.assert_array_equal(got[0], got[1])
