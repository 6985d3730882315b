"""Shared helpers for the exporter tests: a synthetic skeleton and take, and real-take loading.

The synthetic take exercises what real files do: a zero-length bone (co-located joints), end
sites, large rotations and quaternion sign flips between frames.
"""

from __future__ import annotations

import numpy as np
from varimo.runtime.rotations import expmap_to_quat
from varimo.runtime.skeleton import Motion, Skeleton


def synthetic_skeleton() -> Skeleton:
    """A 12-joint biped (metres, y-up) with 5 end sites and one zero-length bone."""
    names = ("hips", "spine", "chest", "neck", "head", "lshoulder", "lelbow", "rshoulder",
             "relbow", "lhip", "lknee", "rknee_zero")
    parents = [-1, 0, 1, 2, 3, 2, 5, 2, 7, 0, 9, 0]
    offsets = [[0.1, 0.95, -0.05], [0, 0.12, 0], [0, 0.15, 0], [0, 0.2, 0], [0, 0.08, 0.02],
               [0.18, 0.12, 0], [0.28, 0, 0], [-0.18, 0.12, 0], [-0.28, 0, 0], [0.1, -0.05, 0],
               [0, -0.45, 0], [0, 0, 0]]
    esp = [4, 6, 8, 10, 11]
    eso = [[0, 0.15, 0], [0.25, 0, 0], [-0.25, 0, 0], [0, -0.45, 0.05], [0, -0.9, 0.05]]
    return Skeleton(names=names, parents=np.array(parents), offsets=np.array(offsets, float),
                    end_site_parents=np.array(esp), end_site_offsets=np.array(eso, float),
                    source_unit="cm", meters_per_unit=0.01)


def synthetic_motion(n_frames: int = 40, fps: float = 30.0, seed: int = 0,
                     skeleton: Skeleton | None = None) -> Motion:
    """A smooth take with big rotations; every other frame's quaternions have their sign flipped
    (the same rotations), so writers must make the hemisphere continuous themselves."""
    skel = skeleton or synthetic_skeleton()
    rng = np.random.default_rng(seed)
    j = skel.n_joints
    t = np.arange(n_frames) / fps
    amp = rng.uniform(0.3, 1.4, size=(j, 3))
    freq = rng.uniform(0.3, 1.5, size=(j, 3))
    phase = rng.uniform(0, 2 * np.pi, size=(j, 3))
    ev = amp * np.sin(2 * np.pi * freq * t[:, None, None] + phase)
    q = expmap_to_quat(ev)
    q[1::2] *= -1.0
    root = np.stack([0.8 * t, 0.95 + 0.03 * np.sin(6 * t), 0.2 * np.cos(t)], axis=-1)
    return Motion(skeleton=skel, fps=fps, root_translation=root, rotations=q, name="synthetic")
