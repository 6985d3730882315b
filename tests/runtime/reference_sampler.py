"""The reference sampler: frame-by-frame synthesis of variants (section 6), the test oracle.

The runtime's pipeline (``plan.py``, ``stepper.py``) packs units into buckets and sums in
another order; this module loops over the units and calls each unit's
``SLFMPredictor.predict``, as section 6 reads, and ``tests/runtime/test_batched.py`` checks the
pipeline against it to rounding. Nothing in ``runtime/`` imports it.

Each frame, every unit's SLFM gives the joint predictive distribution of all its DOFs at once
(with their correlations); one draw from it, its covariance scaled by ``variation``, becomes the
unit's config at that frame. Frame t = 1 draws the units without ancestors from the first-frame
distribution, then the others from A_i(t) in hierarchy order; at t >= 2 every unit reads only
earlier frames (equation (2)), so all units of a frame are predicted from one history vector.

``Batch`` holds the state of N agents that are at the same frame index; ``step`` advances it.
The random draws are counter-based (``random.normals``), so an agent's motion depends on its
own key only, never on the batch it is stepped in.

Letters: N agents, V variants, F frames, J joints, P outputs, K first-frame entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varimo.runtime import features as ft
from varimo.runtime import postprocess
from varimo.runtime.clips import Variants
from varimo.runtime.kernels import chol_lower, sym_sqrt
from varimo.runtime.model import Model
from varimo.runtime.random import agent_keys, normals
from varimo.runtime.rotations import expmap_to_quat, quat_from_yaw, quat_mul


@dataclass
class Batch:
    """State of N agents: the last three frames of config (N, 3, Dc) and dynamic (N, 3, Dd)
    (index 0 is the newest), heading-frame positions of the newest frame (N, J, 3), heading
    yaw (N,) and ground position (N, 2), random keys (N,), variation (N,), next frame t."""

    config: np.ndarray
    dynamic: np.ndarray
    pos: np.ndarray
    yaw: np.ndarray
    ground: np.ndarray
    keys: np.ndarray
    variation: np.ndarray
    t: int = 0

    @classmethod
    def start(cls, model: Model, keys: np.ndarray, variation: np.ndarray | float = 1.0,
              yaw: np.ndarray | float = 0.0, ground: np.ndarray | None = None) -> Batch:
        n = len(keys)
        j = model.n_joints
        cfg = np.broadcast_to(model.config_mean, (n, 3, model.config_mean.size)).copy()
        return cls(config=cfg, dynamic=np.zeros((n, 3, 3 * j)), pos=np.zeros((n, j, 3)),
                   yaw=np.broadcast_to(np.asarray(yaw, float), (n,)).copy(),
                   ground=np.zeros((n, 2)) if ground is None else
                   np.broadcast_to(np.asarray(ground, float), (n, 2)).copy(),
                   keys=np.asarray(keys, dtype=np.uint64),
                   variation=np.broadcast_to(np.asarray(variation, float), (n,)).copy())

    def history(self) -> np.ndarray:
        """The stacked vector (N, 3 Ds) of ``features.stack_history`` for frame ``t``."""
        return np.concatenate([self.config[:, 0], self.dynamic[:, 0], self.config[:, 1],
                               self.dynamic[:, 1], self.config[:, 2], self.dynamic[:, 2]],
                              axis=-1)


def _draw(mean: np.ndarray, cov: np.ndarray, z: np.ndarray, variation: np.ndarray) -> np.ndarray:
    """mean (N, P) + sqrt(variation) * L z with L the lower Cholesky factor of cov (N, P, P)."""
    root = chol_lower(cov)
    return mean + np.sqrt(variation)[:, None] * np.einsum("npk,nk->np", root, z)


def _first_frame(model: Model, b: Batch) -> None:
    k = model.first_index.size
    if k:
        root = sym_sqrt(model.first_cov)
        z = normals(b.keys, 0, k, stream=0)
        x = model.first_mean + np.sqrt(b.variation)[:, None] * (z @ root.T)
        b.config[:, 0, model.first_index] = x
    for u in model.units:
        p = u.predictors.get(1)
        if p is None:
            continue
        xq = b.history()[:, u.inputs[1]]
        mean, cov = p.predict(xq)
        z = normals(b.keys, 0, u.outputs.size, stream=1 + 5 * u.unit + 1)
        b.config[:, 0, u.outputs] = _draw(mean, cov, z, b.variation)


def step(model: Model, b: Batch) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample frame ``b.t`` for every agent of the batch and advance it.

    Returns root translations (N, 3), world root rotations (N, 4) and local rotations
    (N, J, 4) (the root's entry is the world root rotation).
    """
    b.config[:, 2], b.config[:, 1] = b.config[:, 1], b.config[:, 0].copy()
    b.dynamic[:, 2], b.dynamic[:, 1] = b.dynamic[:, 1], b.dynamic[:, 0].copy()
    b.config[:, 0] = model.config_mean
    case = ft.case_of_frame(b.t)
    if case == 1:
        _first_frame(model, b)
    else:
        v = b.history()
        for u in model.units:
            mean, cov = u.predictors[case].predict(v[:, u.inputs[case]])
            z = normals(b.keys, b.t, u.outputs.size, stream=1 + 5 * u.unit + case)
            b.config[:, 0, u.outputs] = _draw(mean, cov, z, b.variation)
    cfg = b.config[:, 0]
    if b.t == 0:
        q_root = quat_mul(quat_from_yaw(b.yaw), expmap_to_quat(cfg[:, 4:7]))
        trans = np.stack([b.ground[:, 0], cfg[:, 3], b.ground[:, 1]], axis=-1)
    else:
        b.yaw, b.ground, q_root, trans = ft.integrate_root(cfg[:, :ft.ROOT_DIMS], b.yaw,
                                                           b.ground, model.fps)
    pos = ft.heading_positions(model.skeleton, cfg)
    b.dynamic[:, 0] = 0.0 if b.t == 0 else ((pos - b.pos) * model.fps).reshape(len(pos), -1)
    b.pos = pos
    rots, _ = ft.config_to_pose(cfg, model.n_joints)
    rots[:, 0] = q_root
    b.t += 1
    return trans, q_root, rots


