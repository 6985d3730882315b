"""Moment matching of a phase model's innovation scales, by sampling the model itself.

Each unit's innovations are drawn with a per-output scale (``runtime/phase_state.py``). Its
first value, the root mean square of the standardised one-step errors on the takes
(``phase_fit.innovations``), makes one step as uncertain as the takes are; what the residual
then wanders to over many frames also depends on the learned dynamics, the low-pass of the
innovations, the reversion and the guard, which no one-step measure sees. So the scales are
refined by sampling: ``iterations`` times, ``agents`` agents (one chunk of the batched
sampler) are sampled for ``seconds`` seconds (the first ``SETTLE_S`` left out), each modelled
entry's residual spread is compared with the takes', and every output's scale is multiplied by
the ratio (to the power ``GAIN``, clipped to [1/2, 2] per round). The same seed gives the same
scales. For a cyclic action the spread is by default the one within take-long pieces, against
the spread within each take (``TrainOptions.calibrate_within``): a take is one piece of the
action, and the takes' differences from each other are for the variants' own slow wandering
to make, which a pooled spread would count as motion within every piece.

``stride_gain`` measures, on the same principle, how far planted feet must step for planted
variants to travel as far as the takes, and ``root_grip`` how much of the time the takes stand
on a foot (how much the planted root follows the stance foot).

The takes also carry high-frequency motion that the smooth dynamics do not make (marker noise,
the shock of a heel strike): every entry's mean square second difference over 1/30 s is
larger on the takes than on the samples. The last round measures that gap and sets a texture,
white noise of the missing energy, that the runtime adds to the shown configs only (it never
feeds back into the dynamics).

The samples are taken on the NumPy backend (``runtime/backend.py``) whatever is installed, so
the same takes and seed give the same model file with or without the compiled one.

Letters: N agents, F frames, Dc config entries.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from varimo.runtime import features as ft
from varimo.runtime import rotations as rot
from varimo.runtime.footlock import FootLock, LockState
from varimo.runtime.model import Model
from varimo.runtime.plan import Plan
from varimo.runtime.random import agent_keys
from varimo.runtime.rows import pad
from varimo.runtime.skeleton import Motion
from varimo.runtime.state import State
from varimo.runtime.stepper import step

__all__ = ["GAIN", "PIECE_S", "SETTLE_S", "TEXTURE_HZ", "calibrate_scales", "piece_frames",
           "piece_spread", "residual_spread", "root_grip", "stride_gain", "texture_energy",
           "texture_lag"]

#: seconds left out at the start of each calibration sample (the residual leaves its start)
SETTLE_S = 2.0
#: damping of each round's correction: the spread does not scale exactly with the innovations
GAIN = 0.8
#: bounds of a scale after calibration
SCALE_BOUNDS = (0.05, 5.0)
#: the shortest and longest piece (seconds) the spread within pieces is measured over: below
#: the first a piece holds too little of the action to have its spread, and the calibration
#: samples twice the second (``calibrate_scales``' 8 s)
PIECE_S = (1.0, 4.0)
#: the texture is matched on second differences over 1/TEXTURE_HZ seconds, the time step at
#: which motion is compared (``trainer/evaluate`` resamples to 30 Hz)
TEXTURE_HZ = 30.0


def piece_frames(lengths: Sequence[int], fps: float) -> int | None:
    """The piece (frames) the spread within pieces is measured over for takes of ``lengths``
    frames: the shortest take, at most ``PIECE_S[1]`` seconds, so every take holds one; None
    (the pooled spread) when that is under ``PIECE_S[0]`` seconds."""
    piece = min(min(lengths), int(round(PIECE_S[1] * fps)))
    return piece if piece >= PIECE_S[0] * fps else None


def piece_spread(seqs: Sequence[np.ndarray], piece: int) -> np.ndarray:
    """Root mean square (D,) over consecutive ``piece``-frame windows of every sequence
    (F_k, D) (a last shorter window dropped) of each entry's standard deviation within the
    window."""
    var = [s[k:k + piece].var(axis=0) for s in seqs for k in range(0, len(s) - piece + 1, piece)]
    if not var:
        raise ValueError(f"no sequence holds a piece of {piece} frames")
    return np.sqrt(np.mean(var, axis=0))


def residual_spread(model: Model, agents: int, seconds: float, seed: int, energy: bool = False,
                    piece: int | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Standard deviation (Dc,) of every config entry's sampled residual, and with ``energy``
    the mean square (Dc,) of its config's second difference over ``texture_lag`` frames
    (``texture_energy``), over ``agents`` agents and ``seconds`` seconds after the first
    ``SETTLE_S`` (at least two ``piece``-frame pieces); with ``piece``, the spread is the root
    mean square of the spreads within consecutive pieces of that many frames."""
    # NumPy whatever is installed: the scales and texture go into the model file, and the
    # compiled backend agrees with NumPy to rounding only, so a file trained with the ``fast``
    # extra would differ in its last bits from one trained without
    plan = Plan.build(model, backend="numpy")
    keys = pad(agent_keys(seed, agents))
    s = State.start(model, keys)
    dc = model.config_mean.size
    settle = int(round(SETTLE_S * model.fps))
    span = max(int(round(seconds * model.fps)), 2, 2 * (piece or 0))
    frames = settle + span
    total = np.zeros(dc)
    total2 = np.zeros(dc)
    kept = np.empty((span, agents, dc)) if piece else None  # piece <= PIECE_S[1]: bounded
    configs = []
    for t in range(frames):
        step(plan, s, int(plan.frame_cases(np.array([t]))[0]))
        if t >= settle:
            d = s.hist[:agents, :dc]
            if kept is None:
                total += d.sum(0)
                total2 += (d * d).sum(0)
            else:
                kept[t - settle] = d
            if energy:
                configs.append(plan.configs(s)[:agents])
    if kept is None:
        n = agents * span
        spread = np.sqrt(np.maximum(total2 / n - (total / n) ** 2, 0.0))
    else:
        spread = piece_spread(list(kept.transpose(1, 0, 2)), piece)
    return spread, texture_energy(list(np.stack(configs, axis=1)), model.fps) if energy else None


