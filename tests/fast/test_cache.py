"""``varimo.fast.cache``: the compiled kernels' cache is dropped when any source it was built
from changes, not only the function's own file (Numba's check)."""

from __future__ import annotations

from pathlib import Path

from varimo.fast.cache import STAMP, drop_stale


def _cached(cache: Path) -> list[str]:
    for name in ("kernel.f-1.py311.nbi", "kernel.f-1.py311.1.nbc"):
        (cache / name).write_bytes(b"x")
    return sorted(p.name for p in cache.glob("*.nb?"))


def test_an_edit_to_another_module_drops_the_cache(tmp_path):
    src, cache = tmp_path / "src", tmp_path / "__pycache__"
    src.mkdir()
    cache.mkdir()
    (src / "kernel.py").write_text("def f(): return g()\n")
    (src / "lanes.py").write_text("def g(): return 1\n")
    files = lambda: list(src.glob("*.py"))  # noqa: E731
    _cached(cache)
    assert drop_stale(cache, files())  # no stamp yet: what is there may be anything's
    assert (cache / STAMP).exists() and not list(cache.glob("*.nb?"))
    kept = _cached(cache)
    assert not drop_stale(cache, files())  # the same sources: the cache stays
    assert sorted(p.name for p in cache.glob("*.nb?")) == kept
    (src / "lanes.py").write_text("def g(): return 2\n")  # kernel.py itself unchanged
    assert drop_stale(cache, files())
    assert not list(cache.glob("*.nb?"))
    assert not drop_stale(cache, files())


def test_a_cache_that_cannot_be_written_is_left_alone(tmp_path):
    src = tmp_path / "a.py"
    src.write_text("x = 1\n")
    blocker = tmp_path / "file"
    blocker.write_text("")  # a file where the cache directory would be
    assert drop_stale(blocker / "__pycache__", [src]) is False


def test_the_package_stamps_the_cache_numba_uses(tmp_path):
    # under NUMBA_CACHE_DIR (or the user-wide cache) the kernels are not cached in the tree:
    # the stamp goes where they are, found from the kernels themselves
    import os
    import subprocess
    import sys

    code = ("import varimo.fast as f, varimo.fast.kernel as k; "
            "from varimo.fast.cache import cache_dirs; print(*cache_dirs([k]))")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True).stdout.split()
    assert len(out) == 1 and Path(out[0]).is_relative_to(tmp_path)
    assert (Path(out[0]) / STAMP).exists()
