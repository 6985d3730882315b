"""The phase estimate (``trainer/phase.py``) against known answers: a synthetic sinusoidal gait,
a synthetic time-warped one-shot action and a real CMU walk; the mean cycle fit and the clock
(``runtime/cycle.py``, ``trainer/phase_dataset.py``) against their definitions."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime import cycle as cy
from varimo.runtime import features as ft
from varimo.runtime.partitions import partitions_from_mapping
from varimo.runtime.skeleton import Skeleton
from varimo.trainer.phase import PhaseEstimator, PhaseTrack, crossing_phase
from varimo.trainer.phase_dataset import fit_clock, fit_cycle

FPS = 60.0


def _skeleton() -> Skeleton:
    names = ("hips", "lThigh", "lShin", "rThigh", "rShin", "chest")
    parents = (-1, 0, 1, 0, 3, 0)
    off = [[0, 0, 0], [0.1, -0.1, 0], [0, -0.4, 0], [-0.1, -0.1, 0], [0, -0.4, 0], [0, 0.3, 0]]
    return Skeleton(names, parents, np.array(off, dtype=float))


def _partitions(skel: Skeleton):
    return partitions_from_mapping(skel, {"left_leg": ["lThigh", "lShin"],
                                          "right_leg": ["rThigh", "rShin"],
                                          "torso_head": ["chest"], "right_arm": [],
                                          "left_arm": []})


def _gait(phase: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Configs (F, Dc) of a synthetic walk at ``phase`` (F,): the thighs swing in anti-phase,
    the shins bend twice a cycle, the chest sways, plus a little noise."""
    skel = _skeleton()
    c = np.zeros((len(phase), ft.config_size(skel.n_joints)))
    c[:, 3] = 0.9  # root height
    idx = {n: ft.config_slice(j).start for j, n in enumerate(skel.names)}
    c[:, idx["lThigh"]] = 0.4 * np.sin(phase)
    c[:, idx["rThigh"]] = -0.4 * np.sin(phase)
    c[:, idx["lShin"]] = 0.3 + 0.2 * np.cos(2 * phase)
    c[:, idx["rShin"]] = 0.3 + 0.2 * np.cos(2 * phase + 0.3)
    c[:, idx["chest"] + 2] = 0.05 * np.sin(phase + 0.5)
    return c + 0.003 * rng.standard_normal(c.shape)


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.angle(np.exp(1j * a))


def test_crossing_phase_recovers_a_sinusoid():
    # a pure sine at 1.1 Hz starting at 0.7 rad: phase 0 at its upward crossings, so the
    # estimate is the true phase itself; linear interpolation between crossings of a sine is
    # exact at the crossings and off by at most 0.0 between them for a constant frequency
    t = np.arange(300) / FPS
    true = 2 * np.pi * 1.1 * t + 0.7
    phase, rate, count = crossing_phase(np.sin(true), FPS)
    assert count >= 9
    # the 40 ms smoothing shifts nothing (zero phase); the ends are extrapolated at the
    # neighbouring rate, exact for a constant frequency: rounding only
    np.testing.assert_allclose(_wrap(phase - true), 0.0, atol=1e-3)
    np.testing.assert_allclose(rate[20:-20], 2 * np.pi * 1.1, rtol=1e-3)


def test_crossing_phase_ignores_noise_crossings_and_refuses_no_cycle():
    rng = np.random.default_rng(0)
    t = np.arange(240) / FPS
    sig = np.sin(2 * np.pi * t) + 0.05 * rng.standard_normal(len(t))
    _, _, count = crossing_phase(sig, FPS)
    # 4 s of a 1 Hz sine starting at 0 cross zero 7 times after frame 0 (noise near a crossing
    # must not add more: the hysteresis needs a quarter of the amplitude in between)
    assert count == 7
    with pytest.raises(Exception, match="crossings"):
        crossing_phase(np.linspace(0, 1, 100), FPS)


