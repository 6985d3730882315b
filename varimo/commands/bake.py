"""``varimo bake``: write a variant library for engines that play clips instead of sampling.

Examples::

    varimo bake walk.npz --agents 20 --seconds 10 -o library/
    varimo bake walk.npz --agents 50 --seconds 8 -o library/ --format bvh,glb --seed 3
    varimo bake walk.npz --agents 20 --seconds 4 -o loops/ --loop   # clips engines loop
    varimo bake walk.npz --agents 200 --seconds 10 -o big/ --format npz --scheduler local

Writes into DIR: ``variant_000.bvh`` ... (one BVH per variant), per shard of --shard-size
variants one crowd file per USD, glTF or npz format (``crowd_000.usd``, ``crowd_000.glb``,
``crowd_000.npz`` ...: the shard's variants side by side on the library's grid; npz is the
clip file of varimo.formats.clips_npz), and ``library.json`` (the settings, and per shard its
variants and its files' sizes and SHA-256). Variant v is variant v of
``model.sample(seed=SEED)``: the same seed gives the same variants whatever the shard size or
scheduler. Shards are tasks (--scheduler: this process, a local Dask cluster or a Dask
scheduler's address); every file is written under a temporary name and renamed when complete,
and each finished shard is appended to library.journal (library.json is written at the end), so
an interrupted bake rerun with the same command skips the finished shards and redoes the rest.
Variants are sampled on the runtime pipeline (``varimo.runtime.clips.sample``) with the
post-processing (blending and foot cleanup) unless ``--raw``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from varimo.cli_args import check_writable, command_parser
from varimo.library import SUFFIXES

FORMATS = tuple(SUFFIXES)


def register(subparsers) -> None:
    p = command_parser(subparsers, "bake", __doc__,
                       "write a library of sampled variants (BVH, crowd USD / glTF / npz)")
    p.add_argument("model", type=Path, help="a trained model file (varimo train)")
    p.add_argument("--agents", type=int, required=True, help="number of variants")
    p.add_argument("--seconds", type=float, required=True, help="length of every variant")
    p.add_argument("-o", "--output", type=Path, required=True, help="output folder")
    p.add_argument("--format", default="bvh,usd,glb",
                   help="comma-separated formats from bvh, usd, usda, usdc, glb, gltf, npz "
                        "(default bvh,usd,glb); all but bvh write one crowd file per shard")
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
    p.add_argument("--shard-size", type=int, default=64, metavar="N",
                   help="variants per shard, the unit of work and of resumption (default 64)")
    p.add_argument("--scheduler", default=None, metavar="SPEC",
                   help="where the shards are baked: none (this process), local (a Dask "
                        "cluster of one worker process per core) or a Dask scheduler's "
                        "address; default $VARIMO_SCHEDULER, else local when Dask is "
                        "installed and more than one core is free")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="workers of --scheduler local (default one per core)")
    p.set_defaults(func=run)


def parse_formats(text: str) -> list[str]:
    from varimo.cli_args import comma_list

    return comma_list(text, FORMATS, "--format")


def run(args: argparse.Namespace) -> int:
    from varimo.cluster import open_pool
    from varimo.library import BakeSpec, bake_library, file_digest
    from varimo.progress import progress
    from varimo.runtime.errors import VarimoError
    from varimo.runtime.model import load

    fmts = parse_formats(args.format)
    if args.agents < 1:
        raise VarimoError(f"--agents must be at least 1; got {args.agents}")
    if not args.seconds > 0:
        raise VarimoError(f"--seconds must be positive; got {args.seconds}")
    if not 0 <= args.variation < float("inf"):  # NaN fails both comparisons
        raise VarimoError(f"--variation must be a finite number >= 0; got {args.variation}")
    if args.shard_size < 1:
        raise VarimoError(f"--shard-size must be at least 1; got {args.shard_size}")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise VarimoError(f"-o {out} is a file; a library is a folder")
    check_writable(out)
    model = load(args.model)  # refused here, before any worker starts, if it is no model
    n_frames = max(1, int(round(args.seconds * model.fps)))
    spec = BakeSpec(model=str(Path(args.model).resolve()),
                    model_sha256=file_digest(Path(args.model)), agents=args.agents,
                    frames=n_frames, seed=args.seed, variation=args.variation,
                    formats=tuple(fmts), shard_size=args.shard_size, raw=args.raw,
                    loop=args.loop, spacing=args.spacing)
    with open_pool(args.scheduler, args.workers) as pool, \
            progress(args.agents, "baking", "variant") as done:
        baked, skipped = bake_library(spec, out, pool, model.fps, done)
    n_shards = len(spec.shards())
    again = f" ({skipped} finished earlier, kept)" if skipped else ""
    print(f"baked {baked} of {n_shards} shard(s){again}: {args.agents} variants of "
          f"{n_frames} frames ({model.fps:g} Hz{', looping' if args.loop else ''}) in {out}")
    return 0
