"""Training settings: ``TrainOptions`` (every field is recorded in the model's provenance) and
``check_options``, which refuses settings that cannot train before any work is done."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varimo.runtime.cycle import ENDS
from varimo.runtime.errors import VarimoError
from varimo.runtime.recentre import MODES

from .phase import KINDS, TIMINGS

__all__ = ["TrainOptions", "check_options"]


@dataclass(frozen=True)
class TrainOptions:
    """Training settings (all recorded in the model's provenance).

    Attributes:
        dynamics: ``"phase"`` (default: residuals about a mean action conditioned on its phase,
            ``phase_dataset.py``) or ``"paper"`` (equation (2) as the paper writes it, with the
            ``context`` and augmentation options below).
        phase: the phase model's phase, ``"auto"``, ``"cyclic"`` or ``"oneshot"``
            (``phase.py``); harmonics: H of its mean cycle (``runtime.cycle``); end: what a
            one-shot action does after its end, ``"repeat"`` (default: it starts again,
            blending from its end pose) or ``"hold"`` (it settles into its end pose);
            timing: a one-shot action's progress, ``"reference"`` (default: the medoid
            take's timing) or ``"mean"`` (re-timed to the takes' mean timing, ``phase.py``).
        augment_white: the phase model's white perturbation, in frame-to-frame residual
            changes (``phase_dataset.PhaseAugmentation``).
        guard: the phase model's guard limits, times the largest whitened residual component
            a take frame reaches (``phase_fit.guard_arrays``).
        guard_step: the phase model's limits on a residual's change in one frame, times the
            largest whitened change the takes show (``phase_fit.guard_arrays``; 0: none).
        reversion_s: the phase model's residual reversion time in seconds (0: none;
            ``runtime/phase_state.py``).
        calibrate: rounds of the phase model's innovation-scale calibration by sampling
            (``calibrate.py``; 0 keeps the one-step scales).
        calibrate_within: for a cyclic action, the calibration matches each entry's
            residual spread within take-long pieces of the samples to the spread within each
            take; False (and one-shot actions): over all frames and agents to the takes'
            pooled spread, their differences included (a residual that wanders faster than
            the takes' then moves each piece further: the CMU walk's spine and neck 1.2-1.3x
            the takes' amplitude).
        noise_profile: the phase model's innovations spread along the action as the takes'
            one-step errors do (``phase_profiles.py``); False: one spread for every phase.
        floor: a planted phase-model variant's root is raised or lowered so that its lower
            foot sits where the takes' does where they stand, and a foot the takes stand on
            stays locked (``phase_profiles.py``, ``runtime/floor.py``).
        texture: the phase model adds the takes' missing high-frequency energy to the shown
            frames (``calibrate.py``; needs ``calibrate`` > 0).
        fps: resample the takes to this rate first (None keeps theirs).
        n_inducing: M inducing inputs per latent of each sparse fit.
        stride: every ``stride``-th frame is a row; None (the default) keeps rows about 1/30 s
            apart (4 at 120 Hz, 1 at 30 Hz).
        n_restarts, max_iter: optimiser restarts and L-BFGS-B iterations per fit.
        seed: seeds the restarts, inducing points and augmentation.
        holdout: how many takes the caller held out (recorded; ``Trainer.fit`` takes them
            as ``heldout``).
        context: extra parents of each partition's top joint ("hips", "root" or "none";
            ``dataset.build_layouts``).
        independent: the independent-GP baseline (W diagonal) instead of the SLFM.
        level: level each take's floor first.
        keep_odd: train on takes that ``dataset.odd_takes`` flags as unlike the others too;
            by default they are left out (``dataset.split_odd``, decided on the training and
            held-out takes together) with a warning saying which and why.
        smooth_s: Gaussian smoothing (seconds) of the root path before it is differenced.
        augment_copies, augment_alpha, augment_tau_s: perturbed copies of the takes that teach
            the frame-by-frame predictors to return to the data (``dataset.Augmentation``,
            ``phase_dataset.PhaseAugmentation``). None picks: for the phase model two copies
            at alpha 0.4; for the paper's model by frame rate, two copies at alpha 0.4 at 60 Hz
            and above and three at alpha 0.5 below (``benchmarks/bench_augment.py``).
        recentre: which joints' config maps are measured from their mean rotation over the
            takes (``runtime/recentre.py``): "auto" (those whose rotation comes near pi, where
            the exponential map flips), "all" or "none" (the paper's maps of the local
            rotations).
    """

    dynamics: str = "phase"
    phase: str = "auto"
    harmonics: int = 8
    end: str = "repeat"
    timing: str = "reference"
    augment_white: float = 2.0
    guard: float = 1.0
    guard_step: float = 1.0
    reversion_s: float = 1.0
    calibrate: int = 3
    calibrate_within: bool = True
    noise_profile: bool = True
    floor: bool = True
    texture: bool = False
    fps: float | None = None
    n_inducing: int = 32
    stride: int | None = None
    n_restarts: int = 0
    max_iter: int = 200
    seed: int = 0
    holdout: int = 0
    context: str = "hips"
    independent: bool = False
    level: bool = True
    keep_odd: bool = False
    smooth_s: float = 0.03
    augment_copies: int | None = None
    augment_alpha: float | None = None
    augment_tau_s: float = 0.25
    recentre: str = "auto"


def check_options(options: TrainOptions) -> None:
    """Refuse options that cannot train, naming the value (before any work is done)."""
    choices = {"dynamics": ("phase", "paper"), "phase": KINDS, "end": ENDS,
               "timing": TIMINGS, "recentre": MODES}
    for name, allowed in choices.items():
        if getattr(options, name) not in allowed:
            raise VarimoError(f"option {name} must be one of {', '.join(allowed)}; got "
                              f"{getattr(options, name)!r}")
    if not 0 <= options.harmonics <= 32:
        raise VarimoError(f"option harmonics must be 0..32; got {options.harmonics}")
    if not 0 <= options.calibrate <= 10:
        raise VarimoError(f"option calibrate must be 0..10 rounds; got {options.calibrate}")
    for name in ("augment_white", "guard", "guard_step", "reversion_s"):
        v = getattr(options, name)
        if not (np.isfinite(v) and v >= 0):
            raise VarimoError(f"option {name} must be a finite number >= 0; got {v}")
