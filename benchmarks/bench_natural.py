"""Natural motion (issue 11): for each motion type, train on all but two takes, sample 10
variants of 60 s as whole clips (``Model.sample``) and as a planted crowd (``Crowd.record``),
score both and the takes with every figure of ``trainer/evaluate/natural.py`` and print issue
11's targets with PASS/FAIL. Writes ``benchmarks/results/bench_natural[_TAG].json``.

    python benchmarks/bench_natural.py [--sets walk,run,jump,hop,squat] [--set KEY=VALUE ...]
        [--model FILE] [--fps F] [--seconds 60] [--variants 10] [--jobs 2] [--tag TAG]

Time: training and sampling (ten 60-s clips and a ten-agent crowd per set) take most of it; the
output gives each set's seconds per stage and the total.

Sets (``../shared/mocap``, or ``--mocap DIR``; each take list sorted by name, the last two held
out, as ``varimo train --holdout 2`` and ``varimo evaluate`` split):

- walk: CMU 07 without 07_12 (a brisk walk the trainer flags as another action): the nine
  walks and the two slow walks 07_04 and 07_05, as the bundled model; the slow walks stay in
  training because the set's variety is part of what the model should learn. 9 train, 07_10
  and 07_11 held out.
- run: CMU 09 without 09_10, which the trainer flags too (its feet lift 1.16 m against 0.36;
  its root sits 80 cm below the others' and no foot ever slows to a contact, so it cannot be
  levelled: the "only 0 foot-contact points found" of the runs). 8 train, 09_09 and 09_11 held
  out. jump: CMU 13, four jumps and three forward jumps (5 train). hop and squat:
  HDM05 actor bd (``HDM_bd.asf``), 12 takes each (10 train). The trainer's warnings about
  takes unlike the others (``dataset.odd_takes``) are printed as notes. Walks and runs are
  cyclic (gait period,
  speed and the variation-0 swing are judged); the others are one-shot actions.
- The two-sample windows are the issue's 1 s (one every 1/3 s) where every take holds several;
  where the shortest take is under 2 s they are half its length (runs, squats, hops: 0.3-0.6
  s), and the output gives the window count per class (the 1-NN targets are n/a below
  ``targets.MIN_WINDOWS``).

Training: ``Trainer(TrainOptions(...)).fit(takes)`` with the trainer's defaults,
overridden by ``--set KEY=VALUE`` (parsed by each field's annotation, as ``varimo train --set``
does, so options added to the trainer work here unchanged) and ``--fps`` (resample the takes,
then train at that rate). A set whose takes cannot be levelled (CMU 09 runs: "only 0
foot-contact points found") is trained and scored unlevelled (``level=False``), and the output
says so. ``--model FILE`` scores that model instead (one set; its training takes are the ones
its provenance names, the rest of the set is held out).

Sampling, seed 0: ``model.sample(variants + 1, frames, seed=0, variation=[1, ..., 1, 0])``:
the first ``variants`` are the whole clips (each agent's key is its index, so batching the
variation-0 clip in changes none of them) and the last is the mean motion; then ``Crowd(model,
variants, seed=0).record(frames)``, planted feet. Rows: ``takes`` (the training takes' own
figures, what the targets compare with), ``held-out`` (the two held-out takes scored as
variants: the real line of the two-sample tests and of nearest-take DTW), ``clips``, ``crowd``
and ``still`` (variation 0). ``--jobs`` sets are scored at once (default 2, one BLAS thread
each; 1 for a machine that is busy with other work).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

#: per set: folder, file pattern, skeleton, takes left out, kind, classifier limit
SETS = {
    "walk": ("cmu-daz-bvh/07", "*.bvh", None, ("07_12",), "cyclic", 0.8),
    "run": ("cmu-daz-bvh/09", "*.bvh", None, ("09_10",), "cyclic", None),
    "jump": ("cmu-daz-bvh/13", "*.bvh", None, (), "one-shot", None),
    "hop": ("hdm05/hopBothLegs1hops", "HDM_bd_*.amc", "hdm05/HDM_bd.asf", (), "one-shot", None),
    "squat": ("hdm05/squat1Reps", "HDM_bd_*.amc", "hdm05/HDM_bd.asf", (), "one-shot", None),
}
HELD_OUT = 2

#: (key, label, format) of the figures table
FIGURES = (
    ("one_nn_train", "1-NN vs training takes", "{:.3f}"),
    ("one_nn_heldout", "1-NN vs held-out takes", "{:.3f}"),
    ("one_nn_train_n", "1-NN windows per class (training)", "{:.0f}"),
    ("one_nn_heldout_n", "1-NN windows per class (held-out)", "{:.0f}"),
    ("c2st_train", "classifier vs training takes", "{:.3f}"),
    ("amplitude_median", "amplitude ratio, median DOF", "{:.2f}"),
    ("amplitude_q10", "amplitude ratio, 10 % DOF", "{:.2f}"),
    ("amplitude_q90", "amplitude ratio, 90 % DOF", "{:.2f}"),
    ("gait_period_s", "gait period s", "{:.2f}"),
    ("speed_m_s", "ground speed m/s", "{:.2f}"),
    ("thigh_swing_rad", "thigh swing rad", "{:.2f}"),
    ("slower_foot_m_s", "slower foot m/s", "{:.2f}"),
    ("contact_share", "contact share", "{:.2f}"),
    ("skate_cm_s", "skating cm/s", "{:.1f}"),
    ("largest_step_m", "largest joint step m", "{:.3f}"),
    ("steps_over", "variants stepping over takes' largest", "{:.0f}"),
    ("out_of_range_max", "out of pose range, worst", "{:.2%}"),
    ("root_height_worst", "root height off, worst 10-s window", "{:.1%}"),
    ("pairwise_dtw", "pairwise DTW", "{:.3f}"),
    ("nearest_take_dtw", "nearest-take DTW", "{:.3f}"),
)


def load_set(name: str, mocap: Path):
    """The set's takes sorted by name (raw, as read)."""
    from varimo.trainer.takes import load_takes

    folder, pattern, asf, leave_out, *_ = SETS[name]
    files = sorted((mocap / folder).glob(pattern))
    if not files:
        raise FileNotFoundError(f"no {pattern} in {mocap / folder}")
    takes = load_takes(files, asf=None if asf is None else mocap / asf)
    return [m for m in takes if m.name not in leave_out]


