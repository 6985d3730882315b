"""Argument parsing shared by several ``varimo`` subcommands."""

from __future__ import annotations

from collections.abc import Sequence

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
