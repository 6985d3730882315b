"""Whole clips from a model: ``Model.sample`` (NumPy only).

One pipeline for clips and crowds. The frames are the pipeline's (``plan.py``, ``stepper.py``;
``sample_raw`` here); what is done to the feet is chosen by ``feet``:

- ``"plant"``, ``"lock"``, ``"raw"``: the streamed foot handling of ``Crowd`` (``footlock.py``),
  run over the clip one frame at a time, so a clip is bit for bit the frames a ``Crowd`` of the
  same model, seed and options streams (``Crowd(model, n, seed=seed, warmup=0)``);
- ``"clean"``: the paper's section-6 post-processing of whole clips (``postprocess.finish``:
  the offline foot clean-up, and with ``anchor`` the root re-integrated from planted feet).

``smooth`` blends the clips over 20 ms (``postprocess.blend``) afterwards, in either case.
The defaults follow the model: a phase model plants its feet as a crowd does, unsmoothed (its
innovations are already smooth); the paper's model keeps the paper's blending and foot
clean-up.

Letters: V variants, F frames, J joints.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from . import postprocess
from .crowd import FEET, Crowd
from .errors import NumericalError
from .inputs import broadcast, check_memory, first_bad, integer, real, seed_int
from .model_data import ModelData
from .nonfinite import bad_unit
from .plan import Plan
from .random import agent_keys
from .rows import pad
from .skeleton import Motion
from .state import State
from .stepper import step

__all__ = ["FEET_MODES", "Variants", "sample", "sample_raw"]

class Variants(NamedTuple):
    """Sampled variants: root translations (V, F, 3) and local rotations (V, F, J, 4)."""

    root_translation: np.ndarray
    rotations: np.ndarray
    model: ModelData | None = None

    def motions(self, prefix: str = "variant") -> list[Motion]:
        """The variants as Motions on the model's skeleton."""
        if self.model is None:
            raise ValueError("these variants carry no model, so no skeleton")
        return [Motion(self.model.skeleton, self.model.fps, self.root_translation[v],
                       self.rotations[v], name=f"{prefix}_{v:03d}")
                for v in range(self.root_translation.shape[0])]


#: what ``sample(feet=...)`` takes: the crowd's modes and the offline clean-up
FEET_MODES = FEET + ("clean",)


def sample(model: ModelData, n_variants: int, n_frames: int, seed: int = 0,
           variation: float | np.ndarray = 1.0, yaw: float | np.ndarray = 0.0,
           ground: np.ndarray | None = None, first_agent: int = 0,
           feet: str | bool | None = None, smooth: bool | None = None, anchor: bool = False,
           plan: Plan | None = None, on_frame: Callable[[], None] | None = None,
           backend: str | None = "auto") -> Variants:
    """``n_variants`` clips of ``n_frames`` frames (see the module docstring).

    Variant v uses the key of agent ``first_agent + v`` of a crowd seeded with ``seed``, so
    ``sample(..., n_variants=1, first_agent=v)`` reproduces variant v alone. ``feet`` is one
    of ``FEET_MODES`` (True means "clean", False "raw"; None the model's default), ``smooth``
    blends afterwards (None: the model's default), ``anchor`` re-integrates the root from the
    planted feet (``"clean"`` only). ``on_frame`` is called after every synthesised frame
    (a progress bar). ``plan`` defaults to the model's own (``Plan.for_model``, built on the
    first call), for ``backend`` (``"auto"``, ``"numpy"`` or ``"compiled"``; ignored with
    ``plan``).

    Inputs are checked first (``inputs.py``): counts are integers (Python or NumPy) >= 1,
    ``seed`` any integer, ``first_agent`` >= 0, ``variation`` >= 0, every number finite;
    ``TypeError`` or ``ValueError`` names a bad one. One call's output may take at most
    ``inputs.MAX_BYTES`` (2 GiB: variants x frames x (joints x 4 + 3) x 8 bytes); sample larger
    sets in batches (``first_agent``) or stream them with ``Crowd``. A non-finite frame raises
    ``errors.NumericalError`` naming the unit, frame and variant instead of being returned.
    """
    n_variants = integer("n_variants", n_variants, 1)
    n_frames = integer("n_frames", n_frames, 1)
    seed = seed_int(seed)
    first_agent = integer("first_agent", first_agent, 0)
    check_memory(n_variants, n_frames, model.n_joints)
    var = real("variation", variation, 0.0)
    yaw = real("yaw", yaw)
    ground = None if ground is None else real("ground", ground)
    for name, a, shape in (("variation", var, (n_variants,)), ("yaw", yaw, (n_variants,)),
                           ("ground", ground, (n_variants, 2))):
        if a is not None:  # a wrong shape fails here, not mid-pipeline
            broadcast(name, a, shape)
    phase = model.phase is not None
    if feet is None:
        feet = "plant" if phase else "clean"
    elif feet is True or feet is False:
        feet = "clean" if feet else "raw"
    if feet not in FEET_MODES:
        raise ValueError(f"feet must be one of {FEET_MODES} (or True / False); got {feet!r}")
    if anchor and feet != "clean":
        raise ValueError("anchor re-integrates the root of the offline foot clean-up; use it "
                         "with feet='clean'")
    smooth = (not phase) if smooth is None else bool(smooth)
    plan = Plan.for_model(model, 1, backend) if plan is None else plan
    if feet == "clean" or feet == "raw" and not phase:
        trans, rots = sample_raw(model, n_variants, n_frames, seed, var, yaw, ground,
                                 first_agent, plan, on_frame)
        if feet == "clean":
            trans, rots = postprocess.finish(model, trans, rots, smooth, True, anchor)
            smooth = False
    else:
        crowd = Crowd(model, 0, seed=seed, warmup=0, plan=plan, feet=feet)
        ground2 = None if ground is None else np.broadcast_to(
            np.asarray(ground, dtype=float), (n_variants, 2))
        crowd.add(keys=agent_keys(seed, n_variants, first_agent),
                  variation=np.broadcast_to(var, (n_variants,)),
                  positions=np.zeros((n_variants, 2)) if ground2 is None else ground2,
                  headings=yaw)
        trans, rots = crowd.record(n_frames, on_frame)
    if smooth:
        trans, rots = postprocess.blend(trans, rots, model.fps)
    if not (np.isfinite(trans).all() and np.isfinite(rots).all()):  # the post-processing's
        raise NumericalError(_where(model, trans, rots, "post-processed clips"))
    return Variants(trans, rots, model)


