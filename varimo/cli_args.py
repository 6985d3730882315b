"""Argument parsing shared by several ``varimo`` subcommands."""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path

from varimo.runtime.errors import VarimoError


def comma_list(text: str, allowed: Sequence[str], flag: str) -> list[str]:
    """``"a, b,a"`` -> ``["a", "b"]``: lower-cased, leading dots dropped, duplicates removed,
    every item in ``allowed`` (else a VarimoError naming ``flag``, the bad items and the
    choices)."""
    items = [t.strip().lower().lstrip(".") for t in str(text).split(",") if t.strip()]
    bad = [t for t in items if t not in allowed]
    if bad or not items:
        raise VarimoError(f"{flag} takes a comma-separated list from {', '.join(allowed)}; "
                          f"got {text!r}")
    return list(dict.fromkeys(items))


def add_take_args(p: argparse.ArgumentParser, amc_fps_flag: str | None = None,
                  amc_fps_note: str = "") -> None:
    """The options that say how to read takes: ``--asf`` (skeleton of .amc takes), ``--unit``
    (BVH length unit) and, when ``amc_fps_flag`` names one (``--fps`` or ``--amc-fps``), the
    frame rate the takes are read at (``amc_fps_note`` is appended to its help)."""
    p.add_argument("--asf", type=Path, default=None,
                   help="skeleton of .amc takes (default: found beside each take)")
    if amc_fps_flag:
        p.add_argument(amc_fps_flag, type=float, default=None,
                       help="frame rate (AMC files state none; default 120 or the HDM05 "
                            "name's)" + amc_fps_note)
    p.add_argument("--unit", default="cm", help="BVH length unit (default cm)")


def command_parser(subparsers, name: str, doc: str | None, help: str
                   ) -> argparse.ArgumentParser:
    """A subcommand's parser: the module docstring ``doc`` (reStructuredText markup dropped) as
    its description, line breaks kept, and ``help`` for ``varimo --help``."""
    return subparsers.add_parser(
        name, help=help, description=(doc or "").replace("``", "").replace("::", ":"),
        formatter_class=argparse.RawDescriptionHelpFormatter)


def check_writable(out: Path, flag: str = "-o") -> None:
    """Refuse an output that cannot be written before any work starts (a read-only or
    forbidden folder would otherwise fail after minutes of training or sampling)."""
    place = Path(out)
    while not place.exists() and place != place.parent:
        place = place.parent
    if place.exists() and not os.access(place, os.W_OK | os.X_OK if place.is_dir() else os.W_OK):
        raise VarimoError(f"{flag} {out}: {place} cannot be written (read-only or no "
                          "permission); choose another output")
