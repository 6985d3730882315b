"""Where in the action a foot is on the floor, and how high the lower foot sits there.

The phase model samples the root's height with the root's unit and the legs with their own,
and nothing ties the two: a standing variant's residuals put both feet centimetres above the
floor or below it, so the foot lock, which needs a foot near the floor, never takes hold and
the feet hover and drift. The takes say, phase by
phase, how often they stand on their feet and how high the lower foot is then; the runtime
(``runtime/floor.py``) moves a planted variant's root by the difference where the takes stand.

The same holds for each foot: where the takes stand on it, a variant's foot drifts at a few
tenths of a metre per second, too fast for the lock's speed test, and the lock lets it glide;
the runtime takes such a foot as standing whatever its speed.

Profiles on the cycle's basis (``runtime.cycle.basis``), least squares with the mean
cycle's roughness penalty (``phase_dataset.fit_cycle``): row 2 + k the share of the takes'
frames on which foot k is in contact (within ``contact_height`` of its rest height and slower
than ``contact_speed`` over the ground), row 0 the share on which every foot is (they stand),
row 1 the lower foot's height above its rest height on those frames.

Letters: F frames, K feet, B basis functions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from varimo.runtime import cycle as cy
from varimo.runtime.kinematics import forward_kinematics
from varimo.runtime.skeleton import Motion, Skeleton

from .phase_dataset import ROUGHNESS

__all__ = ["fit_floor", "foot_tracks", "rest_heights"]


def foot_tracks(skeleton: Skeleton, motions: Sequence[Motion], feet: Sequence[int]
                ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Heights (F, K) and ground speeds (F, K) (m/s, central differences) of the foot joints
    ``feet`` over each of ``motions``."""
    heights, speeds = [], []
    for m in motions:
        p = forward_kinematics(skeleton, m.rotations, m.root_translation)[0][:, list(feet)]
        heights.append(p[..., 1])
        g = p[..., [0, 2]]
        v = np.gradient(g, axis=0) * m.fps if len(g) > 1 else np.zeros_like(g)
        speeds.append(np.linalg.norm(v, axis=-1))
    return heights, speeds


def rest_heights(heights: Sequence[np.ndarray]) -> np.ndarray:
    """Height of each foot joint when it rests on the floor (K,): the 5th percentile of its
    height over the (levelled) takes."""
    return np.percentile(np.concatenate(list(heights)), 5, axis=0)


def _smooth_fit(b: np.ndarray, y: np.ndarray, w: np.ndarray, pen: np.ndarray) -> np.ndarray:
    """Weighted least squares of ``y`` on basis rows ``b`` with the roughness penalty."""
    bw = b * w[:, None]
    return np.linalg.solve(bw.T @ b + ROUGHNESS * max(float(w.sum()), 1.0) * np.diag(pen),
                           bw.T @ y)


def fit_floor(heights: Sequence[np.ndarray], speeds: Sequence[np.ndarray],
              phases: Sequence[np.ndarray], kind: str, harmonics: int, contact_height: float,
              contact_speed: float) -> np.ndarray:
    """The floor profiles (2 + K, B) (module docstring) of the takes' foot heights above their
    rest heights ``heights`` (F, K) and ground ``speeds`` (F, K) per take at the phases
    ``phases`` (F,) of its frames."""
    b = cy.basis(kind, harmonics, np.concatenate(list(phases)))
    h = np.concatenate(list(heights))
    low = h.min(axis=1)
    stands = ((h < contact_height) & (np.concatenate(list(speeds)) < contact_speed))
    # standing still on every foot, not just a foot down: a walk always has one on the floor,
    # and its lock and stance step already keep that one there
    on = stands.all(axis=1).astype(float)
    k = np.arange(1, harmonics + 1, dtype=float) ** 4
    pen = np.concatenate([[0.0], k, k]) if kind == cy.CYCLIC else np.concatenate([[0.0], k])
    ones = np.ones_like(on)
    share = _smooth_fit(b, on, ones, pen)
    height = _smooth_fit(b, np.where(on > 0, low, 0.0), on, pen) if on.any() else np.zeros(
        len(pen))
    feet = [_smooth_fit(b, stands[:, k].astype(float), ones, pen) for k in range(h.shape[1])]
    return np.stack([share, height, *feet])
