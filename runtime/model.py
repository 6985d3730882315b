"""A trained varimo model in memory, and ``load`` (NumPy only).

The model holds the skeleton, the feature specification and one SLFM predictor per unit and per
case of equation (2) (its fields: ``model_data.ModelData``). ``Model.sample`` synthesises
variants frame by frame (``clips.sample``); ``load`` reads and checks a model file.

Letters: V variants, F frames, J joints, P outputs, K first-frame entries.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import features as ft
from .clips import Variants, sample
from .cycle import CYCLIC, ENDS, ONESHOT, PROFILE_MAX, Clock, Cycle, n_basis
from .errors import FormatError
from .model_data import ModelData, UnitModel
from .model_file import MAX_ABS_VALUE, HeaderReader, check_values, read_model_file
from .partitions import PARTITIONS, ROOT
from .phase_state import PHASE_CASE, PhaseSpec
from .predictor import SLFMPredictor
from .skeleton import Skeleton

__all__ = ["FPS_RANGE", "MAX_OFFSET_M", "MAX_SPEED", "METERS_PER_UNIT", "MIN_SCALE", "Model",
           "UnitModel", "load", "model_from_file_data", "skeleton_to_json"]

#: plausible values a later step divides by or scales with (docs/model-format.md, "Limits"):
#: frame rates of captures and games; metres per source unit (mm to km); offsets, contact
#: heights and rest heights in metres; contact speeds in m/s; the smallest standardisation
#: scale or length scale (the sampler divides by them)
FPS_RANGE = (1.0, 1000.0)
METERS_PER_UNIT = (1e-6, 1e3)
MAX_OFFSET_M = 100.0
MAX_SPEED = 100.0
MIN_SCALE = 1e-12
#: a stored reference quaternion's norm may differ from 1 by this (float64 rounding of a
#: normalised eigenvector is 1e-16; a quaternion off by more would shear the joint)
REFERENCE_TOL = 1e-9


@dataclass(frozen=True)
class Model(ModelData):
    """A trained model (the fields of ``ModelData``) with the clip front end. Build one with
    ``load(path)`` (or the trainer)."""

    def sample(self, n_variants: int = 1, n_frames: int = 240, seed: int = 0,
               variation: float = 1.0, backend: str | None = "auto", **kw: Any) -> Variants:
        """Synthesise ``n_variants`` variants of ``n_frames`` frames.

        Returns ``Variants`` (a named tuple ``(root_translation (V, F, 3), rotations
        (V, F, J, 4))`` with ``.motions()``). ``variation`` scales every predictive spread
        (0 gives the mean motion). The same seed gives the same variants, and a phase model's
        variants are the frames a ``Crowd`` of the same seed streams. ``backend`` is
        ``"auto"`` (the compiled one when Numba is installed), ``"numpy"`` or ``"compiled"``;
        the plan is built on the first call for each and kept. Extra keywords go to
        ``clips.sample`` (start positions and headings, feet, smoothing).
        """
        return sample(self, n_variants, n_frames, seed=seed, variation=variation,
                      backend=backend, **kw)


def skeleton_to_json(s: Skeleton) -> dict[str, Any]:
    return {"names": list(s.names), "parents": [int(p) for p in s.parents],
            "channels": [list(c) for c in s.channels], "source_unit": s.source_unit,
            "meters_per_unit": float(s.meters_per_unit), "up_axis": s.up_axis}


def _skeleton_from(r: HeaderReader, h: dict[str, Any]) -> Skeleton:
    names = r.field(h, "names", list, "skeleton")
    parents = r.field(h, "parents", list, "skeleton")
    j = len(names)
    for key in ("offsets", "end_site_offsets"):
        # metres from the parent: exports, foot locking and IK multiply them
        r.array(f"skeleton/{key}", (None, 3), bound=MAX_OFFSET_M)
    try:
        return Skeleton(
            names=names, parents=parents, offsets=r.array("skeleton/offsets", (j, 3)),
            end_site_parents=r.array("skeleton/end_site_parents", (None,), "i"),
            end_site_offsets=r.array("skeleton/end_site_offsets", (None, 3)),
            channels=tuple(tuple(c) for c in r.field(h, "channels", list, "skeleton")),
            source_unit=str(r.field(h, "source_unit", str, "skeleton")),
            meters_per_unit=r.number(h, "meters_per_unit", "skeleton", *METERS_PER_UNIT),
            up_axis=str(r.field(h, "up_axis", str, "skeleton")))
    except FormatError:
        raise  # already names the file and the field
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
    fps = r.number(header, "fps", "header", *FPS_RANGE)
    feats = r.field(header, "features", dict, "header")
    if r.field(feats, "root_dims", int, "features") != ft.ROOT_DIMS:
        raise r.fail(f"features.root_dims must be {ft.ROOT_DIMS}")
    labels = r.field(header, "partitions", list, "header")
    if len(labels) != j or any(p not in PARTITIONS + (ROOT,) for p in labels):
        raise r.fail(f"header field partitions must list {j} names from {PARTITIONS + (ROOT,)}")
    dyn = r.field(header, "dynamics", dict, "header") if header.get("version") != 1 else {
        "kind": "paper"}
    kind = r.field(dyn, "kind", str, "dynamics")
    if kind not in ("paper", "phase"):
        raise r.fail(f"header field dynamics.kind must be 'paper' or 'phase'; got {kind!r}")
    phase = kind == "phase"
    cases_ok = (PHASE_CASE,) if phase else ft.CASES
    hist = 2 * (2 * dc + 3) if phase else 3 * ds
    spec = _phase_spec(r, dyn, dc) if phase else None
    units = []
    seen: set[int] = set()
    for k, u in enumerate(r.field(header, "units", list, "header")):
        where = f"units[{k}]"
        unit = r.field(u, "unit", int, where)
        if not 0 <= unit < j:
            raise r.fail(f"{where}.unit {unit} is not a joint index (0..{j - 1})")
        if unit in seen:
            raise r.fail(f"{where}.unit {unit} repeats a unit listed before it")
        seen.add(unit)
        outputs = r.array(f"u{unit}/outputs", (None,), "i").astype(np.int64)
        s = ft.config_slice(unit)
        if outputs.size == 0 or outputs.min() < s.start or outputs.max() >= s.stop:
            raise r.fail(f"array u{unit}/outputs must index config entries {s.start}..{s.stop-1}")
        preds: dict[int, SLFMPredictor] = {}
        inputs: dict[int, np.ndarray] = {}
        for case in r.field(u, "cases", list, where):
            if case not in cases_ok or isinstance(case, bool):
                raise r.fail(f"{where}.cases has {case!r}; cases are {cases_ok}")
            prefix = f"u{unit}/c{case}/"
            d = {n[len(prefix):]: a for n, a in arrays.items() if n.startswith(prefix)}
            idx = r.array(prefix + "inputs", (None,), "i").astype(np.int64)
            if idx.size and (idx.min() < 0 or idx.max() >= hist):
                raise r.fail(f"array {prefix}inputs indexes outside the history (0..{hist - 1})")
            p = _predictor(r, prefix, d)
            if p.n_inputs != idx.size or p.n_outputs != outputs.size:
                raise r.fail(f"predictor {prefix[:-1]} maps {p.n_inputs} inputs to "
                             f"{p.n_outputs} outputs; the unit has {idx.size} and {outputs.size}")
            preds[int(case)] = p
            inputs[int(case)] = idx
        if phase and not preds:
            raise r.fail(f"{where} of a phase model has no predictor")
        extra = _phase_unit(r, unit, outputs.size, spec) if spec is not None else {}
        units.append(UnitModel(unit, skel.names[unit], outputs,
                               r.joints(u, "ancestors", where, j),
                               r.joints(u, "parents", where, j), preds, inputs, **extra))
    first_index = r.entries("first/index", dc)
    k = first_index.size
    feet_h = r.field(header, "feet", dict, "header")
    feet = r.joints(feet_h, "joints", "feet", j)
    return Model(
        skeleton=skel, fps=fps, partitions=tuple(labels), units=tuple(units),
        config_mean=r.array("config_mean", (dc,)), modelled=r.array("modelled", (dc,), "i") > 0,
        first_index=first_index, first_mean=r.array("first/mean", (k,)),
        first_cov=r.covariance("first/cov", k), feet=feet,
        contact_height=r.number(feet_h, "contact_height", "feet", 0.0, MAX_OFFSET_M),
        contact_speed=r.number(feet_h, "contact_speed", "feet", 0.0, MAX_SPEED),
        foot_rest_height=r.array("feet/rest_height", (len(feet),), bound=MAX_OFFSET_M),
        stride_gain=_feet_factor(r, feet_h, "stride_gain", 0.5, 2.0),
        root_grip=_feet_factor(r, feet_h, "root_grip", 0.0, 1.0),
        header=header, source=str(path), phase=spec,
        reference=_reference(r, j), floor=_floor(r, spec, len(feet)))


def _reference(r: HeaderReader, j: int) -> np.ndarray | None:
    """The optional reference rotations (J, 4): unit quaternions (to rounding)."""
    name = "config/reference"
    if name not in r.arrays:
        return None
    a = r.array(name, (j, 4), bound=1.0 + REFERENCE_TOL)
    if np.any(np.abs(np.linalg.norm(a, axis=-1) - 1.0) > REFERENCE_TOL):
        raise r.fail(f"array {name!r} must hold unit quaternions (norm 1 within "
                     f"{REFERENCE_TOL:g})")
    return a


def _predictor(r: HeaderReader, prefix: str, d: dict[str, np.ndarray]) -> SLFMPredictor:
    """The SLFM of ``prefix``, with the values its algebra divides by or exponentiates
    checked: scales and length scales positive, noise non-negative, the form's signs."""
    try:
        p = SLFMPredictor.from_arrays(d)
    except ValueError as exc:
        raise r.fail(f"predictor {prefix[:-1]}: {exc}") from None
    for key in ("W", "noise", "Z", "R", "B", "mw", "x_mean", "y_mean"):
        check_values(r, prefix + key, getattr(p, key))
    for key in ("lengthscales", "x_scale", "y_scale"):
        check_values(r, prefix + key, getattr(p, key), MIN_SCALE, MAX_ABS_VALUE)
    if p.noise.min(initial=0.0) < 0:
        raise r.fail(f"array {prefix}noise must be >= 0")
    if (float(p.s_K), float(p.s_V)) not in ((1.0, 1.0), (0.0, -1.0)):
        raise r.fail(f"arrays {prefix}s_K and s_V must be (1, 1) (sparse) or (0, -1) (exact)")
    return p


