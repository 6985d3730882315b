"""The one-call path of planted steady frames (``runtime/fused.py``, ``varimo.fast.planted``):
the same bits as the frame stepped kernel by kernel, for any crowd, thread count and block."""

from __future__ import annotations

import numpy as np
import pytest

from varimo.runtime import fused, steering
from varimo.runtime.crowd import Crowd
from varimo.runtime.plan import Plan

pytest.importorskip("varimo.fast")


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
