"""evaluate_motions and figure5 (varimo.trainer.evaluate) on synthetic and real takes."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.blas import blas_threads
from varimo.runtime import Motion
from varimo.trainer.baselines.perlin import PerlinBaseline
from varimo.trainer.evaluate import evaluate_motions, figure5
from varimo.trainer.evaluate.figure import first_component
from varimo.trainer.evaluate.synthetic import noise_motion, toy_walk

REQUIRED = ("coverage", "local_diversity", "global_diversity", "pairwise_dtw",
            "nearest_take_distance", "jerk_ratio", "foot_skate_cm_s", "floor_penetration_cm",
            "c2st_accuracy", "out_of_range_fraction")


def _walks(n: int, seed: int, fps: float = 30.0) -> list[Motion]:
    rng = np.random.default_rng(seed)
    return [toy_walk(3.0, fps, amplitude=rng.uniform(0.4, 0.6), frequency=rng.uniform(0.9, 1.1),
                     phase=rng.uniform(0, 6), speed=rng.uniform(1.0, 1.3), name=f"w{seed}_{k}")
            for k in range(n)]


def test_identical_variants() -> None:
    train = _walks(4, 0)
    r = evaluate_motions(train, train, heldout=_walks(4, 1))
    assert set(REQUIRED) <= set(r) and all(isinstance(v, float) for v in r.values())
    assert r["coverage"] == 1.0
    for k in ("local_diversity", "global_diversity", "nearest_take_distance"):
        assert r[k] == pytest.approx(0.0, abs=1e-6), k
    assert r["jerk_ratio"] == pytest.approx(1.0)
    assert r["out_of_range_fraction"] == 0.0
    assert r["pairwise_dtw"] > 0.05  # the takes differ from each other


def test_noise_variants_and_determinism() -> None:
    train, held = _walks(4, 0), _walks(4, 1)
    noise = [noise_motion(3.0, seed=s) for s in range(4)]
    r = evaluate_motions(train, noise, heldout=held)
    assert r["coverage"] == 0.0
    assert r["c2st_accuracy"] >= 0.95
    assert r["jerk_ratio"] > 10 and r["out_of_range_fraction"] > 0.5
    real = evaluate_motions(train, held)
    assert r["local_diversity"] > 10 * real["local_diversity"]
    assert evaluate_motions(train, noise, heldout=held) == r


def test_rates_and_single_motion_arguments() -> None:
    # the same walks captured at 120 Hz and at 30 Hz score alike: windows are in seconds
    lo = evaluate_motions(_walks(3, 0), _walks(3, 1), heldout=_walks(3, 2))
    hi = evaluate_motions(_walks(3, 0, 120.0), _walks(3, 1, 120.0), heldout=_walks(3, 2, 120.0))
    for k in ("local_diversity", "global_diversity", "pairwise_dtw", "coverage"):
        assert hi[k] == pytest.approx(lo[k], rel=0.05, abs=0.02), k
    one = evaluate_motions(_walks(2, 0), _walks(1, 1)[0])
    assert np.isnan(one["pairwise_dtw"])  # a single variant has no pairs
    with pytest.raises(TypeError, match="Motion"):
        evaluate_motions(_walks(2, 0), [np.zeros((3, 3))])
    with pytest.raises(ValueError, match="at least one"):
        evaluate_motions([], _walks(1, 0))


def test_figure5_writes_a_png(tmp_path) -> None:
    train, variants = _walks(3, 0), _walks(15, 1)
    out = figure5(train, variants, tmp_path / "fig" / "pc1.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="reference"):
        figure5(train, variants, tmp_path / "x.png", reference=3)
    # the sign convention makes the component reproducible under feature negation of the data
    rng = np.random.default_rng(0)
    x = [rng.normal(size=(50, 4)) * [3, 1, 1, 1]]
    _, pc = first_component(x, [])
    _, pc_neg = first_component([-x[0]], [])
    np.testing.assert_allclose(pc, pc_neg, atol=1e-9)
    assert abs(pc[0]) > 0.9


@functools.cache
def _cmu07() -> dict[str, Motion]:
    from varimo.runtime.partitions import find_partitions
    from varimo.trainer.levelling import foot_joints, level_take
    from varimo.trainer.takes import load_take

    out = {}
    for k in range(1, 12):  # 07_12 is left out: its root moves at 3.3 m/s (see the report)
        m = load_take(mocap_path("cmu-daz-bvh", "07", f"07_{k:02d}.bvh"))
        m, _ = level_take(m, foot_joints(m.skeleton, find_partitions(m.skeleton)))
        out[m.name] = m
    return out


def _split() -> tuple[list[Motion], list[Motion], list[Motion]]:
    takes = _cmu07()

    def pick(*ks: int) -> list[Motion]:
        return [takes[f"07_{k:02d}"] for k in ks]

    return pick(1, 4, 7, 10), pick(2, 5, 8, 11), pick(3, 6, 9)


@pytest.mark.mocap
def test_real_walks_against_real_walks() -> None:
    train, held, variants = _split()
    r = evaluate_motions(train, variants, heldout=held)
    assert r["coverage"] > 0.8
    assert 0.25 < r["c2st_accuracy"] < 0.75  # chance, within the noise of 4 vs 3 takes
    assert 0.7 < r["jerk_ratio"] < 1.4
    assert r["floor_penetration_cm"] < 0.05 and r["out_of_range_fraction"] < 0.02
    same = evaluate_motions(train, train, heldout=held)
    assert same["coverage"] == 1.0 and same["local_diversity"] < 1e-6


@pytest.mark.mocap
def test_perlin_against_real_walks() -> None:
    train, held, variants = _split()
    real = evaluate_motions(train, variants, heldout=held)
    perlin = PerlinBaseline().fit(train).sample_motions(15, seed=1)
    r = evaluate_motions(train, perlin, heldout=held)
    assert r["coverage"] < 0.2
    assert r["c2st_accuracy"] > 0.7
    assert r["local_diversity"] > 1.5 * real["local_diversity"]
    assert r["floor_penetration_cm"] > 10 * real["floor_penetration_cm"]
    assert r["out_of_range_fraction"] > 2 * real["out_of_range_fraction"]


@pytest.mark.mocap
def test_figure5_on_real_walks(tmp_path) -> None:
    train, _, _ = _split()
    perlin = PerlinBaseline().fit(train).sample_motions(15, seed=0)
    assert figure5(train, perlin, tmp_path / "fig5.png").stat().st_size > 10_000


def test_blas_threads_limits_inside_the_block() -> None:
    threadpoolctl = pytest.importorskip("threadpoolctl")
    with blas_threads(None):
        pass
    with blas_threads(1):
        info = [p for p in threadpoolctl.threadpool_info() if p["user_api"] == "blas"]
        assert all(p["num_threads"] == 1 for p in info)
