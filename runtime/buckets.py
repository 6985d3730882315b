"""Buckets: the units of one case of equation (2) packed for stacked prediction.

A ``Plan`` (``plan.py``) is built from buckets of units that share the latent count L,
inducing count M, the ``B`` height K, the output count P and the input count D, so a frame
costs one gather and a few stacked array operations per bucket (``kernels.predict``) with no
Python loop over agents or joints (five buckets for the CMU walk model: the root, the 3-DOF
joints of three input sizes and the 2-DOF joints).

Everything query-independent is precomputed per bucket (section 5's SLFM, ``predictor.py``):
with x standardised and divided by the lengthscales, the squared distance of equation (1)'s SE
kernel is

    |a_l * x - b_l - Z'_lm|^2 = sum_d x_d^2 a_ld^2 - 2 x . a_l (b_l + Z'_lm) + |b_l + Z'_lm|^2

(``a_l = 1 / (x_scale ls_l)``, ``b_l = x_mean a_l``, ``Z'_l = Z_l / ls_l``), so the log kernel
rows of all L latents and M inducing inputs are ``x @ G + (x^2 @ S)`` (broadcast over m) ``+ c``:
one matmul of D x LM per bucket (and a small D x L one).

Letters: U units in a bucket, D inputs, L latents, M inducing, K rows of B, P outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import phase_state
from .cycle import PHASE_INPUTS
from .model_data import ModelData, UnitModel

__all__ = ["Bucket", "build_bucket", "stages"]


@dataclass(frozen=True)
class Bucket:
    """Units of one case with equal (L, M, K, P, D), stacked. Shapes: idx (U, D) gather indices
    into the history vector, G (U, D, LM), S (U, D, L) and c (U, LM) of the kernel exponent,
    RT (U, L, M, M) = R^T,
    mw (U, L, M), CT: per latent l the row block [C_ll ... C_l(L-1)] (U, M, (L - l) M) of
    C_lm = B_l^T B_m, Ws (U, P, L) = y_scale W, WW (U, L L, P P) its outer products
    WW[l L + m, p P + r] = Ws_pl Ws_rm, y_mean (U, P),
    noise (U, P) variances, s_K (U, 1, 1), s_V (U, 1, 1, 1), outputs (U, P) config entries,
    streams (U,); for phase models (``phase_state.py``) ``rho`` (U, P) and ``scale`` (U, P),
    the pole and scale of the low-passed innovations, the guard's ``whiten`` and ``unwhiten``
    (U, P, P), per-component ``limit`` (U, P) and ``step`` (U, P) (a limit on the change in
    one frame; None in files before format 4), the covariance trace cap ``cov_cap`` (U,),
    the draws' log-variance ``profile`` (U, B) over the phase of ``kind``
    (``cycle.profile_factor``; None in files before format 5), ``keep``, the fraction of the
    previous residual kept each frame (the residual's reversion), ``base``, where the previous
    frame's residual sits in the history (the units predict its change), and ``pull``, the
    guard's pull per frame at a limit."""

    units: np.ndarray
    idx: np.ndarray
    G: np.ndarray
    S: np.ndarray
    c: np.ndarray
    RT: np.ndarray
    mw: np.ndarray
    CT: tuple[np.ndarray, ...]
    K: int
    Ws: np.ndarray
    WW: np.ndarray
    y_mean: np.ndarray
    noise: np.ndarray
    s_K: np.ndarray
    s_V: np.ndarray
    outputs: np.ndarray
    streams: np.ndarray
    rho: np.ndarray | None = None
    scale: np.ndarray | None = None
    whiten: np.ndarray | None = None
    unwhiten: np.ndarray | None = None
    limit: np.ndarray | None = None
    cov_cap: np.ndarray | None = None
    step: np.ndarray | None = None
    profile: np.ndarray | None = None
    kind: str = ""
    keep: float = 1.0
    base: int = -1
    pull: float = 0.0

    @property
    def shape(self) -> tuple[int, int, int, int, int, int]:
        """(U, D, L, M, K, P)."""
        u, d = self.idx.shape
        L, M = self.mw.shape[1:]
        return u, d, L, M, self.K, self.outputs.shape[1]

    def flops(self, n: int) -> int:
        """Floating-point operations of the predictor math for ``n`` queries (multiply-adds
        count 2): kernel matmul, whitening, mean, the upper triangle of V^T V through the
        blocks of C, |a_l|^2 and the W (.) W^T sandwich."""
        u, d, L, M, K, P = self.shape
        pairs = L * (L + 1) // 2
        per = (2 * d * L * M + 2 * d * L + 2 * L * M * M + 2 * L * M + 2 * pairs * M * M
               + 2 * pairs * M + 2 * L * M + 2 * P * L * L + 2 * P * P * L + 2 * P * L)
        return n * u * per


def build_bucket(units: list[UnitModel], case: int, keep: float = 1.0, base: int = -1,
                 pull: float = 0.0, kind: str = "") -> Bucket:
    preds = [u.predictors[case] for u in units]
    d = max(p.n_inputs for p in preds)
    U = len(units)
    L, M = preds[0].Z.shape[:2]
    idx = np.zeros((U, d), dtype=np.int64)
    G = np.zeros((U, d, L * M))
    S = np.zeros((U, d, L))
    c = np.zeros((U, L * M))
    for k, (u, p) in enumerate(zip(units, preds, strict=True)):
        di = p.n_inputs
        idx[k, :di] = u.inputs[case]
        a = 1.0 / (p.x_scale[None, :] * p.lengthscales)  # (L, D)
        b = p.x_mean[None, :] * a
        zs = p.Z / p.lengthscales[:, None, :]  # (L, M, D)
        bz = b[:, None, :] + zs
        G[k, :di] = np.einsum("ld,lmd->dlm", a, bz).reshape(di, L * M)
        S[k, :di] = -0.5 * (a * a).T
        c[k] = (-0.5 * (bz * bz).sum(-1)).reshape(L * M)
    st = lambda name: np.stack([getattr(p, name) for p in preds])  # noqa: E731
    B = st("B")  # (U, L, K, M)
    Ws = np.stack([p.W * p.y_scale[:, None] for p in preds])
    CT = tuple(np.concatenate([np.swapaxes(B[:, l], 1, 2) @ B[:, m] for m in range(l, L)],
                              axis=2) for l in range(L))
    return Bucket(
        units=np.array([u.unit for u in units]), idx=idx, G=G, S=S, c=c,
        RT=st("R").transpose(0, 1, 3, 2).copy(), mw=st("mw"), CT=CT, K=B.shape[2],
        Ws=Ws, WW=np.einsum("upl,urm->ulmpr", Ws, Ws).reshape(U, L * L, -1),
        y_mean=st("y_mean"),
        noise=np.stack([p.noise * p.y_scale ** 2 for p in preds]),
        s_K=st("s_K").reshape(U, 1, 1), s_V=st("s_V").reshape(U, 1, 1, 1),
        outputs=np.stack([u.outputs for u in units]),
        streams=np.array([1 + 5 * u.unit + case for u in units], dtype=np.uint64),
        **_phase_arrays(units, keep, base, pull, kind))


def _phase_arrays(units: list[UnitModel], keep: float, base: int, pull: float, kind: str
                  ) -> dict[str, object]:
    """A phase model's per-unit innovation poles and scales and its guard, stacked, the
    previous residual's ``keep`` factor and its place ``base`` in the history (none for the
    paper's model)."""
    if units[0].rho is None:
        return {}
    # a model file has a step limit for every unit or for none (format 4 on)
    step = None if units[0].step is None else np.stack([u.step for u in units])
    profile = None
    with_profile = [u.profile for u in units if u.profile is not None]
    if with_profile:  # a unit without one draws with one spread at every phase
        flat = np.zeros_like(with_profile[0])
        profile = np.stack([flat if u.profile is None else u.profile for u in units])
    return {name: np.stack([getattr(u, name) for u in units])
            for name in ("rho", "scale", "whiten", "unwhiten", "limit", "cov_cap")} | {
                "step": step, "profile": profile, "kind": kind, "keep": keep, "base": base,
                "pull": pull}


def _signature(u: UnitModel, case: int) -> tuple[int, ...]:
    """Units share a bucket when (L, M, K, P, D) agree. Splitting by D too, instead of padding
    the inputs to the bucket's largest D, makes more and smaller buckets but spends no kernel
    flops on padded inputs: a win for crowds, which are what the runtime is for (the numbers
    are in benchmarks/bench_runtime.py's results)."""
    p = u.predictors[case]
    return (p.W.shape[1], p.Z.shape[1], p.B.shape[1], p.n_outputs, p.n_inputs)


def stages(model: ModelData, case: int) -> list[list[Bucket]]:
    """Buckets of ``case``, in stages run one after another. At t >= 2 (cases 2-4) every unit
    reads earlier frames only: one stage. At t = 1 a unit reads config(t) of its ancestors
    A_i, so a unit runs in the stage after the last case-1 unit among its ancestors."""
    units = [u for u in model.units if case in u.predictors]
    level: dict[int, int] = {}
    for u in units:  # root first, ancestors before descendants
        if case == 1:
            level[u.unit] = 1 + max((level[a] for a in u.ancestors if a in level), default=-1)
        else:
            level[u.unit] = 0
    out = []
    for lv in sorted(set(level.values())):
        groups: dict[tuple[int, ...], list[UnitModel]] = {}
        for u in units:
            if level[u.unit] == lv:
                groups.setdefault(_signature(u, case), []).append(u)
        keep = 1.0 if model.phase is None else model.phase.keep(model.fps)
        base = -1 if model.phase is None else 2 * model.config_mean.size + PHASE_INPUTS
        pull = 0.0 if model.phase is None else phase_state.guard_pull(model.fps)
        kind = "" if model.phase is None else model.phase.cycle.kind
        out.append([build_bucket(g, case, keep, base, pull, kind) for g in groups.values()])
    return out
