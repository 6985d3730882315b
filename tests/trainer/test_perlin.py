"""Perlin-noise baseline (varimo.trainer.baselines.perlin)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime import rotations as R
from varimo.trainer.baselines.perlin import _UNIT_VAR, PerlinBaseline, perlin_1d
from varimo.trainer.evaluate.naturalness import mean_jerk
from varimo.trainer.evaluate.synthetic import toy_walk


def test_noise_is_zero_on_the_lattice_and_smooth() -> None:
    rng = np.random.default_rng(0)
    g = rng.uniform(-1, 1, size=12)
    np.testing.assert_allclose(perlin_1d(np.arange(10.0), g), 0.0, atol=1e-15)
    # the slope at lattice point i is its gradient g_i: one-sided differences agree across it
    h = 1e-6
    for i in (2, 5):
        right = perlin_1d(np.array([i + h]), g)[0] / h
        left = -perlin_1d(np.array([i - h]), g)[0] / h
        assert right == pytest.approx(g[i], abs=1e-5)
        assert left == pytest.approx(g[i], abs=1e-5)


def test_unit_variance_constant_matches_sampling() -> None:
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 1000, size=200_000)
    g = rng.uniform(-1, 1, size=1002)
    # 2e5 samples over 1000 cells: the sample variance is within ~2 % of its mean
    assert np.var(perlin_1d(x, g)) == pytest.approx(_UNIT_VAR, rel=0.05)
    pb = PerlinBaseline(frequency=2.0, octaves=3).fit([toy_walk(2.0), toy_walk(2.0, phase=1)])
    n = pb.noise((400,), 300, np.random.default_rng(2))
    assert np.var(n) == pytest.approx(1.0, rel=0.1)  # 400 curves of 10 s at 2-8 Hz


def test_sigma_is_the_spread_between_takes() -> None:
    # three takes that differ only by a constant lean of the spine about z: -d, 0, +d. Their
    # spread is d * sqrt(2/3) on that DOF and 0 on every other non-root DOF
    base = toy_walk(2.0)
    takes = []
    for lean in (-0.1, 0.0, 0.1):
        rot = base.rotations.copy()
        rot[:, 7] = R.quat_mul(R.quat_about_axis(2, np.full(base.n_frames, lean)), rot[:, 7])
        takes.append(replace(base, rotations=rot))
    pb = PerlinBaseline().fit(takes)
    spine_z = 3 + 3 * 7 + 2
    assert pb.sigma[spine_z] == pytest.approx(0.1 * np.sqrt(2 / 3), rel=0.02)
    others = np.delete(pb.sigma, [spine_z, spine_z - 1, spine_z - 2])
    assert np.all(others < 1e-3)
    assert pb.sigma[0] == 0.0 and pb.sigma[2] == 0.0  # horizontal root noise is off by default


def test_sample_shapes_determinism_and_limits() -> None:
    takes = [toy_walk(2.0, amplitude=a) for a in (0.4, 0.5, 0.6)]
    pb = PerlinBaseline().fit(takes)
    root, rot = pb.sample(4, 40, seed=3)
    assert root.shape == (4, 40, 3) and rot.shape == (4, 40, 9, 4)
    np.testing.assert_allclose(np.linalg.norm(rot, axis=-1), 1.0, atol=1e-12)
    again = pb.sample(4, 40, seed=3)
    np.testing.assert_array_equal(root, again[0])
    assert not np.allclose(root, pb.sample(4, 40, seed=4)[0])
    motions = pb.sample_motions(2, seed=0)
    assert [m.n_frames for m in motions] == [60, 60] and motions[0].fps == 30.0
    with pytest.raises(ValueError, match="longer than every training take"):
        pb.sample(1, 61)
    with pytest.raises(ValueError, match="at least two takes"):
        PerlinBaseline().fit(takes[:1])
    PerlinBaseline(amplitude=0.05).fit(takes[:1]).sample(1, 10)
    with pytest.raises(ValueError, match="resample"):
        PerlinBaseline().fit([takes[0], toy_walk(2.0, fps=60.0)])
    with pytest.raises(RuntimeError, match="fit"):
        PerlinBaseline().sample(1, 10)


def test_zero_amplitude_reproduces_the_source() -> None:
    takes = [toy_walk(2.0, amplitude=a, speed=s) for a, s in ((0.4, 1.0), (0.5, 1.3))]
    pb = PerlinBaseline(amplitude_scale=0.0).fit(takes)
    root, rot = pb.sample(3, 60, seed=0)
    for v in range(3):
        src = min(takes, key=lambda m: np.abs(m.root_translation - root[v]).max())
        np.testing.assert_allclose(root[v], src.root_translation, atol=1e-12)
        dots = np.abs(np.sum(rot[v] * src.rotations, axis=-1))
        np.testing.assert_allclose(dots, 1.0, atol=1e-9)


@pytest.mark.mocap
def test_perlin_on_real_walks_raises_jerk_over_its_source() -> None:
    from varimo.trainer.takes import load_take

    takes = [load_take(mocap_path("cmu-daz-bvh", "07", f"07_0{k}.bvh")) for k in (1, 2, 3)]
    pb = PerlinBaseline().fit(takes)
    assert 0.05 < pb.sigma.max() < 1.0  # radians: walks differ by a few to tens of degrees
    src = takes[0]
    single = PerlinBaseline(amplitude=pb.sigma).fit([src])
    variants = single.sample_motions(4, src.n_frames, seed=0)
    ratio = mean_jerk(variants) / mean_jerk([src])
    # the default 1.5 Hz, 2-octave noise adds about 20 % jerk at 30 Hz; 5 % is a safe floor
    assert ratio > 1.05
