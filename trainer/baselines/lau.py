"""Baseline: Lau, Bar-Joseph & Kuffner 2009 as Zhou et al. (2014, Sec. 2, 4.2 and 7.3) describe it.

A second-order dynamic Bayesian network whose conditionals are Nadaraya-Watson kernel regressions
over the neighbouring training instances (``kernel_regression``), predicting the FRAME DIFFERENCE
y(t) - y(t-1) of each unit, sampled from the kernel-weighted Gaussian. Everything else is the
SLFM pipeline's, so a comparison isolates the regression model: the same prepared (levelled) takes,
units, held DOFs and equation (2) inputs (``dataset.prepare`` / ``unit_rows``), and a sampler that
rebuilds the state each frame with the same ``runtime.features`` functions as the SLFM sampler.

Per unit and case of equation (2):
- t > 3 (case 4): rows of every frame (``stride``), targets y(t) - y(t-1); width h, neighbour
  count k and ridge r chosen by leave-one-take-out NLPD over the grids of ``kernel_regression``.
- t = 2, 3: one row per take, targets y(t) - y(t-1), with the unit's case-4 (h, k, r).
- t = 1: there is no previous frame, so no difference: units with ancestors regress y(1) itself
  on A_i(1); units without are drawn jointly from the Gaussian of the takes' first frames
  (section 6, as the SLFM model does).

Letters: V variants, F frames, J joints, N rows, D inputs, P outputs, K first-frame entries.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from varimo.runtime import features as ft
from varimo.runtime.errors import VarimoError
from varimo.runtime.rotations import expmap_to_quat, quat_from_yaw, quat_mul
from varimo.runtime.skeleton import Motion

from ..dataset import TrainingSet, case_frames, prepare, unit_rows
from ..options import TrainOptions
from .kernel_regression import NEIGHBOURS, RIDGES, WIDTHS, KernelRegression, cross_validate


def difference_rows(ts: TrainingSet, layout: ft.UnitLayout, case: int, stride: int = 1,
                    takes: Sequence | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows X (N, D), targets Y (N, P), the unit's previous-frame values Y(t-1) (N, P) and the
    take index of each row (N,), for ``layout``'s unit in ``case`` >= 2 (``dataset.unit_rows``
    with the training set's masks; ``takes`` defaults to the training takes)."""
    out = ts.unit_outputs(layout.unit)
    xs, ys, prev, groups = [], [], [], []
    for g, take in enumerate(ts.takes if takes is None else takes):
        x, y = unit_rows(ts, layout, case, stride, takes=[take])
        t = case_frames(take.n_frames, case, stride)
        xs.append(x)
        ys.append(y)
        prev.append(take.config[t - 1][:, out])
        groups.append(np.full(len(t), g))
    return (np.concatenate(xs), np.concatenate(ys), np.concatenate(prev),
            np.concatenate(groups))


@dataclass
class LauUnit:
    """One unit's regressions: ``regs[case]`` reads the history entries ``inputs[case]``."""

    unit: int
    name: str
    outputs: np.ndarray
    regs: dict[int, KernelRegression]
    inputs: dict[int, np.ndarray]


