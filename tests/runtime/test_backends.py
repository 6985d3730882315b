"""The compiled backend (``varimo.fast``) against the NumPy one, its independence of the batch,
the choice of backend (``runtime/backend.py``) and the plans a model keeps.

Tolerances. One step from the same state: the compiled kernel sums the same products in
another order (sequential loops against BLAS's blocked sums and einsum's), and Box-Muller goes
through libm instead of NumPy's loops, so a value differs by a few ulps of the largest partial
sum, amplified by the whitening factors R (|R| up to ~1e4, as in test_batched.py): ~1e-12 on
values of order 1 (measured 5e-13 on the bundled model). 1e-9 leaves room for other models
while any change of meaning (another input, draw, stream or guard decision) moves a value by
more than 1e-3. Whole clips: the sampler amplifies rounding frame after frame; the phase model
reverts to its mean action (``phase_state.py``), so its differences stay near 1e-9 for a second
(1e-7 bounds them), while the paper's model grows them ~1.3x a frame, so only its first 8
frames are compared, as test_batched.py does for the reference sampler.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from tests.conftest import REPO
from varimo.runtime import backend as bk
from varimo.runtime import clips
from varimo.runtime.crowd import Crowd
from varimo.runtime.errors import VarimoError
from varimo.runtime.model import load
from varimo.runtime.plan import Plan
from varimo.runtime.random import agent_keys
from varimo.runtime.rows import BLOCK, THREAD_ROWS, thread_parts
from varimo.runtime.state import State
from varimo.runtime.stepper import advance

pytest.importorskip("numba", reason="the compiled backend needs numba (pip install varimo[fast])")

STEP_TOL = 1e-9
CLIP_TOL = 1e-7


@pytest.fixture(scope="session")
def paper_tiny(tiny_model):
    """The tiny paper model: exact fits in cases 1-3 (few rows), sparse ones in case 4."""
    m = load(tiny_model("paper"))
    kinds = {float(u.predictors[c].s_K) for u in m.units for c in u.predictors}
    assert kinds == {0.0, 1.0}  # both kinds of fit are covered
    return m


@pytest.fixture(scope="session", params=["phase", "paper"])
def two_models(request, sample_model, paper_tiny):
    """The bundled phase model and the tiny paper model, with a plan of each backend; the
    compiled plans compile (or load from Numba's cache) once per session."""
    m = sample_model if request.param == "phase" else paper_tiny
    plans = {b: Plan.build(m, backend=b) for b in ("numpy", "compiled")}
    return m, plans


def _copy(s: State) -> State:
    return State(*(a.copy() for a in s.arrays()))


def test_one_step_agrees_in_every_case(two_models):
    """Teacher forcing: every frame both backends step from NumPy's state (every case)."""
    m, plans = two_models
    n = 16  # NumPy's step takes whole chunks; the compiled one any count (13 below)
    s = State.start(m, agent_keys(5, n), np.linspace(0.0, 1.5, n))
    worst, cases = 0.0, set()
    for t in range(6):
        case = int(plans["numpy"].frame_cases(np.array([t]))[0])
        cases.add(case)
        a, b = _copy(s), _copy(s)
        advance(plans["compiled"], a, case)
        advance(plans["numpy"], b, case)
        if m.phase is not None or case > 1:  # the paper's first frame is NumPy's, chunked
            part = _copy(s.take(slice(0, 13)))  # a partial chunk: lanes past the end unused
            advance(plans["compiled"], part, case)
            for x, y in zip(part.arrays(), a.take(slice(0, 13)).arrays(), strict=True):
                np.testing.assert_array_equal(x, y)
        for x, y in zip(a.arrays(), b.arrays(), strict=True):
            if x.dtype.kind == "f":
                worst = max(worst, float(np.abs(x - y).max(initial=0.0)))
            else:  # keys, frame indices, guard counts
                np.testing.assert_array_equal(x, y)
        s = b
    assert worst < STEP_TOL
    assert cases == ({1, 2, 3, 4} if m.phase is None else {0, 1})


def test_clips_agree_over_a_short_horizon(two_models):
    m, plans = two_models
    frames = 8 if m.phase is None else int(m.fps)
    kw = dict(seed=2, variation=0.8, yaw=0.3)
    a = clips.sample(m, 3, frames, plan=plans["compiled"], **kw)
    b = clips.sample(m, 3, frames, plan=plans["numpy"], **kw)
    np.testing.assert_allclose(a.root_translation, b.root_translation, atol=CLIP_TOL, rtol=0)
    np.testing.assert_allclose(a.rotations, b.rotations, atol=CLIP_TOL, rtol=0)


def test_steered_crowds_agree(two_models):
    m, plans = two_models
    frames = []
    for b in ("compiled", "numpy"):
        c = Crowd(m, 5, seed=4, warmup=0, plan=plans[b])
        c.steer_to([[3.0, -2.0]])
        frames.append([tuple(a.copy() for a in c.step()) for _ in range(6)])
    for fa, fb in zip(*frames, strict=True):
        for x, y in zip(fa, fb, strict=True):
            np.testing.assert_allclose(x, y, atol=CLIP_TOL, rtol=0)


def test_an_agent_is_bit_identical_whatever_the_batch(two_models):
    """As test_batched.py's for NumPy: 21 agents against each alone, and in reverse order."""
    m, plans = two_models
    plan = plans["compiled"]
    t_all, r_all = clips.sample_raw(m, 21, 40, seed=8, plan=plan)
    for v in (0, 17, 20):
        t1, r1 = clips.sample_raw(m, 1, 40, seed=8, first_agent=v, plan=plan)
        np.testing.assert_array_equal(t1[0], t_all[v])
        np.testing.assert_array_equal(r1[0], r_all[v])
    keys = agent_keys(8, 21)
    fwd = Crowd(m, 0, warmup=0, plan=plan)
    rev = Crowd(m, 0, warmup=0, plan=plan)
    where = np.random.default_rng(0).uniform(-5, 5, (21, 2))  # each agent's own start
    fwd.add(keys=keys, positions=where)
    rev.add(keys=keys[::-1], positions=where[::-1])
    for _ in range(10):
        fa, fb = fwd.step(), rev.step()
    np.testing.assert_array_equal(fa.rotations, fb.rotations[::-1])


def test_a_lone_variant_steps_one_row(two_models):
    """No padding on the compiled path: each kernel of a one-variant clip sees one agent."""
    m, plans = two_models
    plan = plans["compiled"]
    rows = []

    def spy(kernel):
        def call(hist, *rest):
            rows.append(hist.shape[0])
            kernel(hist, *rest)
        return call

    spied = dataclasses.replace(plan, compiled={c: [[spy(k) for k in st] for st in v]
                                                for c, v in plan.compiled.items()})
    assert spied.chunk == 1 and plans["numpy"].chunk > 1
    clips.sample_raw(m, 1, 5, seed=1, plan=spied)
    assert rows and set(rows) == {1}
    # the same bits as the plan's own kernels (and so as within any batch, above)
    for a, b in zip(clips.sample_raw(m, 1, 5, seed=1, plan=spied),
                    clips.sample_raw(m, 1, 5, seed=1, plan=plan), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("n", [1110, 70])
def test_threads_change_no_bit(sample_model, n):
    one = Plan.build(sample_model, backend="compiled")
    two = Plan.build(sample_model, threads=2, backend="compiled")
    # 1110: > BLOCK rows; 70: a small crowd, which the compiled backend splits too (at row 35,
    # inside a chunk of lanes)
    assert thread_parts(n, 2, two.thread_rows) == 2 and (n > BLOCK or n < THREAD_ROWS)
    a = Crowd(sample_model, n, seed=3, plan=one)
    b = Crowd(sample_model, n, seed=3, plan=two)
    for _ in range(3):
        fa, fb = a.step(), b.step()
        np.testing.assert_array_equal(fa.rotations, fb.rotations)
        np.testing.assert_array_equal(fa.root_positions, fb.root_positions)


def test_a_model_keeps_its_plans(paper_tiny, monkeypatch):
    m = paper_tiny
    monkeypatch.delenv(bk.ENV, raising=False)
    p = Plan.for_model(m, 1, "numpy")
    assert Plan.for_model(m, 1, "numpy") is p
    assert Plan.for_model(m, 1, "compiled") is not p
    assert Plan.for_model(m, 1, "auto") is Plan.for_model(m, 1, "compiled")  # numba is here
    m.sample(1, 3, backend="numpy")
    assert m.plans[1, "numpy"] is p  # sample built none of its own
    assert dataclasses.replace(m, fps=m.fps).plans == {}  # a changed model starts afresh


def test_resolve(monkeypatch):
    monkeypatch.delenv(bk.ENV, raising=False)
    assert bk.resolve("auto") == bk.resolve(None) == "compiled"
    assert bk.resolve("numpy") == "numpy"
    monkeypatch.setenv(bk.ENV, "numpy")
    assert bk.resolve() == "numpy" and bk.resolve("compiled") == "compiled"
    monkeypatch.setenv(bk.ENV, "fortran")
    with pytest.raises(ValueError, match=bk.ENV):
        bk.resolve()
    with pytest.raises(ValueError, match="backend must be"):
        bk.resolve("gpu")


#: the child cannot import numba, as on a machine without the extra
NO_NUMBA = "import sys\nsys.modules['numba'] = None\n"


def _child(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", NO_NUMBA + code], capture_output=True,
                          text=True, timeout=300, cwd=REPO)


def test_without_numba_auto_is_numpy_and_compiled_says_how_to_install():
    code = f"""
import numpy as np
from varimo.runtime.model import load
from varimo.runtime.plan import Plan
from varimo.runtime.errors import VarimoError
m = load({str(REPO / "samples" / "cmu07_walk.npz")!r})
v = m.sample(1, 4, seed=1)
assert np.isfinite(v.rotations).all()
assert list(m.plans) == [(1, "numpy")], list(m.plans)
try:
    Plan.build(m, backend="compiled")
except VarimoError as exc:
    print("ERROR", exc)
"""
    r = _child(code)
    assert r.returncode == 0, r.stderr
    assert "ERROR" in r.stdout and "pip install varimo[fast]" in r.stdout


def test_importing_the_runtime_does_not_import_numba():
    code = """
import sys
del sys.modules['numba']
import varimo.runtime
from varimo.runtime.plan import Plan
from varimo.runtime.model import load
assert 'numba' not in sys.modules and 'varimo.fast' not in sys.modules
print('OK')
"""
    r = _child(code)
    assert r.returncode == 0 and "OK" in r.stdout, r.stderr


def test_compiled_without_numba_is_a_varimo_error(monkeypatch):
    monkeypatch.setattr(bk, "_numba_present", lambda: False)
    with pytest.raises(VarimoError, match=r"pip install varimo\[fast\]"):
        bk.resolve("compiled")
    assert bk.resolve("auto") == "numpy"
