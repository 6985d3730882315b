"""The README walked as a new user walks it (issue 16): every code block, in order, in one
working folder beside the shared takes, must run and exit 0.

The folder holds what the README's commands name: ``../shared/mocap`` (the shared takes),
``samples/`` (the bundled model), ``walks/*.amc`` and ``subject.asf`` (CMU 07 ASF/AMC takes),
``walk.bvh`` and ``takes/`` (CMU 07 BVH takes). ``varimo`` runs as ``python -m varimo`` of this
interpreter. Two deviations, each for the 20-minute CI budget, are the only ones:

- ``varimo train`` gets tiny fits appended (``tests.walk.FAST``: the last flag wins, so a
  README line's own flags are overridden): fitting as written takes minutes per model and is
  measured by ``benchmarks/bench_natural.py``; what this test checks is that the command, its
  takes and its flags work.
- Blocks that install, run this test suite or run a benchmark (``tests.walk.SKIP``) are not
  run here: CI runs the first two itself, and the benchmarks take many minutes.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.cli.helpers import check_levelled
from tests.walk import command, make_folder

README = Path(__file__).resolve().parents[1] / "README.md"


def blocks(text: str) -> list[tuple[int, str, str]]:
    """(line number, language, body) of every fenced code block of ``text``."""
    out, lang, start, body = [], None, 0, []
    for n, line in enumerate(text.splitlines(), 1):
        if line.startswith("```"):
            if lang is None:
                lang, start, body = line[3:].strip() or "text", n, []
            else:
                out.append((start, lang, "\n".join(body)))
                lang = None
        elif lang is not None:
            body.append(line)
    return out


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return make_folder(tmp_path_factory)


@pytest.mark.slow
def test_every_readme_block_runs_as_written(folder):
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYOPENGL_PLATFORM":
           os.environ.get("PYOPENGL_PLATFORM", "egl")}
    ran, skipped, trained = [], [], {}
    for line_no, lang, body in blocks(README.read_text()):
        if lang == "python":
            script = folder / f"readme_block_{line_no}.py"
            script.write_text(body)
            todo = [(line_no, f"{shlex.quote(sys.executable)} {script.name}")]
        elif lang in ("sh", "bash", "console"):
            todo = []
            for k, line in enumerate(body.splitlines(), 1):
                cmd = command(line)
                if cmd is None:
                    if line.strip():
                        skipped.append(line.strip())
                    continue
                todo.append((line_no + k, cmd))
        else:
            continue
        for at, cmd in todo:
            r = subprocess.run(["bash", "-c", cmd], cwd=folder, capture_output=True, text=True,
                               env=env, timeout=600)
            assert r.returncode == 0, (f"README.md:{at}: {cmd}\n{r.stdout[-2000:]}\n"
                                       f"{r.stderr[-3000:]}")
            ran.append(cmd)
            out = re.search(r" -m varimo train .* -o (\S+\.npz)", cmd)
            if out and out.group(1) not in trained:  # the first command writing that name
                from varimo.runtime.model import load

                prov = load(folder / out.group(1)).header["provenance"]
                trained[out.group(1)] = (r.stdout, r.stderr, prov)
    # the walk reached the commands users run (a parser that found nothing could not fail)
    assert sum(" -m varimo train " in c for c in ran) >= 5
    assert any(" -m varimo sample " in c for c in ran) and any(" -m varimo bake " in c
                                                               for c in ran)
    assert len(skipped) <= 6, skipped
    _check_trained(trained)


def _check_trained(trained: dict[str, tuple[str, str, dict]]) -> None:
    """What the README's train commands promise (issue 16): every motion type of the shared
    takes trains with its documented command, each training take gets a levelling line (a
    take whose feet never rest is levelled from its lowest points and says so), and the take
    flagged as another action is left out by default, named with why and how to keep it."""
    left = {"walk.npz": ["07_12"], "run.npz": ["09_10"], "jump.npz": [], "walk131.npz": [],
            "hop.npz": [], "squat.npz": []}
    for name, want in left.items():
        assert name in trained, (name, sorted(trained))
        out, _, prov = trained[name]
        assert prov["left_out"] == want, (name, prov["left_out"])
        check_levelled(prov, out)
    warning = next(s for s in trained["walk.npz"][1].splitlines() if "left out" in s)
    assert "07_12 (root ground speed 3.07 m/s" in warning and "foot lift 0.70 m" in warning
    assert "--keep-odd" in warning
