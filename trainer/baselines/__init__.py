"""Baselines the paper compares with: independent GPs (``trainer.IndependentGPTrainer``), Lau
et al. 2009 (``lau``), Perlin noise (``perlin``), and the protocol they share with ``Trainer``
so the evaluation scores every method the same way."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from varimo.runtime.skeleton import Motion

__all__ = ["Baseline"]


class Baseline(Protocol):
    """A method the evaluation trains and samples (``varimo evaluate``)."""

    def fit(self, takes: Sequence[Motion]) -> Baseline:
        """Train on ``takes``; returns self."""

    def sample(self, n_variants: int, n_frames: int, seed: int = 0
               ) -> tuple[np.ndarray, np.ndarray]:
        """Root translations (V, F, 3) and local rotations (V, F, J, 4)."""

    def to_motions(self, roots: np.ndarray, rotations: np.ndarray,
                   prefix: str | None = None) -> list[Motion]:
        """``sample``'s arrays as Motions on the method's skeleton."""
