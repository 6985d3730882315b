"""Reading an untrusted ``.npz`` (a zip of ``.npy`` members) without trusting it (NumPy only).

``numpy.load`` believes the zip directory and each ``.npy`` header: it allocates whatever
shape a header declares before reading a byte of data, decompresses any member however large,
and lets ``zipfile`` raise RuntimeError, NotImplementedError or LZMAError on methods a model
never uses. A game loads models at run time, so this module checks the zip directory first
(member count, names, encryption, compression method, declared sizes against the limits below)
and then each member's ``.npy`` header (magic, version, dtype, shape) against the size the
directory declares, before it allocates or reads any data. Every failure is a one-line
``FormatError`` naming the file and the member. The limits are documented in
``docs/model-format.md`` (section "Limits").
"""

from __future__ import annotations

import ast
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .errors import FormatError

__all__ = ["ALLOWED_DTYPES", "ALLOWED_METHODS", "MAX_MEMBERS", "MAX_MEMBER_BYTES", "MAX_NDIM",
           "MAX_NPY_HEADER", "MAX_TOTAL_BYTES", "check_directory", "read_member"]

#: a model of J joints has at most about 70 members per unit; 10 000 is far above any skeleton
#: a capture produces and keeps the directory walk and name checks instant
MAX_MEMBERS = 10_000
#: the bundled 43-joint model holds 2.4 MB; 512 MB of arrays is beyond any real model and is
#: what a game can be asked to allocate at most
MAX_TOTAL_BYTES = 512 * 2**20
MAX_MEMBER_BYTES = MAX_TOTAL_BYTES
#: the largest array of the format is 3-D (Z, R, B of a predictor)
MAX_NDIM = 3
#: an ``.npy`` header is a short dict literal (NumPy writes under 200 bytes)
MAX_NPY_HEADER = 4096
#: zip methods: stored and deflate (what ``write_model_file`` writes); bzip2 (12), lzma (14),
#: encryption (99) and the rest are refused from the directory, before anything is read
ALLOWED_METHODS = {zipfile.ZIP_STORED: "stored", zipfile.ZIP_DEFLATED: "deflate"}
#: numbers only, never objects, structured or sub-array dtypes (either byte order)
ALLOWED_DTYPES = frozenset(np.dtype(c).newbyteorder(o) for c in "?bBhHiIlLqQfd" for o in "<>")

_NPY_MAGIC = b"\x93NUMPY"
_CHUNK = 1 << 20


def _fail(path: Path, what: str) -> FormatError:
    # NumPy's and zipfile's messages can span lines; the CLI prints one line per error
    return FormatError(path, None, " ".join(str(what).split()))


def check_directory(path: Path, zf: zipfile.ZipFile,
                    name_ok: Callable[[str], bool]) -> dict[str, zipfile.ZipInfo]:
    """The members by array name (without ``.npy``), checked from the zip directory alone:
    their number, names (``name_ok``), uniqueness, encryption, method and declared sizes."""
    infos = zf.infolist()
    if len(infos) > MAX_MEMBERS:
        raise _fail(path, f"the zip has {len(infos)} members; a model file has at most "
                          f"{MAX_MEMBERS}")
    out: dict[str, zipfile.ZipInfo] = {}
    total = 0
    for info in infos:
        name = info.filename
        if not name.endswith(".npy") or not name_ok(name[:-4]):
            raise _fail(path, f"unexpected member {name[:80]!r}: a model file holds only the "
                              ".npy arrays docs/model-format.md lists")
        if name[:-4] in out:
            raise _fail(path, f"member {name!r} appears twice in the zip")
        if info.flag_bits & 0x1:
            raise _fail(path, f"member {name!r} is encrypted; model members are stored or "
                              f"deflated, never encrypted")
        if info.compress_type not in ALLOWED_METHODS:
            allowed = ", ".join(f"{m} ({n})" for m, n in ALLOWED_METHODS.items())
            raise _fail(path, f"member {name!r} uses zip compression method "
                              f"{info.compress_type}; allowed methods are {allowed}")
        if info.file_size > MAX_MEMBER_BYTES:
            raise _fail(path, f"member {name!r} declares {info.file_size} bytes uncompressed; "
                              f"at most {MAX_MEMBER_BYTES} are read")
        total += info.file_size
        out[name[:-4]] = info
    if total > MAX_TOTAL_BYTES:
        raise _fail(path, f"the members declare {total} bytes uncompressed in total; a model "
                          f"file holds at most {MAX_TOTAL_BYTES}")
    return out


