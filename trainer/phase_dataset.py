"""Training rows of the phase model: residuals about the mean action, conditioned on phase.

The paper's equation (2) predicts a joint's config from its parents' past configs and
velocities. Sampled for long, such a model's mean is pulled towards the data mean as soon as its
own history leaves the takes' (the legs freeze; noise keeps them going and pushes the posture
off the data), and nothing in it says where in the action a joint is. The phase model keeps the
per-unit SLFMs and their parents J_pi, and changes what they predict:

- every take gets a phase (``phase.estimate_phase``) and a mean config over phase is fitted to
  all takes (``fit_cycle``, ``runtime.cycle.Cycle``);
- each unit predicts its **residual** d(t) = config(t) - mean(phase(t)) from the residuals of
  its parents at t - 1, their velocity fps (d(t - 1) - d(t - 2)) (the dynamic feature of the
  residual: a velocity as its own input is well conditioned, where two nearly equal lags are
  not), and the phase inputs at t (``runtime.cycle.phase_inputs``);
- so the mean of a sample is the mean action, moving, and a residual that strays decays back to
  it; the SLFM gives the variation around it, its correlations between DOFs kept.

Augmentation (``PhaseAugmentation``): each take also enters as perturbed copies. A slow
perturbation (Gaussian noise smoothed over ``smooth_s``, ``alpha`` times each entry's residual
standard deviation) with targets that keep a decaying part of it (time constant ``tau_s``)
teaches a stray state to return without a jump; a white perturbation (``white`` times each
entry's frame-to-frame residual change) that the targets ignore teaches the model not to
trust a velocity it cannot explain, which damps the mean dynamics: without it, the learned
map amplifies its own velocity errors and 60-s samples blow up even at variation 0.

State layout per frame (the runtime's ``phase_state`` keeps the same one):
``S = [d (Dc), v (Dc), phase inputs (3)]``, and units gather their inputs from
``[S(t), S(t - 1)]``: d(t - 1) and v(t - 1) of J_pi's modelled entries, the phase inputs of t.

Letters: F frames, Dc config entries, N rows, D inputs, P outputs, B basis functions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from varimo.runtime import cycle as cy
from varimo.runtime import features as ft
from varimo.runtime.errors import VarimoError

from .dataset import TrainingSet
from .phase import PhaseEstimator, PhaseTrack

__all__ = ["PhaseAugmentation", "PhaseSet", "apply_phase", "fit_cycle", "perturbed",
           "phase_rows", "prepare_phase", "roughness_penalty", "unit_index"]

#: roughness penalty of the mean-cycle fit, per row: lam * sum_k k^4 |c_k|^2 (the integral of
#: the squared second derivative), small enough to keep a gait's shape (8 harmonics of a walk
#: are shrunk by at most a third), large enough that a harmonic no take supports stays near 0
ROUGHNESS = 1e-4
#: bounds of the log rate's spread between takes (a set of near-identical takes would give no
#: cadence variation at all; one odd take an absurd one)
LOG_RATE_SD = (0.02, 0.25)
#: time constant of the rate's wander within an agent (seconds): the takes (2-4 s each) are too
#: short to estimate it; a few gait cycles is how fast a walker changes pace by itself
WITHIN_TAU_S = 2.0


@dataclass(frozen=True)
class PhaseAugmentation:
    """Perturbed copies of the residual takes (see the module docstring)."""

    copies: int = 2
    alpha: float = 0.4
    white: float = 2.0
    tau_s: float = 0.25
    smooth_s: float = 0.25
    seed: int = 0


@dataclass(frozen=True)
class PhaseSet:
    """A training set's phase tracks, mean cycle, clock and per-frame states.

    ``states[k]`` (F, 2 Dc + 3) is take k's ``S`` (module docstring); ``residuals[k]`` (F, Dc)
    its residual configs (0 at held entries)."""

    ts: TrainingSet
    tracks: list[PhaseTrack]
    cycle: cy.Cycle
    clock: cy.Clock
    residuals: list[np.ndarray]
    states: list[np.ndarray]
    estimator: PhaseEstimator

    @property
    def config_size(self) -> int:
        return int(self.ts.config_mean.size)

    @property
    def state_size(self) -> int:
        return 2 * self.config_size + cy.PHASE_INPUTS


def roughness_penalty(kind: str, harmonics: int) -> np.ndarray:
    """Per basis function (B,) of ``cycle.basis``, its weight in the roughness penalty: k^4 for
    harmonic k (the mean square of its second derivative over phase), 0 for the constant."""
    k = np.arange(1, harmonics + 1, dtype=float) ** 4
    return np.concatenate([[0.0], k, k]) if kind == cy.CYCLIC else np.concatenate([[0.0], k])


def fit_cycle(configs: Sequence[np.ndarray], tracks: Sequence[PhaseTrack], harmonics: int,
              modelled: np.ndarray) -> cy.Cycle:
    """Least-squares mean config over phase (``runtime.cycle.Cycle``) with a roughness
    penalty; held entries get their mean, and rate entries are fitted per radian of phase."""
    kind = tracks[0].kind
    b = np.concatenate([cy.basis(kind, harmonics, t.phase) for t in tracks])
    y = np.concatenate(list(configs)).copy()
    rate = np.concatenate([t.rate for t in tracks])
    y[:, cy.RATE_ENTRIES] /= np.maximum(rate, 1e-6)[:, None]
    pen = roughness_penalty(kind, harmonics)
    coef = np.linalg.solve(b.T @ b + ROUGHNESS * len(b) * np.diag(pen), b.T @ y)
    held = ~modelled
    coef[:, held] = 0.0
    coef[0, held] = y[:, held].mean(0)
    return cy.Cycle(kind, int(harmonics), coef)


def fit_clock(tracks: Sequence[PhaseTrack], end: str) -> cy.Clock:
    """Rate statistics of the takes: the spread of their mean log rates, and (cyclic only) the
    spread of each take's log rate about its own mean."""
    if end not in cy.ENDS:
        raise VarimoError(f"end must be one of {cy.ENDS}; got {end!r}")
    logs = [np.log(np.maximum(t.rate, 1e-6)) for t in tracks]
    means = np.array([lr.mean() for lr in logs])
    sd = float(np.clip(means.std(ddof=1) if len(means) > 1 else 0.0, *LOG_RATE_SD))
    within = float(np.sqrt(np.mean(np.concatenate([lr - lr.mean() for lr in logs]) ** 2)))
    if tracks[0].kind == cy.ONESHOT:
        within = 0.0  # a warp between takes, not a wander of pace
    # the range of the takes' own paces, widened by the wander within a take
    lo, hi = float(means.min()) - within, float(means.max()) + within
    return cy.Clock(tracks[0].kind, float(means.mean()), sd, within, WITHIN_TAU_S, end, lo, hi)


