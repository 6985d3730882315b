"""``varimo export``: convert takes to BVH, USD or glTF with a skinned capsule character.

Examples::

    varimo export walk.bvh --to glb -o walk.glb
    varimo export 07_01.amc --asf 07-walk.asf --to usda -o walk.usda
    varimo export takes/ --to usd -o out/             # one file per take: out/<take>.usd
    varimo export takes/ --to gltf --crowd -o crowd.gltf  # every take in one crowd file

Formats: ``bvh``; ``usd`` (a ``.usd`` file in USD's binary crate encoding, which is what USD itself
writes for ``.usd``), ``usda`` (text), ``usdc`` (binary); ``glb`` (binary glTF), ``gltf`` (JSON
glTF with the buffer embedded). USD and glTF are written in metres with +y up.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from varimo.cli_args import add_take_args, check_writable, command_parser
from varimo.library import SUFFIXES

#: --to value -> file suffix (the motion formats; the clip file is bake's)
FORMATS = {k: v for k, v in SUFFIXES.items() if k != "npz"}


def register(subparsers) -> None:
    p = command_parser(subparsers, "export", __doc__,
                       "convert takes to BVH, USD or glTF (skinned capsule character)")
    p.add_argument("input", type=Path, help="a .bvh or .amc take, or a folder of them")
    p.add_argument("--to", required=True, choices=sorted(FORMATS), help="output format")
    p.add_argument("-o", "--output", required=True, type=Path,
                   help="output file; a folder for a folder input without --crowd (one file per "
                        "take, named after it)")
    p.add_argument("--crowd", action="store_true",
                   help="write every take of a folder into one file, agents side by side "
                        "(USD and glTF only)")
    p.add_argument("--spacing", type=float, default=None,
                   help="crowd grid spacing in metres (default 1.25 x the skeleton's size)")
    p.add_argument("--radius", type=float, default=None,
                   help="capsule radius in metres (default: from each bone's length)")
    add_take_args(p, "--amc-fps")
    p.add_argument("--keep-lead", action="store_true",
                   help="keep a synthetic T-pose lead instead of dropping it")
    p.set_defaults(func=run)


def _write(motions, fmt: str, out: Path, args: argparse.Namespace, crowd: bool) -> Path:
    import numpy as np

    if fmt == "bvh":
        from varimo.formats import write_bvh

        return write_bvh(motions[0], out)
    offsets = None
    if crowd and args.spacing is not None:
        from varimo.exporters.mesh import grid_offsets

        if not (np.isfinite(args.spacing) and args.spacing > 0):
            raise ValueError(f"--spacing must be a positive number of metres; got {args.spacing}")
        offsets = grid_offsets(len(motions), args.spacing)
    if fmt in ("usd", "usda", "usdc"):
        from varimo.exporters.usd import write_usd

        return write_usd(motions if crowd else motions[0], out, offsets=offsets,
                         radius=args.radius)
    from varimo.exporters.gltf import write_gltf

    return write_gltf(motions if crowd else motions[0], out, offsets=offsets, radius=args.radius)


def _output_file(out: Path, suffix: str, stem: str) -> Path:
    """``out`` itself when it names a file with the right suffix, else ``out/<stem><suffix>``."""
    if out.is_dir() or str(out).endswith(("/", "\\")) or not out.suffix:
        return out / f"{stem}{suffix}"
    if out.suffix.lower() != suffix:
        raise ValueError(f"--to wants a {suffix} file, but -o names {out.name!r}")
    return out


def run(args: argparse.Namespace) -> int:
    from varimo.runtime.errors import VarimoError
    from varimo.trainer.takes import expand_take_paths, load_take

    fmt = args.to
    suffix = FORMATS[fmt]
    check_writable(args.output)
    try:
        if args.crowd and fmt == "bvh":
            raise ValueError("--crowd needs a USD or glTF format: a BVH file holds one take")
        if args.radius is not None and not args.radius > 0:
            raise ValueError(f"--radius must be a positive number of metres; got {args.radius}")
        files = expand_take_paths(args.input)
        drop = False if args.keep_lead else "auto"
        motions = [load_take(f, asf=args.asf, fps=args.amc_fps, unit=args.unit, drop_tpose=drop)
                   for f in files]
        written: list[Path] = []
        if args.crowd:
            out = _output_file(args.output, suffix, args.input.stem or "crowd")
            written.append(_write(motions, fmt, out, args, crowd=True))
        elif args.input.is_dir():
            if args.output.exists() and not args.output.is_dir():
                raise ValueError(f"-o {args.output} is a file; a folder input writes one file per "
                                 "take into a folder (or use --crowd for one file)")
            if not args.output.exists() and args.output.suffix.lower() in set(FORMATS.values()):
                raise ValueError(f"-o {args.output} names a {args.output.suffix} file, but "
                                 f"{args.input} holds {len(files)} take(s) written one file "
                                 "each: name a folder, or add --crowd for one file")
            args.output.mkdir(parents=True, exist_ok=True)
            for f, m in zip(files, motions, strict=True):
                written.append(_write([m], fmt, args.output / f"{f.stem}{suffix}", args, False))
        else:
            out = _output_file(args.output, suffix, files[0].stem)
            written.append(_write(motions, fmt, out, args, crowd=False))
    except ValueError as exc:
        if isinstance(exc, VarimoError):
            raise
        raise VarimoError(str(exc)) from exc
    for p, m in zip(written, motions if not args.crowd else [None], strict=False):
        what = (f"{len(motions)} takes" if m is None else
                f"{m.n_frames} frames, {m.skeleton.n_joints} joints, {m.fps:g} fps")
        print(f"wrote {p} ({what})", file=sys.stdout)
    return 0
