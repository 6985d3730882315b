"""Seamless loops (``varimo.runtime.looping``): the cut lands on whole cycles of a periodic
motion, and on the bundled walk model the seam is no bigger than an ordinary frame step."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from varimo.runtime import load
from varimo.runtime.looping import find_loop, make_loop, source_frames
from varimo.runtime.rotations import quat_about_axis
from varimo.runtime.skeleton import Motion, Skeleton

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "cmu07_walk.npz"


def _periodic(period: int, n: int, seed: int = 0) -> Motion:
    skel = Skeleton(names=["root", "a", "b"], parents=[-1, 0, 1],
                    offsets=np.array([[0, 1.0, 0], [0, -0.5, 0], [0, -0.5, 0]]))
    t = np.arange(n)
    ang = 0.6 * np.sin(2 * np.pi * t / period)
    ang += np.random.default_rng(seed).normal(0, 0.002, n)  # capture-like jitter
    rot = np.stack([quat_about_axis(1, 0 * ang), quat_about_axis(0, ang),
                    quat_about_axis(0, 0.5 * ang)], axis=1)
    root = np.stack([np.zeros(n), np.full(n, 1.0), t * 0.01], axis=1)
    return Motion(skeleton=skel, fps=120.0, root_translation=root, rotations=rot)


def test_a_periodic_motion_loops_on_whole_cycles():
    period = 97
    motion = _periodic(period, 600)
    cut = find_loop(motion, int(2.1 * period))
    # lengths 0.85-1.15x of 2.1 periods hold exactly one whole count (2 periods); the
    # jitter may move the best frame by one
    assert abs((cut.stop - cut.start) - 2 * period) <= 1
    loop, _ = make_loop(motion, int(2.1 * period))
    assert loop.n_frames == cut.stop - cut.start
    np.testing.assert_allclose(loop.meta["loop"]["displacement"],
                               motion.root_translation[cut.stop] - motion.root_translation[
                                   cut.start])


def test_too_short_a_motion_is_refused():
    with pytest.raises(ValueError, match="cannot hold a loop"):
        find_loop(_periodic(50, 40), 100)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return 2 * np.arccos(np.clip(np.abs((a * b).sum(-1)), 0, 1))


def test_a_looped_walk_variant_has_no_visible_seam():
    model = load(SAMPLE)
    n = int(3 * model.fps)
    for motion in model.sample(3, source_frames(n, model.fps), seed=0).motions():
        loop, cut = make_loop(motion, n)
        assert 0.85 * n <= loop.n_frames <= 1.15 * n
        r = loop.rotations[:, 1:]  # the root's heading is root motion, carried by the engine
        steps = np.array([_angle(r[k], r[k + 1]).max() for k in range(len(r) - 1)])
        seam = _angle(r[-1], r[0]).max()
        raw = _angle(motion.rotations[cut.stop - 1, 1:], motion.rotations[cut.start, 1:]).max()
        # invisible: the jump from the last frame to the first is no bigger than the clip's
        # ordinary steps (its 99th percentile), where cutting without the blend is not
        assert seam <= np.percentile(steps, 99), (seam, np.percentile(steps, 99))
        assert raw > seam
        assert np.all(np.isfinite(loop.rotations)) and np.all(np.isfinite(loop.root_translation))