class LauModel:
    """Kernel-regression DBN on frame differences (see the module text).

    Args:
        fps: train at this rate (None: the takes' own); stride: every stride-th t > 3 frame is a
            row; level, context, smooth_s: as ``dataset.prepare`` (None: the SLFM trainer's
            defaults, ``TrainOptions()``, so both see the same features); widths, neighbours,
            ridges: the cross-validation grids.
    """

    def __init__(self, fps: float | None = None, stride: int = 1, level: bool | None = None,
                 context: str | None = None, smooth_s: float | None = None,
                 widths: Sequence[float] = WIDTHS, neighbours: Sequence[int] = NEIGHBOURS,
                 ridges: Sequence[float] = RIDGES):
        if int(stride) < 1:
            raise ValueError(f"stride must be >= 1; got {stride}")
        defaults = TrainOptions()
        self.fps_option = fps
        self.stride = int(stride)
        self.prepare_kw = {
            "level": defaults.level if level is None else bool(level),
            "context": defaults.context if context is None else context,
            "smooth_s": defaults.smooth_s if smooth_s is None else float(smooth_s)}
        self.grid = (tuple(map(float, widths)), tuple(map(int, neighbours)),
                     tuple(map(float, ridges)))
        self.units: list[LauUnit] = []
        self.ts: TrainingSet | None = None

    # ------------------------------------------------------------------ fitting
    def fit(self, motions: Sequence[Motion]) -> LauModel:
        """Prepare the takes (at least two, one skeleton) and fit every unit's regressions."""
        if len(motions) < 2:
            raise VarimoError("the Lau baseline chooses its kernel by leave-one-take-out cross-"
                              f"validation, so it needs at least two takes; got {len(motions)}")
        ts = prepare(motions, fps=self.fps_option, **self.prepare_kw)
        j = ts.skeleton.n_joints
        self.ts = ts
        self.units = []
        first_units = []
        for lay in ts.layouts:
            x, y, prev, groups = difference_rows(ts, lay, 4, self.stride)
            if len(np.unique(groups)) < 2:
                raise VarimoError(f"joint {ts.skeleton.names[lay.unit]}: fewer than two takes "
                                  "have t > 3 rows")
            reg4 = cross_validate(x, y - prev, groups, *self.grid)
            regs = {4: reg4}
            inputs = {4: ft.unit_index(lay, 4, j, ts.keep)}
            for case in (2, 3):
                x, y, prev, _ = difference_rows(ts, lay, case)
                regs[case] = KernelRegression(reg4.width, reg4.neighbours, reg4.ridge).fit(
                    x, y - prev)
                inputs[case] = ft.unit_index(lay, case, j, ts.keep)
            idx1 = ft.unit_index(lay, 1, j, ts.keep)
            if idx1.size:
                x, y = unit_rows(ts, lay, 1)
                regs[1] = KernelRegression(reg4.width, reg4.neighbours, reg4.ridge).fit(x, y)
                inputs[1] = idx1
            else:
                first_units.append(lay.unit)
            self.units.append(LauUnit(lay.unit, ts.skeleton.names[lay.unit],
                                      ts.unit_outputs(lay.unit), regs, inputs))
        idx = [ts.unit_outputs(u) for u in first_units]
        self.first_index = np.concatenate(idx) if idx else np.zeros(0, dtype=np.int64)
        first = np.stack([t.config[0, self.first_index] for t in ts.takes])
        self.first_mean = first.mean(0)
        self.first_cov = np.cov(first, rowvar=False).reshape(len(self.first_index), -1)
        return self

    def _check(self) -> TrainingSet:
        if self.ts is None:
            raise RuntimeError("call fit(motions) before using the model")
        return self.ts

    @property
    def fps(self) -> float:
        return self._check().fps

    @property
    def skeleton(self):
        return self._check().skeleton

    def chosen(self) -> dict[str, tuple[float, int, float]]:
        """Per unit name, the (width, neighbours, ridge) that cross-validation chose."""
        return {u.name: (u.regs[4].width, u.regs[4].neighbours, u.regs[4].ridge)
                for u in self.units}

    def heldout_nlpd(self, heldout: Sequence[Motion]) -> dict[str, float]:
        """One-step NLPD of y(t) (t > 3, every frame) on held-out takes, per unit name: the
        density of the difference shifted by the true y(t-1) (the Jacobian is 1)."""
        ts = self._check()
        ho = prepare(heldout, fps=ts.fps, partitions=ts.partitions, **self.prepare_kw)
        out = {}
        for u, lay in zip(self.units, ts.layouts, strict=True):
            x, y, prev, _ = difference_rows(ts, lay, 4, 1, takes=ho.takes)
            out[u.name] = u.regs[4].nlpd(x, y - prev)
        return out

    # ------------------------------------------------------------------ sampling
    def sample(self, n_variants: int, n_frames: int, seed: int = 0,
               variation: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Variants frame by frame: root translations (V, F, 3) and local rotations (V, F, J, 4).

        Variant v draws from ``numpy.random.default_rng([seed, v])``, so it does not depend on
        how many variants are sampled with it. ``variation`` scales every covariance.
        """
        ts = self._check()
        n, f = int(n_variants), int(n_frames)
        if n < 1 or f < 1:
            raise ValueError(f"n_variants and n_frames must be >= 1; got {n_variants}, "
                             f"{n_frames}")
        if not (np.isfinite(variation) and variation >= 0):
            raise ValueError(f"variation must be >= 0; got {variation}")
        skel, fps, j = ts.skeleton, ts.fps, ts.skeleton.n_joints
        rngs = [np.random.default_rng([int(seed), v]) for v in range(n)]
        sizes = [self.first_index.size] + [u.outputs.size for u in self.units]
        offs = np.concatenate([[0], np.cumsum(sizes)])
        cfg = np.broadcast_to(ts.config_mean, (n, 3, ts.config_mean.size)).copy()
        dyn = np.zeros((n, 3, 3 * j))
        pos = np.zeros((n, j, 3))
        yaw, ground = np.zeros(n), np.zeros((n, 2))
        sv = np.sqrt(variation)
        trans = np.empty((n, f, 3))
        rots = np.empty((n, f, j, 4))
        for t in range(f):
            cfg[:, 2], cfg[:, 1] = cfg[:, 1], cfg[:, 0].copy()
            dyn[:, 2], dyn[:, 1] = dyn[:, 1], dyn[:, 0].copy()
            cfg[:, 0] = ts.config_mean
            z = np.stack([r.standard_normal(int(offs[-1])) for r in rngs])
            case = ft.case_of_frame(t)
            if case == 1 and self.first_index.size:
                w, vec = np.linalg.eigh(self.first_cov)
                root = vec * np.sqrt(np.maximum(w, 0.0))
                cfg[:, 0, self.first_index] = self.first_mean + sv * z[:, :offs[1]] @ root.T
            hist = _history(cfg, dyn) if case > 1 else None
            for k, u in enumerate(self.units):
                if case not in u.regs:
                    continue
                if case == 1:  # ancestors of this frame are already drawn (hierarchy order)
                    hist = _history(cfg, dyn)
                mean, cov = u.regs[case].predict(hist[:, u.inputs[case]])
                draw = _draw(mean, cov, z[:, offs[k + 1]:offs[k + 2]], sv)
                cfg[:, 0, u.outputs] = draw if case == 1 else cfg[:, 1, u.outputs] + draw
            now = cfg[:, 0]
            if t == 0:
                q_root = quat_mul(quat_from_yaw(yaw), expmap_to_quat(now[:, 4:7]))
                tr = np.stack([ground[:, 0], now[:, 3], ground[:, 1]], axis=-1)
            else:
                yaw, ground, q_root, tr = ft.integrate_root(now[:, :ft.ROOT_DIMS], yaw, ground,
                                                            fps)
            d, new_pos = ft.dynamic_step(skel, now, pos, fps)
            dyn[:, 0] = 0.0 if t == 0 else d
            pos = new_pos
            r, _ = ft.config_to_pose(now, j)
            r[:, 0] = q_root
            trans[:, t], rots[:, t] = tr, r
        return trans, rots

    def to_motions(self, roots: np.ndarray, rotations: np.ndarray,
                   prefix: str = "lau") -> list[Motion]:
        """Wrap ``sample`` results (V, F, 3), (V, F, J, 4) into Motions."""
        return [Motion(self.skeleton, self.fps, roots[v], rotations[v], name=f"{prefix}_{v:03d}")
                for v in range(len(roots))]


def _history(cfg: np.ndarray, dyn: np.ndarray) -> np.ndarray:
    """The stacked vector (N, 3 Ds) of ``features.stack_history`` from the newest-first state."""
    return np.concatenate([cfg[:, 0], dyn[:, 0], cfg[:, 1], dyn[:, 1], cfg[:, 2], dyn[:, 2]],
                          axis=-1)


def _draw(mean: np.ndarray, cov: np.ndarray, z: np.ndarray, scale: float) -> np.ndarray:
    """mean (N, P) + scale * cov^(1/2) z (N, P) with cov (N, P, P) positive definite."""
    return mean + scale * np.einsum("npk,nk->np", np.linalg.cholesky(cov), z)
