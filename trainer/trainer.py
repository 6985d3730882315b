"""``Trainer``: bake a motion model from takes of one action, with the estimator contract.

``Trainer(TrainOptions(...)).fit(takes)`` screens the takes (``screening``), prepares them
(``dataset.prepare``: levelling, features, partitions), fits the SLFMs of the model
``options.dynamics`` names (``phase_fit.fit_phase``, the default, or ``paper_fit.fit_paper``:
equation (2) as the paper writes it) and returns itself with the runtime model in ``model_``;
``.save(path)`` writes the model file. ``sample`` and ``fit`` are the protocol the evaluation's
baselines share (``baselines.Baseline``).

Letters: V variants, F frames, J joints.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from varimo import __version__
from varimo.blas import blas_threads
from varimo.cluster import Pool
from varimo.runtime import features as ft
from varimo.runtime.errors import VarimoError
from varimo.runtime.model import Model, model_from_file_data, skeleton_to_json
from varimo.runtime.model_file import write_model_file
from varimo.runtime.partitions import Partitions
from varimo.runtime.skeleton import Motion, Skeleton

from .calibrate import calibrate_scales, root_grip, stride_gain, texture_energy
from .dataset import TrainingSet, prepare
from .fitting import FitRow
from .levelling import ContactThresholds
from .options import TrainOptions, check_options
from .paper_fit import fit_paper
from .phase_fit import fit_phase
from .phase_profiles import foot_tracks, rest_heights
from .screening import check_finite, leave_out_odd, warn_duplicates, warn_skeleton_fit

__all__ = ["IndependentGPTrainer", "Trainer", "summary_table"]


class Trainer:
    """Fits a varimo model to takes of one action on one skeleton.

    Args:
        options: the training settings (``TrainOptions``; all recorded in the model file).
        partitions: an explicit partition mapping (``runtime.partitions.load_mapping``);
            None finds the paper's five partitions from the joint names and geometry.
        progress: show a progress bar over the fits.
        pool: where the per-unit fits run (``varimo.cluster.open_pool``: in this process by
            default, or on a Dask cluster); the model is the same wherever they ran.

    Learned after ``fit``: ``model_`` (the runtime ``Model``), ``header_`` and ``arrays_``
    (the model file's contents), ``summary_`` (one ``FitRow`` per fit, with the held-out NLPD
    when held-out takes were given), ``levelling_`` (one line per take: how its floor was
    found and moved), ``left_out_`` (names of the takes left out as unlike the others) and
    ``odd_`` (why).
    """

    independent = False

    def __init__(self, options: TrainOptions | None = None, partitions: Partitions | None = None,
                 progress: bool = False, pool: Pool | None = None):
        options = options or TrainOptions()
        self.options = replace(options, independent=True) if self.independent else options
        self.partitions = partitions
        self.progress = progress
        self.pool = pool

    def fit(self, takes: Sequence[Motion], heldout: Sequence[Motion] = ()) -> Trainer:
        """Train on ``takes``; ``heldout`` takes (same skeleton) give the one-step held-out
        NLPD of each frame-by-frame fit. Takes unlike the others are left out with a warning
        unless ``options.keep_odd``. Returns self.

        BLAS runs on one thread throughout: a threaded BLAS may sum a product in an order
        that depends on its thread count, and the calibration samples the model, which
        amplifies any rounding; so the same takes and seed give the same model file on any
        machine, core count or scheduler."""
        with blas_threads(1):
            return self._fit(takes, heldout)

    def _fit(self, takes: Sequence[Motion], heldout: Sequence[Motion]) -> Trainer:
        opts = self.options
        check_options(opts)
        every = list(takes) + list(heldout)
        check_finite(every)
        warn_duplicates(every)
        warn_skeleton_fit(every)
        takes, heldout, left_out, odd = leave_out_odd(takes, heldout, opts, self.partitions)
        ts = prepare(takes, fps=opts.fps, level=opts.level, partitions=self.partitions,
                     context=opts.context, smooth_s=opts.smooth_s, recentre=opts.recentre)
        ho = prepare(heldout, fps=ts.fps, level=opts.level, partitions=ts.partitions,
                     context=opts.context, smooth_s=opts.smooth_s,
                     recentre=ts.reference) if heldout else None
        for line in ts.odd:
            warnings.warn(line, stacklevel=3)
        fit = fit_phase if opts.dynamics == "phase" else fit_paper
        arrays, units, rows, spec = fit(ts, opts, ho, self.progress, self.pool)
        target = spec.pop("calibration", None)
        arrays.update(_shared_arrays(ts))
        header = _header(ts, spec, units, rows, opts, [m.name for m in takes],
                         [m.name for m in heldout])
        header["provenance"].update(odd_takes=odd + list(ts.odd), left_out=left_out)
        if opts.dynamics == "phase":
            walked = model_from_file_data("<memory>", header, arrays)
            # at grip 1: the geometry of the strides, whatever the grip
            gain = stride_gain(replace(walked, root_grip=1.0), ts.motions)
            header["feet"]["stride_gain"] = round(gain, 6)
            header["feet"]["root_grip"] = round(root_grip(walked, ts.motions), 6)
        if target is not None and opts.calibrate:
            _calibrate(ts, header, arrays, units, target, opts)
        self.model_: Model = model_from_file_data("<memory>", header, arrays)
        self.header_: dict[str, Any] = header
        self.arrays_: dict[str, np.ndarray] = arrays
        self.summary_: list[FitRow] = list(rows)
        self.levelling_: list[str] = [r.line() for r in ts.levels]
        self.left_out_: list[str] = list(left_out)
        self.odd_: list[str] = list(odd) + list(ts.odd)
        return self

    def _fitted(self) -> Model:
        if not hasattr(self, "model_"):
            raise VarimoError(f"this {type(self).__name__} is not fitted yet: call "
                              "fit(takes) first")
        return self.model_

    def save(self, path: str | Path) -> Path:
        """Write the model file (``runtime.model_file``: versioned, pickle-free) to ``path``."""
        self._fitted()
        write_model_file(path, self.header_, self.arrays_)
        return Path(path)

    @property
    def fps(self) -> float:
        return float(self._fitted().fps)

    @property
    def skeleton(self) -> Skeleton:
        return self._fitted().skeleton

    def heldout_nlpd(self) -> dict[str, float]:
        """Per unit name, the one-step held-out NLPD of its frame-by-frame fit (the paper's
        t > 3 case, the phase model's one; empty without held-out takes at ``fit``). The phase
        model predicts a residual's change, a shift of the config by what the history knows,
        so the two models' densities of the held-out frames compare directly."""
        return {r.unit: float(r.nlpd) for r in getattr(self, "summary_", [])
                if r.case in (0, 4) and r.nlpd is not None}

    def sample(self, n_variants: int, n_frames: int, seed: int = 0,
               variation: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Root translations (V, F, 3) and local rotations (V, F, J, 4) from ``Model.sample``."""
        v = self._fitted().sample(n_variants, n_frames, seed=seed, variation=variation)
        return np.asarray(v.root_translation), np.asarray(v.rotations)

    def to_motions(self, roots: np.ndarray, rotations: np.ndarray,
                   prefix: str | None = None) -> list[Motion]:
        """Wrap ``sample`` results (V, F, 3), (V, F, J, 4) into Motions."""
        prefix = prefix or ("gp" if self.independent else "slfm")
        return [Motion(self.skeleton, self.fps, roots[v], rotations[v], name=f"{prefix}_{v:03d}")
                for v in range(len(roots))]


class IndependentGPTrainer(Trainer):
    """The paper's "first attempt" (section 5) as a baseline: the same pipeline with one
    independent GP per DOF (``TrainOptions(independent=True)``: a diagonal mixing matrix, so
    the correlations between a joint's DOFs are not modelled)."""

    independent = True


def _shared_arrays(ts: TrainingSet) -> dict[str, np.ndarray]:
    """The model file's arrays that do not depend on the dynamics."""
    return {"config_mean": ts.config_mean, "modelled": ts.modelled.astype(np.uint8),
            "skeleton/offsets": ts.skeleton.offsets,
            "skeleton/end_site_parents": ts.skeleton.end_site_parents,
            "skeleton/end_site_offsets": ts.skeleton.end_site_offsets,
            "feet/rest_height": _foot_rest_heights(ts),
            **({} if ts.reference is None else {"config/reference": ts.reference})}


def _header(ts: TrainingSet, spec: dict[str, Any], units: list, rows: Sequence[FitRow],
            options: TrainOptions, names: list[str], heldout: list[str]) -> dict[str, Any]:
    """The model file's header (``docs/model-format.md``)."""
    thr = ContactThresholds()
    return {
        "skeleton": skeleton_to_json(ts.skeleton),
        "partitions": list(ts.partitions.label),
        "fps": ts.fps,
        "dynamics": spec["dynamics"],
        "features": {"root_dims": ft.ROOT_DIMS, "root_outputs": list(ft.ROOT_OUTPUTS),
                     **spec["features"]},
        "units": units,
        "feet": {"joints": ts.feet, "contact_height": thr.height, "contact_speed": thr.speed},
        "held_dofs": ts.held_dofs(),
        "provenance": {"varimo": __version__, "takes": names,
                       "heldout": heldout, "options": asdict(options),
                       "levelling": [r.line() for r in ts.levels]},
        # fit times are printed by ``varimo train`` but not stored: the same takes and seed
        # must give the same file, byte for byte
        "summary": [{k: v for k, v in asdict(r).items() if k != "seconds"} for r in rows],
    }


def _calibrate(ts: TrainingSet, header: dict[str, Any], arrays: dict[str, np.ndarray],
               units: list, target: Any, options: TrainOptions) -> None:
    """Scale the phase model's innovations by sampling the model itself (``calibrate.py``)."""
    arrays["texture/std"] = np.zeros(ts.config_mean.size)
    energy = texture_energy([t.config for t in ts.takes], ts.fps) * ts.modelled if (
        options.texture) else None
    spread, piece = target
    ratios = calibrate_scales(lambda: model_from_file_data("<memory>", header, arrays),
                              arrays, units, spread, options.calibrate, seed=options.seed,
                              texture=energy, piece=piece)
    header["provenance"]["calibration"] = [round(r, 4) for r in ratios]


def _foot_rest_heights(ts: TrainingSet) -> np.ndarray:
    """Height of each foot joint when it rests on the floor (K,) (``phase_profiles``)."""
    return rest_heights(foot_tracks(ts.skeleton, ts.motions, ts.feet)[0])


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
