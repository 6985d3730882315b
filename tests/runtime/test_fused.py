"""The one-call path of planted steady frames (``runtime/fused.py``, ``varimo.fast.planted``):
the same bits as the frame stepped kernel by kernel, for any crowd, thread count and block."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from varimo.runtime import fused, steering
from varimo.runtime.crowd import Crowd
from varimo.runtime.floor import Floor
from varimo.runtime.plan import Plan

from .helpers import one_shot

pytest.importorskip("varimo.fast")


@pytest.fixture(scope="module")
def floor_model(sample_model):
    """The bundled walk with a floor that acts (``floor.Floor``): every take standing on both
    feet over part of the cycle, each foot standing half of it (the walk's own never acts)."""
    f = np.zeros_like(sample_model.floor)
    f[0, 0], f[0, 1] = 0.8, 0.3  # the share standing: 0.5 to 1.1 along the cycle
    f[1, 0] = 0.01  # the lower foot's height then, m
    f[2, 0] = f[3, 0] = 0.9  # each foot stands half the cycle
    f[2, 2], f[3, 2] = 0.2, -0.2
    m = replace(sample_model, floor=f)
    assert Floor.of(m) is not None
    return m


def _frames(model, n: int, frames: int, one_call: bool, monkeypatch, threads: int = 1,
            **kw) -> np.ndarray:
    """``frames`` steps of a planted crowd, root positions and rotations flattened per frame
    (F, N, 3 + 4 J); ``one_call`` False steps every frame kernel by kernel."""
    with monkeypatch.context() as m:
        if not one_call:
            m.setattr(fused, "applies", lambda *a: False)
        c = Crowd(model, n, seed=5, plan=Plan.build(model, threads, "compiled"), **kw)
        out = []
        for _ in range(frames):
            f = c.step()
            out.append(np.concatenate([f.root_positions, f.rotations.reshape(n, -1)], 1))
    return np.stack(out)


@pytest.mark.parametrize("n", [1, 13])
def test_the_one_call_frame_is_the_kernels_frame_bit_for_bit(sample_model, monkeypatch, n):
    # 13 agents: a chunk and a padded one; the lock, root and config all in the frame
    a = _frames(sample_model, n, 40, True, monkeypatch)
    b = _frames(sample_model, n, 40, False, monkeypatch)
    assert np.isfinite(a).all() and np.array_equal(a, b)


def test_the_floor_in_one_call_is_the_kernels_floor(floor_model, monkeypatch):
    # the floor shifts the shown root and tells the lock which feet stand (fast/floor.py)
    a = _frames(floor_model, 13, 40, True, monkeypatch)
    b = _frames(floor_model, 13, 40, False, monkeypatch)
    assert np.isfinite(a).all() and np.array_equal(a, b)
    with monkeypatch.context() as m:  # and the floor acted: without it the frames differ
        m.setattr(Floor, "of", classmethod(lambda cls, model: None))
        c = _frames(floor_model, 13, 40, False, monkeypatch)
    assert np.abs(a - c).max() > 1e-3


@pytest.mark.parametrize("end", ["repeat", "hold"])
def test_a_one_shot_actions_end_in_one_call_is_the_kernels(sample_model, monkeypatch, end):
    # 200 frames: the made-up action (half a stride) repeats 2-3 times, or ends and holds
    model = one_shot(sample_model, end)
    assert Plan.build(model, 1, "compiled").planted is not None
    a = _frames(model, 13, 200, True, monkeypatch)
    b = _frames(model, 13, 200, False, monkeypatch)
    assert np.isfinite(a).all() and np.array_equal(a, b)
    # and recorded in blocks of frames
    c = Crowd(model, 13, seed=5, backend="compiled")
    trans, rots = c.record(200)
    got = np.concatenate([trans, rots.reshape(13, 200, -1)], 2).transpose(1, 0, 2)
    assert np.array_equal(got, b)
    s, dc, ds = c._state, c.plan.frame.dc, c.plan.frame.ds
    if end == "repeat":  # the end acted in the blocks: repetitions began and turned back
        assert np.abs(s.carry[:13]).max() > 1e-3 and np.abs(s.turn[:13]).max() > 0
    else:  # held at the end, the residual is the last one's decay, not a prediction
        assert np.all(s.phase[:13] == np.pi)
        keep = model.phase.keep(model.fps)
        assert np.array_equal(s.hist[:13, :dc], keep * s.hist[:13, ds:ds + dc])


def test_the_compiled_floor_agrees_with_numpys(floor_model):
    # frame by frame the backends' floors give the same shift and standing feet to rounding
    phase = np.linspace(0.0, 2 * np.pi, 50)
    pos = np.random.default_rng(0).normal(0.0, 0.05, (50, floor_model.n_joints, 3))
    f = Floor.of(floor_model)
    legs = np.array([0, 1])
    p1, p2 = pos.copy(), pos.copy()
    s1, st1 = f.plant(phase, p1, legs)
    from varimo.fast import floor_step

    s2, st2 = f.plant(phase, p2, legs, floor_step)
    assert np.abs(s1).max() > 1e-3 and st1.any() and not st1.all()
    np.testing.assert_allclose(s2, s1, atol=1e-12, rtol=0)  # a dot product of B terms
    np.testing.assert_allclose(p2, p1, atol=1e-12, rtol=0)
    assert np.array_equal(st1, st2)


def test_one_call_frames_do_not_depend_on_threads(sample_model, monkeypatch):
    # 70 agents over two threads: rows split at a chunk boundary (rows.thread_parts)
    a = _frames(sample_model, 70, 12, True, monkeypatch, threads=2)
    b = _frames(sample_model, 70, 12, False, monkeypatch, threads=1)
    assert np.array_equal(a, b)


def test_a_recording_in_blocks_is_the_crowd_stepped_frame_by_frame(sample_model, monkeypatch):
    # past two blocks' boundaries, with a callback that must come once a frame
    frames = 2 * fused.BLOCK_FRAMES + 7
    calls = []
    c = Crowd(sample_model, 3, seed=5, backend="compiled")
    trans, rots = c.record(frames, on_frame=lambda: calls.append(1))
    ref = _frames(sample_model, 3, frames, False, monkeypatch)
    got = np.concatenate([trans, rots.reshape(3, frames, -1)], 2).transpose(1, 0, 2)
    assert len(calls) == frames
    assert np.array_equal(got, ref)
    # the crowd goes on from where the blocks left it, as if stepped: its buffers hold the last
    # frame and its state the next
    last = c.step()
    more = _frames(sample_model, 3, frames + 1, False, monkeypatch)[-1]
    assert np.array_equal(np.concatenate([last.root_positions, last.rotations.reshape(3, -1)],
                                         1), more)


def test_a_lone_sample_is_its_crowd_agent(sample_model):
    # Model.sample records through the blocks; variant 2 alone is agent 2 of a crowd of four
    whole = sample_model.sample(4, 90, seed=3, backend="compiled")
    alone = sample_model.sample(1, 90, seed=3, first_agent=2, backend="compiled")
    np.testing.assert_array_equal(alone.rotations[0], whole.rotations[2])
    np.testing.assert_array_equal(alone.root_translation[0], whole.root_translation[2])


def test_steered_and_raw_agents_take_the_kernel_path(sample_model):
    c = Crowd(sample_model, 2, seed=5, backend="compiled")
    c.step()
    assert fused.applies(c, 0, c._targets.take(slice(0, 2)))
    c.steer_heading(np.array([1.0, 0.0]))
    assert not fused.applies(c, 0, c._targets.take(slice(0, 2)))
    assert c._targets.mode[0] == steering.HEADING
    assert not fused.applies(Crowd(sample_model, 1, feet="raw", backend="compiled"), 0, None)
    assert not fused.applies(Crowd(sample_model, 1, backend="numpy"), 0, None)


def _churn(model, one_call: bool, monkeypatch) -> np.ndarray:
    """A crowd that gains and loses agents between steps (groups at different frames, stepped
    from copied rows), its frames flattened as ``_frames``'s."""
    with monkeypatch.context() as m:
        if not one_call:
            m.setattr(fused, "applies", lambda *a: False)
        c = Crowd(model, 3, seed=5, backend="compiled")
        out = []
        for t in range(24):
            if t == 5:
                c.add(2)
            if t == 15:
                c.remove(c.ids[1])
            f = c.step()
            out.append(np.concatenate([f.root_positions, f.rotations.reshape(len(c), -1)],
                                      1).ravel())
    return np.concatenate(out)


def test_agents_joining_and_leaving_get_the_same_bits(sample_model, monkeypatch):
    assert np.array_equal(_churn(sample_model, True, monkeypatch),
                          _churn(sample_model, False, monkeypatch))


def _recorded(model, frames: int, one_call: bool, monkeypatch, on_frame=None) -> np.ndarray:
    """``Crowd.record`` of 3 planted agents, flattened per frame (F, N, 3 + 4 J)."""
    with monkeypatch.context() as m:
        if not one_call:
            m.setattr(fused, "applies", lambda *a: False)
        c = Crowd(model, 3, seed=5, backend="compiled")
        trans, rots = c.record(frames, on_frame=None if on_frame is None else
                               (lambda: on_frame(c)))
    return np.concatenate([trans, rots.reshape(3, frames, -1)], 2).transpose(1, 0, 2)


def test_a_recording_on_a_floor_is_the_kernels(floor_model, monkeypatch):
    # many frames a call with a floor that shifts the root: its shift is not the clock's (the
    # recording's blocks once ran the clock at the floor's shift)
    a = _recorded(floor_model, 150, True, monkeypatch)
    b = _recorded(floor_model, 150, False, monkeypatch)
    assert np.array_equal(a, b)


def test_a_command_from_the_progress_callback_still_steers(sample_model, monkeypatch):
    # record's callback comes after each block of one-call frames: a command given from it
    # acts from the block's end on, frame by frame, where before it acted on the next frame
    calls = []

    def steer(c):
        calls.append(1)
        if len(calls) == 10:
            c.steer_heading(np.array([2.0, -2.0, 0.5]))

    frames = fused.BLOCK_FRAMES + 60
    free = _recorded(sample_model, frames, True, monkeypatch)
    got = _recorded(sample_model, frames, True, monkeypatch, on_frame=steer)
    assert len(calls) == frames
    block = fused.BLOCK_FRAMES
    assert np.array_equal(got[:block + 1], free[:block + 1])  # frame 0 alone, then a block
    assert np.abs(got[-1] - free[-1]).max() > 0.1  # the agents turned after it


@pytest.mark.parametrize("kind", ["float32", "strided"])
def test_a_callers_out_buffers_of_any_layout(sample_model, kind):
    # the kernel is compiled for contiguous float64 frames; others go through a copy
    from varimo.runtime.crowd import Frame

    c, ref = (Crowd(sample_model, 2, seed=5, backend="compiled") for _ in range(2))
    j = sample_model.n_joints
    dtype = np.float32 if kind == "float32" else np.float64
    step = 1 if kind == "float32" else 2
    big = [np.zeros((2 * step, 3), dtype), np.zeros((2 * step, 4), dtype),
           np.zeros((2 * step, j, 4), dtype)]
    out = Frame(*(a[::step] for a in big))
    for _ in range(5):
        c.step(out=out)
        want = ref.step()
    tol = 1e-6 if kind == "float32" else 0.0  # float32's rounding of values of order 1
    for a, b in zip(out, want, strict=True):
        np.testing.assert_allclose(a, b, atol=tol, rtol=0)
