"""What ``tests/test_readme.py`` and ``tests/test_help_examples.py`` share: the folder a new
user's commands run in (beside the shared takes) and how a documented command line becomes the
shell line run there (``varimo`` as ``python -m varimo`` of this interpreter, tiny fits appended
to ``varimo train``, install/test/benchmark lines skipped). A helper module, not a test module,
so importing it collects no tests."""

from __future__ import annotations

import re
import shlex
import sys
from pathlib import Path

from tests.conftest import mocap_path

ROOT = Path(__file__).resolve().parents[1]
FAST = ["--inducing", "4", "--stride", "32", "--max-iter", "3", "--set", "calibrate=0"]
#: command starts of lines not run here, with why
SKIP = {
    "bash .ci/install.sh": "installs the project: what CI itself does first",
    ".venv/bin/python -m pytest": "this test suite",
    "OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/": "a benchmark (minutes)",
    ".venv/bin/python benchmarks/": "a benchmark (minutes)",
}


def strip_comment(line: str) -> str:
    words = shlex.shlex(line, posix=True, punctuation_chars=False)
    words.whitespace_split = True
    words.commenters = "#"
    return " ".join(shlex.quote(w) if not any(c in w for c in "*?") else w for w in words)


def command(line: str) -> str | None:
    """The shell line to run for a README line, or None for a skipped one."""
    line = strip_comment(line)
    if not line or any(line.startswith(s) for s in SKIP):
        return None
    py = shlex.quote(sys.executable)
    line = re.sub(r"^(\.venv/bin/)?varimo ", f"{py} -m varimo ", line)
    line = re.sub(r"^(\S+=\S+ )?\.venv/bin/python ", rf"\g<1>{py} ", line)
    if " -m varimo train " in line:
        line += " " + " ".join(FAST)
    return line


def make_folder(tmp_path_factory) -> Path:
    """A fresh working folder holding what the README's and --help's commands name."""
    mocap = mocap_path()
    top = tmp_path_factory.mktemp("readme")
    (top / "shared").mkdir()
    (top / "shared" / "mocap").symlink_to(mocap)
    work = top / "work"
    work.mkdir()
    (work / "samples").symlink_to(ROOT / "samples")
    (work / "walks").mkdir()
    for amc in sorted((mocap / "cmu-asfamc").glob("07_*.amc")):
        (work / "walks" / amc.name).symlink_to(amc)
    (work / "subject.asf").symlink_to(mocap / "cmu-asfamc" / "07-walk.asf")
    walks = sorted((mocap / "cmu-daz-bvh" / "07").glob("07_*.bvh"))
    (work / "walk.bvh").symlink_to(walks[0])
    (work / "takes").mkdir()
    for bvh in walks[:5]:  # five: the train example holds out two
        (work / "takes" / bvh.name).symlink_to(bvh)
    return work
