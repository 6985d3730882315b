"""JuPedSim + varimo benchmark: the combined step of a crowd JuPedSim moves and varimo animates,
in seconds per simulated second, with the share of each (issue 15).

    python benchmarks/bench_jupedsim.py [MODEL] [--agents 1000] [--seconds 10] [--warmup 1]
        [--backend auto|numpy|compiled] [--threads 2] [--out FILE]

The scene: ``--agents`` pedestrians spread over the first 30 m of a 60 m x 24 m hall, all bound
for an exit along its far wall (JuPedSim's collision-free speed model, desired speeds
1.0-1.5 m/s), so that for the first ~20 simulated seconds nobody leaves and the crowd is the
same size throughout. ``varimo.integrations.jupedsim.JuPedSimCrowd`` steps the two together
at the model's frame rate. After ``--warmup`` untimed simulated seconds (Numba's compile, the
first frames), ``--seconds`` simulated seconds are timed:

- jupedsim: ``Simulation.iterate`` and reading every agent (``snapshot``), through a proxy
  that times those calls;
- varimo: the rest of the combined step (membership, interpolation, follow, ``Crowd.step``);
- matmul: ``A @ B`` of two 1000 x 1000 float64 matrices, the machine's own NumPy speed; the
  combined cost is also given in matmuls per simulated second, which compares across machines
  better than seconds do.

Prints a table and writes ``benchmarks/results/bench_jupedsim_<fps>.json`` (or ``--out``); the
load average is recorded with the timings.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from bench_runtime import matmul_gflops

HERE = Path(__file__).resolve().parent
HALL = (0.0, 0.0, 60.0, 24.0)
START = (0.5, 0.5, 30.0, 23.5)
EXIT = (59.0, 0.0, 60.0, 24.0)


class TimedSimulation:
    """Forwards to a ``jupedsim.Simulation`` and adds up the seconds spent in ``iterate`` and
    in reading the agents (``agents()`` is read out in full inside the timed call)."""

    def __init__(self, sim) -> None:
        self._sim = sim
        self.seconds = 0.0

    def iterate(self, count: int = 1) -> None:
        t = time.perf_counter()
        self._sim.iterate(count)
        self.seconds += time.perf_counter() - t

    def agents(self):
        t = time.perf_counter()
        out = list(self._sim.agents())
        self.seconds += time.perf_counter() - t
        return out

    def __getattr__(self, name):
        return getattr(self._sim, name)


def hall(n: int, seed: int = 0):
    import jupedsim as jps
    import shapely

    sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(), geometry=shapely.box(*HALL))
    exit_ = sim.add_exit_stage(shapely.box(*EXIT))
    journey = sim.add_journey(jps.JourneyDescription([exit_]))
    starts = jps.distribute_by_number(polygon=shapely.box(*START), number_of_agents=n,
                                      distance_to_agents=0.5, distance_to_polygon=0.25,
                                      seed=seed)
    for p, v in zip(starts, np.random.default_rng(seed).uniform(1.0, 1.5, n), strict=True):
        sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(
            position=p, journey_id=journey, stage_id=exit_, desired_speed=float(v)))
    return sim


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path, nargs="?", default=HERE.parent / "samples" /
                    "cmu07_walk.npz")
    ap.add_argument("--agents", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds timed")
    ap.add_argument("--warmup", type=float, default=1.0, help="simulated seconds not timed")
    ap.add_argument("--backend", default="auto", choices=("auto", "numpy", "compiled"))
    ap.add_argument("--threads", type=int, default=2, help="the crowd's threads (two cores)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    from varimo.integrations.jupedsim import JuPedSimCrowd
    from varimo.runtime import Crowd, load

    model = load(args.model)
    fps = int(round(model.fps))
    load0 = os.getloadavg()
    gf_mm = matmul_gflops()
    matmul_s = 2 * 1000 ** 3 / gf_mm / 1e9
    sim = TimedSimulation(hall(args.agents))
    coupled = JuPedSimCrowd(sim, Crowd(model, 0, seed=1, backend=args.backend,
                                       threads=args.threads))
    for _ in range(int(round(args.warmup * model.fps))):
        coupled.step()
    frames = int(round(args.seconds * model.fps))
    sim.seconds, sizes = 0.0, []
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(frames):
        sizes.append(len(coupled.step().ids))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    simulated = frames / model.fps
    per_s = wall / simulated
    res = {
        "model": str(args.model), "fps": model.fps, "joints": model.n_joints,
        "backend": coupled.crowd.plan.backend, "threads": args.threads, "agents": args.agents,
        "agents_min": min(sizes), "agents_max": max(sizes),
        "dt": coupled.dt, "frames": frames, "simulated_s": simulated,
        "wall_s": wall, "cpu_s": cpu, "s_per_simulated_s": per_s,
        "realtime_x": 1 / per_s, "jupedsim_share": sim.seconds / wall,
        "varimo_share": 1 - sim.seconds / wall,
        "jupedsim_s_per_simulated_s": sim.seconds / simulated,
        "varimo_s_per_simulated_s": (wall - sim.seconds) / simulated,
        "matmul_gflops": gf_mm, "matmuls_per_simulated_s": per_s / matmul_s,
        "loadavg_before": load0, "loadavg_after": os.getloadavg(),
        "python": sys.version.split()[0], "numpy": np.__version__,
    }
    print(f"model {args.model} ({model.n_joints} joints) at {model.fps:g} Hz, JuPedSim step "
          f"{coupled.dt:g} s, backend {res['backend']}; load {load0[0]:.1f}")
    print(f"matmul 1000^2: {gf_mm:.1f} GFLOP/s ({matmul_s * 1e3:.1f} ms)")
    print(f"{'agents':>7} {'sim s':>6} {'s / sim s':>10} {'x realtime':>10} {'JuPedSim':>9} "
          f"{'varimo':>7} {'matmuls / sim s':>16}")
    print(f"{args.agents:>7} {simulated:>6.1f} {per_s:>10.3f} {res['realtime_x']:>10.2f} "
          f"{100 * res['jupedsim_share']:>8.1f}% {100 * res['varimo_share']:>6.1f}% "
          f"{res['matmuls_per_simulated_s']:>16.0f}")
    if min(sizes) != args.agents:
        print(f"note: the crowd held {min(sizes)}-{max(sizes)} agents while timed")
    out = args.out or HERE / "results" / f"bench_jupedsim_{fps}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
