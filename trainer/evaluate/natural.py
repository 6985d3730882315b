"""Every figure of issue 11 ("natural motion") for a set of motions, against the takes of one
motion type: ``NaturalReference.build(train, heldout).score(motions)``.

The reference holds what the takes fix once (levelled takes: floor y = 0): the window space of
the two-sample test (fitted on all the takes, so the tests against training and held-out takes
share one projection), the foot thresholds, the thigh DOFs, the pose range, the takes' figures
and their DTW chunks. ``score`` returns a flat dict of floats (NaN where a figure does not
apply), one key per figure:

- ``one_nn_train``, ``one_nn_heldout``: ``two_sample.one_nn_accuracy`` against the training
  and against the held-out takes, and the windows per class it used (``one_nn_train_n``,
  ``one_nn_heldout_n``); ``c2st_train``: the classifier test (``c2st.c2st_accuracy``,
  0.5-s windows at 30 Hz) against the training takes, on the first ``c2st_s`` seconds of each
  motion (10 s: the classifier's cost grows with the windows, and the issue measured it on
  10-s samples).
- ``amplitude_q10``, ``amplitude_median``, ``amplitude_q90``: quantiles over the moving DOFs of
  ``posture.amplitude_ratios``, long motions in pieces of the takes' median duration.
- ``gait_period_s`` and ``speed_m_s`` (``gait.gait_period``, ``gait.ground_speed``) and
  ``slower_foot_m_s`` (``gait.slower_foot``): means over the motions; ``thigh_swing_rad``:
  median over the motions of ``gait.thigh_swing``, each the median over its pieces of the
  takes' median duration.
- ``contact_share``, ``skate_cm_s``: ``naturalness.FootReference`` of the training takes.
- Per motion, reported by the worst motion: ``largest_step_m`` (``posture.largest_joint_step``,
  at the motions' own rate) and ``steps_over`` (motions whose step exceeds the takes'
  largest), ``out_of_range_max`` (``posture.PoseRange`` share of frames), ``root_height_worst``
  (largest ``|ratio - 1|`` of ``posture.root_height_ratios`` over 10-s windows).
- ``pairwise_dtw``: ``dtw.pairwise_chunk_dtw`` on chunks of ``chunk_s`` (3 s, or the shortest
  take when shorter) of the frame features (``features.frame_features``, 30 Hz), consecutive
  from each motion's start; ``nearest_take_dtw``: mean over those chunks of the DTW to the
  nearest chunk of a training take (chunks every ``chunk_hop_s``, 0.5 s, along each take).
  Scored on the held-out takes it is the line a model should stay above: nearer than
  held-out capture means copying.

Letters: F frames, J joints.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from varimo.runtime import Motion

from .c2st import c2st_accuracy
from .dtw import feature_chunks, nearest_chunk_dtw, pairwise_chunk_dtw
from .features import DEFAULT_FPS, features_of, seconds_to_frames
from .gait import foot_joints_of, gait_period, ground_speed, slower_foot, thigh_dofs, thigh_swing
from .naturalness import FootReference
from .posture import PoseRange, amplitude_ratios, largest_joint_step, root_height_ratios
from .two_sample import WindowSpace, nn_accuracy

__all__ = ["NaturalReference"]


def _mean(values: Sequence[float]) -> float:
    """Mean of the finite values (NaN when none is: a frozen thigh has no period)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan")


