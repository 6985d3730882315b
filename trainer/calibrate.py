"""Moment matching of a phase model's innovation scales, by sampling the model itself.

Each unit's innovations are drawn with a per-output scale (``runtime/phase_state.py``). Its
first value, the root mean square of the standardised one-step errors on the takes
(``phase_fit.innovations``), makes one step as uncertain as the takes are; what the residual
then wanders to over many frames also depends on the learned dynamics, the low-pass of the
innovations, the reversion and the guard, which no one-step measure sees. So the scales are
refined by sampling: ``iterations`` times, ``agents`` agents are sampled for ``seconds``
seconds (the first ``SETTLE_S`` left out), each modelled entry's residual spread is compared
with the takes' (``residual_std``), and every output's scale is multiplied by the ratio (to the
power ``GAIN``, clipped to [1/2, 2] per round). The same seed gives the same scales.

Letters: N agents, F frames, Dc config entries.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from varimo.runtime.batched import Plan, State, pad, step
from varimo.runtime.model import Model
from varimo.runtime.random import agent_keys

__all__ = ["calibrate_scales", "residual_spread", "GAIN", "SETTLE_S"]

#: seconds left out at the start of each calibration sample (the residual leaves its start)
SETTLE_S = 2.0
#: damping of each round's correction: the spread does not scale exactly with the innovations
GAIN = 0.8
#: bounds of a scale after calibration
SCALE_BOUNDS = (0.05, 5.0)


def residual_spread(model: Model, agents: int, seconds: float, seed: int) -> np.ndarray:
    """Standard deviation (Dc,) of every config entry's sampled residual, over ``agents``
    agents and ``seconds`` seconds after the first ``SETTLE_S``."""
    plan = Plan.build(model)
    keys = pad(agent_keys(seed, agents))
    s = State.start(model, keys)
    dc = model.config_mean.size
    settle = int(round(SETTLE_S * model.fps))
    frames = settle + max(int(round(seconds * model.fps)), 2)
    total = np.zeros(dc)
    total2 = np.zeros(dc)
    for t in range(frames):
        step(plan, s, int(plan.frame_cases(np.array([t]))[0]))
        if t >= settle:
            d = s.hist[:agents, :dc]
            total += d.sum(0)
            total2 += (d * d).sum(0)
    n = agents * (frames - settle)
    return np.sqrt(np.maximum(total2 / n - (total / n) ** 2, 0.0))


def calibrate_scales(build: Callable[[], Model], arrays: dict[str, np.ndarray],
                     units: list[dict[str, Any]], target: np.ndarray, iterations: int = 3,
                     agents: int = 16, seconds: float = 10.0, seed: int = 0) -> list[float]:
    """Refine ``arrays[f"u{unit}/scale"]`` in place (``build()`` makes the model from the
    current arrays); returns the median spread ratio (sampled / takes) before each round and
    after the last."""
    ratios = []
    for k in range(iterations + 1):
        spread = residual_spread(build(), agents, seconds, seed + k)
        ok = target > 1e-9
        ratio = np.where(ok, spread / np.where(ok, target, 1.0), 1.0)
        ratios.append(float(np.median(ratio[ok])) if ok.any() else 1.0)
        if k == iterations:
            break
        fix = np.clip(np.where(ratio > 0, 1.0 / np.maximum(ratio, 1e-9), 2.0), 0.5, 2.0) ** GAIN
        for u in units:
            name = f"u{u['unit']}/scale"
            out = arrays[f"u{u['unit']}/outputs"]
            arrays[name] = np.clip(arrays[name] * fix[out], *SCALE_BOUNDS)
    return ratios
