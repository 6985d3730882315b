"""The floor profiles (``trainer/floor_profile.py``): known answers on synthetic foot heights.

A one-shot action whose feet stand (lower foot 1 cm above rest) for its first and last thirds
and fly (30 cm) in between: the share of frames on the floor reads about 1 and 0 there, and
the standing height 1 cm; a foot that stands but slides reads as not in contact, and the
figure as not standing.
Tolerances: 0.15 on the shares where they are constant for a third of
the action (the smooth basis rings near the steps, so the points checked keep 0.3 rad from
them), 2 mm on the height (the fit sees only the standing frames, all at 1 cm).
"""

from __future__ import annotations

import numpy as np

from varimo.runtime import cycle as cy
from varimo.trainer.floor_profile import fit_floor, rest_heights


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
