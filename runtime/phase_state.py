"""Frame-by-frame sampling of a phase model (NumPy only): the runtime half of
``trainer/phase_dataset.py``.

A phase model's agent carries, besides the paper model's state, its phase phi, its log rate
and that rate's own mean, and each output's last innovation. Per frame:

1. the clock advances the phase (``cycle.Clock.advance``) and the phase inputs of the new
   frame are written into the state;
2. every unit's SLFM predicts the change of its residual d(t) - d(t - 1) from
   ``[S(t), S(t - 1)]``,
   ``S = [d (Dc), v (Dc), phase inputs (3)]`` (one stage: no unit reads another's frame t),
   and one draw is taken with low-passed innovations: two poles ``z <- rho z + (1 - rho) n``
   in series (n standard normal, ``rho`` the takes' own lag-one correlation of the one-step
   errors). At 120 Hz the errors of a smooth motion are themselves smooth, and white
   innovations add a jitter the takes do not have. The filter's gain at frequency 0 is 1, so
   what the innovations add up to over many frames, and with it the spread the residual
   wanders to, is that of white ones (innovations of unit variance with the same correlation
   would add up to several times as much). Each output's draw is scaled
   (``scale``, calibrated on the takes by ``trainer/calibrate.py``), and a covariance whose
   trace exceeds the largest the unit shows on the takes (``cov_cap``: where the history has
   left the takes', a GP's spread grows towards its prior) is scaled down to it;
3. the reversion: d(t) = keep d(t - 1) + change, the previous residual shrunk by 1 /
   (``reversion_s`` fps) a frame towards 0, the mean action. The takes (a few seconds each)
   show each walker's style as a constant; nothing in them says how a style drifts over a
   minute, and a residual that only persists lets a sample settle wherever its own errors
   lead it (a crouch, even at variation 0). With the reversion, variation 0 is the mean
   action itself and a style lasts for about ``reversion_s`` seconds;
4. the guard: each unit's residual, in the whitened basis of the takes' residuals (with a
   floor under the small variances), is pulled back component by component as it nears its
   limit (by default the range the takes reach: ``TrainOptions.guard`` times it), with a pull
   that grows from nothing at ``GUARD_SOFT`` of the limit to ``GUARD_PULL_S`` at the limit,
   where it is clamped; then its change in one frame is clamped to the largest the takes show
   (``TrainOptions.guard_step`` times it; model format 4 on), and units acted on are counted.
   A clamp alone is a wall a sample can stick to (a thigh pinned there for a minute); the pull
   sends it back, and the step limit keeps dynamics that drive a residual against its wall
   from bouncing it off (a knee swung back and forth by 0.6 rad within a few frames). Working
   by component, not on the whole residual, bounds a direction the takes never move in (an
   elbow's twist) without freezing the ones they do;
5. the config is the mean at the phase plus the residual (held entries at their mean), and the
   velocity block of S is fps (d(t) - d(t - 1)); a one-shot action past its end holds its
   end pose or starts again with a transition (``_after_the_end``); the shown config gets
   the texture, white noise with the high-frequency energy the takes have and the dynamics
   do not make (``trainer/calibrate.py``; it never feeds back into the dynamics).

Frame 0 draws the phase and rate (a cyclic agent starts anywhere in the cycle, so crowds need
no warm-up), and the residual from the takes' residual distribution (``start_cov``, all
modelled entries jointly, so the first pose is coherent), kept within the range the takes
reach (``within_the_takes``).

Letters: N agents, Dc config entries, K start entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import cycle as cy
from .random import normals, uniforms

__all__ = ["PhaseSpec", "PHASE_CASE", "START_CASE", "advance", "repeats", "start",
           "within_the_takes"]

#: the predictor key of a phase model's units ("case 0": one predictor for every frame t >= 1)
PHASE_CASE = 0
#: frame 0 of a phase model: drawn from the start distribution, no predictor
START_CASE = 1
#: random streams of a phase model (unit streams are 1 + 5 unit + case, so never 2^40 and up)
STREAM_START, STREAM_CLOCK, STREAM_PHASE, STREAM_TEXTURE = (
    np.uint64((1 << 40) + k) for k in range(4))
#: how long a repeated one-shot action takes to blend from its end pose into its start
TRANSITION_S = 0.4
#: where the guard's pull starts, as a share of its limit (by default the takes' range): a
#: residual nearing the edge of what the takes show is eased back before it reaches it
GUARD_SOFT = 2.0 / 3.0
#: the guard's pull at a limit: what is left of the overshoot decays with this time constant
GUARD_PULL_S = 0.1


def repeats(model) -> bool:
    """Whether ``model`` is a phase model of a one-shot action that starts again at its end
    (``end="repeat"``), whose repetitions blend in and turn back (``_after_the_end``)."""
    spec = model.phase
    return spec is not None and spec.clock.kind == cy.ONESHOT and spec.clock.end == "repeat"


def guard_pull(fps: float) -> float:
    """The share of a residual component at its limit that the guard takes back each frame."""
    return 1.0 - float(np.exp(-1.0 / (GUARD_PULL_S * fps)))


@dataclass(frozen=True)
class PhaseSpec:
    """What a phase model adds to a model: its ``cycle`` and ``clock`` (``cycle.py``), the
    start distribution of the residual over the modelled entries ``start_index`` (K,), mean 0
    and covariance ``start_cov`` (K, K), the residual's reversion time ``reversion_s``, and
    ``texture`` (Dc,), the spread of the white noise added to the shown configs."""

    cycle: cy.Cycle
    clock: cy.Clock
    start_index: np.ndarray
    start_cov: np.ndarray
    reversion_s: float = 0.0
    texture: np.ndarray | None = None

    def keep(self, fps: float) -> float:
        """The fraction of the previous residual kept each frame: 1 - 1 / (reversion_s fps),
        or 1 without reversion."""
        return 1.0 - 1.0 / (self.reversion_s * fps) if self.reversion_s > 0 else 1.0

    def frame_cases(self, t: np.ndarray) -> np.ndarray:
        """The case each agent at frame ``t`` (N,) is in: ``START_CASE`` at 0, else
        ``PHASE_CASE``."""
        return np.where(np.asarray(t) == 0, START_CASE, PHASE_CASE)


def sqrt_start(spec: PhaseSpec) -> np.ndarray:
    """Symmetric square root (K, K) of the start covariance (independent of LAPACK's signs)."""
    w, v = np.linalg.eigh(spec.start_cov)
    return (v * np.sqrt(np.maximum(w, 0.0))) @ v.T


def start(plan, s) -> None:
    """Frame 0 of agents ``s`` (``state.State``): phase, rates, residual, innovations."""
    spec: PhaseSpec = plan.model.phase
    dc = plan.model.config_mean.size
    ds = 2 * dc + cy.PHASE_INPUTS
    u = uniforms(s.keys, 0, 1, stream=STREAM_PHASE)[:, 0]
    phase, mean = spec.clock.start(u, _start_z(s))
    s.phase[...] = phase
    s.rate_mean[...] = mean
    s.log_rate[...] = mean
    s.hist[:, :dc] = _start_residual(plan, s, 0)
    s.hist[:, dc:2 * dc] = 0.0
    s.hist[:, 2 * dc:ds] = cy.phase_inputs(spec.clock, phase, mean)
    s.hist[:, ds:2 * ds] = s.hist[:, :ds]
    s.noise[...] = 0.0  # the low-passed innovations start from rest
    s.carry[...] = 0.0
    s.blend[...] = 1.0


def _start_z(s) -> np.ndarray:
    """The normals (N,) that set agents' own mean log rates at frame 0; variation scales the
    spread of the agents' paces as it scales every other spread."""
    return np.sqrt(s.variation) * normals(s.keys, 0, 1, stream=STREAM_CLOCK)[:, 0]


def own_rate(plan, s) -> np.ndarray:
    """Agents' own mean log rates (N,): drawn at frame 0 (``start``), known before it."""
    first = s.t == 0
    if not first.any():  # every frame but an agent's first: no draw to make
        return s.rate_mean
    clock = plan.model.phase.clock
    return np.where(first, clock.start(np.zeros(len(s.keys)), _start_z(s))[1], s.rate_mean)


def _start_residual(plan, s, frame) -> np.ndarray:
    """A draw (N, Dc) from the start distribution of the residual for agents ``s`` at
    ``frame`` (0 for the first frame; a repetition's frame for a repeated action)."""
    spec: PhaseSpec = plan.model.phase
    d = np.zeros((len(s.keys), plan.model.config_mean.size))
    k = spec.start_index.size
    if k:
        zk = normals(s.keys, frame, k, stream=STREAM_START)
        # einsum, not BLAS: the same sums in the same order whatever the number of agents
        d[:, spec.start_index] = np.sqrt(s.variation)[:, None] * np.einsum(
            "nk,jk->nj", zk, plan.start_root)
    return within_the_takes(plan.model.units, d)


def within_the_takes(units, d: np.ndarray) -> np.ndarray:
    """Residuals ``d`` (N, Dc) with each unit's whitened components clamped to where the
    guard's pull starts (``GUARD_SOFT`` of its limit, within the takes' range). A start draw
    (a Gaussian fitted to a few takes) can land past it, and the guard, which acts from the
    next frame on, then
    pulled it back in one frame: a visible jump at every repetition of a one-shot action (a
    shoulder turned 0.4 rad in a frame on HDM05 hops)."""
    for u in units:
        if u.whiten is None or u.outputs.size == 0:
            continue
        y = d[:, u.outputs]
        w = np.einsum("np,pq->nq", y, u.whiten)  # einsum: an agent's bits whatever N
        lim = GUARD_SOFT * u.limit
        over = np.any(np.abs(w) > lim, axis=-1)
        if np.any(over):
            back = np.einsum("np,pq->nq", np.clip(w, -lim, lim), u.unwhiten)
            d[:, u.outputs] = np.where(over[:, None], back, y)
    return d


def advance(plan, s) -> None:
    """Frame t >= 1 of agents ``s``: clock, residual draws, guard, velocity (in place)."""
    m = plan.model
    spec: PhaseSpec = m.phase
    dc = m.config_mean.size
    ds = 2 * dc + cy.PHASE_INPUTS
    s.hist[:, ds:2 * ds] = s.hist[:, :ds]
    z = np.sqrt(s.variation) * normals(s.keys, s.t, 1, stream=STREAM_CLOCK)[:, 0]
    before = s.phase.copy()
    s.phase[...], s.log_rate[...] = spec.clock.advance(s.phase, s.log_rate, s.rate_mean, z,
                                                       m.fps, s.shift)
    s.hist[:, 2 * dc:ds] = cy.phase_inputs(spec.clock, s.phase, s.log_rate)
    s.hist[:, :dc] = 0.0
    plan.predict_units(PHASE_CASE, s.hist, s.keys, s.t, s.variation, s.noise, s.guard)
    if spec.clock.kind == cy.ONESHOT:
        _after_the_end(plan, s, before)
    s.hist[:, dc:2 * dc] = (s.hist[:, :dc] - s.hist[:, ds:ds + dc]) * m.fps


def _after_the_end(plan, s, before: np.ndarray) -> None:
    """A one-shot action past its end. Held (``end="hold"``): nothing in the takes says how a
    pose goes on after the action, so the residual is not predicted but decays (the reversion)
    and the figure settles into the mean end pose. Repeated (``end="repeat"``): where the
    phase wrapped from the end back to the start, the residual starts afresh and the jump of
    the shown pose is carried as an offset that fades out over ``TRANSITION_S`` (a
    smoothstep, so the pose does not jump and its velocity changes smoothly). Over the same
    transition the figure turns back by its own turn so far (``s.turn``): a repetition turns
    as a take does, and repetitions do not add up their turns."""
    m = plan.model
    spec: PhaseSpec = m.phase
    dc = m.config_mean.size
    ds = 2 * dc + cy.PHASE_INPUTS
    if spec.clock.end == "hold":
        held = before >= np.pi
        if np.any(held):
            keep = spec.keep(m.fps)
            s.hist[:, :dc] = np.where(held[:, None], keep * s.hist[:, ds:ds + dc],
                                      s.hist[:, :dc])
        return
    s.blend[...] = np.minimum(s.blend + 1.0 / (TRANSITION_S * m.fps), 1.0)
    wrapped = s.phase < before
    if not np.any(wrapped):
        return
    # each repetition is a new variant: its residual starts afresh (a residual carried over
    # would random-walk from repetition to repetition), and the offset keeps the shown pose
    # where it was
    fresh = _start_residual(plan, s, s.t)
    one = np.ones(len(before))
    rate = np.exp(s.log_rate)
    shown = spec.cycle.mean(before, rate) + s.hist[:, ds:ds + dc]
    jump = shown - (spec.cycle.mean(0.0 * one, rate) + fresh)
    jump[:, cy.RATE_ENTRIES] = 0.0  # rates are not offset: the root's are 0 at both ends
    w = wrapped[:, None]
    s.carry[...] = np.where(w, jump + _fade(s.blend)[:, None] * s.carry, s.carry)
    # the residual predictors' mean, integrated over a repetition, turns the figure the same
    # way at every repetition, so repetitions would spin it (and a planted squat's feet,
    # which do not turn, twist its legs); the yaw rate's carry, faded over the transition
    # (its integral: half the transition's length), turns it back
    s.carry[:, 2] = np.where(wrapped, -s.turn / (0.5 * TRANSITION_S), s.carry[:, 2])
    s.blend[...] = np.where(wrapped, 0.0, s.blend)
    s.hist[:, :dc] = np.where(w, fresh, s.hist[:, :dc])
    s.hist[:, ds:ds + dc] = np.where(w, fresh, s.hist[:, ds:ds + dc])  # no velocity


def _fade(b: np.ndarray) -> np.ndarray:
    """1 - smoothstep(b): 1 at the wrap, 0 once the transition is over."""
    b = np.clip(b, 0.0, 1.0)
    return 1.0 - b * b * (3.0 - 2.0 * b)


def config(plan, s) -> np.ndarray:
    """The agents' configs (N, Dc): the mean at their phase (at a commanded stride ``s.amp``
    about the standing pose ``plan.stand``, ``gait.py``) plus their residual, held entries at
    their mean."""
    m = plan.model
    spec: PhaseSpec = m.phase
    dc = m.config_mean.size
    rate = spec.clock.rate(s.phase, s.log_rate, s.shift)
    mean = spec.cycle.mean(s.phase, rate)
    cfg = mean + s.hist[:, :dc]
    told = s.amp != 1.0
    if np.any(told):  # rows at their own stride keep their bits
        k = s.amp[told, None]
        # the residual's root rates and legs shrink with the stride (``gait.stride_weight``):
        # a standing agent neither drifts nor steps on the spot
        keep = 1.0 + plan.stride_weight * (k - 1.0)
        cfg[told] = plan.stand + k * (mean[told] - plan.stand) + keep * s.hist[told, :dc]
    if repeats(m):
        cfg += _fade(s.blend)[:, None] * s.carry
    if spec.texture is not None and np.any(spec.texture > 0):
        z = normals(s.keys, s.t, dc, stream=STREAM_TEXTURE)
        cfg += np.sqrt(s.variation)[:, None] * spec.texture * z
    return np.where(m.modelled, cfg, m.config_mean)
