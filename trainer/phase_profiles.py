"""Profiles over phase that the phase model's runtime reads, fitted on the takes.

Both lie on the mean cycle's basis (``runtime.cycle.basis``) with its roughness penalty
(``phase_dataset.roughness_penalty``), so they are as smooth over phase as the mean cycle.

**How the innovations spread along the action** (``fit_profile``, ``u{j}/profile``). The
takes' one-step errors are far from homoscedastic in phase: a jump's legs and spine move next
to nothing while the actor stands and err most at take-off and landing, a walk's knees and
ankles at heel strike and push-off, and a draw of one spread at every phase makes a standing
variant shuffle and fidget while its take-off is too tame. The profile is the log variance of
a unit's standardised one-step errors over phase, fitted by maximum likelihood: the errors
e_t (P outputs) of frame t are taken as normal with variance exp(f(phi_t)), f = basis(phi) c,
so c minimises

    sum_t sum_p [e_tp^2 exp(-f_t) + f_t] + lambda/2 c^T diag(pen) c

by Newton's method; then the constant is set so that exp(f) averages 1 over the takes'
frames: the profile shapes the spread along the action, the unit's ``scale`` keeps its level.
The runtime draws with ``scale`` times exp(f(phi) / 2), f clipped to
``cycle.PROFILE_LOG_BOUNDS`` (``runtime.cycle.profile_factor``).

**Where the feet stand** (``fit_floor``, ``feet/floor``). The root's height and the legs are
sampled by different units and nothing ties them: a standing variant's residuals put both
feet centimetres above the floor or below it, so the foot lock, which needs a foot near the
floor, never takes hold and the feet hover and drift; and where the takes stand on a foot, a
variant's foot drifts too fast for the lock's speed test. The profiles, least squares: row
2 + k the share of the takes' frames on which foot k is in contact (within ``contact_height``
of its rest height and slower than ``contact_speed`` over the ground), row 0 the share on which
every foot is (they stand), row 1 the lower foot's height above its rest height on those
frames. The runtime (``runtime/floor.py``) moves a planted variant's root to the floor where
the takes stand and tells the lock which feet stand.

Letters: T frames, P outputs, K feet, B basis functions.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from varimo.runtime import cycle as cy
from varimo.runtime.kinematics import forward_kinematics
from varimo.runtime.skeleton import Motion, Skeleton

from .phase_dataset import ROUGHNESS, roughness_penalty

__all__ = ["MAX_NEWTON", "fit_floor", "fit_profile", "foot_tracks", "rest_heights"]


#: Newton iterations at most; the objective is convex and smooth, a few usually suffice
MAX_NEWTON = 50


def _objective(c: np.ndarray, b: np.ndarray, v: np.ndarray, lam: np.ndarray) -> float:
    f = b @ c
    with np.errstate(over="ignore", invalid="ignore"):  # a trial step too far reads inf
        return float(np.sum(v * np.exp(-f) + f) + 0.5 * c @ (lam * c))


def fit_profile(errors: np.ndarray, phase: np.ndarray, kind: str, harmonics: int
                ) -> np.ndarray:
    """Coefficients (B,) of the log-variance profile of standardised one-step ``errors``
    (T, P) at ``phase`` (T,) (module docstring); a flat profile (zeros) without frames."""
    errors = np.asarray(errors, dtype=float)
    nb = cy.n_basis(kind, harmonics)
    c = np.zeros(nb)
    if errors.size == 0:
        return c
    b = cy.basis(kind, harmonics, np.asarray(phase, dtype=float))
    v = np.mean(errors ** 2, axis=1)
    # a spread below the least the runtime draws with (cycle.PROFILE_LOG_BOUNDS) is read as
    # that least: frames with next to no error would otherwise send f there to -inf
    v = np.maximum(v, float(v.mean()) * np.exp(cy.PROFILE_LOG_BOUNDS[0]))
    # the P outputs of a frame are one observation each of the frame's variance
    lam = ROUGHNESS * len(b) * roughness_penalty(kind, harmonics) / errors.shape[1]
    c[0] = np.log(max(float(v.mean()), 1e-300))
    obj = _objective(c, b, v, lam)
    for _ in range(MAX_NEWTON):
        w = v * np.exp(-(b @ c))
        grad = b.T @ (1.0 - w) + lam * c
        hess = (b * w[:, None]).T @ b + np.diag(lam)
        # a floor on the curvature keeps the step finite where a phase has no error at all
        hess += 1e-9 * max(float(np.trace(hess)), 1.0) * np.eye(nb)
        step = np.linalg.solve(hess, grad)
        t = 1.0
        while t > 1e-6:  # backtracking: the step is taken once it lowers the objective
            trial = c - t * step
            new = _objective(trial, b, v, lam)
            if np.isfinite(new) and new <= obj:
                break
            t *= 0.5
        else:
            break
        done = obj - new < 1e-10 * max(abs(obj), 1.0)
        c, obj = trial, new
        if done:
            break
    f = b @ c
    c[0] -= np.log(np.mean(np.exp(f - f.max()))) + f.max()
    return np.clip(c, -cy.PROFILE_MAX, cy.PROFILE_MAX)  # a file that loads, whatever the takes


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
    pen = roughness_penalty(kind, harmonics)
    ones = np.ones_like(on)
    share = _smooth_fit(b, on, ones, pen)
    height = _smooth_fit(b, np.where(on > 0, low, 0.0), on, pen) if on.any() else np.zeros(
        len(pen))
    feet = [_smooth_fit(b, stands[:, j].astype(float), ones, pen) for j in range(h.shape[1])]
    return np.stack([share, height, *feet])
