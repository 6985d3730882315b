"""JuPedSim moves the pedestrians, a varimo ``Crowd`` animates them (``pip install 'varimo[sim]'``).

    sim = jupedsim.Simulation(model=jupedsim.CollisionFreeSpeedModel(), geometry=area)
    ...                                              # stages, journeys, agents as usual
    crowd = Crowd(varimo.runtime.load("samples/cmu07_walk.npz"), 0, seed=7)
    coupled = JuPedSimCrowd(sim, crowd)
    for _ in range(600):
        out = coupled.step()                         # out.frame: the crowd's Frame, out.ids
    tracks = JuPedSimCrowd(sim2, crowd2).run(seconds=60, every=4)   # for the writers

Coordinates: JuPedSim works on a plane, positions (x, y) in metres. varimo is right-handed and
y-up with the ground plane (x, z), so a plane point (x, y) is the ground point (x, z) = (x, -y)
(``to_ground``; ``to_plane`` goes back): seen from above (+y) with +x to the right, the plane's
+y ("up" on a map) is varimo's -z, and neither picture is mirrored. Headings follow: a plane
direction (dx, dy) is the yaw atan2(dx, -dy) (radians from +z towards +x).

Time: the simulation advances in steps of ``simulation.delta_time()`` (JuPedSim's default
0.01 s), the model in frames of 1 / ``model.fps`` (1/120 s for the bundled walk). Model frame k
of a ``JuPedSimCrowd`` is at time k / fps after the simulation time at which it was made; its
commanded positions are interpolated linearly between the two simulation steps around that
time, and the commanded velocity is the difference of those two steps' positions over the
step (``interpolate``). The simulation is iterated as far as the next frame needs, never more.

Membership: an agent is in the frame at time t when the simulation holds it at both steps
around t. An agent JuPedSim spawns joins the crowd at the first such frame (at its interpolated
position, facing its JuPedSim orientation, or its velocity, or its target, whichever is known
first); one JuPedSim removes (an exit reached) leaves the crowd at the first frame it is
missing from. The k-th agent to join (agents joining at one frame in ascending JuPedSim id)
is the crowd's k-th agent, with the key of variant k of the crowd's seed: the same scenario
gives the same animation. (Not the JuPedSim id itself: JuPedSim numbers agents, stages and
journeys with counters shared by every simulation in the process, so a scenario's ids depend
on what ran before it.)

Letters: N agents in the crowd, M agents in the simulation, F frames, J joints.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

try:  # the module is the integration: without JuPedSim it has nothing to offer
    import jupedsim  # noqa: F401  (imported so that a missing install fails here, clearly)
except ImportError as exc:
    raise ImportError("varimo.integrations.jupedsim needs JuPedSim: "
                      "pip install 'varimo[sim]'") from exc

from varimo.runtime.crowd import Crowd, Frame
from varimo.runtime.follow import TELEPORT_M
from varimo.runtime.inputs import real

from .tracks import TrackRecorder, Tracks

__all__ = ["JUMP", "CoupledFrame", "JuPedSimCrowd", "Snapshot", "heading_of", "interpolate",
           "snapshot", "to_ground", "to_plane"]

_EPS = 1e-9  # frame times that land on a simulation step within rounding count as on it
#: metres in one simulation step beyond which a move is a re-placement, not a walk: the
#: follow mode's own threshold (it re-places an agent commanded that far from where it is)
JUMP = TELEPORT_M


def to_ground(xy: np.ndarray) -> np.ndarray:
    """Plane points or vectors (..., 2) = JuPedSim (x, y) to varimo ground (..., 2) = (x, z)."""
    xy = np.asarray(xy, dtype=float)
    return np.stack([xy[..., 0], -xy[..., 1]], axis=-1)


def to_plane(xz: np.ndarray) -> np.ndarray:
    """varimo ground (..., 2) = (x, z) (or world (..., 3)) to JuPedSim plane (..., 2) = (x, y)."""
    xz = np.asarray(xz, dtype=float)
    z = xz[..., 2] if xz.shape[-1] == 3 else xz[..., 1]
    return np.stack([xz[..., 0], -z], axis=-1)


def heading_of(direction_xy: np.ndarray) -> np.ndarray:
    """varimo yaw (...,) (radians from +z towards +x) of plane directions (..., 2)."""
    g = to_ground(direction_xy)
    return np.arctan2(g[..., 0], g[..., 1])


@dataclass(frozen=True)
class Snapshot:
    """The simulation at one step: ``iteration``, agent ``ids`` (M,) ascending, their plane
    ``positions`` (M, 2) and ``orientations`` (M, 2) (JuPedSim's; zero before a first step)."""

    iteration: int
    ids: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray


def snapshot(simulation: Any) -> Snapshot:
    """Read every agent of ``simulation`` (its ``agents()`` and ``iteration_count()``)."""
    rows = [(a.id, *a.position, *a.orientation) for a in simulation.agents()]
    a = np.array(rows, dtype=float).reshape(-1, 5)
    order = np.argsort(a[:, 0], kind="stable")
    a = a[order]
    return Snapshot(int(simulation.iteration_count()), a[:, 0].astype(np.int64), a[:, 1:3],
                    a[:, 3:5])


def interpolate(before: Snapshot, after: Snapshot, weight: float, dt: float,
                jump: float = JUMP) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Agents in both snapshots: their ids (K,) ascending, plane positions (K, 2) at
    ``(1 - weight) before + weight after``, velocities (K, 2) m/s (the difference of the two
    snapshots' positions over ``dt`` seconds, the time between them) and which of them
    ``jumped`` (K,): moved more than ``jump`` metres between the snapshots (the simulation
    re-placed them). A jump is not a walk: a jumped agent is at its ``after`` position and
    its velocity is zero (no speed can be read from it)."""
    ids, ia, ib = np.intersect1d(before.ids, after.ids, assume_unique=True,
                                 return_indices=True)
    p0, p1 = before.positions[ia], after.positions[ib]
    d = p1 - p0
    jumped = np.hypot(d[:, 0], d[:, 1]) > jump
    w = np.where(jumped, 1.0, weight)[:, None]
    return ids, p0 + w * d, np.where(jumped[:, None], 0.0, d / dt), jumped


class CoupledFrame(NamedTuple):
    """One model frame: the crowd's ``frame`` (rows in the order of ``crowd.ids``), the
    JuPedSim ``ids`` (N,) of its rows, the commanded ground positions ``commanded`` (N, 2) and
    velocities ``velocities`` (N, 2) (varimo (x, z)), the frame ``index`` and its simulation
    ``time`` (seconds)."""

    frame: Frame
    ids: np.ndarray
    commanded: np.ndarray
    velocities: np.ndarray
    index: int
    time: float


class JuPedSimCrowd:
    """Steps a JuPedSim simulation and a varimo crowd together (see the module docstring).

    Args:
        simulation: a ``jupedsim.Simulation`` (or anything with its ``agents()``,
            ``iterate()``, ``iteration_count()``, ``delta_time()``, ``elapsed_time()`` and
            ``agent(id).target``).
        crowd: an empty ``Crowd``; this object adds and removes its agents.
        variation: covariance scale of every agent that joins (0 = mean motion).

    Making one reads the simulation and iterates it once (frame 0 needs the step after it,
    and JuPedSim's orientations are zero until a first step); from then on only ``step``
    and ``run`` iterate it. Add agents to the simulation whenever you like: they join at
    the first frame between two steps that hold them.
    """

    def __init__(self, simulation: Any, crowd: Crowd, variation: float = 1.0) -> None:
        for name in ("agents", "iterate", "iteration_count", "delta_time", "elapsed_time"):
            if not callable(getattr(simulation, name, None)):
                raise TypeError(f"simulation must be a jupedsim.Simulation (it has no "
                                f"{name}()); got {type(simulation).__name__}")
        if not isinstance(crowd, Crowd):
            raise TypeError(f"crowd must be a varimo.runtime.Crowd; got {type(crowd).__name__}")
        if crowd.n_agents:
            raise ValueError(f"crowd must be empty (its agents come from the simulation); it "
                             f"has {crowd.n_agents}")
        self.variation = float(real("variation", variation, 0.0))
        self.simulation = simulation
        self.crowd = crowd
        self.fps = float(crowd.model.fps)
        self.dt = float(simulation.delta_time())
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"simulation.delta_time() must be positive; got {self.dt!r}")
        self.start_time = float(simulation.elapsed_time())
        self.index = 0  # the next frame
        self._start = int(simulation.iteration_count())
        self._before = snapshot(simulation)
        simulation.iterate()
        self._after = snapshot(simulation)
        self._crowd_of: dict[int, int] = {}  # JuPedSim id -> crowd id
        self._jps_of: dict[int, int] = {}  # crowd id -> JuPedSim id
        self._rows = np.zeros(0, dtype=np.int64)  # JuPedSim id of each crowd row
        self._last = (self._rows, np.zeros((0, 2)))  # last frame's rows and velocities

    @property
    def time(self) -> float:
        """Simulation time (seconds) of the next frame."""
        return self.start_time + self.index / self.fps

    def _advance_to(self, step: int) -> None:
        """Iterate until the two snapshots are steps ``step`` and ``step + 1``."""
        while self._after.iteration < step + 1:
            self.simulation.iterate()
            self._before, self._after = self._after, snapshot(self.simulation)

    def _last_velocity(self, ids: np.ndarray) -> np.ndarray:
        """The velocities (K, 2) commanded to JuPedSim agents ``ids`` last frame (zero for
        one that was not in it)."""
        rows, vel = self._last
        out = np.zeros((len(ids), 2))
        if len(rows):
            order = np.argsort(rows)
            at = order[np.minimum(np.searchsorted(rows, ids, sorter=order), len(rows) - 1)]
            hit = rows[at] == ids
            out[hit] = vel[at[hit]]
        return out

    def _start_yaw(self, ids: np.ndarray, vel: np.ndarray) -> np.ndarray:
        """Start heading (K,) of joining agents: JuPedSim's orientation, else the velocity,
        else the direction to the agent's target."""
        rows = np.searchsorted(self._after.ids, ids)
        d = self._after.orientations[rows].copy()
        for k in np.nonzero(np.hypot(*d.T) < 1e-9)[0]:
            d[k] = vel[k]
            if np.hypot(*d[k]) < 1e-9:
                d[k] = (np.subtract(self.simulation.agent(int(ids[k])).target,
                                    self._after.positions[rows[k]]))
        return heading_of(d)

    def _membership(self, ids: np.ndarray, ground: np.ndarray, vel: np.ndarray) -> None:
        """Remove the crowd agents JuPedSim no longer holds; add the ones it spawned."""
        gone = np.setdiff1d(self._rows, ids)
        new = np.setdiff1d(ids, self._rows)
        if gone.size:
            self.crowd.remove(np.array([self._crowd_of.pop(int(i)) for i in gone]))
        if new.size:
            at = np.searchsorted(ids, new)
            cids = self.crowd.add(len(new), variation=self.variation, positions=ground[at],
                                  headings=self._start_yaw(new, vel[at]))
            self._crowd_of.update(zip(new.tolist(), cids.tolist(), strict=True))
        if gone.size or new.size:
            self._jps_of = {c: j for j, c in self._crowd_of.items()}
            self._rows = np.array([self._jps_of[int(c)] for c in self.crowd.ids],
                                  dtype=np.int64)

    def step(self) -> CoupledFrame:
        """Iterate the simulation as far as the next model frame needs, bring the crowd's
        membership in line with it, command every agent and step the crowd once."""
        s = self.index * (1.0 / (self.fps * self.dt))  # frame time in simulation steps
        k = int(np.floor(s + _EPS))
        self._advance_to(self._start + k)
        ids, pos, vel, jumped = interpolate(self._before, self._after, max(s - k, 0.0),
                                            self.dt)
        ground, gvel = to_ground(pos), to_ground(vel)
        if jumped.any():  # keep the pace a re-placed agent had (a jump has none)
            gvel[jumped] = self._last_velocity(ids[jumped])
        self._membership(ids, ground, gvel)
        at = np.searchsorted(ids, self._rows)  # every crowd row is among ids now
        cmd, cvel = ground[at], gvel[at]
        self._last = (self._rows.copy(), cvel.copy())
        if len(at):
            self.crowd.follow(cmd, velocities=cvel)
        frame = self.crowd.step()
        out = CoupledFrame(frame, self._rows.copy(), cmd, cvel, self.index, self.time)
        self.index += 1
        return out

    def run(self, seconds: float | None = None, *, until_empty: bool = True, every: int = 1,
            on_frame: Callable[[CoupledFrame], None] | None = None) -> Tracks:
        """Step until ``seconds`` of model frames have run (None: no limit) or, with
        ``until_empty``, the simulation and the crowd are empty after a frame; record every
        ``every``-th frame (``tracks.TrackRecorder``). ``on_frame`` sees each frame (it may
        add agents to the simulation). Returns the recorded ``Tracks`` (ids: JuPedSim's)."""
        if seconds is None and not until_empty:
            raise ValueError("give seconds, or until_empty=True: the run would never end")
        frames = None if seconds is None else int(round(float(real("seconds", seconds, 0.0))
                                                        * self.fps))
        rec = TrackRecorder(self.crowd.model.skeleton, self.fps, every)
        done = 0
        while frames is None or done < frames:
            out = self.step()
            rec.add(done, out.ids, out.frame)
            done += 1
            if on_frame is not None:
                on_frame(out)
            if until_empty and not self.crowd.n_agents and not self.simulation.agent_count():
                break
        return rec.finish()

