"""The model file: a versioned, immutable, pickle-free ``.npz`` (NumPy only).

A model file is a zip of ``.npy`` arrays (what ``numpy.load`` reads with ``allow_pickle=False``)
plus one array ``header.json``: UTF-8 JSON bytes describing everything else (format name and
version, skeleton, partitions, feature specification, fps, the first-frame distribution,
per-unit predictors with their array names, training provenance and summary). The full format
is documented in ``docs/model-format.md``.

A model file is untrusted input: ``read_model_file`` validates the header's fields and every
array's dtype and shape against it and raises ``FormatError`` naming the file and what was
expected. Writing is deterministic (fixed zip timestamps, sorted members), so the same model
gives the same bytes.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import replacing
from .errors import FormatError

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "HEADER", "HeaderReader", "READ_VERSIONS",
           "read_model_file", "write_model_file"]

FORMAT_NAME = "varimo.model"
FORMAT_VERSION = 2
#: versions this runtime reads: 1 (the paper's model only, before the phase model) and 2
READ_VERSIONS = (1, 2)
HEADER = "header.json"
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)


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

    Checks the zip, the header's JSON, format name and version. Field-level checks of the
    header and array shapes are done by ``varimo.runtime.model`` when it builds the model.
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
        npz = np.load(path, allow_pickle=False)
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise FormatError(path, None, f"not a varimo model file (expected an .npz zip of "
                                      f"arrays): {exc}") from None
    with npz:
        try:
            names = list(npz.files)
            if HEADER not in names:
                raise FormatError(path, None, f"no {HEADER} member; this is an .npz but not a "
                                              "varimo model file")
            raw = bytes(npz[HEADER].astype(np.uint8))
            arrays = {n: npz[n] for n in names if n != HEADER}
        except (ValueError, zipfile.BadZipFile, EOFError, OSError) as exc:
            raise FormatError(path, None, f"damaged model file (a member cannot be read: "
                                          f"{exc}); was it truncated?") from None
    try:
        header = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        line = getattr(exc, "lineno", None)
        raise FormatError(path, None, f"{HEADER} is not valid JSON"
                                      f"{f' (line {line} of the header)' if line else ''}: "
                                      f"{exc}") from None
    if not isinstance(header, dict):
        raise FormatError(path, None, f"{HEADER} must be a JSON object")
    if header.get("format") != FORMAT_NAME:
        raise FormatError(path, None, f"format is {header.get('format')!r}; expected "
                                      f"{FORMAT_NAME!r}")
    version = header.get("version")
    if version not in READ_VERSIONS or isinstance(version, bool):
        raise FormatError(path, None, f"model format version {version!r} is not supported by "
                                      f"this varimo (it reads versions "
                                      f"{', '.join(map(str, READ_VERSIONS))}); retrain the model "
                                      "with this varimo or use a matching varimo release")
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
              kind: str = "f") -> np.ndarray:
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
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise self.fail(f"array {name!r} has NaN or infinite values")
        return a
