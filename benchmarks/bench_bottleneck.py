"""Issue 15's targets on its sample scenario: the bottleneck of samples/jupedsim_bottleneck.py.

    python benchmarks/bench_bottleneck.py [--agents 200] [--seconds 30] [--model FILE]
        [--out FILE]

JuPedSim moves ``--agents`` pedestrians from the room towards the 1 m passage; varimo follows
them (``varimo.integrations.jupedsim``). Scored (``trainer.evaluate.tracking``) over the agents
present from the first second to the end (most of the crowd: few reach the exit in 30 s):
the root's distance to JuPedSim's position (95th percentile of the frames moving faster than
0.3 m/s), the heading against JuPedSim's velocity as it is and averaged over 1 s (in the jam
JuPedSim's velocities flick about from one 0.01-s step to the next, backwards too, which no
walker turns to face), the lowest foot, the slower foot while moving. Prints them and writes
``benchmarks/results/bench_bottleneck.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import runpy
import time
from pathlib import Path

import numpy as np

from varimo.integrations.jupedsim import JuPedSimCrowd
from varimo.runtime import Crowd, load
from varimo.trainer.evaluate import tracking as tk

HERE = Path(__file__).resolve().parent
SAMPLE = HERE.parent / "samples" / "jupedsim_bottleneck.py"


def record(model, agents: int, seconds: float, seed: int = 0) -> tuple[tk.FollowRun, int]:
    """The run as a ``FollowRun`` of the agents present from 1 s to the end, and their count."""
    sim = runpy.run_path(str(SAMPLE))["bottleneck"](agents, seed)
    coupled = JuPedSimCrowd(sim, Crowd(model, 0, seed=seed))
    frames = []
    for _ in range(int(round(seconds * model.fps))):
        f = coupled.step()
        frames.append((f.ids.copy(), f.frame.root_positions.copy(), f.frame.rotations.copy(),
                       f.commanded.copy(), f.velocities.copy()))
    start = int(model.fps)
    keep = sorted(set.intersection(*(set(f[0].tolist()) for f in frames[start:])))
    cols = []
    for ids, *arrays in frames[start:]:
        row = {int(i): j for j, i in enumerate(ids)}
        idx = [row[i] for i in keep]
        cols.append([a[idx] for a in arrays])
    root, rots, cmd, vel = (np.array([c[k] for c in cols]) for k in range(4))
    return tk.FollowRun(root, rots, cmd, vel, np.zeros(root.shape[:2])), len(keep)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=str(HERE.parent / "samples" / "cmu07_walk.npz"))
    ap.add_argument("--agents", type=int, default=200)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--out", default=str(HERE / "results" / "bench_bottleneck.json"))
    args = ap.parse_args()
    model = load(args.model)
    t0 = time.perf_counter()
    run, n = record(model, args.agents, args.seconds)
    wall = time.perf_counter() - t0
    raw = tk.tracking_figures(model, run)
    smooth = tk.tracking_figures(model, run, heading_smooth_s=1.0)
    speed = np.hypot(run.velocity[..., 0], run.velocity[..., 1])
    res = {"model": args.model, "agents": args.agents, "scored_agents": n,
           "seconds": args.seconds, "wall_s": wall, "moving_share": float(np.mean(speed > 0.3)),
           "median_speed_m_s": float(np.median(speed)), "figures": raw,
           "heading_p95_deg_1s": smooth["heading_p95_deg"], "load": os.getloadavg()}
    print(f"{args.agents} agents, {args.seconds:g} s ({wall:.0f} s of run); scored: {n} agents "
          f"present throughout, moving (> 0.3 m/s) {100 * res['moving_share']:.0f} % of frames, "
          f"median speed {res['median_speed_m_s']:.2f} m/s")
    print(f"root error p95 {raw['err_p95_m']:.3f} m (max {raw['err_max_m']:.2f}), heading p95 "
          f"{raw['heading_p95_deg']:.1f} deg against JuPedSim's velocity, "
          f"{res['heading_p95_deg_1s']:.1f} deg against it over 1 s; lowest foot "
          f"{raw['floor_cm']:+.1f} cm; slower foot while moving {raw['slower_foot_m_s']:.3f} m/s")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
