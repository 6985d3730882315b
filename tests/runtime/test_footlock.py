"""Feet of streamed frames (runtime/footlock.py): the causal lock against hand-made slides and
lifts, root-from-feet against its geometric definition, and on the small walk model: planted
crowds keep their feet still, never go below the floor, still reach their targets, and stay
bit-identical whatever crowd an agent is stepped in."""

from __future__ import annotations

import numpy as np
import pytest

from tests.runtime.helpers import run_around, standing
from varimo.runtime.crowd import Crowd
from varimo.runtime.footlock import HOLD_HEIGHTS, FootLock, LockState
from varimo.runtime.ik import SOFT_REACH
from varimo.runtime.kinematics import forward_kinematics
from varimo.runtime.rotations import quat_apply, quat_from_axis_angle, quat_mul
from varimo.runtime.steering import rotate_xz


def test_lock_holds_a_slow_foot_and_lets_go_when_it_lifts(crowd_model):
    m = crowd_model
    rots, root, lock, leg = standing(m)
    st = LockState.empty(1, lock.n_legs)
    fps = m.fps
    shown, sampled, outs = [], [], []
    for t in range(60):
        trans = root.copy()
        trans[0, 2] = 0.1 * t / fps  # slides forward at 0.1 m/s: slow, so in contact
        if t >= 30:  # then the body rises 3 contact heights in 0.2 s: the foot lifts off
            trans[0, 1] += 3 * m.contact_height * min((t - 29) / (0.2 * fps), 1.0)
        r = rots.copy()
        lock.apply(st, trans, r)
        p_out, _ = forward_kinematics(m.skeleton, r, trans)
        p_in, _ = forward_kinematics(m.skeleton, rots, trans)
        shown.append(p_out[0, leg.ankle])
        sampled.append(p_in[0, leg.ankle])
        outs.append(r)
        # two-bone IK rotates joints only: every bone keeps its length (to rounding)
        bones = np.linalg.norm(p_out[0, 1:] - p_out[0, m.skeleton.parents[1:]], axis=-1)
        np.testing.assert_allclose(bones, np.linalg.norm(m.skeleton.offsets[1:], axis=-1),
                                   atol=1e-9)
    shown, sampled = np.array(shown), np.array(sampled)
    # locked from its first measured frame (frame 1) on: after the ramp the ankle stands still
    # on the floor while the sampled one slides 0.1 m/s (0.3 mm a frame at 30 Hz)
    ramp = 1 + lock.blend_frames
    held = shown[ramp:30]
    assert np.abs(held - held[0]).max() < 1e-6
    assert np.abs(held[:, 1] - leg.rest_height).max() < 1e-9
    assert np.linalg.norm(sampled[29] - sampled[ramp]) > 0.05
    # after lift-off and the ramp out, the frames are the sampled ones, bit for bit
    off = 30 + int(np.ceil(0.2 * fps / 3)) + lock.release_frames + 1
    for t in range(off, 60):
        np.testing.assert_array_equal(outs[t], rots)
    np.testing.assert_array_equal(shown[off:], sampled[off:])


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_a_standing_foot_is_held_while_it_drifts_near_its_anchor(crowd_model, backend):
    """A foot sliding at 1.5 times the contact speed is no contact; once its leg stands
    (``floor.Floor.stands``, from frame 10 on) it is held until its sampled place is
    ``HOLD_HEIGHTS`` contact heights from the anchor, let go, and anchored afresh where it is
    sampled once the fade is over."""
    if backend == "compiled":
        pytest.importorskip("numba", reason="the compiled backend needs numba")
    m = crowd_model
    rots, root, _, leg = standing(m)
    lock = FootLock.build(m, backend, blend_s=0.15)  # a fade of several frames at 30 Hz
    assert lock.blend_frames >= 4
    g = lock.legs.index(leg)
    v = 1.5 * m.contact_speed
    radius = HOLD_HEIGHTS * m.contact_height
    st = LockState.empty(1, lock.n_legs)
    on = 10
    locked, anchors, weights = [], [], []
    for t in range(on + int(3 * radius / v * m.fps) + 2 * lock.blend_frames):
        trans = root.copy()
        trans[0, 2] = v * t / m.fps
        flags = np.zeros((1, lock.n_legs), dtype=bool)
        flags[0, g] = t >= on
        lock.apply(st, trans, rots.copy(), flags)
        locked.append(bool(st.locked[0, g]))
        anchors.append(st.anchor[0, g].copy())
        weights.append(float(st.weight[0, g]))
    locked = np.array(locked)
    assert not locked[3:on].any()  # too fast for a contact once the speed estimate has settled
    assert locked[on]
    # held while the drift is within the radius: about radius / v seconds (a frame either way)
    first_off = on + int(np.argmin(locked[on:]))
    assert abs((first_off - on) / m.fps - radius / v) <= 1.0 / m.fps
    # then, once the fade is over (no re-lock part way through it), anchored again where the
    # foot is sampled: as far along as the slide has carried it (a frame's slide either way)
    later = np.nonzero(locked[first_off:])[0]
    assert later.size
    again = first_off + later[0]
    assert weights[again - 1] == 0.0 and weights[first_off - 1] > 0.5
    moved = anchors[again][1] - anchors[on][1]
    assert abs(moved - v * (again - on) / m.fps) <= v / m.fps


