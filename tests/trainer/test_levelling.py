"""Levelling a take whose foot contacts cannot be found (trainer/levelling.py): the floor is put
under its lowest foot points instead of stopping the training, and the report says so."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime.partitions import find_partitions
from varimo.trainer.levelling import (
    NoContacts,
    fit_floor,
    foot_joints,
    foot_points,
    level_take,
    lowest_floor,
)
from varimo.trainer.takes import load_takes


@pytest.mark.mocap
def test_a_take_without_contacts_is_levelled_onto_its_lowest_foot_points():
    # CMU 09_10: within 15 cm of their lowest level the feet are never slower than the
    # relaxed 2.05 m/s (mostly 8-25 m/s), so no contact is found
    m = load_takes([mocap_path("cmu-daz-bvh", "09", "09_10.bvh")])[0]
    feet = foot_joints(m.skeleton, find_partitions(m.skeleton))
    pts, roles = foot_points(m, feet)
    with pytest.raises(NoContacts, match="only 0 foot-contact points"):
        fit_floor(pts, roles, m.fps)
    out, rep = level_take(m, feet)
    assert rep.fallback and rep.tilt_deg == 0.0
    assert "09_10: no floor fitted (only 0 foot-contact points" in rep.line()
    assert "lowest 5 %" in rep.line()
    # not tilted: every pose is only shifted up (this take's root track sits 71 cm low)
    np.testing.assert_array_equal(out.rotations, m.rotations)
    np.testing.assert_allclose(out.root_translation[:, [0, 2]], m.root_translation[:, [0, 2]])
    assert rep.shift_m == pytest.approx(0.709, abs=0.005)
    # the lowest 5 % of each foot point's frames stand in for contacts: after levelling they
    # sit on y = 0 above their role's rest height (the median, as for fitted contacts, to
    # rounding), and no foot point goes lower than 3 times their rms spread (2.2 cm) below it
    pts_out = foot_points(out, feet)[0]
    low, _, heights, rms = lowest_floor(pts_out, roles)
    assert np.median((pts_out[..., 1] - heights)[low]) == pytest.approx(0.0, abs=1e-9)
    assert pts_out[..., 1].min() > -3 * rms