def _where(model: ModelData, trans: np.ndarray, rots: np.ndarray, what: str,
           first_frame: int = 0, config: np.ndarray | None = None) -> str:
    """Message for non-finite values in (V, F, ...) arrays: the first variant and frame, and
    the unit the fault came from (``config`` (V, Dc): the newest configs, when known)."""
    v, t = first_bad(trans, rots, axis=1)
    unit = bad_unit(model, None if config is None else config[v], trans[v, t], rots[v, t])
    return (f"non-finite values from {unit} in the {what} at frame {first_frame + t} of "
            f"variant {v}")


def sample_raw(model: ModelData, n_variants: int, n_frames: int, seed: int = 0,
               variation: float | np.ndarray = 1.0, yaw: float | np.ndarray = 0.0,
               ground: np.ndarray | None = None, first_agent: int = 0,
               plan: Plan | None = None, on_frame: Callable[[], None] | None = None,
               backend: str | None = "auto") -> tuple[np.ndarray, np.ndarray]:
    """The model's frames before post-processing: root translations (V, F, 3) and local
    rotations (V, F, J, 4) (``sample(..., feet="raw", smooth=False)``); ``on_frame``
    is called after every frame; ``plan`` and ``backend`` as in ``sample``."""
    plan = Plan.for_model(model, 1, backend) if plan is None else plan
    c = plan.chunk
    keys = pad(agent_keys(seed, n_variants, first_agent), c)
    n = len(keys)
    var = pad(np.broadcast_to(np.asarray(variation, float), (n_variants,)), c)
    yaw = pad(np.broadcast_to(np.asarray(yaw, float), (n_variants,)), c)
    ground = None if ground is None else pad(
        np.broadcast_to(np.asarray(ground, float), (n_variants, 2)), c)
    s = State.start(model, keys, var, yaw, ground)
    trans = np.empty((n, n_frames, 3))
    rots = np.empty((n, n_frames, model.n_joints, 4))
    for t in range(n_frames):
        trans[:, t], _, rots[:, t] = step(plan, s, int(plan.frame_cases(np.array([t]))[0]))
        # once per frame on the whole frame (cheap); the culprit is looked up only on failure
        now = trans[:n_variants, t:t + 1], rots[:n_variants, t:t + 1]
        if not (np.isfinite(now[0]).all() and np.isfinite(now[1]).all()):
            raise NumericalError(_where(model, *now, "model's frames", first_frame=t,
                                        config=s.hist[:n_variants]))
        if on_frame is not None:
            on_frame()
    return trans[:n_variants], rots[:n_variants]