def test_synthetic_gait_phase_is_shared_by_every_take():
    """Takes with different cadences and start phases: the estimate of each equals its true
    phase up to ONE offset common to all takes (the same pose is the same phase in each)."""
    rng = np.random.default_rng(1)
    skel = _skeleton()
    parts = _partitions(skel)
    modelled = np.ones(ft.config_size(skel.n_joints), dtype=bool)
    truths, configs = [], []
    for k, (hz, start) in enumerate([(0.8, 0.0), (0.9, 1.0), (1.0, 2.5), (0.85, 4.0)]):
        n = int(FPS * (2.6 + 0.3 * k))
        true = 2 * np.pi * hz * np.arange(n) / FPS + start
        truths.append(true)
        configs.append(_gait(true, rng))
    est = PhaseEstimator(parts, modelled, FPS).fit(configs)
    assert est.kind_ == cy.CYCLIC
    offsets = []
    for c, true in zip(configs, truths, strict=True):
        tr = est.track(c)
        d = _wrap(tr.phase - true)
        # one offset per take, constant along it: the 40 ms smoothing and 0.3 % noise move a
        # crossing by well under a frame (2 pi f / fps = 0.1 rad at 1 Hz, 60 fps)
        assert np.ptp(np.unwrap(d)) < 0.05
        offsets.append(np.angle(np.mean(np.exp(1j * d))))
    assert np.ptp(np.unwrap(offsets)) < 0.05  # ... and the same offset in every take


def test_one_shot_progress_follows_the_time_warp():
    """A bump (a squat) played at different speeds, with different lead-ins: each take's
    progress equals the reference's timing of the same pose."""
    skel = _skeleton()
    parts = _partitions(skel)
    modelled = np.ones(ft.config_size(skel.n_joints), dtype=bool)
    rng = np.random.default_rng(2)
    configs, warps = [], []
    for speed, lead in [(1.0, 0.0), (1.3, 0.2), (0.8, 0.1), (1.1, 0.3), (0.9, 0.0)]:
        n = int(FPS * (1.6 / speed + lead + 0.2))
        t = np.arange(n) / FPS
        u = np.clip((t - lead) * speed / 1.6, 0.0, 1.0)  # true progress of the action
        knee = 0.8 * np.sin(np.pi * u) ** 2
        c = _gait(np.zeros(n), rng)
        for j in (2, 4):  # both shins bend together: no cycle between the legs
            c[:, ft.config_slice(j).start] = 0.2 + knee
        c[:, 3] = 0.9 - 0.3 * np.sin(np.pi * u) ** 2
        configs.append(c)
        warps.append(u)
    est = PhaseEstimator(parts, modelled, FPS).fit(configs)
    assert est.kind_ == cy.ONESHOT
    ref_track = est.track(configs[0])
    # the reference's progress: which of its frames a pose is at, its knee angle says which
    for c, u in zip(configs, warps, strict=True):
        tr = est.track(c)
        assert tr.phase[0] == 0.0 and abs(tr.phase[-1] - np.pi) < 1e-12
        assert np.all(np.diff(tr.phase) > 0)
        # mid-action (where the pose changes, so timing is defined) the knee at the
        # estimated progress, read off the reference, is the take's own knee (to 0.06 rad of
        # 0.8: the warp is smoothed over 50 ms, 3 frames, and quantised to a frame)
        mid = (u > 0.15) & (u < 0.85)
        knee_ref = np.interp(tr.phase[mid], ref_track.phase, configs[0][:, ft.config_slice(2)
                                                                         .start])
        np.testing.assert_allclose(knee_ref, c[mid, ft.config_slice(2).start], atol=0.06)


