"""Baking a model: one SLFM per modelled unit, of the phase model or of the paper's equation (2).

``train(motions, TrainOptions(...))`` prepares the takes (``dataset.prepare``), fits the SLFMs
of the model ``options.dynamics`` names (``phase_fit.fit_phase``, the default, or
``paper_fit.fit_paper``) and returns the runtime ``Model`` together with the header and arrays
of its model file.

How the 3-minute budget for the 12 CMU 07 walks is spent (README "Results" has the
measurements): rows of the frame-by-frame fits are strided (every ``stride``-th frame; at 120 Hz
consecutive frames are nearly identical, so stride 4 keeps rows 1/30 s apart), M =
``n_inducing`` inducing inputs per latent, no random restarts by default (the PCA start is good
on these targets), and perturbed copies of the takes, which multiply the rows but are what
keeps long samples from freezing or drifting.

Letters: N rows, D inputs, P outputs, K first-frame entries.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from varimo import __version__
from varimo.runtime import features as ft
from varimo.runtime.cycle import ENDS
from varimo.runtime.errors import VarimoError
from varimo.runtime.kinematics import forward_kinematics
from varimo.runtime.model import Model, model_from_file_data, skeleton_to_json
from varimo.runtime.model_file import write_model_file
from varimo.runtime.partitions import Partitions
from varimo.runtime.skeleton import Motion

from .calibrate import calibrate_scales, texture_energy
from .dataset import TrainingSet, prepare, split_odd
from .fitting import FitRow
from .paper_fit import fit_paper
from .phase import KINDS
from .phase_fit import fit_phase
from .prepare import ContactThresholds, stride_gain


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
            blending from its end pose) or ``"hold"`` (it settles into its end pose).
        augment_white: the phase model's white perturbation, in frame-to-frame residual
            changes (``phase_dataset.PhaseAugmentation``).
        guard: the phase model's guard limits, times the largest whitened residual component
            a take frame reaches (``phase_fit.guard_arrays``).
        reversion_s: the phase model's residual reversion time in seconds (0: none;
            ``runtime/phase_state.py``).
        calibrate: rounds of the phase model's innovation-scale calibration by sampling
            (``calibrate.py``; 0 keeps the one-step scales).
        texture: the phase model adds the takes' missing high-frequency energy to the shown
            frames (``calibrate.py``; needs ``calibrate`` > 0).
        fps: resample the takes to this rate first (None keeps theirs).
        n_inducing: M inducing inputs per latent of each sparse fit.
        stride: every ``stride``-th frame is a row; None (the default) keeps rows about 1/30 s
            apart (4 at 120 Hz, 1 at 30 Hz).
        n_restarts, max_iter: optimiser restarts and L-BFGS-B iterations per fit.
        seed: seeds the restarts, inducing points and augmentation.
        holdout: how many takes the caller held out (recorded; ``train`` takes them as
            ``heldout``).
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
    """

    dynamics: str = "phase"
    phase: str = "auto"
    harmonics: int = 8
    end: str = "repeat"
    augment_white: float = 2.0
    guard: float = 1.5
    reversion_s: float = 1.0
    calibrate: int = 3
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