def _toe_rise(lock, g, angle):
    """Leg g's toe tip height over its ankle, the foot pitched by ``angle`` about x (the
    ankle's parents unrotated)."""
    return float(quat_apply(quat_from_axis_angle([1.0, 0.0, 0.0], angle), lock.toes[g])[1])


@pytest.fixture(params=["numpy", "compiled"])
def unsmoothed_lock(crowd_model, request):
    """The crowd model's foot lock on each backend, the root's velocity unfiltered (a frame's
    stance step exactly) and its grip 1 (the blend is the stance weight itself)."""
    from dataclasses import replace

    if request.param == "compiled":
        pytest.importorskip("numba")
    return FootLock.build(replace(crowd_model, root_grip=1.0), request.param, root_s=0.0)


def _on_its_toe(lock, height):
    """Leg 0's ankle rotation pitching its foot about x so that, the ankle at ``height``, the
    toe tip is at its standing height (bisection between angles either side of it)."""
    lo, hi = -1.5, 1.5
    want = lock.legs[0].toe_height - height
    sign = np.sign(_toe_rise(lock, 0, hi) - _toe_rise(lock, 0, lo))
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sign * (_toe_rise(lock, 0, mid) - want) < 0 else (lo, mid)
    return quat_from_axis_angle([1.0, 0.0, 0.0], 0.5 * (lo + hi))