def sample(model: Model, n_variants: int, n_frames: int, seed: int = 0,
           variation: float | np.ndarray = 1.0, yaw: float | np.ndarray = 0.0,
           ground: np.ndarray | None = None, first_agent: int = 0,
           smooth: bool = True, feet: bool = True, anchor: bool = False) -> Variants:
    """Whole clips for ``n_variants`` agents through the batched ``step``.

    Variant v uses the key of agent ``first_agent + v`` of a crowd seeded with ``seed``, so
    ``sample(..., n_variants=1, first_agent=v)`` reproduces variant v alone. ``smooth`` and
    ``feet`` switch the two post-processing steps of section 6 (``postprocess.blend`` and
    ``postprocess.clean_feet``); ``anchor`` also re-integrates the root from the planted feet
    (``postprocess.anchor_root``: less sliding, but slower than the takes, see there).
    """
    n_variants, n_frames = int(n_variants), int(n_frames)
    if n_variants < 1 or n_frames < 1:
        raise ValueError(f"n_variants and n_frames must be >= 1; got {n_variants}, {n_frames}")
    if np.any(np.asarray(variation) < 0):
        raise ValueError(f"variation must be >= 0; got {variation}")
    b = Batch.start(model, agent_keys(seed, n_variants, first_agent), variation, yaw, ground)
    trans = np.empty((n_variants, n_frames, 3))
    rots = np.empty((n_variants, n_frames, model.n_joints, 4))
    for t in range(n_frames):
        trans[:, t], _, rots[:, t] = step(model, b)
    trans, rots = postprocess.finish(model, trans, rots, smooth, feet, anchor)
    return Variants(trans, rots, model)
