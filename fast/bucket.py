"""A bucket packed for the compiled step, and the call that runs it on rows of agents.

``prepare`` turns a ``varimo.runtime.buckets.Bucket`` into the flat, contiguous arrays
``kernel.predict_bucket`` reads: the tuple ``CT`` of C's row blocks becomes one dense array,
the products' matrices are transposed for ``kernel._rows`` (rows of a matrix against the
lanes of a chunk), and the phase model's arrays become zero-sized ones for the paper's model
(one compiled signature for both). ``CompiledBucket.__call__`` is what
``Plan.predict_units`` runs per bucket.

Letters: N agents, U units, L latents, M inducing, P outputs, Dc config entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varimo.runtime.buckets import Bucket
from varimo.runtime.cycle import CYCLIC, PROFILE_LOG_BOUNDS
from varimo.runtime.phase_state import GUARD_SOFT

from .kernel import predict_bucket

__all__ = ["CompiledBucket", "prepare"]

_NONE2 = np.zeros((0, 0))
_NONE_HITS = np.zeros(0, dtype=np.int64)


def _dense_ct(b: Bucket) -> np.ndarray:
    """CFT (U, L, L M, M): CFT[:, l, m M + j, i] = C_lm[i, j] for m >= l (0 above), the rows
    of [C_l0 ... C_l(L-1)]^T that ``kernel._rows`` reads."""
    U, _, L, M, _, _ = b.shape
    cf = np.zeros((U, L, L * M, M))
    for l, block in enumerate(b.CT):
        cf[:, l, l * M:, :] = block.transpose(0, 2, 1)
    return cf


def _c(a: np.ndarray | None, shape: tuple[int, ...], dtype=np.float64) -> np.ndarray:
    """``a`` as a contiguous array of ``dtype``, or zeros of ``shape`` when absent."""
    return np.zeros(shape, dtype) if a is None else np.ascontiguousarray(a, dtype=dtype)


@dataclass(frozen=True)
class CompiledBucket:
    """A bucket's arrays in ``kernel.predict_bucket``'s order (``args``)."""

    args: tuple

    def __call__(self, hist: np.ndarray, keys: np.ndarray, frame: np.ndarray,
                 variation: np.ndarray, noise: np.ndarray | None = None,
                 hits: np.ndarray | None = None) -> None:
        """Sample the bucket's units for every agent of ``hist`` (N, H) in place: ``keys``
        (N,), ``frame`` (N,), ``variation`` (N,); a phase model's ``noise`` (N, Dc) and
        ``hits`` (N,) are updated in place (``Plan.predict_units``)."""
        lowpass = self.args[15].shape[0] > 0  # rho
        if lowpass and (noise is None or hits is None):
            raise ValueError("a phase model's bucket needs its innovations and guard counts")
        predict_bucket(*self.args, hist, keys, frame, variation,
                       noise if lowpass else _NONE2, hits if lowpass else _NONE_HITS,
                       0, hist.shape[0])


def prepare(b: Bucket) -> CompiledBucket:
    """``b`` packed for ``kernel.predict_bucket``."""
    U, P = b.outputs.shape
    f = np.ascontiguousarray
    t = lambda a: f(np.swapaxes(a, -1, -2))  # noqa: E731
    cft = _dense_ct(b)
    args = (f(b.idx, np.int64), t(b.G), t(b.S), f(b.c), t(b.RT), f(b.mw), cft,
            f(b.Ws), t(b.WW), f(b.y_mean), f(b.noise), f(b.s_K.reshape(U)),
            f(b.s_V.reshape(U)), f(b.outputs, np.int64), f(b.streams, np.uint64),
            _c(b.rho, (0, P)), _c(b.scale, (0, P)), _c(b.whiten, (0, P, P)),
            _c(b.unwhiten, (0, P, P)), _c(b.limit, (0, P)), _c(b.cov_cap, (0,)),
            _c(b.step, (0, P)), _c(b.profile, (0, 0)), b.kind == CYCLIC,
            float(PROFILE_LOG_BOUNDS[0]), float(PROFILE_LOG_BOUNDS[1]),
            float(b.keep), int(b.base), float(b.pull), float(GUARD_SOFT),
            # the same matrices untransposed, for short chunks (``kernel._rows``)
            f(b.G), f(b.S), f(b.RT), t(cft), f(b.WW))
    return CompiledBucket(args)
