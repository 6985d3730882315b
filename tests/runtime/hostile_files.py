"""Building hostile model files from the bundled model (``samples/cmu07_walk.npz``) for
``test_hostile_models.py``: its members' raw ``.npy`` bytes, re-zipped with edits, and a zip
patcher for what ``zipfile`` cannot write (other methods, the encryption bit, false sizes)."""

from __future__ import annotations

import io
import json
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest

from varimo.runtime.errors import FormatError
from varimo.runtime.model import load

__all__ = ["SAMPLE", "array", "edited", "header", "header_npy", "members", "npy",
           "patch_member", "refused", "zip_members"]

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "cmu07_walk.npz"


def members() -> dict[str, bytes]:
    """The bundled model's members, ``name.npy`` -> the raw .npy bytes (a trusted file)."""
    with zipfile.ZipFile(SAMPLE) as zf:
        return {n: zf.read(n) for n in zf.namelist()}


def header() -> dict:
    with zipfile.ZipFile(SAMPLE) as zf:
        return json.loads(np.load(io.BytesIO(zf.read("header.json.npy"))).tobytes())


def npy(a) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.asarray(a), allow_pickle=False)
    return buf.getvalue()


def header_npy(text: str) -> bytes:
    return npy(np.frombuffer(text.encode("utf-8"), dtype=np.uint8))


def zip_members(path: Path, members: dict[str, bytes], method: int = zipfile.ZIP_DEFLATED) -> Path:
    with zipfile.ZipFile(path, "w", compression=method) as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return path


def patch_member(path: Path, member: str, *, method: int | None = None,
                  flags: int | None = None, size: int | None = None) -> None:
    """Rewrite a member's compression method, flag bits or uncompressed size in both its
    local header and the central directory (zipfile cannot write such files)."""
    data = bytearray(path.read_bytes())
    name = member.encode()
    for sig, at_flags, at_method, at_size, at_name in ((b"PK\x03\x04", 6, 8, 22, 30),
                                                        (b"PK\x01\x02", 8, 10, 24, 46)):
        pos = data.find(sig)
        while pos >= 0:
            if data[pos + at_name:pos + at_name + len(name)] == name:
                if flags is not None:
                    struct.pack_into("<H", data, pos + at_flags, flags)
                if method is not None:
                    struct.pack_into("<H", data, pos + at_method, method)
                if size is not None:
                    struct.pack_into("<I", data, pos + at_size, size)
            pos = data.find(sig, pos + 4)
    path.write_bytes(bytes(data))


def refused(path: Path, match: str) -> FormatError:
    with pytest.raises(FormatError, match=match) as err:
        load(path)
    assert "\n" not in str(err.value) and path.name in str(err.value)
    return err.value


def edited(path: Path, header_text=None, **arrays) -> Path:
    """The bundled model with its header JSON text replaced and/or arrays replaced
    (keyword ``u0__c0__W`` stands for the member ``u0/c0/W``)."""
    m = members()
    if header_text is not None:
        m["header.json.npy"] = header_npy(header_text)
    for key, a in arrays.items():
        name = key.replace("__", "/") + ".npy"
        assert name in m, name
        m[name] = npy(a)
    return zip_members(path, m)


def array(name: str) -> np.ndarray:
    with zipfile.ZipFile(SAMPLE) as zf:
        return np.load(io.BytesIO(zf.read(name + ".npy")))
