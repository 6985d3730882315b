"""Parsing a model file's ``header.json`` with limits (NumPy only).

``json.loads`` recurses once per nesting level (a header nested 1 000 deep raises
RecursionError), reads ``NaN``, ``Infinity`` and ``1e400`` as non-finite floats and turns a
digit string of any length into an int. A header is untrusted input, so its size is bounded
before it is read (``MAX_HEADER_BYTES``, checked against the zip directory by the caller), its
nesting depth is measured before it is parsed (``MAX_HEADER_DEPTH``, a vectorised bracket count
outside strings) and the parser refuses non-finite numbers, long integers and repeated keys.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np

from .errors import FormatError

__all__ = ["MAX_HEADER_BYTES", "MAX_HEADER_DEPTH", "MAX_INT_DIGITS", "parse_header"]

#: the bundled 43-joint model's header is 15 kB; provenance grows by a line or two per take
MAX_HEADER_BYTES = 4 * 2**20
#: the format nests 4 levels (dynamics.clock, provenance.options); 32 leaves room for
#: informational fields and keeps the parser far from Python's recursion limit
MAX_HEADER_DEPTH = 32
#: integers in a header are counts, indices and seeds
MAX_INT_DIGITS = 20

_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_NOT_BRACKET = re.compile(rb"[^\[\]{}]")


class _Refused(ValueError):
    """A value the header may not hold (raised inside the parser's hooks)."""


def _depth(raw: bytes) -> int:
    """Deepest bracket nesting of the JSON text ``raw`` (brackets inside strings ignored)."""
    brackets = _NOT_BRACKET.sub(b"", _STRING.sub(b'""', raw))
    if not brackets:
        return 0
    b = np.frombuffer(brackets, dtype=np.uint8)
    step = np.where((b == ord("[")) | (b == ord("{")), 1, -1)
    return int(np.cumsum(step).max())


def _float(text: str) -> float:
    v = float(text)
    if not np.isfinite(v):
        raise _Refused(f"the number {text[:30]} is out of range (not a finite float)")
    return v


def _int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise _Refused(f"an integer of {len(text)} digits (at most {MAX_INT_DIGITS})")
    return int(text)


def _constant(text: str) -> float:
    raise _Refused(f"{text} is not JSON (numbers must be finite)")


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        dup = next(k for k, _ in pairs if k in seen or seen.add(k))
        raise _Refused(f"the key {dup[:40]!r} appears twice in one object")
    return out


def parse_header(path: Path, name: str, raw: bytes) -> Any:
    """The header's JSON value; a one-line FormatError when it breaks a limit or is not JSON."""
    if len(raw) > MAX_HEADER_BYTES:
        raise FormatError(path, None, f"{name} has {len(raw)} bytes; at most "
                                      f"{MAX_HEADER_BYTES}")
    depth = _depth(raw)
    if depth > MAX_HEADER_DEPTH:
        raise FormatError(path, None, f"{name} nests {depth} levels deep; at most "
                                      f"{MAX_HEADER_DEPTH}")
    try:
        return json.loads(raw.decode("utf-8"), parse_float=_float, parse_int=_int,
                          parse_constant=_constant, object_pairs_hook=_pairs)
    except _Refused as exc:
        raise FormatError(path, None, f"{name}: {exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError, ValueError) as exc:
        line = getattr(exc, "lineno", None)
        msg = " ".join(str(exc).split())[:200]
        raise FormatError(path, None, f"{name} is not valid JSON"
                                      f"{f' (line {line} of the header)' if line else ''}: "
                                      f"{msg}") from None