def state_of(residual: np.ndarray, clock: cy.Clock, track_phase: np.ndarray,
             track_rate: np.ndarray, fps: float) -> np.ndarray:
    """Per-frame state (F, 2 Dc + 3) of a residual take (the velocity of frame 0 copies
    frame 1's; no row reads it)."""
    vel = np.zeros_like(residual)
    if len(residual) > 1:
        vel[1:] = np.diff(residual, axis=0) * fps
        vel[0] = vel[1]
    pin = cy.phase_inputs(clock, track_phase, np.log(np.maximum(track_rate, 1e-6)))
    return np.concatenate([residual, vel, pin], axis=1)


def prepare_phase(ts: TrainingSet, kind: str = "auto", harmonics: int = 8,
                  end: str = "repeat", timing: str = "reference") -> PhaseSet:
    """Phase tracks, mean cycle, clock and states of a prepared training set (``timing``:
    a one-shot action's, ``phase.TIMINGS``)."""
    configs = [t.config for t in ts.takes]
    est = PhaseEstimator(ts.partitions, ts.modelled, ts.fps, kind, timing).fit(configs)
    tracks = [est.track(c) for c in configs]
    cycle = fit_cycle(configs, tracks, harmonics, ts.modelled)
    clock = fit_clock(tracks, end)
    return _with_states(ts, tracks, cycle, clock, est)


