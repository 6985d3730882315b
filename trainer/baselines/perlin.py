"""Perlin-noise baseline (Zhou et al. 2014, Sec. 7.3; Perlin 1995): a training take plus smooth
band-limited 1D gradient noise on every DOF.

DOFs: the exponential map of every joint's local rotation (radians, made continuous over time with
``rotations.expmap_continuous``, root included) and the root translation along ``translation_axes``
(metres; vertical only by default: horizontal noise would be a drift of the whole path, and the
centred horizontal paths of takes differ mostly by walking speed, not by variation).

Noise (Perlin's gradient noise in 1D, with his improved quintic fade):
    n(x) = g_i t + fade(t) (g_{i+1} (t - 1) - g_i t),  i = floor(x), t = x - i,
    fade(t) = 6 t^5 - 15 t^4 + 10 t^3,  g_i ~ U(-1, 1) independent per lattice point,
summed over ``octaves`` (octave o at ``frequency * 2^o`` Hz, weight ``persistence^o``) with a
random offset per octave, and divided by its standard deviation (exact, averaged over a lattice
cell: the noise is 0 at lattice points), so each DOF's noise has unit mean variance before
scaling. The scale of DOF d is the spread between the training takes:

    sigma_d = sqrt(mean_k var_s(y_s,d(k))),

the variance over takes s of the DOF curves time-normalised to a common length (linear
interpolation on normalised time k / (K - 1), K the median take length), averaged over k. Root
translation and root rotation curves are centred per take first (their offsets only say where the
take was captured and which way it faced).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from varimo.runtime import Motion
from varimo.runtime import rotations as R


def _fade(t: np.ndarray) -> np.ndarray:
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


def perlin_1d(x: np.ndarray, gradients: np.ndarray) -> np.ndarray:
    """Gradient noise at ``x (..., F)`` (>= 0) from lattice gradients ``(..., C)``, C > max(x) + 1.

    Leading axes of ``x`` and ``gradients`` broadcast; the noise is 0 at every lattice point.
    """
    i = np.floor(x).astype(np.int64)
    t = x - i
    g0 = np.take_along_axis(gradients, i, axis=-1)
    g1 = np.take_along_axis(gradients, i + 1, axis=-1)
    n0 = g0 * t
    n1 = g1 * (t - 1.0)
    return n0 + _fade(t) * (n1 - n0)


def _unit_variance() -> float:
    """Variance of one octave of ``perlin_1d`` with U(-1, 1) gradients, averaged over the cell:
    E[g^2] = 1/3 times the mean over t of t^2 (1 - f)^2 + (t - 1)^2 f^2 (midpoint rule, 2e4
    points: the integrand is a smooth polynomial, so the error is below 1e-9)."""
    t = (np.arange(20000) + 0.5) / 20000
    f = _fade(t)
    return float(np.mean(t * t * (1 - f) ** 2 + (t - 1) ** 2 * f * f) / 3.0)


_UNIT_VAR = _unit_variance()


def _time_normalise(y: np.ndarray, k: int) -> np.ndarray:
    """Curves ``(F, D)`` linearly resampled to ``(K, D)`` on normalised time."""
    pos = np.linspace(0.0, len(y) - 1, k)
    i0 = np.minimum(np.floor(pos).astype(np.int64), len(y) - 1)
    i1 = np.minimum(i0 + 1, len(y) - 1)
    w = (pos - i0)[:, None]
    return y[i0] * (1 - w) + y[i1] * w


class PerlinBaseline:
    """A training take plus Perlin noise per DOF, amplitude matched to the spread between takes.

    Args:
        frequency: base noise frequency in Hz (lattice points per second).
        octaves: number of octaves summed; persistence: weight ratio between octaves.
        amplitude_scale: multiplies every sigma_d.
        translation_axes: root translation axes that get noise (subset of "xyz"; "" for none).
        amplitude: explicit per-DOF scale ``(3 J + 3,)`` or a scalar, instead of the spread (needed
            with a single training take).
    """

    def __init__(self, frequency: float = 1.5, octaves: int = 2, persistence: float = 0.5,
                 amplitude_scale: float = 1.0, translation_axes: str = "y",
                 amplitude: float | np.ndarray | None = None):
        if not (np.isfinite(frequency) and frequency > 0):
            raise ValueError(f"frequency must be a positive number of Hz; got {frequency}")
        if octaves < 1:
            raise ValueError(f"octaves must be >= 1; got {octaves}")
        if not set(translation_axes) <= set("xyz"):
            raise ValueError(f"translation_axes must use x, y, z; got {translation_axes!r}")
        self.frequency = float(frequency)
        self.octaves = int(octaves)
        self.persistence = float(persistence)
        self.amplitude_scale = float(amplitude_scale)
        self.translation_axes = translation_axes
        self.amplitude_override = amplitude
        self.takes: list[Motion] = []
        self.dofs: list[np.ndarray] = []
        self.sigma = np.zeros(0)

    @staticmethod
    def _dofs(m: Motion) -> np.ndarray:
        """DOF curves ``(F, 3 + 3 J)``: root translation, then continuous exp maps per joint."""
        ex = R.expmap_continuous(R.quat_to_expmap(R.quat_continuous(m.rotations)))
        return np.concatenate([m.root_translation, ex.reshape(m.n_frames, -1)], axis=1)

    def fit(self, motions: Sequence[Motion]) -> PerlinBaseline:
        """Store the takes (one skeleton, one frame rate) and estimate sigma_d."""
        motions = list(motions)
        if not motions:
            raise ValueError("fit needs at least one training take")
        ref = motions[0]
        for m in motions[1:]:
            why = ref.skeleton.same_as(m.skeleton)
            if why is not None:
                raise ValueError(f"take {m.name!r}: skeleton differs from {ref.name!r} ({why})")
            if abs(m.fps - ref.fps) > 1e-6 * ref.fps:
                raise ValueError(f"take {m.name!r} is at {m.fps:g} fps, {ref.name!r} at "
                                 f"{ref.fps:g}; resample them to one rate (runtime.resample)")
        self.takes = motions
        self.dofs = [self._dofs(m) for m in motions]
        n_dof = self.dofs[0].shape[1]
        if self.amplitude_override is not None:
            sigma = np.broadcast_to(np.asarray(self.amplitude_override, dtype=float),
                                    (n_dof,)).copy()
        elif len(motions) < 2:
            raise ValueError("the spread between takes needs at least two takes; pass "
                             "amplitude= explicitly for a single take")
        else:
            k = int(np.median([len(d) for d in self.dofs]))
            curves = []
            for d in self.dofs:
                d = d.copy()
                d[:, :6] -= d[:, :6].mean(axis=0)  # root translation and root rotation
                curves.append(_time_normalise(d, k))
            sigma = np.sqrt(np.mean(np.var(np.stack(curves), axis=0), axis=0))
        mask = np.ones(n_dof, dtype=bool)
        mask[:3] = [a in self.translation_axes for a in "xyz"]
        self.sigma = np.where(mask, sigma * self.amplitude_scale, 0.0)
        return self

    @property
    def fps(self) -> float:
        self._check_fitted()
        return self.takes[0].fps

    def _check_fitted(self) -> None:
        if not self.takes:
            raise RuntimeError("call fit(motions) before sampling")

    def noise(self, shape: tuple[int, ...], n_frames: int, rng: np.random.Generator) -> np.ndarray:
        """Unit-variance fractal Perlin noise ``shape + (n_frames,)`` at this frame rate."""
        t = np.arange(n_frames) / self.fps
        out = np.zeros(shape + (n_frames,))
        var = 0.0
        for o in range(self.octaves):
            f = self.frequency * 2.0 ** o
            x = t * f + rng.uniform(0.0, 1.0, size=shape + (1,))
            cells = int(np.ceil(t[-1] * f)) + 3 if n_frames else 3
            g = rng.uniform(-1.0, 1.0, size=shape + (cells,))
            w = self.persistence ** o
            out += w * perlin_1d(x, g)
            var += w * w * _UNIT_VAR
        return out / np.sqrt(var)

    def sample(self, n_variants: int, n_frames: int | None = None,
               seed: int | None = 0) -> tuple[np.ndarray, np.ndarray]:
        """Variants: root translations ``(V, F, 3)`` and local rotations ``(V, F, J, 4)``.

        Each variant is F consecutive frames of a training take (drawn among the takes with at
        least F frames, start drawn uniformly) plus noise. ``n_frames=None`` uses the shortest
        take's length.
        """
        self._check_fitted()
        lengths = np.array([len(d) for d in self.dofs])
        n_frames = int(lengths.min()) if n_frames is None else int(n_frames)
        if n_variants < 1 or n_frames < 1:
            raise ValueError(f"need n_variants >= 1 and n_frames >= 1; got {n_variants}, "
                             f"{n_frames}")
        eligible = np.nonzero(lengths >= n_frames)[0]
        if len(eligible) == 0:
            raise ValueError(f"n_frames={n_frames} is longer than every training take (longest "
                             f"{lengths.max()} frames); Perlin variants are noisy copies of a take")
        rng = np.random.default_rng(seed)
        j = self.takes[0].skeleton.n_joints
        roots = np.empty((n_variants, n_frames, 3))
        rots = np.empty((n_variants, n_frames, j, 4))
        for v in range(n_variants):
            s = int(rng.choice(eligible))
            start = int(rng.integers(0, lengths[s] - n_frames + 1))
            y = self.dofs[s][start:start + n_frames]
            y = y + self.sigma[:, None].T * self.noise((y.shape[1],), n_frames, rng).T
            roots[v] = y[:, :3]
            rots[v] = R.expmap_to_quat(y[:, 3:].reshape(n_frames, j, 3))
        return roots, rots

    def to_motions(self, roots: np.ndarray, rotations: np.ndarray,
                   prefix: str = "perlin") -> list[Motion]:
        """Wrap ``sample`` results ``(V, F, 3)``, ``(V, F, J, 4)`` into Motions."""
        self._check_fitted()
        skel = self.takes[0].skeleton
        return [Motion(skel, self.fps, roots[v], rotations[v], name=f"{prefix}_{v:03d}")
                for v in range(len(roots))]

    def sample_motions(self, n_variants: int, n_frames: int | None = None,
                       seed: int | None = 0) -> list[Motion]:
        """``sample`` wrapped into Motions."""
        return self.to_motions(*self.sample(n_variants, n_frames, seed))
