"""Issue 17: ``varimo train``, ``sample`` and ``bake`` killed with SIGKILL while an output file
is being written leave the real name holding the complete old file, or nothing when there was
none, and at most a temporary file under ``atomic.TEMP_GLOB``.

The random kill moments of ``test_sigkill.py`` rarely land in the write phase, so here the
child runs with a ``sitecustomize`` shim (``PYTHONPATH``) that slows the project's atomic
writer: ``varimo.runtime.atomic``'s own ``os.replace`` (a proxy of ``os`` seen by that module
alone) first cuts the finished temporary file to half its bytes (the writer is half-way through
its data), then writes the target's name to a ready file and sleeps. The test kills the child
when the ready file appears, so every kill lands mid-write. No production code knows about it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from tests.cli.test_sigkill import _command
from varimo.runtime.atomic import TEMP_GLOB

pytestmark = pytest.mark.slow  # three trainings or samplings to the write, twice each

SHIM = textwrap.dedent('''
    import os, time, types
    from pathlib import Path

    import varimo.runtime.atomic as atomic

    class _Os(types.ModuleType):
        def __getattr__(self, name):
            return getattr(os, name)

    def _replace(src, dst):
        data = Path(src).read_bytes()
        Path(src).write_bytes(data[: len(data) // 2])
        Path(os.environ["VARIMO_WRITE_READY"]).write_text(str(dst))
        time.sleep(600)

    atomic.os = _Os("os")
    atomic.os.replace = _replace
''')
#: hang guard only (a run that never reaches its first write fails the test): seconds
GUARD_S = 300


def _kill_mid_write(kind: str, out: Path, tmp_path: Path) -> Path:
    """Run ``kind`` into ``out`` until its first write is half done, SIGKILL it; returns the
    target it was writing."""
    shim = tmp_path / "shim"
    shim.mkdir(exist_ok=True)
    (shim / "sitecustomize.py").write_text(SHIM)
    ready = tmp_path / f"ready-{kind}-{out.name}"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "VARIMO_WRITE_READY": str(ready),
           "PYTHONPATH": os.pathsep.join([str(shim), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.Popen([sys.executable, "-m", "varimo", *_command(kind, out, 1)], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + GUARD_S
    while not ready.exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    err = p.communicate(timeout=60)[1].decode(errors="replace")
    assert ready.exists(), f"{kind} never reached its write (exit {p.returncode}): {err[-500:]}"
    while not ready.read_text():  # the name is written before the shim sleeps
        time.sleep(0.01)
    return Path(ready.read_text())


def _left(out: Path) -> tuple[set[str], set[str]]:
    """(temporary files, other files) in ``out``."""
    temps = {f.name for f in out.glob(TEMP_GLOB)}
    return temps, {f.name for f in out.iterdir()} - temps


@pytest.mark.parametrize("kind", ["train", "sample", "bake"])
def test_sigkill_mid_write_leaves_old_file_or_none(kind, tmp_path):
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    target = _kill_mid_write(kind, fresh, tmp_path)
    assert target.parent == fresh
    temps, others = _left(fresh)
    assert not target.exists() and others == set(), f"{kind} left {others} under real names"
    assert len(temps) == 1 and next(iter(temps)).startswith(f".{target.name}.tmp-")
    # again over a complete old file of that name: it must survive byte for byte
    old = tmp_path / "old"
    old.mkdir()
    before = b"the complete old file of a previous run\n"
    (old / target.name).write_bytes(before)
    again = _kill_mid_write(kind, old, tmp_path)
    assert again.name == target.name
    temps, others = _left(old)
    assert others == {target.name} and (old / target.name).read_bytes() == before
    assert len(temps) == 1
