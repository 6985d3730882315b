"""The HIERARCHY block of a BVH file: joints, offsets, channels and End Sites, in file order.

The block is read token by token (a file may put ``{`` or a keyword anywhere on a line), one
method per keyword. Every problem is a :class:`~varimo.runtime.errors.FormatError` naming the
file, the 1-based line and what was expected. A hierarchy of more than
:data:`~varimo.formats.limits.MAX_JOINTS` (1 024) joints or deeper than
:data:`~varimo.formats.limits.MAX_DEPTH` (256, the root is depth 0) is refused at the first
joint past the limit, so a hostile chain costs no more than the limit to read.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from varimo.runtime.errors import FormatError

from .limits import MAX_DEPTH, MAX_JOINTS

__all__ = ["Hierarchy", "parse_hierarchy"]

_CHANNEL_NAMES = {f"{a}{k}".lower(): f"{a}{k}" for a in "XYZ" for k in ("position", "rotation")}


@dataclass
class Hierarchy:
    """The parsed HIERARCHY block: joints in file order (depth first, parents first), with the
    line each joint was declared on, and End Sites by parent joint."""

    names: list[str] = field(default_factory=list)
    parents: list[int] = field(default_factory=list)
    offsets: list[list[float] | None] = field(default_factory=list)
    channels: list[tuple[str, ...]] = field(default_factory=list)
    lines: list[int] = field(default_factory=list)
    es_parents: list[int] = field(default_factory=list)
    es_offsets: list[list[float] | None] = field(default_factory=list)
    #: the line of each joint's and each End Site's OFFSET (0 until it is read), for messages
    offset_lines: list[int] = field(default_factory=list)
    es_offset_lines: list[int] = field(default_factory=list)


def _float(path: Path, line: int, tok: str, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise FormatError(path, line, f"expected a number for {what}, found {tok!r}") from None
    if not np.isfinite(v):
        raise FormatError(path, line, f"{what} is {tok!r}; expected a finite number")
    return v


#: An open block: (kind "joint"/"end", index into names or es_*, line opened).
_Block = tuple[str, int, int]


class _Parser:
    """State of one pass over the HIERARCHY block; each keyword method returns how many tokens
    it consumed."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.h = Hierarchy()
        self.stack: list[_Block] = []
        self.pending: _Block | None = None  # a block waiting for its "{"
        self.seen_header = False
        self.root_done = False

    def token(self, ln: int, text: str, toks: list[str], k: int) -> int | None:
        """Consume the token(s) at ``toks[k]``; None when it is the MOTION keyword."""
        t = toks[k]
        up = t.upper()
        if not self.seen_header:
            if up != "HIERARCHY":
                raise FormatError(self.path, ln, f"expected 'HIERARCHY' to start a BVH file, "
                                  f"found {t!r}")
            self.seen_header = True
            return 1
        if self.pending is not None:
            return self.open_brace(ln, t)
        if up in ("ROOT", "JOINT"):
            return self.joint(ln, toks, k)
        if up == "END":
            return self.end_site(ln, text, toks, k)
        if up == "OFFSET":
            return self.offset(ln, toks, k)
        if up == "CHANNELS":
            return self.channels(ln, toks, k)
        if t == "}":
            return self.close_brace(ln)
        if up == "MOTION":
            self.motion(ln, toks, k)
            return None
        if self.root_done:
            raise FormatError(self.path, ln, f"expected 'MOTION' after the ROOT block, "
                              f"found {t!r}")
        raise FormatError(self.path, ln, f"unknown keyword {t!r}; expected one of JOINT, "
                          "End Site, OFFSET, CHANNELS, '{', '}'")

    def open_brace(self, ln: int, t: str) -> int:
        if t != "{":
            kind, idx, pl = self.pending
            what = (f"JOINT {self.h.names[idx]!r}" if kind == "joint" else "End Site")
            raise FormatError(self.path, ln, f"expected '{{' to open {what} (line {pl}), "
                              f"found {t!r}")
        self.stack.append(self.pending)
        self.pending = None
        return 1

    def joint(self, ln: int, toks: list[str], k: int) -> int:
        t, h, stack = toks[k], self.h, self.stack
        up = t.upper()
        if up == "ROOT" and (self.root_done or stack):
            raise FormatError(self.path, ln, "a second ROOT: files with more than one "
                              "skeleton hierarchy are not supported (split the file)")
        if up == "JOINT" and not (stack and stack[-1][0] == "joint"):
            where = "inside an End Site" if stack else "outside the ROOT block"
            raise FormatError(self.path, ln, f"JOINT {where}; expected '}}' or 'MOTION'")
        rest = toks[k + 1:]
        name_toks = rest[:rest.index("{")] if "{" in rest else rest
        if not name_toks:
            raise FormatError(self.path, ln, f"{t} needs a joint name")
        name = " ".join(name_toks)
        # checked before the joint is stored: the partition and kinematics code walk ancestor
        # chains, which a 10 000-level chain makes quadratic
        if len(h.names) >= MAX_JOINTS:
            raise FormatError(self.path, ln, f"more than {MAX_JOINTS} joints; varimo reads "
                              f"hierarchies of at most {MAX_JOINTS} joints")
        depth = sum(1 for kind, _, _ in stack if kind == "joint")
        if depth > MAX_DEPTH:
            raise FormatError(self.path, ln, f"joint {name!r} is at depth {depth}; varimo reads "
                              f"hierarchies at most {MAX_DEPTH} joints deep")
        if name in h.names:
            raise FormatError(self.path, ln, f"joint name {name!r} is used twice "
                              f"(first at line {h.lines[h.names.index(name)]})")
        h.names.append(name)
        h.parents.append(stack[-1][1] if stack else -1)
        h.offsets.append(None)
        h.offset_lines.append(0)
        h.channels.append(())
        h.lines.append(ln)
        self.pending = ("joint", len(h.names) - 1, ln)
        return 1 + len(name_toks)

    def end_site(self, ln: int, text: str, toks: list[str], k: int) -> int:
        if k + 1 >= len(toks) or toks[k + 1].upper() != "SITE":
            raise FormatError(self.path, ln, f"expected 'End Site', found {text.strip()!r}")
        if not (self.stack and self.stack[-1][0] == "joint"):
            raise FormatError(self.path, ln, "End Site outside a JOINT block")
        self.h.es_parents.append(self.stack[-1][1])
        self.h.es_offsets.append(None)
        self.h.es_offset_lines.append(0)
        self.pending = ("end", len(self.h.es_parents) - 1, ln)
        return 2

    def offset(self, ln: int, toks: list[str], k: int) -> int:
        if not self.stack:
            raise FormatError(self.path, ln, "OFFSET outside a JOINT or End Site block")
        if len(toks) < k + 4:
            raise FormatError(self.path, ln, f"OFFSET needs 3 numbers on its line, found "
                              f"{len(toks) - k - 1}")
        off = [_float(self.path, ln, toks[k + 1 + a], f"OFFSET {'xyz'[a]}") for a in range(3)]
        kind, idx, _ = self.stack[-1]
        store = self.h.offsets if kind == "joint" else self.h.es_offsets
        if store[idx] is not None:
            raise FormatError(self.path, ln, "a second OFFSET in the same block")
        store[idx] = off
        (self.h.offset_lines if kind == "joint" else self.h.es_offset_lines)[idx] = ln
        return 4

    def channels(self, ln: int, toks: list[str], k: int) -> int:
        path = self.path
        if not (self.stack and self.stack[-1][0] == "joint"):
            raise FormatError(path, ln, "CHANNELS outside a JOINT block")
        if k + 1 >= len(toks):
            raise FormatError(path, ln, "CHANNELS needs a count and channel names")
        try:
            n = int(toks[k + 1])
        except ValueError:
            raise FormatError(path, ln, f"expected a channel count after CHANNELS, "
                              f"found {toks[k + 1]!r}") from None
        names = toks[k + 2:k + 2 + n]
        if n < 0 or len(names) != n or len(toks) > k + 2 + n:
            raise FormatError(path, ln, f"CHANNELS says {n} channels but lists "
                              f"{len(toks) - k - 2}")
        canon = []
        for c in names:
            if c.lower() not in _CHANNEL_NAMES:
                raise FormatError(path, ln, f"unknown channel {c!r}; expected "
                                  "Xposition..Zposition or Xrotation..Zrotation")
            canon.append(_CHANNEL_NAMES[c.lower()])
        idx = self.stack[-1][1]
        if self.h.channels[idx]:
            raise FormatError(path, ln, "a second CHANNELS line in the same joint")
        self.h.channels[idx] = tuple(canon)
        return 2 + n

    def close_brace(self, ln: int) -> int:
        if not self.stack:
            raise FormatError(self.path, ln, "unexpected '}': no block is open (an extra "
                              "closing brace?)")
        kind, idx, pl = self.stack.pop()
        if kind == "joint" and self.h.offsets[idx] is None:
            raise FormatError(self.path, ln, f"joint {self.h.names[idx]!r} (line {pl}) has no "
                              "OFFSET")
        if kind == "end" and self.h.es_offsets[idx] is None:
            raise FormatError(self.path, ln, f"End Site (line {pl}) has no OFFSET")
        if not self.stack:
            self.root_done = True
        return 1

    def motion(self, ln: int, toks: list[str], k: int) -> None:
        if self.stack:
            kind, idx, pl = self.stack[-1]
            what = f"joint {self.h.names[idx]!r}" if kind == "joint" else "End Site"
            raise FormatError(self.path, ln, f"MOTION found but {len(self.stack)} block(s) are "
                              f"still open: missing '}}' for {what} opened at line {pl}")
        if not self.root_done:
            raise FormatError(self.path, ln, "MOTION before any ROOT joint")
        if len(toks) > k + 1:
            raise FormatError(self.path, ln, "expected 'MOTION' alone on its line")

    def end_error(self, n_lines: int) -> FormatError:
        """The error for a file that ends before MOTION: what was still missing."""
        if not self.seen_header:
            return FormatError(self.path, 1, "empty file; expected 'HIERARCHY'")
        if self.pending is not None or self.stack:
            return FormatError(self.path, n_lines, "file ends inside the HIERARCHY block "
                               "(missing '}' and the MOTION block)")
        return FormatError(self.path, n_lines, "file ends after the HIERARCHY; expected 'MOTION'")


def parse_hierarchy(path: Path, lines: list[str]) -> tuple[Hierarchy, int]:
    """Parse up to the MOTION keyword; returns the hierarchy and the index of the MOTION line."""
    parser = _Parser(path)
    for i, text in enumerate(lines):
        toks = text.split()
        k = 0
        while k < len(toks):
            used = parser.token(i + 1, text, toks, k)
            if used is None:
                return parser.h, i
            k += used
    raise parser.end_error(len(lines))
