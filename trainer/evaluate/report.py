"""``evaluate_motions``: every metric of this package on training takes and variants at once."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from varimo.blas import blas_threads
from varimo.runtime import Motion

from .c2st import c2st_accuracy
from .diversity import (
    coverage,
    global_diversity,
    local_diversity,
    natural_window_distance,
    window_matches,
)
from .dtw import nearest_take_dtw, pairwise_dtw
from .features import DEFAULT_FPS, features_of, seconds_to_frames
from .naturalness import FootReference, mean_jerk, out_of_range_fraction
from .two_sample import one_nn_accuracy


def _as_list(motions: Motion | Sequence[Motion], what: str) -> list[Motion]:
    out = [motions] if isinstance(motions, Motion) else list(motions)
    if not out:
        raise ValueError(f"{what}: need at least one motion")
    for m in out:
        if not isinstance(m, Motion):
            raise TypeError(f"{what}: expected varimo.runtime.Motion objects, got {type(m)!r}")
    return out


def _diversity(ft: list, fv: list, fps: float, lc: int, ll: int, lg: int,
               coverage_threshold: float | None, coverage_quantile: float,
               global_penalty: float | None, dtw_band: float) -> dict[str, float]:
    """Coverage, local and global diversity and the DTW figures of ``evaluate_motions`` from
    the takes' and variants' feature sequences (window lengths in frames)."""
    out: dict[str, float] = {}
    tau = (natural_window_distance(ft, lc, coverage_quantile) if coverage_threshold is None
           else float(coverage_threshold))
    train_to_var, var_to_train = window_matches(ft, fv, lc)
    out["coverage"] = coverage(train_to_var, tau)
    out["coverage_threshold"] = tau
    if ll != lc:
        _, var_to_train = window_matches(ft, fv, ll)
    out["local_diversity"] = local_diversity(var_to_train)
    lam = tau if global_penalty is None else float(global_penalty)
    gd, seg_rate = global_diversity(ft, fv, lg, lam)
    out["global_diversity"] = gd
    out["global_segments_per_s"] = seg_rate * fps
    out["pairwise_dtw"] = pairwise_dtw(fv, dtw_band)
    out["nearest_take_distance"] = float(np.mean(nearest_take_dtw(ft, fv, dtw_band)))
    return out


def _naturalness(train: list[Motion], variants: list[Motion], fps: float,
                 range_margin: float) -> dict[str, float]:
    """Jerk, foot and pose-range figures of ``evaluate_motions``."""
    out: dict[str, float] = {}
    jt = mean_jerk(train, fps)
    jv = mean_jerk(variants, fps)
    out["jerk_train"], out["jerk_variants"] = jt, jv
    out["jerk_ratio"] = jv / jt if jt > 0 else float("inf")
    feet = FootReference.from_takes(train, fps)
    out.update(feet.measure(variants))
    out["foot_skate_cm_s_train"] = feet.measure(train)["foot_skate_cm_s"]
    out["out_of_range_fraction"] = out_of_range_fraction(train, variants, range_margin)
    return out


def evaluate_motions(
    train: Motion | Sequence[Motion],
    variants: Motion | Sequence[Motion],
    heldout: Motion | Sequence[Motion] | None = None,
    *,
    fps: float = DEFAULT_FPS,
    local_window_s: float = 0.5,
    coverage_window_s: float = 0.5,
    coverage_threshold: float | None = None,
    coverage_quantile: float = 0.5,
    global_segment_s: float = 1.0,
    global_penalty: float | None = None,
    dtw_band: float = 0.2,
    velocity_weight: float = 1.0,
    range_margin: float = float(np.deg2rad(1.0)),
    c2st_window_s: float = 0.5,
    one_nn_window_s: float = 1.0,
    one_nn_hop_s: float = 1.0 / 3.0,
    seed: int = 0,
    n_threads: int | None = 1,
) -> dict[str, float]:
    """Fidelity, diversity and naturalness of ``variants`` against the ``train`` takes.

    Every motion is resampled to ``fps``; window lengths are in seconds. See docs/evaluation.md for
    the formulas. ``heldout`` real takes are the real class of the classifier test; without them
    the training takes are used (then a model that copies its training takes scores 0.5).

    Args:
        train: training takes (one skeleton). variants: the motions to judge (same skeleton).
        coverage_threshold: the coverage distance tau; None calibrates it from the training
            takes (``coverage_quantile`` of nearest-other-take window distances).
        global_penalty: lambda per segment of the global patched nearest neighbour, in frame
            distance units; None uses tau (one frame at the natural-variation distance).
        one_nn_window_s, one_nn_hop_s: the 1-NN two-sample test's windows
            (``two_sample.py``; shorter for takes under a second).
        seed: the classifier test's fold assignment and the 1-NN test's subsampling
            (everything else is deterministic).
        n_threads: BLAS threads during the evaluation (``blas_threads``); None leaves them.

    Returns:
        ``coverage``, ``local_diversity``, ``global_diversity``, ``pairwise_dtw``,
        ``nearest_take_distance``, ``jerk_ratio``, ``foot_skate_cm_s``, ``floor_penetration_cm``,
        ``c2st_accuracy``, ``one_nn_accuracy`` (against the training takes; NaN when a class
        has fewer than two sequences as long as its window), ``out_of_range_fraction``, plus
        ``coverage_threshold``,
        ``global_segments_per_s``, ``jerk_train``, ``jerk_variants`` (m/s^3),
        ``foot_skate_cm_s_train``, ``contact_fraction``, ``floor_penetration_fraction``,
        ``floor_penetration_max_cm``.
    """
    with blas_threads(n_threads):
        train = _as_list(train, "train")
        variants = _as_list(variants, "variants")
        real = train if heldout is None else _as_list(heldout, "heldout")
        ft = features_of(train, fps, velocity_weight)
        fv = features_of(variants, fps, velocity_weight)
        fr = ft if heldout is None else features_of(real, fps, velocity_weight)
        if ft[0].shape[1] != fv[0].shape[1]:
            raise ValueError("train and variants must share one skeleton (different joint counts)")

        out = _diversity(ft, fv, fps, seconds_to_frames(coverage_window_s, fps),
                         seconds_to_frames(local_window_s, fps),
                         seconds_to_frames(global_segment_s, fps), coverage_threshold,
                         coverage_quantile, global_penalty, dtw_band)

        out.update(_naturalness(train, variants, fps, range_margin))
        cw = seconds_to_frames(c2st_window_s, fps)
        out["c2st_accuracy"] = c2st_accuracy(fr, fv, cw, seed=seed)
        try:
            # against the TRAINING takes, as issue 11 reads it (a copying model reads 0.5 or,
            # nearly copying, below the real-against-real line; the held-out takes are often
            # too few: the test needs two sequences per class)
            out["one_nn_accuracy"] = one_nn_accuracy(train, variants, fps=fps,
                                                     window_s=one_nn_window_s,
                                                     hop_s=one_nn_hop_s, seed=seed)
        except ValueError:  # too few sequences as long as a window: the other figures stand
            out["one_nn_accuracy"] = float("nan")
        return out
