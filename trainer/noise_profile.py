"""How a unit's innovations spread along the action: the phase profile of the phase model's noise.

The takes' one-step errors are far from homoscedastic in phase: a jump's legs and spine move
next to nothing while the actor stands and most of their errors come at take-off and landing,
and a walk's knees and ankles err most at heel strike and push-off. A draw of one spread for
every phase makes a standing variant shuffle and fidget while its take-off is too tame.

The profile is the log variance of a unit's standardised one-step errors as a function of
phase, on the cycle's own basis (``runtime.cycle.basis``), fitted by maximum likelihood: the
errors e_t (P outputs) of frame t are taken as normal with variance exp(f(phi_t)),
f = basis(phi) c, so c minimises

    sum_t sum_p [e_tp^2 exp(-f_t) + f_t] + lambda/2 c^T diag(pen) c

(the roughness penalty of ``phase_dataset.fit_cycle``, so the profile is as smooth over phase
as the mean cycle), by Newton's method. The constant is then set so that the mean of exp(f)
over the takes' frames is 1: the profile shapes the spread along the action, the unit's
``scale`` keeps its overall level. The runtime draws with ``scale`` times
exp(f(phi) / 2), f clipped to ``cycle.PROFILE_LOG_BOUNDS`` (``runtime.cycle.profile_factor``).

Letters: T frames, P outputs, B basis functions.
"""

from __future__ import annotations

import numpy as np

from varimo.runtime import cycle as cy

from .phase_dataset import ROUGHNESS

__all__ = ["fit_profile"]

#: Newton iterations at most; the objective is convex and smooth, a few usually suffice
MAX_NEWTON = 50


def _penalty(kind: str, harmonics: int) -> np.ndarray:
    k = np.arange(1, harmonics + 1, dtype=float) ** 4
    return np.concatenate([[0.0], k, k]) if kind == cy.CYCLIC else np.concatenate([[0.0], k])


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
    # the P outputs of a frame are one observation each of the frame's variance
    lam = ROUGHNESS * len(b) * _penalty(kind, harmonics) / errors.shape[1]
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
    return c