def _with_states(ts: TrainingSet, tracks: list[PhaseTrack], cycle: cy.Cycle, clock: cy.Clock,
                 est: PhaseEstimator) -> PhaseSet:
    residuals, states = [], []
    for take, tr in zip(ts.takes, tracks, strict=True):
        d = (take.config - cycle.mean(tr.phase, tr.rate)) * ts.modelled
        residuals.append(d)
        states.append(state_of(d, clock, tr.phase, tr.rate, ts.fps))
    return PhaseSet(ts, tracks, cycle, clock, residuals, states, est)


def apply_phase(ps: PhaseSet, other: TrainingSet) -> PhaseSet:
    """``other``'s takes (held out, on the same skeleton) with ``ps``'s phase estimator,
    mean cycle and clock, and ``ps``'s masks: the rows the model would read on them."""
    tracks = [ps.estimator.track(t.config) for t in other.takes]
    # held-out rows are gathered with the training set's masks, as the model reads them
    ts = replace(other, modelled=ps.ts.modelled)
    return _with_states(ts, tracks, ps.cycle, ps.clock, ps.estimator)


def unit_index(ps: PhaseSet, layout: ft.UnitLayout) -> np.ndarray:
    """Gather indices of ``layout``'s inputs into ``[S(t), S(t - 1)]`` (module docstring)."""
    dc, ds = ps.config_size, ps.state_size
    ci = layout.config_index(layout.parents)
    ci = ci[ps.ts.modelled[ci]]
    return np.concatenate([ds + ci, ds + dc + ci, 2 * dc + np.arange(cy.PHASE_INPUTS)])


def stack(states: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``[S(t), S(t - 1)]`` (T, 2 Ds) of one take's states (F, Ds) at frames ``t`` (T,)."""
    return np.concatenate([states[t], states[np.maximum(t - 1, 0)]], axis=1)


def perturbed(ps: PhaseSet, aug: PhaseAugmentation) -> list[tuple[np.ndarray, np.ndarray]]:
    """(perturbed states (F, Ds), targets (F, Dc)) of every take's copies."""
    if aug.copies <= 0:
        return []
    rng = np.random.default_rng(aug.seed)
    fps = ps.ts.fps
    pooled = np.concatenate(ps.residuals)
    sd = pooled.std(0) * ps.ts.modelled
    step = np.concatenate([np.diff(d, axis=0) for d in ps.residuals]).std(0) * ps.ts.modelled
    lam = 1.0 - 1.0 / max(aug.tau_s * fps, 1.0)
    out = []
    for d, tr in zip(ps.residuals, ps.tracks, strict=True):
        for _ in range(aug.copies):
            slow = ft.smooth(rng.standard_normal(d.shape), aug.smooth_s * fps)
            slow *= aug.alpha * sd / max(float(slow.std()), 1e-12)
            white = aug.white * step * rng.standard_normal(d.shape)
            target = d.copy()
            target[1:] += lam * slow[:-1]
            out.append((state_of(d + slow + white, ps.clock, tr.phase, tr.rate, fps), target))
    return out


def phase_rows(ps: PhaseSet, layout: ft.UnitLayout, stride: int = 1,
               augmented: Sequence[tuple[np.ndarray, np.ndarray]] = (),
               takes: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rows X (N, D) and targets Y (N, P) of ``layout``'s unit: frames 2, 2 + stride, ... of
    each take (``takes``: their indices, default all) and of the ``augmented`` copies.

    The target is the residual's change d(t) - d(t - 1) from the (perturbed) residual the row
    reads, not the residual itself: where a sample's history leaves the takes', a GP's mean
    falls back to its prior mean, and a prior mean of "no change" holds the residual (which
    the reversion then takes back to the mean action) where one of "residual 0" would jump
    there in one frame."""
    idx = unit_index(ps, layout)
    out = ps.ts.unit_outputs(layout.unit)
    keep = range(len(ps.states)) if takes is None else takes
    pairs = [(ps.states[k], ps.residuals[k]) for k in keep] + list(augmented)
    xs, ys = [], []
    for states, target in pairs:
        t = np.arange(2, len(states), max(int(stride), 1))
        xs.append(stack(states, t)[:, idx])
        ys.append(target[t][:, out] - states[t - 1][:, out])
    return np.concatenate(xs), np.concatenate(ys)