@pytest.mark.parametrize("gain,grip", [(1.0, 1.0), (1.13, 1.0), (1.0, 0.5), (1.13, 0.0)])
def test_root_from_feet_keeps_the_stance_foot_where_it_was(crowd_model, gain, grip):
    """At stride gain 1 the stance foot stays where it was; at gain g the root's step is g
    times the step that keeps it there (the foot then slides along, as the takes' do); at
    root grip k, the step is k times that and 1 - k times the sampled one (grip 0: as
    sampled)."""
    from dataclasses import replace

    m = replace(crowd_model, stride_gain=gain, root_grip=grip)
    lock = FootLock.build(m, root_s=0.0)  # no smoothing: the definition exactly
    rng = np.random.default_rng(3)
    n, j = 5, m.n_joints
    a0, a1 = (g.ankle for g in lock.legs[:2])
    rest = [g.rest_height for g in lock.legs]
    pos0 = rng.normal(0, 0.3, (n, j, 3))
    pos0[:, a0, 1] = rest[0]  # foot 0 on the floor ...
    pos0[:, a1, 1] = rest[1] + 3 * m.contact_height  # ... foot 1 in the air
    pos1 = pos0.copy()
    pos1[:, a0, 2] -= 0.01  # seen from the root the stance foot moves back 1 cm
    yaw0 = rng.uniform(-3, 3, n)
    yaw1 = yaw0 + rng.normal(0, 0.02, n)  # and the model turns a little
    g0 = rng.normal(0, 2, (n, 2))
    g1 = g0 + rotate_xz(np.tile([0.0, 0.02], (n, 1)), yaw0)  # the sampled step: 2 cm
    # the stance foot's toe pitched up (it stands on its ankle: a heel strike), the other
    # foot's as at rest, three contact heights up with its ankle
    flat = np.tile([1.0, 0.0, 0.0, 0.0], (n, j, 1))
    up = max((-1.0, 1.0), key=lambda a: _toe_rise(lock, 0, a))
    assert _toe_rise(lock, 0, up) > lock.legs[0].toe_height - rest[0] + m.contact_height
    flat[:, a0] = quat_from_axis_angle([1.0, 0.0, 0.0], up)
    got = lock.root_from_feet(LockState.empty(n, lock.n_legs), yaw0, g0, yaw1, g1, pos0, pos1, flat)
    world0 = g0 + rotate_xz(pos0[:, a0, [0, 2]], yaw0)
    still = world0 - rotate_xz(pos1[:, a0, [0, 2]], yaw1)  # the root that keeps the foot
    # rounding of a few additions of metre-sized numbers
    np.testing.assert_allclose(got - g0, grip * gain * (still - g0) + (1.0 - grip) * (g1 - g0),
                               atol=1e-12)
    # a lifted foot far slower than the only low one weighs nothing (its softmin exponent
    # must not overflow into inf * 0 = NaN)
    far = pos1.copy()
    far[:, a0, 2] -= 300.0
    got = lock.root_from_feet(LockState.empty(n, lock.n_legs), yaw0, g0, yaw1, g1, pos0, far, flat)
    assert np.all(np.isfinite(got))
    # in flight (both feet high) the root moves as sampled
    pos1[:, a0, 1] = rest[0] + 3 * m.contact_height
    got = lock.root_from_feet(LockState.empty(n, lock.n_legs), yaw0, g0, yaw1, g1, pos0, pos1, flat)
    np.testing.assert_allclose(got, g1, atol=1e-15)


def test_a_foot_on_its_toes_still_stands(unsmoothed_lock):
    """A heel up with the toe tip on the floor (a squat's) leaves the foot standing: weight 1,
    where its ankle alone reads 0.4 (the sampled root's sway then leaked past the planted
    feet: a squat drifted 0.25 m in 30 s); lifted with the toe, or rising as fast as a
    push-off's, it reads as its ankle."""
    lock = unsmoothed_lock
    m = lock.model
    g0, g1 = lock.legs[:2]
    h = m.contact_height
    n, j = 1, m.n_joints
    pos = np.zeros((n, j, 3))
    pos[:, g0.ankle, 1] = g0.rest_height + 0.8 * h  # the heel up: the ankle alone reads 0.4
    pos[:, g1.ankle, 1] = g1.rest_height + 3.0 * h  # the other foot in the air
    rots = np.tile([1.0, 0.0, 0.0, 0.0], (n, j, 1))
    on_toes = rots.copy()  # weight 1 below also checks the pitch was found
    on_toes[:, g0.ankle] = _on_its_toe(lock, pos[0, g0.ankle, 1])

    def tip(a):
        return _toe_rise(lock, 0, a)

    want = g0.toe_height - pos[0, g0.ankle, 1]
    zero = np.zeros(n)
    ground = np.zeros((n, 2))

    def weight(r, rise=0.0):
        """The stance weight, the ankle risen at ``rise`` m/s since the previous frame."""
        state = LockState.empty(n, lock.n_legs)
        pos0 = pos.copy()
        pos0[:, g0.ankle, 1] -= rise / m.fps
        got = lock.root_from_feet(state, zero, ground, zero, ground + [[0.0, 0.01]], pos0,
                                  pos, r)
        # the sampled step is 1 cm, the stance foot's none: the new ground is 1 - c of it
        return 1.0 - got[0, 1] / 0.01

    assert weight(on_toes) == pytest.approx(1.0, abs=1e-9)
    # a heel rising fast (a stride's push-off) stands on its toe less, and at the contact
    # speed not at all: the ankle's 0.4 (0.5 at half of it: the toe's 1 halved)
    assert weight(on_toes, 0.5 * m.contact_speed) == pytest.approx(0.5, abs=1e-9)
    assert weight(on_toes, m.contact_speed) == pytest.approx(0.4, abs=1e-9)
    up = max((-1.0, 1.0), key=tip)  # the toe pitched up, a contact height over its stand
    toes_up = rots.copy()
    toes_up[:, g0.ankle] = quat_from_axis_angle([1.0, 0.0, 0.0], up)
    assert tip(up) > want + h
    assert weight(toes_up) == pytest.approx(0.4, abs=1e-9)
    # the model's root grip scales whatever the stance weight is: a run's 0.5 halves it
    from dataclasses import replace

    lock = FootLock.build(replace(m, root_grip=0.5), "compiled" if lock.compiled else "numpy",
                          root_s=0.0)
    assert weight(toes_up) == pytest.approx(0.2, abs=1e-9)
    assert weight(on_toes, 0.5 * m.contact_speed) == pytest.approx(0.25, abs=1e-9)


