"""The fast frame step: every unit of one case predicted in a few stacked array operations.

``sampler.step`` (the reference) loops over the units of the model and calls each unit's
``SLFMPredictor.predict``. Here the units of one case of equation (2) are packed once, when a
``Plan`` is built, into *buckets* of units that share the latent count L, inducing count M, the
``B`` height K, the output count P and the input count D. A frame then
costs one gather, one kernel matmul, the whitening, the covariance (the upper triangle of
V^T V from precomputed blocks of C = B^T B, then one small product for the W sandwich) and one
written-out Cholesky draw per bucket (five buckets for the CMU walk model: the root, the 3-DOF
joints of three input sizes and the 2-DOF joints), with no Python loop over agents or joints.
Forward kinematics for the dynamic feature runs level by level of the hierarchy (joints of
equal depth together). With ``threads`` > 1 the whole frame (prediction, FK, root) runs over
contiguous rows in threads.

Everything query-independent is precomputed per bucket (section 5's SLFM, ``predictor.py``):
with x standardised and divided by the lengthscales, the squared distance of equation (1)'s SE
kernel is

    |a_l * x - b_l - Z'_lm|^2 = sum_d x_d^2 a_ld^2 - 2 x . a_l (b_l + Z'_lm) + |b_l + Z'_lm|^2

(``a_l = 1 / (x_scale ls_l)``, ``b_l = x_mean a_l``, ``Z'_l = Z_l / ls_l``), so the log kernel
rows of all L latents and M inducing inputs are ``x @ G + (x^2 @ S)`` (broadcast over m) ``+ c``:
one matmul of D x LM per bucket (and a small D x L one).

The random draws are those of ``random.normals`` for stream ``1 + 5 unit + case``, computed for
all units of a bucket at once, and the draw is ``sampler._draw``'s (the lower Cholesky factor
of the covariance times scaled normals), so a ``Plan`` step gives the frames of
``sampler.step`` for the same keys, to rounding (``tests/runtime/test_batched.py``).

Letters: N agents, U units in a bucket, D inputs, L latents, M inducing, K rows of B, P outputs,
J joints.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields

import numpy as np

from . import features as ft
from . import phase_state, postprocess
from .cycle import PHASE_INPUTS
from .model import Model, UnitModel
from .random import _FRAME, _GOLD, _M2, _mix, agent_keys, normals
from .rotations import expmap_to_quat, quat_from_yaw, quat_mul, quat_to_matrix
from .sampler import Variants, chol_lower, sym_sqrt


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
    (U, P, P) and per-component ``limit`` (U, P), the covariance trace cap ``cov_cap`` (U,),
    ``keep``, the fraction of the previous residual kept each frame (the residual's
    reversion), ``base``, where the previous frame's residual sits in the history (the units
    predict its change), and ``pull``, the guard's pull per frame at a limit."""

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


def _bucket(units: list[UnitModel], case: int, keep: float = 1.0, base: int = -1,
            pull: float = 0.0) -> Bucket:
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
        **_phase_arrays(units, keep, base, pull))


def _phase_arrays(units: list[UnitModel], keep: float, base: int, pull: float
                  ) -> dict[str, object]:
    """A phase model's per-unit innovation poles and scales and its guard, stacked, the
    previous residual's ``keep`` factor and its place ``base`` in the history (none for the
    paper's model)."""
    if units[0].rho is None:
        return {}
    return {name: np.stack([getattr(u, name) for u in units])
            for name in ("rho", "scale", "whiten", "unwhiten", "limit", "cov_cap")} | {
                "keep": keep, "base": base, "pull": pull}


