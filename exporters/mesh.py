"""A capsule body for any skeleton, rigidly bound to its joints (NumPy only).

The body is what the exporters skin and what previews draw, so that "something visible moves"
whatever skeleton a take has. One capsule per bone: from each joint to each of its children and to
each of its end sites, bound entirely to the joint at the bone's start (the joint whose rotation
moves that bone). Skinning is therefore rigid (one joint per vertex, weight 1).

Radius rule (``radius=None``): ``r = 0.15 * bone length``, clipped to ``[0.012 h, 0.045 h]`` where
``h`` is the skeleton's rest size (the largest extent of its rest pose bounding box, end sites
included). For a 1.7 m human that is 2 cm to 7.7 cm: fingers and spine links stay visible, thighs do
not swell into barrels. Bones shorter than ``1e-6 h`` (co-located joints, common in BVH files) get
no capsule.

Letters: J joints, E end sites, B bones, V vertices, T triangles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varimo.runtime.kinematics import end_site_positions, forward_kinematics
from varimo.runtime.rotations import quat_apply, quat_identity
from varimo.runtime.skeleton import Skeleton

RADIUS_FRACTION = 0.15
RADIUS_MIN_FRACTION = 0.012
RADIUS_MAX_FRACTION = 0.045
_SEGMENTS = 12  # vertices around each ring
_CAP_RINGS = 3  # rings per hemisphere, not counting the pole


@dataclass(frozen=True)
class Body:
    """A triangle mesh in the rest (bind) pose, root joint at the origin, metres, y-up.

    Attributes:
        vertices: (V, 3) float positions.
        normals: (V, 3) float unit outward normals.
        faces: (T, 3) int vertex indices, counter-clockwise seen from outside.
        joint: (V,) int, the joint each vertex is rigidly bound to.
    """

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    joint: np.ndarray

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])


def rest_size(skeleton: Skeleton) -> float:
    """Largest extent (metres) of the rest pose bounding box, end sites included; 1.0 if zero."""
    pos, wr = forward_kinematics(skeleton, quat_identity((skeleton.n_joints,)), np.zeros(3))
    allp = np.concatenate([pos, end_site_positions(skeleton, wr, pos)], axis=0)
    size = float(np.max(allp.max(axis=0) - allp.min(axis=0)))
    return size if size > 0 else 1.0


def _bones(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bone start points (B, 3), end points (B, 3) and owning joints (B,) in the rest pose."""
    pos, wr = forward_kinematics(skeleton, quat_identity((skeleton.n_joints,)), np.zeros(3))
    ends = end_site_positions(skeleton, wr, pos)
    child = np.arange(1, skeleton.n_joints)
    owner = np.concatenate([skeleton.parents[child], skeleton.end_site_parents]).astype(np.int64)
    start = pos[owner]
    stop = np.concatenate([pos[child], ends], axis=0)
    return start, stop, owner


