"""Feet of streamed crowds: foot skating, floor penetration and jerk of the frames ``Crowd.step``
returns, with the online foot lock (``runtime/footlock.py``, the default) and without it, walking
free and steered to targets around them, against the captured takes and against whole clips
post-processed offline (``Model.sample``: blending + ``clean_feet``). Prints a table and writes
``benchmarks/results/bench_crowd_feet_<fps>.json``.

    python benchmarks/bench_crowd_feet.py MODEL TAKES... [--agents 8] [--seconds 10]
        [--plot docs/images/crowd_feet.png]

TAKES are the model's training takes (files or folders, as ``varimo train`` reads them); the
metrics are the evaluation's (docs/evaluation.md: ``FootReference`` thresholds from the takes at
30 Hz, jerk at 30 Hz), so the figures compare with docs/results.md's post-processing table;
speed is the root's ground speed over 0.25-s windows.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def plot_tracks(model, motions: dict, path: Path, seconds: float = 4.0) -> None:
    """Top view of both ankles of one agent over ``seconds`` (one panel per feet mode), frames
    where an ankle stands (under 0.1 m/s over 0.1 s) ringed: a planted foot leaves a ringed
    footprint, a gliding one a streak."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from varimo.runtime.kinematics import forward_kinematics

    fig, axes = plt.subplots(1, len(motions), figsize=(4.5 * len(motions), 4.5))
    for ax, (label, m) in zip(np.atleast_1d(axes), motions.items(), strict=True):
        f = int(round(seconds * m.fps))
        pos, _ = forward_kinematics(m.skeleton, m.rotations[:f], m.root_translation[:f])
        k = max(int(round(0.1 * m.fps)), 1)
        for j, color in zip(model.feet, ("tab:red", "tab:blue"), strict=False):
            ax.plot(pos[:, j, 0], pos[:, j, 2], ".", ms=2, color=color,
                    label=m.skeleton.names[j])
            v = np.linalg.norm(pos[k:, j, [0, 2]] - pos[:-k, j, [0, 2]], axis=-1) * m.fps / k
            still = np.nonzero(v < 0.1)[0] + k
            ax.plot(pos[still, j, 0], pos[still, j, 2], "o", ms=4, mfc="none", color="k",
                    label="standing (< 0.1 m/s)" if j == model.feet[0] else None)
        ax.plot(m.root_translation[:f, 0], m.root_translation[:f, 2], "-", lw=0.8,
                color="0.6", label="root")
        ax.set_aspect("equal")
        ax.set_title(f"feet={label}: ankles every frame, {seconds:g} s")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("takes", nargs="+")
    ap.add_argument("--agents", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=4)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--plot", type=Path, default=None,
                    help="also draw the first free agent's ankle tracks from above (PNG)")
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from varimo.runtime.clips import Variants
    from varimo.runtime.crowd import Crowd
    from varimo.runtime.model import load
    from varimo.trainer.dataset import prepare
    from varimo.trainer.evaluate.gait import ground_speed
    from varimo.trainer.evaluate.naturalness import FootReference, mean_jerk
    from varimo.trainer.takes import load_takes

    model = load(args.model)
    takes = prepare(load_takes(args.takes)).motions
    ref = FootReference.from_takes(takes, feet=list(model.feet))
    n, frames = args.agents, int(round(args.seconds * model.fps))
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    targets = 4.0 * np.stack([np.sin(ang), np.cos(ang)], 1)  # all around, 4 m away

    runs = {"takes": takes}
    for steer in (False, True):
        for feet in ("raw", "lock", "plant"):
            c = Crowd(model, n, seed=args.seed, positions=np.zeros((n, 2)), feet=feet)
            if steer:
                c.steer_to(targets)
            trans, rots = c.record(frames)
            label = f"crowd {'steered' if steer else 'free'}, feet={feet}"
            runs[label] = Variants(trans, rots, model).motions()
    runs["whole clips, offline cleanup"] = model.sample(n, frames, seed=args.seed).motions()

    result = {"model": str(args.model), "fps": model.fps, "agents": n, "seconds": args.seconds,
              "rows": {}}
    print(f"{'':<32} {'skate cm/s':>10} {'contact':>8} {'below max cm':>13} {'jerk':>7} "
          f"{'speed m/s':>9}")
    for label, ms in runs.items():
        f = ref.measure(ms)
        j = mean_jerk(ms)
        sp = float(np.mean([ground_speed(mo) for mo in ms]))
        result["rows"][label] = {**f, "jerk": j, "speed": sp}
        print(f"{label:<32} {f['foot_skate_cm_s']:>10.1f} {f['contact_fraction']:>8.2f} "
              f"{f['floor_penetration_max_cm']:>13.1f} {j:>7.0f} {sp:>9.2f}")
    if args.plot:
        plot_tracks(model, {k: runs[f"crowd free, feet={k}"][0] for k in ("raw", "plant")},
                    args.plot)
        print(f"wrote {args.plot}")
    out = args.out or REPO / "benchmarks" / "results" / \
        f"bench_crowd_feet_{int(round(model.fps))}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=1, default=float))
    print(f"wrote {out}")


if __name__ == "__main__":
    sys.exit(main())
