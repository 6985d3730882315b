"""varimo.integrations.jupedsim: a JuPedSim simulation drives a Crowd.

- Without a real simulation: the coordinate mapping, and a fake simulation whose positions are
  a known function of time, whose agents come and go at known steps and whose time step is
  larger or smaller than the model's frame: the commanded positions and velocities are the
  linear interpolation of the two steps around each frame, the simulation is iterated no
  further than a frame needs, agents join and leave when the simulation holds them at both
  steps or not.
- A small real scenario (20 agents walk down a 2 m x 12 m corridor to an exit): the root tracks
  the simulated position, faces where it walks, keeps its feet above the floor; every agent
  joins, leaves once at the exit, and the recorded run writes USD and glb files that pass the
  validators of tests/exporters.

Tolerances are the issue's targets (issue 15): 0.15 m (95th percentile) for the root, 15 degrees
for the heading while moving faster than 0.3 m/s (slower, a pedestrian in a jam may turn on the
spot), 1 cm below a foot's rest height (the IK's reach and float rounding, well below a
visible dip).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

jps = pytest.importorskip("jupedsim", reason="JuPedSim is not installed "
                          "(pip install 'varimo[sim]')")
import shapely  # noqa: E402  (JuPedSim's own dependency)

from varimo.integrations.jupedsim import (  # noqa: E402
    JuPedSimCrowd,
    heading_of,
    interpolate,
    snapshot,
    to_ground,
    to_plane,
)
from varimo.runtime import Crowd, load  # noqa: E402
from varimo.runtime.kinematics import forward_kinematics  # noqa: E402
from varimo.runtime.rotations import quat_yaw  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
SAMPLE = REPO / "samples" / "cmu07_walk.npz"


@pytest.fixture(scope="module")
def model():
    return load(SAMPLE)


def test_plane_to_ground_and_headings():
    p = np.array([[1.0, 2.0], [-3.0, 0.5]])
    np.testing.assert_array_equal(to_ground(p), [[1.0, -2.0], [-3.0, -0.5]])
    np.testing.assert_array_equal(to_plane(to_ground(p)), p)
    np.testing.assert_array_equal(to_plane(np.array([[1.0, 9.0, -2.0]])), [[1.0, 2.0]])
    # map right (+x) faces +x, yaw pi/2; map up (+y) is varimo's -z, yaw pi
    np.testing.assert_allclose(heading_of(np.array([[1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])),
                               [np.pi / 2, np.pi, 0.0])


class _Agent:
    def __init__(self, sim: _FakeSim, i: int) -> None:
        self.id, self._sim = i, sim

    @property
    def position(self):
        return tuple(self._sim.where(self.id, self._sim.it))

    @property
    def orientation(self):
        return (0.0, 0.0) if self._sim.it == 0 else (0.6, 0.8)

    @property
    def target(self):
        return (100.0, 0.0)


class _FakeSim:
    """A simulation whose agent i is at ``where(i, it)`` from step ``life[i][0]`` to
    ``life[i][1]`` (inclusive), time step ``dt``."""

    def __init__(self, dt: float, life: dict[int, tuple[int, int]]) -> None:
        self.dt, self.life, self.it = dt, life, 0

    @staticmethod
    def where(i: int, it: int) -> np.ndarray:
        t = it * 0.01  # a smooth, curved path: linear interpolation is not exact on it
        return np.array([i + 1.2 * t + 0.1 * np.sin(3 * t), 0.5 * i + 0.05 * t * t])

    def agents(self):
        return [_Agent(self, i) for i, (a, b) in self.life.items() if a <= self.it <= b]

    def agent(self, i):
        return _Agent(self, i)

    def agent_count(self):
        return len(self.agents())

    def iterate(self):
        self.it += 1

    def iteration_count(self):
        return self.it

    def delta_time(self):
        return self.dt

    def elapsed_time(self):
        return self.it * self.dt


class _JumpSim(_FakeSim):
    """Agent 1 walks along x at 1.2 m/s and is moved 3 m on at step 40 (a simulator that
    re-places an agent: over 1 m in one step)."""

    @staticmethod
    def where(i: int, it: int) -> np.ndarray:
        return np.array([1.2 * it * 0.01 + (3.0 if it >= 40 else 0.0), 1.0])


def test_interpolate_keeps_agents_in_both_snapshots():
    sim = _FakeSim(0.01, {1: (0, 5), 2: (0, 0), 3: (1, 5)})
    a = snapshot(sim)
    sim.iterate()
    b = snapshot(sim)
    ids, pos, vel, jumped = interpolate(a, b, 0.25, 0.01)
    # 2 is gone at step 1, 3 was not there at step 0
    assert ids.tolist() == [1] and not jumped.any()
    p0, p1 = sim.where(1, 0), sim.where(1, 1)
    np.testing.assert_allclose(pos[0], p0 + 0.25 * (p1 - p0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(vel[0], (p1 - p0) / 0.01, rtol=0, atol=1e-9)


def test_interpolate_does_not_walk_a_jump():
    """A move of more than JUMP (1 m) in one step is a re-placement: the agent is at its new
    place at once, with no speed read from the jump; a move just under it is interpolated."""
    sim = _JumpSim(0.01, {1: (0, 100)})
    sim.it = 39
    a = snapshot(sim)
    sim.iterate()
    _, pos, vel, jumped = interpolate(a, snapshot(sim), 0.3, 0.01)
    assert jumped.tolist() == [True]
    np.testing.assert_array_equal(pos[0], sim.where(1, 40))
    np.testing.assert_array_equal(vel[0], [0.0, 0.0])
    _, pos, _, jumped = interpolate(a, snapshot(sim), 0.3, 0.01, jump=3.1)
    assert not jumped.any() and pos[0, 0] < sim.where(1, 40)[0] - 2.0


def test_a_jump_keeps_the_pace_commanded_before_it(model):
    sim = _JumpSim(0.01, {1: (0, 400)})
    coupled = JuPedSimCrowd(sim, Crowd(model, 0, seed=4))
    vel = [coupled.step().velocities[0] for _ in range(60)]
    np.testing.assert_allclose(vel, np.tile([1.2, 0.0], (60, 1)), rtol=0, atol=1e-9)


@pytest.mark.parametrize("dt", [0.01, 0.025, 0.004])  # default; longer and shorter than 1/120
def test_frames_interpolate_the_bracketing_steps(model, dt):
    steps = int(round(0.5 / dt))  # half a second of simulation
    life = {1: (0, steps), 4: (steps // 5, steps // 2), 7: (steps // 3, steps)}
    sim = _FakeSim(dt, life)
    coupled = JuPedSimCrowd(sim, Crowd(model, 0, seed=3))
    crowd_of: dict[int, int] = {}
    used: set[int] = set()
    for k in range(int(0.45 * model.fps)):
        out = coupled.step()
        s = k / (model.fps * dt)
        i = int(np.floor(s + 1e-9))
        assert sim.it == max(i + 1, 1)  # iterated as far as this frame needs, no further
        want = sorted(a for a, (b, e) in life.items() if b <= i and i + 1 <= e)
        assert sorted(out.ids.tolist()) == want, k
        assert out.ids.tolist() == [coupled._jps_of[c] for c in coupled.crowd.ids]
        for jid, cid in zip(out.ids.tolist(), coupled.crowd.ids.tolist(), strict=True):
            assert crowd_of.setdefault(jid, cid) == cid  # one crowd agent per JuPedSim id
            used.add(cid)
        for row, jid in enumerate(out.ids):
            p0, p1 = sim.where(int(jid), i), sim.where(int(jid), i + 1)
            np.testing.assert_allclose(out.commanded[row], to_ground(p0 + (s - i) * (p1 - p0)),
                                       rtol=0, atol=1e-9)
            np.testing.assert_allclose(out.velocities[row], to_ground((p1 - p0) / dt),
                                       rtol=0, atol=1e-6)
        assert np.isclose(out.time, k / model.fps)
    assert set(crowd_of) == set(life) and len(used) == len(life)  # ids never reused


def test_the_same_scenario_gives_the_same_animation(model):
    """Run twice: JuPedSim's ids differ the second time (its counters are per process), the
    frames do not (the k-th agent to join is the crowd's k-th agent)."""
    runs = []
    for _ in range(2):
        sim, _, _, ids = corridor(3)
        coupled = JuPedSimCrowd(sim, Crowd(model, 0, seed=5))
        runs.append((ids, [coupled.step().frame.rotations.copy() for _ in range(30)]))
    assert runs[0][0] != runs[1][0]
    np.testing.assert_array_equal(np.array(runs[0][1]), np.array(runs[1][1]))


def test_joining_agents_face_their_orientation(model):
    # agent 5 spawns at step 3, when JuPedSim's orientation (0.6, 0.8) is known: yaw
    # atan2(0.6, -0.8); the first frame's root adds only the walk's own sway to it
    sim = _FakeSim(0.01, {5: (3, 50)})
    coupled = JuPedSimCrowd(sim, Crowd(model, 0, seed=1))
    for _ in range(5):
        out = coupled.step()
    yaw = quat_yaw(out.frame.root_rotations[0])
    err = np.degrees(abs(np.angle(np.exp(1j * (yaw - np.arctan2(0.6, -0.8))))))
    assert err < 15.0


def test_a_teleported_agent_is_replaced_without_a_glide(model):
    sim = _JumpSim(0.01, {1: (0, 400)})
    coupled = JuPedSimCrowd(sim, Crowd(model, 0, seed=4))
    err = []
    for _ in range(240):
        out = coupled.step()
        assert all(np.isfinite(a).all() for a in out.frame)
        err.append(np.hypot(*(out.frame.root_positions[0, [0, 2]] - out.commanded[0])))
    err = np.array(err)
    jump = int(np.ceil(40 * 0.01 * model.fps))  # the first frame whose step is past the jump
    # re-placed within a frame, not walked there: a 3 m glide would leave metres of error; a
    # root re-placed is on its point (0.05 m: the stance-foot offset the follow mode keeps)
    assert err[jump:jump + 2].min() < 0.05, err[jump - 2:jump + 4]
    assert err[jump + 1:].max() < 0.3  # twice the tracking target, a tenth of the jump
    # re-placed, it starts from a stand as a joining agent does, and half a second on it
    # tracks as any agent (issue 15's 0.15 m at the 95th percentile; 0.10-0.13 over seeds 1-5).
    # Over the whole 2.4 s, two such starts (0.15-0.23 m of lag each) make the 95th
    # percentile 0.14-0.22 by seed, which the issue's target, over agents' whole walks, is not
    assert np.percentile(err[jump + int(0.5 * model.fps):], 95) < 0.15


def test_bad_arguments_are_named(model):
    with pytest.raises(TypeError, match="simulation"):
        JuPedSimCrowd(object(), Crowd(model, 0))
    with pytest.raises(ValueError, match="crowd must be empty"):
        JuPedSimCrowd(_FakeSim(0.01, {}), Crowd(model, 2))
    with pytest.raises(ValueError, match="variation"):
        JuPedSimCrowd(_FakeSim(0.01, {}), Crowd(model, 0), variation=-1)
    with pytest.raises(ValueError, match="never end"):
        JuPedSimCrowd(_FakeSim(0.01, {}), Crowd(model, 0)).run(None, until_empty=False)


def test_missing_jupedsim_names_the_extra():
    code = ("import sys\n"
            "class B:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'jupedsim': raise ImportError('blocked')\n"
            "sys.meta_path.insert(0, B())\n"
            "import varimo.integrations\n"
            "try:\n"
            "    import varimo.integrations.jupedsim\n"
            "except ImportError as e:\n"
            "    print(e)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert "pip install 'varimo[sim]'" in r.stdout


# --- a real JuPedSim scenario ------------------------------------------------------------------

CORRIDOR = [(0.0, 0.0), (12.0, 0.0), (12.0, 2.0), (0.0, 2.0)]
EXIT_X = 11.0


def corridor(n: int = 20, seed: int = 0):
    """``n`` agents in the first 6 m of a 2 m x 12 m corridor, walking to an exit at its end."""
    sim = jps.Simulation(model=jps.CollisionFreeSpeedModel(), geometry=CORRIDOR)
    exit_ = sim.add_exit_stage([(EXIT_X, 0.0), (12.0, 0.0), (12.0, 2.0), (EXIT_X, 2.0)])
    journey = sim.add_journey(jps.JourneyDescription([exit_]))
    start = jps.distribute_by_number(polygon=shapely.box(0.3, 0.3, 6.0, 1.7),
                                     number_of_agents=n, distance_to_agents=0.45,
                                     distance_to_polygon=0.2, seed=seed)
    speeds = np.random.default_rng(seed).uniform(0.9, 1.4, n)  # a slow to brisk walk
    ids = [sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(
        position=p, journey_id=journey, stage_id=exit_, desired_speed=float(v)))
        for p, v in zip(start, speeds, strict=True)]
    return sim, journey, exit_, ids


@pytest.fixture(scope="module")
def corridor_run(model):
    """Run the corridor once: per-frame tracking, heading and feet figures, and the tracks."""
    sim, _, _, ids = corridor()
    coupled = JuPedSimCrowd(sim, Crowd(model, 0, seed=7))
    feet = list(model.feet)
    fig = {"err": [], "yaw_err": [], "speed": [], "foot_margin": [], "n": [], "last": {}}

    def collect(out):
        f = out.frame
        fig["n"].append(len(out.ids))
        if not len(out.ids):
            return
        fig["err"].append(np.hypot(*(f.root_positions[:, [0, 2]] - out.commanded).T))
        fig["speed"].append(np.hypot(*out.velocities.T))
        want = np.arctan2(out.velocities[:, 0], out.velocities[:, 1])
        fig["yaw_err"].append(np.abs(np.angle(np.exp(1j * (quat_yaw(f.root_rotations) - want)))))
        pos = forward_kinematics(model.skeleton, f.rotations, f.root_positions, feet)[0]
        fig["foot_margin"].append((pos[:, feet, 1] - model.foot_rest_height).min(axis=1))
        fig["last"].update(zip(out.ids.tolist(), to_plane(out.commanded)[:, 0].tolist(),
                               strict=True))

    tracks = coupled.run(seconds=40, every=4, on_frame=collect)
    cat = {k: np.concatenate(v) for k, v in fig.items() if k not in ("n", "last")}
    fig["ids"] = ids
    return coupled, tracks, cat, fig


def test_corridor_agents_join_and_leave_once(corridor_run):
    coupled, tracks, _, fig = corridor_run
    assert tracks.ids.tolist() == sorted(fig["ids"]) and len(fig["ids"]) == 20
    assert np.all(tracks.first == 0)  # all were in the simulation before it started
    assert fig["n"][0] == 20 and fig["n"][-1] == 0
    assert coupled.crowd.n_agents == 0 and coupled.simulation.agent_count() == 0
    assert coupled.index < 40 * coupled.fps  # the run ended because everyone left
    # each left once (Tracks would have refused a gap), at the exit
    assert min(fig["last"].values()) > EXIT_X - 0.3  # within a frame's walk of the exit


def test_agents_spawned_during_the_run_join_then(model):
    """Two agents added to the simulation after frame 60 join at the first frame whose two
    bracketing steps both hold them: at 120 Hz and 0.01 s, the simulation is at step 51 after
    frame 60, the new agents are first read at step 52, and frame 63 (63 / 1.2 = 52.5) is the
    first between two steps that hold them."""
    sim, journey, exit_, first_ids = corridor(4)
    coupled = JuPedSimCrowd(sim, Crowd(model, 0, seed=2))
    added: list[int] = []

    def spawn(out):
        if out.index == 60:
            assert sim.iteration_count() == 51
            added.extend(sim.add_agent(jps.CollisionFreeSpeedModelAgentParameters(
                position=(0.4, y), journey_id=journey, stage_id=exit_)) for y in (0.5, 1.5))

    tracks = coupled.run(seconds=1.0, until_empty=False, on_frame=spawn)
    rows = np.searchsorted(tracks.ids, added)
    # JuPedSim counts agents over every simulation of the process: the next two numbers
    assert tracks.ids[rows].tolist() == added == [max(first_ids) + 1, max(first_ids) + 2]
    assert tracks.first[rows].tolist() == [63, 63]
    for r, y in zip(rows, (0.5, 1.5), strict=True):
        start = to_plane(tracks.root_translation[r][0])
        assert np.hypot(*(start - (0.4, y))) < 0.05  # where JuPedSim put it, 2 steps walked


def test_corridor_root_tracks_the_simulation(corridor_run):
    p95 = np.percentile(corridor_run[2]["err"], 95)
    assert p95 < 0.15, f"root 95th percentile {p95:.3f} m from the simulated position"


def test_corridor_heading_follows_the_velocity(corridor_run):
    c = corridor_run[2]
    moving = c["speed"] > 0.3
    worst = np.degrees(np.percentile(c["yaw_err"][moving], 95))
    assert worst < 15.0, f"heading 95th percentile {worst:.1f} degrees off the velocity"


def test_corridor_feet_stay_above_the_floor(corridor_run):
    low = corridor_run[2]["foot_margin"].min()
    assert low >= -0.01, f"a foot {-low * 100:.1f} cm below its rest height"


def test_corridor_run_writes_valid_usd_and_glb(corridor_run, tmp_path):
    pytest.importorskip("pxr", reason="usd-core is not installed (pip install usd-core)")
    pytest.importorskip("pygltflib", reason="pygltflib is not installed (pip install pygltflib)")
    from pxr import Usd, UsdGeom

    from tests.exporters.test_gltf import assert_clean
    from tests.exporters.test_usd import skel_array_problems, validator_issues
    from varimo.exporters.gltf import write_gltf
    from varimo.exporters.usd import write_usd

    tracks = corridor_run[1]
    motions, offsets = tracks.motions(), tracks.offsets()
    usd = write_usd(motions, tmp_path / "corridor.usdc", offsets=offsets,
                    first_frames=tracks.first)
    stage = Usd.Stage.Open(str(usd))
    assert validator_issues(stage) == []
    assert skel_array_problems(stage) == []
    assert stage.GetEndTimeCode() == tracks.n_frames - 1
    # an agent that left early is hidden at the end
    a = int(np.argmin(tracks.counts))
    if tracks.counts[a] < tracks.n_frames:
        img = UsdGeom.Imageable(stage.GetPrimAtPath(f"/Crowd/Agent_{a:03d}"))
        assert img.ComputeVisibility(tracks.n_frames - 1) == "invisible"
    assert_clean(write_gltf(motions, tmp_path / "corridor.glb", offsets=offsets,
                            first_frames=tracks.first))