def train(motions: Sequence[Motion], options: TrainOptions = TrainOptions(),
          progress: bool = False, heldout: Sequence[Motion] = (),
          partitions: Partitions | None = None
          ) -> tuple[Model, dict[str, Any], dict[str, np.ndarray], list[FitRow]]:
    """Fit a model to ``motions``; returns (model, header, arrays, summary rows).

    ``heldout`` takes (same skeleton) give the one-step held-out NLPD of each t > 3 fit;
    ``partitions`` overrides the automatic partitions (``runtime.partitions.load_mapping``).
    Takes unlike the others are left out unless ``options.keep_odd`` (see ``TrainOptions``).
    """
    check_options(options)
    _warn_duplicates(list(motions) + list(heldout))
    _warn_skeleton_fit(list(motions) + list(heldout))
    motions, heldout, left_out, odd = _leave_out_odd(motions, heldout, options, partitions)
    ts = prepare(motions, fps=options.fps, level=options.level, partitions=partitions,
                 context=options.context, smooth_s=options.smooth_s)
    ho = prepare(heldout, fps=ts.fps, level=options.level, partitions=ts.partitions,
                 context=options.context, smooth_s=options.smooth_s) if heldout else None
    for line in ts.odd:
        warnings.warn(line, stacklevel=2)
    fit = fit_phase if options.dynamics == "phase" else fit_paper
    arrays, units, rows, spec = fit(ts, options, ho, progress)
    target = spec.pop("residual_std", None)
    arrays.update({"config_mean": ts.config_mean,
                   "modelled": ts.modelled.astype(np.uint8),
                   "skeleton/offsets": ts.skeleton.offsets,
                   "skeleton/end_site_parents": ts.skeleton.end_site_parents,
                   "skeleton/end_site_offsets": ts.skeleton.end_site_offsets})
    thr = ContactThresholds()
    rest = _foot_rest_heights(ts, thr)
    arrays["feet/rest_height"] = rest
    header = {
        "skeleton": skeleton_to_json(ts.skeleton),
        "partitions": list(ts.partitions.label),
        "fps": ts.fps,
        "dynamics": spec["dynamics"],
        "features": {"root_dims": ft.ROOT_DIMS, "root_outputs": list(ft.ROOT_OUTPUTS),
                     **spec["features"]},
        "units": units,
        "feet": {"joints": ts.feet, "contact_height": thr.height, "contact_speed": thr.speed},
        "held_dofs": ts.held_dofs(),
        "provenance": {"varimo": __version__, "takes": [m.name for m in motions],
                       "heldout": [m.name for m in heldout], "options": asdict(options),
                       "levelling": [r.line() for r in ts.levels],
                       "odd_takes": odd + list(ts.odd), "left_out": left_out},
        # fit times are printed by ``varimo train`` but not stored: the same takes and seed
        # must give the same file, byte for byte
        "summary": [{k: v for k, v in asdict(r).items() if k != "seconds"} for r in rows],
    }
    if options.dynamics == "phase":
        gain = stride_gain(model_from_file_data("<memory>", header, arrays), ts.motions)
        header["feet"]["stride_gain"] = round(gain, 6)
    if target is not None and options.calibrate:
        arrays["texture/std"] = np.zeros(ts.config_mean.size)
        energy = texture_energy([t.config for t in ts.takes], ts.fps) * ts.modelled if (
            options.texture) else None
        ratios = calibrate_scales(lambda: model_from_file_data("<memory>", header, arrays),
                                  arrays, units, target, options.calibrate, seed=options.seed,
                                  texture=energy)
        header["provenance"]["calibration"] = [round(r, 4) for r in ratios]
    model = model_from_file_data("<memory>", header, arrays)
    return model, header, arrays, rows


def check_options(options: TrainOptions) -> None:
    """Refuse options that cannot train, naming the value (before any work is done)."""
    choices = {"dynamics": ("phase", "paper"), "phase": KINDS, "end": ENDS}
    for name, allowed in choices.items():
        if getattr(options, name) not in allowed:
            raise VarimoError(f"option {name} must be one of {', '.join(allowed)}; got "
                              f"{getattr(options, name)!r}")
    if not 0 <= options.harmonics <= 32:
        raise VarimoError(f"option harmonics must be 0..32; got {options.harmonics}")
    if not 0 <= options.calibrate <= 10:
        raise VarimoError(f"option calibrate must be 0..10 rounds; got {options.calibrate}")
    for name in ("augment_white", "guard", "reversion_s"):
        v = getattr(options, name)
        if not (np.isfinite(v) and v >= 0):
            raise VarimoError(f"option {name} must be a finite number >= 0; got {v}")


def _warn_duplicates(motions: Sequence[Motion]) -> None:
    """Warn when two takes hold the same frames (one take given twice, under two names, would
    count double in every fit and in the held-out scores)."""
    import hashlib

    seen: dict[str, str] = {}
    pairs = []
    for m in motions:
        h = hashlib.sha256()
        for a in (m.root_translation, m.rotations):
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        key = h.hexdigest()
        if key in seen:
            pairs.append(f"{m.name} repeats {seen[key]}")
        else:
            seen[key] = m.name or "a take"
    if pairs:
        warnings.warn(f"the same take given twice: {'; '.join(pairs)} (the same frames); it "
                      "counts double in the fits: remove the copy", stacklevel=3)


