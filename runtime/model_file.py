"""The model file: a versioned, immutable, pickle-free ``.npz`` (NumPy only).

A model file is a zip of ``.npy`` arrays (what ``numpy.load`` reads with ``allow_pickle=False``)
plus one array ``header.json``: UTF-8 JSON bytes describing everything else (format name and
version, skeleton, partitions, feature specification, fps, the first-frame distribution,
per-unit predictors with their array names, training provenance and summary). The full format
is documented in ``docs/model-format.md``.

A model file is untrusted input: ``read_model_file`` checks the zip directory and every
member's ``.npy`` header before it reads or allocates anything (``npz_reader.py``), parses the
header within limits (``header_json.py``), accepts only the members the header accounts for
(``model_members.py``), and raises ``FormatError`` naming the file and what was expected;
``HeaderReader`` gives typed, range-checked access to fields and arrays for ``model.py``. The
limits are in docs/model-format.md ("Limits"). Writing is deterministic (fixed zip
timestamps, sorted members), so the same model gives the same bytes.
"""

from __future__ import annotations

import io
import json
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import replacing
from .errors import FormatError
from .header_json import MAX_HEADER_BYTES, parse_header
from .model_members import HEADER, expected, expected_shape, plausible
from .npz_reader import check_directory, read_member

__all__ = ["COV_TOL", "FORMAT_NAME", "FORMAT_VERSION", "HEADER", "HeaderReader", "MAX_ABS_VALUE",
           "READ_VERSIONS", "check_values", "read_model_file", "write_model_file"]

FORMAT_NAME = "varimo.model"
FORMAT_VERSION = 5
#: versions this runtime reads: 1 (the paper's model only, before the phase model), 2, 3
#: (the optional ``config/reference``), 4 (the optional ``u{j}/guard_step``) and 5 (the
#: optional ``u{j}/profile`` and ``feet/floor``)
READ_VERSIONS = (1, 2, 3, 4, 5)
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
#: bound of every stored float: the largest in the bundled model is 1e4 (a length scale of an
#: unused input); 1e12 leaves room for ill-conditioned fits while a product of a few such
#: values stays far from float64 overflow
MAX_ABS_VALUE = 1e12
#: relative tolerance of a stored covariance: the trainer's ``np.cov`` is singular when it has
#: more entries than frames, and float64 rounding then leaves eigenvalues down to about
#: -K eps (1e-14 for K of a few hundred) times the largest, and a transpose mismatch of that
#: order; 1e-9 is far above that and far below a negative part a draw would visibly lose
COV_TOL = 1e-9