def texture_lag(fps: float) -> int:
    """Frames of the time step (1/30 s) the texture is matched at."""
    return max(int(round(fps / TEXTURE_HZ)), 1)


def texture_energy(configs: list[np.ndarray], fps: float) -> np.ndarray:
    """Mean square (Dc,) of x(t + k) - 2 x(t) + x(t - k), k = ``texture_lag(fps)``, over the
    frames of config sequences (F, Dc): the high-frequency energy a sample must show."""
    k = texture_lag(fps)
    num = np.zeros(configs[0].shape[-1])
    count = 0
    for c in configs:
        if len(c) > 2 * k:
            d2 = c[2 * k:] - 2 * c[k:-k] + c[:-2 * k]
            num += (d2 * d2).sum(0)
            count += len(d2)
    return num / max(count, 1)


def calibrate_scales(build: Callable[[], Model], arrays: dict[str, np.ndarray],
                     units: list[dict[str, Any]], target: np.ndarray, iterations: int = 3,
                     agents: int = 8, seconds: float = 8.0, seed: int = 0,
                     texture: np.ndarray | None = None, piece: int | None = None
                     ) -> list[float]:
    """Refine ``arrays[f"u{unit}/scale"]`` in place (``build()`` makes the model from the
    current arrays); returns the median spread ratio (sampled / takes) before each round.
    ``piece`` (frames, ``piece_frames``): the sampled spread is ``piece_spread`` over each
    agent's samples (at least two pieces per agent), to match a ``target`` that is the takes'
    ``piece_spread``; None: over all frames and agents.
    With the takes' ``texture`` energy (Dc,) (``texture_energy``), one more sample sets
    ``arrays["texture/std"]``: white noise of that spread added to the shown configs brings
    each entry's high-frequency energy up to the takes' (``TEXTURE_HZ``)."""
    ratios = []
    for k in range(iterations + (texture is not None)):
        spread, energy = residual_spread(build(), agents, seconds, seed + k, k == iterations,
                                         piece)
        ok = target > 1e-9
        ratio = np.where(ok, spread / np.where(ok, target, 1.0), 1.0)
        ratios.append(float(np.median(ratio[ok])) if ok.any() else 1.0)
        if k == iterations:
            # a white noise of spread s adds 6 s^2 to the mean square second difference
            missing = np.maximum(texture - (energy - 6.0 * arrays["texture/std"] ** 2), 0)
            arrays["texture/std"] = np.sqrt(missing / 6.0)
            break
        fix = np.clip(np.where(ratio > 0, 1.0 / np.maximum(ratio, 1e-9), 2.0), 0.5, 2.0) ** GAIN
        for u in units:
            name = f"u{u['unit']}/scale"
            out = arrays[f"u{u['unit']}/outputs"]
            arrays[name] = np.clip(arrays[name] * fix[out], *SCALE_BOUNDS)
    return ratios


