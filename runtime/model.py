"""A trained varimo model in memory, and ``load`` (NumPy only).

The model holds the skeleton, the feature specification and one SLFM predictor per unit and per
case of equation (2). ``Model.sample`` synthesises variants frame by frame (``sampler``).

Letters: V variants, F frames, J joints, P outputs, K first-frame entries.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import features as ft
from .errors import FormatError
from .model_file import HeaderReader, read_model_file
from .partitions import PARTITIONS, ROOT
from .predictor import SLFMPredictor
from .skeleton import Skeleton


@dataclass(frozen=True)
class UnitModel:
    """One unit's predictors: ``predictors[case]`` with its gather indices ``inputs[case]``
    into the stacked history vector of ``features.stack_history``; ``outputs`` (P,) are the
    config entries it writes. A unit without a case-1 predictor is drawn from the first-frame
    distribution at t = 1 (section 6)."""

    unit: int
    name: str
    outputs: np.ndarray
    ancestors: tuple[int, ...]
    parents: tuple[int, ...]
    predictors: dict[int, SLFMPredictor]
    inputs: dict[int, np.ndarray]


@dataclass(frozen=True)
class Model:
    """A trained model. Build one with ``load(path)`` (or the trainer).

    Attributes:
        skeleton: the joint hierarchy; fps: frames per second of the training takes.
        partitions: per joint, its partition name (``"root"`` for the root).
        units: the predicted units, root first.
        config_mean: (Dc,) training mean of every config entry (held entries stay there).
        modelled: (Dc,) bool, the entries that units predict.
        first_index / first_mean / first_cov: the first-frame distribution (K,), (K,), (K, K)
            of the units without ancestors (section 6).
        feet: foot joints; contact_height / contact_speed: contact thresholds (m, m/s);
            foot_rest_height: (len(feet),) height above the floor of each foot joint at rest.
        header: the file's header (provenance, summary) for ``varimo info``.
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
    header: dict[str, Any] = field(default_factory=dict, compare=False)
    source: str = ""

    @property
    def n_joints(self) -> int:
        return self.skeleton.n_joints

    def sample(self, n_variants: int = 1, n_frames: int = 240, seed: int = 0,
               variation: float = 1.0, **kw: Any):  # -> sampler.Variants
        """Synthesise ``n_variants`` variants of ``n_frames`` frames.

        Returns ``Variants`` (a named tuple ``(root_translation (V, F, 3), rotations
        (V, F, J, 4))`` with ``.motions()``). ``variation`` scales every predictive covariance
        (0 gives the mean motion). The same seed gives the same variants. Extra keywords go to
        ``batched.sample`` (start positions and headings, post-processing): the batched path
        (``sampler.sample`` is its plain reference), whose agents are bit-identical whatever
        the batch they are sampled in.
        """
        from .batched import sample

        return sample(self, n_variants, n_frames, seed=seed, variation=variation, **kw)


def skeleton_to_json(s: Skeleton) -> dict[str, Any]:
    return {"names": list(s.names), "parents": [int(p) for p in s.parents],
            "channels": [list(c) for c in s.channels], "source_unit": s.source_unit,
            "meters_per_unit": float(s.meters_per_unit), "up_axis": s.up_axis}


def _skeleton_from(r: HeaderReader, h: dict[str, Any]) -> Skeleton:
    names = r.field(h, "names", list, "skeleton")
    parents = r.field(h, "parents", list, "skeleton")
    j = len(names)
    try:
        return Skeleton(
            names=names, parents=parents, offsets=r.array("skeleton/offsets", (j, 3)),
            end_site_parents=r.array("skeleton/end_site_parents", (None,), "i"),
            end_site_offsets=r.array("skeleton/end_site_offsets", (None, 3)),
            channels=tuple(tuple(c) for c in r.field(h, "channels", list, "skeleton")),
            source_unit=str(r.field(h, "source_unit", str, "skeleton")),
            meters_per_unit=float(r.field(h, "meters_per_unit", (int, float), "skeleton")),
            up_axis=str(r.field(h, "up_axis", str, "skeleton")))
    except (ValueError, TypeError) as exc:
        raise r.fail(f"skeleton: {exc}") from None


