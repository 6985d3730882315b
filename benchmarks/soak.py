"""Soak run of a streamed crowd (issue 17): N agents for a simulated duration with agents
joining and leaving, RSS sampled every simulated minute; every frame must be finite and the
poses within the training takes' heading-free range. Prints a table and writes
``benchmarks/results/soak.json`` (``--out`` for another name).

    python benchmarks/soak.py [--agents 1000] [--seconds 3600] [--model samples/cmu07_walk.npz]
        [--churn 0.01] [--steer 0.1] [--check-every 1] [--seed 0] [--threads 2] [--out PATH]

Each simulated second about ``churn`` of the agents (1 %) are removed at random and as many
added with fresh ids, and about ``steer`` of them are sent towards a random point within 20 m.
The crowd steps at the model's frame rate. The pose range is the evaluation's
(``trainer.evaluate.posture.PoseRange``: the takes levelled as training prepares them, 0.1
body height of margin), over the model's training takes (its provenance) read from
``--mocap``; ``--check-every k`` tests every k-th frame against it (1: every frame). Finiteness
is checked on every frame (and ``Crowd.step`` itself raises ``NumericalError`` on a non-finite
frame; that ends the run with the count). RSS drift is (last - minute 1) / minute 1 of the
samples (the one before the first step has no compiled kernels or buffers yet).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def rss_mb() -> float:
    """Resident set size now, MB (``/proc/self/statm``; the peak from ``resource`` elsewhere)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE") / 1e6
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3


def pose_range(model, mocap: Path):
    """The evaluation's pose range over the model's training takes."""
    from varimo.trainer.dataset import prepare
    from varimo.trainer.evaluate.posture import PoseRange
    from varimo.trainer.takes import load_takes

    names = model.header.get("provenance", {}).get("takes", [])
    files = [f for n in names for f in mocap.rglob(f"{n}.bvh")]
    if not files:
        raise SystemExit(f"none of the model's training takes {names} under {mocap}")
    takes = prepare(load_takes(files), fps=model.fps).motions
    return PoseRange.from_takes(takes), len(files)


def outside(model, rng_, frame) -> np.ndarray:
    """(N,) True for agents whose pose is out of the range: the agents of one frame are packed
    as the frames of one Motion (the range test is per frame, heading-free)."""
    from varimo.runtime.skeleton import Motion

    m = Motion(model.skeleton, model.fps, np.array(frame.root_positions),
               np.array(frame.rotations))
    return rng_.outside(m)


def run(args: argparse.Namespace) -> dict:
    from varimo.runtime import Crowd, load
    from varimo.runtime.errors import NumericalError

    model = load(args.model)
    prange, n_takes = pose_range(model, Path(args.mocap))
    rng = np.random.default_rng(args.seed)
    crowd = Crowd(model, args.agents, seed=args.seed, threads=args.threads)
    fps = int(round(model.fps))
    frames = int(round(args.seconds * model.fps))
    per_min = 60 * fps
    rss = [(0.0, rss_mb())]
    nan_frames = out_n = checked = agent_frames = joined = 0
    error = None
    t0 = time.perf_counter()
    for t in range(frames):
        if t and t % fps == 0:  # one simulated second: churn and steering
            k = rng.binomial(crowd.n_agents, args.churn)
            if k:
                crowd.remove(rng.choice(crowd.ids, k, replace=False))
                crowd.add(k)
                joined += k
            s = rng.binomial(crowd.n_agents, args.steer)
            if s:
                ids = rng.choice(crowd.ids, s, replace=False)
                crowd.steer_to(rng.uniform(-20, 20, (s, 2)), ids)
        try:
            f = crowd.step()
        except NumericalError as exc:
            nan_frames += 1
            error = str(exc)
            break
        agent_frames += crowd.n_agents
        if not all(np.isfinite(a).all() for a in f):
            nan_frames += 1
        if t % args.check_every == 0:
            out_n += int(outside(model, prange, f).sum())
            checked += crowd.n_agents
        if (t + 1) % per_min == 0:
            rss.append(((t + 1) / model.fps, rss_mb()))
    wall = time.perf_counter() - t0
    if rss[-1][0] != frames / model.fps:
        rss.append((frames / model.fps, rss_mb()))
    values = [r for _, r in rss]
    return {
        "model": str(args.model), "agents": args.agents, "seconds": args.seconds,
        "fps": model.fps, "churn": args.churn, "steer": args.steer, "seed": args.seed,
        "threads": args.threads,
        "check_every": args.check_every, "range_takes": n_takes, "joined": joined,
        "rss_mb": {"first": values[0], "last": values[-1], "max": max(values),
                   "samples": [[s, r] for s, r in rss]},
        # from the first simulated minute: the sample before the first step holds neither
        # Numba's compiled kernels nor the crowd's buffers
        "rss_drift_pct": 100.0 * (values[-1] - values[min(1, len(values) - 1)])
        / values[min(1, len(values) - 1)],
        "nan_frames": nan_frames, "error": error,
        "out_of_range_share": out_n / max(checked, 1), "agent_frames": agent_frames,
        "agent_frames_per_s": agent_frames / wall, "wall_s": wall,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--agents", type=int, default=1000)
    p.add_argument("--seconds", type=float, default=3600.0, help="simulated seconds")
    p.add_argument("--model", default=str(ROOT / "samples" / "cmu07_walk.npz"))
    p.add_argument("--mocap", default=str(ROOT.parent / "shared" / "mocap"))
    p.add_argument("--churn", type=float, default=0.01, help="share replaced each second")
    p.add_argument("--steer", type=float, default=0.1, help="share steered each second")
    p.add_argument("--check-every", type=int, default=1, help="pose range every k-th frame")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="the crowd's threads (two cores)")
    p.add_argument("--out", default=str(RESULTS / "soak.json"))
    args = p.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    res = run(args)
    rows = [("agents x simulated s", f"{res['agents']} x {res['seconds']:g}"),
            ("agent-frames/s", f"{res['agent_frames_per_s']:,.0f}"),
            ("RSS first / last / max MB", "{first:.0f} / {last:.0f} / {max:.0f}".format(
                **res["rss_mb"])),
            ("RSS drift", f"{res['rss_drift_pct']:+.2f} %"),
            ("non-finite frames", str(res["nan_frames"])),
            ("out of pose range", f"{res['out_of_range_share']:.3%}"),
            ("agents joined", str(res["joined"]))]
    for k, v in rows:
        print(f"{k:<28}{v}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {out}")
    sys.exit(1 if res["nan_frames"] else 0)


if __name__ == "__main__":
    main()
