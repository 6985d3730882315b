"""Helpers shared by the command-line tests and the README walk (not a test module: importing a
test module runs its tests' imports and, under pytest, can collect its tests twice)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path


def varimo(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m varimo ARGS`` (the installed entry point's code path)."""
    return subprocess.run([sys.executable, "-m", "varimo", *map(str, args)], capture_output=True,
                          text=True, timeout=120, cwd=cwd)


def assert_clear_error(r: subprocess.CompletedProcess, *must: str) -> str:
    """Exit 2, no traceback, exactly one stderr line that names what ``must`` lists."""
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    lines = [s for s in r.stderr.splitlines() if s.strip()]
    assert len(lines) == 1, r.stderr
    for m in must:
        assert m in lines[0], (m, lines[0])
    return lines[0]


def levelling_lines(stdout: str) -> dict[str, str]:
    """The levelling lines of ``varimo train``'s report, by take name."""
    block = re.split(r"\n(?:phase|summary)", stdout.split("levelling", 1)[1], maxsplit=1)[0]
    block = block.splitlines()[1:]
    return {line.split(":", 1)[0].strip(): line for line in block if line.strip()}


def check_levelled(prov: dict, stdout: str, fallback: tuple[str, ...] = ()) -> None:
    """Every training take has a levelling line; only ``fallback`` takes fell back."""
    lines = levelling_lines(stdout)
    assert sorted(lines) == sorted(prov["takes"])
    for name, line in lines.items():
        if name in fallback:
            assert "no floor fitted" in line and "lowest 5 %" in line, line
        else:
            assert "floor tilt" in line and "contact points" in line, line
