"""Follow mode benchmark (issue 15): the speed-gait relation of real walks, how models follow
commanded speeds and paths, and what following costs.

    python benchmarks/bench_follow.py [--models samples/cmu07_walk.npz,other.npz]
        [--mocap ../shared/mocap] [--agents 4] [--seconds 8] [--out FILE]

1. The relation (``relation``): per CMU walk take (subject 07's walks, the odd brisk 07_12 left
   out as training leaves it out), its root speed and its cadence from the trainer's gait
   phase (``trainer.phase``), and the stride (speed per cycle); the exponent of cadence on
   speed in a log-log fit, which ``runtime.gait.CADENCE_EXPONENT`` holds.
2. Per model and commanded speed 0.6-1.6 m/s (``trainer.evaluate.tracking``: N agents on a
   straight line, the first second left out as the start): cadence, stride, tracking p95,
   heading p95, slower foot, floor; then the three reference paths (a ramp of speeds, a stop
   and a start, a U-turn).
3. Cost: a 1 000-agent crowd's step following against the same crowd walking freely (a ratio
   in one process).
4. Churn (``--churn-steps``): a following crowd of 100 agents that loses two agents and gains
   two every step, its resident memory sampled every 1 000 steps (flat within 5 %: no leak),
   and no non-finite frame.

Prints the tables and writes ``benchmarks/results/bench_follow.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import time
from pathlib import Path

import numpy as np

from varimo.runtime import Crowd, load
from varimo.runtime.gait import CADENCE_EXPONENT
from varimo.trainer.evaluate import tracking as tk

SPEEDS = (0.6, 0.8, 1.0, 1.2, 1.4, 1.6)
PATHS = {"ramp 0.6-1.6": (tk.line((0.6, 1.6), (0.0, 10.0)), 10.0),
         "stop and go": (tk.stop_and_go(), 12.0), "U-turn": (tk.u_turn(), 9.0)}


def relation(mocap: Path) -> dict:
    """Speed, cadence and stride of the CMU 07 walks, and the log-log exponent."""
    from varimo.trainer.dataset import prepare
    from varimo.trainer.phase_dataset import prepare_phase
    from varimo.trainer.takes import load_takes

    takes = [t for t in load_takes(mocap / "cmu-daz-bvh" / "07") if "07_12" not in t.name]
    ts = prepare(takes)
    ps = prepare_phase(ts, kind="cyclic")
    rows = []
    for take, track in zip(ts.takes, ps.tracks, strict=True):
        cycles = float(track.rate.mean() / (2 * np.pi))
        speed = float(np.hypot(take.config[:, 0], take.config[:, 1]).mean())
        rows.append({"take": take.name, "speed_m_s": speed, "cadence_steps_min": 120 * cycles,
                     "stride_m": speed / cycles})
    v = np.array([[r["speed_m_s"], r["cadence_steps_min"]] for r in rows])
    slope, icpt = np.polyfit(np.log(v[:, 0]), np.log(v[:, 1]), 1)
    return {"takes": rows, "exponent": float(slope), "intercept": float(icpt)}


def follow_speeds(model, agents: int, seconds: float, speeds=SPEEDS) -> list[dict]:
    out = []
    for v in speeds:
        run = tk.follow_path(model, tk.line((v,)), seconds, n_agents=agents, seed=11)
        skip = int(model.fps)  # the start
        run = tk.FollowRun(*(a[skip:] for a in run))
        out.append({"speed_m_s": v, **tk.tracking_figures(model, run)})
    return out


def follow_paths(model, agents: int) -> list[dict]:
    out = []
    for name, (path, seconds) in PATHS.items():
        run = tk.follow_path(model, path, seconds, n_agents=agents, seed=12)
        out.append({"path": name, **tk.tracking_figures(model, run)})
    return out


def cost(model, n: int = 1000, frames: int = 30) -> dict:
    """Seconds per step of n agents walking freely and following, after a warm-up."""
    res = {}
    for mode in ("free", "follow"):
        crowd = Crowd(model, n, seed=1)
        p = crowd.step().root_positions[:, [0, 2]].copy()
        vel = np.tile([0.0, 1.2], (n, 1))
        for _ in range(5):
            crowd.step()
        t = time.perf_counter()
        for k in range(frames):
            if mode == "follow":
                crowd.follow(p + (k + 1) * vel / model.fps, vel)
            crowd.step()
        res[mode] = (time.perf_counter() - t) / frames
    res["ratio"] = res["follow"] / res["free"]
    return res


def _rss_mb() -> float:
    """Resident memory now (MB), from /proc (ru_maxrss is the peak)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def churn(model, steps: int, n: int = 100, every: int = 1000) -> dict:
    """A following crowd of ``n`` agents, two removed and two added each step, for ``steps``."""
    rng = np.random.default_rng(0)
    crowd = Crowd(model, n, seed=2, positions=rng.uniform(-20, 20, (n, 2)))
    goal = rng.uniform(-20, 20, (n, 2))
    rss, bad = [], 0
    for k in range(steps):
        here = crowd.step().root_positions[:, [0, 2]]
        bad += 0 if np.isfinite(here).all() else 1
        d = goal[: len(here)] - here
        v = 1.2 * d / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)[:, None]
        crowd.follow(here + v / model.fps, v)
        crowd.remove(crowd.ids[:2])
        crowd.add(2, positions=rng.uniform(-20, 20, (2, 2)))
        goal = np.concatenate([goal[2:], rng.uniform(-20, 20, (2, 2))])
        if k % every == 0 or k == steps - 1:
            rss.append(_rss_mb())
    base = rss[1] if len(rss) > 2 else rss[0]  # after the first 1 000 steps' warm-up
    return {"steps": steps, "agents": n, "rss_mb": rss, "drift": rss[-1] / base - 1.0,
            "non_finite_frames": bad}


