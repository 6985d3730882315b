"""Training and baking past one process (issue 14): in process against a local Dask cluster.

    python benchmarks/bench_distributed.py [--workers 2] [--bake-agents 2000] [--seconds 10]
        [--skip-library] [--out FILE]

All in one run on this machine, so the ratios hold even when it is busy (the load average is
recorded):

- the machine's own ceiling: a fixed NumPy workload in 1 and in ``--workers`` processes;
- task overhead: 400 empty tasks through ``varimo.cluster.Pool`` on the cluster, per task;
- training the 12 CMU 07 walks (the trainer leaves the odd 07_12 out): in process, then its
  joints as tasks on the cluster; the serial share is the wall time outside the fits;
- a five-action library (CMU walks 07, runs 09, jumps 13; HDM05 hops and squats of actor bd)
  with ``varimo train --each``: in process, then one task per action on the cluster;
- baking ``--bake-agents`` x ``--seconds`` of the bundled model (npz clip files, 64 variants a
  shard) on clusters of 1 and of ``--workers`` workers: clips per second and the overhead per
  shard (wall time x workers minus the shards' own compute, per shard);
- scaling past this machine, projected from those figures (Amdahl's law with the measured serial
  share, plus the measured per-task overhead): a 100-action library and a 100 000-clip bake on
  16 and 64 workers.

Prints a table and writes ``benchmarks/results/bench_distributed.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MOCAP = REPO.parent / "shared" / "mocap"
SAMPLE = REPO / "samples" / "cmu07_walk.npz"


def _noop(shared, item):
    return item


def task_overhead(pool, n: int = 400) -> float:
    """Seconds per empty task, submit to result."""
    pool.ordered(_noop, range(8))  # warm: the workers import what the tasks need
    t0 = time.perf_counter()
    pool.ordered(_noop, range(n))
    return (time.perf_counter() - t0) / n


def _numpy_work(shared, item) -> float:
    """A fixed NumPy workload (factorisations and elementwise work, like a fit's); seconds."""
    import numpy as np

    a = np.random.default_rng(0).standard_normal((300, 300))
    a = a @ a.T + 300 * np.eye(300)
    t0 = time.perf_counter()
    for _ in range(150):
        np.linalg.cholesky(a)
        np.linalg.solve(a, a[:, :10])
        np.exp(a)
    return time.perf_counter() - t0


def parallel_ceiling(workers: int) -> float:
    """How much faster ``workers`` processes get through the same NumPy work than one: the
    most any scheduler can gain on this machine (below ``workers`` when cores share a
    physical core or its caches)."""
    from varimo.cluster import open_pool

    with open_pool("local", 1, quiet=True) as pool:
        one = sum(pool.ordered(_numpy_work, range(2 * workers)))
    with open_pool("local", workers, quiet=True) as pool:
        t0 = time.perf_counter()
        pool.ordered(_numpy_work, range(2 * workers))
        many = time.perf_counter() - t0
    return one / many


def train_walks(pool) -> dict:
    from varimo.trainer import Trainer, TrainOptions, load_takes

    takes = load_takes([MOCAP / "cmu-daz-bvh" / "07"])
    t0 = time.perf_counter()
    tr = Trainer(TrainOptions(), pool=pool).fit(takes)
    wall = time.perf_counter() - t0
    return {"wall_s": wall, "fit_s": sum(r.seconds for r in tr.summary_),
            "takes": len(tr.header_["provenance"]["takes"])}


def _action_folders(root: Path) -> list[Path]:
    """One folder per action (HDM05's actor bd only: one skeleton per model)."""
    out = [MOCAP / "cmu-daz-bvh" / s for s in ("07", "09", "13")]
    for action in ("hopBothLegs1hops", "squat1Reps"):
        d = root / action
        d.mkdir(parents=True)
        for f in sorted((MOCAP / "hdm05" / action).glob("HDM_bd_*")):
            (d / f.name).symlink_to(f)
        (d / "HDM_bd.asf").symlink_to(MOCAP / "hdm05" / "HDM_bd.asf")  # found beside the takes
        out.append(d)
    return out


def train_library(spec: str, workers: int, root: Path) -> dict:
    from varimo import cli

    out = root / f"models_{spec}"
    args = ["train", *map(str, _action_folders(root / f"takes_{spec}")), "--each", "-o",
            str(out), "--scheduler", spec, "--workers", str(workers)]
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        code = cli.main(args)
    wall = time.perf_counter() - t0
    text = buf.getvalue()
    table = text[text.index("trained "):]
    return {"wall_s": wall, "exit": code, "summary": table,
            "files": {p.name: p.read_bytes() for p in sorted(out.glob("*.npz"))}}


def bake(pool, agents: int, seconds: float, root: Path) -> dict:
    from varimo.library import BakeSpec, bake_library, file_digest
    from varimo.runtime.model import load

    model = load(SAMPLE)
    spec = BakeSpec(model=str(SAMPLE), model_sha256=file_digest(SAMPLE), agents=agents,
                    frames=int(round(seconds * model.fps)), formats=("npz",), shard_size=64)
    t0 = time.perf_counter()
    bake_library(spec, root, pool, model.fps)
    return {"wall_s": time.perf_counter() - t0, "shards": len(spec.shards()),
            "clips_per_s": agents / (time.perf_counter() - t0)}


def amdahl(total_s: float, serial: float, tasks: int, overhead_s: float, workers: int) -> float:
    """Projected wall time on ``workers``: the serial share runs alone, the rest spread evenly
    (whole tasks: no faster than one task's share), plus the per-task overhead spread too."""
    par = total_s * (1 - serial)
    per_task = par / tasks
    return total_s * serial + math.ceil(tasks / workers) * per_task + tasks * overhead_s / workers


def main(argv: list[str] | None = None) -> int:
    from varimo.cluster import open_pool

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--bake-agents", type=int, default=2000)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--skip-library", action="store_true")
    ap.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" /
                    "bench_distributed.json")
    args = ap.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    res: dict = {"workers": args.workers, "cores": os.cpu_count(),
                 "loadavg_before": os.getloadavg()}
    args.out.parent.mkdir(parents=True, exist_ok=True)

    def keep() -> None:  # after every stage: a failure later does not lose what was measured
        args.out.write_text(json.dumps(res, indent=1))

    res["parallel_ceiling"] = parallel_ceiling(args.workers)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        with open_pool("none") as pool:
            res["train_walks_none"] = train_walks(pool)
        keep()
        t0 = time.perf_counter()
        with open_pool("local", args.workers, quiet=True) as pool:
            res["cluster_start_s"] = time.perf_counter() - t0
            res["task_overhead_ms"] = task_overhead(pool) * 1e3
            res["train_walks_local"] = train_walks(pool)
        keep()
        if not args.skip_library:
            a = train_library("none", 1, root)
            b = train_library("local", args.workers, root)
            res["library"] = {"none_s": a["wall_s"], "local_s": b["wall_s"],
                              "identical": a["files"] == b["files"],
                              "models": len(a["files"]), "summary_none": a["summary"],
                              "summary_local": b["summary"]}
            keep()
        for w in (1, args.workers):
            with open_pool("local", w, quiet=True) as pool:
                res[f"bake_{w}"] = bake(pool, args.bake_agents, args.seconds, root / f"b{w}")
            keep()
    res["loadavg_after"] = os.getloadavg()
    _derive(res, args)
    keep()
    _print(res, args)
    return 0


