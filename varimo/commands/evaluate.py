"""``varimo evaluate``: train the SLFM and its baselines on takes, sample variants, score them.

Examples::

    varimo evaluate takes/07 --holdout 2 -o eval/07
    varimo evaluate takes/09 --methods slfm,lau --variants 5 --seconds 4 --stability-minutes 0 -o e

Takes unlike the others are left out first, as by ``varimo train`` (``--keep-odd`` keeps them).
The last ``--holdout`` takes are held out: they give the one-step held-out NLPD and are the real
class of the two-sample classifier test; the others train every method. Methods: ``slfm`` (the
motion model), ``gp`` (independent GPs, the same pipeline), ``lau`` (kernel regression on frame
differences, Lau et al. 2009), ``perlin`` (a training take plus Perlin noise); ``mocap`` (the
held-out takes themselves, scored against the training takes) is always reported.

Writes to ``-o DIR``: ``report.md`` (every metric per method, with the plots), ``metrics.json``
(``{method: {metric: number or null}}``), ``stability.json`` (the same metrics over the last minute
of a ``--stability-minutes`` long sample), ``run.json`` (settings, timings, Lau's kernel choices),
``figure5_<method>.png``, ``metrics.png``, ``stability.png`` and ``preview_<method>.png``.
The same ``--seed`` gives the same metrics.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from varimo.cli_args import add_take_args, check_writable, command_parser
from varimo.runtime.atomic import write_text

METHODS = ("slfm", "gp", "lau", "perlin")
NO_NLPD = {"perlin": "Perlin noise is not a predictive model: it has no one-step density",
           "mocap": "the held-out takes are the data the NLPD is measured on, not a model"}


def register(subparsers) -> None:
    p = command_parser(subparsers, "evaluate", __doc__,
                       "train the SLFM and baselines, sample variants, write a metrics report")
    p.add_argument("takes", nargs="+", type=Path, help=".bvh/.amc takes or folders of them")
    p.add_argument("-o", "--output", required=True, type=Path, help="output folder")
    p.add_argument("--holdout", type=int, default=2, help="last K takes held out (default 2)")
    p.add_argument("--methods", default=",".join(METHODS),
                   help=f"comma-separated subset of {','.join(METHODS)} (default all)")
    p.add_argument("--seconds", type=float, default=10.0, help="variant length (default 10 s)")
    p.add_argument("--variants", type=int, default=15, help="variants per method (default 15)")
    p.add_argument("--fps", type=float, default=30.0,
                   help="resample the takes to this rate before training (default 30; 0 keeps "
                        "the takes' own rate)")
    p.add_argument("--seed", type=int, default=0, help="seed of training, sampling and tests")
    p.add_argument("--stability-minutes", type=float, default=10.0,
                   help="length of the long sample whose last minute is scored (default 10; "
                        "0 skips the stability figures)")
    p.add_argument("--inducing", type=int, default=None, help="SLFM/GP inducing inputs")
    p.add_argument("--stride", type=int, default=None, help="SLFM/GP row stride for t > 3")
    p.add_argument("--max-iter", type=int, default=None, help="SLFM/GP optimiser iterations")
    p.add_argument("--lau-stride", type=int, default=1, help="Lau row stride for t > 3 "
                   "(default 1: every frame)")
    p.add_argument("--no-level", action="store_true",
                   help="do not level the takes' floors before training (a take whose foot "
                        "contacts are not found is levelled onto its lowest foot points)")
    p.add_argument("--keep-odd", action="store_true",
                   help="also use takes flagged as unlike the others (as varimo train: by "
                        "default they are left out of training and held-out takes, and named)")
    p.add_argument("--no-previews", action="store_true", help="skip the rendered previews")
    add_take_args(p)
    p.set_defaults(func=run)


def _methods(text: str) -> list[str]:
    from varimo.cli_args import comma_list

    return comma_list(text, METHODS, "--methods")


def _check(args: argparse.Namespace) -> None:
    from varimo.runtime.errors import VarimoError

    checks = [(args.holdout >= 1, "--holdout must be at least 1"),
              (args.variants >= 1, "--variants must be at least 1"),
              (np.isfinite(args.seconds) and args.seconds > 0, "--seconds must be positive"),
              (np.isfinite(args.fps) and args.fps >= 0, "--fps must be positive (0: keep)"),
              (np.isfinite(args.stability_minutes) and args.stability_minutes >= 0,
               "--stability-minutes must be >= 0"),
              (args.lau_stride >= 1, "--lau-stride must be at least 1")]
    for value, name in ((args.inducing, "--inducing"), (args.stride, "--stride"),
                        (args.max_iter, "--max-iter")):
        checks.append((value is None or value >= 1, f"{name} must be at least 1"))
    for ok, message in checks:
        if not ok:
            raise VarimoError(message)


def _nlpd(per: dict[str, float]) -> dict[str, float | None]:
    """Mean and median over joints of per-joint held-out NLPDs (None without any)."""
    v = list(per.values())
    return {"nlpd": float(np.mean(v)) if v else None,
            "nlpd_median": float(np.median(v)) if v else None}


def _fit(method: str, train, heldout, args):
    """(fitted model with ``sample`` and ``to_motions``, held-out NLPD or None, notes)."""
    from varimo.trainer.options import TrainOptions

    if method in ("slfm", "gp"):
        from varimo.trainer.trainer import IndependentGPTrainer, Trainer

        kw = {k: v for k, v in (("n_inducing", args.inducing), ("stride", args.stride),
                                ("max_iter", args.max_iter)) if v is not None}
        cls = IndependentGPTrainer if method == "gp" else Trainer
        # keep_odd: the odd takes were left out (or kept) once for every method, in run()
        model = cls(TrainOptions(seed=args.seed, level=not args.no_level, keep_odd=True,
                                 **kw)).fit(train, heldout)
        per = model.heldout_nlpd()
        return model, _nlpd(per), {"nlpd": per}
    if method == "lau":
        from varimo.trainer.baselines.lau import LauModel

        model = LauModel(stride=args.lau_stride, level=not args.no_level).fit(train)
        per = model.heldout_nlpd(heldout)
        return model, _nlpd(per), {"nlpd": per, "chosen": model.chosen()}
    from varimo.trainer.baselines.perlin import PerlinBaseline

    return PerlinBaseline().fit(train), _nlpd({}), {}


def reference_takes(takes: list, level: bool) -> list:
    """The takes as the variants are scored against them: levelled as training levels them
    (``trainer.dataset.prepare``: the plane of the foot contacts becomes y = 0), because every
    model samples on that floor. Unlevelled, the CMU walks' toes rest about 4 cm above it and
    82 % of the SLFM's foot-frames read as below the floor."""
    if not level:
        return list(takes)
    from varimo.trainer.dataset import prepare

    return prepare(takes).motions


