"""A plan's frame on the compiled kernels: what ``stepper.py`` and ``Plan.pose`` call.

``prepare_frame`` packs a model's constants (the cycle's coefficients, the clock, the texture,
the FK order) once per plan; ``CompiledFrame`` then steps a phase model's agents in a handful
of calls whatever the batch: the clock (``frame.clock_step``), one per predictor bucket
(``Plan.predict_units``), the config with its velocity (``frame.phase_config``), the pose
(``frame.pose``) and the root (``frame.root``). A one-shot action's end (``phase_state``'s
``_after_the_end``, rare and branchy) and frame 0 (``phase_state.start``) stay NumPy.

Letters: N agents, J joints, Dc config entries.
"""

from __future__ import annotations

import numpy as np

from varimo.runtime import cycle as cy
from varimo.runtime import phase_state as ps
from varimo.runtime.model_data import ModelData

from . import frame as fr

__all__ = ["CompiledFrame", "prepare_frame"]

_NO_TEXTURE = np.zeros(0)


class CompiledFrame:
    """The compiled non-predictor steps of one model's frame (``prepare_frame``)."""

    def __init__(self, model: ModelData, levels: tuple[tuple[np.ndarray, np.ndarray], ...],
                 offsets: np.ndarray) -> None:
        self.model = model
        self.n_joints = model.n_joints
        self.dc = model.config_mean.size
        self.offsets = np.ascontiguousarray(offsets, dtype=np.float64)
        self.order = np.concatenate([js for js, _ in levels] or [np.zeros(0)]).astype(np.int64)
        self.parents = np.concatenate([p for _, p in levels] or [np.zeros(0)]).astype(np.int64)
        spec = model.phase
        if spec is None:
            return
        clock = spec.clock
        self.kind = (fr.CYCLIC if clock.kind == cy.CYCLIC else
                     fr.HOLD if clock.end == "hold" else fr.REPEAT)
        fps = float(model.fps)
        # as Clock.advance computes them, so the OU step has the same constants
        a = float(np.exp(-1.0 / (clock.within_tau_s * fps))) if clock.within_tau_s > 0 else 0.0
        self.clock = (a, float(clock.within_sd * np.sqrt(1.0 - a * a)),
                      float(clock.log_rate_min), float(clock.log_rate_max),
                      float(clock.log_rate_mean), fps)
        self.coef = np.ascontiguousarray(spec.cycle.coef, dtype=np.float64)
        tex = spec.texture
        self.texture = (np.ascontiguousarray(tex, dtype=np.float64)
                        if tex is not None and np.any(tex > 0) else _NO_TEXTURE)
        self.modelled = np.ascontiguousarray(model.modelled, dtype=np.bool_)
        self.config_mean = np.ascontiguousarray(model.config_mean, dtype=np.float64)
        self.ds = 2 * self.dc + cy.PHASE_INPUTS

    def pose(self, config: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``Plan.pose``: local rotations (N, J, 4) and heading positions (N, J, 3)."""
        cfg = np.ascontiguousarray(config, dtype=np.float64)
        n = cfg.shape[0]
        q, pos = np.empty((n, self.n_joints, 4)), np.empty((n, self.n_joints, 3))
        fr.pose(cfg, self.offsets, self.order, self.parents, q, pos)
        return q, pos

    def advance(self, plan, s, case: int) -> tuple[np.ndarray, np.ndarray]:
        """``stepper.advance`` of a phase model's agents ``s`` (a ``State``, in place):
        the new config (N, Dc) and local rotations (N, J, 4)."""
        n, dc, ds = len(s.keys), self.dc, self.ds
        first = case == ps.START_CASE
        if first:
            ps.start(plan, s)
        else:
            before = np.empty(n)
            a, wz, lo, hi, mean, fps = self.clock
            fr.clock_step(s.hist, s.phase, s.log_rate, s.rate_mean, s.variation, s.keys, s.t,
                          before, self.kind, a, wz, lo, hi, mean, fps, dc, ds, ps.STREAM_CLOCK)
            plan.predict_units(ps.PHASE_CASE, s.hist, s.keys, s.t, s.variation, s.noise,
                               s.guard)
            if self.kind != fr.CYCLIC:
                ps._after_the_end(plan, s, before)
        cfg = np.empty((n, dc))
        fr.phase_config(s.hist, s.phase, s.log_rate, s.carry, s.blend, s.keys, s.t,
                        s.variation, self.coef, self.kind, self.texture, self.modelled,
                        self.config_mean, not first, self.clock[5], dc, ds,
                        ps.STREAM_TEXTURE, cfg)
        q = np.empty((n, self.n_joints, 4))
        fr.pose(cfg, self.offsets, self.order, self.parents, q, s.pos)
        s.t += 1
        return cfg, q

    def root(self, s, cfg: np.ndarray, integrate: bool) -> tuple[np.ndarray, np.ndarray]:
        """``stepper.root_pose`` (``integrate``) or ``stepper.place``: world root translations
        (N, 3) and rotations (N, 4); ``s.yaw`` and ``s.ground`` move in place when
        integrating."""
        n = cfg.shape[0]
        trans, q = np.empty((n, 3)), np.empty((n, 4))
        fr.root(np.ascontiguousarray(cfg), s.yaw, s.ground, float(self.model.fps), integrate,
                trans, q)
        return trans, q


def prepare_frame(model: ModelData, levels: tuple[tuple[np.ndarray, np.ndarray], ...],
                  offsets: np.ndarray) -> CompiledFrame:
    """The compiled frame of ``model`` with ``Plan``'s FK ``levels`` and ``offsets`` (J, 3)."""
    return CompiledFrame(model, levels, offsets)