def _take_frames(motions: Sequence[Motion]) -> list[tuple[np.ndarray, ...]]:
    """Per take what the planted root reads of it: heading-frame positions (F, J, 3), local
    rotations (F, J, 4) (root entry its tilt), unwrapped heading (F,) and ground path (F, 2)."""
    out = []
    for m in motions:
        cfg = ft.motion_config(m.rotations, m.root_translation, m.fps)
        out.append((ft.heading_positions(m.skeleton, cfg),
                    ft.config_to_pose(cfg, m.skeleton.n_joints)[0],
                    np.unwrap(rot.quat_yaw(m.rotations[:, 0])),
                    m.root_translation[:, [0, 2]]))
    return out


def stride_gain(model: Model, motions: Sequence[Motion], rounds: int = 3) -> float:
    """How much further the takes' roots travel than their planted feet would carry them: the
    gain g at which the streamed foot planting (``runtime.footlock.FootLock.root_from_feet``)
    of each take's own legs travels as far as the take's root, over all the levelled
    ``motions`` (a fixed point, ``rounds`` times g <- g * taken / planted(g): frames in flight
    move as sampled whatever g; clipped to [0.5, 2]; 1 without legs). Measured at the
    model's root grip (``root_grip``: 1 when it is measured first, as the trainer does).

    On a skeleton that is not the performer's (the Daz conversions of the CMU takes put every
    subject on one generic figure), the captured feet slide: the root travels further than the
    legs' strides explain, and planted variants (``Crowd(feet="plant")``) walk slower than the
    takes unless their stance step is scaled by this gain.
    """
    if not FootLock.build(model).legs:
        return 1.0
    prepared = _take_frames(motions)
    taken = sum(float(np.linalg.norm(np.diff(p, axis=0), axis=-1).sum()) for *_, p in prepared)
    gain = 1.0
    for _ in range(rounds):
        lock = FootLock.build(replace(model, stride_gain=gain))
        planted = 0.0
        for pos, rots, yaw, path in prepared:
            state = LockState.empty(1, lock.n_legs)
            ground = path[:1].copy()
            for t in range(1, len(path)):
                new = lock.root_from_feet(state, yaw[t - 1:t], ground, yaw[t:t + 1],
                                          ground + path[t] - path[t - 1], pos[t - 1:t],
                                          pos[t:t + 1], rots[t:t + 1])
                planted += float(np.linalg.norm(new - ground))
                ground = new
        if planted <= 0:
            return 1.0
        gain = float(np.clip(gain * taken / planted, 0.5, 2.0))
    return gain


def root_grip(model: Model, motions: Sequence[Motion]) -> float:
    """How much the planted root follows the stance foot: the takes' mean stance weight
    (``FootLock.stance_step``'s c on each take's own legs and root, every frame of the
    levelled ``motions``; 1 without legs).

    A walk or a squat stands on a foot in nearly every frame (0.96-0.98 on the shared takes),
    a run in half of them, and there its short contacts make the stance foot's step a jerky
    estimate of the root's: fully followed, planted runs were told from the takes by the
    nearest-neighbour test 0.66-0.67 of the time against 0.59 at the runs' own 0.5
    (docs/results.md, "The planted root's grip")."""
    lock = FootLock.build(model)
    if not lock.legs:
        return 1.0
    ankles = [g.ankle for g in lock.legs]
    total = count = 0.0
    for pos, rots, yaw, path in _take_frames(motions):
        a = pos[:, ankles]
        toe = lock.toe_tips(a, rots)
        _, c = lock.stance_step(yaw[:-1], path[:-1], yaw[1:], path[1:], a[:-1], a[1:],
                                toe[:-1], toe[1:])
        total += float(c.sum())
        count += len(c)
    return float(np.clip(total / count, 0.0, 1.0)) if count else 1.0
