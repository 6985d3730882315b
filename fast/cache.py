"""Numba's on-disk cache of this package, dropped when any of the sources it was built from
changes.

Numba checks a cached function against its own source file only. The compiled kernels call
one another across modules (``planted.py`` runs ``kernel.py``'s, ``frame.py``'s and
``feet.py``'s) and freeze some of the runtime's constants (``FROZEN``), so after an edit to
``lanes.py`` alone ``kernel.py``'s cached bucket step still ran the old products, silently, in
an editable install (a fresh install rewrites every file, and so every file's stamp).
``drop_stale`` keeps a digest of all those sources beside the cache and empties the cache when
it differs; ``cache_dirs`` finds where Numba keeps this package's kernels (in the tree, under
``NUMBA_CACHE_DIR`` or the user-wide cache), read before any kernel is first called.

Not covered: a process that imported the old sources and compiles after the edit files its
code under the new digest (a notebook kept open across an edit of this package).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType

__all__ = ["FROZEN", "STAMP", "cache_dirs", "drop_stale", "source_digest"]

#: the digest's file, in the cache directory
STAMP = "varimo-sources.sha256"
#: the runtime's modules whose constants the kernels read as globals, which Numba freezes
#: (``rng.py``'s from ``random.py``, ``planted.py``'s and ``oneshot.py``'s streams from
#: ``phase_state.py``); the rest reach the kernels as arguments
FROZEN = ("random.py", "phase_state.py")


def cache_dirs(modules: Iterable[ModuleType]) -> set[Path]:
    """The cache directories of the cached Numba functions defined in ``modules`` (Numba picks
    each function's when it is decorated, and reads it at its first call)."""
    dirs = set()
    for mod in modules:
        for obj in vars(mod).values():
            path = getattr(getattr(obj, "_cache", None), "_cache_path", None)
            if isinstance(path, str) and getattr(obj, "__module__", None) == mod.__name__:
                dirs.add(Path(path))
    return dirs


def source_digest(files: Iterable[Path]) -> str:
    """SHA-256 over the names and bytes of ``files`` (in sorted order)."""
    h = hashlib.sha256()
    for f in sorted(Path(p) for p in files):
        h.update(f.name.encode())
        h.update(b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def drop_stale(cache: Path, files: Iterable[Path]) -> bool:
    """Remove Numba's index and code files (``*.nbi``, ``*.nbc``) from ``cache`` when the
    digest of ``files`` is not the one stamped there, and stamp it; returns whether it removed
    any. A cache directory that cannot be written is left alone (Numba then caches elsewhere,
    under a stamp of the files' own times)."""
    digest = source_digest(files)
    stamp = cache / STAMP
    try:
        if stamp.read_text().strip() == digest:
            return False
    except OSError:
        pass
    removed = False
    try:
        cache.mkdir(parents=True, exist_ok=True)
        for f in list(cache.glob("*.nbi")) + list(cache.glob("*.nbc")):
            f.unlink(missing_ok=True)
            removed = True
        tmp = cache / f"{STAMP}.{digest[:8]}.tmp"
        tmp.write_text(digest + "\n")
        tmp.replace(stamp)
    except OSError:
        return removed
    return removed
