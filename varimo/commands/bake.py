"""``varimo bake``: write a variant library for engines that play clips instead of sampling.

Examples::

    varimo bake walk.npz --agents 20 --seconds 10 -o library/
    varimo bake walk.npz --agents 50 --seconds 8 -o library/ --format bvh,glb --seed 3
    varimo bake walk.npz --agents 20 --seconds 4 -o loops/ --loop   # clips engines loop

Writes into DIR: ``variant_000.bvh`` ... (one BVH per variant), ``crowd.usd`` and ``crowd.glb``
(every variant in one file, agents side by side, through the exporters), and ``library.json``
(model, seed, variation, frame rate, frames and the files). Variant v is variant v of
``model.sample(seed=SEED)``: the same seed gives the same library. Variants are sampled on the
runtime pipeline (``varimo.runtime.clips.sample``) with the section-6 post-processing (blending
and foot cleanup) unless ``--raw``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from varimo.cli_args import check_writable, command_parser
from varimo.commands.sample import FORMATS as SUFFIXES
from varimo.runtime.atomic import write_text

FORMATS = tuple(SUFFIXES)


def register(subparsers) -> None:
    p = command_parser(subparsers, "bake", __doc__,
                       "write a library of sampled variants (BVH, one crowd USD / glTF)")
    p.add_argument("model", type=Path, help="a trained model file (varimo train)")
    p.add_argument("--agents", type=int, required=True, help="number of variants")
    p.add_argument("--seconds", type=float, required=True, help="length of every variant")
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    p.add_argument("--format", default="bvh,usd,glb",
                   help="comma-separated formats from bvh, usd, usda, usdc, glb, gltf (default "
                        "bvh,usd,glb); USD and glTF write one crowd file each")
    p.add_argument("--seed", type=int, default=0, help="crowd seed (default 0)")
    p.add_argument("--variation", type=float, default=1.0,
                   help="covariance scale (0 = the mean motion; default 1)")
    p.add_argument("--raw", action="store_true",
                   help="skip the post-processing (blending, foot cleanup)")
    p.add_argument("--loop", action="store_true",
                   help="clips that loop seamlessly (cut where the pose and its velocity "
                        "meet, within 15 %% of --seconds so a walk loops on whole cycles, "
                        "the seam blended over 0.3 s; library.json lists each cut)")
    p.add_argument("--spacing", type=float, default=None,
                   help="crowd grid spacing in metres for USD/glTF (default from the skeleton)")
    p.set_defaults(func=run)


def parse_formats(text: str) -> list[str]:
    from varimo.cli_args import comma_list

    return comma_list(text, FORMATS, "--format")


def run(args: argparse.Namespace) -> int:
    from varimo.runtime.clips import sample
    from varimo.runtime.errors import VarimoError
    from varimo.runtime.model import load

    fmts = parse_formats(args.format)
    if args.agents < 1:
        raise VarimoError(f"--agents must be at least 1; got {args.agents}")
    if not args.seconds > 0:
        raise VarimoError(f"--seconds must be positive; got {args.seconds}")
    if not 0 <= args.variation < float("inf"):  # NaN fails both comparisons
        raise VarimoError(f"--variation must be a finite number >= 0; got {args.variation}")
    check_writable(Path(args.output))
    model = load(args.model)
    n_frames = max(1, int(round(args.seconds * model.fps)))
    smooth = feet = not args.raw
    from varimo.runtime.looping import source_frames

    # a loop is cut from a longer variant: room for the length tolerance and the search
    sampled = source_frames(n_frames, model.fps) if args.loop else n_frames
    variants = sample(model, args.agents, sampled, seed=args.seed,
                      variation=args.variation, smooth=smooth, feet=feet)
    motions = variants.motions()
    cuts = []
    if args.loop:
        from varimo.runtime.looping import make_loop

        looped = [make_loop(m, n_frames) for m in motions]
        motions = [m for m, _ in looped]
        cuts = [{"variant": m.name, "frames": m.n_frames, "start": c.start, "stop": c.stop,
                 "displacement_m": m.meta["loop"]["displacement"]}
                for m, c in looped]
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    files: list[str] = []
    if "bvh" in fmts:
        from varimo.formats import write_bvh

        for m in motions:
            files.append(write_bvh(m, out / f"{m.name}.bvh").name)
    offsets = None
    if args.spacing is not None:
        import numpy as np

        side = int(np.ceil(np.sqrt(len(motions))))
        idx = np.arange(len(motions))
        offsets = np.stack([(idx % side) * args.spacing, np.zeros(len(idx)),
                            (idx // side) * args.spacing], axis=-1)
    for fmt in fmts:
        if fmt in ("usd", "usda", "usdc"):
            from varimo.exporters.usd import write_usd

            files.append(write_usd(motions, out / f"crowd{SUFFIXES[fmt]}", offsets=offsets,
                                   crowd=True).name)
        elif fmt in ("glb", "gltf"):
            from varimo.exporters.gltf import write_gltf

            files.append(write_gltf(motions, out / f"crowd{SUFFIXES[fmt]}",
                                    offsets=offsets).name)
    info = {"model": str(args.model), "seed": args.seed, "variation": args.variation,
            "fps": model.fps, "frames": n_frames, "agents": args.agents,
            "postprocessed": not args.raw, "files": files,
            **({"loops": cuts} if args.loop else {})}
    write_text(out / "library.json", json.dumps(info, indent=1))  # atomic, as the clips are
    lengths = sorted({m.n_frames for m in motions})
    span = (f"{lengths[0]}" if len(lengths) == 1 else f"{lengths[0]}-{lengths[-1]}")
    print(f"wrote {len(files)} files for {args.agents} variants of {span} frames "
          f"({model.fps:g} Hz{', looping' if args.loop else ''}) to {out}")
    return 0
