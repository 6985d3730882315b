"""One SLFM fit of a unit and its line of the training summary.

Both models (``paper_fit`` for equation (2), ``phase_fit`` for the phase model) fit one SLFM per
unit and case the same way: sparse with M inducing inputs when the rows are many (its runtime
arrays are O((L M)^2) whatever the row count, where an exact fit would store O((L N)^2) and a
3-take model would weigh tens of megabytes), exact otherwise; the arrays go into the model file
under ``u{unit}/c{case}/``.

Letters: N rows, D inputs, P outputs.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from varimo.cluster import Pool
from varimo.runtime.errors import VarimoError

from .slfm import SLFM

__all__ = ["FitRow", "fit_unit", "fit_units", "nlpd"]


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


def nlpd(model: SLFM, x: np.ndarray, y: np.ndarray) -> float:
    """Mean negative log predictive density (nats per row, joint over the outputs)."""
    mean, cov = model.predict(x, return_cov=True)
    r = y - mean
    _, logdet = np.linalg.slogdet(2.0 * np.pi * cov)
    quad = np.einsum("ni,ni->n", r, np.linalg.solve(cov, r[..., None])[..., 0])
    return float(np.mean(0.5 * (quad + logdet)))


def fit_unit(name: str, unit: int, case: int, x: np.ndarray, y: np.ndarray, options: Any,
             many: bool, arrays: dict[str, np.ndarray], inputs: np.ndarray,
             heldout: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[SLFM, FitRow]:
    """Fit the SLFM of ``unit`` in ``case`` to rows X (N, D), Y (N, P) with ``options``'
    settings (a ``train.TrainOptions``) and put its arrays and gather ``inputs`` into
    ``arrays``. ``many``: the rows of a frame-by-frame case (sparse when N > M)."""
    if x.shape[0] < 2:
        raise VarimoError(f"joint {name}, case {case}: {x.shape[0]} training rows; give at "
                          "least two takes")
    t0 = time.perf_counter()
    sparse = True if many and x.shape[0] > options.n_inducing else "auto"
    est = SLFM(independent=options.independent, n_inducing=options.n_inducing, sparse=sparse,
               n_restarts=options.n_restarts, max_iter=options.max_iter,
               random_state=options.seed + 10 * unit + case).fit(x, y)
    secs = time.perf_counter() - t0
    for k, a in est.to_arrays().items():
        arr = np.asarray(a)
        if arr.dtype.kind in "biuf":
            arrays[f"u{unit}/c{case}/{k}"] = arr
    arrays[f"u{unit}/c{case}/inputs"] = inputs
    held = None if heldout is None or not len(heldout[0]) else nlpd(est, *heldout)
    return est, FitRow(name, case, x.shape[0], x.shape[1], y.shape[1],
                       int(est.n_inducing) if est.sparse_ else 0,
                       float(est.log_marginal_likelihood_), secs, held)


def fit_units(pool: Pool | None, task: Callable[[Any, Any], Any], shared: Any, ts: Any,
              progress: bool) -> list[Any]:
    """``task(shared, layout)`` for every unit layout of ``ts`` (a ``dataset.TrainingSet``)
    on ``pool`` (None: in this process), the results in unit order; a bar over the units when
    ``progress``. A failing unit stops the training with a ``VarimoError`` naming the joint
    and the takes it was fitted on."""
    pool = pool or Pool()
    names = [t.name for t in ts.takes]
    takes = ", ".join(names) if len(names) <= 6 else f"{', '.join(names[:5])}, ... ({len(names)})"
    labels = [f"fitting joint {ts.skeleton.names[lay.unit]} (unit {lay.unit}) on takes {takes}"
              for lay in ts.layouts]
    with contextlib.ExitStack() as stack:
        done: Callable[[int], None] | None = None
        if progress:
            from tqdm import tqdm  # a training dependency

            bar = stack.enter_context(tqdm(total=len(ts.layouts), unit="joint", desc="fitting"))

            def done(k: int) -> None:
                bar.set_postfix_str(ts.skeleton.names[ts.layouts[k].unit], refresh=False)
                bar.update(1)
        return pool.ordered(task, ts.layouts, shared, labels, done)
