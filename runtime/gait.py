"""A walk's pace on command: cadence and stride from a speed, and the pose a walk stops in.

A cyclic phase model walks at its takes' pace: the mean action's root velocity is stored per
radian of phase, so a faster clock carries the root faster with the same stride. People who
walk faster lengthen their stride *and* quicken their cadence, in a fixed proportion:
cadence grows as speed to the power ``CADENCE_EXPONENT`` (``benchmarks/bench_follow.py``
measures it on the shared CMU walks), stride as the rest. ``Gait.controls`` turns a commanded
speed into the two knobs of ``phase_state``:

- ``shift`` (log): added to the agent's sampled log rate where the clock advances (not in the
  units' phase inputs, which keep the takes' range: a GP asked about a pace no take shows
  guesses);
- ``amp``: the stride, a scale of the mean action about the standing pose,
  ``stand + amp (mean(phi) - stand)`` (the root's rates with it). 1 is the takes' walk, 0 the
  standing pose itself: a walk told to stop shortens its steps and stands, a standing agent
  told to go starts with short steps.

Each agent keeps its own natural pace (its sampled rate about the takes' mean), so agents told
the same speed walk it with their own cadence. Below ``walk_speed`` the stride fades to 0 at
``stand_speed`` while the cadence stays at the slowest walk's.

The standing pose (``stand_config``): the mean action averaged over the cycle (arms, spine,
head and the pelvis's tilt at their mean), the root raised until the legs stand nearly straight
(``STRAIGHT``) and each ankle put under its hip by two-bone IK (``postprocess.solve_legs``).
The legs' own mean over the cycle stands with bent knees, and no phase of a walk has both
legs straight under the body.

Letters: N agents, Dc config entries, G legs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import cycle as cy
from .features import config_to_pose
from .kinematics import forward_kinematics
from .model_data import ModelData
from .postprocess import legs_of, solve_legs
from .recentre import relative
from .rotations import quat_to_expmap

__all__ = ["CADENCE_EXPONENT", "RATE_MARGIN", "STRAIGHT", "Gait", "stand_config", "stride_weight"]

#: cadence ~ speed ** CADENCE_EXPONENT across walks (stride ~ speed ** (1 - it))
CADENCE_EXPONENT = 0.59
#: how far (log) beyond the takes' range of rates a commanded cadence may go: a walk's takes
#: span a narrow range of paces, people walk at 0.6 m/s and at 1.6
RATE_MARGIN = 0.4
#: a standing leg's hip-to-ankle distance, as a share of the leg's length (about 20 degrees
#: of knee flexion)
STRAIGHT = 0.985


def stand_config(model: ModelData) -> np.ndarray:
    """The standing config (Dc,) of a cyclic phase model (module docstring)."""
    spec = model.phase
    if spec is None or spec.cycle.kind != cy.CYCLIC:
        raise ValueError("a standing pose needs a cyclic phase model (a walk or a run)")
    skel = model.skeleton
    stand = spec.cycle.coef[0].copy()  # the constant term: the mean over the cycle
    stand[cy.RATE_ENTRIES] = 0.0
    legs = legs_of(skel, model.feet, model.foot_rest_height)
    if legs:
        q, h = config_to_pose(stand, model.n_joints, model.reference)
        off = np.asarray(skel.offsets, dtype=float)
        hips = [g.hip for g in legs]
        length = np.array([np.linalg.norm(off[g.knee]) + np.linalg.norm(off[g.ankle])
                           for g in legs])
        rest = np.array([g.rest_height for g in legs])
        pos, _ = forward_kinematics(skel, q, np.array([0.0, h, 0.0]))
        # raise the root until the hips stand STRAIGHT leg lengths above the ankles' rest
        h = float(h + np.mean(STRAIGHT * length + rest - pos[hips, 1]))
        pos, wr = forward_kinematics(skel, q, np.array([0.0, h, 0.0]))
        target = np.stack([pos[hips, 0], rest, pos[hips, 2]], axis=-1)  # under the hips
        solve_legs(skel, legs, pos, wr, q, target, soft=0.0)  # a pose, not a reach
        local = relative(q, model.reference)
        for j in {j for g in legs for j in (g.hip, g.knee, g.ankle)}:
            c = 7 + 3 * (j - 1)
            stand[c:c + 3] = quat_to_expmap(local[j])
        stand[3] = h
    return np.where(model.modelled, stand, model.config_mean)


def stride_weight(model: ModelData) -> np.ndarray:
    """Per config entry (Dc,): 1 where a commanded stride scales the residual with the mean
    action (the root's rates and height, the legs' joints: a standing agent neither drifts,
    nor steps on the spot, nor rises off its feet), 0 where it keeps it (the pelvis's tilt,
    the spine, arms and head: a standing agent keeps its own posture)."""
    w = np.zeros(model.config_mean.size)
    w[cy.RATE_ENTRIES] = 1.0
    w[3] = 1.0  # the root's height (features.ROOT_OUTPUTS)
    parents = model.skeleton.parents
    hips = {g.hip for g in legs_of(model.skeleton, model.feet, model.foot_rest_height)}
    for j in range(1, model.n_joints):
        p = j
        while p > 0 and p not in hips:
            p = int(parents[p])
        if p in hips:
            w[7 + 3 * (j - 1):10 + 3 * (j - 1)] = 1.0
    return w


@dataclass(frozen=True)
class Gait:
    """How a cyclic phase model's pace follows a commanded speed (``for_model``): ``speed``
    (m/s) at the takes' mean rate ``exp(log_rate_mean)``, the range of log rates the takes
    show (``log_rate_min``, ``log_rate_max``), ``heading`` (radians), the direction the mean
    action walks in off the root's heading, ``turn`` its net yaw rate per radian of phase,
    ``exponent`` of the cadence-speed relation, the speeds (m/s) below which the stride fades
    (``walk_speed``) and at which it is gone (``stand_speed``), and the largest stride scale
    ``max_amp``. The standing pose is the plan's (``Plan.stand``, built once per model)."""

    speed: float
    log_rate_mean: float
    log_rate_min: float
    log_rate_max: float
    heading: float
    turn: float
    exponent: float = CADENCE_EXPONENT
    walk_speed: float = 0.5
    stand_speed: float = 0.1
    max_amp: float = 1.3

    @classmethod
    def for_model(cls, model: ModelData, **kw) -> Gait:
        spec = model.phase
        if spec is None or spec.cycle.kind != cy.CYCLIC:
            raise ValueError("following a commanded speed needs a cyclic phase model (a walk "
                             "or a run trained with --dynamics phase); this model is "
                             f"{'the paper model' if spec is None else 'a one-shot action'}")
        clock = spec.clock
        vx, vz, turn = (float(v) for v in spec.cycle.coef[0, :3])
        return cls(float(np.hypot(vx, vz) * np.exp(clock.log_rate_mean)), clock.log_rate_mean,
                   clock.log_rate_min, clock.log_rate_max, float(np.arctan2(vx, vz)), turn,
                   **kw)

    def controls(self, pace: np.ndarray, rate_mean: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
        """Log-rate ``shift`` (N,) and stride ``amp`` (N,) for agents told to walk at ``pace``
        (N,) m/s whose own mean log rates are ``rate_mean`` (N,). The cadence stays within
        ``RATE_MARGIN`` of the takes' range of rates (a model whose mean cycle is slow, such
        as one trained on takes that stand half the time, would otherwise be told to step
        three times as fast as any take); the stride makes up the rest of the speed (up to
        ``max_amp``)."""
        own = self.speed * np.exp(rate_mean - self.log_rate_mean)  # each agent's natural pace
        ratio = np.maximum(pace, self.walk_speed) / own
        shift = np.clip(self.exponent * np.log(ratio),
                        self.log_rate_min - RATE_MARGIN - rate_mean,
                        self.log_rate_max + RATE_MARGIN - rate_mean)
        b = np.clip((pace - self.stand_speed) / (self.walk_speed - self.stand_speed), 0.0, 1.0)
        fade = b * b * (3.0 - 2.0 * b)
        amp = np.minimum(fade * ratio / np.exp(shift), self.max_amp)
        return shift, amp
