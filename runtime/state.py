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
    """N agents, any frame indices: one row per agent in every field. The phase fields are
    zero-sized for the paper's model, which has no phase; ``take``, ``put`` and ``arrays`` go
    over the fields (``dataclasses.fields``), so a new field is declared here only."""

    #: the stacked history of the next frame t: for the paper's model (N, 3 Ds) =
    #: [S(t), S(t-1), S(t-2)] of ``features.stack_history`` (S = [config, dynamic]), for a
    #: phase model (N, 2 Ds) = [S(t), S(t-1)] of ``phase_state.py``
    hist: np.ndarray
    #: heading-frame joint positions (N, J, 3) of the newest frame
    pos: np.ndarray
    #: heading (N,), radians
    yaw: np.ndarray
    #: ground position (N, 2) = (x, z)
    ground: np.ndarray
    #: random keys (N,) uint64 (``random.agent_keys``)
    keys: np.ndarray
    #: covariance scale (N,)
    variation: np.ndarray
    #: next frame index (N,)
    t: np.ndarray
    #: a phase model's phase, log rate and the agent's mean log rate (N,)
    phase: np.ndarray
    log_rate: np.ndarray
    rate_mean: np.ndarray
    #: a phase model's low-passed innovations (N, Dc)
    noise: np.ndarray
    #: a phase model's guard counts (N,)
    guard: np.ndarray
    #: a repeated one-shot action's transition offset (N, Dc) and progress (N,)
    carry: np.ndarray
    blend: np.ndarray
    #: a repeated one-shot action's own turn (N,), radians: the sum of the heading changes its
    #: configs integrated (``stepper.root_pose``; steering's are not counted)
    turn: np.ndarray
    #: a phase model's pace on command (``gait.py``): the log-rate shift of the clock and the
    #: stride scale (N,) (0 and 1: the agent's own pace), and the commanded speed (N,) as
    #: low-passed by ``follow.py`` (NaN: not yet told one)
    shift: np.ndarray
    amp: np.ndarray
    pace: np.ndarray
    #: a follower's integral of its along-track lag (N,) (m/s, ``follow.py``)
    catch: np.ndarray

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
        m = n if model.phase is not None else 0  # rows of the phase fields
        return cls(
            hist=hist, pos=np.zeros((n, model.n_joints, 3)),
            yaw=np.broadcast_to(np.asarray(yaw, float), (n,)).copy(),
            ground=np.zeros((n, 2)) if ground is None else
            np.broadcast_to(np.asarray(ground, float), (n, 2)).copy(),
            keys=np.asarray(keys, dtype=np.uint64).copy(),
            variation=np.broadcast_to(np.asarray(variation, float), (n,)).copy(),
            t=np.zeros(n, dtype=np.int64), phase=np.zeros(m), log_rate=np.zeros(m),
            rate_mean=np.zeros(m), noise=np.zeros((m, dc if m else 0)),
            guard=np.zeros(m, dtype=np.int64), carry=np.zeros((m, dc if m else 0)),
            blend=np.ones(m), turn=np.zeros(m), shift=np.zeros(m), amp=np.ones(m),
            pace=np.full(m, np.nan), catch=np.zeros(m))

    def rows(self, lo: int, hi: int) -> State:
        """Rows [lo, hi) as views (``advance`` on them updates this state)."""
        return self.take(slice(lo, hi))

    def take(self, idx: slice | np.ndarray) -> State:
        """Rows ``idx``: views for a slice, copies for an index array. A paper model's
        zero-sized phase fields stay as they are."""
        n = len(self.keys)
        return type(self)(*(a[idx] if len(a) == n and n else a for a in self.arrays()))

    def put(self, idx: slice | np.ndarray, other: State, n: int | None = None) -> None:
        """Write the first ``n`` rows of ``other`` (all by default) into rows ``idx``."""
        for a, b in zip(self.arrays(), other.arrays(), strict=True):
            if len(a) == len(self.keys) and len(b):
                a[idx] = b[:n]

    def arrays(self) -> tuple[np.ndarray, ...]:
        """Every field, in declaration order."""
        return tuple(getattr(self, name) for name in _FIELDS)


#: State's field names in declaration order, read once (``dataclasses.fields`` on every call
#: was a tenth of a lone variant's Python time per frame)
_FIELDS = tuple(f.name for f in fields(State))
