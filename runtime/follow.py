"""Follow mode: agents whose positions a crowd simulator decides (NumPy only).

Each frame the caller tells an agent where it is to be (``Crowd.follow``: a ground point and,
when it has one, a velocity). Two things follow from that command, both elementwise over
agents, so an agent's frames do not depend on the crowd it is stepped in:

- the wanted velocity (``wanted``): the commanded one plus the way back to the commanded
  point over ``CATCH_S``, so an agent that lags walks faster and one off to the side turns
  back (a path follower's feedback);
- the gait (``gait_controls``, before the model samples the frame): the wanted speed,
  low-passed over ``PACE_S`` (a pace does not change within a step), sets the clock's rate
  shift and the stride (``gait.Gait.controls``): cadence and stride lengthen together as the
  walks in the takes do, a slow command shortens the steps, a standing one stands;
- the root (``track``, after the stance foot has moved it, ``footlock.root_from_feet``): the
  legs carry it, turned towards the wanted heading about its stance foot with the steering's
  limited rate (``steering.turn``) while the command moves faster than ``FACE_SPEED``; a
  weak pull (time constant ``TRACK_S``) takes up what the gait cannot (a speed beyond the
  stride's range). Moving the root other than with its stance foot drags the planted feet
  (the foot lock holds them while the pull is slow), which is why the legs do the tracking.
  A command more than ``TELEPORT_M`` from the root re-places the agent there at once (its
  foot locks released, ``footlock.LockState.release``): a simulator's teleport is one
  frame's jump, not a glide.

The model's own state is untouched but for the two gait controls, so an agent that stops
following (``steer_off``) walks on at its own pace.

Letters: N agents, J joints.
"""

from __future__ import annotations

import numpy as np

from . import phase_state, steering
from .gait import Gait
from .model_data import ModelData
from .plan import Plan
from .state import State

__all__ = ["CATCH_S", "FACE_SPEED", "INTEGRAL_S", "LATERAL_S", "MAX_SIDE", "MAX_TURN", "PACE_S",
           "TELEPORT_M", "TRACK_S", "TURN_CATCH_S", "TURN_GAIN", "gait_controls",
           "own_turn_off", "sway", "track", "wanted_heading", "wanted_speed"]

#: time constant (s) of the commanded speed's low-pass, which sets the gait
PACE_S = 0.15
#: times (s) over which the gait (along the commanded velocity) and the heading (across it)
#: make up a distance to the commanded point
CATCH_S, TURN_CATCH_S = 0.2, 0.8
#: the along-track lag's integral time (s), as a multiple of ``CATCH_S``
INTEGRAL_S = 10.0
#: time constants (s) of the weak pull of the root towards the commanded point, along the
#: commanded velocity and across it (the legs' feedback is slow across: a heading change
#: moves an agent sideways only as fast as it walks)
TRACK_S, LATERAL_S = 1.0, 0.6
#: below this commanded speed (m/s) the heading is left as it is (a standing agent's velocity
#: has no direction worth turning to)
FACE_SPEED = 0.2
#: the largest turn (radians) off the commanded heading that a distance across it asks for
MAX_SIDE = 0.5
#: turn-rate limit (rad/s) and gain (1/s) towards the commanded heading: a simulated pedestrian
#: turns faster than the steering's default point-seeking
MAX_TURN, TURN_GAIN = 4.0, 8.0
#: how much of the sampled root's sideways step replaces the stance foot's (``sway``)
SWAY = 0.5
#: a commanded point this far (m) from the root is a teleport
TELEPORT_M = 1.0


def _alpha(tau: float, fps: float) -> float:
    return 1.0 - float(np.exp(-1.0 / (tau * fps)))


