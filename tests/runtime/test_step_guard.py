"""The guard's limit on a residual's change in one frame (``kernels.guard`` with ``step``,
the compiled ``kernel._guard``, ``phase_fit.guard_arrays``, model format 4).

Known answers on synthetic residuals: a change past the limit is clamped component by
component in the whitened basis, a residual within both limits keeps its bits, a unit is
counted once whichever part acted. Tolerances: 1e-12 on values of order 1 through a 3 x 3
whitening and back (a few ulps each way).
"""

from __future__ import annotations

import io
import json
import zipfile
from types import SimpleNamespace

import numpy as np
import pytest

from tests.runtime.hostile_files import header_npy, npy, zip_members
from varimo.runtime import kernels
from varimo.runtime.errors import FormatError
from varimo.runtime.model import load
from varimo.trainer.phase_fit import STEP_FLOOR, guard_arrays

TOL = 1e-12


def _bucket(step, limit=10.0, P=3, U=1, seed=0):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.standard_normal((P, P)))
    s = rng.uniform(0.5, 2.0, P)
    whiten = np.stack([q / s] * U)  # whitened w = y @ whiten
    unwhiten = np.stack([(q * s).T] * U)
    return SimpleNamespace(whiten=whiten, unwhiten=unwhiten, limit=np.full((U, P), limit),
                           step=None if step is None else np.full((U, P), step), pull=0.1)


def test_a_change_past_the_step_limit_is_clamped_in_the_whitened_basis() -> None:
    b = _bucket(step=0.05)
    prev = np.zeros((1, 1, 2, 3))
    y = np.zeros((1, 1, 2, 3))
    y[0, 0, 0] = [0.3, -0.2, 0.1]  # agent 0 moves far, agent 1 stays
    hits = np.zeros((1, 2), dtype=np.int64)
    out = kernels.guard(b, y, hits, prev)
    w = out[0, 0, 0] @ b.whiten[0]
    want = np.clip(y[0, 0, 0] @ b.whiten[0], -0.05, 0.05)
    np.testing.assert_allclose(w, want, rtol=0, atol=TOL)
    assert np.array_equal(out[0, 0, 1], y[0, 0, 1]) and hits.tolist() == [[1, 0]]


def test_within_both_limits_nothing_changes_and_nothing_is_counted() -> None:
    b = _bucket(step=1.0)
    rng = np.random.default_rng(1)
    prev = rng.standard_normal((1, 2, 8, 3)) * 0.1
    y = prev + rng.standard_normal((1, 2, 8, 3)) * 0.01
    hits = np.zeros((2, 8), dtype=np.int64)
    assert np.array_equal(kernels.guard(b, y, hits, prev), y) and not hits.any()


def test_without_step_limits_the_guard_is_the_position_guard_alone() -> None:
    rng = np.random.default_rng(2)
    y = rng.standard_normal((2, 1, 8, 3)) * 8.0
    prev = np.zeros_like(y)
    a = kernels.guard(_bucket(step=None, U=2), y, None, prev)
    b = kernels.guard(_bucket(step=None, U=2), y, None, None)
    assert np.array_equal(a, b)
    w = np.einsum("unkp,upq->unkq", a, _bucket(step=None, U=2).whiten)
    assert np.abs(w).max() <= 10.0 + TOL  # clamped at the limit


def test_a_pulled_and_stepped_unit_counts_once_and_stays_within_its_limits() -> None:
    b = _bucket(step=0.5, limit=1.0)
    prev = np.zeros((1, 1, 1, 3))
    prev[0, 0, 0] = np.array([0.9, 0.0, 0.0]) @ b.unwhiten[0]  # near the limit
    y = (np.array([5.0, -3.0, 0.2]) @ b.unwhiten[0])[None, None, None]
    hits = np.zeros((1, 1), dtype=np.int64)
    w = kernels.guard(b, y, hits, prev)[0, 0, 0] @ b.whiten[0]
    assert hits[0, 0] == 1
    assert np.all(np.abs(w) <= 1.0 + TOL)
    assert np.all(np.abs(w - np.array([0.9, 0.0, 0.0])) <= 0.5 + TOL)


def test_compiled_guard_agrees_with_numpy() -> None:
    pytest.importorskip("numba", reason="the compiled backend needs numba")
    from varimo.fast.kernel import _guard
    from varimo.runtime.phase_state import GUARD_SOFT

    rng = np.random.default_rng(3)
    b = _bucket(step=0.2, limit=1.5)
    for _ in range(200):
        prev = (rng.uniform(-1.4, 1.4, 3) @ b.unwhiten[0])
        y = prev + rng.standard_normal(3) * rng.choice([0.01, 0.3, 3.0])
        want = kernels.guard(b, y[None, None, None].copy(), None, prev[None, None, None])
        got = y.copy()
        _guard(got, b.whiten[0], b.unwhiten[0], b.limit[0], b.pull, GUARD_SOFT, prev,
               b.step[0], np.empty(3), np.empty(3))
        np.testing.assert_allclose(got, want[0, 0, 0], rtol=0, atol=TOL)


def test_guard_arrays_step_is_the_takes_largest_change_times_the_factor() -> None:
    rng = np.random.default_rng(4)
    res = [np.cumsum(rng.standard_normal((50, 5)) * 0.01, axis=0) for _ in range(3)]
    ps = SimpleNamespace(residuals=res)
    out = np.array([1, 2, 4])
    whiten, _, limit, step = guard_arrays(ps, out, 1.5, 2.0)
    changes = np.concatenate([np.diff(r[:, out], axis=0) for r in res]) @ whiten
    np.testing.assert_allclose(step, np.maximum(2.0 * np.abs(changes).max(0),
                                                STEP_FLOOR * limit), rtol=1e-12)
    assert guard_arrays(ps, out, 1.5, 0.0)[3] is None


def _members(path):
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def test_format_3_files_load_without_step_limits_and_bad_limits_are_refused(tiny_model,
                                                                               tmp_path):
    src = tiny_model("phase")
    m = _members(src)
    assert any(n.endswith("/guard_step.npy") for n in m)  # the trainer writes them
    assert load(src).units[1].step is not None
    old = {n: v for n, v in m.items() if not n.endswith("/guard_step.npy")}
    h = json.loads(np.load(io.BytesIO(m["header.json.npy"])).tobytes())
    h["version"] = 3
    old["header.json.npy"] = header_npy(json.dumps(h))
    v3 = load(zip_members(tmp_path / "v3.npz", old))
    assert all(u.step is None for u in v3.units)
    assert np.isfinite(v3.sample(1, 30, seed=1).rotations).all()
    name = next(n for n in m if n.endswith("/guard_step.npy"))
    bad = dict(m)
    bad[name] = npy(-np.load(io.BytesIO(m[name])))
    with pytest.raises(FormatError, match="guard_step must be positive"):
        load(zip_members(tmp_path / "bad.npz", bad))
