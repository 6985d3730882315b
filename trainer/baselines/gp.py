"""Baseline: independent GPs (the paper's "first attempt", Sec. 5), and the SLFM itself, behind
the baselines' common interface ``fit(motions)`` / ``sample(n_variants, n_frames, seed=...)``.

Both run the motion model's own pipeline (``trainer.train``: the same takes, units, equation (2)
features, sparse fits and frame-by-frame sampler); the independent-GP baseline only sets
``TrainOptions(independent=True)``, so each DOF of a joint has its own GP (a diagonal mixing
matrix) and the correlations between a joint's DOFs are not modelled.

Letters: V variants, F frames, J joints.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from varimo.runtime.skeleton import Motion

from ..train import FitRow, TrainOptions, train


class SLFMBaseline:
    """The motion model trained through ``train`` with ``options`` (``independent`` as given).

    Attributes after ``fit``: ``model`` (runtime ``Model``), ``header``, ``arrays`` (the model
    file's contents) and ``rows`` (the training summary, with held-out NLPD when given).
    """

    independent = False

    def __init__(self, options: TrainOptions | None = None):
        self.options = replace(options or TrainOptions(), independent=self.independent)
        self.model = None
        self.rows: list[FitRow] = []

    def fit(self, motions: Sequence[Motion], heldout: Sequence[Motion] = ()) -> SLFMBaseline:
        """Train on ``motions``; ``heldout`` takes give the one-step held-out NLPD per unit."""
        self.model, self.header, self.arrays, self.rows = train(
            list(motions), self.options, heldout=list(heldout))
        return self

    def _check(self):
        if self.model is None:
            raise RuntimeError("call fit(motions) before using the model")
        return self.model

    @property
    def fps(self) -> float:
        return float(self._check().fps)

    @property
    def skeleton(self):
        return self._check().skeleton

    def heldout_nlpd(self) -> dict[str, float]:
        """Per unit name, the one-step held-out NLPD of its frame-by-frame fit (the paper's
        t > 3 case, the phase model's one; empty without held-out takes at ``fit``). The phase
        model predicts a residual's change, a shift of the config by what the history knows,
        so the two models' densities of the held-out frames compare directly."""
        return {r.unit: float(r.nlpd) for r in self.rows
                if r.case in (0, 4) and r.nlpd is not None}

    def sample(self, n_variants: int, n_frames: int, seed: int = 0,
               variation: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Root translations (V, F, 3) and local rotations (V, F, J, 4) from ``Model.sample``."""
        v = self._check().sample(n_variants, n_frames, seed=seed, variation=variation)
        return np.asarray(v.root_translation), np.asarray(v.rotations)

    def to_motions(self, roots: np.ndarray, rotations: np.ndarray,
                   prefix: str | None = None) -> list[Motion]:
        """Wrap ``sample`` results (V, F, 3), (V, F, J, 4) into Motions."""
        prefix = prefix or ("gp" if self.independent else "slfm")
        return [Motion(self.skeleton, self.fps, roots[v], rotations[v], name=f"{prefix}_{v:03d}")
                for v in range(len(roots))]


class IndependentGPBaseline(SLFMBaseline):
    """The same pipeline with one independent GP per DOF (``TrainOptions(independent=True)``)."""

    independent = True
