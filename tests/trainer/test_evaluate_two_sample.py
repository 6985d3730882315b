"""The 1-NN two-sample test across sequences (varimo.trainer.evaluate.two_sample)."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime import Motion
from varimo.trainer.evaluate.synthetic import noise_motion, toy_walk, toy_walks
from varimo.trainer.evaluate.two_sample import (
    WindowSpace,
    nn_accuracy,
    one_nn_accuracy,
    one_nn_reference,
    raw_windows,
)


def test_windows_are_one_second_every_third_of_a_second() -> None:
    walk = toy_walk(2.0, 30.0)  # 60 frames at 30 Hz: windows start at 0, 10, 20, 30
    w, n_pos = raw_windows(walk, 30.0, 30, 10)
    j = walk.skeleton.n_joints
    assert w.shape == (4, 30, 6 * j + 1) and n_pos == 3 * j
    # root-relative: the root's own position is 0; the last value is the root height in body
    # heights (toy hip at 0.9 m, bobbing 2 cm)
    np.testing.assert_allclose(w[..., :3], 0.0, atol=1e-12)
    height = walk.skeleton.height()
    assert np.all(np.abs(w[..., -1] - 0.9 / height) <= 0.021 / height)
    # heading-free: the same walk heading the other way gives the same windows (to the rounding
    # of two quaternion products, far below 1e-9 body heights)
    turned, _ = raw_windows(toy_walk(2.0, 30.0, heading=2.0), 30.0, 30, 10)
    np.testing.assert_allclose(turned, w, atol=1e-9)
    assert len(raw_windows(toy_walk(0.9, 30.0), 30.0, 30, 10)[0]) == 0  # shorter than a window


def test_the_velocity_scale_balances_positions_and_velocities() -> None:
    space = WindowSpace.fit(toy_walks(4, 0))
    w, n_pos = raw_windows(toy_walks(4, 0)[0], 30.0, 30, 10, space.velocity_scale)
    # the scale is fitted on all four walks, tested on one of them: the two blocks' variances
    # agree to within the spread between walks of one process (a factor of 2, not 40)
    ratio = w[..., n_pos:2 * n_pos].var(0).sum() / w[..., :n_pos].var(0).sum()
    assert 0.5 < ratio < 2.0
    assert space.components.shape == (24, w.shape[1] * w.shape[2])


def test_one_process_reads_chance() -> None:
    # 100 two-second walks per class from one process (4 windows each, so no subsampling). With
    # the query's sequence left out, the nearest of the other 199 sequences is of its own class
    # with probability 99 / 199. Votes of one sequence's windows are correlated, so the standard
    # deviation is at most that of 200 independent votes, sqrt(0.25 / 200) = 0.035: 0.1 is
    # about three of them
    real, gen = toy_walks(100, 1, seconds=2.0), toy_walks(100, 2, seconds=2.0)
    assert one_nn_accuracy(real, gen) == pytest.approx(99 / 199, abs=0.1)


def test_disjoint_processes_are_always_told_apart() -> None:
    small = toy_walks(5, 3, amplitude=(0.2, 0.3))
    large = toy_walks(5, 4, amplitude=(0.7, 0.8))
    assert one_nn_accuracy(small, large) == 1.0
    noise = [noise_motion(3.0, seed=s) for s in range(5)]
    assert one_nn_accuracy(small, noise) == 1.0


def test_a_sequence_never_votes_for_itself() -> None:
    # ten walks alike but for the thigh swing, 0.30, 0.34, ... 0.66 rad, dealt alternately to
    # the two classes: every window's nearest window of ANOTHER sequence is the neighbouring
    # amplitude's, in the other class, so the test reads 0. A window allowed to vote for its own
    # sequence would find itself at distance 0 and every window would be labelled right: 1
    walks = [toy_walk(3.0, 30.0, amplitude=0.30 + 0.04 * k, name=f"a{k}") for k in range(10)]
    assert one_nn_accuracy(walks[0::2], walks[1::2]) == 0.0


def test_exact_copies_read_chance_and_near_copies_read_copying() -> None:
    takes = toy_walks(6, 5)
    # identical sequences are one sequence: a window's nearest windows then come in pairs (a take
    # and its copy, equally near), one of each class, so every vote is split: exactly 0.5
    assert one_nn_accuracy(takes, takes) == 0.5
    copies = [replace(m, name=f"copy of {m.name}") for m in takes]
    assert one_nn_accuracy(takes, copies) == 0.5
    # a copy 1e-6 rad off is another sequence: each window's twin is in the other class, so every
    # window is labelled wrong (copying reads below the real-against-real line)
    rng = np.random.default_rng(0)
    nudged = [replace(m, root_translation=m.root_translation + 1e-6 * rng.normal(size=3))
              for m in takes]
    assert one_nn_accuracy(takes, nudged) == 0.0


def test_subsampling_balances_the_classes() -> None:
    # 2 sequences of 3 windows against 3 of 12: both classes are cut to 6 windows. Points on a
    # line: the real class near 0, the generated near 10, so the result is 1 whatever is drawn
    real = [np.array([[0.0], [0.1], [0.2]]), np.array([[0.3], [0.4], [0.5]])]
    gen = [10.0 + k + np.linspace(0, 0.5, 12)[:, None] for k in range(3)]
    assert nn_accuracy(real, gen, seed=3, n_repeats=4) == 1.0
    # equally near neighbours of both classes share the vote. Real at 0 and 2, generated at 4
    # and -2: each real window has one real and one generated neighbour 2 away (half a vote
    # right), each generated window's nearest is real (wrong): (0.5 + 0.5 + 0 + 0) / 4
    one = [np.array([[0.0]]), np.array([[2.0]])]
    assert nn_accuracy(one, [np.array([[4.0]]), np.array([[-2.0]])]) == 0.25
    with pytest.raises(ValueError, match="two sequences"):
        nn_accuracy(real[:1], gen)
    with pytest.raises(ValueError, match="n_repeats"):
        nn_accuracy(real, gen, n_repeats=0)


def test_the_reference_splits_the_takes_interleaved() -> None:
    takes = toy_walks(8, 6)
    assert one_nn_reference(takes) == one_nn_accuracy(takes[0::2], takes[1::2])
    with pytest.raises(ValueError, match="four takes"):
        one_nn_reference(takes[:3])


@functools.cache
def _cmu07() -> list[Motion]:
    from varimo.trainer.dataset import prepare
    from varimo.trainer.takes import load_takes

    folder = mocap_path("cmu-daz-bvh", "07")
    # 07_12 is another action (the trainer flags it), as everywhere in the project
    return prepare([m for m in load_takes([folder]) if m.name != "07_12"]).motions


@pytest.mark.mocap
def test_real_walks_against_real_walks_and_slow_motion() -> None:
    takes = _cmu07()
    space = WindowSpace.fit(takes)
    # the real-against-real range with these few takes is 0.25-0.60; the interleaved
    # halves (6 and 5 takes) read 0.34 here: neighbouring takes were captured one after
    # another and resemble each other, and interleaving deals them to opposite halves
    assert 0.2 < one_nn_reference(takes, space=space) < 0.6
    assert one_nn_accuracy(takes, takes, space=space) == 0.5
    # the same poses played at half speed (the velocities halve): told apart nearly always
    slow = [replace(m, fps=m.fps / 2) for m in takes]
    assert one_nn_accuracy(takes, slow, space=space) > 0.9