def options(sets: list[str], fps: float | None):
    """TrainOptions: the trainer's defaults, ``--set`` items, ``--fps``."""
    from varimo.commands.train import parse_sets
    from varimo.trainer.options import TrainOptions

    kw = parse_sets(sets)
    if fps:
        kw["fps"] = float(fps)
    return TrainOptions(holdout=HELD_OUT, **kw)


def reference(takes, opts, notes: list[str]):
    """The takes levelled (and resampled) as training prepares them, and the level option:
    False, with a note, when a take cannot be levelled."""
    from varimo.runtime.errors import VarimoError
    from varimo.trainer.dataset import prepare

    if opts.level:
        try:
            return prepare(takes, fps=opts.fps).motions, opts
        except VarimoError as exc:
            notes.append(f"levelling failed ({exc}); trained and scored UNLEVELLED "
                         "(TrainOptions(level=False))")
            opts = replace(opts, level=False)
    return prepare(takes, fps=opts.fps, level=False).motions, opts


def run_set(name: str, args: argparse.Namespace) -> dict:
    """Train (or load), sample and score one set; the result as plain JSON data."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from varimo.blas import blas_threads
    from varimo.runtime import Crowd, load
    from varimo.runtime.clips import Variants
    from varimo.trainer.evaluate.natural import NaturalReference
    from varimo.trainer.evaluate.targets import judge
    from varimo.trainer.evaluate.two_sample import one_nn_reference
    from varimo.trainer.trainer import Trainer

    t_start = time.perf_counter()
    kind, c2st_limit = SETS[name][4:]
    notes: list[str] = []
    raw = load_set(name, Path(args.mocap))
    opts = options(args.set, args.fps)
    out: dict = {"kind": kind}
    with blas_threads(1):
        if args.model:
            model = load(args.model)
            prov = model.header.get("provenance", {})
            trained = set(prov.get("takes", []))
            opts = replace(opts, fps=model.fps, level=bool(prov.get("options", {}).get(
                "level", True)))
            ref, opts = reference(raw, opts, notes)
            is_train = [m.name in trained for m in raw]
            if sum(is_train) < 2:
                raise SystemExit(f"{args.model}: its provenance names {len(trained)} takes of "
                                 f"the {name} set; is it a {name} model?")
            out.update(model=str(args.model), train_s=None,
                       model_bytes=Path(args.model).stat().st_size)
        else:
            ref, opts = reference(raw, opts, notes)
            is_train = [k < len(raw) - HELD_OUT for k in range(len(raw))]
            t0 = time.perf_counter()
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                trainer = Trainer(opts).fit([m for m, t in zip(raw, is_train, strict=True)
                                             if t])
                model = trainer.model_
            notes += [f"trainer: {w.message}" for w in caught]
            out["train_s"] = time.perf_counter() - t0
            with tempfile.TemporaryDirectory() as tmp:
                trainer.save(Path(tmp) / "m.npz")
                out["model_bytes"] = (Path(tmp) / "m.npz").stat().st_size
        train_ref = [m for m, t in zip(ref, is_train, strict=True) if t]
        held_ref = [m for m, t in zip(ref, is_train, strict=True) if not t]
        out.update(takes=[m.name for m in train_ref], heldout=[m.name for m in held_ref],
                   level=opts.level, fps=float(model.fps), options=asdict(opts))
        frames = int(round(args.seconds * model.fps))
        n = args.variants
        t0 = time.perf_counter()
        clips = model.sample(n + 1, frames, seed=0, variation=np.r_[np.ones(n), 0.0]).motions()
        t1 = time.perf_counter()
        crowd = Variants(*Crowd(model, n, seed=0).record(frames), model).motions("crowd")
        out.update(clip_sample_s=t1 - t0, crowd_sample_s=time.perf_counter() - t1)
        t0 = time.perf_counter()
        nat = NaturalReference.build(train_ref, held_ref)
        rows = {"takes": nat.score(train_ref, two_sample=False),
                # a model trained on every take of the set has no held-out takes
                "held-out": nat.score(held_ref) if held_ref else {},
                "clips": nat.score(clips[:n]), "crowd": nat.score(crowd),
                "still": nat.score(clips[n:], two_sample=False)}
        out["real_line"] = one_nn_reference(ref, space=nat.space)
        out["score_s"] = time.perf_counter() - t0
    out["rows"] = rows
    out["targets"] = {
        path: [asdict(v) for v in judge(rows[path], rows["takes"], rows["held-out"], kind=kind,
                                        c2st_limit=c2st_limit,
                                        still=rows["still"] if path == "clips" else None)]
        for path in ("clips", "crowd")}
    out["notes"] = notes
    out["total_s"] = time.perf_counter() - t_start
    return out


def _verdict(v: dict | None) -> str:
    if v is None:
        return ""
    if v["value"] == "n/a":
        return "n/a"
    return f"{v['value']} " + ("n/a" if v["passed"] is None else
                               ("PASS" if v["passed"] else "FAIL"))


def _clean(x):
    """JSON-ready: non-finite floats become null."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    return x


