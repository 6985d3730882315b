"""The phase model's mean action and the clock that walks along it (NumPy only).

A phase model (``Model.dynamics == "phase"``) writes every frame's config as the mean pose at
the agent's phase plus a residual that the per-unit SLFMs sample (``phase_state.py``). This
module holds the two deterministic parts, shared by the trainer (which fits them) and the
runtime (which evaluates them every frame):

- ``Cycle``: the mean config as a function of phase phi, a truncated Fourier series for cyclic
  actions (``[1, cos k phi, sin k phi]``, k = 1..H, phi in radians, 2 pi a cycle) and a cosine
  series for one-shot ones (``cos k phi``, k = 0..H, phi in [0, pi] from the start of the action
  to its end; the series' slope is 0 at both ends, where the takes stand still). The root's
  ground velocity and yaw rate are stored per radian of phase and multiplied by the rate
  (rad/s), so a faster cadence carries the root faster, as the legs do.
- ``Clock``: how each agent's phase advances. Its log rate is drawn per agent around the takes'
  mean (``log_rate_sd``: the spread between takes, so cadence varies between variants) and
  wanders within an agent as an Ornstein-Uhlenbeck process (``within_sd``, ``within_tau_s``).
  A one-shot action ends at phi = pi: ``end="hold"`` keeps it there (the residual settles on
  the end pose), ``end="repeat"`` starts it again.

Letters: N agents, B basis functions, Dc config entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CYCLIC", "ONESHOT", "ENDS", "PROFILE_LOG_BOUNDS", "PROFILE_MAX", "RATE_ENTRIES",
           "Cycle", "Clock", "harmonics_of", "phase_inputs", "profile_factor"]

CYCLIC, ONESHOT = "cyclic", "oneshot"
ENDS = ("hold", "repeat")
#: config entries of the root (``features.ROOT_OUTPUTS``) that are rates: vx, vz, yaw_rate
RATE_ENTRIES = np.array([0, 1, 2])
#: phase inputs per frame (``phase_inputs``)
PHASE_INPUTS = 3
#: bounds of a noise profile's log variance (``profile_factor``): a draw's spread stays within
#: a tenth and ten times its unit's level wherever the profile's smooth fit overshoots
PROFILE_LOG_BOUNDS = (2.0 * np.log(0.1), 2.0 * np.log(10.0))
#: bound of a noise profile's coefficients in a model file: far beyond what the clip above lets
#: act, so a larger one means a broken file
PROFILE_MAX = 100.0


def basis(kind: str, harmonics: int, phase: np.ndarray) -> np.ndarray:
    """Basis rows ``[..., B]`` at ``phase`` ``[...]`` (B = 2 H + 1 cyclic, H + 1 one-shot)."""
    phase = np.asarray(phase, dtype=float)
    k = np.arange(1, harmonics + 1)
    if kind == CYCLIC:
        a = phase[..., None] * k
        return np.concatenate([np.ones(phase.shape + (1,)), np.cos(a), np.sin(a)], axis=-1)
    a = np.clip(phase, 0.0, np.pi)[..., None] * np.arange(harmonics + 1)
    return np.cos(a)


def n_basis(kind: str, harmonics: int) -> int:
    return 2 * harmonics + 1 if kind == CYCLIC else harmonics + 1


def harmonics_of(kind: str, n: int) -> int:
    """The harmonics H of a basis of ``n`` functions (``n_basis``'s inverse)."""
    return (n - 1) // 2 if kind == CYCLIC else n - 1


def profile_factor(kind: str, coef: np.ndarray, cos: np.ndarray, sin: np.ndarray
                   ) -> np.ndarray:
    """The noise profile's factor ``[..., U]`` on the draws of U units with log-variance
    coefficients ``coef`` (U, B) (``trainer/phase_profiles.py``) at the phase whose phase
    inputs are ``cos`` and ``sin`` ``[...]``: exp(f / 2), f clipped to
    ``PROFILE_LOG_BOUNDS``."""
    phase = np.arctan2(np.asarray(sin, dtype=float), np.asarray(cos, dtype=float))
    b = basis(kind, harmonics_of(kind, coef.shape[1]), phase)
    # einsum, as in ``Cycle.mean``: an agent's factor does not depend on the crowd it is in
    f = np.einsum("...b,ub->...u", b, coef)
    return np.exp(0.5 * np.clip(f, *PROFILE_LOG_BOUNDS))


@dataclass(frozen=True)
class Cycle:
    """The mean config over phase: ``coef`` (B, Dc) for ``kind`` with ``harmonics`` H."""

    kind: str
    harmonics: int
    coef: np.ndarray

    def mean(self, phase: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Mean configs ``[..., Dc]`` at ``phase`` ``[...]`` (radians) moving at ``rate``
        ``[...]`` (rad/s)."""
        # einsum, not a BLAS product: each entry sums its B terms in one order whatever the
        # number of agents, so an agent's frames do not depend on the crowd it is in
        m = np.einsum("...b,bd->...d", basis(self.kind, self.harmonics, phase), self.coef)
        m[..., RATE_ENTRIES] *= np.asarray(rate, dtype=float)[..., None]
        return m

    @property
    def config_size(self) -> int:
        return int(self.coef.shape[1])


@dataclass(frozen=True)
class Clock:
    """How phases advance. ``log_rate_mean`` and ``log_rate_sd``: the mean and the spread
    between agents of log(rate / (rad/s)); ``within_sd`` and ``within_tau_s``: the stationary
    spread and time constant of the Ornstein-Uhlenbeck wander of an agent's log rate about its
    own mean; ``end``: what a one-shot action does at its end (``ENDS``); ``log_rate_min``,
    ``log_rate_max``: the range a log rate is kept in (the takes' own, so that no agent
    walks at a pace no take shows and its model would have to guess)."""

    kind: str
    log_rate_mean: float
    log_rate_sd: float
    within_sd: float
    within_tau_s: float
    end: str = "hold"
    log_rate_min: float = -np.inf
    log_rate_max: float = np.inf

    def start(self, u: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Start phases (N,) and per-agent mean log rates (N,) from uniforms ``u`` (N,) in
        [0, 1) and standard normals ``z`` (N,): a cyclic agent starts anywhere in the cycle,
        a one-shot agent at the start of the action."""
        phase = 2 * np.pi * u if self.kind == CYCLIC else np.zeros_like(u)
        return phase, np.clip(self.log_rate_mean + self.log_rate_sd * z, self.log_rate_min,
                              self.log_rate_max)

    def advance(self, phase: np.ndarray, log_rate: np.ndarray, agent_mean: np.ndarray,
                z: np.ndarray, fps: float, shift: np.ndarray | float = 0.0
                ) -> tuple[np.ndarray, np.ndarray]:
        """New phases and log rates (N,) one frame on, from standard normals ``z`` (N,);
        the phase advances at ``exp(log_rate + shift)`` (``shift`` (N,): a commanded pace,
        ``gait.py``; the log rate itself stays in the takes' range)."""
        a = np.exp(-1.0 / (self.within_tau_s * fps)) if self.within_tau_s > 0 else 0.0
        log_rate = np.clip(agent_mean + a * (log_rate - agent_mean)
                           + self.within_sd * np.sqrt(1.0 - a * a) * z,
                           self.log_rate_min, self.log_rate_max)
        phase = phase + np.exp(log_rate + shift) / fps
        if self.kind == CYCLIC:
            phase = np.mod(phase, 2 * np.pi)
        elif self.end == "hold":
            phase = np.minimum(phase, np.pi)
        else:
            phase = np.where(phase > np.pi, phase - np.pi, phase)
        return phase, log_rate

    def rate(self, phase: np.ndarray, log_rate: np.ndarray, shift: np.ndarray | float = 0.0
             ) -> np.ndarray:
        """The rate (rad/s) the mean moves at: 0 once a held one-shot action has ended."""
        r = np.exp(log_rate + shift)
        if self.kind == ONESHOT and self.end == "hold":
            r = np.where(phase >= np.pi, 0.0, r)
        return r


def phase_inputs(clock: Clock, phase: np.ndarray, log_rate: np.ndarray) -> np.ndarray:
    """The phase inputs every unit of a phase model reads ``[..., 3]``: cos phi, sin phi (a
    point on the circle, so a cycle has no seam; on a half circle for one-shot actions) and the
    log rate relative to the takes' mean (a faster walk has other poses than a slower one)."""
    phase = np.asarray(phase, dtype=float)
    return np.stack([np.cos(phase), np.sin(phase),
                     np.asarray(log_rate, dtype=float) - clock.log_rate_mean], axis=-1)
