"""The plan: everything query-independent of a model, and the prediction of one frame.

``Plan.build`` packs the units of every case of equation (2) into stages of buckets
(``buckets.py``) and precomputes the first-frame (or phase-model start) square root and the
forward-kinematics levels. ``predict_units`` then samples every unit of a case for all agents
into their history in place: per bucket one gather, ``kernels.predict``, the draws of
``random.normals`` for stream ``1 + 5 unit + case`` of every unit at once, and
``kernels.draw``. Forward kinematics for the dynamic feature (``pose``) runs level by level of
the hierarchy (joints of equal depth together).

With the compiled backend (``backend.py``), each bucket's whole step (gather, prediction,
draw, guard, write-back) is one call of the plugin's compiled kernel instead
(``varimo.fast``); ``Plan.for_model`` keeps the plans a model is sampled with, so a model's
plan is built once.

The draws are those of the reference sampler (``tests/runtime/reference_sampler.py``) for the
same keys, so a plan gives its frames to rounding (``tests/runtime/test_batched.py``).

Letters: N agents, J joints, Dc config entries, P outputs, K first-frame entries.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from . import backend as bk
from . import features as ft
from . import gait, phase_state
from .buckets import Bucket, stages
from .cycle import PHASE_INPUTS, profile_factor
from .footlock import FootLock
from .kernels import draw, guard, predict, sym_sqrt
from .model_data import ModelData
from .random import normals
from .rotations import quat_to_matrix
from .rows import BLOCK, CHUNK, COMPILED_THREAD_ROWS, THREAD_ROWS, map_rows
from .state import State

__all__ = ["Plan"]


@dataclass(frozen=True)
class Plan:
    """Everything query-independent of a model, built once (``Plan.build``): per case its
    stages of buckets, the first-frame distribution's square root, forward-kinematics levels
    over ``fk_joints``: the joints whose dynamic feature some predictor reads, the feet (for
    steering) and their ancestors. The others' positions are never used, so FK skips them
    (on the CMU skeleton the fingers and eyes: 21 of 43 joints)."""

    model: ModelData
    stages: dict[int, list[list[Bucket]]]
    first_root: np.ndarray
    levels: tuple[tuple[np.ndarray, np.ndarray], ...]
    offsets: np.ndarray
    fk_joints: np.ndarray
    threads: int = 1
    #: ``"numpy"`` or ``"compiled"`` (``backend.resolve``)
    backend: str = "numpy"
    #: with the compiled backend, per case its stages of compiled buckets (``stages``'s shape)
    compiled: dict[int, list[list[Callable[..., None]]]] | None = None
    #: with the compiled backend, the rest of the frame (``varimo.fast.CompiledFrame``: clock,
    #: config, pose, root), which ``stepper.py`` and ``pose`` hand the work to
    frame: Any = None

    @classmethod
    def build(cls, model: ModelData, threads: int = 1, backend: str | None = "auto") -> Plan:
        """Precompute ``model``'s buckets; ``threads`` > 1 steps large crowds in that many
        threads (see ``map_rows``); ``backend`` is one of ``backend.BACKENDS`` (``"auto"``:
        the compiled one when Numba is installed)."""
        if not (isinstance(threads, (int, np.integer)) and threads >= 1):
            raise ValueError(f"threads must be a positive integer; got {threads!r}")
        backend = bk.resolve(backend)
        if model.phase is not None:
            root = phase_state.sqrt_start(model.phase)
        else:
            k = model.first_index.size
            root = sym_sqrt(model.first_cov) if k else np.zeros((0, 0))
        parents = model.skeleton.parents
        depth = np.zeros(model.n_joints, dtype=np.int64)
        for j in range(1, model.n_joints):
            depth[j] = depth[parents[j]] + 1
        need = np.zeros(model.n_joints, dtype=bool)
        need[list(model.feet)] = True
        dc, ds, j = model.config_mean.size, ft.state_size(model.n_joints), model.n_joints
        for u in model.units if model.phase is None else ():  # phase models read no FK
            for idx in u.inputs.values():
                e = idx % ds - dc  # offset into the dynamic part of its lag's block
                need[e[(e >= 0) & (e < 3 * j)] // 3] = True
        for k in range(j - 1, 0, -1):  # parents come before children
            if need[k]:
                need[parents[k]] = True
        need[0] = True
        levels = tuple((np.nonzero((depth == d) & need)[0], parents[(depth == d) & need])
                       for d in range(1, int(depth.max()) + 1) if np.any((depth == d) & need))
        cases = ft.CASES if model.phase is None else (phase_state.PHASE_CASE,)
        st = {c: stages(model, c) for c in cases}
        compiled = frame = None
        offsets = np.asarray(model.skeleton.offsets, dtype=float)
        if backend == "compiled":
            fast = bk.compiled_module()
            compiled = {c: [[fast.prepare(b) for b in stage] for stage in v]
                        for c, v in st.items()}
            frame = fast.prepare_frame(model, levels, offsets, root)
        return cls(model, st, root, levels, offsets, np.nonzero(need)[0], int(threads), backend,
                   compiled, frame)

    @classmethod
    def for_model(cls, model: ModelData, threads: int = 1, backend: str | None = "auto"
                  ) -> Plan:
        """``build``, once per model and (threads, backend): kept in ``model.plans``."""
        key = (int(threads), bk.resolve(backend))
        plan = model.plans.get(key)
        if plan is None:
            plan = model.plans[key] = cls.build(model, threads, key[1])
        return plan

    @cached_property
    def stand(self) -> np.ndarray:
        """A cyclic phase model's standing config (Dc,) (``gait.stand_config``), which a
        commanded stride scales the mean action about."""
        return gait.stand_config(self.model)

    @cached_property
    def footlock(self) -> FootLock:
        """The model's foot lock on this plan's backend (``footlock.FootLock.build``), built
        once: its stance reaches take a pass of forward kinematics over the mean action."""
        return FootLock.build(self.model, self.backend)

    @cached_property
    def planted(self) -> Any:
        """With the compiled backend, a planted phase model's steady frames in one call
        (``varimo.fast.PlantedRun``, which ``fused.py`` drives); else None."""
        return None if self.frame is None else bk.compiled_module().prepare_planted(self)

    @cached_property
    def stride_weight(self) -> np.ndarray:
        """Per config entry (Dc,), how much of its residual a commanded stride scales
        (``gait.stride_weight``)."""
        return gait.stride_weight(self.model)

    @property
    def chunk(self) -> int:
        """Rows the agents are padded to a multiple of: ``CHUNK`` for NumPy's fixed-shape
        products, 1 for the compiled kernels, whose per-agent sums need no padding."""
        return CHUNK if self.compiled is None else 1

    @property
    def start_root(self) -> np.ndarray:
        """A phase model's start covariance square root (``phase_state.sqrt_start``)."""
        return self.first_root

    @property
    def steady_case(self) -> int:
        """The case of every frame after the first few (4, or a phase model's 0)."""
        return 4 if self.model.phase is None else phase_state.PHASE_CASE

    def configs(self, s: State) -> np.ndarray:
        """The newest config (N, Dc) of agents ``s``: the history's head for the paper's model,
        the mean at the phase plus the residual for a phase model."""
        if self.model.phase is not None:
            return phase_state.config(self, s)
        return s.hist[:, :self.model.config_mean.size]

    def frame_cases(self, t: np.ndarray) -> np.ndarray:
        """The case each agent at frame index ``t`` (N,) is in."""
        if self.model.phase is not None:
            return self.model.phase.frame_cases(t)
        return np.minimum(np.asarray(t) + 1, 4)

    def flops_per_agent(self, case: int | None = None) -> int:
        """Predictor flops of one agent-frame in ``case`` (default the steady one)."""
        case = self.steady_case if case is None else case
        return sum(b.flops(1) for st in self.stages[case] for b in st)

    def pose(self, config: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local rotations (N, J, 4) of configs (N, Dc) (``features.config_to_pose``: the
        root's entry is its tilt) and ``features.heading_positions`` (N, J, 3) at
        ``fk_joints`` (0 elsewhere), with FK one hierarchy level at a time (agent by agent,
        parents first, with the compiled backend)."""
        if self.frame is not None:
            return self.frame.pose(config)
        q, h = ft.config_to_pose(config, self.model.n_joints, self.model.reference)
        n, j = q.shape[:2]
        local = np.zeros((n, j, 3, 3))
        local[:, self.fk_joints] = quat_to_matrix(q[:, self.fk_joints])
        world = np.empty_like(local)
        pos = np.zeros((n, j, 3))
        world[:, 0] = local[:, 0]
        pos[:, 0, 1] = h
        for js, ps in self.levels:
            wp = world[:, ps]
            world[:, js] = wp @ local[:, js]
            pos[:, js] = pos[:, ps] + (wp @ self.offsets[js][..., None])[..., 0]
        return q, pos

    def heading_positions(self, config: np.ndarray) -> np.ndarray:
        """``features.heading_positions`` (N, J, 3) at ``fk_joints`` (0 elsewhere)."""
        return self.pose(config)[1]

    def map_rows(self, n: int, work: Callable[[int, int], None]) -> None:
        """``rows.map_rows`` in this plan's ``threads``."""
        map_rows(n, work, self.threads, self.chunk, self.thread_rows)

    @property
    def thread_rows(self) -> int:
        """The fewest rows per thread for this plan's backend (``rows``)."""
        return COMPILED_THREAD_ROWS if self.backend == "compiled" else THREAD_ROWS

    def predict_units(self, case: int, hist: np.ndarray, keys: np.ndarray, frame: np.ndarray,
                      variation: np.ndarray, noise: np.ndarray | None = None,
                      hits: np.ndarray | None = None) -> None:
        """Sample every unit of ``case`` into ``hist[:, :Dc]`` (the newest config) in place.

        The agent count N must be a multiple of ``CHUNK``. Agents go through in blocks of at
        most ``BLOCK`` rows, bounding the temporaries whatever N (threads split the rows one
        level up, in ``map_rows``). Phase models also pass ``noise`` (N, Dc), the state of each
        output's low-passed innovations (updated in place, ``phase_state.py``), and ``hits``
        (N,), counting the units the guard clamped.
        """
        n = hist.shape[0]
        if self.compiled is not None:
            # one signature for every call: contiguous int64 frames, uint64 keys (a crowd's
            # are already: broadcasting them anyway cost a lone variant 3 % of its time)
            if not (isinstance(frame, np.ndarray) and frame.shape == (n,)
                    and frame.dtype == np.int64 and frame.flags.c_contiguous):
                frame = np.ascontiguousarray(np.broadcast_to(frame, (n,)), dtype=np.int64)
            for cstage in self.compiled[case]:
                for kernel in cstage:
                    kernel(hist, keys, frame, variation, noise, hits)
            return
        frame = np.broadcast_to(np.asarray(frame), (n,))
        for stage in self.stages[case]:
            for b in stage:
                for a in range(0, n, BLOCK):
                    self._predict_rows(b, hist, keys, frame, variation, a, min(n, a + BLOCK),
                                       noise, hits)

    @staticmethod
    def _predict_rows(b: Bucket, hist: np.ndarray, keys: np.ndarray, frame: np.ndarray,
                      variation: np.ndarray, lo: int, hi: int, noise: np.ndarray | None = None,
                      hits: np.ndarray | None = None) -> None:
        nc = (hi - lo) // CHUNK
        x = np.ascontiguousarray(hist[lo:hi, b.idx].transpose(1, 0, 2)).reshape(
            b.idx.shape[0], nc, CHUNK, -1)
        mean, cov = predict(b, x)
        prev = None
        if b.base >= 0:  # a phase model predicts the change of the previous residual
            prev = hist[lo:hi, b.base + b.outputs].reshape(nc, CHUNK, *b.outputs.shape
                                                           ).transpose(2, 0, 1, 3)
            mean += b.keep * prev
        z = normals(keys[lo:hi], frame[lo:hi], b.outputs.shape[1], stream=b.streams)
        scale = None
        if b.rho is not None and noise is not None:
            # low-passed innovations (phase_state.py): z <- rho z + (1 - rho) n
            z = b.rho * noise[lo:hi, b.outputs] + (1.0 - b.rho) * z
            noise[lo:hi, b.outputs] = z
            # a draw never more uncertain than the unit ever is on the takes (phase_state.py)
            tr = np.trace(cov, axis1=-2, axis2=-1)
            scale = b.scale[:, None, None] * np.sqrt(np.minimum(1.0, b.cov_cap[:, None, None]
                                                               / np.maximum(tr, 1e-300)))[
                ..., None]
            if b.profile is not None:  # the spread along the action (cycle.profile_factor)
                ph = hist[lo:hi, b.base - PHASE_INPUTS:b.base - PHASE_INPUTS + 2]
                f = profile_factor(b.kind, b.profile, ph[:, 0], ph[:, 1])  # (N, U)
                scale = scale * f.T.reshape(-1, nc, CHUNK, 1)
        z = z.reshape(nc, CHUNK, *z.shape[1:]).transpose(2, 0, 1, 3)
        y = draw(mean, cov, z, variation[lo:hi].reshape(nc, CHUNK), scale)  # (U, nc, C, P)
        if b.limit is not None:
            y = guard(b, y, None if hits is None else hits[lo:hi].reshape(nc, CHUNK), prev)
        hist[lo:hi, b.outputs] = y.transpose(1, 2, 0, 3).reshape(hi - lo, *b.outputs.shape)

    def first_frame(self, hist: np.ndarray, keys: np.ndarray, variation: np.ndarray) -> None:
        m = self.model
        k = m.first_index.size
        if k:
            z = normals(keys, 0, k, stream=0)
            if self.compiled is None:
                zr = (z.reshape(-1, CHUNK, k) @ self.first_root.T).reshape(-1, k)
            else:  # unpadded rows: einsum's per-row sums do not depend on the batch either
                zr = np.einsum("nk,jk->nj", z, self.first_root)
            hist[:, m.first_index] = m.first_mean + np.sqrt(variation)[:, None] * zr
        self.predict_units(1, hist, keys, np.zeros(len(keys), dtype=np.int64), variation)

