"""The rest of a frame, compiled: clock, config, pose with FK, root; agent by agent.

Each kernel is the NumPy function it names, written as a loop over agents with every sum in a
fixed order, so an agent's bits do not depend on the batch (as ``kernel.py``):

- ``clock_step``: ``phase_state.advance`` up to the predictors: the history shift, the clock
  (``cycle.Clock.advance``, an Ornstein-Uhlenbeck step of the log rate), the phase inputs
  (``cycle.phase_inputs``) and the cleared residual;
- ``phase_config``: the velocity block of the history, then ``phase_state.config``: the
  Fourier (or cosine) series of ``cycle.Cycle.mean`` at the phase, times the rate on the rate
  entries, plus the residual, a repeated one-shot action's fading carry, the texture normals,
  the held entries at their mean;
- ``pose``: ``features.config_to_pose`` (exponential maps to quaternions) and the forward
  kinematics of ``Plan.pose`` over the joints it needs, parents before children;
- ``root``: ``features.integrate_root`` (or, with ``integrate`` off, ``stepper.place``).

Math goes through libm (``math.cos`` ...), which may round an ulp differently from NumPy's
loops: the backends agree to rounding, not bit for bit. NumPy's error model: a division by 0
gives an inf or NaN, which the runtime's NumericalError checks catch, as on the NumPy path.

Letters: N agents, J joints, B basis functions, Dc config entries, Ds = 2 Dc + 3.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import scalar as sc
from .rng import normals_into

__all__ = ["clock_step", "phase_config", "pose", "root"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi
#: clock kinds of ``clock_step`` (``cycle.CYCLIC``, one-shot held, one-shot repeated)
CYCLIC, HOLD, REPEAT = 0, 1, 2
#: ``rotations._EPS``: a quaternion shorter than this normalises to the identity
_EPS = 1e-12


@njit(nogil=True, cache=True, error_model="numpy")
def clock_step(hist, phase, log_rate, rate_mean, shift, variation, keys, t, before, kind, a,
               wz, lr_min, lr_max, lr_mean, fps, dc, ds, stream):
    """One clock step of agents (N,) in place: ``hist`` (N, 2 Ds) shifted by one frame, new
    ``phase`` and ``log_rate``, the phase inputs written, the residual cleared; ``before``
    (N,) gets the old phases; the phase advances at exp(log rate + ``shift`` (N,)). ``a`` is
    the OU step's decay, ``wz`` its innovation's spread (``within_sd sqrt(1 - a^2)``),
    ``kind`` one of CYCLIC, HOLD, REPEAT."""
    z = np.empty(1)
    for n in range(hist.shape[0]):
        for i in range(ds):
            hist[n, ds + i] = hist[n, i]
        normals_into(keys[n], t[n], stream, z)
        zn = math.sqrt(variation[n]) * z[0]
        am = rate_mean[n]
        lr = sc.clip(am + a * (log_rate[n] - am) + wz * zn, lr_min, lr_max)
        before[n] = phase[n]
        ph = phase[n] + math.exp(lr + shift[n]) / fps
        if kind == CYCLIC:
            ph = ph % _TWO_PI  # Python's float modulo: np.mod's sign convention
        elif kind == HOLD:
            ph = min(ph, _PI)
        elif ph > _PI:
            ph = ph - _PI
        phase[n] = ph
        log_rate[n] = lr
        hist[n, 2 * dc] = math.cos(ph)
        hist[n, 2 * dc + 1] = math.sin(ph)
        hist[n, 2 * dc + 2] = lr - lr_mean
        for i in range(dc):
            hist[n, i] = 0.0


@njit(nogil=True, cache=True, error_model="numpy")
def phase_config(hist, phase, log_rate, shift, amp, stand, weight, carry, blend, keys, t,
                 variation, coef, kind, texture, modelled, config_mean, velocity, fps, dc, ds,
                 stream, cfg):
    """The configs ``cfg`` (N, Dc) of agents at their phase (``phase_state.config``); first,
    with ``velocity``, the velocity block ``hist[:, Dc:2 Dc]`` = fps (d(t) - d(t - 1)).
    ``coef`` (B, Dc) is the series' (B = 2 H + 1 cyclic, H + 1 one-shot), ``texture`` (Dc,)
    the texture's spread (zero-sized: none); ``shift`` and ``amp`` (N,) a commanded pace
    (``gait.py``: where ``amp`` is not 1, the mean about ``stand`` (Dc,) and the residual by
    ``weight`` (Dc,), ``gait.stride_weight``)."""
    nb = coef.shape[0]
    cyclic = kind == CYCLIC
    basis = np.empty(nb)
    z = np.empty(texture.shape[0])
    for n in range(hist.shape[0]):
        if velocity:
            for i in range(dc):
                hist[n, dc + i] = (hist[n, i] - hist[n, ds + i]) * fps
        ph = phase[n]
        rate = math.exp(log_rate[n] + shift[n])
        told = amp[n] != 1.0
        if kind == HOLD and ph >= _PI:
            rate = 0.0
        sc.basis_into(cyclic, ph, basis)
        fade = 0.0
        if kind == REPEAT:
            b = sc.clip(blend[n], 0.0, 1.0)
            fade = 1.0 - b * b * (3.0 - 2.0 * b)
        if texture.shape[0]:
            normals_into(keys[n], t[n], stream, z)
        sv = math.sqrt(variation[n])
        for d in range(dc):
            if not modelled[d]:
                cfg[n, d] = config_mean[d]
                continue
            s = 0.0
            for b in range(nb):
                s += basis[b] * coef[b, d]
            if d < 3:  # the rate entries (cycle.RATE_ENTRIES): per radian of phase
                s *= rate
            if told:
                v = (stand[d] + amp[n] * (s - stand[d])
                     + (1.0 + weight[d] * (amp[n] - 1.0)) * hist[n, d])
            else:
                v = s + hist[n, d]
            if kind == REPEAT:
                v += fade * carry[n, d]
            if texture.shape[0]:
                v += sv * texture[d] * z[d]
            cfg[n, d] = v


@njit(nogil=True, cache=True, error_model="numpy")
def _matrix(q, m):
    """``rotations.quat_to_matrix`` (normalising first) of one quaternion into m (3, 3)."""
    nn = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if nn > _EPS:
        w, x, y, z = q[0] / nn, q[1] / nn, q[2] / nn, q[3] / nn
    else:
        w, x, y, z = 1.0, 0.0, 0.0, 0.0
    m[0, 0] = 1 - 2 * (y * y + z * z)
    m[0, 1] = 2 * (x * y - w * z)
    m[0, 2] = 2 * (x * z + w * y)
    m[1, 0] = 2 * (x * y + w * z)
    m[1, 1] = 1 - 2 * (x * x + z * z)
    m[1, 2] = 2 * (y * z - w * x)
    m[2, 0] = 2 * (x * z - w * y)
    m[2, 1] = 2 * (y * z + w * x)
    m[2, 2] = 1 - 2 * (x * x + y * y)


@njit(nogil=True, cache=True, error_model="numpy")
def pose(cfg, offsets, order, parents, reference, recentred, q, pos):
    """Local rotations ``q`` (N, J, 4) of configs ``cfg`` (N, Dc) (the root's entry its tilt;
    the joints ``recentred`` measured from their ``reference`` (J, 4) rotation) and
    heading-frame positions ``pos`` (N, J, 3) of the joints ``order`` (K,) (parents
    ``parents`` (K,) before them; 0 elsewhere): ``Plan.pose``."""
    n_j = q.shape[1]
    world = np.empty((n_j, 3, 3))
    local = np.empty((3, 3))
    for n in range(cfg.shape[0]):
        sc.expmap_into(cfg[n, 4], cfg[n, 5], cfg[n, 6], q[n, 0])
        for j in range(1, n_j):
            c = 7 + 3 * (j - 1)
            sc.expmap_into(cfg[n, c], cfg[n, c + 1], cfg[n, c + 2], q[n, j])
        for k in range(recentred.shape[0]):
            j = recentred[k]
            r = (reference[j, 0], reference[j, 1], reference[j, 2], reference[j, 3])
            w, x, y, z = sc.qmul(r, (q[n, j, 0], q[n, j, 1], q[n, j, 2], q[n, j, 3]))
            q[n, j, 0], q[n, j, 1], q[n, j, 2], q[n, j, 3] = w, x, y, z
        for j in range(n_j):
            for i in range(3):
                pos[n, j, i] = 0.0
        pos[n, 0, 1] = cfg[n, 3]
        _matrix(q[n, 0], world[0])
        for k in range(order.shape[0]):
            j, p = order[k], parents[k]
            _matrix(q[n, j], local)
            for r in range(3):
                for c in range(3):
                    world[j, r, c] = (world[p, r, 0] * local[0, c] + world[p, r, 1] * local[1, c]
                                      + world[p, r, 2] * local[2, c])
                pos[n, j, r] = pos[n, p, r] + (world[p, r, 0] * offsets[j, 0]
                                               + world[p, r, 1] * offsets[j, 1]
                                               + world[p, r, 2] * offsets[j, 2])


@njit(nogil=True, cache=True, error_model="numpy")
def root(cfg, yaw, ground, fps, integrate, trans, q):
    """World root translations ``trans`` (N, 3) and rotations ``q`` (N, 4) of configs ``cfg``
    (N, Dc); with ``integrate`` the root first moves one frame (``features.integrate_root``:
    ``yaw`` (N,) and ``ground`` (N, 2) updated in place), else it is placed where they say
    (``stepper.place``)."""
    tilt = np.empty(4)
    for n in range(cfg.shape[0]):
        if integrate:
            sx, sz = cfg[n, 0] / fps, cfg[n, 1] / fps
            w, y = math.cos(0.5 * yaw[n]), math.sin(0.5 * yaw[n])
            # quat_apply of (w, 0, y, 0) to (sx, 0, sz), as rotations.quat_apply writes it
            tx, tz = 2.0 * (y * sz), 2.0 * (-(y * sx))
            ground[n, 0] = ground[n, 0] + (sx + w * tx + (y * tz))
            ground[n, 1] = ground[n, 1] + (sz + w * tz + (-(y * tx)))
            yaw[n] = yaw[n] + cfg[n, 2] / fps
        aw, ay = math.cos(0.5 * yaw[n]), math.sin(0.5 * yaw[n])
        sc.expmap_into(cfg[n, 4], cfg[n, 5], cfg[n, 6], tilt)
        bw, bx, by, bz = tilt[0], tilt[1], tilt[2], tilt[3]
        q[n, 0] = aw * bw - ay * by
        q[n, 1] = aw * bx + ay * bz
        q[n, 2] = aw * by + ay * bw
        q[n, 3] = aw * bz - ay * bx
        trans[n, 0] = ground[n, 0]
        trans[n, 1] = cfg[n, 3]
        trans[n, 2] = ground[n, 1]
