"""The exponential of the compiled kernel rows, as plain multiplies and adds.

Numba's ``math.exp`` is a call into the C library, one value at a time, which no loop can
vectorise: it was a third of a crowd's predictor step. Here exp(x) = p 2^n with x = n ln 2 + r,
|r| <= ln 2 / 2, p the Taylor series of exp(r) to r^12 (the first term left out is below 2e-16
of exp(r)) and 2^n made from n's bits. ``exp_parts`` is the arithmetic of one value and
``exp_scale`` the 2^n of many, so a loop over values vectorises, and a value gets the same bits
in a vectorised loop and a scalar one: its multiply-adds are fused in both (Horner's steps one
rounding each instead of two; a crowd's predictor step 7 % faster). Within 2 ulp of the C
library's exp (tested).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["TINY_LOG", "exp_parts", "exp_scale"]

#: exponents below this give 0: the kernel's products with them would be subnormal
TINY_LOG = -300.0
_LOG2E = 1.4426950408889634
# ln 2 in two parts, so n ln 2 is exact for the n here
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
# adding 1.5 2^52 rounds to an integer and leaves it in the low bits of the sum
_ROUND = 6755399441055744.0
_ROUND_BITS = np.int64(np.array([_ROUND]).view(np.int64)[0])
_BIAS = np.int64(1023)
_MANTISSA = np.int64(52)
#: 1 / k! for k = 12 down to 0
_TAYLOR = tuple(1.0 / math.factorial(k) for k in range(12, -1, -1))


@njit(nogil=True, cache=True, fastmath={"contract"})
def exp_parts(x):
    """exp(min(x, 0)) = p 2^n, 0 below TINY_LOG, a NaN for a NaN: returns p and t, a float
    whose low bits hold n (``exp_scale`` makes 2^n of it)."""
    x = 0.0 if x > 0.0 else x  # not min(x, 0): a NaN must stay a NaN
    tiny = x < TINY_LOG
    t = _ROUND if tiny else x * _LOG2E + _ROUND
    nf = t - _ROUND
    r = (x - nf * _LN2_HI) - nf * _LN2_LO
    p = _TAYLOR[0]
    for c in _TAYLOR[1:]:  # Horner, highest power first
        p = p * r + c
    return (0.0 if tiny else p), t


@njit(nogil=True, cache=True)
def exp_scale(p, t):
    """p <- p 2^n in place for ``exp_parts``' p and t (1-D, contiguous); t is overwritten."""
    bits = t.view(np.int64)
    for i in range(bits.shape[0]):
        bits[i] = (bits[i] - _ROUND_BITS + _BIAS) << _MANTISSA
    for i in range(p.shape[0]):
        p[i] = p[i] * t[i]