def _feet_factor(r: HeaderReader, feet: dict[str, Any], key: str, lo: float, hi: float
                 ) -> float:
    """The planted root's factor ``key`` of the header's feet (``stride_gain``,
    ``root_grip``), in [lo, hi]; 1 in files from before it was measured."""
    if key not in feet:
        return 1.0
    value = float(r.field(feet, key, (int, float), "feet"))
    if not lo <= value <= hi:  # a NaN too
        raise r.fail(f"header field feet.{key} must be in [{lo:g}, {hi:g}]; got {value}")
    return value


def _floor(r: HeaderReader, spec: PhaseSpec | None, n_feet: int) -> np.ndarray | None:
    """A phase model's optional floor profiles (format 5 on; ``floor.py``)."""
    if spec is None or "feet/floor" not in r.arrays:
        return None
    c = spec.cycle
    return r.array("feet/floor", (2 + n_feet, n_basis(c.kind, c.harmonics)),
                   bound=MAX_OFFSET_M)


def _phase_unit(r: HeaderReader, unit: int, p: int, spec: PhaseSpec) -> dict[str, Any]:
    rho = r.array(f"u{unit}/rho", (p,))
    if np.any(rho < 0) or np.any(rho >= 1):
        raise r.fail(f"array u{unit}/rho must lie in [0, 1)")
    scale = r.array(f"u{unit}/scale", (p,))
    if np.any(scale <= 0) or np.any(scale > 10):
        raise r.fail(f"array u{unit}/scale must lie in (0, 10]")
    limit = r.array(f"u{unit}/guard_limit", (p,))
    if np.any(limit <= 0):
        raise r.fail(f"array u{unit}/guard_limit must be positive")
    cap = float(r.array(f"u{unit}/cov_cap", ()))
    if not cap > 0:
        raise r.fail(f"array u{unit}/cov_cap must be positive; got {cap}")
    step = None
    if f"u{unit}/guard_step" in r.arrays:  # format 4 on
        step = r.array(f"u{unit}/guard_step", (p,))
        if np.any(step <= 0):
            raise r.fail(f"array u{unit}/guard_step must be positive")
    profile = None
    if f"u{unit}/profile" in r.arrays:  # format 5 on
        c = spec.cycle
        profile = r.array(f"u{unit}/profile", (n_basis(c.kind, c.harmonics),), bound=PROFILE_MAX)
    return {"rho": rho, "scale": scale, "whiten": r.array(f"u{unit}/guard_whiten", (p, p)),
            "unwhiten": r.array(f"u{unit}/guard_unwhiten", (p, p)), "limit": limit,
            "cov_cap": cap, "step": step, "profile": profile}


