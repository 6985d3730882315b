"""Fitting the paper's model: one SLFM per modelled unit and per case of equation (2).

Cases t = 1, 2, 3 have one row per take (exact inference); t > 3 has a row every ``stride``-th
frame of every take and of its perturbed copies (``dataset.Augmentation``), fitted sparse. The
units without ancestors are drawn at t = 1 from the first-frame distribution of section 6.

Letters: N rows, D inputs, P outputs, K first-frame entries.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from varimo.runtime import features as ft

from .dataset import Augmentation, TrainingSet, perturbed_takes, unit_rows
from .fitting import FitRow, Progress, fit_unit

__all__ = ["fit_paper", "first_frame"]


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


def fit_paper(ts: TrainingSet, options: Any, heldout: TrainingSet | None, progress: bool
              ) -> tuple[dict[str, np.ndarray], list[dict[str, Any]], list[FitRow],
                         dict[str, Any]]:
    """Fit every unit of ``ts`` (``options`` a ``train.TrainOptions``); returns the model
    file's arrays, the header's units, the summary rows and its ``dynamics`` and ``features``
    header fields."""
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
    with_case1: set[int] = set()
    bar = Progress(progress, len(ts.layouts))
    for lay in bar.each(ts.layouts, lambda lay: ts.skeleton.names[lay.unit]):
        name = ts.skeleton.names[lay.unit]
        arrays[f"u{lay.unit}/outputs"] = ts.unit_outputs(lay.unit)
        cases = []
        for case in ft.CASES:
            idx = ft.unit_index(lay, case, j, ts.keep)
            if case == 1 and idx.size == 0:
                continue  # no ancestors: drawn from the first-frame distribution
            x, y = unit_rows(ts, lay, case, stride, augmented=augmented)
            # held-out rows gathered with the TRAINING set's masks, as the model reads them
            held = unit_rows(ts, lay, case, 1, takes=heldout.takes) if (
                heldout is not None and case == 4) else None
            _, row = fit_unit(name, lay.unit, case, x, y, options, case == 4, arrays, idx, held)
            rows.append(row)
            cases.append(case)
            if case == 1:
                with_case1.add(lay.unit)
        units.append({"unit": lay.unit, "name": name, "ancestors": list(lay.ancestors),
                      "parents": list(lay.parents), "cases": cases})
    index, mean, cov = first_frame(ts, with_case1)
    arrays.update({"first/index": index, "first/mean": mean, "first/cov": cov})
    features = {"cases": list(ft.CASES), "context": options.context,
                "config_size": ft.config_size(j), "state_size": ft.state_size(j),
                "history": "[S(t), S(t-1), S(t-2)], S = [config, dynamic]"}
    return arrays, units, rows, {"dynamics": {"kind": "paper"}, "features": features}
