"""The features of the paper's section 4.2 and equation (2), built by ONE set of functions that the
trainer (on whole takes) and the runtime sampler (one frame at a time, for N agents) both call.

Per frame, the state of a figure is two flat vectors:

- ``config`` (Dc,): the skeleton configuration feature (SCF). For the root, 7 numbers (section 4.2:
  ground-plane translation and rotation about the vertical relative to the root at the previous
  frame, plus height and tilt): ``[vx, vz, yaw_rate, height, tilt_x, tilt_y, tilt_z]``, where
  ``(vx, vz)`` is the root's ground velocity (m/s) in its heading frame at the previous frame,
  ``yaw_rate`` is in rad/s, ``height`` in metres and ``tilt`` is the exponential map of the root's
  rotation with the heading removed. Then 3 exponential-map DOFs per non-root joint: the map of
  its local rotation, or, where the model has a ``reference`` rotation r for the joint, of
  ``r^-1 q`` (so q = r exp(v)). The exponential map is singular at pi, where a joint whose
  rotation hovers there (an HDM05 wrist, a deep squat's knees) flips between branches; measured
  from the joint's mean rotation its maps stay small (``recentre.py``).
- ``dynamic`` (Dd = 3 J,): the positional velocity (m/s) of every joint, by forward kinematics in
  the root's heading-aligned frame (root on the vertical axis, heading along +z), differenced
  between frames times fps (section 4.2's dynamic feature).

A *unit* is what one SLFM predicts: a joint's 3 DOFs, or the root's 7. Its inputs are gathered
from those vectors by index arrays (see ``UnitLayout``) following equation (2):

- t = 1: ``config(t)`` of the ancestors A_i;
- t = 2: ``config(t-1)`` of the parent joints J_pi = A_i + {j_i};
- t = 3: ``config(t-1), config(t-2), dynamic(t-1)`` of J_pi;
- t > 3: ``config(t-1), config(t-2), dynamic(t-1), dynamic(t-2)`` of J_pi.

Letters: F frames, J joints, N agents, D input dims.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import rotations as rot
from .kinematics import forward_kinematics
from .recentre import absolute, relative
from .skeleton import Skeleton

__all__ = ["CASES", "ROOT_DIMS", "ROOT_OUTPUTS", "UnitLayout", "case_of_frame", "config_size",
           "config_slice", "config_to_motion", "config_to_pose", "dynamic_features", "dynamic_step",
           "heading_positions", "integrate_root", "motion_config", "root_config", "smooth",
           "split_root", "stack_history", "state_size", "unit_index", "unit_inputs"]

ROOT_DIMS = 7
ROOT_OUTPUTS = ("vx", "vz", "yaw_rate", "height", "tilt_x", "tilt_y", "tilt_z")
CASES = (1, 2, 3, 4)  # equation (2): t = 1, t = 2, t = 3, t > 3


def config_size(n_joints: int) -> int:
    """Length Dc of the config vector of a J-joint skeleton."""
    return ROOT_DIMS + 3 * (n_joints - 1)


def config_slice(j: int) -> slice:
    """Where unit ``j`` (0 = root) sits in the config vector."""
    return slice(0, ROOT_DIMS) if j == 0 else slice(ROOT_DIMS + 3 * (j - 1), ROOT_DIMS + 3 * j)


def case_of_frame(t: int) -> int:
    """The case of equation (2) for 0-based frame index ``t`` (frame t+1 of the paper)."""
    return min(t + 1, 4)


@dataclass(frozen=True)
class UnitLayout:
    """Index arrays that gather one unit's SLFM inputs from the state vectors, per case.

    Attributes:
        unit: joint index (0 is the root).
        ancestors: A_i, joint indices (top first).
        parents: J_pi, joint indices (A_i + {j_i}, plus for the root its coupling joints).
    """

    unit: int
    ancestors: tuple[int, ...]
    parents: tuple[int, ...]

    def config_index(self, joints: tuple[int, ...]) -> np.ndarray:
        if not joints:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([np.arange(config_slice(j).start, config_slice(j).stop)
                               for j in joints])

    def dynamic_index(self, joints: tuple[int, ...]) -> np.ndarray:
        if not joints:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([np.arange(3 * j, 3 * j + 3) for j in joints])

    def input_dims(self, case: int) -> int:
        c = len(self.config_index(self.parents))
        d = len(self.dynamic_index(self.parents))
        return {1: len(self.config_index(self.ancestors)), 2: c, 3: 2 * c + d,
                4: 2 * c + 2 * d}[case]


def state_size(n_joints: int) -> int:
    """Length Ds of one frame's state vector ``[config, dynamic]``."""
    return config_size(n_joints) + 3 * n_joints