def test_a_foot_turning_about_its_toe_keeps_the_toe_still(unsmoothed_lock):
    """A foot on its toe (heel a contact height and more up) turning about the vertical
    through its toe tip: the ankle swings round, the toe stays, and so does the root, frame
    after frame (the toe tips carried in the lock's state); the ankle's step would move it."""
    lock = unsmoothed_lock
    m = lock.model
    g0, g1 = lock.legs[:2]
    h = m.contact_height
    n, j = 1, m.n_joints
    ankle = np.array([0.1, g0.rest_height + 1.5 * h, 0.0])  # low_a = 0
    pitch = _on_its_toe(lock, ankle[1])
    tip = ankle + quat_apply(pitch, lock.toes[0])

    def frame(turn):
        """Joint positions and rotations with the foot turned by ``turn`` about its tip."""
        q = quat_from_axis_angle([0.0, 1.0, 0.0], turn)
        pos = np.zeros((n, j, 3))
        pos[:, g0.ankle] = tip + quat_apply(q, ankle - tip)
        pos[:, g1.ankle, 1] = g1.rest_height + 3.0 * h  # the other foot in the air
        rots = np.tile([1.0, 0.0, 0.0, 0.0], (n, j, 1))
        rots[:, g0.ankle] = quat_mul(q, pitch)
        return pos, rots

    state = LockState.empty(n, lock.n_legs)
    zero, ground = np.zeros(n), np.zeros((n, 2))
    sampled = [[0.01, 0.0]]  # the model's own step, 1 cm
    moved = []
    for t in range(4):
        (p0, _), (p1, r1) = frame(0.2 * max(t - 1, 0)), frame(0.2 * t)
        got = lock.root_from_feet(state, zero, ground, zero, ground + sampled, p0, p1, r1)
        moved.append(float(np.abs(got - ground).max()))
        ground = got
    # the toe is exactly still and weighs 1: nothing moves (rounding of metre-sized terms)
    assert max(moved) < 1e-12
    # the ankle swung 0.2 rad a frame round a lever of its distance to the tip
    swing = np.linalg.norm(frame(0.2)[0][0, g0.ankle] - frame(0.0)[0][0, g0.ankle])
    assert swing > 0.01


def _feet(model, crowd, frames):
    trans, rots = crowd.record(frames)
    pos, _ = forward_kinematics(model.skeleton, rots, trans)
    return pos[:, :, list(model.feet)], rots


def _slowest_foot_speed(model, ankles):
    """Median over agents and frames of the slower foot's ground speed (m/s), over 0.1-s steps
    (``evaluate.naturalness.slower_foot_speed``); ankles (N, F, K, 3)."""
    from varimo.trainer.evaluate.naturalness import slower_foot_speed

    return float(np.median(slower_foot_speed(ankles, model.fps)))


@pytest.fixture(scope="module")
def walks(sample_model):
    """10 s of 8 agents of the bundled 120 Hz walk model (the model users start from), per
    ``feet`` mode: foot joint positions (N, F, 2, 3) and rotations."""
    out = {}
    for feet in ("raw", "lock", "plant"):
        c = Crowd(sample_model, 8, seed=4, positions=np.zeros((8, 2)), feet=feet)
        out[feet] = _feet(sample_model, c, int(10 * sample_model.fps))
    return out


