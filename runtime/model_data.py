"""The data of a trained model: ``UnitModel`` and ``ModelData`` (NumPy only).

The sampling pipeline (``plan.py``, ``state.py``, ``stepper.py``, ``crowd.py``, ``clips.py``)
reads a model through these types, so it does not depend on ``model.py``, which builds models
from files and gives ``Model.sample`` (the clip front end) on top of ``ModelData``.

Letters: J joints, P outputs, K first-frame entries, Dc config entries.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .phase_state import PhaseSpec
from .predictor import SLFMPredictor
from .skeleton import Skeleton

__all__ = ["ModelData", "UnitModel"]


@dataclass(frozen=True)
class UnitModel:
    """One unit's predictors: ``predictors[case]`` with its gather indices ``inputs[case]``
    into the stacked history vector of ``features.stack_history``; ``outputs`` (P,) are the
    config entries it writes. A unit without a case-1 predictor is drawn from the first-frame
    distribution at t = 1 (section 6). A phase model's unit has one predictor (key
    ``phase_state.PHASE_CASE``), the lag-one correlation ``rho`` (P,) and scale ``scale`` (P,)
    of its innovations and its guard: ``whiten`` (P, P) maps a residual to the whitened basis
    of the takes' residuals, ``unwhiten`` back, and ``limit`` (P,) bounds each whitened
    component and ``step`` (P,) its change in one frame (None: no such limit); ``cov_cap``
    bounds the trace of the covariance a draw is taken with; ``profile`` (B,) is the log
    variance of its draws over phase (``cycle.profile_factor``; None: flat)."""

    unit: int
    name: str
    outputs: np.ndarray
    ancestors: tuple[int, ...]
    parents: tuple[int, ...]
    predictors: dict[int, SLFMPredictor]
    inputs: dict[int, np.ndarray]
    rho: np.ndarray | None = None
    scale: np.ndarray | None = None
    whiten: np.ndarray | None = None
    unwhiten: np.ndarray | None = None
    limit: np.ndarray | None = None
    cov_cap: float | None = None
    step: np.ndarray | None = None
    profile: np.ndarray | None = None


@dataclass(frozen=True)
class ModelData:
    """What a trained model holds, without its front ends: the type the pipeline reads.
    ``model.Model`` (what ``load`` returns) is this plus ``sample``.

    Attributes:
        skeleton: the joint hierarchy; fps: frames per second of the training takes.
        partitions: per joint, its partition name (``"root"`` for the root).
        units: the predicted units, root first.
        config_mean: (Dc,) training mean of every config entry (held entries stay there).
        modelled: (Dc,) bool, the entries that units predict.
        first_index / first_mean / first_cov: the first-frame distribution (K,), (K,), (K, K)
            of the units without ancestors (section 6).
        feet: foot joints; contact_height / contact_speed: contact thresholds (m, m/s);
            foot_rest_height: (len(feet),) height above the floor of each foot joint at rest;
            stride_gain: how much further the takes' roots travel than their stance feet carry
            them (``footlock.FootLock.root_from_feet``; 1 on a skeleton that fits the capture);
            root_grip: how much the planted root follows the stance foot, the takes' mean
            stance weight (1: fully, as on a walk; ~0.5 on a run, half of whose frames are in
            flight; ``root_from_feet``).
        header: the file's header (provenance, summary) for ``varimo info``.
        phase: the phase model's cycle, clock and start distribution (None: the paper's
            model, whose first frames come from ``first_*`` and cases 1-3).
        reference: (J, 4) the rotations the joints' config maps are measured from
            (``recentre.py``; None: the identity for every joint).
        floor: (2 + K, B) a phase model's floor profiles over phase, K feet (``floor.py``;
            None: the planted root is not moved to the floor, no foot is held by phase).
    """

    skeleton: Skeleton
    fps: float
    partitions: tuple[str, ...]
    units: tuple[UnitModel, ...]
    config_mean: np.ndarray
    modelled: np.ndarray
    first_index: np.ndarray
    first_mean: np.ndarray
    first_cov: np.ndarray
    feet: tuple[int, ...] = ()
    contact_height: float = 0.05
    contact_speed: float = 0.35
    foot_rest_height: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stride_gain: float = 1.0
    root_grip: float = 1.0
    header: dict[str, Any] = field(default_factory=dict, compare=False)
    source: str = ""
    phase: PhaseSpec | None = None
    reference: np.ndarray | None = None
    floor: np.ndarray | None = None
    #: the plans this model is sampled with, per (threads, backend) (``Plan.for_model``); not
    #: an argument, so ``dataclasses.replace`` gives a changed model an empty cache
    plans: dict[tuple[int, str], Any] = field(default_factory=dict, init=False, compare=False,
                                              repr=False)

    @property
    def n_joints(self) -> int:
        return self.skeleton.n_joints

    @property
    def dynamics(self) -> str:
        """``"phase"`` (the phase model, ``phase_state.py``) or ``"paper"`` (equation (2))."""
        return "paper" if self.phase is None else "phase"