def stack_history(config: np.ndarray, dynamic: np.ndarray, t: np.ndarray | int) -> np.ndarray:
    """The stacked vector ``V = [S(t), S(t-1), S(t-2)]`` that every unit's inputs are gathered
    from, where ``S(s) = [config(s), dynamic(s)]``.

    Args:
        config: ``[..., F, Dc]`` and dynamic ``[..., F, Dd]`` histories.
        t: 0-based frame index (int) or indices (T,). Frames before 0 are read as frame 0; the
            cases of equation (2) never use them.

    Returns:
        ``[..., 3 Ds]`` (int t) or ``[..., T, 3 Ds]``.
    """
    t = np.asarray(t)
    state = np.concatenate([config, dynamic], axis=-1)
    parts = [np.take(state, np.maximum(t - k, 0), axis=-2) for k in range(3)]
    return np.concatenate(parts, axis=-1)


def unit_index(layout: UnitLayout, case: int, n_joints: int,
               keep: np.ndarray | None = None) -> np.ndarray:
    """Gather indices into ``stack_history``'s vector for ``layout``'s inputs in ``case``.

    Equation (2): case 1 (t = 1) reads config(t) of A_i; case 2 config(t-1) of J_pi; case 3 adds
    config(t-2) and dynamic(t-1); case 4 (t > 3) adds dynamic(t-2).

    Args:
        keep: optional boolean mask (Ds,) of state entries that carry information (config DOFs
            held constant are dropped from every input).
    """
    dc = config_size(n_joints)
    ds = state_size(n_joints)

    def sel(idx: np.ndarray, lag: int, offset: int) -> np.ndarray:
        idx = idx + offset
        if keep is not None:
            idx = idx[keep[idx]]
        return idx + lag * ds

    ci = layout.config_index(layout.parents)
    di = layout.dynamic_index(layout.parents)
    if case == 1:
        return sel(layout.config_index(layout.ancestors), 0, 0)
    parts = [sel(ci, 1, 0)]
    if case >= 3:
        parts += [sel(ci, 2, 0), sel(di, 1, dc)]
    if case == 4:
        parts.append(sel(di, 2, dc))
    return np.concatenate(parts)


def unit_inputs(layout: UnitLayout, case: int, config: np.ndarray, dynamic: np.ndarray,
                t: np.ndarray | int) -> np.ndarray:
    """SLFM inputs of equation (2) for ``layout``'s unit at frame(s) ``t``.

    Args:
        layout: the unit's index arrays.
        case: 1, 2, 3 or 4 (t = 1, 2, 3, > 3).
        config: ``[..., F, Dc]`` config history.
        dynamic: ``[..., F, Dd]`` dynamic-feature history.
        t: 0-based frame index (int) or indices (array of T) being predicted.

    Returns:
        ``[..., D]`` for an int ``t`` or ``[..., T, D]`` for an array.
    """
    n_joints = dynamic.shape[-1] // 3
    v = stack_history(config, dynamic, t)
    return np.take(v, unit_index(layout, case, n_joints), axis=-1)