def test_planted_feet_stand_still_and_stay_above_the_floor(sample_model, walks):
    m = sample_model
    raw = _slowest_foot_speed(m, walks["raw"][0])
    lock = _slowest_foot_speed(m, walks["lock"][0])
    plant = _slowest_foot_speed(m, walks["plant"][0])
    # the phase model's sampled feet still glide (the slower foot at 0.37 m/s, above the
    # contact speed) and a lock alone cannot hold them; with the root following the stance
    # foot the slower foot moves at 0.16 m/s, under half the contact speed (the old
    # equation-(2) model: 0.86 raw, 0.02 planted)
    assert plant < 0.5 * raw, (plant, raw)
    assert plant < 0.5 * m.contact_speed, plant
    assert lock > 0.5 * raw  # documents why "plant" is the default
    rest = np.asarray(m.foot_rest_height)
    for feet in ("lock", "plant"):
        # 1e-7: solve_legs leaves a leg whose ankle is within 1e-7 m of its target, so a
        # blended ankle that dips by less is not lifted (a dip of 6 mm was, before the lift)
        assert walks[feet][0][..., 1].min() >= (rest - 1e-7).min()
    assert walks["raw"][0][..., 1].min() < rest.min() - 0.01  # raw ones do go below


def test_planted_agents_are_the_same_whatever_the_crowd(crowd_model, plan):
    n, frames = 6, 60
    c = Crowd(crowd_model, n, seed=11, warmup=0, positions=np.zeros((n, 2)), plan=plan)
    c.steer_to([[3.0, 2.0]])
    ref = [c.step().rotations.copy() for _ in range(frames)]
    from varimo.runtime.random import agent_keys

    keys = agent_keys(11, n)
    for v in (0, 5):
        alone = Crowd(crowd_model, 0, warmup=0, plan=plan)
        alone.add(keys=keys[[v]], positions=np.zeros((1, 2)))
        alone.steer_to([[3.0, 2.0]])
        for t in range(frames):
            np.testing.assert_array_equal(alone.step().rotations[0], ref[t][v])


def test_lock_state_follows_agents_through_adds_removes_and_partial_steering(
        crowd_model, plan):
    """Every agent's planted frames are those it gets alone, when agents join late (other cases
    of equation (2): gathered rows), leave, make the buffers grow, and only some are steered:
    the per-agent lock state must travel with its agent through all of that."""
    from varimo.runtime.random import agent_keys

    keys = agent_keys(21, 12)
    goal = {k: np.array([[3.0 - k, 2.0 + 0.5 * k]]) for k in (1, 4, 7, 10)}  # steered ones
    frames, late = 50, 9
    c = Crowd(crowd_model, 0, warmup=0, plan=plan)
    got: dict[int, list] = {}

    def join(ks):
        ids = c.add(keys=keys[ks], positions=np.zeros((len(ks), 2)))
        for k, i in zip(ks, ids, strict=True):
            got[k] = []
            if k in goal:
                c.steer_to(goal[k], ids=[i])
        return dict(zip(ks, ids.tolist(), strict=True))

    ids = join([5, 1, 3])
    for t in range(frames + late):
        if t == late:
            ids.update(join([0, 4, 7, 10, 2, 8, 9, 6, 11]))  # grows the buffers
        if t == late + 3:
            c.remove([ids.pop(3), ids.pop(8)])
        f = c.step()
        for row, i in enumerate(c.ids.tolist()):
            k = next(k for k, v in ids.items() if v == i)
            got[k].append(f.rotations[row].copy())
    for k in (5, 1, 0, 4, 7, 10, 11):
        alone = Crowd(crowd_model, 0, warmup=0, plan=plan)
        alone.add(keys=keys[[k]], positions=np.zeros((1, 2)))
        if k in goal:
            alone.steer_to(goal[k])
        ref = alone.record(len(got[k]))[1][0]
        np.testing.assert_array_equal(np.stack(got[k]), ref)


