"""``varimo train``: bake a motion model from takes of one action on one skeleton.

Examples::

    varimo train ../shared/mocap/cmu-daz-bvh/07 -o walk.npz
    varimo train takes/*.bvh -o walk.npz --holdout 2        # held-out NLPD on the last 2 takes
    varimo train walks/*.amc --asf subject.asf -o walk.npz --inducing 16 --stride 4
    varimo train ../shared/mocap/cmu-3dsmax-bvh --unit inch/0.45 -o walk131.npz
    varimo train ../shared/mocap/hdm05/hopBothLegs1hops/HDM_bd_* -o hop.npz  # a one-shot action
    varimo train ../shared/mocap/cmu-daz-bvh/07 -o paper.npz --dynamics paper

Takes unlike the others (root ground speed or foot lift far from the other takes': another
action, a wrong frame rate or a broken conversion, such as the brisk walk 07_12 among the CMU
07 walks) are left out with a warning that names them and says why; --keep-odd keeps them. The
takes are levelled (a floor plane fitted to the foot contacts becomes y = 0; a take whose feet
are never found resting, such as the run 09_10, is put level on its lowest foot points instead,
and its levelling line says so; --no-level skips this). Then, with the default phase model
(docs/phase-model.md), each take gets a phase (a gait phase for cyclic actions such as walks
and runs, progress through the action for one-shot ones such as a hop: --phase picks, auto by
default), a mean action over phase is fitted, and one SLFM per modelled joint predicts the
residual about it from its parents' residuals and the phase; with --dynamics paper, one SLFM
is fitted per modelled joint and per case of equation (2) as the paper writes it (Zhou et al.
2014, sections 4-5). DOFs that hardly vary (fingers, eyes) are held at their mean. A progress
bar shows the fits; at the end the levelling report, the phase of each take, the summary table
(per fit: rows, inputs D, outputs P, inducing points M, log marginal likelihood, seconds, and
with --holdout the one-step held-out NLPD) and the held DOFs are printed, and the model file is
written (see docs/model-format.md).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from varimo.cli_args import add_take_args, check_writable, command_parser


def register(subparsers) -> None:
    p = command_parser(subparsers, "train", __doc__,
                       "train a motion model (.npz) from BVH/AMC takes")
    p.add_argument("takes", nargs="+", type=Path,
                   help=".bvh/.amc takes, or folders of them (one skeleton, one frame rate); "
                        "with --each, one folder per action")
    p.add_argument("-o", "--output", required=True, type=Path,
                   help="the model file to write (.npz); with --each, the folder the models "
                        "are written to (one FOLDER_NAME.npz per folder of takes)")
    p.add_argument("--each", action="store_true",
                   help="train one model per folder given (a studio's actions: walks, runs, "
                        "idles ...); a folder that fails is reported and the others go on; a "
                        "summary table lists every model")
    p.add_argument("--scheduler", default=None, metavar="SPEC",
                   help="where the per-joint fits run: none (this process), local (a Dask "
                        "cluster of one worker process per core) or a Dask scheduler's "
                        "address; default $VARIMO_SCHEDULER, else local when Dask is "
                        "installed and more than one core is free. The model file is the same "
                        "byte for byte whichever")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="workers of --scheduler local (default one per core)")
    p.add_argument("--fps", type=float, default=None,
                   help="train at this frame rate (the takes are resampled; default: theirs)")
    p.add_argument("--inducing", type=int, default=None, metavar="M",
                   help="inducing inputs per latent of the sparse fits (default 32)")
    p.add_argument("--stride", type=int, default=None, metavar="S",
                   help="use every S-th frame as a training row of the t > 3 case (default: "
                        "round(fps / 30), rows about 1/30 s apart: 4 at 120 Hz, 1 at 30 Hz)")
    p.add_argument("--restarts", type=int, default=None, metavar="R",
                   help="random restarts of each optimisation (default 0)")
    p.add_argument("--max-iter", type=int, default=None, metavar="N",
                   help="optimiser iterations per fit (default 200)")
    p.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    p.add_argument("--holdout", type=int, default=0, metavar="K",
                   help="hold out the last K takes (sorted by name) and report the one-step "
                        "held-out NLPD of each fit on them")
    p.add_argument("--keep-odd", action="store_true",
                   help="also train on takes flagged as unlike the others (root speed or foot "
                        "lift far from the other takes': another action, a wrong frame rate or "
                        "a broken conversion); by default they are left out and named")
    p.add_argument("--no-level", action="store_true",
                   help="do not level the takes' floors (by default a plane fitted to each "
                        "take's foot contacts becomes y = 0)")
    p.add_argument("--dynamics", default=None, choices=("phase", "paper"),
                   help="phase: residuals about the mean action at each frame's phase "
                        "(default); paper: equation (2) of Zhou et al. as written")
    p.add_argument("--phase", default=None, choices=("auto", "cyclic", "oneshot"),
                   help="the phase model's phase: a gait cycle, progress through a one-shot "
                        "action, or auto (default: cyclic when every take shows a full cycle)")
    p.add_argument("--end", default=None, choices=("repeat", "hold"),
                   help="a one-shot action sampled past its end starts again with a "
                        "transition (repeat, default) or settles into its end pose (hold)")
    p.add_argument("--independent", action="store_true",
                   help="independent GPs per output instead of the SLFM's shared latents")
    p.add_argument("--context", default=None, choices=("hips", "root", "none"),
                   help="what each partition's top joint also reads at t >= 2 besides its own "
                        "past: the hips, the root, or nothing (equation (2) as written); "
                        "default: the trainer's")
    p.add_argument("--no-root-context", action="store_true",
                   help="same as --context none")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any other training option by name (see TrainOptions in "
                        "trainer/options.py), for example --set smooth_s=0.05; repeatable")
    p.add_argument("--partitions", type=Path, default=None, metavar="MAP.json",
                   help="explicit partition mapping {partition: [joint names]}")
    add_take_args(p, "--amc-fps")
    p.set_defaults(func=run)


def _convert(key: str, text: str, default, hint: str = ""):
    """``text`` as the type of a TrainOptions field whose default is ``default`` and whose
    annotation is ``hint`` (e.g. "int | None": an optional field takes "none" or that type)."""
    from varimo.runtime.errors import VarimoError

    low = text.strip().lower()
    kinds = [k.strip() for k in str(hint).split("|")]
    kind = next((k for k in kinds if k in ("bool", "int", "float", "str")), None)
    if kind is None:
        kind = type(default).__name__ if default is not None else "float"
    try:
        if default is None and low in ("none", ""):
            return None
        if kind == "bool":
            if low not in ("1", "0", "true", "false", "yes", "no"):
                raise ValueError(text)
            return low in ("1", "true", "yes")
        return {"int": int, "float": float, "str": str}.get(kind, float)(text.strip())
    except ValueError:
        raise VarimoError(f"--set {key}={text}: expected a {kind}"
                          + (" or none" if default is None else "")) from None


def _options(args: argparse.Namespace):
    """TrainOptions from the arguments (unset ones keep the trainer's defaults)."""
    import dataclasses

    from varimo.runtime.errors import VarimoError
    from varimo.trainer.options import TrainOptions

    defaults = {f.name: f.default for f in dataclasses.fields(TrainOptions)}
    given = {"fps": args.fps, "n_inducing": args.inducing, "stride": args.stride,
             "n_restarts": args.restarts, "max_iter": args.max_iter, "seed": args.seed}
    for key, flag, low in (("n_inducing", "--inducing", 1), ("stride", "--stride", 1),
                           ("n_restarts", "--restarts", 0), ("max_iter", "--max-iter", 1)):
        v = given[key]
        if v is not None and v < low:
            raise VarimoError(f"{flag} must be at least {low}; got {v}")
    if args.fps is not None and not args.fps > 0:
        raise VarimoError(f"--fps must be positive; got {args.fps}")
    kw = {k: v for k, v in given.items() if v is not None}
    if args.independent:
        kw["independent"] = True
    for name in ("dynamics", "phase", "end"):
        if getattr(args, name, None) is not None:
            kw[name] = getattr(args, name)
    if getattr(args, "keep_odd", False):  # (callers may build the namespace without them)
        kw["keep_odd"] = True
    if getattr(args, "no_level", False):
        kw["level"] = False
    if "holdout" in defaults:  # recorded in the provenance when the trainer keeps it
        kw["holdout"] = int(args.holdout)
    unknown = [k for k in kw if k not in defaults]
    if unknown:
        raise VarimoError(f"this varimo's trainer has no option(s) {unknown}")
    context = "none" if args.no_root_context else args.context
    if context is not None:
        if "context" in defaults:
            kw["context"] = context
        elif "root_context" in defaults and context in ("root", "none"):
            kw["root_context"] = context == "root"
        else:
            raise VarimoError(f"--context {context}: this varimo's trainer does not offer it")
    kw.update(parse_sets(args.set))
    return TrainOptions(**kw)


def parse_sets(items: list[str]) -> dict:
    """``--set KEY=VALUE`` items as TrainOptions fields, each value parsed by its field's
    annotation (``_convert``), so options added to the trainer need no parser of their own."""
    import dataclasses

    from varimo.runtime.errors import VarimoError
    from varimo.trainer.options import TrainOptions

    defaults = {f.name: f.default for f in dataclasses.fields(TrainOptions)}
    hints = {f.name: f.type for f in dataclasses.fields(TrainOptions)}
    kw = {}
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip().replace("-", "_")
        if not eq or key not in defaults:
            raise VarimoError(f"--set {item!r}: expected KEY=VALUE with KEY one of "
                              f"{', '.join(defaults)}")
        kw[key] = _convert(key, text, defaults[key], hints[key])
    return kw


def split_holdout(motions: list, k: int) -> tuple[list, list]:
    """(training, held out): the last ``k`` takes by name are held out."""
    from varimo.runtime.errors import VarimoError

    if k < 0:
        raise VarimoError(f"--holdout must be >= 0; got {k}")
    if k == 0:
        return list(motions), []
    ordered = sorted(motions, key=lambda m: m.name)
    if len(ordered) - k < 2:
        raise VarimoError(f"--holdout {k} leaves {len(ordered) - k} training take(s) of "
                          f"{len(ordered)}; at least two are needed")
    return ordered[:-k], ordered[-k:]


def _partitions(args: argparse.Namespace, motions: list):
    """The explicit partition mapping of ``--partitions`` (validated), or None."""
    from varimo.runtime.partitions import load_mapping

    if args.partitions is None:
        return None
    return load_mapping(args.partitions, motions[0].skeleton)


def _unique(caught) -> list[str]:
    """The messages of caught warnings, each once, in order."""
    return list(dict.fromkeys(str(w.message) for w in caught))


def _load_and_train(args: argparse.Namespace, takes: list[Path], pool):
    """Read ``takes``, split off the held-out ones and train on ``pool``; prints the take
    report."""
    from varimo.runtime.errors import VarimoError
    from varimo.trainer.takes import describe_takes, load_takes
    from varimo.trainer.trainer import Trainer

    try:
        options = _options(args)
        motions = load_takes(takes, asf=args.asf, fps=args.amc_fps, unit=args.unit)
        print(f"read {len(motions)} take(s):")
        print("\n".join(f"  {line}" for line in describe_takes(motions).splitlines()))
        training, heldout = split_holdout(motions, args.holdout)
        if len(training) < 2:
            raise VarimoError(f"{len(training)} take given; training needs at least two")
        if heldout:
            print(f"held out (last {len(heldout)} by name): "
                  f"{', '.join(m.name for m in heldout)}")
        trainer = Trainer(options, partitions=_partitions(args, motions),
                          progress=getattr(args, "progress", True), pool=pool)
        sys.stdout.flush()
        trainer.fit(training, heldout)
    except ValueError as exc:
        if isinstance(exc, VarimoError):
            raise
        raise VarimoError(str(exc)) from exc
    return trainer, len(training)


def run(args: argparse.Namespace) -> int:
    from varimo.cluster import open_pool

    if args.each:
        from varimo.many import train_each

        return train_each(args, train_one)
    out = Path(args.output)
    check_model_path(out)
    with open_pool(args.scheduler, args.workers) as pool:
        train_one(args, args.takes, out, pool)
    return 0


def check_model_path(out: Path) -> None:
    """Refuse a model output path before any work: not .npz, a folder, no parent folder, or
    not writable."""
    from varimo.runtime.errors import VarimoError

    if out.suffix.lower() != ".npz":
        raise VarimoError(f"-o {out}: a model file ends in .npz")
    if out.exists() and out.is_dir():
        raise VarimoError(f"-o {out} is a folder; name the model file (for example walk.npz)")
    if not out.parent.exists():
        raise VarimoError(f"-o {out}: the folder {out.parent} does not exist")
    check_writable(out)


def train_one(args: argparse.Namespace, takes: list[Path], out: Path, pool) -> dict:
    """Train one model from ``takes`` on ``pool`` and write it to ``out``, printing the
    reports; returns a line of ``--each``'s summary (takes, units, fits, megabytes)."""
    from varimo.trainer.trainer import summary_table

    with warnings.catch_warnings(record=True) as caught:  # shown as one line each below
        warnings.simplefilter("always")
        trainer, n_train = _load_and_train(args, takes, pool)
    model, header, rows = trainer.model_, trainer.header_, trainer.summary_
    for w in _unique(caught):
        print(f"varimo train: warning: {w}", file=sys.stderr)
    prov = header.get("provenance", {})
    print("levelling (floor plane of the foot contacts moved to y = 0):")
    print("\n".join(f"  {line}" for line in prov.get("levelling", [])))
    dyn = header.get("dynamics", {})
    if dyn.get("kind") == "phase":
        phases = dyn.get("takes", [])
        print(f"phase ({dyn.get('phase')}): " + ", ".join(
            f"{t['name']} {t['cycles']:.2f} {'cycles' if dyn.get('phase') == 'cyclic' else 'x'}"
            for t in phases))
        print("summary (one SLFM per unit: the residual about the mean action at its phase; "
              "case 0; M 'exact' = full GP):")
    else:
        print("summary (one SLFM per unit and case of equation (2); M 'exact' = full GP):")
    print(summary_table(rows))
    held = header.get("held_dofs", [])
    from .info import group_dofs

    print(f"held DOFs ({len(held)}, at their training mean): {group_dofs(held)}")
    trainer.save(out)
    seconds = sum(r.seconds for r in rows)
    n_takes = len(prov.get("takes", [])) or n_train
    mb = out.stat().st_size / 1e6
    print(f"wrote {out} ({mb:.2f} MB; {model.n_joints} joints, "
          f"{len(model.units)} units, {len(rows)} fits in {seconds:.1f} s, {model.fps:g} fps, "
          f"{n_takes} take(s))")
    return {"takes": n_takes, "units": len(model.units), "fits": len(rows),
            "fit_s": seconds, "mb": mb, "fps": model.fps}
