"""The pipeline's step against the reference sampler's (``reference_sampler.py``), its parts
against naive references, and its independence of the batch an agent is stepped in.

Tolerances: the batched path sums the same products in another order (the kernel exponent is
one matmul over [x, x^2]; units are stacked), so it differs from ``SLFMPredictor.predict`` by
rounding amplified by the whitening factors R (|R| up to ~1e4 here): measured 2e-11 per step on
the CMU walk model. 1e-8 leaves room for other models while catching any change of meaning
(a different input, draw or stream moves a frame by > 1e-3).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.runtime import reference_sampler as sampler
from varimo.runtime import clips
from varimo.runtime import features as ft
from varimo.runtime.kernels import draw
from varimo.runtime.plan import Plan
from varimo.runtime.random import agent_keys, normals
from varimo.runtime.rows import BLOCK, THREAD_ROWS
from varimo.runtime.state import State
from varimo.runtime.stepper import step


def test_normals_of_many_streams_equal_one_stream_at_a_time():
    keys = agent_keys(4, 37)
    frames = np.arange(37) * 3
    streams = np.array([1, 7, 42, 200], dtype=np.uint64)
    for k in (1, 2, 3, 7):
        z = normals(keys, frames, k, stream=streams)
        for i, s in enumerate(streams):
            np.testing.assert_array_equal(z[:, i], normals(keys, frames, k, stream=int(s)))


def test_level_fk_equals_features_heading_positions(paper_model, paper_plan):
    rng = np.random.default_rng(0)
    cfg = paper_model.config_mean + 0.3 * rng.standard_normal((16, paper_model.config_mean.size))
    fk = paper_plan.fk_joints
    np.testing.assert_allclose(paper_plan.heading_positions(cfg)[:, fk],
                               ft.heading_positions(paper_model.skeleton, cfg)[:, fk], atol=1e-12)
    # the joints FK skips are read by no predictor (their dynamic feature is never an input)
    ds, dc = ft.state_size(paper_model.n_joints), paper_model.config_mean.size
    skipped = np.setdiff1d(np.arange(paper_model.n_joints), fk)
    assert skipped.size > 0
    for u in paper_model.units:
        for idx in u.inputs.values():
            e = idx % ds - dc
            assert not np.isin(e[e >= 0] // 3, skipped).any()


def test_draw_equals_sampler_draw():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((5, 4, 3, 3))
    cov = a @ np.swapaxes(a, -1, -2)
    cov[0, 0] = np.diag([1.0, 1.0, 0.0])  # degenerate and singular
    mean = rng.standard_normal((5, 4, 3))
    z = rng.standard_normal((5, 4, 3))
    var = rng.uniform(0, 2, (5, 4))
    got = draw(mean, cov, z, var)
    for i in range(4):
        np.testing.assert_allclose(got[:, i], sampler._draw(mean[:, i], cov[:, i], z[:, i],
                                                            var[:, i]), atol=1e-12)


def test_step_equals_sampler_step_from_the_same_state(paper_model, paper_plan):
    """Teacher forcing: each frame both steps start from the lead's own state (all 4 cases)."""
    n = 16
    b = sampler.Batch.start(paper_model, agent_keys(5, n), np.linspace(0.2, 1.5, n))
    worst = 0.0
    plan = paper_plan
    for t in range(40):
        s = State.start(paper_model, b.keys.copy(), b.variation.copy())
        s.hist[...], s.pos[...], s.yaw[...] = b.history(), b.pos, b.yaw
        s.ground[...], s.t[...] = b.ground, t
        ref = sampler.step(paper_model, b)
        got = step(plan, s, ft.case_of_frame(t))
        for r, g in zip(ref, got, strict=True):
            worst = max(worst, float(np.abs(r - g).max()))
        np.testing.assert_allclose(s.pos[:, plan.fk_joints], b.pos[:, plan.fk_joints], atol=1e-8)
        np.testing.assert_allclose(s.hist[:, : b.config.shape[-1]], b.config[:, 0], atol=1e-8)
    assert worst < 1e-8


