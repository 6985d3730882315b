"""A non-editable ``pip install .`` into a fresh venv gives working imports and a ``varimo``
command (issue 2: "a test in CI proves it").

Offline and fast: the source tree is copied (without .git, virtualenvs and node_modules) to
tmp_path and installed with ``--no-deps --no-build-isolation --no-index`` into a fresh venv. The
venv sees this environment's third-party packages (NumPy, SciPy, ...) through a ``.pth`` line
naming this interpreter's site-packages folders; that adds them to ``sys.path`` without running
their ``.pth`` files, so an editable install of varimo here stays invisible and only the wheel
just built provides ``varimo``. This test never skips: packaging is required to work.
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tests.conftest import REPO

#: subpackages the wheel must contain (each maps a top-level folder; see pyproject.toml)
SUBPACKAGES = ("varimo.runtime", "varimo.formats", "varimo.trainer", "varimo.exporters",
               "varimo.commands", "varimo.trainer.evaluate", "varimo.trainer.baselines",
               "varimo.integrations")
SKIP_DIRS = {".git", ".venv", "node_modules", "__pycache__", ".pytest_cache", ".ruff_cache",
             "build", "dist", "out"}


def _ignore(folder: str, names: list[str]) -> set[str]:
    return {n for n in names if n in SKIP_DIRS or n.startswith(".venv")
            or n.endswith((".egg-info", ".pyc"))}


def _run(cmd: list[str], cwd: Path, env: dict | None = None) -> subprocess.CompletedProcess:
    r = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, cwd=cwd, env=env,
                       timeout=600)
    assert r.returncode == 0, f"{' '.join(map(str, cmd))} failed:\n{r.stdout}\n{r.stderr}"
    return r


def _site_dirs() -> list[str]:
    dirs = [sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    dirs += site.getsitepackages() if hasattr(site, "getsitepackages") else []
    return [d for d in dict.fromkeys(dirs) if Path(d).is_dir()]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> tuple[Path, Path, Path]:
    """(venv python, venv bin folder, the built wheel) of a non-editable install."""
    tmp = tmp_path_factory.mktemp("packaging")
    src = tmp / "src"
    shutil.copytree(REPO, src, ignore=_ignore)
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", venv], cwd=tmp)
    bindir = venv / ("Scripts" if os.name == "nt" else "bin")
    py = bindir / "python"
    purelib = _run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                   cwd=tmp).stdout.strip()
    Path(purelib, "_varimo_test_deps.pth").write_text("\n".join(_site_dirs()) + "\n")
    wheels = tmp / "wheels"
    # What `pip install .` does, in two steps: build the wheel of the source tree (with this
    # environment's setuptools, so no download: the dev extra brings setuptools >= 70.1, which
    # builds wheels by itself), then install it, non-editable, into the fresh venv.
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                        "--no-index", "--disable-pip-version-check", "-q", "-w", str(wheels), "."],
                       capture_output=True, text=True, cwd=src, timeout=600)
    assert r.returncode == 0, ("building the wheel failed (offline builds need setuptools >= 70.1"
                               f", from pip install '.[dev]'):\n{r.stdout}\n{r.stderr}")
    wheel = next(wheels.glob("varimo-*.whl"))
    _run([py, "-m", "pip", "install", "--no-deps", "--no-index", "--disable-pip-version-check",
          "-q", wheel], cwd=tmp)
    return py, bindir, wheel


def test_wheel_contains_every_subpackage(installed):
    _, _, wheel = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for pkg in ("varimo", *SUBPACKAGES):
        init = pkg.replace(".", "/") + "/__init__.py"
        assert init in names, f"{init} missing from {wheel.name}"
    assert "varimo/runtime/model.py" in names and "varimo/commands/info.py" in names
    assert not any(n.startswith(("tests/", "runtime/", "formats/", "trainer/")) for n in names), \
        "source folders must be installed under varimo/, not at the top level"
    entry = next(n for n in names if n.endswith(".dist-info/entry_points.txt"))
    assert "varimo = varimo.cli:main" in zipfile.ZipFile(wheel).read(entry).decode()


def test_installed_imports_come_from_the_wheel(installed, tmp_path):
    py, _, _ = installed
    code = ("import importlib, varimo\n"
            f"mods = {('varimo', *SUBPACKAGES)!r}\n"
            "for m in mods:\n"
            "    print(m, importlib.import_module(m).__file__)\n"
            "import varimo.trainer.trainer, varimo.runtime.model, varimo.formats.bvh_write\n")
    # run outside the source tree, so only the installed copy can answer
    out = _run([py, "-c", code], cwd=tmp_path).stdout.splitlines()
    venv = py.parent.parent.resolve()
    assert len(out) == 1 + len(SUBPACKAGES)
    for line in out:
        mod, path = line.split(" ", 1)
        assert Path(path).resolve().is_relative_to(venv), f"{mod} imported from {path}"


def test_console_script_runs_help(installed, tmp_path):
    _, bindir, _ = installed
    exe = bindir / "varimo"
    assert exe.is_file()
    r = _run([exe, "--help"], cwd=tmp_path)
    for cmd in ("demo", "export", "info", "preview", "sample", "train"):
        assert cmd in r.stdout
    r = _run([exe, "--version"], cwd=tmp_path)
    assert r.stdout.startswith("varimo ")
