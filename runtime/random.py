"""Counter-based random numbers (NumPy only): the same draws whatever the batch.

A crowd must give every agent the same motion whatever the batch size or the order in which
agents were added, so no agent may share a stream with another. Instead of one generator object
per agent (a Python loop per frame), each standard normal is a pure function of
``(agent key, frame, index)``: the three are mixed by the SplitMix64 finaliser into two
uniforms, turned into a normal by Box-Muller. Vectorised over agents.

Letters: N agents, U streams, K draws per agent.
"""

from __future__ import annotations

import operator

import numpy as np

__all__ = ["agent_keys", "normals", "uniforms"]

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLD = np.uint64(0x9E3779B97F4A7C15)
_FRAME = np.uint64(0xD1B54A32D192ED03)
_S30, _S27, _S31 = np.uint64(30), np.uint64(27), np.uint64(31)


def _mix(x: np.ndarray) -> np.ndarray:
    """SplitMix64 finaliser, elementwise on uint64 (wrapping arithmetic)."""
    x = (x ^ (x >> _S30)) * _M1
    x = (x ^ (x >> _S27)) * _M2
    return x ^ (x >> _S31)


def agent_keys(seed: int, n: int, first: int = 0) -> np.ndarray:
    """Keys (n,) uint64 of agents ``first .. first + n - 1`` of a crowd seeded with ``seed``.

    ``seed`` is any Python or NumPy integer, taken modulo 2**64 (``operator.index`` first: a
    NumPy integer's ``&`` with the 64-bit mask would overflow its own dtype)."""
    seed, n, first = operator.index(seed), operator.index(n), operator.index(first)
    if n < 0 or first < 0:
        raise ValueError(f"agent indices must be >= 0; got n={n}, first={first}")
    with np.errstate(over="ignore"):
        base = _mix(np.uint64(seed & 0xFFFFFFFFFFFFFFFF) * _GOLD + _FRAME)
        idx = np.arange(first, first + n, dtype=np.uint64)
        return _mix(base ^ (idx * _GOLD + _GOLD))


def uniforms(keys: np.ndarray, frame: np.ndarray | int, k: int,
             stream: int | np.ndarray = 0) -> np.ndarray:
    """Uniforms (N, 2 K) in (0, 1) for agents ``keys`` (N,) at ``frame`` (int or (N,)), or
    (N, U, 2 K) for an array of U streams; the first K are independent of ``normals`` of the
    same stream only in distribution, so a caller uses a stream for one or the other."""
    keys = np.asarray(keys, dtype=np.uint64)
    frame = np.broadcast_to(np.asarray(frame, dtype=np.int64), keys.shape).astype(np.uint64)
    streams = np.asarray(stream, dtype=np.uint64)
    with np.errstate(over="ignore"):
        base = _mix((keys ^ (frame * _FRAME))[:, None]
                    ^ (streams.reshape(-1) * _M2 + _GOLD)[None, :])
        j = np.arange(2 * k, dtype=np.uint64)
        bits = _mix(base[:, :, None] + (j + np.uint64(1)) * _GOLD)
    u = ((bits >> np.uint64(11)).astype(np.float64) + 0.5) * (1.0 / 9007199254740992.0)
    return u if streams.ndim else u[:, 0]


def normals(keys: np.ndarray, frame: np.ndarray | int, k: int,
            stream: int | np.ndarray = 0) -> np.ndarray:
    """Standard normals (N, K) for agents ``keys`` (N,) at ``frame`` (int or (N,)), or
    (N, U, K) for an array ``stream`` of U streams (every unit of a bucket at once).

    ``stream`` separates independent uses within one frame (for example each unit of the
    model), so draws never repeat across units.
    """
    u = uniforms(keys, frame, k, stream)
    return np.sqrt(-2.0 * np.log(u[..., :k])) * np.cos(2.0 * np.pi * u[..., k:])
