"""``State``: the sampling state of N agents, as arrays with one row per agent.

A ``State`` is what the stepper (``stepper.py``) advances and what a ``Crowd`` keeps between
frames; its rows can be taken, viewed and written back (``take``, ``rows``, ``put``) without
naming its fields, which are listed once, in the class.

Letters: N agents, J joints, Ds state entries, Dc config entries.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from . import features as ft
from .cycle import PHASE_INPUTS
from .model_data import ModelData

__all__ = ["State"]


@dataclass
class State:
    """N agents (any frame indices): ``hist`` the stacked history of the next frame t: for the
    paper's model (N, 3 Ds) = [S(t), S(t-1), S(t-2)] of ``features.stack_history``
    (S = [config, dynamic]), for a phase model (N, 2 Ds) = [S(t), S(t-1)] of
    ``phase_state.py``; heading-frame positions ``pos`` (N, J, 3) of the newest frame; heading
    ``yaw`` (N,); ground (N, 2); ``keys`` (N,); ``variation`` (N,); next frame index ``t``
    (N,); and a phase model's ``phase``, ``log_rate``, ``rate_mean`` (N,), the state of its
    low-passed innovations ``noise`` (N, Dc), guard counts ``guard`` (N,), and a repeated
    one-shot action's transition offset ``carry`` (N, Dc) and progress ``blend`` (N,)
    (zero-sized for the paper's model)."""

    hist: np.ndarray
    pos: np.ndarray
    yaw: np.ndarray
    ground: np.ndarray
    keys: np.ndarray
    variation: np.ndarray
    t: np.ndarray
    phase: np.ndarray
    log_rate: np.ndarray
    rate_mean: np.ndarray
    noise: np.ndarray
    guard: np.ndarray
    carry: np.ndarray
    blend: np.ndarray

    @classmethod
    def start(cls, model: ModelData, keys: np.ndarray, variation: np.ndarray | float = 1.0,
              yaw: np.ndarray | float = 0.0, ground: np.ndarray | None = None) -> State:
        """Agents before their first frame."""
        n = len(keys)
        dc = model.config_mean.size
        if model.phase is None:
            ds = ft.state_size(model.n_joints)
            hist = np.zeros((n, 3 * ds))
            for k in range(3):
                hist[:, k * ds:k * ds + dc] = model.config_mean
        else:
            hist = np.zeros((n, 2 * (2 * dc + PHASE_INPUTS)))
        m = n if model.phase is not None else 0
        return cls(hist, np.zeros((n, model.n_joints, 3)),
                   np.broadcast_to(np.asarray(yaw, float), (n,)).copy(),
                   np.zeros((n, 2)) if ground is None else
                   np.broadcast_to(np.asarray(ground, float), (n, 2)).copy(),
                   np.asarray(keys, dtype=np.uint64).copy(),
                   np.broadcast_to(np.asarray(variation, float), (n,)).copy(),
                   np.zeros(n, dtype=np.int64), np.zeros(m), np.zeros(m), np.zeros(m),
                   np.zeros((m, dc if m else 0)), np.zeros(m, dtype=np.int64),
                   np.zeros((m, dc if m else 0)), np.ones(m))

    def rows(self, lo: int, hi: int) -> State:
        """Rows [lo, hi) as views (``advance`` on them updates this state)."""
        return self.take(slice(lo, hi))

    def take(self, idx) -> State:
        """Rows ``idx``: views for a slice, copies for an index array. A paper model's
        zero-sized phase fields stay as they are."""
        n = len(self.keys)
        return State(*(a[idx] if len(a) == n and n else a for a in self.arrays()))

    def put(self, idx, other: State, n: int | None = None) -> None:
        """Write the first ``n`` rows of ``other`` (all by default) into rows ``idx``."""
        for a, b in zip(self.arrays(), other.arrays(), strict=True):
            if len(a) == len(self.keys) and len(b):
                a[idx] = b[:n]

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(getattr(self, f.name) for f in fields(self))

