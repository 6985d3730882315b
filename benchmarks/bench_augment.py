"""How the perturbed-copy augmentation (``trainer/dataset.Augmentation``) shapes long samples:
for each (copies, alpha) a model of the 11 regular CMU 07 walks is trained at the given rate and
6 variants of 60 s are sampled (raw frames); per setting the gait period
(``evaluate.gait.gait_period``: the sinusoid that best fits the thighs; the README's table was
measured with the autocorrelation of the thigh's main DOF), thigh swing (peak to peak over the
last 10 s), the joints' motion (std over the first 10 s of every modelled DOF, mean), forward
speed (heading frame),
the slower foot's ground speed (median over 0.1-s steps: gliding), the share of DOF-frames of
the last 10 s outside the takes' range widened by 5 degrees, and jerk (evaluation definition,
30 Hz), against the takes. Prints a table and writes
``benchmarks/results/bench_augment_<fps>.json``.

    python benchmarks/bench_augment.py [--fps 30] [--settings 2:0.5,3:0.5] [--mocap ../shared/mocap]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def gait(motion, feet: list[int], thighs: list[int], window_s: float = 10.0) -> dict[str, float]:
    from varimo.runtime import features as ft
    from varimo.runtime.kinematics import forward_kinematics
    from varimo.trainer.evaluate.gait import gait_period
    from varimo.trainer.evaluate.naturalness import slower_foot_speed

    fps = motion.fps
    cfg = ft.motion_config(motion.rotations, motion.root_translation, fps)
    thigh = motion.skeleton.names.index("rThigh")
    ex = cfg[:, ft.config_slice(thigh)]
    k = int(np.argmax(ex.std(0)))
    pos, _ = forward_kinematics(motion.skeleton, motion.rotations, motion.root_translation)
    slow = slower_foot_speed(pos[:, feet], fps)
    w = min(int(window_s * fps), len(ex))
    first = cfg[:min(int(10 * fps), len(cfg)), ft.ROOT_DIMS:]
    return {"period_s": gait_period(motion, thighs), "swing_rad": float(np.ptp(ex[-w:, k])),
            "forward_m_s": float(cfg[:, 1].mean()), "slower_foot_m_s": float(np.median(slow)),
            "dof_std_rad": float(first.std(0).mean())}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--settings", default="2:0.5,3:0.5", help="copies:alpha,...")
    ap.add_argument("--mocap", default=str(REPO.parent / "shared" / "mocap"))
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from varimo.runtime.clips import Variants, sample_raw
    from varimo.trainer.dataset import prepare
    from varimo.trainer.evaluate.gait import thigh_dofs
    from varimo.trainer.evaluate.naturalness import mean_jerk, out_of_range_fraction
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.takes import load_takes
    from varimo.trainer.trainer import Trainer

    folder = Path(args.mocap) / "cmu-daz-bvh" / "07"
    walks = [m for m in load_takes([folder]) if m.name != "07_12"]  # as samples/README.md
    takes = prepare(walks).motions
    thighs = thigh_dofs(takes)
    feet = None
    rows = {}
    for item in args.settings.split(","):
        copies, alpha = item.split(":")
        opts = replace(TrainOptions(fps=args.fps), augment_copies=int(copies),
                       augment_alpha=float(alpha))
        t0 = time.perf_counter()
        model = Trainer(opts).fit(walks).model_
        fit = time.perf_counter() - t0
        feet = list(model.feet)
        if "takes" not in rows:
            g = [gait(m, feet, thighs, window_s=m.n_frames / m.fps) for m in takes]
            rows["takes"] = {k: float(np.nanmean([r[k] for r in g])) for k in g[0]}
            rows["takes"].update(out_of_range=0.0, jerk=mean_jerk(takes))
        n = int(round(args.seconds * model.fps))
        trans, rots = sample_raw(model, 6, n, seed=4)
        skip = int(2 * model.fps)
        ms = Variants(trans[:, skip:], rots[:, skip:], model).motions()
        g = [gait(m, feet, thighs) for m in ms]
        last = Variants(trans[:, -int(10 * model.fps):], rots[:, -int(10 * model.fps):],
                        model).motions()
        row = {k: float(np.nanmean([r[k] for r in g])) for k in g[0]}
        row.update(swing_max_rad=float(max(r["swing_rad"] for r in g)),
                   out_of_range=out_of_range_fraction(takes, last, margin=np.radians(5.0)),
                   jerk=mean_jerk(ms), train_s=fit)
        rows[f"copies {copies}, alpha {alpha}"] = row
        print(f"trained copies {copies} alpha {alpha} in {fit:.0f} s", flush=True)
    print(f"\n{'':<22} {'period s':>8} {'swing':>6} {'DOF std':>7} {'fwd m/s':>8} "
          f"{'slow foot':>9} {'out of range':>12} {'jerk':>6}")
    for label, r in rows.items():
        print(f"{label:<22} {r['period_s']:>8.2f} {r['swing_rad']:>6.2f} {r['dof_std_rad']:>7.3f} "
              f"{r['forward_m_s']:>8.2f} {r['slower_foot_m_s']:>9.2f} {r['out_of_range']:>12.4f} "
              f"{r['jerk']:>6.0f}")
    out = args.out or REPO / "benchmarks" / "results" / f"bench_augment_{int(args.fps)}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"fps": args.fps, "seconds": args.seconds, "rows": rows},
                              indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    sys.exit(main())
