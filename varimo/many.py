"""Many actions at once: ``varimo train DIR... --each -o MODELS/``, one model per folder.

A studio trains dozens of actions (walks, runs, idles, per character), each from a folder of
takes. Every folder becomes ``MODELS/<folder name>.npz``, trained on one shared pool
(``varimo.cluster``; on a cluster each action is a task). A folder that
fails (no takes, unreadable takes, a fit that fails) is reported with its reason and the others
go on; at the end a summary table lists every action, and the command fails (exit 1) if any
did.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time
from collections.abc import Callable
from pathlib import Path

from varimo.progress import progress
from varimo.runtime.errors import VarimoError

__all__ = ["model_paths", "summary", "train_action", "train_each"]


def model_paths(folders: list[Path], out: Path) -> list[Path]:
    """The model file of each folder of takes: ``out / <folder name>.npz``. Refuses what is
    not a folder and two folders of the same name (their models would overwrite each other)."""
    bad = [str(f) for f in folders if not Path(f).is_dir()]
    if bad:
        raise VarimoError(f"--each trains one model per folder of takes; not a folder: "
                          f"{', '.join(bad)}")
    names = [Path(f).resolve().name for f in folders]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise VarimoError(f"--each names each model after its folder; several folders are "
                          f"called {', '.join(twice)}: give folders with distinct names")
    return [out / f"{n}.npz" for n in names]


def summary(lines: list[dict]) -> str:
    """The table of ``train_each``'s results (one dict per action)."""
    head = f"{'action':<24} {'takes':>5} {'units':>5} {'fits':>5} {'fit s':>7} {'wall s':>7} " \
           f"{'MB':>5}  result"
    rows = [head]
    for r in lines:
        if r.get("error"):
            rows.append(f"{r['action']:<24} {'':>5} {'':>5} {'':>5} {'':>7} "
                        f"{r['wall_s']:>7.1f} {'':>5}  FAILED: {r['error']}")
        else:
            rows.append(f"{r['action']:<24} {r['takes']:>5} {r['units']:>5} {r['fits']:>5} "
                        f"{r['fit_s']:>7.1f} {r['wall_s']:>7.1f} {r['mb']:>5.2f}  {r['model']}")
    return "\n".join(rows)


def train_each(args: argparse.Namespace,
               train_one: Callable[[argparse.Namespace, list[Path], Path, object], dict]) -> int:
    """Train every folder of ``args.takes`` into ``args.output`` (a folder, made if missing)
    with ``train_one(args, [folder], model_path, pool)``; prints the summary; 0 when every
    action trained, else 1.

    In this process the actions train one after another, each printing its report as it goes.
    On a Dask cluster each action is one task (trained whole on a worker, its report printed
    when it finishes), so as many actions train at once as there are workers: the client's own
    work per action (reading, levelling, calibrating) then runs on the workers too, where one
    action at a time with its joints spread over the workers would leave it serial."""
    from varimo.cli_args import check_writable
    from varimo.cluster import open_pool

    out = Path(args.output)
    if out.suffix.lower() == ".npz":
        raise VarimoError(f"-o {out}: with --each, -o names a folder for the models (one "
                          "FOLDER_NAME.npz per folder of takes)")
    if out.exists() and not out.is_dir():
        raise VarimoError(f"-o {out} is a file; with --each, -o names a folder")
    check_writable(out)
    paths = model_paths(list(args.takes), out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(Path(f), p) for f, p in zip(args.takes, paths, strict=True)]
    lines: list[dict] = [{} for _ in jobs]
    with open_pool(args.scheduler, args.workers) as pool:
        if pool.distributed and len(jobs) > 1:
            quiet = argparse.Namespace(**{**vars(args), "progress": False})
            with progress(len(jobs), "training", "action") as done:
                for k, line in pool.map(train_action, jobs, (quiet, train_one),
                                        [f"action {p.stem}" for _, p in jobs]):
                    print(f"== {line['action']}: {jobs[k][0]}\n{line.pop('report')}", end="")
                    _report_error(line)
                    lines[k] = line
                    done(1)
                    sys.stdout.flush()
        else:
            for k, job in enumerate(jobs):
                print(f"== {job[1].stem}: {job[0]}")
                lines[k] = _train(args, train_one, job, pool)
                _report_error(lines[k])
                sys.stdout.flush()
    failed = [r["action"] for r in lines if r.get("error")]
    print(f"trained {len(lines) - len(failed)} of {len(lines)} actions into {out}:")
    print(summary(lines))
    return 1 if failed else 0


def _train(args: argparse.Namespace, train_one: Callable, job: tuple[Path, Path], pool
           ) -> dict:
    """One action's summary line; a failure is caught into it, so the others go on."""
    folder, path = job
    t0 = time.perf_counter()
    line: dict = {"action": path.stem, "model": str(path)}
    try:
        line.update(train_one(args, [folder], path, pool))
    except (VarimoError, OSError, ValueError) as exc:
        line["error"] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    line["wall_s"] = time.perf_counter() - t0
    return line


def train_action(shared: tuple[argparse.Namespace, Callable], job: tuple[Path, Path]) -> dict:
    """One action trained whole in this process (a task of ``train_each`` on a worker), its
    printed report returned under ``report``."""
    from varimo.cluster import Pool

    args, train_one = shared
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        line = _train(args, train_one, job, Pool())
    line["report"] = buf.getvalue()
    return line


def _report_error(line: dict) -> None:
    if line.get("error"):
        print(f"varimo train: {line['action']}: {line['error']}", file=sys.stderr)
