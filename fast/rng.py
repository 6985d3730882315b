"""The counter-based normals of ``varimo.runtime.random``, compiled, one agent at a time.

The uint64 part (the SplitMix64 finaliser over key, frame, stream and index) gives the same
bits as the NumPy version; Box-Muller goes through ``math.log``/``math.cos``, which may round
an ulp differently from NumPy's, far below what the backends' agreement is checked to.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from varimo.runtime import random as nprandom

__all__ = ["mix", "normals_into"]

# the NumPy module's constants, as uint64 globals (numba freezes them as typed constants;
# a plain int would turn the wrapping uint64 arithmetic into float64)
_M1, _M2, _GOLD, _FRAME = nprandom._M1, nprandom._M2, nprandom._GOLD, nprandom._FRAME
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_ONE = np.uint64(1)
_TWO_PI = 2.0 * math.pi  # as NumPy evaluates 2.0 * np.pi * u: the constant first
_ULP53 = 1.0 / 9007199254740992.0


@njit(nogil=True, cache=True)
def mix(x: np.uint64) -> np.uint64:
    """SplitMix64 finaliser (``random._mix``) of one uint64."""
    x = (x ^ (x >> _S30)) * _M1
    x = (x ^ (x >> _S27)) * _M2
    return x ^ (x >> _S31)


@njit(nogil=True, cache=True)
def _uniform(base: np.uint64, j: int) -> float:
    """Uniform j of a (key, frame, stream) base, in (0, 1) (``random.uniforms``)."""
    bits = mix(base + np.uint64(j + 1) * _GOLD)
    return (np.float64(bits >> _S11) + 0.5) * _ULP53


@njit(nogil=True, cache=True)
def normals_into(key: np.uint64, frame: np.int64, stream: np.uint64, out: np.ndarray) -> None:
    """Standard normals ``out`` (K,) of one agent ``key`` at ``frame`` for ``stream``: row
    ``random.normals(keys, frame, K, stream)[n]`` of that agent."""
    k = out.shape[0]
    base = mix((key ^ (np.uint64(frame) * _FRAME)) ^ (stream * _M2 + _GOLD))
    for i in range(k):
        u1 = _uniform(base, i)
        u2 = _uniform(base, k + i)
        out[i] = math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)