def plot(result: dict, path: str) -> None:
    """Cadence and stride against speed: the takes' and each model's when followed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    rel = result.get("relation")
    for ax, key, label in ((axes[0], "cadence_steps_min", "cadence (steps/min)"),
                           (axes[1], "stride_m", "stride (m per cycle)")):
        if rel:
            ax.scatter([r["speed_m_s"] for r in rel["takes"]], [r[key] for r in rel["takes"]],
                       color="k", s=18, label="CMU 07 takes")
        for name, m in result["models"].items():
            ax.plot([r["speed_m_s"] for r in m["speeds"]], [r[key] for r in m["speeds"]],
                    "o-", label=f"following: {Path(name).stem}")
        ax.set_xlabel("speed (m/s)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def _table(rows: list[dict], key: str) -> str:
    cols = ["err_p95_m", "heading_p95_deg", "slower_foot_m_s", "floor_cm",
            "cadence_steps_min", "stride_m"]
    head = f"{key:>14s} " + " ".join(f"{c:>17s}" for c in cols)
    lines = [head]
    for r in rows:
        lines.append(f"{r[key]!s:>14s} " + " ".join(f"{r[c]:17.3f}" for c in cols))
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default="samples/cmu07_walk.npz")
    ap.add_argument("--mocap", default=os.environ.get("VARIMO_MOCAP", "../shared/mocap"))
    ap.add_argument("--agents", type=int, default=4)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--speeds", default=",".join(map(str, SPEEDS)),
                    help="commanded speeds, m/s (a run model: around its own pace)")
    ap.add_argument("--paths", action=argparse.BooleanOptionalAction, default=True)
    ap.add_argument("--churn-steps", type=int, default=10000)
    ap.add_argument("--out", default="benchmarks/results/bench_follow.json")
    ap.add_argument("--plot", default="", help="also draw the speed-gait curve to this PNG")
    args = ap.parse_args()
    result = {"load": os.getloadavg(), "cadence_exponent_used": CADENCE_EXPONENT, "models": {}}
    mocap = Path(args.mocap)
    if (mocap / "cmu-daz-bvh" / "07").is_dir():
        rel = result["relation"] = relation(mocap)
        print("CMU 07 walks: speed, cadence, stride per take")
        for r in rel["takes"]:
            print(f"  {r['take']:8s} {r['speed_m_s']:5.2f} m/s {r['cadence_steps_min']:6.1f} "
                  f"steps/min {r['stride_m']:5.2f} m")
        print(f"  cadence ~ speed^{rel['exponent']:.3f} (runtime uses {CADENCE_EXPONENT})")
    for path in args.models.split(","):
        model = load(path)
        speeds = follow_speeds(model, args.agents, args.seconds,
                               tuple(float(v) for v in args.speeds.split(",")))
        paths = follow_paths(model, args.agents) if args.paths else []
        c = cost(model)
        result["models"][path] = {"fps": model.fps, "speeds": speeds, "paths": paths,
                                  "cost_s_per_step_1000": c}
        print(f"\n{path} ({model.fps:g} Hz), {args.agents} agents, {args.seconds:g} s per speed")
        print(_table(speeds, "speed_m_s"))
        if paths:
            print(_table(paths, "path"))
        print(f"1000 agents: {c['free'] * 1e3:.1f} ms a step free, {c['follow'] * 1e3:.1f} ms "
              f"following ({c['ratio']:.2f}x)")
    if args.churn_steps:
        ch = result["churn"] = churn(load(args.models.split(",")[0]), args.churn_steps)
        print(f"\nchurn: {ch['steps']} steps of {ch['agents']} agents, 2 out and 2 in each: RSS "
              f"{' '.join(f'{r:.0f}' for r in ch['rss_mb'])} MB, drift {ch['drift']:+.1%} "
              f"from step 1000, {ch['non_finite_frames']} non-finite frames")
    if args.plot:
        plot(result, args.plot)
        print(f"wrote {args.plot}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
