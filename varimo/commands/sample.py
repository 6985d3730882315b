"""``varimo sample``: synthesise variants from a trained model and write them out.

Examples::

    varimo sample walk.npz -n 20 --seconds 10 --seed 1 -o variants/
    varimo sample walk.npz -n 4 --variation 0.5 -o out/ --format bvh,usd,glb
    varimo sample walk.npz -n 8 -o out/ --format glb --crowd     # all 8 in one out/crowd.glb

Every variant is written as BVH (variant_000.bvh, variant_001.bvh, ...) on the model's skeleton,
in its source units. --format adds USD (usd, usda, usdc) and glTF (glb, gltf) files with a
skinned capsule character: one per variant, or with --crowd one file holding every variant side
by side. The same model, seed, count and length give the same variants. The section 6
post-processing (blending, foot clean-up) is on unless --no-smooth / --no-feet.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from varimo.blas import blas_threads
from varimo.cli_args import check_writable, command_parser
from varimo.library import SUFFIXES

#: --format value -> file suffix
FORMATS = {k: v for k, v in SUFFIXES.items() if k != "npz"}  # the clip file is bake's
#: the most variants one call may ask for (a guard against typos like -n 20000)
MAX_VARIANTS = 1000


def register(subparsers) -> None:
    p = command_parser(subparsers, "sample", __doc__,
                       "sample variants from a model and write BVH (and USD/glTF)")
    p.add_argument("model", type=Path, help="a model file written by varimo train (.npz)")
    p.add_argument("-n", "--variants", type=int, default=20,
                   help="how many variants, 1 to 1000 (default 20; more: varimo bake)")
    p.add_argument("--seconds", type=float, default=10.0, help="length of each (default 10)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0, as bake "
                   "and preview)")
    p.add_argument("--variation", type=float, default=1.0,
                   help="scale of the predictive covariance: 0 gives the mean motion, 1 the "
                        "model's own spread (default 1.0)")
    p.add_argument("-o", "--output", required=True, type=Path, help="output folder")
    p.add_argument("--fps", type=float, default=None,
                   help="write the variants at this frame rate (resampled after sampling: "
                        "slerp for rotations; default: the model's)")
    p.add_argument("--format", default="bvh",
                   help="comma-separated formats: bvh (always written), usd, usda, usdc, glb, "
                        "gltf (default bvh)")
    p.add_argument("--crowd", action="store_true",
                   help="USD/glTF: one file with every variant side by side instead of one each")
    p.add_argument("--no-smooth", action="store_true",
                   help="skip the blending step of section 6 (post-processing for smoothness)")
    p.add_argument("--no-feet", action="store_true",
                   help="skip the foot-contact clean-up (feet locked during contact by IK)")
    p.add_argument("--anchor", action="store_true",
                   help="also re-integrate the root from the planted feet (less sliding)")
    p.set_defaults(func=run)


def parse_formats(text: str) -> list[str]:
    """``"bvh,usd,glb"`` -> ``["bvh", "usd", "glb"]`` (bvh always first)."""
    from varimo.cli_args import comma_list

    wanted = comma_list(text, FORMATS, "--format")
    return ["bvh"] + [f for f in wanted if f != "bvh"]


def check_counts(n_variants: int, seconds: float, variation: float) -> None:
    from varimo.runtime.errors import VarimoError

    if not 1 <= n_variants <= MAX_VARIANTS:
        raise VarimoError(f"-n must be 1 to {MAX_VARIANTS}; got {n_variants} (sample keeps "
                          "every variant in memory and writes one file each; for a larger "
                          "library use `varimo bake MODEL --agents N`)")
    if not (seconds > 0 and seconds < 3600):
        raise VarimoError(f"--seconds must be positive (and under an hour); got {seconds}")
    if not 0 <= variation < float("inf"):  # NaN fails both comparisons
        raise VarimoError(f"--variation must be a finite number >= 0; got {variation}")


def write_variants(motions: list, out: Path, formats: list[str], crowd: bool = False
                   ) -> list[tuple[Path, str]]:
    """Write Motions to ``out`` in ``formats``; returns (path, what) for each file written."""
    written: list[tuple[Path, str]] = []
    out.mkdir(parents=True, exist_ok=True)
    first = motions[0]
    what_one = f"{first.n_frames} frames, {first.skeleton.n_joints} joints, {first.fps:g} fps"
    for fmt in formats:
        suffix = FORMATS[fmt]
        if fmt == "bvh":
            from varimo.formats import write_bvh

            for m in motions:
                written.append((write_bvh(m, out / f"{m.name}{suffix}"), what_one))
            continue
        if fmt in ("usd", "usda", "usdc"):
            from varimo.exporters.usd import write_usd as writer
        else:
            from varimo.exporters.gltf import write_gltf as writer
        if crowd:
            written.append((writer(motions, out / f"crowd{suffix}"),
                            f"{len(motions)} variants side by side, {what_one} each"))
        else:
            for m in motions:
                written.append((writer(m, out / f"{m.name}{suffix}"), what_one))
    return written


#: variants sampled per call: a call's cost is mostly per frame, not per variant, so fewer,
#: larger batches are faster
CHUNK = 100


def sample_motions(model, n_variants: int, n_frames: int, seed: int, variation: float,
                   **post) -> list:
    """Variants 0..n-1 of ``model.sample(seed=seed)`` as Motions, in batches of ``CHUNK``
    with a progress bar over the frames (one variant's frame each)."""
    from varimo.progress import progress
    from varimo.runtime.skeleton import Motion

    motions = []
    with progress(n_variants * n_frames, f"sampling {n_variants} variant(s)", "frame") as done:
        for first in range(0, n_variants, CHUNK):
            k = min(CHUNK, n_variants - first)
            v = model.sample(k, n_frames, seed=seed, variation=variation, first_agent=first,
                             on_frame=lambda k=k: done(k), **post)
            motions += [Motion(model.skeleton, model.fps, v.root_translation[i],
                               v.rotations[i], name=f"variant_{first + i:03d}")
                        for i in range(k)]
    return motions


def run(args: argparse.Namespace) -> int:
    import time

    from varimo.runtime.errors import VarimoError
    from varimo.runtime.model import load

    formats = parse_formats(args.format)
    check_counts(args.variants, args.seconds, args.variation)
    if args.fps is not None and not 1 <= args.fps <= 1000:
        raise VarimoError(f"--fps must be 1 to 1000 frames per second; got {args.fps}")
    if args.crowd and formats == ["bvh"]:
        raise VarimoError("--crowd needs a USD or glTF format (--format usd or glb): a BVH file "
                          "holds one figure")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise VarimoError(f"-o {out} is a file; name a folder for the variants")
    check_writable(out)
    model = load(args.model)
    n_frames = max(1, int(round(args.seconds * model.fps)))
    if args.fps is not None:  # one more source frame so the resampled clip spans --seconds
        n_frames += 1
    t0 = time.perf_counter()
    post = {k: v for k, v, on in (("smooth", False, args.no_smooth), ("feet", False, args.no_feet),
                                   ("anchor", True, args.anchor)) if on}
    with blas_threads(1):
        motions = sample_motions(model, args.variants, n_frames, args.seed, args.variation,
                                 **post)
    secs = time.perf_counter() - t0
    if args.fps is not None:
        from varimo.runtime.resample import resample

        keep = max(1, int(round(args.seconds * args.fps)))  # the count --seconds gives
        motions = [resample(m, args.fps).slice(0, keep) for m in motions]
    print(f"sampled {len(motions)} variant(s) of {n_frames} frames ({n_frames / model.fps:.2f} s "
          f"at {model.fps:g} fps) from {args.model} with seed {args.seed}, variation "
          f"{args.variation:g} in {secs:.1f} s"
          + (f"; written at {args.fps:g} fps" if args.fps is not None else ""))
    try:
        written = write_variants(motions, out, formats, crowd=args.crowd)
    except ValueError as exc:
        if isinstance(exc, VarimoError):
            raise
        raise VarimoError(str(exc)) from exc
    for path, what in written:
        print(f"wrote {path} ({what})")
    return 0
