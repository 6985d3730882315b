"""The paper's Figure 5: the first principal component of frame features over time.

Zhou et al. (2014, Sec. 7.1) "applied PCA on both motions" and plotted the first PCA dimension of
15 variants (grey) and one training take (red). Here the PCA is fitted on the frame features
(``features.frame_features``) of the training takes and the variants together (``fit_on="both"``,
as in the paper) or of the training takes only (``fit_on="train"``, so the axis does not depend on
the variants being judged). The sign of the component is fixed so that its largest loading is
positive, which makes the figure reproducible.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from varimo.runtime import Motion
from varimo.runtime.atomic import replacing

from .features import DEFAULT_FPS, features_of


def first_component(train: Sequence[np.ndarray], variants: Sequence[np.ndarray],
                    fit_on: str = "both") -> tuple[np.ndarray, np.ndarray]:
    """Mean ``(D,)`` and unit first principal direction ``(D,)`` of the stacked frame features."""
    if fit_on not in ("both", "train"):
        raise ValueError(f"fit_on must be 'both' or 'train'; got {fit_on!r}")
    rows = list(train) + (list(variants) if fit_on == "both" else [])
    x = np.concatenate(rows, axis=0)
    mu = x.mean(axis=0)
    _, _, vt = np.linalg.svd(x - mu, full_matrices=False)
    pc = vt[0]
    if pc[np.argmax(np.abs(pc))] < 0:
        pc = -pc
    return mu, pc


def figure5(train: Sequence[Motion], variants: Sequence[Motion], path: str | Path, *,
            fps: float = DEFAULT_FPS, reference: int = 0, fit_on: str = "both",
            max_variants: int = 15, title: str | None = None) -> Path:
    """Write a PNG: PC1 over time (s) of up to ``max_variants`` variants (grey) and of training
    take ``reference`` (red). Returns the path written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    train = list(train)
    variants = list(variants)[:max_variants]
    if not train or not variants:
        raise ValueError("figure5 needs at least one training take and one variant")
    if not 0 <= reference < len(train):
        raise ValueError(f"reference must index the {len(train)} training takes; got {reference}")
    ft = features_of(train, fps)
    fv = features_of(variants, fps)
    mu, pc = first_component(ft, fv, fit_on)
    fig, ax = plt.subplots(figsize=(7, 3.5), dpi=120)
    for n, f in enumerate(fv):
        ax.plot(np.arange(len(f)) / fps, (f - mu) @ pc, color="0.6", lw=0.8,
                label="variants" if n == 0 else None)
    f = ft[reference]
    ax.plot(np.arange(len(f)) / fps, (f - mu) @ pc, color="red", lw=1.8,
            label=f"training take {train[reference].name or reference}")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("first principal component")
    ax.set_title(title or f"PC1 of {len(fv)} variants and one training take")
    ax.legend(loc="upper right", fontsize=8)
    return save_figure(fig, path)


def save_figure(fig, path: str | Path) -> Path:
    """Lay out, write (creating the folder) and close a matplotlib figure; returns the path."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:  # complete or absent (runtime/atomic.py)
        fig.savefig(tmp)
    plt.close(fig)
    return path
