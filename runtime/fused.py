"""A planted crowd's steady frames in one compiled call (``Plan.planted``), and ``Crowd.record``
in blocks of them.

With the compiled backend, a frame of a planted phase model that no steering or
following touches is a fixed chain of compiled kernels (``varimo.fast.planted``);
``Plan.planted`` runs that chain for many frames in one call, and so leaves out the Python
between the kernels, which was half a lone variant's time. ``applies`` says when a group of a
crowd's agents may take it; ``Crowd._advance_group`` then steps them with ``step_rows`` and
``record`` runs its steady frames through ``record_blocks``, ``BLOCK_FRAMES`` at a time (its
buffers stay small, and the progress callback still comes every frame). The frames are the
bits the kernels give one call at a time (``tests/runtime/test_fused.py``).

Letters: N agents, F frames, J joints.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from . import steering
from .phase_state import PHASE_CASE
from .state import State

__all__ = ["BLOCK_FRAMES", "applies", "record", "record_blocks", "step_rows"]

#: frames ``record_blocks`` runs per call: large enough that a call's dispatch is nothing
#: against its frames, small enough that its buffers (F x N x (4 J + 7) doubles) are not a
#: second copy of a long recording
BLOCK_FRAMES = 64


def applies(crowd, case: int, targets: steering.Targets | None) -> bool:
    """Whether agents of ``crowd`` in ``case`` with ``targets`` (their rows; None: none) may be
    stepped by the one-call path: compiled and planted, steady, steered and followed by
    nothing."""
    return (case == PHASE_CASE and crowd.feet == "plant" and crowd.plan.planted is not None
            and (targets is None or not np.any(targets.mode != steering.NONE)))


def step_rows(plan, part: State, lock, out, lo: int, hi: int) -> None:
    """One frame of agents ``part`` (rows [lo, hi) of the group, n = hi - lo) with lock state
    ``lock`` into rows [lo, hi) of the frame ``out``'s root positions (N, 3), root rotations
    (N, 4) and local rotations (N, J, 4); through contiguous float64 copies where a caller's
    ``out`` arrays are not (the kernel is compiled for those only)."""
    arrays = (out.root_positions, out.root_rotations, out.rotations)
    if all(a.dtype == np.float64 and a.flags.c_contiguous for a in arrays):
        plan.planted.run(part, lock, 1, *(a[lo:hi][None] for a in arrays))
        return
    tmp = tuple(np.empty((1, hi - lo) + a.shape[1:]) for a in arrays)
    plan.planted.run(part, lock, 1, *tmp)
    for a, b in zip(arrays, tmp, strict=True):
        a[lo:hi] = b[0]


def record(crowd, frames: int, on_frame: Callable[[], None] | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """``Crowd.record``'s clips (N, F, 3) and (N, F, J, 4) of ``frames`` frames (checked): one
    ``crowd.step`` a frame until every agent is steady and ``applies``, then the rest in
    blocks (``record_blocks``)."""
    n, j = crowd.n_agents, crowd.model.n_joints
    trans, rots = np.empty((n, frames, 3)), np.empty((n, frames, j, 4))
    t = 0
    while t < frames:
        if (n and crowd.footlock is not None and crowd._state.t[:n].min() > 0
                and applies(crowd, PHASE_CASE, crowd._targets.take(slice(0, n)))):
            # up to where a callback's command (not expected of a progress bar) stops it
            t = record_blocks(crowd, trans, rots, t, on_frame)
            continue
        f = crowd.step()
        trans[:, t] = f.root_positions
        rots[:, t] = f.rotations
        t += 1
        if on_frame is not None:
            on_frame()
    return trans, rots


def record_blocks(crowd, trans: np.ndarray, rots: np.ndarray, t0: int,
                  on_frame: Callable[[], None] | None = None) -> int:
    """Frames ``t0`` on of ``crowd.record`` for its agents, all steady and ``applies``: into
    ``trans`` (N, F, 3) and ``rots`` (N, F, J, 4), in blocks over the plan's threads; the
    crowd's frame buffers end up holding the last frame. ``on_frame`` is called for each frame
    after its block; should it steer an agent, the recording goes on frame by frame from the
    block's end (the command then acts up to ``BLOCK_FRAMES`` frames late). Returns the next
    frame to record. A non-finite frame raises, as ``Crowd.step`` does."""
    n, frames = trans.shape[0], trans.shape[1]
    plan, s, lk = crowd.plan, crowd._state, crowd._lock
    n_pad = n + (-n) % plan.chunk
    for a in s.arrays() if n < n_pad else ():  # padding rows copy row 0, as a step's do
        if len(a) == len(s.keys):
            a[n:n_pad] = a[0]
    j = rots.shape[2]
    t = t0
    while t < frames:
        f = min(BLOCK_FRAMES, frames - t)
        parts = {}

        def work(lo: int, hi: int, f: int = f, parts=parts) -> None:
            # each part its own contiguous buffers: one compiled signature for every call
            k = hi - lo
            out = np.empty((f, k, 3)), np.empty((f, k, 4)), np.empty((f, k, j, 4))
            parts[lo] = (plan.planted.run(s.rows(lo, hi), lk.take(slice(lo, hi)), f, *out),
                         hi, out)

        plan.map_rows(n_pad, work)
        good = min(p[0] for p in parts.values())  # a part stops at its first bad frame
        last = min(good, f - 1)  # the bad frame, or the block's last
        for lo, (_, hi, (tr, q, r)) in parts.items():
            m = max(0, min(hi, n) - lo)
            trans[lo:lo + m, t:t + good] = tr[:good, :m].transpose(1, 0, 2)
            rots[lo:lo + m, t:t + good] = r[:good, :m].transpose(1, 0, 2, 3)
            for b, x in zip(crowd._out, (tr, q, r), strict=True):
                b[lo:hi] = x[last]
        for _ in range(good if on_frame is not None else 0):
            on_frame()
        if good < f:
            crowd._fail(type(crowd._out)(*(b[:n] for b in crowd._out)))
        t += f
        if on_frame is not None and not applies(crowd, PHASE_CASE,
                                                crowd._targets.take(slice(0, n))):
            break
    return t
