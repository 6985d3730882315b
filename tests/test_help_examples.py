"""Every ``Examples`` line of every subcommand's ``--help`` runs (issue 16), in order, in a
folder that holds what they name: the CMU 07 takes (``07_01.bvh``, ``07_01.amc`` with
``07-walk.asf`` beside it, ``takes/``, ``walks/*.amc`` and ``subject.asf``), ``odd.bvh`` with a
partition mapping ``map.json``, and ``../shared/mocap``. As in ``tests/test_readme.py`` (both
take the folder and the command rewriting from ``tests/walk.py``), ``varimo train`` gets tiny
fits appended.
``varimo evaluate``'s examples run in their own folder (``takes/07``, ``takes/09``: five CMU
walks and five runs) with ``EVAL_FAST`` appended, because as written each trains four methods
for minutes; ``tests/cli/test_evaluate.py`` checks what the command reports."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests import walk
from tests.conftest import mocap_path

ORDER = ("train", "sample", "bake", "export", "info", "preview")
# the last flag wins, so these shrink an example's own --variants/--seconds too
EVAL_FAST = ["--inducing", "4", "--stride", "32", "--max-iter", "3", "--variants", "3",
             "--seconds", "2", "--stability-minutes", "0", "--lau-stride", "8"]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return walk.make_folder(tmp_path_factory)


def examples(command: str) -> list[str]:
    """The example lines of ``varimo COMMAND --help`` (backslash continuations joined)."""
    text = subprocess.run([sys.executable, "-m", "varimo", command, "--help"], check=True,
                          capture_output=True, text=True).stdout
    body = text.split("Examples:", 1)[1] if "Examples:" in text else ""
    lines, cur = [], ""
    for line in body.splitlines():
        if not line.strip():
            if lines or cur:
                break
            continue
        if not line.startswith("    "):
            break
        cur += line.strip()
        if cur.endswith("\\"):
            cur = cur[:-1] + " "
            continue
        lines.append(cur)
        cur = ""
    return [s for s in lines if s.startswith("varimo ")]


@pytest.mark.slow
def test_every_help_example_runs(folder):
    from varimo.formats import read_bvh

    mocap = mocap_path()
    (folder / "07_01.bvh").unlink(missing_ok=True)
    (folder / "07_01.bvh").symlink_to(mocap / "cmu-daz-bvh" / "07" / "07_01.bvh")
    (folder / "odd.bvh").unlink(missing_ok=True)
    (folder / "odd.bvh").symlink_to(mocap / "cmu-daz-bvh" / "07" / "07_02.bvh")
    for name in ("07_01.amc", "07-walk.asf"):
        (folder / name).unlink(missing_ok=True)
        (folder / name).symlink_to(mocap / "cmu-asfamc" / name)
    skel = read_bvh(folder / "odd.bvh").skeleton
    legs_r = ["rButtock", "rThigh", "rShin", "rFoot"]
    legs_l = ["lButtock", "lThigh", "lShin", "lFoot"]
    rest = [n for n in skel.names[1:] if n not in legs_r + legs_l]
    (folder / "map.json").write_text(json.dumps({"torso_head": rest, "right_leg": legs_r,
                                                 "left_leg": legs_l}))
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1",
           "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "egl")}
    ran = 0
    for command in ORDER:
        lines = examples(command)
        assert lines, f"varimo {command} --help shows no examples"
        for line in lines:
            cmd = walk.command(line)
            r = subprocess.run(["bash", "-c", cmd], cwd=folder, capture_output=True, text=True,
                               env=env, timeout=600)
            assert r.returncode == 0, f"varimo {command} --help: {line}\n{r.stderr[-3000:]}"
            ran += 1
    assert ran >= 20  # every command's examples, not a parser that found none


@pytest.mark.slow
def test_evaluate_help_examples_run(tmp_path):
    mocap = mocap_path()
    for subject in ("07", "09"):
        (tmp_path / "takes" / subject).mkdir(parents=True)
        for bvh in sorted((mocap / "cmu-daz-bvh" / subject).glob("*.bvh"))[:5]:
            (tmp_path / "takes" / subject / bvh.name).symlink_to(bvh)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1",
           "PYOPENGL_PLATFORM": os.environ.get("PYOPENGL_PLATFORM", "egl")}
    lines = examples("evaluate")
    assert len(lines) >= 2, "varimo evaluate --help shows fewer examples than it did"
    for line in lines:
        cmd = walk.command(line) + " " + " ".join(EVAL_FAST)
        r = subprocess.run(["bash", "-c", cmd], cwd=tmp_path, capture_output=True, text=True,
                           env=env, timeout=900)
        assert r.returncode == 0, f"varimo evaluate --help: {line}\n{r.stderr[-3000:]}"
        out = tmp_path / line.split(" -o ")[1].split()[0]
        metrics = json.loads((out / "metrics.json").read_text())
        assert "mocap" in metrics and len(metrics) >= 2, sorted(metrics)


@pytest.mark.parametrize("command", ["demo"])
def test_commands_without_examples(command):
    # the demo is the README's first command, walked by tests/test_readme.py
    assert examples(command) == []
