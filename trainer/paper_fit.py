"""Fitting the paper's model: one SLFM per modelled unit and per case of equation (2).

Cases t = 1, 2, 3 have one row per take (exact inference); t > 3 has a row every ``stride``-th
frame of every take and of its perturbed copies (``dataset.Augmentation``), fitted sparse. The
units without ancestors are drawn at t = 1 from the first-frame distribution of section 6.

Letters: N rows, D inputs, P outputs, K first-frame entries.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from varimo.cluster import Pool
from varimo.runtime import features as ft

from .dataset import Augmentation, TrainingSet, perturbed_takes, unit_rows
from .fitting import FitRow, fit_unit, fit_units

__all__ = ["first_frame", "fit_paper", "fit_paper_unit"]


def first_frame(ts: TrainingSet, units_case1: set[int]) -> tuple[np.ndarray, ...]:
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


def fit_paper(ts: TrainingSet, options: Any, heldout: TrainingSet | None, progress: bool,
              pool: Pool | None = None
              ) -> tuple[dict[str, np.ndarray], list[dict[str, Any]], list[FitRow],
                         dict[str, Any]]:
    """Fit every unit of ``ts`` (``options`` a ``train.TrainOptions``); returns the model
    file's arrays, the header's units, the summary rows and its ``dynamics`` and ``features``
    header fields. The units are fitted as tasks of ``pool`` (``varimo.cluster``; default in
    this process), assembled in unit order."""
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
    shared = _UnitData(ts, augmented, heldout, options, stride)
    for part, unit, fits in fit_units(pool, fit_paper_unit, shared, ts, progress):
        arrays.update(part)
        units.append(unit)
        rows.extend(fits)
    with_case1 = {u["unit"] for u in units if 1 in u["cases"]}
    index, mean, cov = first_frame(ts, with_case1)
    arrays.update({"first/index": index, "first/mean": mean, "first/cov": cov})
    features = {"cases": list(ft.CASES), "context": options.context,
                "config_size": ft.config_size(ts.skeleton.n_joints),
                "state_size": ft.state_size(ts.skeleton.n_joints),
                "history": "[S(t), S(t-1), S(t-2)], S = [config, dynamic]"}
    return arrays, units, rows, {"dynamics": {"kind": "paper"}, "features": features}


@dataclass(frozen=True)
class _UnitData:
    """What every unit's fits read (sent to each worker once)."""

    ts: TrainingSet
    augmented: Any
    heldout: TrainingSet | None
    options: Any
    stride: int


def fit_paper_unit(data: _UnitData, lay: Any
                   ) -> tuple[dict[str, np.ndarray], dict[str, Any], list[FitRow]]:
    """Every case of one unit of equation (2) (a task of ``fit_paper``): its arrays, header
    entry and summary rows."""
    ts, options = data.ts, data.options
    j = ts.skeleton.n_joints
    name = ts.skeleton.names[lay.unit]
    arrays: dict[str, np.ndarray] = {f"u{lay.unit}/outputs": ts.unit_outputs(lay.unit)}
    rows, cases = [], []
    for case in ft.CASES:
        idx = ft.unit_index(lay, case, j, ts.keep)
        if case == 1 and idx.size == 0:
            continue  # no ancestors: drawn from the first-frame distribution
        x, y = unit_rows(ts, lay, case, data.stride, augmented=data.augmented)
        # held-out rows gathered with the TRAINING set's masks, as the model reads them
        held = unit_rows(ts, lay, case, 1, takes=data.heldout.takes) if (
            data.heldout is not None and case == 4) else None
        _, row = fit_unit(name, lay.unit, case, x, y, options, case == 4, arrays, idx, held)
        rows.append(row)
        cases.append(case)
    unit = {"unit": lay.unit, "name": name, "ancestors": list(lay.ancestors),
            "parents": list(lay.parents), "cases": cases}
    return arrays, unit, rows
