"""Pedestrians pass a bottleneck: JuPedSim moves them, varimo animates them.

    python samples/jupedsim_bottleneck.py                          # 30 agents, quick
    python samples/jupedsim_bottleneck.py --agents 200 --seconds 180 -o bottleneck/

The scene is the classic bottleneck experiment of pedestrian dynamics: a 12 m x 12 m room
whose agents all head for one exit through a passage 1 m wide and 2.5 m long in the middle of
its right wall, into a small hall with the exit at its far end. JuPedSim's collision-free
speed model (each agent at its own desired speed, 1.0-1.5 m/s) decides where everyone goes;
``varimo.integrations.jupedsim`` animates each agent with the walk model from the moment
JuPedSim holds it until it reaches the exit.

Writes to the output folder (default ``./bottleneck``):

- ``bottleneck.usdc`` and ``bottleneck.glb``: the whole crowd in one file each, every agent
  shown only while it exists (``--every`` model frames per written frame: 4 gives 30 Hz for
  the bundled 120 Hz model);
- ``bottleneck_frame.png``: a rendered frame of the crowd (every agent present at
  ``--frame-at`` seconds, where it is), as the README shows it;
- ``bottleneck.png``: the scene from above (JuPedSim's plane: x right, y up) with every
  agent's root track and the places its feet touched the floor (a foot joint within the
  model's ``contact_height`` of its rest height and slower than its ``contact_speed``; one
  dot where each contact starts after 0.1 s off the floor).

Needs ``pip install 'varimo[sim,export,preview]'`` (JuPedSim, the writers, matplotlib).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

ROOM = (0.0, 0.0, 12.0, 12.0)  # x0, y0, x1, y1 (metres, JuPedSim's plane)
PASSAGE = (12.0, 5.5, 14.5, 6.5)  # 1 m wide, 2.5 m long, in the middle of the right wall
HALL = (14.5, 3.0, 18.0, 9.0)
EXIT = (17.4, 3.0, 18.0, 9.0)
START = (0.5, 0.5, 10.0, 11.5)  # where the agents stand at the start: 200 at 1.9 per m2


def walkable_area():
    """The room, the passage and the hall as one shapely polygon."""
    import shapely

    return shapely.union_all([shapely.box(*ROOM), shapely.box(*PASSAGE), shapely.box(*HALL)])


def bottleneck(n_agents: int, seed: int):
    """A JuPedSim simulation of ``n_agents`` in the room, all bound for the exit."""
    import jupedsim as jps
    import shapely

    sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(), geometry=walkable_area())
    exit_ = sim.add_exit_stage(shapely.box(*EXIT))
    journey = sim.add_journey(jps.JourneyDescription([exit_]))
    # distribute_by_number reseeds NumPy's global generator; our own draws use their own
    starts = jps.distribute_by_number(polygon=shapely.box(*START), number_of_agents=n_agents,
                                      distance_to_agents=0.5, distance_to_polygon=0.25,
                                      seed=seed)
    speeds = np.random.default_rng(seed).uniform(1.0, 1.5, n_agents)
    for p, v in zip(starts, speeds, strict=True):
        sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(
            position=p, journey_id=journey, stage_id=exit_, desired_speed=float(v)))
    return sim


def contact_onsets(model, tracks) -> list[np.ndarray]:
    """Per foot of ``model.feet``: (K, 2) plane points where a contact starts, over all
    agents of ``tracks`` (the footlock's test, ``runtime/footlock.py``, on the written
    frames)."""
    from varimo.integrations.jupedsim import to_plane
    from varimo.runtime.kinematics import forward_kinematics

    feet = list(model.feet)
    rest = np.asarray(model.foot_rest_height, dtype=float)
    out: list[list[np.ndarray]] = [[] for _ in feet]
    for trans, rots in zip(tracks.root_translation, tracks.rotations, strict=True):
        if len(trans) < 2:
            continue
        pos = forward_kinematics(model.skeleton, rots, trans, feet)[0][:, feet]  # (F, 2, 3)
        speed = np.zeros(pos.shape[:2])
        speed[1:] = np.hypot(*np.moveaxis(np.diff(pos[..., [0, 2]], axis=0), -1, 0)) \
            * tracks.fps
        speed[0] = np.inf  # no speed at the first frame: no contact
        on = (pos[..., 1] < rest + model.contact_height) & (speed < model.contact_speed)
        # a contact starts where the foot was off the floor for the last 0.1 s: a foot that
        # flickers across a threshold while it lands is one footfall, not several
        gap = max(1, int(round(0.1 * tracks.fps)))
        recent = np.zeros_like(on)
        for k in range(1, gap + 1):
            recent[k:] |= on[:-k]
        start = on & ~recent
        for k in range(len(feet)):
            out[k].append(to_plane(pos[start[:, k], k]))
    return [np.concatenate(p) if p else np.zeros((0, 2)) for p in out]


def plot(model, tracks, path: Path, title: str) -> None:
    """The top-down PNG: walls, exit, root tracks and contact onsets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from varimo.integrations.jupedsim import to_plane

    fig, ax = plt.subplots(figsize=(11, 6), dpi=120)
    area = walkable_area()
    ax.fill(*area.exterior.xy, color="0.94", zorder=0)
    ax.plot(*area.exterior.xy, color="0.2", lw=1.5, zorder=1)
    x0, y0, x1, y1 = EXIT
    ax.fill([x0, x1, x1, x0], [y0, y0, y1, y1], color="#f4b6b6", zorder=1, label="exit")
    for trans in tracks.root_translation:
        xy = to_plane(trans)
        ax.plot(xy[:, 0], xy[:, 1], color="0.55", lw=0.5, alpha=0.6, zorder=2)
    names = [model.skeleton.names[j] for j in model.feet]
    for pts, name, color in zip(contact_onsets(model, tracks), names, ("#1f77b4", "#d62728"),
                                strict=False):
        ax.scatter(pts[:, 0], pts[:, 1], s=2, color=color, zorder=3,
                   label=f"{name} contacts ({len(pts)})")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title)
    ax.legend(loc="upper left", fontsize=8, markerscale=4)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def render_frame(tracks, seconds: float, path: Path) -> int:
    """A rendered frame (``exporters.preview``) of the agents present ``seconds`` into the
    run, each where it is; returns how many were drawn."""
    from varimo.exporters import preview
    from varimo.runtime import Motion

    frame = min(int(round(seconds * tracks.fps)), tracks.n_frames - 1)
    here = np.nonzero(tracks.present(frame))[0]
    if not here.size:
        return 0
    one = [Motion(tracks.skeleton, tracks.fps,
                  tracks.root_translation[a][frame - tracks.first[a]][None],
                  tracks.rotations[a][frame - tracks.first[a]][None]) for a in here]
    # the camera behind the crowd's travel (+x of JuPedSim's plane, +x of varimo's ground)
    img = preview.render_frames(one, [0], size=(960, 540), align=False, spacing=0.0,
                                azimuth=-120.0, elevation=35.0)[0]
    preview.save_png(img, path)
    return int(here.size)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=HERE / "cmu07_walk.npz")
    ap.add_argument("--agents", type=int, default=30, help="pedestrians (default 30)")
    ap.add_argument("--seconds", type=float, default=40.0,
                    help="longest simulated time; the run ends earlier when all have left")
    ap.add_argument("--every", type=int, default=4,
                    help="model frames per written frame (default 4: 30 Hz at 120 Hz)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frame-at", type=float, default=12.0,
                    help="seconds into the run of the rendered frame (default 12)")
    ap.add_argument("-o", "--out", type=Path, default=Path("bottleneck"))
    args = ap.parse_args(argv)
    if args.agents < 1 or args.seconds <= 0 or args.every < 1:
        ap.error(f"--agents and --every must be >= 1 and --seconds > 0; got {args.agents}, "
                 f"{args.every}, {args.seconds}")
    from varimo.exporters.gltf import write_gltf
    from varimo.exporters.usd import write_usd
    from varimo.integrations.jupedsim import JuPedSimCrowd
    from varimo.runtime import Crowd, load

    model = load(args.model)
    sim = bottleneck(args.agents, args.seed)
    coupled = JuPedSimCrowd(sim, Crowd(model, 0, seed=args.seed))
    t0 = time.perf_counter()
    tracks = coupled.run(seconds=args.seconds, every=args.every)
    run_s = time.perf_counter() - t0
    left = sim.agent_count()
    print(f"{args.agents} agents, {coupled.index / model.fps:.1f} s simulated in {run_s:.1f} s; "
          f"{left} still inside" + (" (raise --seconds to let them out)" if left else ""))
    args.out.mkdir(parents=True, exist_ok=True)
    motions, offsets = tracks.motions(), tracks.offsets()
    for path, write in ((args.out / "bottleneck.usdc", write_usd),
                        (args.out / "bottleneck.glb", write_gltf)):
        write(motions, path, offsets=offsets, first_frames=tracks.first)
        print(f"wrote {path} ({path.stat().st_size / 2 ** 20:.1f} MB, {tracks.n_frames} "
              f"frames at {tracks.fps:g} Hz)")
    png = args.out / "bottleneck.png"
    plot(model, tracks, png, f"{args.agents} pedestrians through a 1 m bottleneck "
         f"(JuPedSim + varimo, {coupled.index / model.fps:.0f} s)")
    print(f"wrote {png}")
    frame_png = args.out / "bottleneck_frame.png"
    drawn = render_frame(tracks, args.frame_at, frame_png)
    if drawn:
        print(f"wrote {frame_png} ({drawn} agents at {args.frame_at:g} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
