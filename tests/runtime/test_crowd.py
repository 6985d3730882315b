"""Crowd runtime: the batched crowd gives every agent the frames it gets alone, whatever the crowd
size, add order or late joiners; warm-up phase spread; owned buffers; NumPy-only runtime (the
10-minute run is in test_crowd_long.py).

The small models (6 CMU 07 walks at 30 Hz, 8 inducing inputs) are trained once per session
(``tests/runtime/conftest.py``).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import tracemalloc

import numpy as np
import pytest

from varimo.runtime import features as ft
from varimo.runtime.clips import sample_raw
from varimo.runtime.crowd import Crowd
from varimo.runtime.model import load
from varimo.runtime.random import agent_keys


def _run(crowd: Crowd, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """Root positions (N, F, 3) and rotations (N, F, J, 4) of ``frames`` steps, frame by
    frame (``Crowd.record`` checked against it in test_record_stacks_the_steps)."""
    t, r = [], []
    for _ in range(frames):
        f = crowd.step()
        t.append(f.root_positions.copy())
        r.append(f.rotations.copy())
    return np.stack(t, 1), np.stack(r, 1)


def test_record_stacks_the_steps(crowd_model, plan):
    a = Crowd(crowd_model, 3, seed=2, plan=plan)
    b = Crowd(crowd_model, 3, seed=2, plan=plan)
    for x, y in zip(a.record(20), _run(b, 20), strict=True):
        np.testing.assert_array_equal(x, y)


def test_crowd_equals_whole_clip_sampling_and_agents_alone(crowd_model, plan):
    # exact equality: an agent's arithmetic is the same whatever the group (chunked batching),
    # so any difference at all would be a bug (the sampler amplifies rounding into O(1) changes)
    n, frames = 6, 90
    ref_t, ref_r = sample_raw(crowd_model, n, frames, seed=11, plan=plan)
    c = Crowd(crowd_model, n, seed=11, warmup=0, positions=np.zeros((n, 2)), plan=plan,
              feet="raw")
    t, r = _run(c, frames)
    np.testing.assert_array_equal(t, ref_t)
    np.testing.assert_array_equal(r, ref_r)
    keys = agent_keys(11, n)
    for v in (0, 4):
        alone = Crowd(crowd_model, 0, warmup=0, plan=plan, feet="raw")
        alone.add(keys=keys[[v]], positions=np.zeros((1, 2)))
        ta, ra = _run(alone, frames)
        np.testing.assert_array_equal(ta[0], ref_t[v])
        np.testing.assert_array_equal(ra[0], ref_r[v])


def test_add_order_late_joiners_and_removal_do_not_change_agents(crowd_model, plan):
    n, frames, late = 5, 60, 7
    ref_t, ref_r = sample_raw(crowd_model, n, frames, seed=3, plan=plan)
    keys = agent_keys(3, n)
    c = Crowd(crowd_model, 0, warmup=0, plan=plan, feet="raw")
    first = c.add(keys=keys[[3, 1]], positions=np.zeros((2, 2)))
    order = [3, 1]
    got: dict[int, list] = {3: [], 1: []}
    extra = None
    for t in range(frames + late):
        if t == late:  # joiners at frame 0 while the others are at frame 7 (case 4)
            c.add(keys=keys[[4, 0, 2]], positions=np.zeros((3, 2)))
            order += [4, 0, 2]
            for k in (4, 0, 2):
                got[k] = []
            extra = c.add(2)  # two more agents, removed again below
        if t == late + 2:
            c.remove(extra)
            c.remove(first[1])  # agent of key 1 leaves; the others must not notice
            order.remove(1)
        f = c.step()
        for row, k in enumerate(order):
            got[k].append(f.rotations[row].copy())
    for k in (3, 4, 0, 2):
        np.testing.assert_array_equal(np.stack(got[k][:frames]), ref_r[k])
    np.testing.assert_array_equal(np.stack(got[1]), ref_r[1, :late + 2])


def test_warmup_spreads_phase_and_places_agents(crowd_model, plan):
    n = 12
    pos = np.column_stack([np.arange(n) * 2.0, np.full(n, -1.0)])
    heads = np.linspace(-3, 3, n)
    c = Crowd(crowd_model, n, seed=5, warmup=1.2, positions=pos, headings=heads, plan=plan,
              feet="raw")
    w = c.frame_index
    assert np.all((w >= 0) & (w < round(1.2 * crowd_model.fps)))
    assert len(np.unique(w)) >= n // 2  # spread over the cycle, not in lockstep
    f = c.step()
    _, ref_r = sample_raw(crowd_model, n, int(w.max()) + 1, seed=5, plan=plan)
    for a in range(n):  # the first visible frame is frame w of the agent's own clip
        np.testing.assert_array_equal(f.rotations[a, 1:], ref_r[a, w[a], 1:])
    # one frame of walking (< 0.1 m at 30 Hz for speeds below 3 m/s) from the start position
    assert np.all(np.linalg.norm(f.root_positions[:, [0, 2]] - pos, axis=1) < 0.1)
    yaw = ft.split_root(f.root_rotations)[0]
    assert np.all(np.abs(np.angle(np.exp(1j * (yaw - heads)))) < 0.6)


def test_step_writes_into_owned_or_given_buffers(crowd_model, plan):
    c = Crowd(crowd_model, 20, seed=1, warmup=0, plan=plan)
    f1 = c.step()
    f2 = c.step()
    for a, b in zip(f1, f2, strict=True):
        assert np.shares_memory(a, b)  # the same buffers every frame
    j = crowd_model.n_joints
    out = (np.zeros((20, 3)), np.zeros((20, 4)), np.zeros((20, j, 4)))
    from varimo.runtime.crowd import Frame

    f3 = c.step(out=Frame(*out))
    assert f3.rotations is out[2] and np.all(np.linalg.norm(out[2], axis=-1) > 0.99)
    for _ in range(5):
        c.step()
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    for _ in range(20):
        c.step()
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert grown < 64 * 1024  # temporaries are freed each frame; nothing accumulates


def test_input_validation(crowd_model, plan):
    c = Crowd(crowd_model, 2, plan=plan, warmup=0)
    with pytest.raises(ValueError, match="positions"):
        c.add(2, positions=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="variation"):
        c.add(1, variation=-1.0)
    with pytest.raises(ValueError, match="no agents"):
        c.remove([99])
    with pytest.raises(ValueError, match="warmup"):
        Crowd(crowd_model, 1, warmup=-1.0, plan=plan)
    with pytest.raises(ValueError, match="points"):
        c.steer_to(np.zeros((2, 4)))


def test_runtime_steps_a_crowd_without_optional_packages(crowd_model_path):
    code = textwrap.dedent(f"""
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] in ('scipy', 'pxr', 'pygltflib', 'pyrender'):
                    raise ImportError('blocked: ' + name)
        sys.meta_path.insert(0, Block())
        from varimo.runtime.model import load
        from varimo.runtime.crowd import Crowd
        m = load({str(crowd_model_path)!r})
        c = Crowd(m, 5, seed=2, warmup=0.2)
        c.steer_to([[3.0, 3.0]])
        for _ in range(10):
            f = c.step()
        bad = [k for k in sys.modules if k.split('.')[0] in ('scipy', 'pxr', 'pygltflib',
                                                            'pyrender')]
        print(f.rotations.shape, bad)
    """)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"(5, {load(crowd_model_path).n_joints}, 4) []"


def test_bake_writes_a_variant_library(crowd_model_path, crowd_model, tmp_path):
    import json

    from varimo.cli import main
    from varimo.formats import read_bvh
    from varimo.runtime.clips import sample

    out = tmp_path / "lib"
    assert main(["bake", str(crowd_model_path), "--agents", "3", "--seconds", "1.5", "-o",
                 str(out), "--format", "bvh", "--seed", "4"]) == 0
    info = json.loads((out / "library.json").read_text())
    assert info["files"] == [f"variant_{v:03d}.bvh" for v in range(3)]
    frames = int(round(1.5 * crowd_model.fps))
    ref = sample(crowd_model, 3, frames, seed=4, feet=True, smooth=True)  # what bake runs
    for v in range(3):
        m = read_bvh(out / f"variant_{v:03d}.bvh")
        assert m.n_frames == frames
        # the file holds variant v of model.sample(seed=4) (BVH stores 6 decimals of cm)
        np.testing.assert_allclose(m.root_translation, ref.root_translation[v], atol=1e-6)
    assert main(["bake", str(crowd_model_path), "--agents", "1", "--seconds", "1", "-o",
                 str(out), "--format", "fbx"]) == 2
