"""The 1-nearest-neighbour two-sample test across sequences (issue 11): can the nearest window
tell real takes from generated motion? 0.5 means it cannot, 1 that it always can.

Windows. Each sequence (a Motion) is resampled to ``fps`` and cut into windows of ``window_s``
(1 s) every ``hop_s`` (1/3 s). A frame contributes ``features.body_frames``: the root-relative,
heading-free joint positions in body heights (3 J values), their velocities (3 J) and the root's
height (1), so a window is ``L (6 J + 1)`` numbers (L frames). The velocities are scaled by one
factor ``s`` so that, over the basis windows, the velocity block carries as much variance as
the position block: in body heights per second a walk's velocities carry tens of times the
variance of its positions, and the principal components would hardly see posture (a crouch).
The windows are centred on the mean of the basis windows and projected on their first
``n_components`` (24) principal components (``WindowSpace``); the basis is the real class
unless the caller gives one (a benchmark passes all the takes of a set, so the tests against
training and held-out takes share one projection).

Test (``nn_accuracy``, on the projected windows). Both classes are subsampled, without
replacement and seeded, to the same number of windows n (the smaller class's count). Each of
the 2 n windows is labelled by its nearest neighbour (Euclidean) among the subsampled windows of
OTHER sequences: a sequence never votes for itself, because its own windows a fraction of a
second apart are near copies of each other and would label every window right. The accuracy is
the share labelled right, averaged over ``n_repeats`` subsamples.

Two rules decide the degenerate cases:

- Identical sequences (a take passed again as a "variant") are one sequence: leaving out only
  the query's own copy would let every window vote for its exact twin in the other class.
- Equally near neighbours (exact ties, which only duplicated windows produce) share the vote.

So a set of exact copies of the real takes scores exactly 0.5: once the twin is left out, every
window's nearest neighbours come in pairs, a take and its copy at the same distance, one of each
class. Near-copies are not identical: each window finds its twin in the other class, and the
score falls towards 0. Below the real-against-real line therefore means copying (which the
nearest-take DTW of ``natural.py`` reports too), above it means telling apart.

Bias with few sequences. Leaving the query's sequence out leaves its own class one sequence
short: with k exchangeable sequences per class, the nearest sequence is of the same class with
probability (k - 1) / (2 k - 1), 0.45 for k = 5. Real against real therefore reads below 0.5
with the few takes of a motion type; ``one_nn_reference`` gives that line from interleaved
halves of the takes (0, 2, 4, ... against 1, 3, 5, ...): a blocked split puts takes captured
together (similar speeds) on one side and reads high.

Letters: N windows, L frames per window, J joints, K window values, C components.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from varimo.runtime import Motion

from .features import DEFAULT_FPS, body_frames, seconds_to_frames

__all__ = ["WindowSpace", "nn_accuracy", "one_nn_accuracy", "one_nn_reference",
           "raw_windows"]


def raw_windows(motion: Motion, fps: float, window: int, hop: int,
                velocity_scale: float = 1.0) -> tuple[np.ndarray, int]:
    """Windows ``(N, L, 6 J + 1)`` of ``motion`` at ``fps`` (``window`` = L frames, one every
    ``hop`` frames; none when the motion is shorter than L) and the split of the last axis (the
    first 3 J values are positions, the next 3 J velocities times ``velocity_scale``, the last
    the root height)."""
    rel, vel, height = body_frames(motion, fps)
    f, j = rel.shape[:2]
    x = np.concatenate([rel.reshape(f, -1), velocity_scale * vel.reshape(f, -1),
                        height[:, None]], axis=1)
    starts = np.arange(0, f - window + 1, hop)
    return x[starts[:, None] + np.arange(window)[None, :]], 3 * j


@dataclass(frozen=True)
class WindowSpace:
    """How windows become points: resampling, window length and hop, the velocity scale and the
    principal components of the basis windows.

    Attributes:
        fps: the rate windows are cut at; window, hop: in frames.
        velocity_scale: s, the velocities' factor (see the module docstring).
        mean: (K,) mean basis window; components: (C, K) principal directions.
    """

    fps: float
    window: int
    hop: int
    velocity_scale: float
    mean: np.ndarray
    components: np.ndarray

    @classmethod
    def fit(cls, basis: Sequence[Motion], fps: float = DEFAULT_FPS, window_s: float = 1.0,
            hop_s: float = 1.0 / 3.0, n_components: int = 24) -> WindowSpace:
        """The space spanned by the windows of the ``basis`` motions."""
        window = seconds_to_frames(window_s, fps)
        hop = seconds_to_frames(hop_s, fps)
        wins = [raw_windows(m, fps, window, hop) for m in basis]
        n_pos = wins[0][1]
        x = np.concatenate([w for w, _ in wins])
        if len(x) < 2:
            raise ValueError(f"the basis has {len(x)} window(s) of {window_s:g} s; the two-sample "
                             "test needs longer sequences or a shorter window")
        var_pos = float(x[..., :n_pos].var(axis=0).sum())
        var_vel = float(x[..., n_pos:2 * n_pos].var(axis=0).sum())
        scale = float(np.sqrt(var_pos / var_vel)) if var_vel > 0 else 1.0
        x[..., n_pos:2 * n_pos] *= scale
        x = x.reshape(len(x), -1)
        mean = x.mean(axis=0)
        _, _, vt = np.linalg.svd(x - mean, full_matrices=False)
        return cls(float(fps), window, hop, scale, mean, vt[:min(n_components, len(vt))])

    def project(self, motion: Motion) -> np.ndarray:
        """Principal component scores ``(N, C)`` of ``motion``'s windows."""
        w, _ = raw_windows(motion, self.fps, self.window, self.hop, self.velocity_scale)
        return (w.reshape(len(w), -1) - self.mean) @ self.components.T


