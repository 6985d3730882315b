"""Issue 17: ``Model.sample`` (``clips.sample``) and ``Crowd`` check their inputs once, at the
boundary, and name a bad one (``runtime/inputs.py``); no non-finite frame leaves the runtime
(``errors.NumericalError`` naming the frame and the variant or agent instead).

Uses the bundled walk model (``samples/cmu07_walk.npz``) and clips of a few frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from varimo.runtime import clips, crowd, inputs
from varimo.runtime.crowd import Crowd
from varimo.runtime.errors import NumericalError
from varimo.runtime.random import agent_keys

NAN, INF = float("nan"), float("inf")
SAMPLE_FILE = Path(__file__).resolve().parents[2] / "samples" / "cmu07_walk.npz"

#: (keyword arguments of sample, error, text the message must hold): one per class of bad input
BAD_SAMPLE = [
    (dict(variation=NAN), ValueError, "variation"),
    (dict(variation=INF), ValueError, "variation"),
    (dict(variation=-0.5), ValueError, "variation"),
    (dict(variation="1"), TypeError, "variation"),
    (dict(variation=[1.0, 2.0, 3.0]), ValueError, "variation"),  # 2 variants, 3 values
    (dict(yaw=NAN), ValueError, "yaw"),
    (dict(ground=[NAN, 0.0]), ValueError, "ground"),
    (dict(ground=[0.0, INF]), ValueError, "ground"),
    (dict(ground="here"), TypeError, "ground"),
    (dict(first_agent=-1), ValueError, "first_agent"),
    (dict(first_agent=1.5), TypeError, "first_agent"),
    (dict(seed=2.0), TypeError, "seed"),
    (dict(seed="5"), TypeError, "seed"),
    (dict(n_frames=INF), TypeError, "n_frames"),
    (dict(n_frames=0), ValueError, "n_frames"),
    (dict(n_frames=np.float64(3)), TypeError, "n_frames"),
    (dict(n_variants=-1), ValueError, "n_variants"),
    (dict(n_variants=True), TypeError, "n_variants"),
]


def _sample(model, **kw):
    args = dict(n_variants=2, n_frames=3)
    args.update(kw)
    return model.sample(args.pop("n_variants"), args.pop("n_frames"), **args)


@pytest.mark.parametrize(("kw", "error", "name"), BAD_SAMPLE,
                         ids=[",".join(f"{k}={v!r}" for k, v in kw.items())
                              for kw, _, _ in BAD_SAMPLE])
@pytest.mark.parametrize("feet", [None, "clean"])  # the crowd path and the whole-clip path
def test_bad_sample_input_is_named(sample_model, kw, error, name, feet):
    with pytest.raises(error, match=name):
        _sample(sample_model, feet=feet, **kw)


@pytest.mark.parametrize(("n", "frames"), [(10 ** 9, 6), (1, 10 ** 12)])
def test_memory_limit_before_allocating(sample_model, n, frames):
    # fails at once (no 7 GiB allocation) and says how to split the work
    with pytest.raises(ValueError, match="GiB") as e:
        sample_model.sample(n, frames)
    assert "batches" in str(e.value) and "Crowd" in str(e.value)


def test_memory_limit_formula(sample_model):
    j = sample_model.n_joints
    frames = inputs.MAX_BYTES // ((j * 4 + 3) * 8)
    inputs.check_memory(1, frames, j)  # exactly at the limit: allowed
    with pytest.raises(ValueError, match="GiB"):
        inputs.check_memory(1, frames + 1, j)


@pytest.mark.parametrize("feet", [None, "clean"])
def test_numpy_integers_are_ordinary(sample_model, feet):
    a = sample_model.sample(2, 5, seed=5, first_agent=1, feet=feet)
    b = sample_model.sample(np.int32(2), np.int64(5), seed=np.int64(5),
                            first_agent=np.uint8(1), feet=feet)
    assert np.array_equal(a.root_translation, b.root_translation)
    assert np.array_equal(a.rotations, b.rotations)


def test_numpy_seed_keys():
    assert np.array_equal(agent_keys(np.int64(5), 3), agent_keys(5, 3))
    assert np.array_equal(agent_keys(np.uint64(2 ** 63 + 1), 2), agent_keys(2 ** 63 + 1, 2))
    assert np.array_equal(agent_keys(-1, 2), agent_keys(2 ** 64 - 1, 2))  # modulo 2**64
    with pytest.raises(ValueError, match="first"):
        agent_keys(0, 1, -1)


BAD_CROWD = [
    (dict(seed=1.5), TypeError, "seed"),
    (dict(seed=np.int64(3), n_agents=-2), ValueError, "n_agents"),
    (dict(n_agents=2.0), TypeError, "n_agents"),
    (dict(variation=NAN), ValueError, "variation"),
    (dict(variation="1"), TypeError, "variation"),
    (dict(headings=NAN), ValueError, "headings"),
    (dict(positions=[[0.0, NAN], [1.0, 0.0]]), ValueError, "positions"),
    (dict(positions="grid"), TypeError, "positions"),
    (dict(warmup=INF), ValueError, "warmup"),
    (dict(warmup="1"), TypeError, "warmup"),
    (dict(threads=0), ValueError, "threads"),
]


@pytest.mark.parametrize(("kw", "error", "name"), BAD_CROWD,
                         ids=[",".join(f"{k}={v!r}" for k, v in kw.items())
                              for kw, _, _ in BAD_CROWD])
def test_bad_crowd_input_is_named(sample_model, kw, error, name):
    kw = {"n_agents": 2, **kw}
    with pytest.raises(error, match=name):
        Crowd(sample_model, **kw)


def test_bad_add_and_steering_input_is_named(sample_model):
    c = Crowd(sample_model, 2, seed=1)
    for call, error, name in [
            (lambda: c.add(-1), ValueError, "n"),
            (lambda: c.add(1.5), TypeError, "n"),
            (lambda: c.add(10 ** 9), ValueError, "GiB"),
            (lambda: c.add(keys=[1.5]), TypeError, "keys"),
            (lambda: c.add(seeds=[1.5]), TypeError, "seed"),
            (lambda: c.add(1, variation=INF), ValueError, "variation"),
            (lambda: c.steer_heading(NAN), ValueError, "yaw"),
            (lambda: c.steer_heading("north"), TypeError, "yaw"),
            (lambda: c.steer_to([NAN, 0.0]), ValueError, "points"),
            (lambda: c.steer_to([1.0, 0.0], max_rate=INF), ValueError, "max_rate"),
            (lambda: c.steer_to([1.0, 0.0], gain=-1.0), ValueError, "gain"),
            (lambda: c.record(INF), TypeError, "frames"),
            (lambda: c.record(10 ** 12), ValueError, "GiB")]:
        with pytest.raises(error, match=name):
            call()
    assert len(c) == 2 and not c._targets.mode.any()  # the refused calls changed nothing


def test_numpy_seed_crowd_is_the_int_seed_crowd(sample_model):
    a, b = Crowd(sample_model, 3, seed=5), Crowd(sample_model, np.int64(3), seed=np.int64(5))
    b.add(np.int16(1), seeds=None)
    a.add(1)
    for _ in range(4):
        fa, fb = a.step(), b.step()
        assert all(np.array_equal(x, y) for x, y in zip(fa, fb, strict=True))


def _poison(module, name: str, monkeypatch, frame: int, row: int = 0, item: int = 0) -> None:
    """Make ``module.name`` (a pipeline step) return NaN in row ``row`` of its output ``item``
    on its ``frame``-th call: a stand-in for a numerical failure finite models never produce."""
    real = getattr(module, name)
    calls = [0]

    def poisoned(*args, **kw):
        out = real(*args, **kw)
        calls[0] += 1
        if calls[0] == frame + 1:
            out[item][row] = np.nan
        return out

    monkeypatch.setattr(module, name, poisoned)


def test_non_finite_clip_frame_raises(sample_model, monkeypatch):
    _poison(clips, "step", monkeypatch, frame=2, row=1)
    with pytest.raises(NumericalError, match="frame 2 of variant 1"):
        sample_model.sample(2, 5, feet="clean")


def test_non_finite_crowd_frame_raises(sample_model, monkeypatch):
    # the frame stepped kernel by kernel (NumPy backend)
    c = Crowd(sample_model, 3, seed=2, backend="numpy")
    c.step()
    _poison(crowd, "advance", monkeypatch, frame=0, row=2, item=1)
    with pytest.raises(NumericalError, match="agent 2's frame 1"):
        c.step()


def test_non_finite_sample_through_the_crowd_raises(sample_model, monkeypatch):
    _poison(crowd, "advance", monkeypatch, frame=3, row=0, item=1)
    with pytest.raises(NumericalError, match="agent 0's frame 3"):
        sample_model.sample(1, 6, backend="numpy")


def _poison_run(monkeypatch, frame: int, row: int) -> None:
    """Make the compiled one-call run (``varimo.fast.PlantedRun.run``) write NaN into row
    ``row`` of its call's frame ``frame`` and stop there, as its kernel does on a bad frame."""
    fast = pytest.importorskip("varimo.fast")
    real = fast.PlantedRun.run

    def poisoned(self, s, lk, n_frames, trans, q, rots):
        if frame >= n_frames or row >= trans.shape[1]:
            return real(self, s, lk, n_frames, trans, q, rots)
        real(self, s, lk, frame + 1, trans, q, rots)  # the agents advance up to the bad frame
        trans[frame, row, 1] = np.nan
        return frame

    monkeypatch.setattr(fast.PlantedRun, "run", poisoned)


