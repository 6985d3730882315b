"""A one-shot action's end, compiled (``varimo.fast.oneshot``), against
``phase_state._after_the_end`` from the same state.

Tolerance 1e-9 on values of order 1: the kernel sums the start draw and the guard's bases in
loops where NumPy's einsum may sum in another order (a few ulps); a wrong stream, entry or
branch moves a value by far more. The state is made up so that every branch runs: agents that
wrapped and agents that did not, a carry still fading, start draws the takes' range clamps.
"""

from __future__ import annotations

import numpy as np
import pytest

from varimo.runtime import phase_state as ps
from varimo.runtime.plan import Plan
from varimo.runtime.random import agent_keys, normals
from varimo.runtime.state import State

from .helpers import one_shot

pytest.importorskip("numba", reason="the compiled backend needs numba (pip install varimo[fast])")

TOL = 1e-9


def _state(model, n: int, seed: int) -> tuple[State, np.ndarray]:
    """Agents mid-action: a random history, phases of which half just wrapped, a fading carry,
    a turn; ``before`` (N,) the phases a frame earlier. Variations up to 40 push start draws
    past the guard's soft limit."""
    rng = np.random.default_rng(seed)
    s = State.start(model, agent_keys(seed, n), rng.uniform(0.0, 40.0, n))
    s.hist[...] = rng.normal(0.0, 0.2, s.hist.shape)
    before = rng.uniform(2.9, np.pi, n)
    wrapped = np.arange(n) % 2 == 0
    s.phase[...] = np.where(wrapped, rng.uniform(0.0, 0.2, n), np.minimum(before + 0.05, np.pi))
    s.carry[...] = rng.normal(0.0, 0.1, s.carry.shape)
    s.blend[...] = rng.uniform(0.0, 1.2, n)
    s.turn[...] = rng.normal(0.0, 0.3, n)
    s.t[...] = rng.integers(10, 1000, n)
    return s, before


def _copy(s: State) -> State:
    return State(*(a.copy() for a in s.arrays()))


@pytest.mark.parametrize("end", ["repeat", "hold"])
def test_the_compiled_end_is_phase_states(sample_model, end):
    model = one_shot(sample_model, end)
    plan = Plan.build(model, 1, "numpy")
    cplan = Plan.build(model, 1, "compiled")
    s, before = _state(model, 24, 3)
    if end == "hold":
        before[::3] = np.pi  # past the end: held
    a, b = _copy(s), _copy(s)
    ps._after_the_end(plan, a, before)
    cplan.frame.end(b, before, cplan.frame.kind, cplan.frame.dc, cplan.frame.ds)
    for name in ("hist", "carry", "blend"):  # what the end writes
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=TOL, rtol=0,
                                   err_msg=name)
    changed = np.abs(a.hist - s.hist).max(axis=1) > 0
    if end == "repeat":
        # the wrapped agents started afresh, the others kept their residual
        assert changed[::2].all() and not changed[1::2].any()
        assert np.abs(a.carry - s.carry)[::2].max() > 1e-3
    else:
        assert changed[::3].all() and not changed[1::3].any()


def test_a_fresh_start_is_clamped_into_the_takes_alike(sample_model):
    # at variation 40 the start draws land past the guard's soft limit: both clamp them
    model = one_shot(sample_model)
    plan = Plan.build(model, 1, "numpy")
    s, _ = _state(model, 24, 5)
    d = ps._start_residual(plan, s, s.t)
    raw = np.zeros_like(d)
    k = model.phase.start_index
    z = normals(s.keys, s.t, k.size, stream=ps.STREAM_START)
    raw[:, k] = np.sqrt(s.variation)[:, None] * z @ plan.start_root.T
    assert np.abs(raw - d).max() > 1e-2  # the clamp acted
    b = _copy(s)
    before = np.full(len(s.keys), np.pi)
    b.phase[...] = 0.1  # every agent wraps
    cplan = Plan.build(model, 1, "compiled")
    cplan.frame.end(b, before, cplan.frame.kind, cplan.frame.dc, cplan.frame.ds)
    np.testing.assert_allclose(b.hist[:, :model.config_mean.size], d, atol=TOL, rtol=0)
