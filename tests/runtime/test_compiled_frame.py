"""Each compiled piece of a frame (``varimo.fast.frame`` and ``feet``) against the NumPy
function it ports, one step from the same state.

Tolerance 1e-9 on values of order 1: the kernels sum the same terms in another order (a loop
against einsum's and matmul's) and take cos, sin, exp through libm instead of NumPy's loops, a
few ulps each (measured below 1e-12 here); any change of meaning (another basis function,
stream, branch or joint order) moves a value by far more than 1e-6. Clock kinds and series are
also checked on made-up clocks and cycles, since the bundled model is one cyclic walk.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from varimo.runtime import cycle as cy
from varimo.runtime import features as ft
from varimo.runtime import phase_state as ps
from varimo.runtime.footlock import FootLock, LockState
from varimo.runtime.plan import Plan
from varimo.runtime.random import agent_keys, normals
from varimo.runtime.state import State
from varimo.runtime.stepper import advance, place, root_pose

pytest.importorskip("numba", reason="the compiled backend needs numba (pip install varimo[fast])")
from varimo.fast import frame as fr  # noqa: E402

TOL = 1e-9


@pytest.fixture(scope="module")
def walk(sample_model):
    """The bundled phase model, both plans and a state a few frames into a walk."""
    pn = Plan.build(sample_model, backend="numpy")
    pc = Plan.build(sample_model, backend="compiled")
    n = 16  # whole chunks, for NumPy's step
    s = State.start(sample_model, agent_keys(3, n), np.linspace(0.2, 1.4, n))
    for t in range(4):
        advance(pn, s, int(pn.frame_cases(np.array([t]))[0]))
    return sample_model, pn, pc, s


def _copy(s: State) -> State:
    return State(*(a.copy() for a in s.arrays()))


@pytest.mark.parametrize("kind,end", [(cy.CYCLIC, "hold"), (cy.ONESHOT, "hold"),
                                      (cy.ONESHOT, "repeat")])
def test_clock_step_is_clock_advance(kind, end):
    clock = cy.Clock(kind, 1.8, 0.1, 0.05, 0.7, end, 1.2, 2.4)
    n, fps, dc = 40, 120.0, 5
    ds = 2 * dc + cy.PHASE_INPUTS
    rng = np.random.default_rng(0)
    phase = rng.uniform(0, 2 * np.pi if kind == cy.CYCLIC else np.pi, n)
    phase[:4] = [np.pi - 1e-3, 2 * np.pi - 1e-4, 0.0, np.pi]  # the wraps and the end
    lr, mean = rng.normal(1.8, 0.2, n), rng.normal(1.8, 0.1, n)
    var, keys, t = rng.uniform(0, 1.5, n), agent_keys(4, n), np.full(n, 9, dtype=np.int64)
    hist = rng.normal(size=(n, 2 * ds))
    want = hist.copy()
    want[:, ds:] = hist[:, :ds]
    z = np.sqrt(var) * normals(keys, t, 1, stream=ps.STREAM_CLOCK)[:, 0]
    shift = np.where(np.arange(n) % 2, rng.normal(0.0, 0.3, n), 0.0)  # a commanded pace
    ph_want, lr_want = clock.advance(phase, lr, mean, z, fps, shift)
    want[:, 2 * dc:ds] = cy.phase_inputs(clock, ph_want, lr_want)
    want[:, :dc] = 0.0
    a = np.exp(-1.0 / (clock.within_tau_s * fps))
    before = np.empty(n)
    ph, lr2 = phase.copy(), lr.copy()
    code = fr.CYCLIC if kind == cy.CYCLIC else fr.HOLD if end == "hold" else fr.REPEAT
    fr.clock_step(hist, ph, lr2, mean, shift, var, keys, t, before, code, a,
                  clock.within_sd * np.sqrt(1.0 - a * a), clock.log_rate_min,
                  clock.log_rate_max, clock.log_rate_mean, fps, dc, ds, ps.STREAM_CLOCK)
    np.testing.assert_array_equal(before, phase)
    np.testing.assert_allclose(ph, ph_want, atol=TOL, rtol=0)
    np.testing.assert_allclose(lr2, lr_want, atol=TOL, rtol=0)
    np.testing.assert_allclose(hist, want, atol=TOL, rtol=0)


@pytest.mark.parametrize("kind", [cy.CYCLIC, cy.ONESHOT])
def test_series_is_cycle_mean(kind):
    h, dc, n = 4, 6, 30
    rng = np.random.default_rng(1)
    cycle = cy.Cycle(kind, h, rng.normal(size=(cy.n_basis(kind, h), dc)))
    phase = rng.uniform(-0.5, 7.0, n)  # outside [0, pi] too: a one-shot series clips
    lr = rng.normal(1.5, 0.3, n)
    hist = np.zeros((n, 2 * (2 * dc + 3)))
    cfg = np.empty((n, dc))
    code = fr.CYCLIC if kind == cy.CYCLIC else fr.HOLD
    fr.phase_config(hist, phase, lr, np.zeros(n), np.ones(n), np.zeros(dc), np.zeros(dc),
                    np.zeros((n, dc)),
                    np.ones(n), agent_keys(0, n),
                    np.zeros(n, dtype=np.int64), np.ones(n), cycle.coef, code, np.zeros(0),
                    np.ones(dc, dtype=bool), np.zeros(dc), False, 120.0, dc, 2 * dc + 3,
                    ps.STREAM_TEXTURE, cfg)
    rate = np.where((phase >= np.pi) & (kind == cy.ONESHOT), 0.0, np.exp(lr))
    np.testing.assert_allclose(cfg, cycle.mean(phase, rate), atol=TOL, rtol=0)


def test_config_velocity_and_texture_are_phase_states(walk):
    m, _, _, s = walk
    dc = m.config_mean.size
    # the bundled model has no texture: give it one, so its normals are compared
    tex = np.linspace(0.0, 0.02, dc)
    m = dataclasses.replace(m, phase=dataclasses.replace(m.phase, texture=tex))
    pn, pc = Plan.build(m, backend="numpy"), Plan.build(m, backend="compiled")
    a, b = _copy(s), _copy(s)
    # a commanded pace on every other agent (gait.py): the clock's shift and the stride
    told = np.arange(len(a.keys)) % 2 == 1
    for x in (a, b):
        x.shift[told], x.amp[told] = -0.2, 0.6
    ds = 2 * dc + cy.PHASE_INPUTS
    b.hist[:, dc:2 * dc] = (b.hist[:, :dc] - b.hist[:, ds:ds + dc]) * m.fps
    want = ps.config(pn, b)
    f = pc.frame
    cfg = np.empty_like(want)
    fr.phase_config(a.hist, a.phase, a.log_rate, a.shift, a.amp, pn.stand, pn.stride_weight,
                    a.carry, a.blend,
                    a.keys, a.t, a.variation, f.coef, f.kind, f.texture, f.modelled,
                    f.config_mean, True, f.clock[5], dc, ds, ps.STREAM_TEXTURE, cfg)
    assert f.texture.size
    np.testing.assert_allclose(cfg, want, atol=TOL, rtol=0)
    np.testing.assert_allclose(a.hist, b.hist, atol=TOL, rtol=0)


def test_pose_is_plans_pose(walk):
    m, pn, pc, s = walk
    cfg = ps.config(pn, s)
    cfg[0, 7:10] = 0.0  # an exponential map of angle 0 (sinc at 0)
    qa, pa = pc.pose(cfg)
    qb, pb = pn.pose(cfg)
    np.testing.assert_allclose(qa, qb, atol=TOL, rtol=0)
    np.testing.assert_allclose(pa, pb, atol=TOL, rtol=0)
    assert np.array_equal(pa == 0, pb == 0)  # the same joints skipped


def test_root_is_integrate_root_and_place(walk):
    m, pn, pc, s = walk
    cfg = ps.config(pn, s)
    yaw, ground, q, trans = ft.integrate_root(cfg[:, :ft.ROOT_DIMS], s.yaw, s.ground, m.fps)
    a = _copy(s)
    ta, qa = pc.frame.root(a, cfg, True)
    for x, y in ((a.yaw, yaw), (a.ground, ground), (qa, q), (ta, trans)):
        np.testing.assert_allclose(x, y, atol=TOL, rtol=0)
    b = _copy(s)
    for x, y in zip(place(b, cfg, pc), place(b, cfg), strict=True):
        np.testing.assert_allclose(x, y, atol=TOL, rtol=0)


def test_soft_reach_is_iks():
    from varimo.fast import feet as fr_feet
    from varimo.runtime.ik import SOFT_REACH, soft_reach

    length = 0.9
    for d0 in (0.5, 0.88, 0.895, 0.9):
        for d in np.linspace(0.4, 1.3, 181):
            for soft in (SOFT_REACH, 0.1, 0.0):
                want = float(soft_reach(np.array(d), np.array(d0), length, soft))
                assert abs(fr_feet._soft_reach(d, d0, length, soft) - want) <= 1e-15


def _lock_copy(s: LockState) -> LockState:
    return LockState(*(a.copy() for a in dataclasses.astuple(s)))


@pytest.mark.parametrize("standing,grip", [(False, 1.0), (True, 1.0), (False, 0.5)])
def test_feet_are_footlocks(walk, standing, grip):
    """Teacher forcing over 60 frames of a walk (contacts start, hold and end, so the IK
    runs): each frame both locks step from the NumPy lock's state; ``standing``: a third of
    the legs each frame are told they stand (``floor.Floor.stands``); ``grip``: the model's
    root grip (a run's is about 0.5)."""
    m, pn, _, _ = walk
    m = dataclasses.replace(m, root_grip=grip)
    n = 16
    s = State.start(m, agent_keys(6, n), np.linspace(0.3, 1.5, n))
    lock_n, lock_c = FootLock.build(m), FootLock.build(m, "compiled")
    assert lock_c.compiled is not None and lock_n.compiled is None
    ln = LockState.empty(n, lock_n.n_legs)
    worst, locked, states = 0.0, 0, []
    for t in range(60):
        case = int(pn.frame_cases(np.array([t]))[0])
        yaw0, ground0, pos0 = s.yaw.copy(), s.ground.copy(), s.pos.copy()
        cfg, r = advance(pn, s, case)
        trans, q = root_pose(m, s, cfg, case == 1)
        if t:  # root from feet: from the previous frame (the root's rotation its tilt)
            lc = _lock_copy(ln)
            ga = lock_c.root_from_feet(lc, yaw0, ground0, s.yaw, s.ground, pos0, s.pos, r)
            gb = lock_n.root_from_feet(ln, yaw0, ground0, s.yaw, s.ground, pos0, s.pos, r)
            states.append((ga, gb, lc.velocity, ln.velocity, lc.toe, ln.toe))
        r[:, 0] = q
        lc, ra = _lock_copy(ln), r.copy()
        stands = None
        if standing:
            stands = (np.arange(n)[:, None] + np.arange(lock_n.n_legs) + t) % 3 == 0
        lock_c.apply(lc, trans, ra, stands)
        lock_n.apply(ln, trans, r, stands)
        states.append((ra, r, lc.anchor, ln.anchor, lc.weight, ln.weight, lc.prev, ln.prev))
        for frame in states[-2 if t else -1:]:  # this frame's root step, then its lock
            for x, y in zip(frame[::2], frame[1::2], strict=True):
                worst = max(worst, float(np.nanmax(np.abs(x - y), initial=0.0)))
        np.testing.assert_array_equal(lc.locked, ln.locked)
        np.testing.assert_array_equal(lc.contact, ln.contact)
        locked += int(ln.locked.sum())
    assert locked > 0  # the lock's branches were taken
    assert worst < TOL
