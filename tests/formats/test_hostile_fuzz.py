"""Property tests (issue 17): a small valid BVH, ASF or AMC file with random byte and line edits
either reads as a Motion whose arrays are all finite or raises a VarimoError (FormatError for a
broken file): never IndexError, ValueError, OverflowError, RecursionError or MemoryError.

Deterministic (``derandomize=True``) so a failure is the same on every run."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.formats.samples import SMALL, TINY_AMC, TINY_ASF
from varimo.formats import parse_asf, read_amc, read_bvh
from varimo.runtime.errors import VarimoError
from varimo.runtime.skeleton import Motion

#: tokens that broke, or could break, a reader: overflowing, denormal, non-ASCII digits, huge
#: counts, structure keywords out of place
HOSTILE = [b"0", b"-1", b"1e-310", b"5e-324", b"1e308", b"-1e308", b"nan", b"inf", b"\xb2",
           b"9" * 5001, b"1" * 12, b"{", b"}", b"JOINT X", b"End Site", b"ROOT R", b"MOTION",
           b"Frames:", b"Frame Time:", b"CHANNELS 99999999", b"OFFSET", b"begin", b"end",
           b":hierarchy", b":bonedata", b"root", b"\x00", b"\xff\xfe", b"", b" ", b"\r"]

SETTINGS = settings(max_examples=200, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def _edits(draw: st.DrawFn, text: str) -> bytes:
    """``text`` with 1 to 6 edits: a line deleted, duplicated or swapped, a token replaced by a
    hostile one, or random bytes inserted, overwritten or deleted."""
    lines = text.encode("latin-1").split(b"\n")
    for _ in range(draw(st.integers(1, 6))):
        kind = draw(st.sampled_from(["del_line", "dup_line", "swap", "token", "insert",
                                     "overwrite", "cut"]))
        i = draw(st.integers(0, len(lines) - 1))
        if kind == "del_line" and len(lines) > 1:
            del lines[i]
        elif kind == "dup_line":
            lines.insert(i, lines[i])
        elif kind == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif kind == "token":
            toks = lines[i].split() or [b""]
            toks[draw(st.integers(0, len(toks) - 1))] = draw(st.sampled_from(HOSTILE))
            lines[i] = b" ".join(toks)
        else:
            line = lines[i]
            at = draw(st.integers(0, len(line)))
            junk = draw(st.binary(min_size=1, max_size=8))
            if kind == "insert":
                lines[i] = line[:at] + junk + line[at:]
            elif kind == "overwrite":
                lines[i] = line[:at] + junk + line[at + len(junk):]
            else:
                lines[i] = line[:at] + line[at + draw(st.integers(1, 8)):]
    return b"\n".join(lines)


def _assert_finite(m: Motion) -> None:
    s = m.skeleton
    for name, arr in (("rotations", m.rotations), ("root_translation", m.root_translation),
                      ("offsets", s.offsets), ("end_site_offsets", s.end_site_offsets)):
        assert np.isfinite(arr).all(), name
    assert np.isfinite(m.fps) and m.fps > 0
    assert m.n_frames >= 1


def _read_or_refuse(read, data: bytes, name: str) -> None:  # noqa: ANN001 - any reader
    """Write ``data`` to a fresh file and read it: a finite Motion or a VarimoError only."""
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / name
        p.write_bytes(data)
        try:
            m = read(p)
        except VarimoError:
            return
    _assert_finite(m)


@SETTINGS
@given(_edits(SMALL))
def test_mutated_bvh_reads_finite_or_raises_format_error(data: bytes) -> None:
    _read_or_refuse(read_bvh, data, "take.bvh")


@SETTINGS
@given(_edits(TINY_AMC))
def test_mutated_amc_reads_finite_or_raises_format_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        asf = parse_asf(_written(Path(d) / "tiny.asf", TINY_ASF.encode()))
    _read_or_refuse(lambda p: read_amc(p, asf), data, "tiny_01.amc")


@SETTINGS
@given(_edits(TINY_ASF))
def test_mutated_asf_reads_finite_or_raises_format_error(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        amc = _written(Path(d) / "tiny_01.amc", TINY_AMC.encode())
        _read_or_refuse(lambda p: read_amc(amc, parse_asf(p)), data, "tiny.asf")


def _written(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path
