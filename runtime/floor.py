"""A planted phase-model variant stands on the floor where the takes do (NumPy only).

The root's height and the legs are sampled by separate units, so where a variant stands its
feet may hover a few centimetres above the floor or sink below it, and the foot lock, which
takes hold of a foot only near the floor, lets them drift. The model file's ``feet/floor``
(``trainer/phase_profiles.py``) says, along the action, how often the takes stand, every foot
in contact (``share``), and how high above its rest height the lower foot is then
(``height``). Each frame
the shown root is moved down by

    shift = w(share) g(d) d,    d = min_k (y_k - rest_k) - height,

y_k the sampled height of foot k: w = clip(2 share - 1, 0, 1) is 1 where every take stands
and 0 where no more than half do (a take-off or a landing whose timing varies between takes
is left as sampled), and g = exp(-(d / band)^2) leaves a foot that is far off the floor
alone (``band``: three times the model's ``contact_height``), so a variant that jumps early is
not pulled down. Its smooth fall keeps the shown foot's height d - shift from rising much
faster than the sampled one as a variant takes off (the slope of d (1 - g) is at most 1.45,
at |d| = 1.22 band; a weight falling linearly to 0 has slope 3 there). Only the shown root
moves, like ``footlock.FootLock.root_from_feet``'s ground step: the model's state, and so
the agent's future, is what it sampled.

Where the takes stand on a foot (its own share, ``STAND_SHARE`` or more of their frames at
that phase), ``stands`` tells the foot lock to take that foot near the floor as in contact
however fast it drifts, as long as its sampled place stays near the lock's anchor
(``footlock.FootLock.apply``). Elementwise over agents.

Letters: N agents, J joints, K feet, G legs of the foot lock, B basis functions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .cycle import CYCLIC, basis, harmonics_of
from .model_data import ModelData

__all__ = ["BAND_HEIGHTS", "STAND_SHARE", "Floor"]

#: the nearness weight's band, in contact heights
BAND_HEIGHTS = 3.0
#: phases at which ``Floor.of`` checks whether a model's profiles ever act, and the margin
#: that covers what a profile of up to 64 harmonics can do between them (|p'| <= H max |p|)
GRID, GRID_MARGIN = 4096, 0.05

#: a foot stands at a phase where at least this share of the takes' frames there have it in
#: contact: the phase alone then says where it is, whatever the sampled foot's speed
STAND_SHARE = 0.9


@dataclass(frozen=True)
class Floor:
    """A model's floor profiles ``coef`` (2 + K, B) on the basis of ``kind``
    (``trainer/phase_profiles.py``), its foot joints ``feet`` (K,), their ``rest`` heights (K,)
    and the ``band`` of the nearness weight."""

    kind: str
    coef: np.ndarray
    feet: tuple[int, ...]
    rest: np.ndarray
    band: float

    @classmethod
    def of(cls, model: ModelData) -> Floor | None:
        """The model's floor, or None: a paper model, a file without ``feet/floor``, or one
        whose profiles never act (a walk: the takes never stand still on every foot, nor nine
        in ten of them on one foot at one phase), which then costs a crowd nothing."""
        if model.phase is None or model.floor is None or not len(model.feet):
            return None
        f = cls(model.phase.cycle.kind, model.floor, tuple(model.feet),
                np.asarray(model.foot_rest_height, dtype=float),
                BAND_HEIGHTS * float(model.contact_height))
        span = 2.0 * np.pi if f.kind == CYCLIC else np.pi
        top = f.profiles(np.linspace(0.0, span, GRID)).max(axis=0)
        # between grid points a profile of H <= 64 harmonics moves by less than the margin
        if top[0] < 0.5 - GRID_MARGIN and (top[2:] < STAND_SHARE - GRID_MARGIN).all():
            return None
        return f

    def profiles(self, phase: np.ndarray) -> np.ndarray:
        """The profiles (N, 2 + K) at ``phase`` (N,): what ``shift`` and ``stands`` read."""
        b = basis(self.kind, harmonics_of(self.kind, self.coef.shape[1]), phase)
        # einsum, as in ``cycle.Cycle.mean``: an agent's values do not depend on the crowd
        return np.einsum("nb,cb->nc", b, self.coef)

    def shift(self, profiles: np.ndarray, pos: np.ndarray) -> np.ndarray:
        """How far (N,) to lower the shown roots of agents with ``profiles`` (N, 2 + K) (at
        their phase) whose sampled heading-frame joint positions are ``pos`` (N, J, 3)
        (module docstring)."""
        share, height = profiles[:, 0], profiles[:, 1]
        w = np.clip(2.0 * share - 1.0, 0.0, 1.0)
        d = np.min(pos[:, list(self.feet), 1] - self.rest, axis=1) - height
        if self.band <= 0:
            return np.zeros_like(d)
        return w * np.exp(-(d / self.band) ** 2) * d

    def kernel_args(self, legs: np.ndarray) -> tuple:
        """``varimo.fast.floor_step``'s arguments after the phase and positions: the profiles'
        series, its kind, the feet (K,), their rest heights, the band, the lock's ``legs``
        (G,) and ``STAND_SHARE``, as the kernel types them."""
        return (np.ascontiguousarray(self.coef, dtype=np.float64), self.kind == CYCLIC,
                np.asarray(self.feet, dtype=np.int64),
                np.ascontiguousarray(self.rest, dtype=np.float64), float(self.band),
                np.asarray(legs, dtype=np.int64), float(STAND_SHARE))

    def plant(self, phase: np.ndarray, pos: np.ndarray, legs: np.ndarray,
              kernel: Callable[..., None] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A planted frame's floor for agents at ``phase`` (N,) with heading-frame joint
        positions ``pos`` (N, J, 3), whose heights are lowered by the shift in place; returns
        the shift (N,) and whether each of the lock's G legs stands (N, G) (``legs`` (G,):
        indices into ``feet``). ``kernel``: the compiled backend's ``varimo.fast.floor_step``,
        else NumPy's."""
        n = len(phase)
        if kernel is not None:
            shift, stands = np.empty(n), np.empty((n, len(legs)), dtype=bool)
            kernel(phase, pos, *self.kernel_args(legs), shift, stands)
            return shift, stands
        profiles = self.profiles(phase)
        shift = self.shift(profiles, pos)
        pos[..., 1] -= shift[:, None]
        return shift, self.stands(profiles)[:, legs]

    @staticmethod
    def stands(profiles: np.ndarray) -> np.ndarray:
        """Whether each foot stands (N, K), from ``profiles`` (N, 2 + K) (module docstring)."""
        return profiles[:, 2:] >= STAND_SHARE