def _cell(fmt: str, v) -> str:
    return "n/a" if v is None or not math.isfinite(v) else fmt.format(v)


def report(name: str, r: dict) -> str:
    """The set's two tables: figures per row, targets with PASS/FAIL for clips and crowd."""
    lines = [f"== {name} ({r['kind']}): {len(r['takes'])} training takes "
             f"({', '.join(r['takes'])}), held out {', '.join(r['heldout'])}; "
             f"{'levelled' if r['level'] else 'NOT levelled'}; {r['fps']:g} Hz"]
    if r.get("model"):
        lines.append(f"model {r['model']} ({r['model_bytes'] / 1e6:.2f} MB)")
    else:
        lines.append(f"trained in {r['train_s']:.0f} s, model {r['model_bytes'] / 1e6:.2f} MB "
                     "(issue 11: within 2 MB)")
    lines += [f"NOTE: {x}" for x in r["notes"]]
    lines.append(f"sampling {r['clip_sample_s']:.0f} s clips + {r['crowd_sample_s']:.0f} s "
                 f"crowd, scoring {r['score_s']:.0f} s; 1-NN real against real (interleaved "
                 f"halves of all takes): {_cell('{:.3f}', r['real_line'])}")
    cols = ("takes", "held-out", "clips", "crowd", "still")
    lines.append(f"{'figure':<40}" + "".join(f"{c:>10}" for c in cols))
    for key, label, fmt in FIGURES:
        lines.append(f"{label:<40}" + "".join(f"{_cell(fmt, r['rows'][c].get(key)):>10}"
                                              for c in cols))
    lines.append("(takes: the training takes' own; held-out: the held-out takes scored as "
                 "variants; still: the variation-0 clip)")
    lines.append(f"{'target':<52}{'clips':>30}{'crowd':>30}")
    crowd = {v["target"]: v for v in r["targets"]["crowd"]}
    for v in r["targets"]["clips"]:
        lines.append(f"{v['target']:<52}{_verdict(v):>30}{_verdict(crowd.get(v['target'])):>30}")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default=",".join(SETS),
                    help=f"comma-separated subset of {','.join(SETS)} (default all)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a TrainOptions field (trainer/options.py); repeatable")
    ap.add_argument("--model", type=Path, default=None,
                    help="score this model file (one set) instead of training")
    ap.add_argument("--fps", type=float, default=None, help="resample the takes and train at "
                    "this rate (default: the takes' own, 120 Hz)")
    ap.add_argument("--seconds", type=float, default=60.0, help="variant length (default 60)")
    ap.add_argument("--variants", type=int, default=10, help="variants per path (default 10)")
    ap.add_argument("--jobs", type=int, default=2,
                    help="sets scored at once, one BLAS thread each (default 2: two cores)")
    ap.add_argument("--mocap", default=str(REPO.parent / "shared" / "mocap"))
    ap.add_argument("--tag", default="", help="results file suffix: bench_natural_TAG.json")
    args = ap.parse_args()
    names = [s.strip() for s in args.sets.split(",") if s.strip()]
    unknown = [s for s in names if s not in SETS]
    if unknown or not names:
        ap.error(f"--sets: unknown {unknown}; choose from {','.join(SETS)}")
    if args.model and len(names) != 1:
        ap.error("--model scores one set: pass --sets NAME")
    if args.variants < 2 or not args.seconds > 0 or args.jobs < 1:
        ap.error("--variants must be at least 2, --seconds positive, --jobs at least 1")
    from varimo.runtime.errors import VarimoError

    try:
        options(args.set, args.fps)  # a bad --set fails here, before any set runs
    except VarimoError as exc:
        ap.error(str(exc))
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    t0 = time.perf_counter()
    results: dict[str, dict] = {}
    if args.jobs > 1 and len(names) > 1:
        with ProcessPoolExecutor(max_workers=min(args.jobs, len(names))) as pool:
            futures = {s: pool.submit(run_set, s, args) for s in names}
            for s in names:
                results[s] = futures[s].result()
                print(report(s, results[s]) + "\n", flush=True)
    else:
        for s in names:
            results[s] = run_set(s, args)
            print(report(s, results[s]) + "\n", flush=True)
    total = time.perf_counter() - t0
    print(f"all sets: {total:.0f} s")
    out = REPO / "benchmarks" / "results" / \
        f"bench_natural{'_' + args.tag if args.tag else ''}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    settings = {"sets": names, "set": args.set, "model": str(args.model) if args.model else None,
                "fps": args.fps, "seconds": args.seconds, "variants": args.variants,
                "jobs": args.jobs, "total_s": total}
    out.write_text(json.dumps(_clean({"settings": settings, "sets": results}), indent=1,
                              allow_nan=False) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
