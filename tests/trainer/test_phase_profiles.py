"""The profiles over phase (``trainer/phase_profiles.py``): known answers on synthetic data.

The noise profile: errors are drawn normal with a known log variance f(phi); the
maximum-likelihood fit on the cycle's basis recovers f up to its normalising constant.
Tolerance 0.06 in log variance: with T P = 240 000 squared errors and B = 17 coefficients the
estimate's standard error at a phase is sqrt(2 B / (T P)) = 0.012 (the largest of 50
correlated grid points about 3.5 of them), and the roughness penalty shrinks the low harmonics
used here by well under 1 %.

The floor profiles: a one-shot action whose feet stand (lower foot 1 cm above rest) for its
first and last thirds and fly (30 cm) in between: the share of frames on the floor reads about
1 and 0 there, and the standing height 1 cm; a foot that stands but slides reads as not in
contact, and the figure as not standing. Tolerances: 0.15 on the shares where they are
constant for a third of the action (the smooth basis rings near the steps, so the points
checked keep 0.3 rad from them), 2 mm on the height (the fit sees only the standing frames,
all at 1 cm).
"""

from __future__ import annotations

import numpy as np
import pytest

from varimo.runtime import cycle as cy
from varimo.trainer.phase_profiles import fit_floor, fit_profile, rest_heights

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
    assert np.isfinite(c).all() and np.abs(c).max() <= cy.PROFILE_MAX  # a file that loads
    f = cy.profile_factor(cy.ONESHOT, c[None], np.cos(phase), np.sin(phase))
    lo, hi = np.exp(0.5 * np.array(cy.PROFILE_LOG_BOUNDS))
    assert f.min() >= lo - 1e-15 and f.max() <= hi + 1e-12
    assert f[phase < 0.3].mean() < 0.5 < 1.0 < f[phase > 2.0].mean()


def test_the_share_and_the_height_of_a_standing_flying_standing_action() -> None:
    phase = np.linspace(0, np.pi, 3000)
    fly = (phase > np.pi / 3) & (phase < 2 * np.pi / 3)
    low = np.where(fly, 0.30, 0.01)
    heights = [np.stack([low, low + 0.02], axis=1)]  # the other foot 2 cm higher
    speeds = [np.stack([np.where(fly, 3.0, 0.0), np.where(phase < 2.75, 0.0, 1.0)], axis=1)]
    coef = fit_floor(heights, speeds, [phase], cy.ONESHOT, 8, 0.05, 0.35)
    assert coef.shape == (4, cy.n_basis(cy.ONESHOT, 8))
    grid = np.array([0.2, 0.6, np.pi / 2, 2.4, 3.1])
    share, height, left, right = coef @ cy.basis(cy.ONESHOT, 8, grid).T
    # standing: every foot in contact, which the sliding foot is not at the end
    np.testing.assert_allclose(share, [1, 1, 0, 1, 0], atol=0.15)
    np.testing.assert_allclose(height[[0, 1, 3]], 0.01, atol=0.002)
    np.testing.assert_allclose(left, [1, 1, 0, 1, 1], atol=0.15)
    np.testing.assert_allclose(right, [1, 1, 0, 1, 0], atol=0.15)  # slides at the end


def test_a_walk_stands_only_in_double_support() -> None:
    phase = np.linspace(0, 4 * np.pi, 4000) % (2 * np.pi)
    left = 0.1 * np.maximum(np.sin(phase), 0)  # each foot swings for half the cycle
    right = 0.1 * np.maximum(-np.sin(phase), 0)
    h = np.stack([left, right], 1)
    coef = fit_floor([h], [np.zeros_like(h)], [phase], cy.CYCLIC, 4, 0.05, 0.35)
    grid = np.linspace(0, 2 * np.pi, 20)
    share, _, lf, rf = coef @ cy.basis(cy.CYCLIC, 4, grid).T
    # both feet within 5 cm only where |sin(phase)| < 0.5: a third of the cycle, about 0 and pi
    mid = np.argmin(np.abs(grid - np.pi / 2))
    assert share[0] > 0.8 and share[mid] < 0.15 and abs(share.mean() - 1 / 3) < 0.1
    # each foot stands where it is within 5 cm of the floor: away from its swing's peak
    assert lf[(grid > 0.8) & (grid < 2.3)].max() < 0.5 < lf[grid > np.pi + 0.3].min()
    assert rf[grid < np.pi - 0.3].min() > 0.5 > rf[(grid > np.pi + 0.8) & (grid < 5.4)].max()


def test_rest_heights_are_the_5th_percentile() -> None:
    h = [np.arange(100.0)[:, None] * [1.0, 2.0]]
    np.testing.assert_allclose(rest_heights(h), np.percentile(h[0], 5, axis=0))