# AMC floors are y = 0 (CMU, HDM05). On its own skeleton a take's lowest point (5th percentile
# over frames) stays within -0.8 % to +2.5 % of the rest height of it (93 shared takes); CMU 07
# on another subject's HDM05 skeleton sinks up to 10 % under it.
SKELETON_FIT = (-0.04, 0.08)  # fraction of the rest height: under the floor, above it


def _warn_skeleton_fit(motions: Sequence[Motion]) -> None:
    """Warn when AMC takes' feet sit well under (or over) the floor their root path implies:
    the ASF's bone lengths do not fit the motion, as when a take is read with another
    subject's skeleton. BVH takes carry their own skeleton and are not checked."""
    misfit: dict[str, list[tuple[str, float]]] = {}
    for m in motions:
        if not m.meta.get("asf"):
            continue
        low = forward_kinematics(m.skeleton, m.rotations, m.root_translation)[0][..., 1]
        gap = float(np.quantile(low.min(axis=1), 0.05))
        height = m.skeleton.height()
        if not SKELETON_FIT[0] * height <= gap <= SKELETON_FIT[1] * height:
            misfit.setdefault(Path(m.meta["asf"]).name, []).append((m.name or "a take", gap))
    for asf, takes in misfit.items():
        names = ", ".join(n for n, _ in takes[:4]) + (f" and {len(takes) - 4} more"
                                                       if len(takes) > 4 else "")
        cm = sorted(abs(g) * 100 for _, g in takes)
        span = f"{cm[0]:.0f}" if round(cm[0]) == round(cm[-1]) else f"{cm[0]:.0f}-{cm[-1]:.0f}"
        where = "under" if takes[0][1] < 0 else "above"
        warnings.warn(f"bone lengths that do not fit the motion: on {asf}, the feet of {names} "
                      f"are {span} cm {where} the floor (y = 0 in AMC takes); is {asf} these "
                      "takes' own skeleton? Pass the right one with --asf", stacklevel=3)


def _leave_out_odd(motions: Sequence[Motion], heldout: Sequence[Motion], options: TrainOptions,
                   partitions: Partitions | None
                   ) -> tuple[list[Motion], list[Motion], list[str], list[str]]:
    """(training takes, held-out takes, names left out, why) with the odd takes left out
    (none with ``options.keep_odd``); a warning names them, says why and how to keep them."""
    if options.keep_odd:
        return list(motions), list(heldout), [], []
    every = list(motions) + list(heldout)
    _, out, why = split_odd(every, level=options.level, partitions=partitions)
    if not out:
        return list(motions), list(heldout), [], []
    gone = {id(m) for m in out}
    names = [m.name for m in out]
    warnings.warn(f"left out {len(out)} of {len(every)} takes as unlike the others (another "
                  f"action, a wrong frame rate or a broken conversion?): {', '.join(why)}; "
                  "train on them anyway with --keep-odd (TrainOptions(keep_odd=True))",
                  stacklevel=3)
    return ([m for m in motions if id(m) not in gone], [m for m in heldout if id(m) not in gone],
            names, why)


def _foot_rest_heights(ts: TrainingSet, thr: ContactThresholds) -> np.ndarray:
    """Height of each foot joint when it rests on the floor: the 5th percentile of its height
    over the levelled takes (K,)."""
    h = np.concatenate([forward_kinematics(ts.skeleton, m.rotations, m.root_translation)[0]
                        [:, ts.feet, 1] for m in ts.motions])
    return np.percentile(h, 5, axis=0)


def save(path: str | Path, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    """Write a trained model to ``path`` (see ``varimo.runtime.model_file``)."""
    write_model_file(path, header, arrays)


def summary_table(rows: Sequence[FitRow]) -> str:
    """The training summary as a text table."""
    lines = [f"{'joint':<12} {'case':>4} {'rows':>6} {'D':>4} {'P':>2} {'M':>5} "
             f"{'log ML':>12} {'sec':>6} {'NLPD':>8}"]
    for r in rows:
        m = "exact" if r.inducing == 0 else str(r.inducing)
        nl = "" if r.nlpd is None else f"{r.nlpd:8.3f}"
        lines.append(f"{r.unit:<12} {r.case:>4} {r.rows:>6} {r.inputs:>4} {r.outputs:>2} "
                     f"{m:>5} {r.lml:>12.2f} {r.seconds:>6.2f} {nl:>8}")
    return "\n".join(lines)
