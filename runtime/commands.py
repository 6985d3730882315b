"""What a crowd's caller tells its agents between steps: steer them, or have them follow.

``Commands`` is the part of ``crowd.Crowd`` that sets per-agent targets (``steering.Targets``)
and nothing else: steering bends an agent's sampled turn towards a heading or a point
(``steering.py``); following hands its position to the caller, a crowd simulator
(``follow.py``). Every value is checked before any target changes, so a bad call changes
nothing.

Letters: N agents, k agents addressed by a call.
"""

from __future__ import annotations

import numpy as np

from . import steering
from .gait import Gait
from .inputs import broadcast, real

__all__ = ["Commands"]


def _ground(name: str, value, k: int) -> np.ndarray:
    """(k, 2) ground (x, z) points from (k, 2), (k, 3) or, for k = 1, (2,) / (3,)."""
    p = real(name, value)
    p = p[None] if p.ndim == 1 else p
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"{name} must be (k, 2) ground (x, z) or (k, 3); got {p.shape}")
    p = p if p.shape[1] == 2 else p[:, [0, 2]]
    return broadcast(name, p, (k, 2))


class Commands:
    """Steering and following, for ``crowd.Crowd`` (which owns ``_targets``, ``_state``,
    ``model`` and ``slots``)."""

    _gait: Gait | None = None

    def steer_heading(self, yaw: np.ndarray | float, ids: np.ndarray | None = None,
                      max_rate: float | None = None, gain: float | None = None) -> None:
        """Turn agents ``ids`` (default all) towards heading ``yaw`` (radians) from now on."""
        self._steer(steering.HEADING, ids, max_rate, gain, yaw=yaw)

    def steer_to(self, points: np.ndarray, ids: np.ndarray | None = None,
                 max_rate: float | None = None, gain: float | None = None) -> None:
        """Turn agents ``ids`` (default all) towards ground points (k, 2) = (x, z) (or (k, 3))."""
        p = real("points", points)
        p = p[None] if p.ndim == 1 else p
        if p.ndim != 2 or p.shape[1] not in (2, 3):
            raise ValueError(f"points must be (k, 2) or (k, 3); got {p.shape}")
        self._steer(steering.POINT, ids, max_rate, gain, point=p if p.shape[1] == 2 else
                    p[:, [0, 2]])

    def steer_off(self, ids: np.ndarray | None = None) -> None:
        """Let agents ``ids`` (default all) walk where the model takes them, at their own
        pace."""
        self._steer(steering.NONE, ids, None, None)

    def follow(self, positions: np.ndarray, velocities: np.ndarray | None = None,
               ids: np.ndarray | None = None) -> None:
        """Tell agents ``ids`` (default all, in the order of ``ids``) where the next
        ``step`` is to show them: ground ``positions`` (k, 2) = (x, z) metres (or (k, 3)) and,
        when the caller has them, ground ``velocities`` (k, 2) m/s (else the change since the
        previous call, one frame ago; 0 on an agent's first call). Call it before every step
        (``follow.py``: the root tracks the point, the gait follows the speed, a standing agent
        stands, a jump over ``follow.TELEPORT_M`` re-places the agent). Needs a cyclic phase
        model (a walk or a run)."""
        if self._gait is None:
            self._gait = Gait.for_model(self.model)  # raises for other models
            _ = self.plan.stand, self.plan.stride_weight  # built here, not in a worker thread
        rows = self.slots(ids)
        p = _ground("positions", positions, len(rows))
        t = self._targets
        if velocities is None:
            was = (t.mode[rows] == steering.FOLLOW)[:, None]
            v = np.where(was, (p - t.point[rows]) * self.model.fps, 0.0)
        else:
            v = _ground("velocities", velocities, len(rows))
        t.mode[rows] = steering.FOLLOW
        t.point[rows] = p
        t.velocity[rows] = v

    def _steer(self, mode: int, ids, max_rate, gain, yaw=None, point=None) -> None:
        rows = self.slots(ids)
        t = self._targets
        y = None if yaw is None else broadcast("yaw", real("yaw", yaw), rows.shape)
        pt = None if point is None else broadcast("points", point, (len(rows), 2))
        limits = {name: broadcast(name, real(name, v, 0.0), rows.shape) for name, v in
                  (("max_rate", max_rate), ("gain", gain)) if v is not None}
        was = rows[t.mode[rows] == steering.FOLLOW]
        if was.size and self.model.phase is not None:  # back to the agent's own pace
            s = self._state
            s.shift[was], s.amp[was], s.pace[was], s.catch[was] = 0.0, 1.0, np.nan, 0.0
        t.mode[rows] = mode
        if y is not None:
            t.yaw[rows] = y
        if pt is not None:
            t.point[rows] = pt
        for name, v in limits.items():
            getattr(t, name)[rows] = v
