"""A one-shot action past its end, compiled: ``phase_state._after_the_end`` agent by agent.

``after_the_end`` runs where the clock has stepped and the predictors have sampled the residual
(``step.CompiledFrame.advance`` and ``planted.planted_frames`` both call it, so the two compiled
paths give the same bits):

- held (``end="hold"``): past the end the residual is not predicted but decays, ``keep`` times
  the previous frame's;
- repeated (``end="repeat"``): the transition's progress ``blend`` moves on; where the phase
  wrapped, the residual starts afresh (``phase_state._start_residual``: the start draw of
  stream ``STREAM_START`` at the frame, clamped into the takes by ``within_the_takes``), the
  jump of the shown pose becomes the fading ``carry`` (the rate entries not offset, the yaw
  rate's turning the figure back by its own ``turn``), and the progress restarts.

``OneShotEnd`` packs the model's constants once per plan (``step.CompiledFrame.end``): the
start covariance's square root and the units' guard bases, flattened with offsets since units
differ in size; ``NO_END`` is those arguments for a cyclic action, which has no end. Sums run
in a fixed order over one agent's numbers (NumPy's einsum may sum in another: the backends
agree to rounding, ``tests/runtime/test_oneshot_end.py``).

Letters: N agents, Dc config entries, K start entries, U units, P outputs.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from varimo.runtime import phase_state as ps

from . import scalar as sc
from .frame import HOLD, REPEAT
from .rng import normals_into

__all__ = ["NO_END", "OneShotEnd", "after_the_end"]


@njit(nogil=True, cache=True)
def _fresh(key, frame, variation, start_index, start_root, u_off, u_out, u_whiten,
           u_unwhiten, u_limit, soft, zk, w, d):
    """One agent's start residual ``d`` (Dc,) (``phase_state._start_residual``): zk (K,)
    and w (at least the largest unit's P) scratch; unit u's outputs are
    ``u_out[u_off[u]:u_off[u + 1]]``, its whitening basis and limits at the same offsets (P x P
    entries each, P = its output count)."""
    d[:] = 0.0
    k = start_index.shape[0]
    if k:
        normals_into(key, frame, ps.STREAM_START, zk)
        sv = np.sqrt(variation)
        for j in range(k):
            s = 0.0
            for i in range(k):
                s += zk[i] * start_root[j, i]
            d[start_index[j]] = sv * s
    q0 = 0  # unit u's first basis entry
    for u in range(u_off.shape[0] - 1):  # ``within_the_takes``
        o0, p = u_off[u], u_off[u + 1] - u_off[u]
        if u:
            q0 += (o0 - u_off[u - 1]) ** 2
        over = False
        for q in range(p):
            s = 0.0
            for r in range(p):
                s += d[u_out[o0 + r]] * u_whiten[q0 + r * p + q]
            w[q] = s
            if abs(s) > soft * u_limit[o0 + q]:
                over = True
        if not over:
            continue
        for q in range(p):
            lim = soft * u_limit[o0 + q]
            w[q] = sc.clip(w[q], -lim, lim)
        for r in range(p):
            s = 0.0
            for q in range(p):
                s += w[q] * u_unwhiten[q0 + q * p + r]
            d[u_out[o0 + r]] = s


@njit(nogil=True, cache=True)
def after_the_end(hist, phase, before, variation, keys, t, blend, carry, turn, kind, keep,
                  step, turn_s, coef, start_index, start_root, u_off, u_out, u_whiten,
                  u_unwhiten, u_limit, soft, dc, ds):
    """``phase_state._after_the_end`` for agents (N,) in place: ``hist`` (N, 2 Ds), and for a
    repeated action ``blend`` (N,), ``carry`` (N, Dc); ``before`` (N,) the phases before the
    clock's step, ``t`` (N,) the frame being sampled, ``turn`` (N,) each agent's own turn.
    ``step`` is the transition's progress per frame, ``turn_s`` the time its yaw-rate carry
    integrates over (half the transition), ``coef`` (B, Dc) the cycle's series."""
    if kind == HOLD:
        for n in range(hist.shape[0]):
            if before[n] >= np.pi:
                for i in range(dc):
                    hist[n, i] = keep * hist[n, ds + i]
        return
    if kind != REPEAT:
        return
    nb = coef.shape[0]
    b_then = np.empty(nb)
    b_zero = np.empty(nb)
    sc.basis_into(False, 0.0, b_zero)
    zk = np.empty(start_index.shape[0])
    w = np.empty(u_out.shape[0])
    fresh = np.empty(dc)
    for n in range(hist.shape[0]):
        blend[n] = min(blend[n] + step, 1.0)
        if not phase[n] < before[n]:  # not wrapped
            continue
        _fresh(keys[n], t[n], variation[n], start_index, start_root, u_off, u_out, u_whiten,
               u_unwhiten, u_limit, soft, zk, w, fresh)
        sc.basis_into(False, before[n], b_then)
        b = sc.clip(blend[n], 0.0, 1.0)
        fade = 1.0 - b * b * (3.0 - 2.0 * b)
        for d in range(dc):
            if d < 3:  # the rate entries (cycle.RATE_ENTRIES) are not offset: 0 at both ends
                jump = 0.0
            else:
                m_then = 0.0
                m_zero = 0.0
                for i in range(nb):
                    m_then += b_then[i] * coef[i, d]
                    m_zero += b_zero[i] * coef[i, d]
                jump = (m_then + hist[n, ds + d]) - (m_zero + fresh[d])
            carry[n, d] = jump + fade * carry[n, d]
        carry[n, 2] = -turn[n] / turn_s
        blend[n] = 0.0
        for d in range(dc):
            hist[n, d] = fresh[d]
            hist[n, ds + d] = fresh[d]  # no velocity


_I0, _F0 = np.zeros(0, dtype=np.int64), np.zeros(0)
#: ``OneShotEnd.args`` of a cyclic action (zero-sized, typed as a one-shot action's)
NO_END = (0.0, 0.0, 1.0, np.zeros((0, 0)), _I0, np.zeros((0, 0)), _I0, _I0, _F0, _F0, _F0, 0.0)


class OneShotEnd:
    """``after_the_end``'s constants for one-shot phase model ``m`` whose start covariance has
    the square root ``start_root`` (K, K) (``Plan.start_root``): ``args``, the arguments after
    ``kind`` up to ``soft``."""

    def __init__(self, m, start_root: np.ndarray) -> None:
        spec = m.phase
        units = [u for u in m.units if u.whiten is not None and u.outputs.size]
        sizes = [u.outputs.size for u in units]
        f64 = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        cat = lambda xs: f64(np.concatenate([np.ravel(x) for x in xs] or [np.zeros(0)]))  # noqa: E731
        self.args = (
            float(spec.keep(m.fps)), float(1.0 / (ps.TRANSITION_S * m.fps)),
            float(0.5 * ps.TRANSITION_S), f64(spec.cycle.coef),
            np.ascontiguousarray(spec.start_index, dtype=np.int64), f64(start_root),
            np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)]).astype(np.int64),
            np.ascontiguousarray(np.concatenate([u.outputs for u in units] or [np.zeros(0)]),
                                 dtype=np.int64),
            cat(u.whiten for u in units), cat(u.unwhiten for u in units),
            cat(u.limit for u in units), float(ps.GUARD_SOFT))

    def __call__(self, s, before: np.ndarray, kind: int, dc: int, ds: int) -> None:
        """The end of agents ``s`` (a ``State``, in place) whose phases were ``before``."""
        after_the_end(s.hist, s.phase, before, s.variation, s.keys, s.t, s.blend, s.carry,
                      s.turn, kind, *self.args, dc, ds)