def test_one_shot_progress_runs_at_the_takes_mean_timing():
    """Takes that reach a pose at different shares of their duration: with ``timing="mean"``
    the pose's progress is pi times the mean of those shares, whichever take is the
    reference, so an action sampled at a steady rate reaches it when the takes do on
    average."""
    skel = _skeleton()
    parts = _partitions(skel)
    modelled = np.ones(ft.config_size(skel.n_joints), dtype=bool)
    rng = np.random.default_rng(3)
    configs, shares = [], []
    # the same bump after lead-ins of 0-0.5 s and before tails of 0-0.3 s; the landmarks are
    # where the knee is half bent, on the way down (u = 1/4) and up (u = 3/4), where it moves
    # fastest, so the pose pins the time
    cases = [(0.0, 0.3), (0.5, 0.0), (0.1, 0.1), (0.4, 0.2), (0.2, 0.0)]
    for lead, tail in cases:
        n = int(FPS * (lead + 1.2 + tail))
        t = np.arange(n) / FPS
        u = np.clip((t - lead) / 1.2, 0.0, 1.0)
        knee = 0.8 * np.sin(np.pi * u) ** 2
        c = _gait(np.zeros(n), rng)
        for j in (2, 4):
            c[:, ft.config_slice(j).start] = 0.2 + knee
        c[:, 3] = 0.9 - 0.3 * np.sin(np.pi * u) ** 2
        configs.append(c)
        shares.append([(lead + 0.3) * FPS / (n - 1), (lead + 0.9) * FPS / (n - 1)])
    shares = np.array(shares)

    def landmarks(est: PhaseEstimator) -> np.ndarray:
        marks = []
        for c, (lead, _) in zip(configs, cases, strict=True):
            tr = est.track(c)
            f = np.arange(len(c)) / FPS
            marks.append([np.interp(lead + 0.3, f, tr.phase),
                          np.interp(lead + 0.9, f, tr.phase)])
        return np.array(marks)

    marks = landmarks(PhaseEstimator(parts, modelled, FPS, timing="mean").fit(configs))
    own = landmarks(PhaseEstimator(parts, modelled, FPS).fit(configs))  # the medoid's timing
    # every take near one progress at each landmark (the pose defines it; 0.15 rad: DTW pairs
    # frames of noisy configs to a frame or two, 1/(60 x 1.5 s) of a take = 0.035 rad each, and
    # the warp is smoothed over 3 frames; the same precision as the knee read-back above) ...
    assert np.ptp(marks, axis=0).max() < 0.15
    # ... and on average exactly the takes' mean timing (0.05 rad), where one take's timing
    # could put it anywhere in the range of the takes' shares (over 0.7 rad wide): the
    # default, the medoid's own timing, puts the first landmark 0.17 rad early here
    np.testing.assert_allclose(marks.mean(0), np.pi * shares.mean(0), atol=0.05)
    assert (np.ptp(shares, axis=0) * np.pi).min() > 0.7
    assert np.pi * shares[:, 0].mean() - own[:, 0].mean() > 0.1
    np.testing.assert_allclose(np.ptp(own, axis=0), np.ptp(marks, axis=0), atol=0.05)


def test_real_walk_gait_period_matches_its_foot_contacts():
    from varimo.trainer.dataset import prepare
    from varimo.trainer.takes import load_takes

    folder = mocap_path("cmu-daz-bvh", "07")
    takes = load_takes(sorted(str(p) for p in folder.glob("07_0[1-6].bvh")))
    ts = prepare(takes)
    est = PhaseEstimator(ts.partitions, ts.modelled, ts.fps).fit([t.config for t in ts.takes])
    assert est.kind_ == cy.CYCLIC
    for t in ts.takes:
        tr = est.track(t.config)
        # an independent landmark: how far the left ankle is ahead of the right one in the
        # heading frame (the feet's stride, not the joint angles the estimate reads); its
        # maxima, once a cycle, are the same pose
        pos = ft.heading_positions(ts.skeleton, t.config)
        ahead = ft.smooth((pos[:, ts.feet[-1], 2] - pos[:, ts.feet[0], 2])[:, None],
                          0.03 * ts.fps)[:, 0]
        top = 0.5 * ahead.max()
        mids = np.array([i for i in range(1, len(ahead) - 1) if ahead[i] > top and
                         ahead[i] >= ahead[i - 1] and ahead[i] > ahead[i + 1]])
        assert len(mids) >= 2, t.name
        # the same pose a whole number of cycles later has the same phase: the phase advances
        # k 2 pi from one landmark to the next (5 % of a cycle, 7-9 of the 130-180 frames of a
        # CMU gait cycle: the crossings the phase is pinned to are not the landmark, and a
        # take's pace changes between them)
        between = tr.phase[mids[1:]] - tr.phase[mids[:-1]]
        k = np.round(between / (2 * np.pi))
        assert np.all(k >= 1), t.name
        np.testing.assert_allclose(between, 2 * np.pi * k, atol=0.05 * 2 * np.pi,
                                   err_msg=t.name)