@dataclass
class NaturalReference:
    """The takes of one motion type, prepared for ``score`` (build it with ``build``).

    Attributes:
        train, heldout: the levelled training and held-out takes (one skeleton).
        space: the two-sample window space; feet: foot thresholds; thighs: thigh DOFs;
        pose: the heading-free pose range; feet_idx: the foot joints (slower foot).
        piece_s: the takes' median duration; chunk: DTW chunk length in frames at ``fps``;
        bank: the training takes' DTW chunks; largest_step: the takes' largest joint step (m).
    """

    train: list[Motion]
    heldout: list[Motion]
    space: WindowSpace
    feet: FootReference
    feet_idx: list[int]
    thighs: list[int]
    pose: PoseRange
    piece_s: float
    chunk: int
    bank: list[np.ndarray]
    largest_step: float
    fps: float = DEFAULT_FPS
    c2st_s: float = 10.0
    seed: int = 0

    @classmethod
    def build(cls, train: Sequence[Motion], heldout: Sequence[Motion] = (), *,
              window_s: float | None = None, hop_s: float | None = None, chunk_s: float = 3.0,
              chunk_hop_s: float = 0.5, pose_margin: float = 0.1, c2st_s: float = 10.0,
              seed: int = 0) -> NaturalReference:
        """Everything the takes fix. ``window_s``/``hop_s``: the two-sample windows (None: the
        issue's 1 s, or half the shortest take when that is shorter, so that every take holds
        a few windows (CMU runs, HDM05 squats and hops last about a second); a window every
        third of its length); ``chunk_s``: DTW chunks (capped by the shortest take);
        ``pose_margin``: the pose range's widening in body heights."""
        train, heldout = list(train), list(heldout)
        if len(train) < 2:
            raise ValueError(f"need at least two training takes; got {len(train)}")
        takes = train + heldout
        fps = DEFAULT_FPS
        shortest = min(m.duration for m in takes)
        window_s = min(1.0, 0.5 * shortest) if window_s is None else window_s
        hop_s = window_s / 3.0 if hop_s is None else hop_s
        chunk = seconds_to_frames(min(chunk_s, shortest), fps)
        hop = seconds_to_frames(chunk_hop_s, fps)
        bank = [c for f in features_of(train, fps) for c in feature_chunks(f, chunk, hop)]
        return cls(train=train, heldout=heldout,
                   space=WindowSpace.fit(takes, fps, window_s, hop_s),
                   feet=FootReference.from_takes(train, fps), feet_idx=foot_joints_of(train[0]),
                   thighs=thigh_dofs(takes), pose=PoseRange.from_takes(train, pose_margin),
                   piece_s=float(np.median([m.duration for m in train])), chunk=chunk,
                   bank=bank, largest_step=max(largest_joint_step(m) for m in train),
                   fps=fps, c2st_s=c2st_s, seed=seed)

    def _two_sample(self, real: list[np.ndarray], points: list[np.ndarray]) -> float:
        try:
            return nn_accuracy(real, points, seed=self.seed)
        except ValueError:  # fewer than two sequences with a window in a class
            return float("nan")

    def _c2st(self, motions: list[Motion]) -> float:
        head = [m.slice(0, int(round(self.c2st_s * m.fps))) for m in motions]
        window = seconds_to_frames(0.5, self.fps)
        try:
            return c2st_accuracy(features_of(self.train, self.fps), features_of(head, self.fps),
                                 window, seed=self.seed)
        except ValueError:  # too few chunks for the folds
            return float("nan")

    def score(self, motions: Sequence[Motion], *, two_sample: bool = True) -> dict[str, float]:
        """Every figure (see the module docstring) of ``motions`` (same skeleton as the takes;
        any length). ``two_sample=False`` skips the two-sample tests and the classifier (for
        the takes themselves, which they would compare with themselves)."""
        motions = list(motions)
        nan = float("nan")
        out: dict[str, float] = {}
        if two_sample:
            # one projection of each motion serves both tests (they share the window space)
            points = [self.space.project(m) for m in motions]
            for key, real in (("train", self.train), ("heldout", self.heldout)):
                ref = [self.space.project(m) for m in real]
                out[f"one_nn_{key}"] = self._two_sample(ref, points) if len(ref) >= 2 else nan
                # windows per class after subsampling: below a few dozen the test is noise
                out[f"one_nn_{key}_n"] = float(min(sum(map(len, ref)), sum(map(len, points))))
            out["c2st_train"] = self._c2st(motions)
        pos = [m.positions() for m in motions]  # world joint positions, computed once
        ratios = amplitude_ratios(self.train, motions, self.piece_s)
        for key, q in (("amplitude_q10", 0.1), ("amplitude_median", 0.5),
                       ("amplitude_q90", 0.9)):
            out[key] = float(np.quantile(ratios, q)) if len(ratios) else nan
        out["gait_period_s"] = _mean([gait_period(m, self.thighs) for m in motions])
        out["speed_m_s"] = _mean([ground_speed(m) for m in motions])
        out["thigh_swing_rad"] = float(np.median(
            [thigh_swing(m, self.thighs, self.piece_s) for m in motions]))
        out["slower_foot_m_s"] = float(np.mean([slower_foot(m, self.feet_idx, p)
                                                for m, p in zip(motions, pos, strict=True)]))
        feet = self.feet.measure(motions)
        out["contact_share"] = feet["contact_fraction"]
        out["skate_cm_s"] = feet["foot_skate_cm_s"]
        steps = [largest_joint_step(m, p) for m, p in zip(motions, pos, strict=True)]
        out["largest_step_m"] = max(steps)
        out["steps_over"] = float(sum(s > self.largest_step for s in steps))
        out["out_of_range_max"] = max(self.pose.share_outside(m, p)
                                      for m, p in zip(motions, pos, strict=True))
        out["root_height_worst"] = max(
            float(np.max(np.abs(root_height_ratios(self.train, m) - 1.0))) for m in motions)
        feats = features_of(motions, self.fps)
        chunked = [feature_chunks(f, self.chunk) for f in feats]
        out["pairwise_dtw"] = pairwise_chunk_dtw(chunked)
        queries = [c for cs in chunked for c in cs]
        out["nearest_take_dtw"] = (float(np.mean(nearest_chunk_dtw(self.bank, queries)))
                                   if queries else nan)
        return out
