"""The demo behind ``varimo demo``: train (or load) a walk model, sample, export, preview.

1. Model: when the CMU 07 walks are at hand (``$VARIMO_MOCAP/cmu-daz-bvh/07``, else
   ``../shared/mocap/cmu-daz-bvh/07`` beside the source tree or the current folder), a model is
   trained on them with quicker settings than ``varimo train``'s defaults; otherwise the
   bundled ``samples/cmu07_walk.npz`` is loaded (the CMU data may ship inside a product; see
   samples/README.md). As in ``varimo train``, takes unlike the others (07_12, a brisk walk)
   are left out, with a warning that says so.
2. A few variants are sampled and written as BVH (one file each), and as one USD and one glb
   crowd file (every variant side by side, skinned capsule characters).
3. A preview PNG of the variants walking side by side is rendered headless when the preview
   extra works on this machine (else skipped with the reason).

``run_demo`` returns what it wrote, so it can be tested and reused. ``quick=True`` (or
``VARIMO_DEMO_QUICK=1``) trains on three takes with tiny settings and samples short clips: a
smoke test, not a good model.
"""

from __future__ import annotations

import os
import shutil
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from varimo.runtime.errors import VarimoError

SOURCE_ROOT = Path(__file__).resolve().parents[1]
BUNDLED_NAME = "cmu07_walk.npz"
WALKS = ("cmu-daz-bvh", "07")


@dataclass(frozen=True)
class DemoSettings:
    """How much work the demo does."""

    takes: int | None = None  # None: every take of the folder
    # smaller fits than `varimo train`'s defaults (M 32, stride 4, 200 iterations): a first
    # look in seconds, not minutes
    n_inducing: int = 16
    stride: int = 8
    max_iter: int = 50
    variants: int = 4
    seconds: float = 5.0
    seed: int = 1
    preview_size: tuple[int, int] = (960, 540)


FULL = DemoSettings()
# few rows, so every fit is exact and small (with three takes even a finer stride keeps the
# frame-by-frame rows below the sparse switch, and exact fits grow cubically)
QUICK = DemoSettings(takes=3, n_inducing=8, stride=32, max_iter=30, variants=2, seconds=1.5,
                     preview_size=(480, 270))