def test_fit_cycle_recovers_a_fourier_series_and_scales_rates():
    rng = np.random.default_rng(3)
    dc = 10
    h = 3
    coef = rng.standard_normal((2 * h + 1, dc)) / np.arange(1, 2 * h + 2)[:, None]
    tracks, configs = [], []
    for _ in range(4):
        phase = np.sort(rng.uniform(0, 6 * np.pi, 400))
        rate = rng.uniform(4, 6, 400)
        cyc = cy.Cycle(cy.CYCLIC, h, coef)
        tracks.append(PhaseTrack(phase, rate, cy.CYCLIC))
        configs.append(cyc.mean(phase, rate))
    got = fit_cycle(configs, tracks, h, np.ones(dc, dtype=bool))
    # the roughness penalty (1e-4 per row, times k^4) biases harmonic k by about
    # 1e-4 k^4 / 0.5 of its size: 1.6 % at k = 3
    np.testing.assert_allclose(got.coef, coef, atol=0.02 * np.abs(coef).max())
    # rate entries are per radian of phase, multiplied by the rate
    m = got.mean(np.array([1.0]), np.array([2.0]))
    m1 = got.mean(np.array([1.0]), np.array([1.0]))
    np.testing.assert_allclose(m[0, cy.RATE_ENTRIES], 2 * m1[0, cy.RATE_ENTRIES])
    np.testing.assert_allclose(m[0, 3:], m1[0, 3:])


def test_clock_advances_wraps_holds_and_keeps_the_takes_pace():
    tracks = [PhaseTrack(np.linspace(0, 6, 100), np.full(100, r), cy.CYCLIC)
              for r in (4.0, 5.0, 6.0)]
    clock = fit_clock(tracks, "repeat")
    assert clock.log_rate_min == pytest.approx(np.log(4.0))
    assert clock.log_rate_max == pytest.approx(np.log(6.0))
    phase, mean = clock.start(np.array([0.0, 0.5, 0.999]), np.array([-10.0, 0.0, 10.0]))
    np.testing.assert_allclose(phase, 2 * np.pi * np.array([0.0, 0.5, 0.999]))
    # no agent walks at a pace no take shows
    np.testing.assert_allclose(mean, [np.log(4.0), clock.log_rate_mean, np.log(6.0)])
    p, lr = clock.advance(np.array([6.2]), mean[1:2], mean[1:2], np.zeros(1), 30.0)
    assert 0 <= p[0] < 2 * np.pi and p[0] < 6.2  # wrapped
    one = cy.Clock(cy.ONESHOT, 1.0, 0.1, 0.0, 2.0, "hold", 0.5, 1.5)
    p, _ = one.advance(np.array([3.1]), np.array([1.0]), np.array([1.0]), np.zeros(1), 30.0)
    assert p[0] == np.pi and one.rate(p, np.array([1.0]))[0] == 0.0
    rep = cy.Clock(cy.ONESHOT, 1.0, 0.1, 0.0, 2.0, "repeat", 0.5, 1.5)
    p, _ = rep.advance(np.array([3.1]), np.array([1.0]), np.array([1.0]), np.zeros(1), 30.0)
    assert 0 < p[0] < 0.1


def test_an_unknown_timing_is_refused_by_name():
    from varimo.runtime.errors import VarimoError
    from varimo.trainer.options import TrainOptions, check_options

    with pytest.raises(VarimoError, match="timing must be one of reference, mean; got 'median'"):
        check_options(TrainOptions(timing="median"))
    with pytest.raises(VarimoError, match="timing must be one of"):
        PhaseEstimator(_partitions(_skeleton()), np.ones(3, dtype=bool), FPS, timing="median")
