"""Checks of the numbers users pass to the runtime (NumPy only).

``clips.sample`` and ``Crowd`` check their inputs once, at the boundary, so a bad value fails
with a message naming it instead of an OverflowError deep in the random numbers or NaN frames.
Integers may be Python or NumPy integers (``operator.index``); floats must be real numbers
(a string such as ``"1"`` is refused rather than parsed) and finite.

The memory limit: a call whose output arrays (variants x frames x (joints x 4 + 3) float64)
would exceed ``MAX_BYTES`` (2 GiB) fails before anything is allocated; sample in batches of
variants (``first_agent``) or stream frames with ``Crowd``.
"""

from __future__ import annotations

import operator
from typing import Any

import numpy as np

__all__ = ["MAX_BYTES", "broadcast", "check_memory", "first_bad", "integer", "real", "seed_int"]

#: largest output a single call may allocate (bytes): beyond this a machine would swap or die
MAX_BYTES = 2 * 1024 ** 3


def integer(name: str, value: Any, minimum: int | None = None) -> int:
    """``value`` as a Python int (Python or NumPy integer; not a float or bool)."""
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be an integer, not a bool; got {value!r}")
    try:
        v = operator.index(value)
    except TypeError:
        raise TypeError(f"{name} must be an integer (int or NumPy integer); got "
                        f"{value!r} of type {type(value).__name__}") from None
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum}; got {v}")
    return v


def seed_int(value: Any) -> int:
    """A seed: any Python or NumPy integer (negative and large ones wrap to 64 bits)."""
    return integer("seed", value)


def real(name: str, value: Any, minimum: float | None = None) -> np.ndarray:
    """``value`` (a number or array of numbers) as a float array, finite and >= ``minimum``."""
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must be a number or an array of numbers, not a string; got "
                        f"{value!r}")
    a = np.asarray(value)
    if a.dtype.kind not in "biuf":
        raise TypeError(f"{name} must be a number or an array of numbers; got {value!r} "
                        f"(dtype {a.dtype})")
    a = a.astype(float, copy=False)
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite; got {value!r}")
    if minimum is not None and (a < minimum).any():
        raise ValueError(f"{name} must be >= {minimum}; got {value!r}")
    return a


def check_memory(n_variants: int, n_frames: int, n_joints: int) -> None:
    """Refuse outputs beyond ``MAX_BYTES`` before allocating them."""
    need = n_variants * n_frames * (n_joints * 4 + 3) * 8
    if need > MAX_BYTES:
        raise ValueError(
            f"{n_variants} variants x {n_frames} frames x {n_joints} joints need "
            f"{need / 1024 ** 3:.1f} GiB, over the {MAX_BYTES / 1024 ** 3:.0f} GiB limit of one "
            "call: sample fewer variants per call (batches with first_agent=) or fewer frames, "
            "or stream the frames with Crowd")


def broadcast(name: str, a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` broadcast to ``shape`` (a copy), or a ValueError naming ``name``."""
    try:
        return np.broadcast_to(a, shape).copy()
    except ValueError:
        raise ValueError(f"{name} must broadcast to {shape}; got shape {a.shape}") from None


def first_bad(*arrays: np.ndarray, axis: int = 0) -> tuple[int, ...]:
    """Index over the leading ``axis + 1`` axes of the first non-finite entry of ``arrays``
    (which share those axes); only called once a frame is known to be bad."""
    bad = np.zeros(arrays[0].shape[: axis + 1], dtype=bool)
    for a in arrays:
        bad |= ~np.isfinite(a).reshape(bad.shape + (-1,)).all(axis=-1)
    return tuple(int(i[0]) for i in np.nonzero(bad))
