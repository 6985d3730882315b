"""Crowd runtime benchmark: agent-frames per second, one 10 s variant, the naive loop, GFLOP/s
against the machine's own matmul, peak memory (issue 6).

    python benchmarks/bench_runtime.py MODEL [--agents 1,10,100,1000,10000] [--threads N]
        [--crowd-threads N] [--feet plant|lock|raw] [--backend numpy|compiled|both]
        [--out FILE]

Prints a table and writes ``benchmarks/results/bench_runtime_<fps>.json``; with
``--backend both``, the two backends side by side instead (``backends_table``:
``bench_runtime_<fps>_backends.json``). Everything is
measured in one process on one model, so the ratios (batched / naive, achieved / matmul GFLOP/s)
hold even on a busy machine; the load average (``uptime``) is recorded with the timings.

- batched: ``Crowd.step`` with every agent past its first three frames (case 4 of equation (2),
  the steady state), after a few untimed frames, with the feet planted (``--feet``, the
  default ``plant``; one 1000-agent row without, ``raw``, shows what planting costs);
- naive: the reference loop written plainly below: per frame, per agent, per unit (joint), one
  ``SLFMPredictor.predict`` of one query, one ``eigh`` draw, and forward kinematics joint by
  joint;
- flops: the predictor math of the batched path (``Plan.flops_per_agent``: kernel matmul,
  whitening, mean, B a, V V^T, W sandwich), per agent-frame;
- matmul: ``A @ B`` of two 1000 x 1000 float64 matrices, the machine's own NumPy throughput.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import os
import pstats
import resource
import sys
import time
import tracemalloc
from contextlib import nullcontext
from pathlib import Path

import numpy as np
from bench_backends import backends_table

from varimo.runtime import features as ft
from varimo.runtime.clips import sample_raw
from varimo.runtime.crowd import Crowd
from varimo.runtime.model import Model, load
from varimo.runtime.plan import Plan
from varimo.runtime.random import agent_keys, normals
from varimo.runtime.rotations import expmap_to_quat, quat_apply, quat_mul


def matmul_gflops(n: int = 1000, repeats: int = 5) -> float:
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((n, n)), rng.standard_normal((n, n))
    a @ b
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2 * n ** 3 / best / 1e9


def naive_frames(model: Model, n_agents: int, n_frames: int, seed: int = 0
                 ) -> tuple[float, float]:
    """The reference loop; returns wall and CPU seconds per agent-frame (frames 3.. only)."""
    skel = model.skeleton
    j = model.n_joints
    dc = model.config_mean.size
    ds = ft.state_size(j)
    keys = agent_keys(seed, n_agents)
    hist = [np.tile(np.concatenate([model.config_mean, np.zeros(3 * j)]), 3)
            for _ in range(n_agents)]
    prev = [np.zeros((j, 3)) for _ in range(n_agents)]
    elapsed = cpu = 0.0
    for t in range(n_frames):
        t0, c0 = time.perf_counter(), time.process_time()
        case = ft.case_of_frame(t)
        for a in range(n_agents):
            h = hist[a]
            h[ds:] = h[: 2 * ds].copy()
            h[:dc] = model.config_mean
            if case == 1:
                k = model.first_index.size
                z = normals(keys[a:a + 1], 0, k, stream=0)[0]
                w, v = np.linalg.eigh(model.first_cov)
                h[model.first_index] = model.first_mean + v @ (np.sqrt(np.maximum(w, 0)) *
                                                                (v.T @ z))
            for u in model.units:
                p = u.predictors.get(case)
                if p is None:
                    continue
                mean, cov = p.predict(h[u.inputs[case]][None])
                z = normals(keys[a:a + 1], t, u.outputs.size, stream=1 + 5 * u.unit + case)[0]
                w, v = np.linalg.eigh(cov[0])
                h[u.outputs] = mean[0] + v @ (np.sqrt(np.maximum(w, 0)) * (v.T @ z))
            # forward kinematics, joint by joint, for the dynamic feature
            cfg = h[:dc]
            q = np.empty((j, 4))
            q[0] = expmap_to_quat(cfg[4:7])
            for i in range(1, j):
                q[i] = expmap_to_quat(cfg[ft.config_slice(i)])
            wr = np.empty((j, 4))
            pos = np.empty((j, 3))
            wr[0], pos[0] = q[0], (0.0, cfg[3], 0.0)
            for i in range(1, j):
                par = skel.parents[i]
                wr[i] = quat_mul(wr[par], q[i])
                pos[i] = pos[par] + quat_apply(wr[par], skel.offsets[i])
            h[dc:ds] = 0.0 if t == 0 else ((pos - prev[a]) * model.fps).ravel()
            prev[a] = pos
        if t >= 3:
            elapsed += time.perf_counter() - t0
            cpu += time.process_time() - c0
    return elapsed / (n_agents * (n_frames - 3)), cpu / (n_agents * (n_frames - 3))


def crowd_rate(model: Model, plan: Plan, n: int, budget_s: float = 4.0, feet: str = "plant"
               ) -> tuple[float, float, int, float]:
    """(agent-frames per wall second, per CPU second of this process (all its threads), frames
    timed, tracemalloc peak bytes of one step)."""
    c = Crowd(model, n, seed=1, warmup=0, plan=plan, feet=feet)
    for _ in range(4):
        c.step()
    t0 = time.perf_counter()
    c.step()
    one = time.perf_counter() - t0
    frames = int(max(2, min(200, budget_s / max(one, 1e-6))))
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(frames):
        c.step()
    rate = n * frames / (time.perf_counter() - t0)
    cpu = n * frames / (time.process_time() - c0)
    tracemalloc.start()
    c.step()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return rate, cpu, frames, peak


def _top(pr: cProfile.Profile, frames: int) -> list[tuple[str, float]]:
    st = pstats.Stats(pr, stream=io.StringIO())
    rows = []
    for (file, line, fn), (_, _, tt, _, _) in st.stats.items():
        rows.append((f"{Path(file).name}:{line}({fn})", tt / frames))
    return sorted(rows, key=lambda r: -r[1])[:12]


def profile_step(model: Model, plan: Plan, n: int, frames: int = 5, feet: str = "plant"
                 ) -> list[tuple[str, float]]:
    """Own time per frame of the 12 costliest functions of a crowd step of ``n`` agents."""
    c = Crowd(model, n, seed=1, warmup=0, plan=plan, feet=feet)
    for _ in range(4):
        c.step()
    pr = cProfile.Profile()
    pr.enable()
    for _ in range(frames):
        c.step()
    pr.disable()
    return _top(pr, frames)


def profile_variant(model: Model, plan: Plan, n_frames: int) -> list[tuple[str, float]]:
    """The same for one variant sampled alone (``sample_raw``), per frame."""
    pr = cProfile.Profile()
    pr.enable()
    sample_raw(model, 1, n_frames, seed=3, plan=plan)
    pr.disable()
    return _top(pr, n_frames)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("--agents", default="1,10,100,1000,10000")
    ap.add_argument("--threads", type=int, default=None,
                    help="BLAS threads (needs threadpoolctl; default: the BLAS's own)")
    ap.add_argument("--crowd-threads", type=int, default=1,
                    help="threads the crowd steps agent blocks in (batched.Plan.build)")
    ap.add_argument("--feet", default="plant", choices=("plant", "lock", "raw"),
                    help="Crowd(feet=...) of the crowd rows; a 1000-agent 'raw' row is added")
    ap.add_argument("--backend", default="numpy", choices=("numpy", "compiled", "both"),
                    help="the predictor backend (Plan.build); both: compare the two")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    limit = nullcontext()
    if args.threads is not None:
        from threadpoolctl import threadpool_limits

        limit = threadpool_limits(args.threads)
    model = load(args.model)
    fps = int(round(model.fps))
    with limit:
        if args.backend == "both":
            return backends_table(args.model, model, fps, matmul_gflops(), args.out,
                                  crowd_rate)
        return _bench(model, fps, [int(a) for a in args.agents.split(",")], args)


def _bench(model: Model, fps: int, agents: list[int], args) -> int:
    load0 = os.getloadavg()
    gf_mm = matmul_gflops()
    t0 = time.perf_counter()
    plan = Plan.build(model, args.crowd_threads, backend=args.backend)
    plan_ms = (time.perf_counter() - t0) * 1e3
    flops = plan.flops_per_agent(plan.steady_case)
    rows = []
    sizes = [(n, args.feet) for n in agents]
    if args.feet != "raw" and 1000 in agents:
        sizes.append((1000, "raw"))
    for n, feet in sizes:
        rate, cpu, frames, peak = crowd_rate(model, plan, n, feet=feet)
        rows.append({"agents": n, "feet": feet, "agent_frames_per_s": rate,
                     "agent_frames_per_cpu_s": cpu, "frames_timed": frames,
                     "realtime_x": rate / (n * model.fps), "gflops": rate * flops / 1e9,
                     "step_peak_mb": peak / 2 ** 20})
    n_frames = 10 * fps
    sample_raw(model, 1, 8, plan=plan)
    t0, c0 = time.perf_counter(), time.process_time()
    sample_raw(model, 1, n_frames, seed=3, plan=plan)
    variant_ms = (time.perf_counter() - t0) * 1e3
    variant_cpu_ms = (time.process_time() - c0) * 1e3
    naive_s, naive_cpu = naive_frames(model, 2, 8)
    naive = {"agent_frames_per_s": 1 / naive_s, "agent_frames_per_cpu_s": 1 / naive_cpu,
             "variant_10s_ms": naive_s * n_frames * 1e3,
             "variant_10s_cpu_ms": naive_cpu * n_frames * 1e3}
    prof = profile_step(model, plan, 1000 if 1000 in agents else max(agents), feet=args.feet)
    vprof = profile_variant(model, plan, n_frames)
    res = {
        "model": str(args.model), "fps": model.fps, "joints": model.n_joints,
        "units": len(model.units), "flops_per_agent_frame": flops,
        "plan_build_ms": plan_ms, "matmul_gflops": gf_mm, "threads": args.threads,
        "crowd_threads": args.crowd_threads,
        "loadavg_before": load0, "loadavg_after": os.getloadavg(), "crowd": rows,
        "variant_10s_ms": variant_ms, "variant_10s_cpu_ms": variant_cpu_ms, "naive": naive,
        "speedup_vs_naive_variant": naive["variant_10s_ms"] / variant_ms,
        "speedup_vs_naive_crowd_max": max(r["agent_frames_per_s"] for r in rows)
        / naive["agent_frames_per_s"],
        "speedup_vs_naive_crowd_max_cpu": max(r["agent_frames_per_cpu_s"] for r in rows)
        / naive["agent_frames_per_cpu_s"],
        "speedup_vs_naive_variant_cpu": naive["variant_10s_cpu_ms"] / variant_cpu_ms,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "profile_1000_s_per_frame": prof, "profile_variant_s_per_frame": vprof,
        "backend": args.backend, "python": sys.version.split()[0],
        "numpy": np.__version__,
    }
    print(f"model {args.model} ({model.n_joints} joints, {len(res['crowd'])} sizes) at "
          f"{model.fps:g} Hz; {flops / 1e6:.2f} MFLOP per agent-frame; load {load0[0]:.1f}")
    print(f"matmul 1000^2: {gf_mm:.1f} GFLOP/s")
    print(f"{'agents':>7} {'feet':>5} {'agent-frames/s':>15} {'per CPU-s':>10} "
          f"{'x realtime':>10} {'GFLOP/s':>8} {'% matmul':>8} {'step MB':>8}")
    for r in rows:
        print(f"{r['agents']:>7} {r['feet']:>5} {r['agent_frames_per_s']:>15.0f} "
              f"{r['agent_frames_per_cpu_s']:>10.0f} {r['realtime_x']:>10.2f} "
              f"{r['gflops']:>8.2f} {100 * r['gflops'] / gf_mm:>8.1f} {r['step_peak_mb']:>8.1f}")
    print(f"one 10 s variant: batched {variant_ms:.0f} ms ({variant_cpu_ms:.0f} ms CPU), naive "
          f"{naive['variant_10s_ms']:.0f} "
          f"ms ({res['speedup_vs_naive_variant']:.1f}x); naive loop "
          f"{naive['agent_frames_per_s']:.0f} agent-frames/s, best batched "
          f"{res['speedup_vs_naive_crowd_max']:.0f}x that (CPU time: variant "
          f"{res['speedup_vs_naive_variant_cpu']:.1f}x, crowd "
          f"{res['speedup_vs_naive_crowd_max_cpu']:.0f}x)")
    print(f"peak RSS {res['peak_rss_mb']:.0f} MB; load after {res['loadavg_after'][0]:.1f}")
    print("where a 1000-agent frame goes (s per frame, own time):")
    for name, s in prof[:8]:
        print(f"  {s * 1e3:8.2f} ms  {name}")
    print("where a frame of one variant alone goes (s per frame, own time):")
    for name, s in vprof[:8]:
        print(f"  {s * 1e6:8.1f} us  {name}")
    out = args.out or Path(__file__).parent / "results" / f"bench_runtime_{fps}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