def _phase_spec(r: HeaderReader, dyn: dict[str, Any], dc: int) -> PhaseSpec:
    """The phase model's cycle, clock and start distribution, checked."""
    kind = r.field(dyn, "phase", str, "dynamics")
    if kind not in (CYCLIC, ONESHOT):
        raise r.fail(f"header field dynamics.phase must be {CYCLIC!r} or {ONESHOT!r}")
    h = r.field(dyn, "harmonics", int, "dynamics")
    if not 0 <= h <= 64:
        raise r.fail(f"header field dynamics.harmonics must be 0..64; got {h}")
    reversion = float(r.field(dyn, "reversion_s", (int, float), "dynamics"))
    if not (np.isfinite(reversion) and reversion >= 0):
        raise r.fail(f"header field dynamics.reversion_s must be >= 0; got {reversion}")
    c = r.field(dyn, "clock", dict, "dynamics")
    vals = {k: float(r.field(c, k, (int, float), "dynamics.clock")) for k in
            ("log_rate_mean", "log_rate_sd", "within_sd", "within_tau_s", "log_rate_min",
             "log_rate_max")}
    if not all(np.isfinite(v) and -10 < v < 10 for v in vals.values()):
        raise r.fail("header field dynamics.clock has a value out of range (-10, 10)")
    if not vals["log_rate_min"] <= vals["log_rate_mean"] <= vals["log_rate_max"]:
        raise r.fail("header field dynamics.clock needs log_rate_min <= log_rate_mean <= "
                     "log_rate_max")
    if min(vals["log_rate_sd"], vals["within_sd"], vals["within_tau_s"]) < 0:
        raise r.fail("header fields dynamics.clock spreads and time constant must be >= 0")
    end = r.field(c, "end", str, "dynamics.clock")
    if end not in ENDS:
        raise r.fail(f"header field dynamics.clock.end must be one of {ENDS}; got {end!r}")
    index = r.entries("start/index", dc)
    texture = r.array("texture/std", (dc,)) if "texture/std" in r.arrays else np.zeros(dc)
    if np.any(texture < 0) or np.any(texture > 1):
        raise r.fail("array texture/std must lie in [0, 1]")
    return PhaseSpec(Cycle(kind, h, r.array("cycle/coef", (n_basis(kind, h), dc))),
                     Clock(kind, end=end, **vals), index,
                     r.covariance("start/cov", index.size), reversion, texture)


def load(path: str | Path) -> Model:
    """Load and validate a model file written by ``varimo train``."""
    header, arrays = read_model_file(path)
    try:
        return model_from_file_data(path, header, arrays)
    except FormatError:
        raise
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise FormatError(path, None, f"invalid model file: {exc}") from None
