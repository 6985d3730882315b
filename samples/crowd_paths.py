"""A steered crowd: agents walking a circle, a corridor and a random walk between waypoints.

    python samples/crowd_paths.py MODEL [-o out/] [--seconds 20] [--per-path 4]

Every frame each agent gets a target point from its path and the runtime bends its sampled turn
towards it (``Crowd.steer_to``); the body motion and speed are the model's own. Writes
``crowd_paths.usd`` and ``crowd_paths.glb`` (agents at their world positions) through the
exporters when usd-core / pygltflib are installed, a top-down ``crowd_paths_top.png`` of the
root paths, and a rendered ``crowd_paths_preview.png`` if ``varimo.exporters.preview`` can
render here (note: the preview's layout spreads figures along x).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from varimo.runtime.crowd import Crowd
from varimo.runtime.model import load
from varimo.runtime.skeleton import Motion

CIRCLE_R = 5.0
CORRIDOR_Z = 12.0  # corridor along x at z = 12, between x = -8 and x = 8
BOX = 8.0  # random waypoints in [-BOX, BOX]^2 around (0, -14)


def circle_targets(ground: np.ndarray) -> np.ndarray:
    """A point 0.6 rad further round the circle (counter-clockwise seen from +y)."""
    ang = np.arctan2(ground[:, 0], ground[:, 1]) + 0.6
    return CIRCLE_R * np.stack([np.sin(ang), np.cos(ang)], -1)


class Corridor:
    """Walk to one end of the corridor, turn, walk back."""

    def __init__(self, n: int) -> None:
        self.goal = np.where(np.arange(n) % 2 == 0, 8.0, -8.0)

    def targets(self, ground: np.ndarray) -> np.ndarray:
        flip = np.abs(ground[:, 0] - self.goal) < 1.0
        self.goal = np.where(flip, -self.goal, self.goal)
        ahead = np.clip(ground[:, 0] + 2.0 * np.sign(self.goal - ground[:, 0]), -8.0, 8.0)
        return np.stack([ahead, np.full(len(ground), CORRIDOR_Z)], -1)


class Waypoints:
    """Random waypoints (a seeded generator); the next one once within 1 m."""

    def __init__(self, n: int, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)
        self.goal = self._draw(n)

    def _draw(self, n: int) -> np.ndarray:
        return self.rng.uniform(-BOX, BOX, (n, 2)) + np.array([0.0, -14.0])

    def targets(self, ground: np.ndarray) -> np.ndarray:
        near = np.linalg.norm(ground - self.goal, axis=1) < 1.0
        if near.any():
            self.goal[near] = self._draw(int(near.sum()))
        return self.goal.copy()


def simulate(model, seconds: float, per_path: int, seed: int = 0) -> list[Motion]:
    k = per_path
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    circle = CIRCLE_R * np.stack([np.sin(ang), np.cos(ang)], -1)
    corridor = np.stack([np.linspace(-6, 6, k), np.full(k, CORRIDOR_Z)], -1)
    walk = np.stack([np.linspace(-4, 4, k), np.full(k, -14.0)], -1)
    starts = np.concatenate([circle, corridor, walk])
    heads = np.concatenate([ang + np.pi / 2, np.where(np.arange(k) % 2 == 0, np.pi / 2,
                                                       -np.pi / 2), np.zeros(k)])
    crowd = Crowd(model, 3 * k, seed=seed, positions=starts, headings=heads)
    groups = [np.arange(k), np.arange(k, 2 * k), np.arange(2 * k, 3 * k)]
    ids = crowd.ids.copy()
    corr, way = Corridor(k), Waypoints(k, seed)
    n_frames = int(round(seconds * model.fps))
    trans = np.empty((3 * k, n_frames, 3))
    rots = np.empty((3 * k, n_frames, model.n_joints, 4))
    ground = starts.copy()
    for t in range(n_frames):
        crowd.steer_to(circle_targets(ground[groups[0]]), ids[groups[0]])
        crowd.steer_to(corr.targets(ground[groups[1]]), ids[groups[1]])
        crowd.steer_to(way.targets(ground[groups[2]]), ids[groups[2]])
        f = crowd.step()
        trans[:, t] = f.root_positions
        rots[:, t] = f.rotations
        ground = f.root_positions[:, [0, 2]]
    names = [f"{p}_{i}" for p in ("circle", "corridor", "waypoints") for i in range(k)]
    return [Motion(model.skeleton, model.fps, trans[a], rots[a], name=names[a])
            for a in range(3 * k)]


def top_view(motions: list[Motion], path: Path, size: int = 600, extent: float = 24.0) -> None:
    """Root paths seen from above, one grey level per path kind."""
    import imageio.v3 as iio

    img = np.full((size, size, 3), 255, dtype=np.uint8)
    colors = {"circle": (200, 40, 40), "corridor": (40, 120, 200), "waypoints": (40, 160, 60)}
    for m in motions:
        xz = m.root_translation[:, [0, 2]]
        px = np.clip(((xz + extent) / (2 * extent) * (size - 1)).astype(int), 0, size - 1)
        img[size - 1 - px[:, 1], px[:, 0]] = colors[m.name.split("_")[0]]
    iio.imwrite(path, img, extension=".png")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("model", type=Path)
    ap.add_argument("-o", "--output", type=Path, default=Path("crowd_paths_out"))
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--per-path", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    model = load(args.model)
    motions = simulate(model, args.seconds, args.per_path, args.seed)
    out = args.output
    out.mkdir(parents=True, exist_ok=True)
    # offsets = each agent's own first-frame ground position: the exporters then keep the paths
    # where the simulation put them
    offsets = np.array([[m.root_translation[0, 0], 0.0, m.root_translation[0, 2]]
                        for m in motions])
    for name, writer in (("usd", "varimo.exporters.usd:write_usd"),
                         ("glb", "varimo.exporters.gltf:write_gltf")):
        mod, fn = writer.split(":")
        try:
            write = getattr(__import__(mod, fromlist=[fn]), fn)
        except ImportError as exc:
            print(f"skipping {name}: {exc}")
            continue
        print("wrote", write(motions, out / f"crowd_paths.{name}", offsets=offsets))
    try:
        top_view(motions, out / "crowd_paths_top.png")
        print("wrote", out / "crowd_paths_top.png")
    except ImportError as exc:
        print(f"skipping the top view: {exc}")
    try:
        from varimo.exporters.preview import render_frames, save_png

        img = render_frames(motions, [int(model.fps * args.seconds / 2)], size=(960, 540),
                            align=False)[0]
        print("wrote", save_png(img, out / "crowd_paths_preview.png"))
    except Exception as exc:  # no GL context here, or no pyrender: the preview is optional
        print(f"skipping the rendered preview: {type(exc).__name__}: {exc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