@dataclass
class DemoResult:
    """Where everything went: the model, how it was obtained, the files written."""

    out: Path
    model_path: Path
    trained: bool
    files: list[tuple[Path, str]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def mocap_candidates(cwd: Path | None = None) -> list[Path]:
    """Folders that may hold the shared mocap, in the order they are tried."""
    cwd = Path.cwd() if cwd is None else cwd
    out = []
    env = os.environ.get("VARIMO_MOCAP")
    if env:
        out.append(Path(env))
    out += [SOURCE_ROOT.parent / "shared" / "mocap", cwd.parent / "shared" / "mocap",
            cwd / "shared" / "mocap"]
    return list(dict.fromkeys(p.resolve() for p in out))


def find_walks(cwd: Path | None = None) -> Path | None:
    """The CMU 07 walk folder, or None when no candidate holds BVH takes."""
    for root in mocap_candidates(cwd):
        folder = root.joinpath(*WALKS)
        if folder.is_dir() and any(folder.glob("*.bvh")):
            return folder
    return None


def bundled_candidates(cwd: Path | None = None) -> list[Path]:
    cwd = Path.cwd() if cwd is None else cwd
    out = [SOURCE_ROOT / "samples" / BUNDLED_NAME, cwd / "samples" / BUNDLED_NAME]
    try:  # when the model is installed as package data of varimo
        from importlib.resources import files

        out.append(Path(str(files("varimo") / "samples" / BUNDLED_NAME)))
    except (ImportError, ModuleNotFoundError, TypeError):
        pass
    return list(dict.fromkeys(out))


def find_bundled(cwd: Path | None = None) -> Path | None:
    for p in bundled_candidates(cwd):
        if p.is_file():
            return p
    return None


def _train(folder: Path, out: Path, s: DemoSettings, log: Callable[[str], None]) -> Path:
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.takes import describe_takes, load_takes
    from varimo.trainer.trainer import Trainer

    files = sorted(folder.glob("*.bvh"))[: s.takes]
    motions = load_takes(files)
    log(f"training on {len(motions)} take(s) from {folder} (M={s.n_inducing}, stride "
        f"{s.stride}, {s.max_iter} iterations):")
    for line in describe_takes(motions).splitlines():
        log(f"  {line}")
    t0 = time.perf_counter()
    opts = TrainOptions(n_inducing=s.n_inducing, stride=s.stride, max_iter=s.max_iter,
                        seed=s.seed)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        trainer = Trainer(opts, progress=True).fit(motions)
    for msg in dict.fromkeys(str(w.message) for w in caught):
        log(f"warning: {msg}")
    path = trainer.save(out / "model.npz")
    n_takes = len(trainer.header_["provenance"]["takes"])
    log(f"trained {len(trainer.summary_)} fits on {n_takes} take(s) in "
        f"{time.perf_counter() - t0:.1f} s")
    return path


def _preview(motions: list, path: Path, size: tuple[int, int]) -> str:
    """Render the variants side by side at their middle frame; returns a description."""
    from varimo.exporters import preview

    frame = motions[0].n_frames // 2
    img = preview.render_frames(motions, [frame], size=size)[0]
    preview.save_png(img, path)
    return f"{img.shape[1]}x{img.shape[0]}, {len(motions)} variants at frame {frame}"


def run_demo(out: str | Path = "varimo-demo", quick: bool | None = None,
             log: Callable[[str], None] = print, cwd: Path | None = None,
             preview: bool = True) -> DemoResult:
    """Train or load a walk model, sample variants, export and preview them into ``out``."""
    from varimo.runtime.model import load

    if quick is None:
        quick = os.environ.get("VARIMO_DEMO_QUICK", "") not in ("", "0")
    s = QUICK if quick else FULL
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise VarimoError(f"{out} is a file; the demo writes into a folder")
    out.mkdir(parents=True, exist_ok=True)
    walks = find_walks(cwd)
    if walks is not None:
        model_path, trained = _train(walks, out, s, log), True
    else:
        bundled = find_bundled(cwd)
        if bundled is None:
            tried = ", ".join(str(p.joinpath(*WALKS)) for p in mocap_candidates(cwd))
            raise VarimoError(
                "the demo needs the CMU 07 walks or the bundled model, and found neither: no "
                f"takes in {tried} (set VARIMO_MOCAP to the mocap folder), and no "
                f"{BUNDLED_NAME} in {', '.join(str(p) for p in bundled_candidates(cwd))}")
        tried = ", ".join(str(p.joinpath(*WALKS)) for p in mocap_candidates(cwd))
        log(f"no CMU 07 walks found (looked in {tried}); using the bundled model {bundled}")
        model_path, trained = out / "model.npz", False
        if bundled.resolve() != model_path.resolve():
            shutil.copyfile(bundled, model_path)
    res = DemoResult(out=out, model_path=model_path, trained=trained)
    res.files.append((model_path, f"{'trained' if trained else 'bundled'} model, "
                                  f"{model_path.stat().st_size / 1e6:.2f} MB"))
    model = load(model_path)
    n_frames = max(2, int(round(s.seconds * model.fps)))
    t0 = time.perf_counter()
    from varimo.blas import blas_threads

    with blas_threads(1):
        motions = model.sample(s.variants, n_frames, seed=s.seed).motions()
    log(f"sampled {len(motions)} variants of {n_frames} frames ({s.seconds:g} s) in "
        f"{time.perf_counter() - t0:.1f} s")
    from varimo.formats import write_bvh

    bvh_dir = out / "bvh"
    bvh_dir.mkdir(exist_ok=True)
    for m in motions:
        res.files.append((write_bvh(m, bvh_dir / f"{m.name}.bvh"), "BVH"))
    for kind, suffix in (("usd", ".usd"), ("gltf", ".glb")):
        try:
            if kind == "usd":
                from varimo.exporters.usd import write_usd

                p = write_usd(motions, out / f"variants{suffix}")
            else:
                from varimo.exporters.gltf import write_gltf

                p = write_gltf(motions, out / f"variants{suffix}")
            res.files.append((p, f"{len(motions)} skinned variants side by side"))
        except ImportError as exc:
            res.notes.append(f"skipped {suffix}: {exc} (pip install 'varimo[export]')")
    if preview:
        png = out / "preview.png"
        try:
            what = _preview(motions, png, s.preview_size)
            res.files.append((png, f"preview, {what}"))
        except ImportError as exc:
            res.notes.append(f"skipped the preview: {exc} (pip install 'varimo[preview]' and "
                             "Mesa, see .ci/install-render-deps.sh)")
        except Exception as exc:  # no GL on this machine: the rest of the demo still stands
            res.notes.append(f"skipped the preview: rendering failed ({type(exc).__name__}: "
                             f"{exc})")
    return res
