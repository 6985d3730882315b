"""Where in the action each frame of a take is: the phase that conditions the phase model.

Nothing in equation (2) tells a joint where in the action it is, so an autoregressive sample
that strays from the takes' histories has nothing to return to. The phase model conditions
every unit on a phase phi (radians) and its rate (rad/s), estimated here from the takes:

- **cyclic** actions (walks, runs): a gait phase, 2 pi per cycle. The signal is the first
  principal component of the difference between the left and the right leg's configs (their
  joints paired in chain order), pooled over all takes, so that one axis serves every take and
  phase 0 is the same pose in each; where the legs move together (no such cycle) it is the first
  principal component of every modelled config entry. Phase is 0 at the signal's upward zero
  crossings and pi at its downward ones (with hysteresis: the signal must reach a quarter of its
  amplitude in between), linear in time between crossings and extrapolated at both ends with the
  neighbouring rate. Linear between crossings means a steady rate within each half cycle, which
  is how the sampler advances it.
- **one-shot** actions (a jump, a hop, a squat): progress through the action, from 0 to pi. Each
  take is aligned by dynamic time warping (``align.dtw_path``) of its configs' principal
  components to a reference take (the medoid of the DTW distances): each frame gets the
  progress of the reference frames it is paired with, made strictly increasing and smoothed.
  With ``timing="mean"`` that progress is then re-timed to the takes' mean timing: a pose the
  reference reaches at progress p gets pi times the mean, over the training takes, of the
  share of its duration a take needs to reach it (a DTW barycentre of the timings). The
  sampler advances progress at a steady rate, so the action then spends as long at each pose
  as the takes do on average, not as long as the one reference take does (``"reference"``,
  the default). A take's rate is its overall pace, pi over its duration.

``kind="auto"`` takes the cyclic estimate when every take shows at least one full cycle
(three alternating crossings) of half cycles of about one length, and one-shot otherwise.

Letters: F frames, Dc config entries.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from varimo.runtime import features as ft
from varimo.runtime.cycle import CYCLIC, ONESHOT
from varimo.runtime.errors import VarimoError
from varimo.runtime.partitions import Partitions

from .align import dtw_path, warp_to

__all__ = ["KINDS", "TIMINGS", "PhaseEstimator", "PhaseTrack", "crossing_phase", "estimate_phase"]

KINDS = ("auto", "cyclic", "oneshot")
#: a one-shot action's timing: the reference take's, or the takes' mean
TIMINGS = ("reference", "mean")
#: smoothing of the cycle signal before its crossings are found (seconds): marker noise must
#: not add crossings, and 40 ms is far below a gait's half period (0.3 s for a run)
SIGNAL_SMOOTH_S = 0.04
#: smoothing of the phase rate (seconds): the rate is piecewise constant between crossings
RATE_SMOOTH_S = 0.1
#: smoothing of a one-shot take's progress (seconds): a warping path is a staircase of frames
WARP_SMOOTH_S = 0.05
#: share of the takes' variance kept by the principal components one-shot takes are aligned on
ONESHOT_VARIANCE = 0.99
#: points of the one-shot re-timing map over the reference's progress [0, pi]
TIMING_GRID = 257
#: ``kind="auto"``: the largest coefficient of variation of the half cycles (the times between
#: crossings) of a cyclic action; a gait's are even, a jump's crouch, flight and landing are not
HALF_CYCLE_CV = 0.25


@dataclass(frozen=True)
class PhaseTrack:
    """The phase of one take: ``phase`` (F,) radians, ``rate`` (F,) rad/s, and its kind."""

    phase: np.ndarray
    rate: np.ndarray
    kind: str

    @property
    def cycles(self) -> float:
        """How many cycles (cyclic) or actions (one-shot) the take spans."""
        span = 2 * np.pi if self.kind == CYCLIC else np.pi
        return float((self.phase[-1] - self.phase[0]) / span)


def _chain_index(partitions: Partitions, leg: str) -> np.ndarray:
    idx = [np.arange(ft.config_slice(j).start, ft.config_slice(j).stop)
           for j in partitions.members(leg)]
    return np.concatenate(idx) if idx else np.zeros(0, dtype=np.int64)


def _smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    return ft.smooth(x[:, None], sigma)[:, 0]


def crossing_phase(signal: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Phase (F,) and rate (F,) of a cyclic signal from its zero crossings, and the number of
    crossings found (at least 2 are needed to give a rate; fewer raise VarimoError)."""
    phase, rate, times = _crossings(signal, fps)
    return phase, rate, len(times)


