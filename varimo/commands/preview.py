"""``varimo preview``: render takes or a trained model's variants to PNG, GIF or MP4, headless.

Examples::

    varimo preview 07_01.bvh -o walk.png                    # one frame (the middle one)
    varimo preview 07_01.bvh -o walk.gif --seconds 3        # animated, the camera follows
    varimo preview takes/ -o sheet.png --variants 4         # contact sheet of the first 4 takes
    varimo preview walk.npz -o variants.mp4 --variants 5 --seconds 4   # 5 sampled variants
    varimo preview walk.npz -o v.gif --takes takes/ --seconds 4   # ... with training takes

The output's suffix picks the kind: ``.png`` (one figure: one frame; several: a contact sheet,
one tile each, unless ``--together``), ``.gif`` or ``.mp4`` (every figure side by side in one
scene). Rendering uses pyrender with Mesa on the CPU (EGL, else OSMesa), no display needed.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from varimo.cli_args import add_take_args, check_writable, command_parser

MODEL_SUFFIXES = (".npz",)


def register(subparsers) -> None:
    p = command_parser(subparsers, "preview", __doc__,
                       "render takes or a model's variants to PNG/GIF/MP4 (headless)")
    p.add_argument("input", type=Path,
                   help="a .bvh/.amc take, a folder of takes, or a trained model (.npz)")
    p.add_argument("-o", "--output", required=True, type=Path, help="out.png, out.gif or out.mp4")
    p.add_argument("--frame", type=int, default=None,
                   help="frame of the first figure for a PNG (default: the middle one)")
    p.add_argument("--seconds", type=float, default=None,
                   help="animation length (default: the first figure's, at most 10 s; models "
                        "sample 4 s)")
    p.add_argument("--variants", type=int, default=None,
                   help="figures to show: variants sampled from a model (default 4), or the "
                        "first K takes of a folder (default all, at most 8)")
    p.add_argument("--size", default=None,
                   help="WxH pixels of a frame or of a contact-sheet tile (default 640x480, "
                        "tiles 320x240)")
    p.add_argument("--fps", type=float, default=None,
                   help="frames per second of a GIF (default 25) or MP4 (default 30)")
    p.add_argument("--seed", type=int, default=0, help="sampling seed for a model (default 0)")
    p.add_argument("--takes", type=Path, default=None,
                   help="with a model: training takes (file or folder) drawn beside the variants")
    p.add_argument("--together", action="store_true",
                   help="PNG of several figures: one scene side by side instead of a sheet")
    p.add_argument("--columns", type=int, default=None, help="contact sheet tiles per row")
    p.add_argument("--azimuth", type=float, default=None,
                   help="camera azimuth in degrees from the walking direction (default 65 for "
                        "one figure, 35 for a group)")
    add_take_args(p)
    p.set_defaults(func=run)


def parse_size(text: str) -> tuple[int, int]:
    """``"640x480"`` -> (640, 480)."""
    from varimo.runtime.errors import VarimoError

    m = re.fullmatch(r"\s*(\d+)\s*[xX*]\s*(\d+)\s*", text or "")
    if not m:
        raise VarimoError(f"--size must look like 640x480; got {text!r}")
    w, h = int(m.group(1)), int(m.group(2))
    if not (8 <= w <= 8192 and 8 <= h <= 8192):
        raise VarimoError(f"--size must be 8 to 8192 pixels a side; got {w}x{h}")
    return w, h


def _load_takes(path: Path, args: argparse.Namespace):
    from varimo.trainer.takes import load_takes

    return load_takes(path, asf=args.asf, unit=args.unit)


def _positive(value: float | int | None, name: str) -> None:
    from varimo.runtime.errors import VarimoError

    if value is not None and not (np.isfinite(value) and value > 0):
        raise VarimoError(f"{name} must be positive; got {value}")


def _runtime_load():
    """``varimo.runtime.load`` (a function, or the function ``load`` of a module of that name),
    or None while the runtime has none."""
    import importlib
    from types import ModuleType

    import varimo.runtime as rt

    load = getattr(rt, "load", None)
    if load is None:
        try:
            load = importlib.import_module("varimo.runtime.load")
        except ImportError:
            return None
    if isinstance(load, ModuleType):
        load = getattr(load, "load", None)
    return load if callable(load) else None


def load_model_variants(path: Path, n_variants: int, seconds: float, seed: int,
                        min_frames: int = 2) -> list:
    """Sample ``n_variants`` variants of ``seconds`` (at least ``min_frames`` frames) from a
    trained model, as Motions.

    Uses ``varimo.runtime.load(path).sample(n_variants, n_frames, seed=seed)``, which returns
    root translations (V, F, 3) and local rotations (V, F, J, 4) (a pair, an object with those
    attributes, or Motions); the model carries ``skeleton`` and ``fps``.
    """
    from varimo.runtime.errors import VarimoError
    from varimo.runtime.skeleton import Motion

    load = _runtime_load()
    if load is None:
        raise VarimoError(f"{path}: this varimo has no model runtime (varimo.runtime.load is "
                          "missing), so models cannot be previewed yet; preview takes instead")
    model = load(path)
    skeleton = getattr(model, "skeleton", None)
    fps = float(getattr(model, "fps", 30.0))
    n_frames = max(2, int(min_frames), int(round(seconds * fps)))
    out = model.sample(n_variants, n_frames, seed=seed)
    if isinstance(out, (list, tuple)) and out and all(isinstance(m, Motion) for m in out):
        return list(out)
    if isinstance(out, (list, tuple)) and len(out) == 2:
        root, rot = out
    else:
        root, rot = out.root_translation, out.rotations
    root, rot = np.asarray(root, dtype=float), np.asarray(rot, dtype=float)
    if skeleton is None:
        raise VarimoError(f"{path}: the loaded model has no skeleton to draw")
    if root.ndim == 2:  # one variant
        root, rot = root[None], rot[None]
    stem = Path(path).stem
    return [Motion(skeleton, fps, root[v], rot[v], name=f"{stem} variant {v + 1}")
            for v in range(root.shape[0])]


def run(args: argparse.Namespace) -> int:
    from varimo.exporters import preview
    from varimo.runtime.errors import VarimoError

    out = Path(args.output)
    kind = out.suffix.lower()
    if kind not in (".png", ".gif", ".mp4"):
        raise VarimoError(f"{out}: the output must end in .png, .gif or .mp4")
    check_writable(out)
    for value, name in ((args.seconds, "--seconds"), (args.variants, "--variants"),
                        (args.fps, "--fps"), (args.columns, "--columns")):
        _positive(value, name)
    src = Path(args.input)
    training = []
    if src.suffix.lower() in MODEL_SUFFIXES:
        if not src.is_file():
            raise FileNotFoundError(f"{src}: no such model file")
        k = args.variants or 4
        need = args.frame + 1 if args.frame is not None and kind == ".png" else 2
        figures = load_model_variants(src, k, args.seconds or 4.0, args.seed, min_frames=need)
        if args.takes is not None:
            training = _load_takes(args.takes, args)
        labels = None
    else:
        if args.takes is not None:
            raise VarimoError("--takes goes with a model input (.npz); list takes as the input")
        figures = _load_takes(src, args)[: args.variants or 8]
        labels = [m.name for m in figures]
    first = figures[0]
    if kind == ".png":
        frame = first.n_frames // 2 if args.frame is None else args.frame
        if len(figures) + len(training) == 1 or args.together:
            size = parse_size(args.size) if args.size else (640, 480)
            img = preview.render_frames(figures, [frame], size=size, training=training,
                                        azimuth=args.azimuth)[0]
        else:
            tile = parse_size(args.size) if args.size else (320, 240)
            if labels is not None:
                labels = labels + [f"take {m.name}" for m in training]
            img = preview.contact_sheet(figures, frame, tile=tile, columns=args.columns,
                                        labels=labels, training=training, azimuth=args.azimuth)
        preview.save_png(img, out)
        print(f"wrote {out} ({img.shape[1]}x{img.shape[0]}, {len(figures) + len(training)} "
              f"figure(s), frame {frame})")
        return 0
    size = parse_size(args.size) if args.size else (640, 480)
    from varimo.progress import progress

    with progress(None, f"rendering {out.name}", "frame") as done:
        n = preview.save_animation(out, figures, seconds=args.seconds, fps=args.fps, size=size,
                                   training=training, azimuth=args.azimuth, progress=done)
    print(f"wrote {out} ({n} frames, {len(figures) + len(training)} figure(s))")
    return 0