def _signature(u: UnitModel, case: int) -> tuple[int, ...]:
    """Units share a bucket when (L, M, K, P, D) agree. Splitting by D too (instead of padding
    the inputs to the bucket's largest D) costs two more buckets on the CMU walk model and
    saves a third of the joints' kernel flops: 1000 agents 45 -> 43 ms a frame, one variant
    alone 0.86 -> 1.02 ms a frame (crowds are what the runtime is for)."""
    p = u.predictors[case]
    return (p.W.shape[1], p.Z.shape[1], p.B.shape[1], p.n_outputs, p.n_inputs)


def _stages(model: Model, case: int) -> list[list[Bucket]]:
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
        out.append([_bucket(g, case, keep, base, pull) for g in groups.values()])
    return out


def bucket_normals(keys: np.ndarray, frame: np.ndarray, streams: np.ndarray, k: int
                   ) -> np.ndarray:
    """``random.normals(keys, frame, k, stream=s)`` for every stream s of ``streams`` (U,) at
    once: (N, U, k). Same SplitMix64 / Box-Muller arithmetic, vectorised over streams."""
    keys = np.asarray(keys, dtype=np.uint64)
    frame = np.broadcast_to(np.asarray(frame, dtype=np.int64), keys.shape).astype(np.uint64)
    with np.errstate(over="ignore"):
        base = _mix((keys ^ (frame * _FRAME))[:, None] ^ (streams * _M2 + _GOLD)[None, :])
        j = np.arange(2 * k, dtype=np.uint64)
        bits = _mix(base[:, :, None] + (j + np.uint64(1)) * _GOLD)
    u = ((bits >> np.uint64(11)).astype(np.float64) + 0.5) * (1.0 / 9007199254740992.0)
    return np.sqrt(-2.0 * np.log(u[..., :k])) * np.cos(2.0 * np.pi * u[..., k:])


CHUNK = 8
"""Agents are processed in chunks of ``CHUNK`` rows padded with copies of real rows: every
matrix product then has the same shape whatever the crowd size, so an agent's arithmetic (and,
since the sampler amplifies rounding, its whole future) does not depend on how many agents share
its step or where it sits among them. NumPy's BLAS rounds a row of an (N, D) @ (D, M) product
differently for different N (measured: 2e-14 between N = 1 and N = 1000), so without chunks
the same seed gives visibly different agents after about a second (test_batched.py). 8 rows:
a lone variant pays for 8 (measured CPU time for 240 frames of the CMU walk model: 0.23 s with
chunks of 4, 0.29 s with 8, 0.40 s with 16) while 1000 agents lose ~5 % against 16."""


_POOLS: dict[int, ThreadPoolExecutor] = {}


def _pool(n: int) -> ThreadPoolExecutor:
    if n not in _POOLS:
        _POOLS[n] = ThreadPoolExecutor(n, thread_name_prefix="varimo-crowd")
    return _POOLS[n]


THREAD_ROWS = 256
"""Fewest rows per thread in ``Plan.map_rows``: below that, threads lose to the GIL (measured,
30 Hz CMU walk model, two threads: 100 agents 12.1k agent-frames/s against 18.6k on one)."""

BLOCK = 128 * CHUNK
"""Rows per pass of ``Plan.predict_units`` (1024: ~70 MB of temporaries on the CMU walk model)."""