def _npy_header(path: Path, name: str, fh) -> tuple[np.dtype, tuple[int, ...], bool, int]:
    """dtype, shape, Fortran order and header length of the member open in ``fh``."""
    magic = fh.read(8)
    if len(magic) != 8 or not magic.startswith(_NPY_MAGIC):
        raise _fail(path, f"member {name!r} is not a .npy array (bad magic)")
    major = magic[6]
    if major not in (1, 2, 3):
        raise _fail(path, f"member {name!r} has .npy version {major}.{magic[7]}; 1 to 3 are read")
    width = 2 if major == 1 else 4
    raw = fh.read(width)
    size = int.from_bytes(raw, "little") if len(raw) == width else -1
    if not 0 < size <= MAX_NPY_HEADER:
        raise _fail(path, f"member {name!r} has a .npy header of {size} bytes; at most "
                          f"{MAX_NPY_HEADER}")
    text = fh.read(size)
    try:
        # a Python literal, as NumPy itself parses it: literal_eval never calls anything
        d = ast.literal_eval(text.decode("latin1" if major < 3 else "utf-8"))
    except (ValueError, SyntaxError, UnicodeDecodeError, MemoryError, RecursionError):
        raise _fail(path, f"member {name!r} has an unreadable .npy header") from None
    if not (isinstance(d, dict) and set(d) == {"descr", "fortran_order", "shape"}
            and isinstance(d["descr"], (str, list)) and isinstance(d["fortran_order"], bool)
            and isinstance(d["shape"], tuple)):
        raise _fail(path, f"member {name!r} has a malformed .npy header")
    descr = str(d["descr"])[:40]
    try:
        dtype = np.dtype(d["descr"])
    except (TypeError, ValueError):
        raise _fail(path, f"member {name!r} has an unknown dtype {descr!r}") from None
    if dtype not in ALLOWED_DTYPES or dtype.hasobject:
        raise _fail(path, f"member {name!r} has dtype {descr!r}; model arrays are "
                          "booleans, integers or floats (never objects)")
    shape = d["shape"]
    if len(shape) > MAX_NDIM or not all(isinstance(s, int) and not isinstance(s, bool)
                                        and 0 <= s for s in shape):
        raise _fail(path, f"member {name!r} has shape {str(shape)[:60]}; expected at most "
                          f"{MAX_NDIM} non-negative dimensions")
    return dtype, shape, d["fortran_order"], 8 + width + size


def read_member(path: Path, zf: zipfile.ZipFile, name: str, info: zipfile.ZipInfo,
                expect: tuple[int | None, ...] | None = None) -> np.ndarray:
    """The member's array, after its ``.npy`` header is checked against the directory's
    uncompressed size (and against ``expect``: its shape, ``None`` for any length) and
    before any of its data is allocated."""
    with zf.open(info) as fh:
        dtype, shape, fortran, head = _npy_header(path, info.filename, fh)
        if expect is not None and (len(expect) != len(shape) or any(
                e is not None and e != s for e, s in zip(expect, shape, strict=True))):
            want = tuple("*" if e is None else e for e in expect)
            raise _fail(path, f"array {name!r} has shape {shape}; expected {want}")
        count = 1
        for s in shape:
            count *= s  # Python ints: a declared 2**40 cannot overflow before the check below
        nbytes = count * dtype.itemsize
        if head + nbytes != info.file_size:
            raise _fail(path, f"member {info.filename!r} declares shape {shape} of {dtype} "
                              f"({nbytes} bytes) but the zip directory says it holds "
                              f"{info.file_size - head} bytes of data")
        out = np.empty(count, dtype=dtype)
        view = out.view(np.uint8)  # the array's own bytes: read straight into them
        done = 0
        while done < nbytes:
            n = fh.readinto(view[done:done + _CHUNK])
            if not n:
                raise _fail(path, f"member {info.filename!r} ends after {done} of {nbytes} "
                                  "bytes of data; was the file truncated?")
            done += n
        if fh.read(1):
            raise _fail(path, f"member {info.filename!r} has data after its array")
    return out.reshape(shape, order="F" if fortran else "C")
