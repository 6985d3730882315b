"""Evaluation of motion variants against training takes (NumPy + SciPy; matplotlib for plots).

Everything takes ``varimo.runtime.Motion`` objects, so it is independent of the model that made
the variants. Formulas and threshold choices: docs/evaluation.md.

- ``evaluate_motions(train, variants, heldout=None)``: all metrics as a dict of floats.
- ``figure5(train, variants, path)``: the paper's Figure 5 (PC1 over time), a PNG.
- Building blocks: ``features`` (frame features, window distances), ``diversity`` (coverage,
  local and global diversity), ``dtw``, ``naturalness`` (jerk, feet, joint ranges), ``c2st``.
"""

from .figure import figure5
from .report import evaluate_motions

__all__ = ["evaluate_motions", "figure5"]
