"""A planted phase model's floor, compiled: ``floor.Floor``'s profiles, shift and standing feet
for agents one by one.

``floor_step`` is ``Floor.profiles`` (the series at each agent's phase, the basis by libm
cosines and sines as ``frame.phase_config`` makes the cycle's), ``Floor.shift`` (applied to the
agents' heading-frame heights in place, as ``Crowd._advance_group`` does) and
``Floor.stands`` for the lock's legs. Both of the compiled backend's paths call it (the frame
kernel by kernel in ``Crowd``, and ``planted.planted_frames``), so they give the same bits; the
NumPy backend's ``Floor`` agrees to rounding.

Letters: N agents, J joints, K feet, G legs, B basis functions.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import scalar as sc

__all__ = ["floor_step"]



@njit(nogil=True, cache=True, error_model="numpy")
def floor_step(phase, pos, coef, cyclic, feet, rest, band, leg_feet, stand_share, shift,
               stands):
    """For agents (N,) at ``phase``: ``shift`` (N,) how far their shown roots go down, their
    heights ``pos[:, :, 1]`` (N, J) lowered by it in place, and ``stands`` (N, G) whether each
    leg's foot (``leg_feet`` (G,) indices into ``feet`` (K,), whose rest heights are ``rest``)
    stands. ``coef`` (2 + K, B) are the profiles' series (``Floor.coef``), ``band`` the
    nearness weight's."""
    nc, nb = coef.shape
    basis = np.empty(nb)
    prof = np.empty(nc)
    for n in range(pos.shape[0]):
        ph = phase[n]
        sc.basis_into(cyclic, ph, basis)
        for c in range(nc):
            s = 0.0
            for b in range(nb):
                s += basis[b] * coef[c, b]
            prof[c] = s
        w = sc.clip(2.0 * prof[0] - 1.0, 0.0, 1.0)
        d = pos[n, feet[0], 1] - rest[0]
        for k in range(1, feet.shape[0]):
            d = min(d, pos[n, feet[k], 1] - rest[k])
        d -= prof[1]
        v = w * math.exp(-(d / band) ** 2) * d if band > 0 else 0.0
        shift[n] = v
        for j in range(pos.shape[1]):
            pos[n, j, 1] -= v
        for g in range(leg_feet.shape[0]):
            stands[n, g] = prof[2 + leg_feet[g]] >= stand_share