def _sample(model, method: str, n: int, frames: int, seed: int):
    if method == "perlin":
        longest = max(len(d) for d in model.dofs)
        return model.to_motions(*model.sample(n, min(frames, longest), seed=seed))
    return model.to_motions(*model.sample(n, frames, seed=seed))


def _score(train, variants, heldout, seed: int) -> dict:
    """``evaluate_motions``, or ``{"error": why}`` when the variants cannot be scored (a long
    sample that fell apart, or variants too short for a window): a result, not a crash."""
    from varimo.trainer.evaluate import evaluate_motions

    bad = [m.name for m in variants if not (np.isfinite(m.rotations).all()
                                            and np.isfinite(m.root_translation).all())]
    if bad:
        return {"error": f"{len(bad)} variant(s) hold non-finite values"}
    try:
        return evaluate_motions(train, variants, heldout, seed=seed)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}


def _previews(out: Path, variants: dict, train, notes: list[str]) -> dict[str, Path]:
    try:
        from varimo.exporters import preview
    except ImportError as exc:
        notes.append(f"previews skipped: varimo.exporters.preview is not importable ({exc})")
        return {}
    paths = {}
    for method, vs in variants.items():
        try:
            figs = vs[:3]
            # mid-way through the shortest figure, so no take is holding its last pose
            seconds = 0.5 * min([figs[0].duration] + [m.duration for m in train[:2]])
            frame = min(int(round(seconds * figs[0].fps)), figs[0].n_frames - 1)
            img = preview.contact_sheet(figs, frame, training=train[:2], columns=5,
                                        tile=(240, 200))
            paths[method] = preview.save_png(img, out / f"preview_{method}.png")
        except Exception as exc:  # rendering needs a GL platform; the numbers do not
            notes.append(f"preview of {method} skipped: {type(exc).__name__}: {exc}")
            break
    return paths


def _read_takes(args: argparse.Namespace, notes: list[str]) -> tuple[list, list]:
    """The takes to evaluate on (odd ones left out unless ``--keep-odd``, resampled to
    ``--fps``) and those left out."""
    from varimo.runtime.resample import resample
    from varimo.trainer.dataset import split_odd
    from varimo.trainer.takes import load_takes

    takes = load_takes(args.takes, asf=args.asf, unit=args.unit)
    odd: list = []
    if not args.keep_odd:
        takes, odd, why = split_odd(takes, level=not args.no_level)
        if odd:
            print(f"left out {len(odd)} take(s) unlike the others (another action, a wrong "
                  f"frame rate or a broken conversion?): {', '.join(why)}; use them anyway "
                  "with --keep-odd", flush=True)
            notes.append(f"left out as unlike the others: {', '.join(why)}")
    if args.fps:
        takes = [resample(m, args.fps) for m in takes]
    return takes, odd