def _crossings(signal: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``crossing_phase`` with the crossings' frame times (K,) instead of their count."""
    z = _smooth(np.asarray(signal, dtype=float), SIGNAL_SMOOTH_S * fps)
    n = len(z)
    amp = float(np.percentile(np.abs(z), 90)) if n else 0.0
    marks: list[tuple[float, float]] = []
    armed_up = armed_dn = True  # a crossing counts once the signal has gone far enough
    for t in range(1, n):
        if z[t] < -0.25 * amp:
            armed_up = True
        if z[t] > 0.25 * amp:
            armed_dn = True
        if z[t - 1] < 0 <= z[t] and armed_up and (not marks or marks[-1][1] != 0.0):
            marks.append((t - 1 + -z[t - 1] / (z[t] - z[t - 1]), 0.0))
            armed_up = False
        elif z[t - 1] >= 0 > z[t] and armed_dn and (not marks or marks[-1][1] != np.pi):
            marks.append((t - 1 + z[t - 1] / (z[t - 1] - z[t]), np.pi))
            armed_dn = False
    if len(marks) < 2:
        raise VarimoError(f"found {len(marks)} crossings of the cycle signal; a cyclic phase "
                          "needs at least half a cycle")
    tt = np.array([m[0] for m in marks])
    ph = np.array([m[1] for m in marks])
    for i in range(1, len(ph)):
        while ph[i] <= ph[i - 1]:
            ph[i] += 2 * np.pi
    frames = np.arange(n, dtype=float)
    phase = np.interp(frames, tt, ph)
    r0 = (ph[1] - ph[0]) / (tt[1] - tt[0])
    r1 = (ph[-1] - ph[-2]) / (tt[-1] - tt[-2])
    phase = np.where(frames < tt[0], ph[0] + (frames - tt[0]) * r0, phase)
    phase = np.where(frames > tt[-1], ph[-1] + (frames - tt[-1]) * r1, phase)
    rate = _smooth(np.gradient(phase) * fps, RATE_SMOOTH_S * fps)
    return phase, rate, tt


def _oneshot_track(x: np.ndarray, ref: np.ndarray, fps: float,
                   timing: np.ndarray | None = None) -> PhaseTrack:
    """Progress of a standardised take ``x`` (F, K) along the reference ``ref`` (Fr, K),
    re-timed by ``timing`` (``TIMING_GRID``,): the progress each point of an even grid of the
    reference's progress over [0, pi] maps to (none: the reference's own timing)."""
    _, path = dtw_path(x, ref)
    phase = np.pi * warp_to(path, len(x)) / max(len(ref) - 1, 1)
    phase = _smooth(phase, WARP_SMOOTH_S * fps)
    # strictly increasing (a held reference frame would give a zero rate): a floor of a
    # hundredth of the mean rate keeps the rate positive without visibly bending the map
    floor = 0.01 * np.pi / max(len(phase) - 1, 1)
    phase = np.maximum.accumulate(phase + floor * np.arange(len(phase)))
    phase = np.pi * (phase - phase[0]) / max(phase[-1] - phase[0], 1e-12)
    if timing is not None:
        phase = np.interp(phase, np.linspace(0.0, np.pi, len(timing)), timing)
    # the rate is the take's overall pace (pi over its duration), not the warp's local slope:
    # a take standing still while the reference moves has a slope near 0, and the root's
    # velocities, stored per radian of phase, would be divided by it
    rate = np.full(len(phase), np.pi * fps / max(len(phase) - 1, 1))
    return PhaseTrack(phase, rate, ONESHOT)


class PhaseEstimator:
    """Fitted on a training set's configs, gives the phase track of any take on that skeleton
    (the training takes, or held-out ones on the same axis and reference).

    Attributes (after ``fit``): ``kind_`` ("cyclic" or "oneshot"); cyclic: ``index_`` (the
    config entries the signal reads, two arrays for the leg difference or one), ``mean_`` and
    ``axis_`` of the signal's principal component; one-shot: ``index_``, ``mean_``, ``scale_``
    of the standardisation, the reference take ``reference_`` (Fr, K) and the re-timing
    ``timing_`` (``TIMING_GRID``,) of its progress (None: the reference's timing).
    """

    def __init__(self, partitions: Partitions, modelled: np.ndarray, fps: float,
                 kind: str = "auto", timing: str = "reference") -> None:
        if kind not in KINDS:
            raise VarimoError(f"phase kind must be one of {KINDS}; got {kind!r}")
        if timing not in TIMINGS:
            raise VarimoError(f"one-shot timing must be one of {TIMINGS}; got {timing!r}")
        self.timing = timing
        self.partitions = partitions
        self.modelled = np.asarray(modelled, dtype=bool)
        self.fps = float(fps)
        self.kind = kind

    def fit(self, configs: Sequence[np.ndarray]) -> PhaseEstimator:
        if not configs:
            raise VarimoError("no takes to estimate a phase on")
        if self.kind in ("auto", "cyclic"):
            self._fit_signal(configs)
            counts, halves = [], []
            for c in configs:
                try:
                    times = _crossings(self._signal(c), self.fps)[2]
                except VarimoError:
                    if self.kind == "cyclic":
                        raise
                    times = np.zeros(0)
                counts.append(len(times))
                halves += list(np.diff(times))
            # a cycle: every take shows one whole (three crossings), its half cycles about as
            # long as each other (a jump's crouch, flight and landing cross zero too, but at
            # uneven times)
            h = np.asarray(halves)
            even = len(h) > 1 and float(h.std() / h.mean()) <= HALF_CYCLE_CV
            if self.kind == "cyclic" or (min(counts) >= 3 and even):
                self.kind_ = CYCLIC
                return self
        self._fit_reference(configs)
        self.kind_ = ONESHOT
        return self

    def _fit_signal(self, configs: Sequence[np.ndarray]) -> None:
        right = _chain_index(self.partitions, "right_leg")
        left = _chain_index(self.partitions, "left_leg")
        every = np.nonzero(self.modelled)[0]
        whole = np.concatenate([c[:, every] for c in configs])
        whole_var = float(((whole - whole.mean(0)) ** 2).sum())
        for index in ([left, right], [every]):
            if len(index) == 2 and (not right.size or right.size != left.size):
                continue
            self.index_ = index
            pooled = np.concatenate([self._raw(c) for c in configs])
            self.mean_ = pooled.mean(0)
            _, s, vt = np.linalg.svd(pooled - self.mean_, full_matrices=False)
            # the leg difference is a cycle only if it moves: a jump's legs move together, so
            # their difference is a few percent of the body's motion
            if len(index) == 1 or s[0] ** 2 >= 0.05 * whole_var:
                self.axis_ = vt[0]
                return

    def _raw(self, config: np.ndarray) -> np.ndarray:
        if len(self.index_) == 2:
            return config[:, self.index_[0]] - config[:, self.index_[1]]
        return config[:, self.index_[0]]

    def _signal(self, config: np.ndarray) -> np.ndarray:
        return (self._raw(config) - self.mean_) @ self.axis_

    def _fit_reference(self, configs: Sequence[np.ndarray]) -> None:
        self.index_ = [np.nonzero(self.modelled)[0]]
        pooled = np.concatenate([c[:, self.index_[0]] for c in configs])
        self.mean_ = pooled.mean(0)
        # the principal components that carry 99 % of the motion, in the configs' own units:
        # standardising every entry would blow a barely moving one's noise up to the weight of
        # the knees
        _, sv, vt = np.linalg.svd(pooled - self.mean_, full_matrices=False)
        keep = int(np.searchsorted(np.cumsum(sv ** 2) / max(float((sv ** 2).sum()), 1e-300),
                                   ONESHOT_VARIANCE)) + 1
        self.scale_ = vt[:keep].T
        x = [self._standardised(c) for c in configs]
        n = len(x)
        dist = np.zeros((n, n))
        for a in range(n):
            for b in range(a + 1, n):
                dist[a, b] = dist[b, a] = dtw_path(x[a], x[b])[0]
        self.reference_ = x[int(np.argmin(dist.sum(1)))]
        if self.timing == "reference":
            self.timing_ = None
            return
        # the mean over the takes of the share of its duration each needs to reach each point
        # of the reference's progress (every map strictly increasing, so is their mean)
        grid = np.linspace(0.0, np.pi, TIMING_GRID)
        shares = [np.interp(grid, _oneshot_track(c, self.reference_, self.fps).phase,
                            np.linspace(0.0, 1.0, len(c))) for c in x]
        self.timing_ = np.pi * np.mean(shares, axis=0)

    def _standardised(self, config: np.ndarray) -> np.ndarray:
        return (config[:, self.index_[0]] - self.mean_) @ self.scale_

    def track(self, config: np.ndarray) -> PhaseTrack:
        """The phase track of one take's configs (F, Dc)."""
        if self.kind_ == CYCLIC:
            phase, rate, _ = crossing_phase(self._signal(config), self.fps)
            return PhaseTrack(phase, rate, CYCLIC)
        return _oneshot_track(self._standardised(config), self.reference_, self.fps,
                              self.timing_)


def estimate_phase(configs: Sequence[np.ndarray], partitions: Partitions,
                   modelled: np.ndarray, fps: float, kind: str = "auto",
                   timing: str = "reference") -> list[PhaseTrack]:
    """The phase track of every take (configs (F, Dc) each, on one skeleton)."""
    est = PhaseEstimator(partitions, modelled, fps, kind, timing).fit(configs)
    return [est.track(c) for c in configs]
