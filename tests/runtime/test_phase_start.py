"""A phase model's start draws (``phase_state.within_the_takes``): a frame-0 or repetition
residual past the range the takes reach is clamped there, in the unit's whitened basis, so
the guard (which acts from the next frame on) has nothing to pull back in one frame.

Tolerance 1e-12: a 3 x 3 whitening and its inverse applied to order-1 values.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from varimo.runtime import phase_state as ps
from varimo.runtime.plan import Plan
from varimo.runtime.random import agent_keys
from varimo.runtime.state import State


def _unit(whiten: np.ndarray, limit: np.ndarray, outputs: np.ndarray):
    from varimo.runtime.model_data import UnitModel

    return UnitModel(1, "j", outputs, (), (), {}, {}, whiten=whiten,
                     unwhiten=np.linalg.inv(whiten), limit=limit)


def test_only_rows_past_the_takes_range_change_and_land_on_it():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 3)) + 3 * np.eye(3)
    unit = _unit(a, np.array([1.5, 3.0, 0.6]), np.array([2, 3, 4]))
    d = rng.normal(size=(200, 6))
    before = d.copy()
    out = ps.within_the_takes([unit], d.copy())
    w0 = before[:, 2:5] @ a
    w1 = out[:, 2:5] @ a
    lim = ps.GUARD_SOFT * unit.limit
    over = np.any(np.abs(w0) > lim, axis=1)
    assert 0 < over.sum() < len(d)  # the draw exercises both branches
    np.testing.assert_array_equal(out[~over], before[~over])  # same bits
    np.testing.assert_array_equal(out[:, [0, 1, 5]], before[:, [0, 1, 5]])  # other entries
    assert np.all(np.abs(w1) <= lim + 1e-12)
    np.testing.assert_allclose(w1[over], np.clip(w0[over], -lim, lim), atol=1e-12)


def test_the_start_pose_is_within_the_takes_and_the_same_whatever_the_crowd(sample_model):
    plan = Plan.build(sample_model, backend="numpy")
    n = 64
    s = State.start(sample_model, agent_keys(11, n), np.full(n, 2.0))  # wide: some clamp
    d = ps._start_residual(plan, s, 0)
    for u in sample_model.units:
        if u.whiten is not None and u.outputs.size:
            w = d[:, u.outputs] @ u.whiten
            assert np.all(np.abs(w) <= ps.GUARD_SOFT * u.limit + 1e-12), u.name
    # each agent's draw depends on its key alone
    one = State.start(sample_model, agent_keys(11, n)[5:6], np.full(1, 2.0))
    np.testing.assert_array_equal(ps._start_residual(plan, one, 0)[0], d[5])
    # and the clamp did something at this spread (else the test could not fail)
    raw = dataclasses.replace(sample_model, units=tuple(
        dataclasses.replace(u, whiten=None) for u in sample_model.units))
    plain = ps._start_residual(Plan.build(raw, backend="numpy"), s, 0)
    assert not np.array_equal(plain, d)
