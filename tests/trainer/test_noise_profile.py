"""The noise profile's fit (``trainer/noise_profile.py``): known answers on synthetic errors.

Errors are drawn normal with a known log variance f(phi); the maximum-likelihood fit on the
cycle's basis recovers f up to its normalising constant. Tolerance 0.06 in log variance: with
T P = 240 000 squared errors and B = 17 coefficients the estimate's standard error at a phase
is sqrt(2 B / (T P)) = 0.012 (the largest of 50 correlated grid points about 3.5 of them), and
the roughness penalty shrinks the low harmonics used here by well under 1 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from varimo.runtime import cycle as cy
from varimo.trainer.noise_profile import fit_profile

TOL = 0.06


def _draw(kind: str, f, seed: int = 0, T: int = 80000, P: int = 3):
    rng = np.random.default_rng(seed)
    span = 2 * np.pi if kind == cy.CYCLIC else np.pi
    phase = rng.uniform(0, span, T)
    e = rng.standard_normal((T, P)) * np.exp(0.5 * f(phase))[:, None]
    return e, phase, span


@pytest.mark.parametrize("kind,f", [
    (cy.CYCLIC, lambda p: 1.0 * np.cos(p) + 0.5 * np.sin(2 * p)),
    (cy.ONESHOT, lambda p: 2.0 * np.cos(p) - 0.7 * np.cos(3 * p)),
])
def test_the_fit_recovers_a_known_log_variance_up_to_its_constant(kind, f) -> None:
    e, phase, span = _draw(kind, f)
    c = fit_profile(e, phase, kind, 8)
    assert c.shape == (cy.n_basis(kind, 8),)
    grid = np.linspace(0, span, 50)
    got = cy.basis(kind, 8, grid) @ c
    want = f(grid)
    # the constant: the mean of exp(f) over the fitted frames is 1
    fitted = cy.basis(kind, 8, phase) @ c
    np.testing.assert_allclose(np.mean(np.exp(fitted)), 1.0, rtol=1e-9)
    off = np.log(np.mean(np.exp(f(phase))))
    np.testing.assert_allclose(got, want - off, atol=TOL)


def test_errors_of_one_spread_give_a_flat_profile() -> None:
    e, phase, span = _draw(cy.CYCLIC, lambda p: 0.0 * p, seed=1)
    c = fit_profile(e * 3.0, phase, cy.CYCLIC, 8)
    grid = np.linspace(0, span, 50)
    assert np.abs(cy.basis(cy.CYCLIC, 8, grid) @ c).max() < TOL


def test_without_frames_the_profile_is_flat() -> None:
    c = fit_profile(np.zeros((0, 3)), np.zeros(0), cy.ONESHOT, 4)
    assert np.array_equal(c, np.zeros(5))


def test_a_phase_without_any_error_stays_finite() -> None:
    # errors of exactly 0 over half the action: the likelihood would send f there to -inf;
    # the penalty and the runtime's clip keep it finite
    rng = np.random.default_rng(2)
    phase = rng.uniform(0, np.pi, 4000)
    e = rng.standard_normal((4000, 2)) * (phase > np.pi / 2)[:, None]
    c = fit_profile(e, phase, cy.ONESHOT, 8)
    assert np.isfinite(c).all()
    f = cy.profile_factor(cy.ONESHOT, c[None], np.cos(phase), np.sin(phase))
    lo, hi = np.exp(0.5 * np.array(cy.PROFILE_LOG_BOUNDS))
    assert f.min() >= lo - 1e-15 and f.max() <= hi + 1e-12
    assert f[phase < 0.3].mean() < 0.5 < 1.0 < f[phase > 2.0].mean()
