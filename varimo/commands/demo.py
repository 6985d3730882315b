"""``varimo demo``: the whole pipeline on a walk, into one folder.

Trains a model on the CMU 07 walks when they are at hand ($VARIMO_MOCAP, or ../shared/mocap
beside the source tree or the current folder; quick settings, about a minute), else loads the
bundled samples/cmu07_walk.npz; samples a few variants; writes them as BVH files and as one USD
and one glb crowd file; renders a preview PNG (when the preview extra and Mesa are installed);
and prints where everything is. --quick (or VARIMO_DEMO_QUICK=1) is a fast smoke test on three
takes with tiny settings.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from varimo.cli_args import command_parser


def register(subparsers) -> None:
    p = command_parser(subparsers, "demo", __doc__,
                       "train or load a walk model, sample, export and preview into a folder")
    p.add_argument("-o", "--output", type=Path, default=Path("varimo-demo"),
                   help="output folder (default ./varimo-demo)")
    p.add_argument("--quick", action="store_true",
                   help="a fast smoke test: three takes, tiny settings, short clips")
    p.add_argument("--no-preview", action="store_true", help="skip the preview PNG")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import time

    from varimo.demo import run_demo

    t0 = time.perf_counter()
    res = run_demo(args.output, quick=True if args.quick else None,
                   preview=not args.no_preview, log=lambda s: print(s, flush=True))
    print(f"demo finished in {time.perf_counter() - t0:.0f} s; everything is in {res.out}:")
    for path, what in res.files:
        print(f"  {path} ({what})")
    for note in res.notes:
        print(f"  note: {note}")
    print(f"next: varimo info {res.model_path}; varimo sample {res.model_path} -n 20 "
          f"--seconds 10 -o {res.out / 'more'}")
    return 0