def _groups(seqs: Sequence[np.ndarray]) -> np.ndarray:
    """Group id per sequence: identical sequences (same shape and values) share one."""
    ids = np.arange(len(seqs))
    for a in range(len(seqs)):
        for b in range(a):
            if ids[b] == b and seqs[a].shape == seqs[b].shape and np.array_equal(seqs[a],
                                                                                  seqs[b]):
                ids[a] = b
                break
    return ids


def nn_accuracy(real: Sequence[np.ndarray], generated: Sequence[np.ndarray], seed: int = 0,
                n_repeats: int = 10) -> float:
    """The 1-NN two-sample accuracy of window points, one array ``(N_s, C)`` per sequence.

    Both classes are subsampled to the same window count (``seed``, ``n_repeats`` draws); each
    window is labelled by its nearest window of another sequence (identical sequences are one),
    equally near neighbours share the vote. Sequences without windows are ignored.
    """
    if n_repeats < 1:
        raise ValueError(f"n_repeats must be >= 1; got {n_repeats}")
    real = [np.asarray(r, dtype=float) for r in real if len(r)]
    generated = [np.asarray(g, dtype=float) for g in generated if len(g)]
    if len(real) < 2 or len(generated) < 2:
        raise ValueError(f"the two-sample test needs at least two sequences with a window in "
                         f"each class; got {len(real)} real and {len(generated)} generated")
    seqs = real + generated
    x = np.concatenate(seqs)
    y = np.repeat(np.r_[np.zeros(len(real)), np.ones(len(generated))].astype(np.int64),
                  [len(s) for s in seqs])
    group = np.repeat(_groups(seqs), [len(s) for s in seqs])
    sq = np.sum(x * x, axis=1)
    d = np.maximum(sq[:, None] + sq[None, :] - 2.0 * x @ x.T, 0.0)
    d[group[:, None] == group[None, :]] = np.inf
    # exact ties come from duplicated windows; the Gram-matrix form above may round them apart
    # by a few ulps of |x|^2, far below any real distance between two windows
    tie_tol = 1e-9 * float(sq.mean() + 1e-300)
    real_idx, gen_idx = np.nonzero(y == 0)[0], np.nonzero(y == 1)[0]
    n = min(len(real_idx), len(gen_idx))
    accs = []
    for r in range(n_repeats):
        rng = np.random.default_rng([seed, r])
        idx = np.concatenate([rng.choice(real_idx, n, replace=False),
                              rng.choice(gen_idx, n, replace=False)])
        sub = d[np.ix_(idx, idx)]
        near = sub.min(axis=1)
        ok = np.isfinite(near)
        tie = sub <= near[:, None] + tie_tol
        same = y[idx][:, None] == y[idx][None, :]
        votes = (tie & same).sum(axis=1)[ok] / tie.sum(axis=1)[ok]
        accs.append(float(votes.mean()))
    return float(np.mean(accs))


def one_nn_accuracy(real: Sequence[Motion], generated: Sequence[Motion], *,
                    space: WindowSpace | None = None, fps: float = DEFAULT_FPS,
                    window_s: float = 1.0, hop_s: float = 1.0 / 3.0, n_components: int = 24,
                    seed: int = 0, n_repeats: int = 10) -> float:
    """1-NN two-sample accuracy of ``generated`` motions against ``real`` ones (0.5 = cannot
    tell; see the module docstring). ``space`` fixes the projection (default: fitted on the
    ``real`` windows with ``fps``, ``window_s``, ``hop_s`` and ``n_components``)."""
    if space is None:
        space = WindowSpace.fit(real, fps, window_s, hop_s, n_components)
    return nn_accuracy([space.project(m) for m in real], [space.project(m) for m in generated],
                       seed=seed, n_repeats=n_repeats)


def one_nn_reference(takes: Sequence[Motion], **kwargs) -> float:
    """Real against real: ``one_nn_accuracy(takes[0::2], takes[1::2], **kwargs)``, the line a
    model's score is read against (interleaved: a blocked split of takes captured in order is
    biased). Needs at least four takes."""
    takes = list(takes)
    if len(takes) < 4:
        raise ValueError(f"the real-against-real line needs at least four takes; got {len(takes)}")
    return one_nn_accuracy(takes[0::2], takes[1::2], **kwargs)