def test_the_lock_engages_and_holds_the_ankle(sample_model):
    """On the bundled model the lock really holds: while a leg's weight is 1 its shown ankle
    does not move over the ground (root_from_feet alone leaves it drifting by the smoothing
    lag) unless its anchor nears the leg's full reach, where the IK eases in
    (``ik.soft_reach``) and the ankle stays within the soft zone's shortfall, and it only rises
    off its rest height when a steep foot stands on its toe (``postprocess._lift_toe``)."""
    m = sample_model
    c = Crowd(m, 4, seed=4, positions=np.zeros((4, 2)))
    lock = c.footlock
    ankles = [g.ankle for g in lock.legs]
    hips = [g.hip for g in lock.legs]
    rest = np.array([g.rest_height for g in lock.legs])
    w, ank, near, anchors = [], [], [], []
    for _ in range(int(4 * m.fps)):
        f = c.step()
        pos, _ = forward_kinematics(m.skeleton, f.rotations, f.root_positions)
        w.append(c._lock.weight[:4].copy())
        ank.append(pos[:, ankles])
        a = c._lock.anchor[:4]
        anchors.append(a.copy())
        anchor3 = np.stack([a[..., 0], np.broadcast_to(rest, a.shape[:2]), a[..., 1]], -1)
        near.append(np.linalg.norm(anchor3 - pos[:, hips], axis=-1)
                    > (1 - SOFT_REACH) * lock.reach)
    w, ank, near = map(np.array, (w, ank, near))  # (F, N, G), (F, N, G, 3), (F, N, G)
    held = (w[1:] == 1.0) & (w[:-1] == 1.0)
    # locked a good part of the time: 0.18 of leg-frames measured (the takes' contact share
    # is 0.40; the lock engages only where the sampled ankle is slow and low)
    assert held.mean() > 0.15, held.mean()
    step = np.linalg.norm(ank[1:, ..., [0, 2]] - ank[:-1, ..., [0, 2]], axis=-1)
    firm = held & ~near[1:] & ~near[:-1]
    # most held frames are inside the firm zone (0.57 measured): a stance leg is straightest
    # only towards the end of its stance
    assert firm.sum() > 0.5 * held.sum()
    # firm: the anchor is reached (to 6e-14 measured; 1e-4 of the leg is what the IK's
    # clamp at (1 - 1e-4) of full reach could leave); a lock that let the foot slide would
    # move it by millimetres
    assert step[firm].max() <= 1e-4 * lock.reach.max(), step[firm].max()
    # soft: the ankle stops on the hip-anchor line short of the anchor by at most
    # SOFT_REACH / e of the leg (``ik.soft_reach`` at the edge of reach; a toe lifted off the
    # floor raises the target, never moves it over the ground), so a held foot stays within
    # that of its anchor instead of being dragged with the body
    a = np.array(anchors)[1:]
    gap = np.linalg.norm(ank[1:, ..., [0, 2]] - a, axis=-1)
    soft = held & ~firm
    assert soft.any()
    assert gap[soft].max() <= SOFT_REACH / np.e * lock.reach.max() + 1e-4 * lock.reach.max()
    assert np.all(ank[1:][held][..., 1] >= np.broadcast_to(rest, held.shape)[held] - 1e-9)
    assert np.median(step[~held]) > 1e-4  # and the others move


@pytest.mark.slow
def test_planted_agents_still_reach_their_targets(crowd_model, plan):
    # planted agents walk at the legs' pace (the small model: 0.5 m/s against 1.1 raw), so
    # they get 40 s for targets 4 m away (measured: all within 0.7 m after 30 s)
    t, _, targets = run_around(crowd_model, plan, True, feet="plant", seconds=40.0)
    d = np.linalg.norm(t[:, :, [0, 2]] - targets[:, None], axis=-1).min(1)
    assert np.all(d < 0.75), d


def test_feet_option_is_validated(crowd_model, plan):
    with pytest.raises(ValueError, match="feet must be one of"):
        Crowd(crowd_model, 1, plan=plan, feet="glue")