def test_sample_equals_sampler_sample_over_a_short_clip(paper_model, paper_plan):
    # free-running, the model amplifies rounding by ~1.3x a frame at 30 Hz, so only a short
    # clip is compared (8 frames: 1e-11 grows to < 1e-9)
    kw = dict(seed=2, variation=0.8, yaw=0.3)
    ref = sampler.sample(paper_model, 3, 8, **kw)
    got = clips.sample(paper_model, 3, 8, feet="clean", smooth=True, plan=paper_plan, **kw)
    np.testing.assert_allclose(got.root_translation, ref.root_translation, atol=1e-7)
    np.testing.assert_allclose(got.rotations, ref.rotations, atol=1e-7)
    raw_ref = sampler.sample(paper_model, 3, 8, smooth=False, feet=False, **kw)
    raw = clips.sample_raw(paper_model, 3, 8, plan=paper_plan, **kw)
    np.testing.assert_allclose(raw[1], raw_ref.rotations, atol=1e-7)


def test_an_agent_is_bit_identical_whatever_the_batch(either_model):
    # 21 agents span three chunks of 8; agent 17 sits at row 1 of the third, alone at row 0
    plan = Plan.build(either_model)
    t_all, r_all = clips.sample_raw(either_model, 21, 120, seed=8, plan=plan)
    for v in (0, 17, 20):
        t1, r1 = clips.sample_raw(either_model, 1, 120, seed=8, first_agent=v, plan=plan)
        np.testing.assert_array_equal(t1[0], t_all[v])
        np.testing.assert_array_equal(r1[0], r_all[v])


def test_threads_change_no_bit(either_model):
    from varimo.runtime.crowd import Crowd

    crowd_model = either_model
    plan = Plan.build(crowd_model)
    threaded = Plan.build(crowd_model, threads=2)
    n = 1110  # > BLOCK rows; padded to 1112 = two parts of 560 and 552 rows
    assert n > BLOCK and min(2, (n + 2) // THREAD_ROWS) == 2
    # warm-up spreads the agents over the cases of equation (2) (gathered rows, not in place),
    # some are steered (a steered row must not change its unsteered neighbours)
    a = Crowd(crowd_model, n, seed=3, warmup=0.3, plan=plan)
    b = Crowd(crowd_model, n, seed=3, warmup=0.3, plan=threaded)
    for c in (a, b):
        c.steer_to([[2.0, 5.0]], ids=c.ids[:100])  # only rows of the first thread part
    for _ in range(12):
        fa, fb = a.step(), b.step()
        np.testing.assert_array_equal(fa.rotations, fb.rotations)
        np.testing.assert_array_equal(fa.root_positions, fb.root_positions)
    with pytest.raises(ValueError, match="threads"):
        Plan.build(crowd_model, threads=0)


def test_flop_count_matches_a_direct_count(paper_model, paper_plan):
    plan = paper_plan
    total = 0
    for u in paper_model.units:
        p = u.predictors[4]
        L, M, D = p.Z.shape
        P = p.n_outputs
        d = max(b.idx.shape[1] for st in plan.stages[4] for b in st if u.unit in b.units)
        pairs = sum(L - l for l in range(L))  # the upper triangle of V^T V, C block by block
        total += 2 * (d * L * M + d * L + L * M * M + L * M + pairs * M * M + pairs * M
                      + L * M + P * L * L + P * P * L + P * L)
    assert plan.flops_per_agent(4) == total


def test_sample_validates_input(crowd_model):
    with pytest.raises(ValueError, match="n_variants"):
        clips.sample(crowd_model, 0, 5)
    with pytest.raises(ValueError, match="variation"):
        clips.sample(crowd_model, 1, 5, variation=-1.0)
