"""The NumPy and compiled runtime backends side by side, in one process (issue 12).

Run through ``bench_runtime.py MODEL --backend both``. For each backend: crowd agent-frames per
second (1, 100 and 1000 agents, feet planted, one and two threads) with the GFLOP/s of the
predictor math against NumPy's own 1000 x 1000 matmul in the same run; one 10-s variant as a
user asks for it (``model.sample(1, 10 fps)``, post-processing included, after one warm-up
call; compiled, also with every frame stepped kernel by kernel instead of the one-call path of
``runtime/fused.py``); and the share of a crowd frame spent in the predictors
(``Plan.predict_units``, cProfile's cumulative time, the frame stepped kernel by kernel) against
the rest. The compiled
backend's compile time is measured in child processes with a fresh Numba cache: the first
(compiling) and the second (cached) start.
"""

from __future__ import annotations

import cProfile
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from unittest import mock

import numpy as np

from varimo.runtime import fused
from varimo.runtime.crowd import Crowd
from varimo.runtime.model import Model
from varimo.runtime.plan import Plan

__all__ = ["backends_table"]

BACKENDS = ("numpy", "compiled")
SIZES = (1, 100, 1000)

#: a fresh process: load, import numba, build the compiled plan, its first two crowd steps
_START = """
import json, sys, time
t0 = time.perf_counter()
from varimo.runtime.crowd import Crowd
from varimo.runtime.model import load
from varimo.runtime.plan import Plan
m = load(sys.argv[1])
t1 = time.perf_counter()
import numba  # noqa: F401
t2 = time.perf_counter()
plan = Plan.build(m, backend="compiled")
c = Crowd(m, 8, seed=1, plan=plan)
t3 = time.perf_counter()
c.step(); c.step()
t4 = time.perf_counter()
print(json.dumps({"import_numba_s": t2 - t1, "build_s": t3 - t2, "first_steps_s": t4 - t3}))
"""


def compile_times(model_path: Path) -> dict[str, dict[str, float]]:
    """Child-process start-up of the compiled backend with an empty Numba cache (the compile)
    and again with the cache it left (the cached load)."""
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for name in ("first", "cached"):
            r = subprocess.run([sys.executable, "-c", _START, str(model_path)], env=env,
                               capture_output=True, text=True, check=True)
            out[name] = json.loads(r.stdout.strip().splitlines()[-1])
    return out


#: the parts of a crowd frame the profile reports: (file, function) whose cumulative time is
#: the part's (the model step's own is stepper.advance's without the predictors)
PARTS = {"predictor": [("plan.py", "predict_units")],
         "model_step": [("stepper.py", "advance")],
         "root": [("stepper.py", "root_pose"), ("stepper.py", "place")],
         "feet": [("footlock.py", "apply"), ("footlock.py", "root_from_feet")]}


def predictor_share(model: Model, plan: Plan, n: int, frames: int = 5) -> dict[str, float]:
    """Seconds per crowd frame of ``n`` planted agents in total and in ``predict_units``, and
    each part's share of the frame (``PARTS``; "other": the crowd's own bookkeeping). Under
    cProfile, whose per-call cost inflates the Python-heavy parts, and kernel by kernel: the
    compiled backend's one-call frame (``runtime/fused.py``) has no parts to tell apart."""
    with mock.patch.object(fused, "applies", lambda *a: False):
        c = Crowd(model, n, seed=1, warmup=0, plan=plan)
        for _ in range(3):
            c.step()
        pr = cProfile.Profile()
        t0 = time.perf_counter()
        pr.enable()
        for _ in range(frames):
            c.step()
        pr.disable()
    total = (time.perf_counter() - t0) / frames
    st = pstats.Stats(pr)
    cum = {k: sum(v[3] for (f, _, fn), v in st.stats.items()
                  if any(f.endswith("/" + a) and fn == b for a, b in want)) / frames
           for k, want in PARTS.items()}
    whole = sum(v[3] for (f, _, fn), v in st.stats.items()
                if f.endswith("/crowd.py") and fn == "step") / frames
    cum["model_step"] -= cum["predictor"]
    parts = {k: v / whole for k, v in cum.items()}
    parts["other"] = 1.0 - sum(parts.values())
    return {"frame_s": total, "predictor_s": cum["predictor"],
            "share": cum["predictor"] / whole, "parts": parts}


def variant_10s(model: Model, backend: str) -> float:
    """Seconds of ``model.sample(1, 10 s of frames)`` after one warm-up call."""
    frames = int(round(10 * model.fps))
    model.sample(1, 8, backend=backend)
    t0 = time.perf_counter()
    model.sample(1, frames, seed=3, backend=backend)
    return time.perf_counter() - t0


