"""The noise profile at run time (``cycle.profile_factor``, the compiled kernel's
``_phase_basis`` and ``_profile_at``, ``Plan._predict_rows``) and model format 5's members
(``u{j}/profile``, ``feet/floor``).

Tolerances: 1e-12 relative between the compiled recurrences and NumPy's cosines (a few ulps per
harmonic over at most 17 terms of order 1, then an exp); 1e-9 on draws, the backends'
agreement everywhere else.
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import replace

import numpy as np
import pytest

from tests.runtime.hostile_files import header_npy, npy, zip_members
from varimo.runtime import cycle as cy
from varimo.runtime.errors import FormatError
from varimo.runtime.model import load
from varimo.runtime.phase_state import PHASE_CASE, START_CASE
from varimo.runtime.plan import Plan
from varimo.runtime.random import agent_keys
from varimo.runtime.rows import pad
from varimo.runtime.state import State
from varimo.runtime.stepper import advance


def test_the_factor_is_exp_of_half_the_clipped_log_variance() -> None:
    rng = np.random.default_rng(0)
    coef = rng.standard_normal((4, cy.n_basis(cy.CYCLIC, 3)))
    coef[2] *= 40.0  # far past the bounds: clipped
    phase = rng.uniform(0, 2 * np.pi, 100)
    got = cy.profile_factor(cy.CYCLIC, coef, np.cos(phase), np.sin(phase))
    f = np.clip(cy.basis(cy.CYCLIC, 3, phase) @ coef.T, *cy.PROFILE_LOG_BOUNDS)
    np.testing.assert_allclose(got, np.exp(0.5 * f), rtol=1e-12)
    assert got.shape == (100, 4) and np.isclose(got[:, 2].max(), 10.0)


@pytest.mark.parametrize("kind", [cy.CYCLIC, cy.ONESHOT])
def test_compiled_profile_agrees_with_numpy(kind) -> None:
    pytest.importorskip("numba", reason="the compiled backend needs numba")
    from varimo.fast.kernel import _phase_basis, _profile_at

    rng = np.random.default_rng(1)
    coef = rng.standard_normal((3, cy.n_basis(kind, 8))) * 0.3
    span = 2 * np.pi if kind == cy.CYCLIC else np.pi
    phase = np.concatenate([rng.uniform(0, span, 200), [0.0, span]])
    c, s = np.cos(phase), np.sin(phase)
    want = cy.profile_factor(kind, coef, c, s)
    lo, hi = cy.PROFILE_LOG_BOUNDS
    got = np.empty((len(phase), 3))
    b = np.empty(coef.shape[1])
    for n in range(len(phase)):  # as predict_bucket: an agent's basis once, then each unit's
        _phase_basis(kind == cy.CYCLIC, c[n], s[n], b)
        got[n] = [_profile_at(coef[u], kind == cy.CYCLIC, b, lo, hi) for u in range(3)]
    np.testing.assert_allclose(got, want, rtol=1e-12)


def _unguarded(model, profile: bool = True):
    """``model`` with its guard's limits out of reach (and without its profile)."""
    return replace(model, units=tuple(replace(
        u, limit=u.limit * 1e6, step=None, profile=u.profile if profile else None)
        for u in model.units))


def test_a_draw_spreads_by_its_units_factor_at_the_agents_phase(crowd_model) -> None:
    """One predictor step from the same state, with the model's profile and without it: each
    unit's draw about its mean (variation 0) is the factor at the agent's phase times the
    flat draw (the guard, which would act on either, out of reach)."""
    assert all(u.profile is not None for u in crowd_model.units)  # the trainer writes them
    m = _unguarded(crowd_model)
    plan = Plan.build(m, backend="numpy")
    s = State.start(m, pad(agent_keys(5, 32)))
    advance(plan, s, START_CASE)
    for _ in range(4):
        advance(plan, s, PHASE_CASE)
    n = len(s.keys)
    out = {}
    for name, p in (("profile", plan), ("flat", Plan.build(_unguarded(m, False),
                                                          backend="numpy"))):
        for v in (0.0, 1.0):
            hist, noise = s.hist.copy(), s.noise.copy()
            hits = np.zeros(n, dtype=np.int64)
            p.predict_units(PHASE_CASE, hist, s.keys, s.t, np.full(n, v), noise, hits)
            out[name, v] = hist, hits
    base = 2 * m.config_mean.size + cy.PHASE_INPUTS
    fac = cy.profile_factor(m.phase.cycle.kind, np.stack([u.profile for u in m.units]),
                            s.hist[:, base - 3], s.hist[:, base - 2])
    assert not out["profile", 1.0][1].any() and not out["flat", 1.0][1].any()
    for k, u in enumerate(m.units):
        d_p = (out["profile", 1.0][0] - out["profile", 0.0][0])[:, u.outputs]
        d_f = (out["flat", 1.0][0] - out["flat", 0.0][0])[:, u.outputs]
        np.testing.assert_allclose(d_p, fac[:, k, None] * d_f, rtol=1e-9, atol=1e-12)
    assert fac.std() > 0.05  # the profile is not flat on a walk


def _members(path):
    with zipfile.ZipFile(path) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def test_format_4_files_load_flat_and_bad_profiles_are_refused(tiny_model, tmp_path) -> None:
    src = tiny_model("phase")
    m = _members(src)
    names = [n for n in m if n.endswith("/profile.npy")]
    assert names and "feet/floor.npy" in m  # the trainer writes them
    assert load(src).floor is not None
    old = {n: v for n, v in m.items() if n not in names and n != "feet/floor.npy"}
    h = json.loads(np.load(io.BytesIO(m["header.json.npy"])).tobytes())
    h["version"] = 4
    old["header.json.npy"] = header_npy(json.dumps(h))
    v4 = load(zip_members(tmp_path / "v4.npz", old))
    assert all(u.profile is None for u in v4.units) and v4.floor is None
    assert np.isfinite(v4.sample(1, 30, seed=1).rotations).all()
    floor = np.load(io.BytesIO(m["feet/floor.npy"]))
    for name, bad_value, match in (
            (names[0], np.zeros(3), "profile"),
            (names[0], np.full(np.load(io.BytesIO(m[names[0]])).shape, np.nan), "profile"),
            (names[0], np.full(np.load(io.BytesIO(m[names[0]])).shape, 1e3), "profile"),
            ("feet/floor.npy", floor[:2], "feet/floor"),
            ("feet/floor.npy", np.where(floor == floor, np.inf, 0.0), "feet/floor")):
        bad = dict(m)
        bad[name] = npy(bad_value)
        with pytest.raises(FormatError, match=match):
            load(zip_members(tmp_path / "bad.npz", bad))


def test_the_options_off_write_neither(tmp_path) -> None:
    """``noise_profile=False, floor=False`` (the behaviour before either): the file holds no
    ``u{j}/profile`` or ``feet/floor``, and the model loads and samples without them."""
    from tests.conftest import TINY, TINY_TAKES, mocap_path
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.takes import load_takes
    from varimo.trainer.trainer import Trainer

    takes = load_takes([mocap_path("cmu-daz-bvh", "07", t) for t in TINY_TAKES])
    out = Trainer(TrainOptions(noise_profile=False, floor=False, **TINY)).fit(takes).save(
        tmp_path / "off.npz")
    names = _members(out)
    assert not any(n.endswith("/profile.npy") for n in names) and "feet/floor.npy" not in names
    m = load(out)
    assert m.floor is None and all(u.profile is None for u in m.units)
    assert np.isfinite(m.sample(2, 60, seed=0).rotations).all()