def write_model_file(path: str | Path, header: Mapping[str, Any],
                     arrays: Mapping[str, np.ndarray]) -> None:
    """Write ``header`` (JSON-able) and ``arrays`` (numeric, no objects) to ``path``."""
    head = dict(header)
    head.setdefault("format", FORMAT_NAME)
    head.setdefault("version", FORMAT_VERSION)
    data = json.dumps(head, sort_keys=True, indent=1, allow_nan=False).encode("utf-8")
    members = {HEADER: np.frombuffer(data, dtype=np.uint8)}
    for name, a in arrays.items():
        a = np.asarray(a, order="C")
        if a.dtype.kind not in "biuf":
            raise TypeError(f"model array {name!r} has dtype {a.dtype}; only numbers are stored")
        members[name] = a
    # complete or absent (atomic.py): a killed training must not leave half a model file
    with replacing(path) as tmp, zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED
                                                 ) as zf:
        for name in sorted(members):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, members[name], allow_pickle=False)
            info = zipfile.ZipInfo(name + ".npy", date_time=_ZIP_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


def _what_it_looks_like(magic: bytes) -> str:
    head = magic.lstrip().upper()
    if head.startswith(b"HIERARCHY"):
        return "it is a BVH take"
    if head.startswith((b"#", b":")) or head.startswith(b"VERSION"):
        return "it looks like an ASF/AMC take or another text file"
    if magic.startswith(b"glTF"):
        return "it is a glTF binary"
    if magic.startswith(b"\x93NUMPY"):
        return "it is a single .npy array, not an .npz archive"
    if not magic:
        return "the file is empty"
    return "it is not a zip archive"


def read_model_file(path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and check a model file's container; returns (header, arrays).

    Checks the zip directory (``npz_reader.check_directory``: member count, names, methods,
    sizes), then the header (size, nesting, JSON, format name and version), then that every
    member belongs to the header's units, and reads each array after its ``.npy`` header is
    checked. Field-level checks of the header and array shapes are done by
    ``varimo.runtime.model`` when it builds the model.
    """
    path = Path(path)
    if not path.is_file():
        raise FormatError(path, None, "no such model file")
    with open(path, "rb") as fh:
        magic = fh.read(16)
    if not magic.startswith(b"PK"):
        # NumPy would read anything else as a pickle and advise allow_pickle: wrong advice
        # for a pickle-free format, so say what the file is instead
        kind = _what_it_looks_like(magic)
        raise FormatError(path, None, f"not a varimo model file: {kind}; a model is the .npz "
                                      "that `varimo train` writes")
    try:
        zf = zipfile.ZipFile(path)
    except (OSError, EOFError, zipfile.BadZipFile, ValueError) as exc:
        raise FormatError(path, None, f"not a varimo model file (expected an .npz zip of "
                                      f"arrays): {_one_line(exc)}") from None
    with zf:
        try:
            return _read_zip(path, zf)
        except FormatError:
            raise
        except (OSError, EOFError, zipfile.BadZipFile, zlib.error, ValueError) as exc:
            raise FormatError(path, None, f"damaged model file (a member cannot be read: "
                                          f"{_one_line(exc)}); was it truncated?") from None


def _one_line(exc: BaseException) -> str:
    # zipfile's and zlib's messages are short, but the CLI prints one line per error
    return " ".join(str(exc).split())[:200]


def _read_zip(path: Path, zf: zipfile.ZipFile) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    members = check_directory(path, zf, plausible)
    if HEADER not in members:
        raise FormatError(path, None, f"no {HEADER} member; this is an .npz but not a "
                                      "varimo model file")
    info = members[HEADER]
    if info.file_size > MAX_HEADER_BYTES + 128:  # checked before reading: 128 npy header bytes
        raise FormatError(path, None, f"{HEADER} declares {info.file_size} bytes; at most "
                                      f"{MAX_HEADER_BYTES}")
    raw = read_member(path, zf, HEADER, info, (None,))
    if raw.dtype != np.uint8:
        raise FormatError(path, None, f"{HEADER} must be a uint8 vector of UTF-8 JSON; got "
                                      f"{raw.dtype}")
    header = parse_header(path, HEADER, raw.tobytes())
    if not isinstance(header, dict):
        raise FormatError(path, None, f"{HEADER} must be a JSON object")
    if header.get("format") != FORMAT_NAME:
        raise FormatError(path, None, f"format is {str(header.get('format'))[:60]!r}; "
                                      f"expected {FORMAT_NAME!r}")
    version = header.get("version")
    if version not in READ_VERSIONS or isinstance(version, bool):
        raise FormatError(path, None, f"model format version {repr(version)[:20]} is not "
                                      f"supported by this varimo (it reads versions "
                                      f"{', '.join(map(str, READ_VERSIONS))}); retrain the model "
                                      "with this varimo or use a matching varimo release")
    extra = sorted(set(members) - expected(header))
    if extra:
        raise FormatError(path, None, f"unexpected member {extra[0][:80]}.npy"
                                      f"{f' (and {len(extra) - 1} more)' if len(extra) > 1 else ''}"
                                      ": the header's units and cases do not name it")
    arrays = {n: read_member(path, zf, n, i, expected_shape(n, header))
              for n, i in members.items() if n != HEADER}
    return header, arrays


class HeaderReader:
    """Typed access to header fields with errors that name the file and the field."""

    def __init__(self, path: str | Path, header: Mapping[str, Any],
                 arrays: Mapping[str, np.ndarray]) -> None:
        self.path = Path(path)
        self.header = header
        self.arrays = arrays

    def fail(self, what: str) -> FormatError:
        return FormatError(self.path, None, what)

    def field(self, obj: Mapping[str, Any], key: str, kind: type | tuple[type, ...],
              where: str) -> Any:
        if not isinstance(obj, Mapping) or key not in obj:
            raise self.fail(f"header field {where}.{key} is missing")
        v = obj[key]
        if isinstance(v, bool) and kind in (int, float, (int, float)):
            raise self.fail(f"header field {where}.{key} must be a number; got {v!r}")
        if not isinstance(v, kind):
            raise self.fail(f"header field {where}.{key} must be {kind}; got {type(v).__name__}")
        return v

    def array(self, name: str, shape: tuple[int | None, ...] | None = None,
              kind: str = "f", bound: float = MAX_ABS_VALUE) -> np.ndarray:
        """The array ``name`` of that shape (None: any length) and dtype kind; a float
        array's values finite and within +-``bound``."""
        if name not in self.arrays:
            raise self.fail(f"array {name!r} is missing")
        a = self.arrays[name]
        if a.dtype.kind not in (kind if kind != "f" else "f"):
            if not (kind == "i" and a.dtype.kind in "iub"):
                raise self.fail(f"array {name!r} has dtype {a.dtype}; expected kind {kind!r}")
        if shape is not None and (len(a.shape) != len(shape) or any(
                s is not None and s != d for s, d in zip(shape, a.shape, strict=True))):
            want = tuple("*" if s is None else s for s in shape)
            raise self.fail(f"array {name!r} has shape {a.shape}; expected {want}")
        if a.dtype.kind == "f":
            check_values(self, name, a, -bound, bound)
        # C order, as a file holds it: a model built in memory from a trainer's transposed
        # views sampled differently in the last bits from the same model saved and loaded
        return a if a.flags.c_contiguous else np.ascontiguousarray(a)

    def covariance(self, name: str, k: int) -> np.ndarray:
        """The (k, k) array ``name``, a covariance: finite, symmetric to rounding and positive
        semi-definite to rounding (eigenvalues >= -``COV_TOL`` times the largest). The sampler
        takes its square root after clipping negative eigenvalues, so a broken matrix would be
        sampled silently as some other covariance."""
        a = self.array(name, (k, k))
        if k == 0:
            return a
        scale = float(np.abs(a).max())
        skew = float(np.abs(a - a.T).max())
        if skew > COV_TOL * scale:
            raise self.fail(f"array {name!r} is not symmetric (|C - C^T| up to {skew:.3g}, "
                            f"largest entry {scale:.3g}); expected a covariance, symmetric "
                            f"within {COV_TOL:g} of its largest entry")
        w = np.linalg.eigvalsh(a)
        if w[0] < -COV_TOL * max(float(w[-1]), 0.0):
            raise self.fail(f"array {name!r} has eigenvalue {w[0]:.3g} (largest {w[-1]:.3g}); "
                            f"expected a covariance, positive semi-definite (eigenvalues >= "
                            f"-{COV_TOL:g} times the largest)")
        return a

    def entries(self, name: str, n: int) -> np.ndarray:
        """The int array ``name`` of distinct indices 0..n-1 (config entries a distribution
        draws: distinct, so its covariance is at most n x n)."""
        idx = self.array(name, (None,), "i").astype(np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= n):
            raise self.fail(f"array {name!r} must index config entries 0..{n - 1}")
        if np.unique(idx).size != idx.size:
            raise self.fail(f"array {name!r} lists a config entry twice; expected distinct "
                            "entries")
        return idx

    def number(self, obj: Mapping[str, Any], key: str, where: str, lo: float,
               hi: float) -> float:
        """A finite number field within [lo, hi] (later steps divide by it or scale by it)."""
        v = float(self.field(obj, key, (int, float), where))
        if not (np.isfinite(v) and lo <= v <= hi):
            raise self.fail(f"header field {where}.{key} must be a number in [{lo:g}, {hi:g}]; "
                            f"got {v:g}")
        return v

    def joints(self, obj: Mapping[str, Any], key: str, where: str, n: int) -> tuple[int, ...]:
        """A list of joint indices 0..n-1 (later steps index arrays with them)."""
        v = self.field(obj, key, list, where)
        if not all(isinstance(x, int) and not isinstance(x, bool) and 0 <= x < n for x in v):
            raise self.fail(f"header field {where}.{key} must list joint indices 0..{n - 1}")
        return tuple(v)


def check_values(r: HeaderReader, name: str, a: np.ndarray, lo: float = -MAX_ABS_VALUE,
                 hi: float = MAX_ABS_VALUE) -> None:
    """Every value of a float array finite and within [lo, hi]: a value such as 1e308 passes
    a finiteness check but overflows the first product the sampler forms with it."""
    if not np.all(np.isfinite(a)):
        raise r.fail(f"array {name!r} has NaN or infinite values")
    if a.size and not (lo <= a.min() and a.max() <= hi):
        raise r.fail(f"array {name!r} has values outside [{lo:g}, {hi:g}]")