def backends_table(model_path: Path, model: Model, fps: int, gf_mm: float, out: Path | None,
                   crowd_rate: Callable[..., tuple[float, float, int, float]]) -> int:
    """Measure both backends (``crowd_rate`` is ``bench_runtime.crowd_rate``), print the table
    and write the JSON."""
    load0 = os.getloadavg()
    res: dict = {"model": str(model_path), "fps": model.fps, "matmul_gflops": gf_mm,
                 "loadavg_before": load0, "python": sys.version.split()[0],
                 "numpy": np.__version__, "backends": {}}
    try:
        import numba

        res["numba"] = numba.__version__
    except ImportError:
        raise SystemExit("--backend both needs numba: pip install varimo[fast]") from None
    res["compile"] = compile_times(model_path)
    for be in BACKENDS:
        row: dict = {"crowd": []}
        for threads in (1, 2):
            t0 = time.perf_counter()
            plan = Plan.build(model, threads, backend=be)
            build_ms = (time.perf_counter() - t0) * 1e3
            flops = plan.flops_per_agent()
            for n in SIZES:
                rate, cpu, frames, peak = crowd_rate(model, plan, n, budget_s=3.0)
                row["crowd"].append({
                    "agents": n, "threads": threads, "agent_frames_per_s": rate,
                    "agent_frames_per_cpu_s": cpu, "frames_timed": frames,
                    "realtime_x": rate / (n * model.fps), "gflops": rate * flops / 1e9,
                    "matmul_fraction": rate * flops / 1e9 / gf_mm,
                    "step_peak_mb_per_agent": peak / 2 ** 20 / n})
        row["plan_build_ms"] = build_ms
        row["flops_per_agent_frame"] = flops
        row["variant_10s_s"] = variant_10s(model, be)
        if be == "compiled":  # the same clip with every frame stepped kernel by kernel
            with mock.patch.object(fused, "applies", lambda *a: False):
                row["variant_10s_kernels_s"] = variant_10s(model, be)
        plan = Plan.build(model, 1, backend=be)
        row["profile_1000"] = predictor_share(model, plan, 1000)
        row["profile_1"] = predictor_share(model, plan, 1, frames=200)
        res["backends"][be] = row
    res["loadavg_after"] = os.getloadavg()
    _print(res)
    out = out or Path(__file__).parent / "results" / f"bench_runtime_{fps}_backends.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    print(f"wrote {out}")
    return 0


def _print(res: dict) -> None:
    c = res["compile"]
    print(f"model {res['model']} at {res['fps']:g} Hz; matmul {res['matmul_gflops']:.1f} "
          f"GFLOP/s; load {res['loadavg_before'][0]:.1f} -> {res['loadavg_after'][0]:.1f}")
    print(f"compiled start-up: numba import {c['first']['import_numba_s']:.2f} s; first two "
          f"steps {c['first']['first_steps_s']:.2f} s compiling, "
          f"{c['cached']['first_steps_s']:.2f} s from the cache")
    print(f"{'backend':>9} {'agents':>6} {'thr':>3} {'agent-frames/s':>14} {'x realtime':>10} "
          f"{'GFLOP/s':>8} {'% matmul':>8} {'MB/agent':>8}")
    for be, row in res["backends"].items():
        for r in row["crowd"]:
            print(f"{be:>9} {r['agents']:>6} {r['threads']:>3} {r['agent_frames_per_s']:>14.0f} "
                  f"{r['realtime_x']:>10.2f} {r['gflops']:>8.2f} "
                  f"{100 * r['matmul_fraction']:>8.1f} {r['step_peak_mb_per_agent']:>8.3f}")
    for be, row in res["backends"].items():
        p1, pk = row["profile_1"], row["profile_1000"]
        kern = row.get("variant_10s_kernels_s")
        also = "" if kern is None else f" ({kern:.2f} s kernel by kernel)"
        print(f"{be:>9}: model.sample(1, 10 s) {row['variant_10s_s']:.2f} s{also}; plan build "
              f"{row['plan_build_ms']:.0f} ms; predictor share of a frame (kernel by kernel): "
              f"1000 agents "
              f"{100 * pk['share']:.0f}% of {pk['frame_s'] * 1e3:.1f} ms, 1 agent "
              f"{100 * p1['share']:.0f}% of {p1['frame_s'] * 1e3:.2f} ms")
        for label, p in (("1000 agents", pk), ("1 agent", p1)):
            print(f"{'':>9}  frame parts, {label}: " + ", ".join(
                f"{k} {100 * v:.0f}%" for k, v in p["parts"].items()))
