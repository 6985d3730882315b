"""Baking a model: one SLFM per modelled unit and per case of equation (2).

``train(motions, TrainOptions(...))`` prepares the takes (``dataset.prepare``), fits the SLFMs
(exact for the one-row-per-take cases t = 1, 2, 3; sparse for t > 3 when the rows are many),
and returns the runtime ``Model`` together with the header and arrays of its model file.

How the 3-minute budget for the 12 CMU 07 walks is spent (see the README for measurements):
rows of the t > 3 case are strided (every ``stride``-th frame; at 120 Hz consecutive frames are
nearly identical, so stride 4 keeps rows 1/30 s apart), M = ``n_inducing`` inducing inputs per
latent, no random restarts by default (the PCA start is good on these targets), and one
perturbed copy of the takes (``dataset.Augmentation``), which doubles the t > 3 rows but is
what keeps long samples from freezing or drifting.

Letters: N rows, D inputs, P outputs, K first-frame entries.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from varimo import __version__
from varimo.runtime import features as ft
from varimo.runtime.errors import VarimoError
from varimo.runtime.kinematics import forward_kinematics
from varimo.runtime.model import Model, model_from_file_data, skeleton_to_json
from varimo.runtime.model_file import write_model_file
from varimo.runtime.partitions import Partitions
from varimo.runtime.skeleton import Motion

from .dataset import Augmentation, TrainingSet, perturbed_takes, prepare, split_odd, unit_rows
from .prepare import ContactThresholds
from .slfm import SLFM


@dataclass(frozen=True)
class TrainOptions:
    """Training settings (all recorded in the model's provenance).

    Attributes:
        fps: resample the takes to this rate first (None keeps theirs).
        n_inducing: M inducing inputs per latent of each sparse t > 3 fit.
        stride: every ``stride``-th frame is a t > 3 row; None (the default) keeps rows about
            1/30 s apart (4 at 120 Hz, 1 at 30 Hz).
        n_restarts, max_iter: optimiser restarts and L-BFGS-B iterations per fit.
        seed: seeds the restarts, inducing points and augmentation.
        holdout: how many takes the caller held out (recorded; ``train`` takes them as
            ``heldout``).
        context: extra parents of each partition's top joint ("hips", "root" or "none").
        independent: the independent-GP baseline (W diagonal) instead of the SLFM.
        level: level each take's floor first.
        keep_odd: train on takes that ``dataset.odd_takes`` flags as unlike the others too;
            by default they are left out (``dataset.split_odd``, decided on the training and
            held-out takes together) with a warning saying which and why.
        smooth_s: Gaussian smoothing (seconds) of the root path before it is differenced.
        augment_copies, augment_alpha, augment_tau_s: perturbed copies of the takes that teach
            the t > 3 predictors to return to the data (``dataset.Augmentation``). None picks
            by frame rate, as measured on the CMU 07 walks (11 regular walks, 6 variants of
            60 s, ``benchmarks/bench_augment.py``): at 60 Hz and above two copies with alpha
            0.4 (one copy with alpha 0.3 also kept samples walking, but with a gait period of
            1.8-2.1 s against the takes' 1.18 and 20 % too fast; two copies: 1.27-1.31 s,
            1.32-1.33 m/s against 1.27, nothing out of range); at lower rates each step moves
            the state further and needs three copies with alpha 0.5: at 30 Hz two copies left
            1.3-3.9 % of DOF-frames outside the takes' range in the last 10 s with thigh
            swings up to 5 rad (jerk 2800-4100 m/s^3), three copies 0.03 % with the takes'
            swing and gait period (1.07 rad, 1.2 s; jerk 900), and alpha 0.3 let samples fall
            out of step within seconds.
    """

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


@dataclass
class FitRow:
    """One line of the training summary."""

    unit: str
    case: int
    rows: int
    inputs: int
    outputs: int
    inducing: int  # 0 for exact inference
    lml: float
    seconds: float
    nlpd: float | None = None


def _nlpd(model: SLFM, x: np.ndarray, y: np.ndarray) -> float:
    """Mean negative log predictive density (nats per row, joint over the outputs)."""
    mean, cov = model.predict(x, return_cov=True)
    r = y - mean
    sign, logdet = np.linalg.slogdet(2.0 * np.pi * cov)
    quad = np.einsum("ni,ni->n", r, np.linalg.solve(cov, r[..., None])[..., 0])
    return float(np.mean(0.5 * (quad + logdet)))


def _first_frame(ts: TrainingSet, units_case1: set[int]) -> tuple[np.ndarray, ...]:
    """First-frame distribution (section 6) of the units drawn directly at t = 1: mean (K,)
    and covariance (K, K) over the takes' first frames. The full covariance (not only the
    standard deviations) keeps the first pose coherent (a leg forward with the opposite arm);
    with fewer takes than entries it is singular, and draws stay in the span of the takes."""
    idx = [ts.unit_outputs(lay.unit) for lay in ts.layouts if lay.unit not in units_case1]
    index = np.concatenate(idx) if idx else np.zeros(0, dtype=np.int64)
    first = np.stack([t.config[0, index] for t in ts.takes])
    mean = first.mean(0)
    cov = np.cov(first, rowvar=False, bias=False).reshape(len(index), len(index)) if len(
        first) > 1 else np.zeros((len(index), len(index)))
    return index, mean, cov


def train(motions: Sequence[Motion], options: TrainOptions = TrainOptions(),
          progress: bool = False, heldout: Sequence[Motion] = (),
          partitions: Partitions | None = None
          ) -> tuple[Model, dict[str, Any], dict[str, np.ndarray], list[FitRow]]:
    """Fit a model to ``motions``; returns (model, header, arrays, summary rows).

    ``heldout`` takes (same skeleton) give the one-step held-out NLPD of each t > 3 fit;
    ``partitions`` overrides the automatic partitions (``runtime.partitions.load_mapping``).
    Takes unlike the others are left out unless ``options.keep_odd`` (see ``TrainOptions``).
    """
    motions, heldout, left_out, odd = _leave_out_odd(motions, heldout, options, partitions)
    ts = prepare(motions, fps=options.fps, level=options.level, partitions=partitions,
                 context=options.context, smooth_s=options.smooth_s)
    ho = prepare(heldout, fps=ts.fps, level=options.level, partitions=ts.partitions,
                 context=options.context, smooth_s=options.smooth_s) if heldout else None
    for line in ts.odd:
        warnings.warn(line, stacklevel=2)
    j = ts.skeleton.n_joints
    stride = options.stride or max(int(round(ts.fps / 30.0)), 1)
    low_rate = ts.fps < 60.0
    copies = options.augment_copies if options.augment_copies is not None else (
        3 if low_rate else 2)
    alpha = options.augment_alpha if options.augment_alpha is not None else (
        0.5 if low_rate else 0.4)
    augmented = perturbed_takes(ts, Augmentation(copies, alpha, options.augment_tau_s,
                                                 seed=options.seed))
    arrays: dict[str, np.ndarray] = {}
    units: list[dict[str, Any]] = []
    rows: list[FitRow] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(ts.layouts), unit="joint", desc="fitting")
    with_case1: set[int] = set()
    for lay in ts.layouts:
        name = ts.skeleton.names[lay.unit]
        if bar is not None:
            bar.set_postfix_str(name)
        out = ts.unit_outputs(lay.unit)
        arrays[f"u{lay.unit}/outputs"] = out
        cases = []
        for case in ft.CASES:
            idx = ft.unit_index(lay, case, j, ts.keep)
            if case == 1 and idx.size == 0:
                continue  # no ancestors: drawn from the first-frame distribution
            x, y = unit_rows(ts, lay, case, stride, augmented=augmented)
            if x.shape[0] < 2:
                raise VarimoError(f"joint {name}, case {case}: {x.shape[0]} training rows; "
                                  "give at least two takes")
            t0 = time.perf_counter()
            # t > 3 rows are many: always the sparse form with M inducing inputs, whose
            # runtime arrays are O((L M)^2) whatever the row count (an exact fit would store
            # O((L N)^2) and a 3-take model would weigh tens of megabytes)
            sparse = True if case == 4 and x.shape[0] > options.n_inducing else "auto"
            est = SLFM(independent=options.independent, n_inducing=options.n_inducing,
                       sparse=sparse,
                       n_restarts=options.n_restarts, max_iter=options.max_iter,
                       random_state=options.seed + 10 * lay.unit + case).fit(x, y)
            secs = time.perf_counter() - t0
            for k, a in est.to_arrays().items():
                arr = np.asarray(a)
                if arr.dtype.kind in "biuf":
                    arrays[f"u{lay.unit}/c{case}/{k}"] = arr
            arrays[f"u{lay.unit}/c{case}/inputs"] = idx
            nlpd = None
            if ho is not None and case == 4:
                # held-out rows gathered with the TRAINING set's masks, as the model reads them
                xh, yh = unit_rows(ts, lay, case, 1, takes=ho.takes)
                nlpd = _nlpd(est, xh, yh)
            rows.append(FitRow(name, case, x.shape[0], x.shape[1], y.shape[1],
                               int(est.n_inducing) if est.sparse_ else 0,
                               float(est.log_marginal_likelihood_), secs, nlpd))
            cases.append(case)
            if case == 1:
                with_case1.add(lay.unit)
        units.append({"unit": lay.unit, "name": name, "ancestors": list(lay.ancestors),
                      "parents": list(lay.parents), "cases": cases})
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    first_index, first_mean, first_cov = _first_frame(ts, with_case1)
    arrays.update({"first/index": first_index, "first/mean": first_mean,
                   "first/cov": first_cov, "config_mean": ts.config_mean,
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
        "features": {"root_dims": ft.ROOT_DIMS, "root_outputs": list(ft.ROOT_OUTPUTS),
                     "cases": list(ft.CASES), "context": options.context,
                     "config_size": ft.config_size(j), "state_size": ft.state_size(j),
                     "history": "[S(t), S(t-1), S(t-2)], S = [config, dynamic]"},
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
    model = model_from_file_data("<memory>", header, arrays)
    return model, header, arrays, rows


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