def _evaluate_method(method: str, args: argparse.Namespace, train, heldout, ref_train,
                     ref_heldout, frames: int, long_frames: int, last: int, notes: list[str]):
    """(variants, metrics, stability metrics or None, timings and notes) of one method."""
    t0 = time.perf_counter()
    print(f"{method}: fitting on {len(train)} takes", flush=True)
    # Perlin noise copies a take: it is fitted on the levelled takes so that its variants
    # stand on the floor the others sample on
    model, nlpd, extra = _fit(method, ref_train if method == "perlin" else train, heldout, args)
    t1 = time.perf_counter()
    vs = _sample(model, method, args.variants, frames, args.seed)
    t2 = time.perf_counter()
    if vs[0].n_frames < frames:
        notes.append(f"{method}: variants are {vs[0].n_frames} frames, not {frames}: a "
                     "Perlin variant is a noisy copy of one take and cannot be longer")
    metrics = {**_score(ref_train, vs, ref_heldout, args.seed), **nlpd}
    info = {"fit_s": t1 - t0, "sample_s": t2 - t1, **extra}
    stability = None
    if long_frames and method != "perlin":
        t3 = time.perf_counter()
        long = _sample(model, method, args.variants, long_frames, args.seed)
        tail = [m.slice(len(m.root_translation) - last) for m in long]
        stability = {**_score(ref_train, tail, ref_heldout, args.seed), **nlpd}
        info["stability_sample_s"] = time.perf_counter() - t3
    print(f"{method}: fit {t1 - t0:.1f} s, sample {t2 - t1:.1f} s", flush=True)
    return vs, metrics, stability, info


def _plots(args: argparse.Namespace, out: Path, metrics: dict, stability: dict,
           variants: dict, ref_train: list) -> dict[str, Path]:
    from varimo.trainer.evaluate import figure5
    from varimo.trainer.evaluate.report_writer import metric_bars

    images = {"metrics": metric_bars(metrics, out / "metrics.png",
                                     title="variants vs training takes")}
    if stability:
        images["stability"] = metric_bars(
            stability, out / "stability.png",
            title=f"last minute of {args.stability_minutes:g}-minute samples")
    for method, vs in variants.items():
        images[f"figure5_{method}"] = figure5(ref_train, vs, out / f"figure5_{method}.png",
                                              title=f"{method}: PC1 of variants and a take")
    return images


def run(args: argparse.Namespace) -> int:
    from varimo.runtime.errors import VarimoError
    from varimo.trainer.evaluate.report_writer import write_evaluation_report, write_metrics_json
    from varimo.trainer.evaluate.two_sample import one_nn_reference

    _check(args)
    methods = _methods(args.methods)
    out = Path(args.output)
    check_writable(out)
    out.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []
    takes, odd = _read_takes(args, notes)
    if len(takes) - args.holdout < 2:
        raise VarimoError(f"{len(takes)} takes with --holdout {args.holdout} leave "
                          f"{len(takes) - args.holdout} to train on; every method needs two")
    train, heldout = takes[:-args.holdout], takes[-args.holdout:]
    # the models level their own copies; the variants are scored against levelled takes too
    ref = reference_takes(takes, not args.no_level)
    ref_train, ref_heldout = ref[:-args.holdout], ref[-args.holdout:]
    fps = float(takes[0].fps)
    frames = max(4, int(round(args.seconds * fps)))
    long_frames = int(round(args.stability_minutes * 60 * fps))
    last = min(long_frames, int(round(60 * fps)))
    metrics: dict[str, dict] = {}
    stability: dict[str, dict] = {}
    variants: dict[str, list] = {}
    info: dict[str, dict] = {}
    for method in methods:
        variants[method], metrics[method], stab, info[method] = _evaluate_method(
            method, args, train, heldout, ref_train, ref_heldout, frames, long_frames, last,
            notes)
        if stab is not None:
            stability[method] = stab
    metrics["mocap"] = {**_score(ref_train, ref_heldout, None, args.seed), **_nlpd({})}
    try:  # real against real, interleaved halves of all the takes: the 1-NN test's line
        real_line = one_nn_reference(ref, seed=args.seed)
    except ValueError as exc:  # fewer than four takes, or takes shorter than a window
        real_line = None
        notes.append(f"no real-against-real 1-NN line: {exc}")
    if long_frames and "perlin" in methods:
        stability["perlin"] = {"error": "Perlin variants cannot outlast their source take"}
    write_metrics_json(out / "metrics.json", metrics)
    if long_frames:
        write_metrics_json(out / "stability.json", stability)
    images = _plots(args, out, metrics, stability if long_frames else {}, variants, ref_train)
    previews = {} if args.no_previews else _previews(out, variants, ref_train, notes)
    settings = {"takes": [m.name for m in train], "heldout": [m.name for m in heldout],
                "fps": fps, "variants": args.variants, "seconds": frames / fps,
                "seed": args.seed, "stability_minutes": args.stability_minutes,
                "inducing": args.inducing, "stride": args.stride, "max_iter": args.max_iter,
                "lau_stride": args.lau_stride, "level": not args.no_level,
                "left_out": [m.name for m in odd], "one_nn_real_line": real_line}
    write_text(out / "run.json", json.dumps({"settings": settings, "methods": info,
                                             "notes": notes}, indent=2, default=float) + "\n")
    write_evaluation_report(out, settings, metrics, stability, info, images, previews, notes,
                            NO_NLPD)
    print(f"wrote {out / 'report.md'}, {out / 'metrics.json'} and {len(images) + len(previews)} "
          "plot(s)")
    return 0