def predict(b: Bucket, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (U, nc, C, P) and covariance (U, nc, C, P, P) of every unit of ``b`` for inputs
    ``x`` (U, nc, C, D) (nc chunks of C agents): ``SLFMPredictor.predict`` for all at once."""
    U, _, L, M, K, P = b.shape
    nc, c = x.shape[1:3]
    e = (x @ b.G[:, None] + b.c[:, None, None, :]).reshape(U, nc, c, L, M)
    e += ((x * x) @ b.S[:, None])[..., None]
    np.minimum(e, 0.0, out=e)
    # kernel values below e^-300 are set to 0: they change nothing measurable, but their
    # products underflow to subnormal numbers, which made the matmuls 100x slower
    e[e < -300.0] = -np.inf
    h = np.exp(e).transpose(0, 3, 1, 2, 4)  # (U, L, nc, C, M), rows of C strided by L M
    a = h @ b.RT[:, :, None]  # whitened rows a_l = R_l h_l
    g = np.einsum("ulncm,ulm->ulnc", a, b.mw)
    mean = b.y_mean[:, None, None, :] + np.einsum("ulnc,upl->uncp", g, b.Ws)
    # Gamma = I - s_K diag_l |a_l|^2 + s_V V^T V with V_l = B_l a_l; its upper triangle
    # (V_l . V_m = a_l^T C_lm a_m, m >= l) costs L(L+1)/2 M^2 per query instead of L^2 K M
    # for V itself (K = L M sparse): 35 % fewer flops on the 3-DOF joints, half on the root.
    # C = B^T B has norm <= 1 (B is the inverse Cholesky factor of I + ...), so this loses
    # nothing to cancellation.
    gam = np.empty((U, nc, c, L, L))
    for l in range(L):
        w = (a[:, l] @ b.CT[l][:, None]).reshape(U, nc, c, L - l, M)
        gam[..., l, l:] = np.einsum("uncjm,ujncm->uncj", w, a[:, l:])
        gam[..., l + 1:, l] = gam[..., l, l + 1:]
    gam *= b.s_V[:, None]
    il = np.arange(L)
    gam[..., il, il] += 1.0 - b.s_K[:, None] * np.einsum("ulncm,ulncm->uncl", a, a)
    # cov_pr = sum_lm Ws_pl Gamma_lm Ws_rm as one (C, L^2) @ (L^2, P^2) product per chunk
    # (a three-operand einsum took 18 times as long)
    cov = (gam.reshape(U, nc, c, L * L) @ b.WW[:, None]).reshape(U, nc, c, P, P)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    ip = np.arange(P)
    cov[..., ip, ip] += b.noise[:, None, None, :]
    return mean, cov


def draw(mean: np.ndarray, cov: np.ndarray, z: np.ndarray, variation: np.ndarray,
         scale: np.ndarray | None = None) -> np.ndarray:
    """``sampler._draw`` elementwise over leading axes: mean + sqrt(variation) S L z with L the
    lower Cholesky factor of cov (``sampler.chol_lower``: unique, so independent of the batch)
    and S = diag(``scale``) (a phase model's innovation scale; none for the paper's model).
    mean, z, scale (..., P); cov (..., P, P); variation (...)."""
    lz = np.einsum("...pk,...k->...p", chol_lower(cov), z)
    if scale is not None:
        lz *= scale
    return mean + np.sqrt(variation)[..., None] * lz


def guard(b: Bucket, y: np.ndarray, hits: np.ndarray | None) -> np.ndarray:
    """A phase model's residuals ``y`` (U, nc, C, P) pulled back by the guard
    (``phase_state.py``): in the whitened basis of the takes' residuals, a component past
    ``GUARD_SOFT`` of its limit is pulled towards 0 by a fraction of itself that grows
    quadratically to ``b.pull`` at the limit, and clamped there; ``hits`` (nc, C) counts the
    pulled units per agent, in place."""
    w = _small_matmul(y, b.whiten)
    lim = b.limit[:, None, None]
    r = np.abs(w) / lim
    over = r > phase_state.GUARD_SOFT
    if not np.any(over):
        return y
    pulled = over.any(-1)
    if hits is not None:
        hits += pulled.sum(0)
    excess = np.clip((r - phase_state.GUARD_SOFT) / (1.0 - phase_state.GUARD_SOFT), 0.0, 1.0)
    w = np.clip(w * (1.0 - b.pull * excess * excess), -lim, lim)
    # only the pulled units change: a round trip through the basis would round the others
    return np.where(pulled[..., None], _small_matmul(w, b.unwhiten), y)


def _small_matmul(y: np.ndarray, m: np.ndarray) -> np.ndarray:
    """``y @ m`` per unit, y (U, nc, C, P), m (U, P, Q), as P written-out multiply-adds: einsum
    and BLAS sum in an order that depends on nc, and an agent's bits must not."""
    out = y[..., 0, None] * m[:, None, None, 0, :]
    for p in range(1, y.shape[-1]):
        out += y[..., p, None] * m[:, None, None, p, :]
    return out


@dataclass(frozen=True)
class Plan:
    """Everything query-independent of a model, built once (``Plan.build``): per case its
    stages of buckets, the first-frame distribution's square root, forward-kinematics levels
    over ``fk_joints``: the joints whose dynamic feature some predictor reads, the feet (for
    steering) and their ancestors. The others' positions are never used, so FK skips them
    (on the CMU skeleton the fingers and eyes: 21 of 43 joints)."""

    model: Model
    stages: dict[int, list[list[Bucket]]]
    first_root: np.ndarray
    levels: tuple[tuple[np.ndarray, np.ndarray], ...]
    offsets: np.ndarray
    fk_joints: np.ndarray
    threads: int = 1

    @classmethod
    def build(cls, model: Model, threads: int = 1) -> Plan:
        """Precompute ``model``'s buckets; ``threads`` > 1 steps large crowds in that many
        threads (see ``map_rows``)."""
        if not (isinstance(threads, (int, np.integer)) and threads >= 1):
            raise ValueError(f"threads must be a positive integer; got {threads!r}")
        if model.phase is not None:
            root = phase_state.sqrt_start(model.phase)
        else:
            k = model.first_index.size
            root = sym_sqrt(model.first_cov) if k else np.zeros((0, 0))
        parents = model.skeleton.parents
        depth = np.zeros(model.n_joints, dtype=np.int64)
        for j in range(1, model.n_joints):
            depth[j] = depth[parents[j]] + 1
        need = np.zeros(model.n_joints, dtype=bool)
        need[list(model.feet)] = True
        dc, ds, j = model.config_mean.size, ft.state_size(model.n_joints), model.n_joints
        for u in model.units if model.phase is None else ():  # phase models read no FK
            for idx in u.inputs.values():
                e = idx % ds - dc  # offset into the dynamic part of its lag's block
                need[e[(e >= 0) & (e < 3 * j)] // 3] = True
        for k in range(j - 1, 0, -1):  # parents come before children
            if need[k]:
                need[parents[k]] = True
        need[0] = True
        levels = tuple((np.nonzero((depth == d) & need)[0], parents[(depth == d) & need])
                       for d in range(1, int(depth.max()) + 1) if np.any((depth == d) & need))
        cases = ft.CASES if model.phase is None else (phase_state.PHASE_CASE,)
        return cls(model, {c: _stages(model, c) for c in cases}, root, levels,
                   np.asarray(model.skeleton.offsets, dtype=float), np.nonzero(need)[0],
                   int(threads))

    @property
    def start_root(self) -> np.ndarray:
        """A phase model's start covariance square root (``phase_state.sqrt_start``)."""
        return self.first_root

    @property
    def steady_case(self) -> int:
        """The case of every frame after the first few (4, or a phase model's 0)."""
        return 4 if self.model.phase is None else phase_state.PHASE_CASE

    def configs(self, s: State) -> np.ndarray:
        """The newest config (N, Dc) of agents ``s``: the history's head for the paper's model,
        the mean at the phase plus the residual for a phase model."""
        if self.model.phase is not None:
            return phase_state.config(self, s)
        return s.hist[:, :self.model.config_mean.size]

    def frame_cases(self, t: np.ndarray) -> np.ndarray:
        """The case each agent at frame index ``t`` (N,) is in."""
        if self.model.phase is not None:
            return self.model.phase.frame_cases(t)
        return np.minimum(np.asarray(t) + 1, 4)

    def flops_per_agent(self, case: int | None = None) -> int:
        """Predictor flops of one agent-frame in ``case`` (default the steady one)."""
        case = self.steady_case if case is None else case
        return sum(b.flops(1) for st in self.stages[case] for b in st)

    def pose(self, config: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local rotations (N, J, 4) of configs (N, Dc) (``features.config_to_pose``: the
        root's entry is its tilt) and ``features.heading_positions`` (N, J, 3) at
        ``fk_joints`` (0 elsewhere), with FK one hierarchy level at a time."""
        q, h = ft.config_to_pose(config, self.model.n_joints)
        n, j = q.shape[:2]
        local = np.zeros((n, j, 3, 3))
        local[:, self.fk_joints] = quat_to_matrix(q[:, self.fk_joints])
        world = np.empty_like(local)
        pos = np.zeros((n, j, 3))
        world[:, 0] = local[:, 0]
        pos[:, 0, 1] = h
        for js, ps in self.levels:
            wp = world[:, ps]
            world[:, js] = wp @ local[:, js]
            pos[:, js] = pos[:, ps] + (wp @ self.offsets[js][..., None])[..., 0]
        return q, pos

    def heading_positions(self, config: np.ndarray) -> np.ndarray:
        """``features.heading_positions`` (N, J, 3) at ``fk_joints`` (0 elsewhere)."""
        return self.pose(config)[1]

    def map_rows(self, n: int, work) -> None:
        """Run ``work(lo, hi)`` over rows [0, n) (n a multiple of ``CHUNK``): at once, or with
        ``threads`` > 1 over that many contiguous CHUNK-aligned parts in threads (NumPy
        releases the GIL inside matmul, einsum and large ufunc loops). Rows never interact and
        every chunk has the same shape, so the split changes no bit of the result."""
        parts = min(self.threads, n // THREAD_ROWS)
        if parts <= 1:
            work(0, n)
            return
        cuts = [CHUNK * round(k * n / (parts * CHUNK)) for k in range(parts + 1)]
        list(_pool(parts).map(lambda k: work(cuts[k], cuts[k + 1]), range(parts)))

    def predict_units(self, case: int, hist: np.ndarray, keys: np.ndarray, frame: np.ndarray,
                      variation: np.ndarray, noise: np.ndarray | None = None,
                      hits: np.ndarray | None = None) -> None:
        """Sample every unit of ``case`` into ``hist[:, :Dc]`` (the newest config) in place.

        The agent count N must be a multiple of ``CHUNK``. Agents go through in blocks of at
        most ``BLOCK`` rows, bounding the temporaries whatever N (threads split the rows one
        level up, in ``map_rows``). Phase models also pass ``noise`` (N, Dc), the state of each
        output's low-passed innovations (updated in place, ``phase_state.py``), and ``hits``
        (N,), counting the units the guard clamped.
        """
        n = hist.shape[0]
        frame = np.broadcast_to(np.asarray(frame), (n,))
        for stage in self.stages[case]:
            for b in stage:
                for a in range(0, n, BLOCK):
                    self._predict_rows(b, hist, keys, frame, variation, a, min(n, a + BLOCK),
                                       noise, hits)

    @staticmethod
    def _predict_rows(b: Bucket, hist: np.ndarray, keys: np.ndarray, frame: np.ndarray,
                      variation: np.ndarray, lo: int, hi: int, noise: np.ndarray | None = None,
                      hits: np.ndarray | None = None) -> None:
        nc = (hi - lo) // CHUNK
        x = np.ascontiguousarray(hist[lo:hi, b.idx].transpose(1, 0, 2)).reshape(
            b.idx.shape[0], nc, CHUNK, -1)
        mean, cov = predict(b, x)
        if b.base >= 0:  # a phase model predicts the change of the previous residual
            prev = hist[lo:hi, b.base + b.outputs].reshape(nc, CHUNK, *b.outputs.shape)
            mean += b.keep * prev.transpose(2, 0, 1, 3)
        z = bucket_normals(keys[lo:hi], frame[lo:hi], b.streams, b.outputs.shape[1])
        scale = None
        if b.rho is not None and noise is not None:
            # low-passed innovations (phase_state.py): z <- rho z + (1 - rho) n
            z = b.rho * noise[lo:hi, b.outputs] + (1.0 - b.rho) * z
            noise[lo:hi, b.outputs] = z
            # a draw never more uncertain than the unit ever is on the takes (phase_state.py)
            tr = np.trace(cov, axis1=-2, axis2=-1)
            scale = b.scale[:, None, None] * np.sqrt(np.minimum(1.0, b.cov_cap[:, None, None]
                                                               / np.maximum(tr, 1e-300)))[
                ..., None]
        z = z.reshape(nc, CHUNK, *z.shape[1:]).transpose(2, 0, 1, 3)
        y = draw(mean, cov, z, variation[lo:hi].reshape(nc, CHUNK), scale)  # (U, nc, C, P)
        if b.limit is not None:
            y = guard(b, y, None if hits is None else hits[lo:hi].reshape(nc, CHUNK))
        hist[lo:hi, b.outputs] = y.transpose(1, 2, 0, 3).reshape(hi - lo, *b.outputs.shape)

    def first_frame(self, hist: np.ndarray, keys: np.ndarray, variation: np.ndarray) -> None:
        m = self.model
        k = m.first_index.size
        if k:
            z = normals(keys, 0, k, stream=0)
            zr = (z.reshape(-1, CHUNK, k) @ self.first_root.T).reshape(-1, k)
            hist[:, m.first_index] = m.first_mean + np.sqrt(variation)[:, None] * zr
        self.predict_units(1, hist, keys, np.zeros(len(keys), dtype=np.int64), variation)


@dataclass
class State:
    """N agents (any frame indices): ``hist`` the stacked history of the next frame t: for the
    paper's model (N, 3 Ds) = [S(t), S(t-1), S(t-2)] of ``features.stack_history``
    (S = [config, dynamic]), for a phase model (N, 2 Ds) = [S(t), S(t-1)] of
    ``phase_state.py``; heading-frame positions ``pos`` (N, J, 3) of the newest frame; heading
    ``yaw`` (N,); ground (N, 2); ``keys`` (N,); ``variation`` (N,); next frame index ``t``
    (N,); and a phase model's ``phase``, ``log_rate``, ``rate_mean`` (N,), the state of its
    low-passed innovations ``noise`` (N, Dc), guard counts ``guard`` (N,), and a repeated
    one-shot action's transition offset ``carry`` (N, Dc) and progress ``blend`` (N,)
    (zero-sized for the paper's model)."""

    hist: np.ndarray
    pos: np.ndarray
    yaw: np.ndarray
    ground: np.ndarray
    keys: np.ndarray
    variation: np.ndarray
    t: np.ndarray
    phase: np.ndarray
    log_rate: np.ndarray
    rate_mean: np.ndarray
    noise: np.ndarray
    guard: np.ndarray
    carry: np.ndarray
    blend: np.ndarray

    @classmethod
    def start(cls, model: Model, keys: np.ndarray, variation: np.ndarray | float = 1.0,
              yaw: np.ndarray | float = 0.0, ground: np.ndarray | None = None) -> State:
        """Agents before their first frame."""
        n = len(keys)
        dc = model.config_mean.size
        if model.phase is None:
            ds = ft.state_size(model.n_joints)
            hist = np.zeros((n, 3 * ds))
            for k in range(3):
                hist[:, k * ds:k * ds + dc] = model.config_mean
        else:
            hist = np.zeros((n, 2 * (2 * dc + PHASE_INPUTS)))
        m = n if model.phase is not None else 0
        return cls(hist, np.zeros((n, model.n_joints, 3)),
                   np.broadcast_to(np.asarray(yaw, float), (n,)).copy(),
                   np.zeros((n, 2)) if ground is None else
                   np.broadcast_to(np.asarray(ground, float), (n, 2)).copy(),
                   np.asarray(keys, dtype=np.uint64).copy(),
                   np.broadcast_to(np.asarray(variation, float), (n,)).copy(),
                   np.zeros(n, dtype=np.int64), np.zeros(m), np.zeros(m), np.zeros(m),
                   np.zeros((m, dc if m else 0)), np.zeros(m, dtype=np.int64),
                   np.zeros((m, dc if m else 0)), np.ones(m))

    def rows(self, lo: int, hi: int) -> State:
        """Rows [lo, hi) as views (``advance`` on them updates this state)."""
        return self.take(slice(lo, hi))

    def take(self, idx) -> State:
        """Rows ``idx``: views for a slice, copies for an index array. A paper model's
        zero-sized phase fields stay as they are."""
        n = len(self.keys)
        return State(*(a[idx] if len(a) == n and n else a for a in self.arrays()))

    def put(self, idx, other: State, n: int | None = None) -> None:
        """Write the first ``n`` rows of ``other`` (all by default) into rows ``idx``."""
        for a, b in zip(self.arrays(), other.arrays(), strict=True):
            if len(a) == len(self.keys) and len(b):
                a[idx] = b[:n]

    def arrays(self) -> tuple[np.ndarray, ...]:
        return tuple(getattr(self, f.name) for f in fields(self))


def advance(plan: Plan, s: State, case: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample the next frame of agents that are all in ``case`` (any frame indices in case 4,
    or in a phase model's ``PHASE_CASE``), updating the state in place (so ``s`` may hold
    views of larger buffers). The root is not moved (``root_pose`` integrates it). Returns the
    new config (N, Dc) and the local rotations (N, J, 4) it gives (the root's entry is its
    tilt only)."""
    m = plan.model
    if m.phase is not None:
        if case == phase_state.START_CASE:
            phase_state.start(plan, s)
        else:
            phase_state.advance(plan, s)
        cfg = phase_state.config(plan, s)
        q, pos = plan.pose(cfg)
        s.pos[...] = pos
        s.t += 1
        return cfg, q
    ds = ft.state_size(m.n_joints)
    dc = m.config_mean.size
    s.hist[:, ds:] = s.hist[:, :2 * ds]
    s.hist[:, :dc] = m.config_mean
    if case == 1:
        plan.first_frame(s.hist, s.keys, s.variation)
    else:
        plan.predict_units(case, s.hist, s.keys, s.t, s.variation)
    cfg = s.hist[:, :dc]
    q, pos = plan.pose(cfg)
    if case == 1:
        s.hist[:, dc:ds] = 0.0
    else:
        s.hist[:, dc:ds] = ((pos - s.pos) * m.fps).reshape(len(pos), -1)
    s.pos[...] = pos
    s.t += 1
    return cfg, q


def place(s: State, cfg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World root translations (N, 3) and rotations (N, 4) of agents at ``s.yaw`` and
    ``s.ground`` with the height and tilt of their configs ``cfg`` (N, Dc) (the formula of
    ``features.integrate_root``, so a placed root is bit for bit an integrated one)."""
    q = quat_mul(quat_from_yaw(s.yaw), expmap_to_quat(cfg[:, 4:7]))
    trans = np.stack([s.ground[:, 0], cfg[:, 3], s.ground[:, 1]], axis=-1)
    return trans, q


def root_pose(model: Model, s: State, cfg: np.ndarray, first: bool
              ) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the root (``features.integrate_root``; at t = 0 place it), updating ``s.yaw``
    and ``s.ground`` in place; returns world root translations (N, 3) and rotations (N, 4)."""
    if first:
        return place(s, cfg)
    yaw, ground, q, trans = ft.integrate_root(cfg[:, :ft.ROOT_DIMS], s.yaw, s.ground,
                                              model.fps)
    s.yaw[...] = yaw
    s.ground[...] = ground
    return trans, q


def step(plan: Plan, s: State, case: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``sampler.step`` for agents all in ``case``: root translations (N, 3), world root
    rotations (N, 4), local rotations (N, J, 4) (the root's entry is the world rotation).
    The whole frame runs in ``plan.threads`` threads over contiguous rows (``map_rows``)."""
    n = len(s.keys)
    trans, q = np.empty((n, 3)), np.empty((n, 4))
    rots = np.empty((n, plan.model.n_joints, 4))

    def work(lo: int, hi: int) -> None:
        part = s.rows(lo, hi)
        cfg, rots[lo:hi] = advance(plan, part, case)
        trans[lo:hi], q[lo:hi] = root_pose(plan.model, part, cfg, case == 1)
        rots[lo:hi, 0] = q[lo:hi]

    plan.map_rows(n, work)
    return trans, q, rots


def sample(model: Model, n_variants: int, n_frames: int, seed: int = 0,
           variation: float | np.ndarray = 1.0, yaw: float | np.ndarray = 0.0,
           ground: np.ndarray | None = None, first_agent: int = 0,
           smooth: bool = True, feet: bool = True, anchor: bool = False,
           plan: Plan | None = None) -> Variants:
    """Drop-in for ``sampler.sample`` on the batched path: the same arguments (plus a prebuilt
    ``plan``), the same frames to rounding, and the same section-6 post-processing of the whole
    clips (``smooth``, ``feet``, ``anchor``: ``postprocess.finish``, as ``sampler.sample``)."""
    n_variants, n_frames = int(n_variants), int(n_frames)
    if n_variants < 1 or n_frames < 1:
        raise ValueError(f"n_variants and n_frames must be >= 1; got {n_variants}, {n_frames}")
    if np.any(np.asarray(variation) < 0):
        raise ValueError(f"variation must be >= 0; got {variation}")
    trans, rots = sample_raw(model, n_variants, n_frames, seed, variation, yaw, ground,
                             first_agent, plan)
    trans, rots = postprocess.finish(model, trans, rots, smooth, feet, anchor)
    return Variants(trans, rots, model)


def sample_raw(model: Model, n_variants: int, n_frames: int, seed: int = 0,
               variation: float | np.ndarray = 1.0, yaw: float | np.ndarray = 0.0,
               ground: np.ndarray | None = None, first_agent: int = 0,
               plan: Plan | None = None, on_frame: Callable[[], None] | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """The model's frames before post-processing: root translations (V, F, 3) and local
    rotations (V, F, J, 4) (``sampler.sample(..., smooth=False, feet=False)``); ``on_frame``
    is called after every frame."""
    plan = Plan.build(model) if plan is None else plan
    keys = pad(agent_keys(seed, n_variants, first_agent))
    n = len(keys)
    var = pad(np.broadcast_to(np.asarray(variation, float), (n_variants,)))
    yaw = pad(np.broadcast_to(np.asarray(yaw, float), (n_variants,)))
    ground = None if ground is None else pad(
        np.broadcast_to(np.asarray(ground, float), (n_variants, 2)))
    s = State.start(model, keys, var, yaw, ground)
    trans = np.empty((n, n_frames, 3))
    rots = np.empty((n, n_frames, model.n_joints, 4))
    for t in range(n_frames):
        trans[:, t], _, rots[:, t] = step(plan, s, int(plan.frame_cases(np.array([t]))[0]))
        if on_frame is not None:
            on_frame()
    return trans[:n_variants], rots[:n_variants]


def pad(a: np.ndarray) -> np.ndarray:
    """``a`` (N, ...) padded to a multiple of ``CHUNK`` rows with copies of its first row."""
    a = np.asarray(a)
    extra = (-len(a)) % CHUNK
    return np.concatenate([a, np.repeat(a[:1], extra, axis=0)]) if extra else a.copy()
