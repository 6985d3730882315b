"""Fitting the phase model (``phase_dataset.py``): one SLFM per modelled unit, on residuals.

Besides each unit's SLFM (predictor key ``phase_state.PHASE_CASE``), the model file gets what
the runtime's ``phase_state`` needs:

- ``u{unit}/rho`` (P,) and ``u{unit}/scale`` (P,): the lag-one autocorrelation and the root
  mean square of the unit's standardised one-step errors on the takes' own frames (every frame,
  the takes without perturbation). At 120 Hz the errors of a smooth motion are themselves
  smooth; innovations drawn with this correlation keep the takes' smoothness, where white ones
  would add a jitter. The augmentation's rows widen the predictive spread beyond what the takes'
  own frames show (a perturbed row's target does not follow its perturbation); ``scale``
  shrinks the draws back to the takes' own one-step spread (``calibrate.py`` then refines it).
- ``u{unit}/cov_cap`` (): the largest trace of the unit's predictive covariance on the takes'
  frames. Where a sample's history leaves the takes', a GP's predictive spread grows towards
  its prior (the unit's whole spread), and one draw from it would move the unit in one frame
  as far as the takes move it in a cycle; the sampler scales such a draw down to this cap.
- ``u{unit}/guard_whiten``, ``u{unit}/guard_unwhiten`` (P, P), ``u{unit}/guard_limit`` (P,),
  ``u{unit}/guard_step`` (P,): the guard (``guard_arrays``), which clamps each whitened
  component of a sampled residual to ``options.guard`` times the largest the takes reach, and
  its change in one frame to ``options.guard_step`` times the largest change they show.
- ``cycle/coef`` (B, Dc), ``start/index`` (K,), ``start/cov`` (K, K): the mean cycle and the
  residual distribution frame 0 is drawn from (every modelled entry jointly; over all frames of
  a cyclic action, over the first ``START_PHASE`` of a one-shot one).

Letters: N rows, D inputs, P outputs, K modelled entries, B basis functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from varimo.cluster import Pool
from varimo.runtime.phase_state import PHASE_CASE

from .calibrate import piece_frames, piece_spread
from .dataset import TrainingSet
from .fitting import FitRow, fit_unit, fit_units
from .levelling import ContactThresholds
from .phase_dataset import (
    PhaseAugmentation,
    PhaseSet,
    apply_phase,
    perturbed,
    phase_rows,
    prepare_phase,
    unit_index,
)
from .phase_profiles import fit_floor, fit_profile, foot_tracks, rest_heights
from .slfm import SLFM

__all__ = ["GUARD_FLOOR", "RHO_MAX", "SCALE_MIN", "STEP_FLOOR", "fit_phase", "fit_phase_unit",
           "guard_arrays", "innovations"]

#: largest innovation correlation used: at rho -> 1 an innovation would never renew
RHO_MAX = 0.98
#: smallest innovation scale: the predictive spread is never shrunk below a fifth
SCALE_MIN = 0.2
#: a one-shot action's start distribution is that of the takes' residuals up to this phase
#: (radians of the action's pi: its first twentieth)
START_PHASE = 0.05 * np.pi
#: the guard's variance floor, relative to a unit's largest residual variance: a direction the
#: takes never move in (an elbow's twist) may still wander by a tenth of the main one's spread
GUARD_FLOOR = 0.01
#: the smallest step limit, relative to the component's guard limit: a component the takes
#: never move in still crosses its range in a second or so
STEP_FLOOR = 0.01


def innovations(est: SLFM, ps: PhaseSet, layout, profile: bool = True
                ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray | None]:
    """The lag-one autocorrelation (P,) of ``est``'s standardised one-step errors on every
    frame of the takes of ``ps`` (clipped to [0, ``RHO_MAX``]), their root mean square (P,)
    (clipped to [``SCALE_MIN``, 1]), the largest trace of the predictive covariance on
    those frames and, with ``profile``, the errors' log-variance profile over phase (B,)
    (``phase_profiles.fit_profile``): the innovation correlation, scale, cap and profile of
    the sampler."""
    num = den = count = 0.0
    cap = 0.0
    errs, phases = [], []
    for k in range(len(ps.states)):
        x, y = phase_rows(ps, layout, 1, takes=[k])
        if len(x) < 3:
            continue
        mean, cov = est.predict(x, return_cov=True)
        cap = max(cap, float(np.trace(cov, axis1=1, axis2=2).max()))
        e = (y - mean) / np.sqrt(np.maximum(np.diagonal(cov, 0, 1, 2), 1e-300))
        num = num + (e[1:] * e[:-1]).sum(0)
        den = den + (e * e).sum(0)
        count += len(e)
        errs.append(e)
        phases.append(ps.tracks[k].phase[2:2 + len(e)])  # the rows are frames 2, 3, ...
    p = np.ones(est.n_outputs_)
    cycle = ps.cycle
    shape = None
    if profile:
        shape = fit_profile(np.concatenate(errs) if errs else np.zeros((0, len(p))),
                            np.concatenate(phases) if phases else np.zeros(0), cycle.kind,
                            cycle.harmonics)
    if not count:
        return 0.0 * p, p, float(np.inf), shape
    rho = np.asarray(num, dtype=float) / np.maximum(np.asarray(den, dtype=float), 1e-300)
    rms = np.sqrt(np.asarray(den, dtype=float) / count)
    return np.clip(rho, 0.0, RHO_MAX) * p, np.clip(rms, SCALE_MIN, 1.0) * p, cap, shape


def guard_arrays(ps: PhaseSet, outputs: np.ndarray, factor: float, step_factor: float = 0.0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """The guard of a unit (``runtime/phase_state.py``): ``whiten`` (P, P) maps its residual to
    the whitened principal components of the takes' residuals (variances floored at
    ``GUARD_FLOOR`` of the largest), ``unwhiten`` (P, P) back, ``limit`` (P,): ``factor``
    times the largest absolute value each component reaches on the takes (at least
    ``factor``), and ``step`` (P,): ``step_factor`` times the largest change of each component
    from one frame of a take to the next (at least ``STEP_FLOOR`` of its limit; None when
    ``step_factor`` is 0)."""
    d = np.concatenate(ps.residuals)[:, outputs]
    cov = np.cov(d, rowvar=False).reshape(len(outputs), len(outputs))
    w, v = np.linalg.eigh(cov)
    w = np.maximum(w, max(GUARD_FLOOR * float(w.max()), 1e-12))
    whiten = v / np.sqrt(w)
    unwhiten = (v * np.sqrt(w)).T
    limit = factor * np.maximum(np.abs(d @ whiten).max(0), 1.0)
    if step_factor <= 0:
        return whiten, unwhiten, limit, None
    steps = np.concatenate([np.abs(np.diff(r[:, outputs], axis=0) @ whiten)
                            for r in ps.residuals if len(r) > 1] or [np.zeros((1, len(outputs)))])
    return whiten, unwhiten, limit, np.maximum(step_factor * steps.max(0), STEP_FLOOR * limit)


def fit_phase(ts: TrainingSet, options: Any, heldout: TrainingSet | None, progress: bool,
              pool: Pool | None = None
              ) -> tuple[dict[str, np.ndarray], list[dict[str, Any]], list[FitRow],
                         dict[str, Any]]:
    """Fit the phase model to ``ts`` (``options`` a ``train.TrainOptions``); returns the model
    file's arrays, the header's units, the summary rows and its ``dynamics`` and ``features``
    header fields. The units are fitted as tasks of ``pool`` (``varimo.cluster``; default in
    this process), each independent of the others, and assembled in unit order, so the model
    is the same wherever they ran."""
    ps = prepare_phase(ts, options.phase, options.harmonics, options.end,
                       options.timing)
    ho = apply_phase(ps, heldout) if heldout is not None else None
    copies = 2 if options.augment_copies is None else options.augment_copies
    alpha = 0.4 if options.augment_alpha is None else options.augment_alpha
    augmented = perturbed(ps, PhaseAugmentation(copies, alpha, options.augment_white,
                                                options.augment_tau_s, seed=options.seed))
    shared = _UnitData(ts, ps, augmented, ho, options)
    arrays: dict[str, np.ndarray] = {}
    units: list[dict[str, Any]] = []
    rows: list[FitRow] = []
    for part, unit, row in fit_units(pool, fit_phase_unit, shared, ts, progress):
        arrays.update(part)
        units.append(unit)
        rows.append(row)
    index = np.nonzero(ts.modelled)[0]
    # a cyclic agent starts anywhere in the cycle, a one-shot one at the start of the action:
    # its residual is drawn from what the takes show there (standing), not from the whole
    # action's spread (which holds the takes' differences in timing at take-off and landing)
    pooled = np.concatenate([d[tr.phase <= START_PHASE] if ps.cycle.kind == "oneshot" else d
                             for d, tr in zip(ps.residuals, ps.tracks, strict=True)])[:, index]
    arrays.update({"cycle/coef": ps.cycle.coef, "start/index": index,
                   "texture/std": np.zeros(ps.config_size),
                   "start/cov": np.cov(pooled, rowvar=False).reshape(len(index), len(index)),
                   "first/index": np.zeros(0, dtype=np.int64), "first/mean": np.zeros(0),
                   "first/cov": np.zeros((0, 0))})
    c = ps.clock
    dynamics = {"kind": "phase", "phase": ps.cycle.kind, "harmonics": ps.cycle.harmonics,
                "reversion_s": float(options.reversion_s),
                "clock": {"log_rate_mean": c.log_rate_mean, "log_rate_sd": c.log_rate_sd,
                          "within_sd": c.within_sd, "within_tau_s": c.within_tau_s,
                          "log_rate_min": c.log_rate_min, "log_rate_max": c.log_rate_max,
                          "end": c.end},
                "takes": [{"name": t.name, "cycles": round(tr.cycles, 3),
                           "rate": round(float(np.mean(tr.rate)), 4)}
                          for t, tr in zip(ts.takes, ps.tracks, strict=True)]}
    features = {"cases": [PHASE_CASE], "context": options.context,
                "config_size": ps.config_size, "state_size": ps.state_size,
                "history": "[S(t), S(t-1)], S = [residual (Dc), residual velocity (Dc), "
                           "phase inputs (3)]"}
    if options.floor:
        heights, speeds = foot_tracks(ts.skeleton, ts.motions, ts.feet)
        rest = rest_heights(heights)
        thr = ContactThresholds()
        arrays["feet/floor"] = fit_floor([h - rest for h in heights], speeds,
                                         [tr.phase for tr in ps.tracks], ps.cycle.kind,
                                         ps.cycle.harmonics, thr.height, thr.speed)
    piece = None
    if options.calibrate_within and ps.cycle.kind == "cyclic":
        # the spread inside take-long pieces of the takes, what as long a piece of a variant
        # is to match; the takes' differences from each other are the variants' to make. A
        # one-shot take is the whole action, which a take-long piece of a variant (standing,
        # the action, the next start) is not aligned with: those keep the pooled spread
        piece = piece_frames([len(d) for d in ps.residuals], ts.fps)
    if piece is not None:
        target = piece_spread(ps.residuals, piece)
    else:
        target = np.concatenate(ps.residuals).std(0)
    return arrays, units, rows, {"dynamics": dynamics, "features": features,
                                 "calibration": (target, piece)}


@dataclass(frozen=True)
class _UnitData:
    """What every unit's fit reads (sent to each worker once)."""

    ts: TrainingSet
    ps: PhaseSet
    augmented: Any
    heldout: PhaseSet | None
    options: Any