def split_root(root_rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Heading (yaw, radians) ``[...]`` and tilt quaternion ``[..., 4]`` with q = yaw * tilt."""
    yaw = rot.quat_yaw(root_rotation)
    tilt = rot.quat_mul(rot.quat_conj(rot.quat_from_yaw(yaw)), root_rotation)
    return yaw, tilt


def smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Zero-phase Gaussian smoothing of ``x`` (F, ...) along time, ``sigma`` in frames, with the
    ends padded by reflection (so a straight path stays straight at its ends)."""
    if sigma <= 0 or x.shape[0] < 3:
        return np.array(x, dtype=float)
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    r = min(r, x.shape[0] - 1)
    k = k[len(k) // 2 - r: len(k) // 2 + r + 1]
    k /= k.sum()
    # odd reflection about the end point keeps a linear trend linear
    head = 2 * x[:1] - x[1:r + 1][::-1]
    tail = 2 * x[-1:] - x[-r - 1:-1][::-1]
    xp = np.concatenate([head, x, tail])
    out = np.zeros_like(x, dtype=float)
    for i, w in enumerate(k):
        out += w * xp[i: i + x.shape[0]]
    return out


def root_config(root_rotation: np.ndarray, root_translation: np.ndarray,
                fps: float, smooth_s: float = 0.0) -> np.ndarray:
    """Root config (F, 7) of a take from its root rotations (F, 4) and translations (F, 3).

    The velocities of frame 0 (which has no previous frame) copy those of frame 1. With
    ``smooth_s`` > 0 the ground path and heading are smoothed (Gaussian, sigma in seconds) before
    they are differenced: at 120 Hz, frame differences of a captured hip turn millimetres of
    marker noise into +-0.2 m/s of velocity noise, which the model would otherwise learn and
    replay as white noise on every frame.
    """
    yaw, tilt = split_root(root_rotation)
    if smooth_s > 0:
        sig = smooth_s * fps
        yaw = smooth(np.unwrap(yaw), sig)
        root_translation = np.concatenate(
            [smooth(root_translation[:, [0, 2]], sig)[:, :1], root_translation[:, 1:2],
             smooth(root_translation[:, [0, 2]], sig)[:, 1:]], axis=1)
    tilt_v = rot.expmap_continuous(rot.quat_to_expmap(tilt))
    f = root_rotation.shape[0]
    out = np.zeros((f, ROOT_DIMS))
    if f > 1:
        d = np.diff(root_translation, axis=0)
        back = rot.quat_from_yaw(-yaw[:-1])
        local = rot.quat_apply(back, np.stack([d[:, 0], np.zeros(f - 1), d[:, 2]], -1))
        out[1:, 0] = local[:, 0] * fps
        out[1:, 1] = local[:, 2] * fps
        out[1:, 2] = np.angle(np.exp(1j * np.diff(yaw))) * fps
        out[0, :3] = out[1, :3]
    out[:, 3] = root_translation[:, 1]
    out[:, 4:7] = tilt_v
    return out


def integrate_root(root_cfg: np.ndarray, yaw: np.ndarray, ground: np.ndarray,
                   fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Advance the root by one frame (the inverse of ``root_config``).

    Args:
        root_cfg: ``[..., 7]`` root config of the new frame.
        yaw: ``[...]`` heading at the previous frame (radians).
        ground: ``[..., 2]`` ground-plane (x, z) position at the previous frame.
        fps: frames per second.

    Returns:
        new yaw ``[...]``, new ground ``[..., 2]``, root rotation ``[..., 4]``, root translation
        ``[..., 3]``.
    """
    step = np.stack([root_cfg[..., 0], np.zeros_like(root_cfg[..., 0]), root_cfg[..., 1]],
                    axis=-1) / fps
    world = rot.quat_apply(rot.quat_from_yaw(yaw), step)
    new_ground = ground + world[..., [0, 2]]
    new_yaw = yaw + root_cfg[..., 2] / fps
    q = rot.quat_mul(rot.quat_from_yaw(new_yaw), rot.expmap_to_quat(root_cfg[..., 4:7]))
    trans = np.stack([new_ground[..., 0], root_cfg[..., 3], new_ground[..., 1]], axis=-1)
    return new_yaw, new_ground, q, trans


def config_to_pose(config: np.ndarray, n_joints: int, reference: np.ndarray | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations ``[..., J, 4]`` (root = tilt only) and heights ``[...]`` from configs
    (``reference`` (J, 4): the rotations the joints' maps are measured from; None: none)."""
    lead = config.shape[:-1]
    ex = np.empty(lead + (n_joints, 3))
    ex[..., 0, :] = config[..., 4:7]
    ex[..., 1:, :] = config[..., ROOT_DIMS:].reshape(lead + (n_joints - 1, 3))
    return absolute(rot.expmap_to_quat(ex), reference), config[..., 3]


def heading_positions(skeleton: Skeleton, config: np.ndarray,
                      reference: np.ndarray | None = None) -> np.ndarray:
    """Heading-frame joint positions ``[..., J, 3]`` from configs ``[..., Dc]``.

    The root sits at (0, height, 0) with only its tilt applied, so positions do not depend on
    where the figure is or which way it faces.
    """
    q, h = config_to_pose(config, skeleton.n_joints, reference)
    root = np.zeros(h.shape + (3,))
    root[..., 1] = h
    return forward_kinematics(skeleton, q, root)[0]


def dynamic_features(skeleton: Skeleton, config: np.ndarray, fps: float,
                     reference: np.ndarray | None = None) -> np.ndarray:
    """Dynamic features (F, 3J) of a take from its config history (F, Dc).

    Frame 0 has no previous frame; its row copies frame 1 (equation (2) never reads it: case 3
    uses dynamic(t-1) with t-1 >= 1).
    """
    pos = heading_positions(skeleton, config, reference)
    dyn = np.zeros_like(pos)
    if pos.shape[0] > 1:
        dyn[1:] = np.diff(pos, axis=0) * fps
        dyn[0] = dyn[1]
    return dyn.reshape(pos.shape[0], -1)


def dynamic_step(skeleton: Skeleton, config_now: np.ndarray, pos_prev: np.ndarray,
                 fps: float, reference: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """One runtime step of the dynamic feature for N agents.

    Args:
        config_now: ``[N, Dc]`` configs of the frame just sampled.
        pos_prev: ``[N, J, 3]`` heading-frame positions of the previous frame.

    Returns:
        dynamic ``[N, 3J]`` and the new heading-frame positions ``[N, J, 3]``.
    """
    pos = heading_positions(skeleton, config_now, reference)
    return ((pos - pos_prev) * fps).reshape(pos.shape[0], -1), pos


def motion_config(rotations: np.ndarray, root_translation: np.ndarray, fps: float,
                  smooth_s: float = 0.0, reference: np.ndarray | None = None) -> np.ndarray:
    """Config history (F, Dc) of a take: root config and continuous joint exponential maps.

    Args:
        rotations: (F, J, 4) local rotations; root_translation: (F, 3).
        smooth_s: smoothing of the root's ground path and heading (see ``root_config``).
        reference: (J, 4) the rotations the joints' maps are measured from (None: none).
    """
    f, j = rotations.shape[:2]
    out = np.empty((f, config_size(j)))
    out[:, :ROOT_DIMS] = root_config(rotations[:, 0], root_translation, fps, smooth_s)
    local = relative(rotations, reference)[:, 1:]
    # continuity over time: a 2 pi jump in a training target ruins a GP fit
    ex = rot.expmap_continuous(rot.quat_to_expmap(local))
    out[:, ROOT_DIMS:] = ex.reshape(f, -1)
    return out


def config_to_motion(config: np.ndarray, fps: float, yaw0: np.ndarray | float = 0.0,
                     ground0: np.ndarray | None = None, reference: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Integrate config histories ``[..., F, Dc]`` into root translations ``[..., F, 3]`` and
    local rotations ``[..., F, J, 4]``, starting from heading ``yaw0`` and ground (x, z)
    ``ground0`` before the first frame (the first frame's velocities move the root once)."""
    lead = config.shape[:-2]
    f = config.shape[-2]
    j = (config.shape[-1] - ROOT_DIMS) // 3 + 1
    yaw = np.broadcast_to(np.asarray(yaw0, dtype=float), lead).copy()
    ground = np.zeros(lead + (2,)) if ground0 is None else np.broadcast_to(
        np.asarray(ground0, dtype=float), lead + (2,)).copy()
    q, _ = config_to_pose(config, j, reference)
    trans = np.empty(lead + (f, 3))
    for t in range(f):
        yaw, ground, q[..., t, 0, :], trans[..., t, :] = integrate_root(
            config[..., t, :ROOT_DIMS], yaw, ground, fps)
    return trans, q