def _derive(res: dict, args) -> None:
    w = args.workers
    tn, tl = res["train_walks_none"], res["train_walks_local"]
    tn["serial_share"] = 1 - tn["fit_s"] / tn["wall_s"]
    res["train_walks_speedup"] = tn["wall_s"] / tl["wall_s"]
    b1, bw = res["bake_1"], res[f"bake_{w}"]
    res["bake_speedup"] = b1["wall_s"] / bw["wall_s"]
    # per shard: what the workers spent beyond the one-worker run's compute share
    res["bake_overhead_per_shard_s"] = max(0.0, (bw["wall_s"] * w - b1["wall_s"])
                                           / bw["shards"])
    # projections: the serial share of the bake is the client's per-shard bookkeeping
    over = res["task_overhead_ms"] / 1e3
    lib = res.get("library")
    proj = {}
    if lib:
        per_action = lib["none_s"] / lib["models"]
        # --each on a cluster: one task per action, nothing serial but the client loop
        for k in (16, 64):
            proj[f"library_100_actions_{k}_workers_min"] = amdahl(
                100 * per_action, 0.0, 100, over, k) / 60
        proj["library_100_actions_1_worker_min"] = 100 * per_action / 60
    per_clip = b1["wall_s"] / args.bake_agents
    for k in (16, 64):
        proj[f"bake_100000_clips_{k}_workers_min"] = amdahl(
            100_000 * per_clip, 0.0, math.ceil(100_000 / 64),
            over + res["bake_overhead_per_shard_s"], k) / 60
    proj["bake_100000_clips_1_worker_min"] = 100_000 * per_clip / 60
    res["projection"] = proj


def _print(res: dict, args) -> None:
    w = args.workers
    tn, tl = res["train_walks_none"], res["train_walks_local"]
    print(f"load {res['loadavg_before'][0]:.2f} -> {res['loadavg_after'][0]:.2f}; "
          f"cluster of {w} started in {res['cluster_start_s']:.1f} s; "
          f"{res['task_overhead_ms']:.2f} ms per empty task")
    print(f"{args.workers} processes of NumPy work go {res['parallel_ceiling']:.2f}x as fast as "
          "one on this machine (the most a cluster can gain here)")
    print(f"{'measurement':<44} {'in process':>11} {f'{w} workers':>11} {'speed-up':>9}")
    print(f"{'train 12 CMU 07 walks, wall s':<44} {tn['wall_s']:>11.1f} {tl['wall_s']:>11.1f} "
          f"{res['train_walks_speedup']:>9.2f}")
    print(f"  serial share (wall outside the fits): {tn['serial_share']:.2f}")
    if "library" in res:
        lib = res["library"]
        print(f"{'five-action library (--each), wall s':<44} {lib['none_s']:>11.1f} "
              f"{lib['local_s']:>11.1f} {lib['none_s'] / lib['local_s']:>9.2f}")
        print(f"  model files identical in process and on the cluster: {lib['identical']}")
    b1, bw = res["bake_1"], res[f"bake_{w}"]
    print(f"{f'bake {args.bake_agents} x {args.seconds:g} s, clips/s (1 worker)':<44} "
          f"{b1['clips_per_s']:>11.1f} {bw['clips_per_s']:>11.1f} {res['bake_speedup']:>9.2f}")
    print(f"  overhead per shard: {res['bake_overhead_per_shard_s']:.3f} s")
    for k, v in res["projection"].items():
        print(f"  projected {k}: {v:.1f}")


if __name__ == "__main__":
    raise SystemExit(main())