def fit_phase_unit(data: _UnitData, lay: Any
                   ) -> tuple[dict[str, np.ndarray], dict[str, Any], FitRow]:
    """One unit of the phase model (a task of ``fit_phase``): its arrays, header entry and
    summary row."""
    ts, ps, options = data.ts, data.ps, data.options
    stride = options.stride or max(int(round(ts.fps / 30.0)), 1)
    name = ts.skeleton.names[lay.unit]
    out = ts.unit_outputs(lay.unit)
    arrays: dict[str, np.ndarray] = {f"u{lay.unit}/outputs": out}
    x, y = phase_rows(ps, lay, stride, data.augmented)
    held = phase_rows(data.heldout, lay, 1) if data.heldout is not None else None
    est, row = fit_unit(name, lay.unit, PHASE_CASE, x, y, options, True, arrays,
                        unit_index(ps, lay), held)
    rho, scale, cap, shape = innovations(est, ps, lay, options.noise_profile)
    arrays[f"u{lay.unit}/rho"], arrays[f"u{lay.unit}/scale"] = rho, scale
    if shape is not None:
        arrays[f"u{lay.unit}/profile"] = shape
    arrays[f"u{lay.unit}/cov_cap"] = np.array(cap)
    (arrays[f"u{lay.unit}/guard_whiten"], arrays[f"u{lay.unit}/guard_unwhiten"],
     arrays[f"u{lay.unit}/guard_limit"], step) = guard_arrays(ps, out, options.guard,
                                                              options.guard_step)
    if step is not None:
        arrays[f"u{lay.unit}/guard_step"] = step
    unit = {"unit": lay.unit, "name": name, "ancestors": list(lay.ancestors),
            "parents": list(lay.parents), "cases": [PHASE_CASE]}
    return arrays, unit, row
