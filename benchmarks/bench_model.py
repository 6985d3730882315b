"""The motion model on the CMU 07 walks: training budget, held-out NLPD, long-run drift and the
effect of post-processing. Prints tables and writes ``benchmarks/results/bench_model.json``.

    python benchmarks/bench_model.py [--mocap ../shared/mocap] [--quick]

1. Budget: the default settings on all 12 takes (train seconds, model size), then ablations
   trained on 10 takes with 07_02 and 07_09 held out (07_12, the odd "brisk walk", stays in
   training): one-step held-out NLPD per t > 3 fit, mean over units, for the default settings
   against denser rows (stride 2), more inducing points (M = 64) and no augmentation.
2. Drift: 4 variants of 60 s from the model of the 11 regular walks (07_12 left out: the trainer
   flags it), per 10-s window: ground speed, thigh swing
   (peak-to-peak of the flexion DOF over each window), left-right thigh correlation (a walk
   alternates: about -0.8 in the takes), lowest foot height and the share of DOF-frames outside
   the takes' range (+5 degrees), against the same figures on the takes.
3. Post-processing: foot skating (cm/s of contact), contact share, floor penetration and jerk
   (evaluation definitions, docs/evaluation.md) of raw samples, blended, and blended + foot
   cleanup, against the takes.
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
sys.path.insert(0, str(REPO))

from varimo.runtime import rotations as rot  # noqa: E402
from varimo.runtime.kinematics import forward_kinematics  # noqa: E402


def thigh_stats(motions, skeleton, fps, window_s=10.0):
    """Per window: speed, thigh swing, L-R correlation, lowest foot (mean per frame)."""
    r, l = skeleton.index("rThigh"), skeleton.index("lThigh")
    out = []
    for m in motions:
        n = int(window_s * fps)
        for s in range(0, m.n_frames - n + 1, n):
            sl = slice(s, s + n)
            er = rot.expmap_continuous(rot.quat_to_expmap(m.rotations[sl, r]))[:, 0]
            el = rot.expmap_continuous(rot.quat_to_expmap(m.rotations[sl, l]))[:, 0]
            sp = np.linalg.norm(np.diff(m.root_translation[sl][:, [0, 2]], axis=0), axis=-1)
            out.append((s / fps, float(sp.mean() * fps), float(np.ptp(er)),
                        float(np.corrcoef(er, el)[0, 1])))
    return out


def _budget_and_ablations(takes: list, base, path: Path, result: dict) -> None:
    """Part 1: training time and model size on all 12 takes, then held-out NLPD ablations."""
    from varimo.trainer.trainer import Trainer

    t0 = time.perf_counter()
    trainer = Trainer(base).fit(takes)
    secs = time.perf_counter() - t0
    path.parent.mkdir(parents=True, exist_ok=True)
    trainer.save(path)
    result["budget"] = {"takes": len(takes), "train_seconds": secs,
                        "model_mb": path.stat().st_size / 1e6}
    print(f"12 takes, default settings: {secs:.1f} s, {path.stat().st_size / 1e6:.2f} MB "
          f"(load average {result['load']:.1f})")
    held = [m for m in takes if m.name in ("07_02", "07_09")]
    rest = [m for m in takes if m.name not in ("07_02", "07_09")]
    ablations = {"default": base, "stride 2": replace(base, stride=2),
                 "M = 64": replace(base, n_inducing=2 * base.n_inducing),
                 "no augmentation": replace(base, augment_copies=0)}
    result["ablations"] = {}
    print(f"\n{'setting':<18} {'train s':>8} {'mean NLPD':>10}   "
          "(10 takes, 07_02 + 07_09 held out)")
    for name, opts in ablations.items():
        t0 = time.perf_counter()
        rows = Trainer(opts).fit(rest, held).summary_
        s = time.perf_counter() - t0
        nl = [r.nlpd for r in rows if r.nlpd is not None]
        result["ablations"][name] = {"train_seconds": s, "mean_nlpd": float(np.mean(nl)),
                                     "per_unit": {r.unit: r.nlpd for r in rows if r.nlpd}}
        print(f"{name:<18} {s:>8.1f} {np.mean(nl):>10.3f}")


def _drift(model, takes: list, seconds: float, result: dict) -> None:
    """Part 2: speed, thigh swing and pose range over long variants."""
    from varimo.trainer.evaluate.naturalness import out_of_range_fraction

    fps = model.fps
    n = int(seconds * fps)
    v = model.sample(4, n, seed=7)
    var = v.motions()
    rows = thigh_stats(var, model.skeleton, fps)
    real = thigh_stats(takes, model.skeleton, fps, window_s=2.0)
    result["drift"] = {"windows": rows, "takes_2s_windows": real}
    print("\ndrift over 60 s (4 variants; per 10-s window: time, speed m/s, thigh swing rad, "
          "L-R corr)")
    for t in sorted({r[0] for r in rows}):
        w = [r for r in rows if r[0] == t]
        print(f"  t={t:4.0f}s speed {np.mean([r[1] for r in w]):.2f} swing "
              f"{np.mean([r[2] for r in w]):.2f} corr {np.mean([r[3] for r in w]):+.2f}")
    print(f"  takes (2-s windows): speed {np.mean([r[1] for r in real]):.2f} swing "
          f"{np.mean([r[2] for r in real]):.2f} corr {np.mean([r[3] for r in real]):+.2f}")
    last = [m.slice(int((n / fps - 10) * fps)) for m in var]
    oor = out_of_range_fraction(takes, last, margin=np.radians(5.0))
    pos, _ = forward_kinematics(model.skeleton, v.rotations, v.root_translation)
    low = pos[..., list(model.feet), 1].min(-1)
    result["drift"]["last_10s_out_of_range"] = oor
    result["drift"]["lowest_ankle_median_m"] = float(np.median(low))
    print(f"  last 10 s: out of range (+5 deg) {oor:.4f}; median lowest ankle "
          f"{np.median(low):.3f} m")


def _postprocess(model, takes: list, result: dict) -> None:
    """Part 3: foot skate, contacts, floor penetration, jerk and speed per post-processing."""
    from varimo.trainer.evaluate.naturalness import FootReference, mean_jerk

    fps = model.fps
    ref = FootReference.from_takes(takes, feet=list(model.feet))
    post = {"takes": takes}
    for label, kw in (("raw", dict(smooth=False, feet=False)),
                      ("blend", dict(smooth=True, feet=False)),
                      ("blend + feet", dict(smooth=True, feet=True)),
                      ("blend + feet + anchor", dict(smooth=True, feet=True, anchor=True))):
        post[label] = model.sample(5, int(10 * fps), seed=4, **kw).motions()
    result["postprocess"] = {}
    print(f"\n{'post-processing':<22} {'skate cm/s':>10} {'contact':>8} {'below cm':>9} "
          f"{'jerk':>8} {'speed':>6}")
    for label, ms in post.items():
        f = ref.measure(ms)
        j = mean_jerk(ms)
        sp = float(np.mean([np.linalg.norm(np.diff(m.root_translation[:, [0, 2]], axis=0),
                                           axis=-1).mean() * m.fps for m in ms]))
        result["postprocess"][label] = {**f, "jerk": j, "speed": sp}
        print(f"{label:<22} {f['foot_skate_cm_s']:>10.1f} {f['contact_fraction']:>8.2f} "
              f"{f['floor_penetration_max_cm']:>9.1f} {j:>8.0f} {sp:>6.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mocap", default=str(REPO.parent / "shared" / "mocap"))
    ap.add_argument("--quick", action="store_true", help="small settings (a smoke run)")
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "bench_model.json"))
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from varimo.trainer.dataset import prepare
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.takes import load_takes
    from varimo.trainer.trainer import Trainer

    takes = load_takes([Path(args.mocap) / "cmu-daz-bvh" / "07"])
    # keep_odd: part 1 (budget, ablations) trains with 07_12 in, as documented above (the
    # trainer would leave it out by default); parts 2 and 3 leave it out by hand
    base = TrainOptions(n_inducing=8, stride=16, max_iter=30, keep_odd=True) if args.quick \
        else TrainOptions(keep_odd=True)
    result: dict = {"load": os.getloadavg()[0], "settings": base.__dict__}
    path = REPO / "benchmarks" / "results" / "bench_model_walk.npz"
    _budget_and_ablations(takes, base, path, result)
    # Drift and post-processing on the 11 regular walks: 07_12 (root at 3 m/s, feet lifted
    # 70 cm) is flagged by the trainer as unlike the others and left out, as a user would.
    walks = [m for m in takes if m.name != "07_12"]
    trainer = Trainer(base).fit(walks)
    trainer.save(path)
    levelled = prepare(walks).motions
    _drift(trainer.model_, levelled, 12 if args.quick else 60, result)
    _postprocess(trainer.model_, levelled, result)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1, default=float))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
