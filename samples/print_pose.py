"""Load a varimo model with the runtime alone (NumPy only) and print a pose per frame.

    python samples/print_pose.py                      # samples/cmu07_walk.npz, 24 frames
    python samples/print_pose.py walk.npz --frames 120 --every 10 --seed 3

Per frame: time, the root joint's world position (metres, y-up), its heading (degrees about +y)
and the bend of a few joints (the rotation angle of each joint's local rotation, degrees): the
second and third joint of each leg and arm partition (thigh and knee, shoulder and elbow on the
CMU skeletons). This is what a game engine would read each frame: nothing here needs SciPy,
the trainer or the exporters.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from varimo.runtime import load
from varimo.runtime.errors import VarimoError

DEFAULT_MODEL = Path(__file__).resolve().parent / "cmu07_walk.npz"
LIMBS = ("right_leg", "left_leg", "right_arm", "left_arm")


def joints_to_show(model, per_limb: int = 2) -> list[int]:
    """The second and third joint (below the top one) of each limb partition."""
    out: list[int] = []
    for part in LIMBS:
        members = [j for j, p in enumerate(model.partitions) if p == part]
        out += members[1:1 + per_limb]
    return out


def bend_degrees(q: np.ndarray) -> np.ndarray:
    """Rotation angle (degrees) of unit quaternions (..., 4), scalar first."""
    w = np.clip(np.abs(q[..., 0]) / np.linalg.norm(q, axis=-1), 0.0, 1.0)
    return np.degrees(2.0 * np.arccos(w))


def heading_degrees(q: np.ndarray) -> np.ndarray:
    """Yaw about +y (degrees) of the root rotations (..., 4): the direction its +z faces."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    fwd_x = 2.0 * (x * z + w * y)
    fwd_z = 1.0 - 2.0 * (x * x + y * y)
    return np.degrees(np.arctan2(fwd_x, fwd_z))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model", nargs="?", type=Path, default=DEFAULT_MODEL,
                    help=f"model file (default {DEFAULT_MODEL})")
    ap.add_argument("--frames", type=int, default=24, help="frames to sample (default 24)")
    ap.add_argument("--every", type=int, default=1, help="print every k-th frame (default 1)")
    ap.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    args = ap.parse_args(argv)
    if args.frames < 1 or args.every < 1:
        print("print_pose: --frames and --every must be >= 1", file=sys.stderr)
        return 2
    try:
        model = load(args.model)
    except VarimoError as exc:
        hint = (" (train it with the command in samples/README.md)"
                if args.model == DEFAULT_MODEL else "")
        print(f"print_pose: {exc}{hint}", file=sys.stderr)
        return 2
    variants = model.sample(1, args.frames, seed=args.seed)
    root = variants.root_translation[0]  # (F, 3)
    rots = variants.rotations[0]  # (F, J, 4)
    names = model.skeleton.names
    show = joints_to_show(model)
    head = ["frame", "t (s)", "root x", "root y", "root z", "heading"] + [names[j] for j in show]
    print(f"{model.source}: {len(names)} joints at {model.fps:g} fps; one variant, seed "
          f"{args.seed}; angles in degrees")
    print("  ".join(f"{h:>8}" for h in head))
    bend = bend_degrees(rots[:, show])
    yaw = heading_degrees(rots[:, 0])
    for t in range(0, args.frames, args.every):
        vals = [f"{t:>8d}", f"{t / model.fps:>8.3f}"] + [f"{v:>8.3f}" for v in root[t]]
        vals += [f"{yaw[t]:>8.1f}"] + [f"{b:>8.1f}" for b in bend[t]]
        print("  ".join(vals))
    return 0


if __name__ == "__main__":
    sys.exit(main())