def _frame(vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Commanded speeds (N,) and unit directions (N, 2) (0 where a velocity is 0)."""
    speed = np.hypot(vel[:, 0], vel[:, 1])
    return speed, vel / np.maximum(speed, 1e-12)[:, None]


def wanted_speed(targets: steering.Targets, s: State, fps: float) -> np.ndarray:
    """The speed (N,) agents ``s`` should walk at: the commanded one plus the distance to the
    commanded point along the commanded velocity (less a frame of it: the command is for the
    frame about to be sampled), made up over ``CATCH_S``, plus that distance's integral over
    ``CATCH_S`` ``INTEGRAL_S`` (``s.catch``, updated here: the legs' pace is a few per cent
    off the gait's, and a proportional pull alone would leave the agent lagging by as much);
    never below 0 (an agent ahead slows down, it does not turn back). Standing commands
    (slower than ``FACE_SPEED``) have no feedback: a standing agent a few centimetres off
    stands, and its integral is let go."""
    speed, u = _frame(targets.velocity)
    e = ((targets.point - targets.velocity / fps - s.ground) * u).sum(-1)
    moving = (targets.mode == steering.FOLLOW) & (speed > FACE_SPEED)
    s.catch[...] = np.where(moving, s.catch + e / (CATCH_S * INTEGRAL_S * fps),
                            np.where(targets.mode == steering.FOLLOW, 0.0, s.catch))
    w = speed + e / CATCH_S + s.catch
    return np.where(speed > FACE_SPEED, np.maximum(w, 0.0), speed)


def wanted_heading(targets: steering.Targets, ground: np.ndarray) -> np.ndarray:
    """The heading (N,) of the commanded velocity, turned towards the commanded point by the
    distance across it made up over ``TURN_CATCH_S`` (at most ``MAX_SIDE`` radians: the
    along-track error must not turn an agent round)."""
    speed, u = _frame(targets.velocity)
    e = targets.point - ground
    side = (e[:, 0] * u[:, 1] - e[:, 1] * u[:, 0]) / TURN_CATCH_S  # + towards +x of heading 0
    turn = np.clip(np.arctan2(side, np.maximum(speed, 1e-12)), -MAX_SIDE, MAX_SIDE)
    return np.arctan2(u[:, 0], u[:, 1]) + turn


def gait_controls(plan: Plan, gait: Gait, targets: steering.Targets, s: State) -> None:
    """Set the clock shift and stride of the following agents of ``s`` (rows of ``targets``)
    from their wanted speed, low-passed in ``s.pace``; other rows are left alone."""
    on = targets.mode == steering.FOLLOW
    if not on.any():
        return
    fps = plan.model.fps
    speed = wanted_speed(targets, s, fps)
    a = _alpha(PACE_S, fps)
    pace = np.where(np.isnan(s.pace), speed, s.pace + a * (speed - s.pace))
    shift, amp = gait.controls(pace, phase_state.own_rate(plan, s))
    s.pace[...] = np.where(on, pace, s.pace)
    s.shift[...] = np.where(on, shift, s.shift)
    s.amp[...] = np.where(on, amp, s.amp)


def own_turn_off(gait: Gait, targets: steering.Targets, s: State, fps: float) -> None:
    """Take an agent's own turning out of the heading of the following agents of ``s`` just
    integrated: the residual's yaw rate (``s.hist[:, 2]``, the wander of a heading) and the
    mean action's net turn (``gait.turn``: takes that curve), at the agent's rate and
    stride. Where they go is the simulator's to say; the stride's own sway of the pelvis (the
    mean action's periodic yaw rate) stays."""
    on = targets.mode == steering.FOLLOW
    own = s.amp * (gait.turn * np.exp(s.log_rate + s.shift) + s.hist[:, 2])
    s.yaw[...] = np.where(on, s.yaw - own / fps, s.yaw)


def sway(targets: steering.Targets, yaw: np.ndarray, ground0: np.ndarray,
         sampled: np.ndarray, feet: np.ndarray) -> np.ndarray:
    """The ground points (N, 2) of agents that stood at ``ground0`` and whose step the model
    sampled to ``sampled`` and the stance foot to ``feet`` (``root_from_feet``'s blend, the model's
    root grip in it): following agents keep that step along their heading ``yaw`` and, across it,
    ``SWAY`` of the way from it to the sampled one. The stance foot swings a planted root from side
    to side two to three times as far as the takes' pelvis sways (the generic skeleton's legs are
    not the performers'), which is most of a follower's distance to its command; the sampled root
    velocity is the takes' own sway, but taken whole it moves the root under the locked foot by as
    much, which the lock does not always hold (benchmarks/bench_follow.py)."""
    on = targets.mode == steering.FOLLOW
    side = np.stack([np.cos(yaw), -np.sin(yaw)], axis=-1)  # +x of the heading frame
    across = ((sampled - feet) * side).sum(-1, keepdims=True) * side
    return np.where(on[:, None], feet + SWAY * across, feet)


def track(model: ModelData, gait: Gait, targets: steering.Targets, s: State,
          yaw0: np.ndarray, ground0: np.ndarray) -> np.ndarray:
    """Turn and pull the following agents of ``s`` towards their commands: ``s.yaw`` and
    ``s.ground`` (where their feet put them; heading-frame joint positions ``s.pos``) change in
    place, ``yaw0`` and ``ground0`` (N,), (N, 2) are where they stood a frame before. Returns
    which agents were re-placed (N,) bool. The heading aimed at is the wanted one less
    ``gait.heading``, the direction the walk goes in off the root's heading. An agent that
    stands (stride 0) stays where it stood: the pelvis's sway about its own tilt moves a root
    that follows the stance foot, and a foot locked at the end of the last step, out of reach
    of a hip that moves, would be let go and slide."""
    yaw, ground = s.yaw, s.ground
    on = targets.mode == steering.FOLLOW
    cmd, vel = targets.point, targets.velocity
    far = on & (np.hypot(*(cmd - ground).T) > TELEPORT_M)
    speed, u = _frame(vel)
    moving = on & ~far & (speed > FACE_SPEED)
    turn = steering.Targets(np.where(moving, steering.HEADING, steering.NONE).astype(np.int8),
                            wanted_heading(targets, ground) - gait.heading, cmd,
                            np.full(len(yaw), MAX_TURN), np.full(len(yaw), TURN_GAIN))
    y, g = steering.turn(model, turn, yaw, ground, s.pos)
    e = cmd - g
    along = (e * u).sum(-1, keepdims=True) * u
    pull = np.where(moving[:, None], _alpha(TRACK_S, model.fps) * along
                    + _alpha(LATERAL_S, model.fps) * (e - along), _alpha(TRACK_S, model.fps) * e)
    still = on & ~far & (s.amp == 0.0)
    g = np.where(on[:, None], g + pull, g)
    g = np.where(still[:, None], ground0, g)
    y = np.where(still, yaw0, y)
    s.ground[...] = np.where(far[:, None], cmd, g)
    s.yaw[...] = np.where(far & (speed > FACE_SPEED), np.arctan2(u[:, 0], u[:, 1]) - gait.heading,
                          y)
    return far