def test_non_finite_frame_of_the_one_call_path_raises(sample_model, monkeypatch):
    # a steady planted frame runs in one compiled call (runtime/fused.py): its NaN is caught
    # by the crowd's check as a frame stepped kernel by kernel is
    c = Crowd(sample_model, 3, seed=2, backend="compiled")
    c.step()
    _poison_run(monkeypatch, frame=0, row=2)
    with pytest.raises(NumericalError, match="agent 2's frame 1"):
        c.step()


def test_non_finite_frame_of_a_recorded_block_raises(sample_model, monkeypatch):
    # a sample's steady frames are recorded in blocks of one-call runs (fused.record_blocks):
    # frame 3 of the clip is frame 2 of the first block (frame 0 is stepped alone)
    pytest.importorskip("varimo.fast")
    _poison_run(monkeypatch, frame=2, row=0)
    with pytest.raises(NumericalError, match="agent 0's frame 3"):
        sample_model.sample(1, 6, backend="compiled")


@pytest.mark.parametrize("variation", [INF, NAN, -1.0])
def test_cli_refuses_non_finite_variation(variation):
    # `varimo sample --variation inf` used to exit 0 with a BVH of nan
    from varimo.commands.sample import check_counts
    from varimo.runtime.errors import VarimoError

    with pytest.raises(VarimoError, match="--variation"):
        check_counts(1, 0.05, variation)


@pytest.mark.parametrize("command", ["sample", "bake"])
def test_cli_exits_2_on_infinite_variation(command, tmp_path):
    from tests.cli.helpers import assert_clear_error, varimo

    size = ["-n", "1"] if command == "sample" else ["--agents", "1"]
    r = varimo(command, SAMPLE_FILE, *size, "--seconds", "0.05", "--variation", "inf",
               "-o", tmp_path / "out")
    assert_clear_error(r, "--variation")
    assert not (tmp_path / "out").exists()  # nothing written, no BVH of nan
