"""Small synthetic Motions with known structure, for testing and illustrating the metrics.

``toy_skeleton`` is a 9-joint legged figure (hip root, two legs ending in ``lFoot``/``rFoot``
with toe end sites, spine, head); ``toy_walk`` drives it with sinusoids (a periodic gait whose
amplitude, frequency, phase and speed are parameters); ``toy_walks`` draws a set of such takes
from one distribution (for tests that need several takes of one process); ``noise_motion`` gives
it independent random rotations every frame (white noise: no temporal structure at all).
"""

from __future__ import annotations

import numpy as np

from varimo.runtime import Motion, Skeleton
from varimo.runtime import rotations as R

HIP_HEIGHT = 0.9


def toy_skeleton() -> Skeleton:
    """hip, lThigh, lShin, lFoot, rThigh, rShin, rFoot, spine, head (metres, y up, +z forward)."""
    names = ("hip", "lThigh", "lShin", "lFoot", "rThigh", "rShin", "rFoot", "spine", "head")
    parents = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7])
    offsets = np.array([
        [0, HIP_HEIGHT, 0], [0.1, -0.05, 0], [0, -0.42, 0], [0, -0.40, 0],
        [-0.1, -0.05, 0], [0, -0.42, 0], [0, -0.40, 0], [0, 0.2, 0], [0, 0.35, 0],
    ], dtype=float)
    return Skeleton(names=names, parents=parents, offsets=offsets,
                    end_site_parents=np.array([3, 6, 8]),
                    end_site_offsets=np.array([[0, -0.03, 0.12], [0, -0.03, 0.12], [0, 0.1, 0]]))


def toy_walk(seconds: float = 4.0, fps: float = 30.0, *, amplitude: float = 0.5,
             frequency: float = 1.0, phase: float = 0.0, speed: float = 1.2,
             heading: float = 0.0, name: str = "walk") -> Motion:
    """A periodic gait: thighs swing ``amplitude`` rad at ``frequency`` Hz in antiphase, knees
    bend on the back swing, the spine counter-rotates, the root moves at ``speed`` m/s along the
    direction ``heading`` (rad about +y from +z) and bobs at twice the step frequency."""
    skel = toy_skeleton()
    t = np.arange(int(round(seconds * fps))) / fps
    w = 2.0 * np.pi * frequency * t + phase
    q = R.quat_identity((len(t), skel.n_joints))
    x = np.array([1.0, 0.0, 0.0])
    yaw = R.quat_from_yaw(np.full(len(t), heading))
    q[:, 0] = R.quat_mul(yaw, R.quat_about_axis(0, 0.05 * np.sin(2 * w)))
    q[:, 1] = R.quat_from_axis_angle(x, -amplitude * np.sin(w))
    q[:, 2] = R.quat_from_axis_angle(x, 0.8 * amplitude * np.maximum(0.0, np.sin(w)))
    q[:, 4] = R.quat_from_axis_angle(x, amplitude * np.sin(w))
    q[:, 5] = R.quat_from_axis_angle(x, 0.8 * amplitude * np.maximum(0.0, -np.sin(w)))
    q[:, 7] = R.quat_about_axis(1, 0.2 * amplitude * np.sin(w))
    fwd = np.array([np.sin(heading), 0.0, np.cos(heading)])
    root = speed * t[:, None] * fwd[None]
    root[:, 1] = HIP_HEIGHT + 0.02 * np.cos(2 * w)
    return Motion(skel, fps, root, q, name=name)


def toy_walks(n: int, seed: int, seconds: float = 3.0, fps: float = 30.0, *,
              amplitude: tuple[float, float] = (0.4, 0.6)) -> list[Motion]:
    """``n`` toy walks drawn independently from one process: amplitude uniform in
    ``amplitude``, frequency in [0.9, 1.1] Hz, phase in [0, 6) rad, speed in [1.0, 1.3] m/s."""
    rng = np.random.default_rng(seed)
    return [toy_walk(seconds, fps, amplitude=rng.uniform(*amplitude),
                     frequency=rng.uniform(0.9, 1.1), phase=rng.uniform(0, 6),
                     speed=rng.uniform(1.0, 1.3), name=f"walk_{k:03d}") for k in range(n)]


def noise_motion(seconds: float = 4.0, fps: float = 30.0, seed: int = 0,
                 name: str = "noise") -> Motion:
    """Independent uniformly random joint rotations every frame and a jittering root."""
    skel = toy_skeleton()
    rng = np.random.default_rng(seed)
    f = int(round(seconds * fps))
    q = R.quat_normalize(rng.normal(size=(f, skel.n_joints, 4)))
    root = np.cumsum(rng.normal(scale=0.05, size=(f, 3)), axis=0)
    root[:, 1] += HIP_HEIGHT
    return Motion(skel, fps, root, q, name=name)
