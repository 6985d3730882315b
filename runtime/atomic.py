"""Atomic file writes (standard library only): a file is either complete or absent.

A writer killed half-way (SIGKILL, a full disk, an exception) must not leave a truncated file
under the name a user or a later step reads, nor destroy the old complete one. So every file
varimo writes is written to a temporary name beside the target (same folder, so the rename
never crosses file systems) and renamed over it with ``os.replace`` once complete:

    with replacing(path) as tmp:
        write_the_file(tmp)

The temporary name is ``.<name>.tmp-<pid><suffix>``: hidden, tied to the writing process, and
ending in the target's suffix because some writers (USD, imageio) pick the format by it. On an
exception the temporary file is removed; only a process killed outright (SIGKILL, power loss)
can leave one behind, always under that pattern (``TEMP_GLOB``), never under the target name.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

__all__ = ["TEMP_GLOB", "replacing", "temp_path", "write_text"]

#: glob of the temporary files a killed writer may leave (``Path.glob`` in the target's folder)
TEMP_GLOB = ".*.tmp-*"


def temp_path(path: str | Path) -> Path:
    """The temporary name ``replacing`` writes ``path`` under."""
    path = Path(path)
    return path.with_name(f".{path.name}.tmp-{os.getpid()}{path.suffix}")


@contextlib.contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on a clean exit it is flushed to disk and
    renamed to ``path`` (replacing any old file), on an exception removed."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        yield tmp
        if not tmp.exists():
            raise OSError(f"the writer of {path} wrote nothing")
        # on disk before the rename, so a crash after it cannot expose an empty file
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns ``path``."""
    path = Path(path)
    with replacing(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path
