"""Issue 17: ``varimo train``, ``sample`` and ``bake`` killed with SIGKILL at any moment leave
every output name holding the complete old file, the complete new one, or nothing, never a
truncated file (``runtime/atomic.py``).

For each command: a full run with one seed makes the old outputs (checked to load or parse), a
full run with another seed the new ones (the runs are deterministic, so the new bytes are
known). Then, for each moment of ``MOMENTS`` (seconds after the start; then fractions of the
new run's length, so some kills land in the writing at the end on any machine), a copy of the
old outputs is overwritten by the new command, killed at that moment. A killed writer may leave
its temporary file, but only under ``atomic.TEMP_GLOB`` (``.<name>.tmp-<pid><suffix>``).
Nothing is timed: the moments only choose where the kill lands.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import mocap_path
from varimo.library import JOURNAL
from varimo.runtime.atomic import TEMP_GLOB

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "cmu07_walk.npz"
#: kill moments: seconds after the start, then fractions of the full new run's wall time
MOMENTS = (0.5, 1.5, 3.0)
FRACTIONS = (0.85, 0.95)

pytestmark = pytest.mark.slow  # about a minute: two full runs and five kills per command


def _command(kind: str, out: Path, seed: int) -> list[str]:
    if kind == "train":
        walks = [mocap_path("cmu-daz-bvh", "07", t) for t in ("07_01.bvh", "07_02.bvh")]
        return ["train", *map(str, walks), "-o", str(out / "model.npz"), "--inducing", "4",
                "--stride", "32", "--max-iter", "3", "--set", "calibrate=0", "--seed", str(seed)]
    if kind == "sample":
        return ["sample", str(SAMPLE), "-n", "3", "--seconds", "2", "-o", str(out),
                "--seed", str(seed)]
    return ["bake", str(SAMPLE), "--agents", "3", "--seconds", "2", "-o", str(out),
            "--format", "bvh,usda,glb", "--seed", str(seed)]


def _start(args: list[str]) -> subprocess.Popen:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "varimo", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _full_run(kind: str, out: Path, seed: int) -> tuple[dict[str, bytes], float]:
    out.mkdir(parents=True)
    start = time.monotonic()
    p = _start(_command(kind, out, seed))
    assert p.wait(timeout=300) == 0  # hang guard only
    files = {f.name: f.read_bytes() for f in out.iterdir()}
    return files, time.monotonic() - start


def _check_loads(folder: Path) -> None:
    """The old outputs are real files of their formats."""
    from varimo.formats.bvh_read import read_bvh
    from varimo.runtime.model import load

    for f in folder.iterdir():
        if f.suffix == ".npz":
            load(f)
        elif f.suffix == ".bvh":
            assert read_bvh(f).n_frames > 0


@pytest.mark.parametrize("kind", ["train", "sample", "bake"])
def test_sigkill_leaves_old_or_new_never_truncated(kind, tmp_path):
    old, _ = _full_run(kind, tmp_path / "old", 0)
    _check_loads(tmp_path / "old")
    new, seconds = _full_run(kind, tmp_path / "new", 1)
    assert set(new) == set(old) and any(new[n] != old[n] for n in new)
    results = []
    for k, moment in enumerate(MOMENTS + tuple(f * seconds for f in FRACTIONS)):
        work = tmp_path / f"kill{k}"
        shutil.copytree(tmp_path / "old", work)
        p = _start(_command(kind, work, 1))
        try:
            p.wait(timeout=moment)
        except subprocess.TimeoutExpired:
            p.send_signal(signal.SIGKILL)
        p.wait(timeout=60)
        temps = {f.name for f in work.glob(TEMP_GLOB)}
        for f in work.iterdir():
            if f.name in temps:
                continue
            if kind == "bake" and f.name == JOURNAL:  # an unfinished bake's record, to resume
                continue
            assert f.name in old, f"{kind} left {f.name} (not a temporary name)"
            data = f.read_bytes()
            assert data in (old[f.name], new[f.name]), f"{f.name} truncated after {moment:.2f} s"
        missing = set(old) - {f.name for f in work.iterdir()}
        assert not missing, f"{kind} removed {sorted(missing)}"  # old files are replaced only
        replaced = sum(work.joinpath(n).read_bytes() == new[n] != old[n] for n in new)
        results.append((round(moment, 2), p.returncode, replaced, len(temps)))
    print(kind, "moment s, exit, files replaced, temp files left:", results)