def model_from_file_data(path: str | Path, header: dict[str, Any],
                         arrays: dict[str, np.ndarray]) -> Model:
    """Validate a model file's header and arrays and build the Model."""
    r = HeaderReader(path, header, arrays)
    skel = _skeleton_from(r, r.field(header, "skeleton", dict, "header"))
    j = skel.n_joints
    dc = ft.config_size(j)
    ds = ft.state_size(j)
    fps = float(r.field(header, "fps", (int, float), "header"))
    if not fps > 0:
        raise r.fail(f"header field fps must be positive; got {fps}")
    feats = r.field(header, "features", dict, "header")
    if r.field(feats, "root_dims", int, "features") != ft.ROOT_DIMS:
        raise r.fail(f"features.root_dims must be {ft.ROOT_DIMS}")
    labels = r.field(header, "partitions", list, "header")
    if len(labels) != j or any(p not in PARTITIONS + (ROOT,) for p in labels):
        raise r.fail(f"header field partitions must list {j} names from {PARTITIONS + (ROOT,)}")
    units = []
    for k, u in enumerate(r.field(header, "units", list, "header")):
        where = f"units[{k}]"
        unit = r.field(u, "unit", int, where)
        if not 0 <= unit < j:
            raise r.fail(f"{where}.unit {unit} is not a joint index (0..{j - 1})")
        outputs = r.array(f"u{unit}/outputs", (None,), "i").astype(np.int64)
        s = ft.config_slice(unit)
        if outputs.size == 0 or outputs.min() < s.start or outputs.max() >= s.stop:
            raise r.fail(f"array u{unit}/outputs must index config entries {s.start}..{s.stop-1}")
        preds: dict[int, SLFMPredictor] = {}
        inputs: dict[int, np.ndarray] = {}
        for case in r.field(u, "cases", list, where):
            if case not in ft.CASES:
                raise r.fail(f"{where}.cases has {case!r}; cases are {ft.CASES}")
            prefix = f"u{unit}/c{case}/"
            d = {n[len(prefix):]: a for n, a in arrays.items() if n.startswith(prefix)}
            idx = r.array(prefix + "inputs", (None,), "i").astype(np.int64)
            if idx.size and (idx.min() < 0 or idx.max() >= 3 * ds):
                raise r.fail(f"array {prefix}inputs indexes outside the history (0..{3 * ds - 1})")
            try:
                p = SLFMPredictor.from_arrays(d)
            except ValueError as exc:
                raise r.fail(f"predictor {prefix[:-1]}: {exc}") from None
            if p.n_inputs != idx.size or p.n_outputs != outputs.size:
                raise r.fail(f"predictor {prefix[:-1]} maps {p.n_inputs} inputs to "
                             f"{p.n_outputs} outputs; the unit has {idx.size} and {outputs.size}")
            preds[int(case)] = p
            inputs[int(case)] = idx
        units.append(UnitModel(unit, skel.names[unit], outputs,
                               tuple(r.field(u, "ancestors", list, where)),
                               tuple(r.field(u, "parents", list, where)), preds, inputs))
    first_index = r.array("first/index", (None,), "i").astype(np.int64)
    k = first_index.size
    feet_h = r.field(header, "feet", dict, "header")
    feet = tuple(int(f) for f in r.field(feet_h, "joints", list, "feet"))
    return Model(
        skeleton=skel, fps=fps, partitions=tuple(labels), units=tuple(units),
        config_mean=r.array("config_mean", (dc,)), modelled=r.array("modelled", (dc,), "i") > 0,
        first_index=first_index, first_mean=r.array("first/mean", (k,)),
        first_cov=r.array("first/cov", (k, k)), feet=feet,
        contact_height=float(r.field(feet_h, "contact_height", (int, float), "feet")),
        contact_speed=float(r.field(feet_h, "contact_speed", (int, float), "feet")),
        foot_rest_height=r.array("feet/rest_height", (len(feet),)),
        header=header, source=str(path))


def load(path: str | Path) -> Model:
    """Load and validate a model file written by ``varimo train``."""
    header, arrays = read_model_file(path)
    try:
        return model_from_file_data(path, header, arrays)
    except FormatError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise FormatError(path, None, f"invalid model file: {exc}") from None
