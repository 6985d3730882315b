"""The planted root's move to the floor (``runtime/floor.py``): known answers.

Exact arithmetic on a few values, so tolerances are rounding (1e-12 on metres).
"""

from __future__ import annotations

import numpy as np

from varimo.runtime import cycle as cy
from varimo.runtime.floor import Floor

TOL = 1e-12


def _floor(share: float, height: float, band: float = 0.1) -> Floor:
    coef = np.zeros((2, cy.n_basis(cy.ONESHOT, 2)))
    coef[:, 0] = share, height  # constant profiles: the first basis function is 1
    return Floor(cy.ONESHOT, coef, (1, 2), np.array([0.05, 0.04]), band)


def _pos(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    pos = np.zeros((len(left), 3, 3))
    pos[:, 1, 1], pos[:, 2, 1] = left, right
    return pos


def _g(d: float, band: float = 0.1) -> float:
    return float(np.exp(-(d / band) ** 2))


def test_the_lower_foot_goes_to_the_takes_height_where_they_stand() -> None:
    f = _floor(1.0, 0.01)
    pos = _pos(np.array([0.05 + 0.07, 0.05 - 0.03, 0.05 + 0.5]),
               np.array([0.04 + 0.09, 0.04 + 0.02, 0.04 + 0.6]))
    got = f.shift(f.profiles(np.full(3, 1.0)), pos)
    # 7 cm up: 6 cm above the takes' 1 cm; 3 cm below: 4 cm too low; 50 cm up: in the air
    np.testing.assert_allclose(got, [0.06 * _g(0.06), -0.04 * _g(0.04), 0.49 * _g(0.49)],
                               atol=TOL)
    assert got[2] < 1e-10


def test_the_shift_fades_with_the_share() -> None:
    pos = _pos(np.array([0.05 + 0.05]), np.array([1.0]))
    full = 0.05 * _g(0.05)

    def shift(share: float) -> float:
        f = _floor(share, 0.0)
        return float(f.shift(f.profiles(np.ones(1)), pos)[0])

    np.testing.assert_allclose([shift(1.0), shift(0.75)], [full, full / 2], atol=TOL)
    assert shift(0.5) == 0.0  # half the takes in the air


def test_the_shown_foot_never_rises_much_faster_than_the_sampled_one() -> None:
    d = np.linspace(0.0, 0.6, 6001)
    pos = _pos(0.05 + d, np.full_like(d, 1.0))
    f = _floor(1.0, 0.0)
    shown = d - f.shift(f.profiles(np.ones_like(d)), pos)
    slope = np.diff(shown) / np.diff(d)
    assert slope.min() > -1e-9 and slope.max() < 1.45  # the docstring's bound


def test_an_agents_shift_does_not_depend_on_the_others() -> None:
    rng = np.random.default_rng(0)
    f = _floor(0.9, 0.01)
    pos = rng.uniform(0, 0.2, (64, 3, 3))
    phase = rng.uniform(0, np.pi, 64)
    all_ = f.shift(f.profiles(phase), pos)
    one = np.array([f.shift(f.profiles(phase[k:k + 1]), pos[k:k + 1])[0] for k in range(64)])
    assert np.array_equal(all_, one)


def test_a_foot_stands_where_nine_in_ten_of_the_takes_frames_have_it_in_contact() -> None:
    coef = np.zeros((4, cy.n_basis(cy.ONESHOT, 2)))
    coef[2:, 0] = [0.95, 0.5]
    coef[3, 1] = 0.45  # the second foot: 0.95 at phase 0, 0.05 at pi
    f = Floor(cy.ONESHOT, coef, (1, 2), np.array([0.05, 0.04]), 0.1)
    got = f.stands(f.profiles(np.array([0.0, np.pi])))
    assert got.tolist() == [[True, True], [True, False]]


def test_a_floor_that_never_acts_is_dropped(sample_model) -> None:
    """A walk's takes never stand still on every foot, nor nine in ten of them on one foot:
    its floor would shift nothing and hold nothing, so the crowd skips it."""
    from dataclasses import replace

    assert sample_model.floor is not None and Floor.of(sample_model) is None
    standing = sample_model.floor.copy()
    standing[0] = 0.0
    standing[0, 0] = 1.0  # stands at every phase
    assert Floor.of(replace(sample_model, floor=standing)) is not None