def _unit_capsule() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A capsule template along +z: (normal (V,3), which end (V,) 0 bottom/1 top, faces (T,3)).

    A vertex's position is ``center[end] + r * normal`` with centers at z=0 and z=L.
    """
    s, k = _SEGMENTS, _CAP_RINGS
    theta = 2.0 * np.pi * np.arange(s) / s
    # latitudes from just above the bottom pole to the equator, then equator to below the top pole
    lat_bottom = -0.5 * np.pi + 0.5 * np.pi * np.arange(1, k + 1) / k  # ends at 0 (equator)
    lat_top = 0.5 * np.pi * np.arange(0, k) / k  # starts at 0 (equator)
    rings = [(lat, 0) for lat in lat_bottom] + [(lat, 1) for lat in lat_top]
    normals = [np.array([[0.0, 0.0, -1.0]])]
    end = [np.array([0])]
    for lat, e in rings:
        c = np.cos(lat)
        ring = [c * np.cos(theta), c * np.sin(theta), np.full(s, np.sin(lat))]
        normals.append(np.stack(ring, -1))
        end.append(np.full(s, e))
    normals.append(np.array([[0.0, 0.0, 1.0]]))
    end.append(np.array([1]))
    n = np.concatenate(normals)
    e = np.concatenate(end)
    nring = len(rings)
    top_pole = 1 + nring * s
    faces = []
    nxt = (np.arange(s) + 1) % s
    ring0 = 1 + np.arange(s)
    # bottom fan: seen from below (-z), counter-clockwise means decreasing theta
    faces.append(np.stack([np.zeros(s, dtype=np.int64), ring0[nxt], ring0], -1))
    for r in range(nring - 1):
        a = 1 + r * s + np.arange(s)
        b = a + s
        faces.append(np.stack([a, a[nxt], b[nxt]], -1))
        faces.append(np.stack([a, b[nxt], b], -1))
    last = 1 + (nring - 1) * s + np.arange(s)
    faces.append(np.stack([last, last[nxt], np.full(s, top_pole)], -1))
    return n, e, np.concatenate(faces).astype(np.int64)


def _frame(direction: np.ndarray) -> np.ndarray:
    """A rotation matrix (3,3) whose third column is the unit ``direction`` (right-handed)."""
    z = direction / np.linalg.norm(direction)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def bone_radii(skeleton: Skeleton, radius: float | None = None) -> np.ndarray:
    """Capsule radius (B,) of each bone (children first in joint order, then end sites)."""
    start, stop, _ = _bones(skeleton)
    if radius is not None:
        if not (np.isfinite(radius) and radius > 0):
            raise ValueError(f"radius must be a positive number of metres; got {radius}")
        return np.full(start.shape[0], float(radius))
    h = rest_size(skeleton)
    length = np.linalg.norm(stop - start, axis=-1)
    return np.clip(RADIUS_FRACTION * length, RADIUS_MIN_FRACTION * h, RADIUS_MAX_FRACTION * h)


def capsule_body(skeleton: Skeleton, radius: float | None = None) -> Body:
    """One capsule per bone in the rest pose (root at the origin), each bound to its start joint.

    Args:
        skeleton: the joint hierarchy (J joints, E end sites).
        radius: one radius in metres for every capsule, or None for the length rule above.

    Returns:
        a :class:`Body`. A skeleton without any bone of positive length gets one sphere at the root.
    """
    start, stop, owner = _bones(skeleton)
    radii = bone_radii(skeleton, radius)
    h = rest_size(skeleton)
    length = np.linalg.norm(stop - start, axis=-1)
    keep = length > 1e-6 * h
    if not np.any(keep):  # a lone joint: a sphere (a capsule of zero length along +y)
        start, stop = np.zeros((1, 3)), np.array([[0.0, 1e-9, 0.0]])
        owner = np.zeros(1, dtype=np.int64)
        radii = np.array([radius if radius is not None else RADIUS_MAX_FRACTION * h])
        keep = np.array([True])
    tn, tend, tfaces = _unit_capsule()
    verts, norms, faces, joints = [], [], [], []
    base = 0
    for a, b, j, r in zip(start[keep], stop[keep], owner[keep], radii[keep], strict=True):
        m = _frame(b - a)
        n = tn @ m.T
        centers = np.where(tend[:, None] == 1, b, a)
        verts.append(centers + r * n)
        norms.append(n)
        faces.append(tfaces + base)
        joints.append(np.full(tn.shape[0], j, dtype=np.int64))
        base += tn.shape[0]
    return Body(
        vertices=np.concatenate(verts),
        normals=np.concatenate(norms),
        faces=np.concatenate(faces),
        joint=np.concatenate(joints),
    )


def _check_pose(skeleton: Skeleton, rotations: np.ndarray) -> np.ndarray:
    rotations = np.asarray(rotations, dtype=float)
    if rotations.shape[-2:] != (skeleton.n_joints, 4):
        raise ValueError(f"rotations must be [..., {skeleton.n_joints}, 4]; got {rotations.shape}")
    return rotations


def skin_vertices(
    body: Body, skeleton: Skeleton, rotations: np.ndarray, root_translation: np.ndarray
) -> np.ndarray:
    """Posed vertex positions ``[..., V, 3]`` (rigid skinning by forward kinematics).

    Each vertex v bound to joint j moves as ``x_j + R_j (v - x_j^rest)`` where ``x_j, R_j`` are the
    joint's world position and rotation and ``x_j^rest`` its rest position (root at the origin,
    identity rotations), so ``skin_vertices`` of the rest pose returns ``body.vertices``.

    Args:
        body: the capsule body of ``skeleton``.
        skeleton: J joints.
        rotations: ``[..., J, 4]`` local rotations (w, x, y, z), for example (F, J, 4).
        root_translation: ``[..., 3]`` world position of the root joint, for example (F, 3).
    """
    rotations = _check_pose(skeleton, rotations)
    pos, wr = forward_kinematics(skeleton, rotations, root_translation)
    rest = skeleton.rest_positions()
    local = body.vertices - rest[body.joint]  # (V, 3) offset from the bound joint at rest
    return pos[..., body.joint, :] + quat_apply(wr[..., body.joint, :], local)


def skin_normals(body: Body, skeleton: Skeleton, rotations: np.ndarray) -> np.ndarray:
    """Posed unit normals ``[..., V, 3]``: each normal rotated by its joint's world rotation."""
    rotations = _check_pose(skeleton, rotations)
    _, wr = forward_kinematics(skeleton, rotations, np.zeros(3))
    return quat_apply(wr[..., body.joint, :], body.normals)


def grid_offsets(n: int, spacing: float) -> np.ndarray:
    """(N, 3) ground-plane positions on a near-square grid centred on the origin (x columns,
    z rows, y = 0), ``spacing`` metres apart."""
    if n < 1:
        raise ValueError(f"need at least one agent; got {n}")
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    i = np.arange(n)
    x = (i % cols - (cols - 1) / 2.0) * spacing
    z = (i // cols - (rows - 1) / 2.0) * spacing
    return np.stack([x, np.zeros(n), z], axis=-1)


def agent_translations(motions, offsets: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) translation of each agent of a crowd so that its first-frame root lands at its place.

    Agent i is moved by ``offsets[i] - (x0, 0, z0)`` where ``(x0, z0)`` is its root's first-frame
    ground position: the take keeps its own height and path shape but starts at ``offsets[i]``
    (y of the offset raises or lowers it). Default offsets: :func:`grid_offsets` with a spacing of
    1.25 times the largest skeleton's rest size.

    Args:
        motions: N Motions.
        offsets: (N, 3) places in metres, or None for the grid.
    """
    motions = list(motions)
    n = len(motions)
    if offsets is None:
        spacing = 1.25 * max(rest_size(m.skeleton) for m in motions)
        offsets = grid_offsets(n, spacing)
    offsets = np.asarray(offsets, dtype=float)
    if offsets.shape != (n, 3) or not np.all(np.isfinite(offsets)):
        raise ValueError(f"offsets must be a finite ({n}, 3) array for {n} agents; "
                         f"got shape {offsets.shape}")
    start = np.array([m.root_translation[0] for m in motions]).reshape(n, 3)
    start[:, 1] = 0.0
    return offsets - start
