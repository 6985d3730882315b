"""Shared helpers for the exporter tests: a synthetic skeleton and take, and real-take loading.

The synthetic take exercises what real files do: a zero-length bone (co-located joints), end
sites, large rotations and quaternion sign flips between frames.
"""

from __future__ import annotations

import numpy as np

from varimo.runtime.rotations import expmap_to_quat, quat_slerp, quat_to_matrix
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


# --- real takes --------------------------------------------------------------------------------

def real_bvh_take() -> Motion:
    """CMU 07_01 walk (Daz BVH, 43 joints, 120 fps); skips when the shared mocap is absent."""
    from tests.conftest import mocap_path
    from varimo.trainer.takes import load_take

    return load_take(mocap_path("cmu-daz-bvh", "07", "07_01.bvh"))


def real_amc_take() -> Motion:
    """CMU 07_01 walk from the original ASF/AMC (31 joints, 120 fps); skips when absent."""
    from tests.conftest import mocap_path
    from varimo.formats import read_amc

    return read_amc(mocap_path("cmu-asfamc", "07_01.amc"),
                    mocap_path("cmu-asfamc", "07-walk.asf"))


# --- glTF read-back: our own decoder and scene evaluator, independent of the writer ------------

_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32,
           5126: np.float32}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def gltf_load(path):
    """(GLTF2, buffer bytes) for a .glb or a .gltf with an embedded data URI."""
    import base64

    import pygltflib

    g = pygltflib.GLTF2().load(str(path))
    if str(path).endswith(".glb"):
        blob = g.binary_blob()
    else:
        uri = g.buffers[0].uri
        blob = base64.b64decode(uri.split(",", 1)[1])
    return g, blob


def gltf_accessor(g, blob: bytes, index: int) -> np.ndarray:
    """Decode accessor ``index`` to an array (count, ncomp) (or (count,) for SCALAR)."""
    acc = g.accessors[index]
    view = g.bufferViews[acc.bufferView]
    dt = np.dtype(_DTYPES[acc.componentType])
    n = _NCOMP[acc.type]
    start = (view.byteOffset or 0) + (acc.byteOffset or 0)
    stride = view.byteStride or n * dt.itemsize
    assert start % dt.itemsize == 0, "accessor not aligned to its component size"
    rows = [np.frombuffer(blob, dt, n, start + i * stride) for i in range(acc.count)] \
        if view.byteStride else [np.frombuffer(blob, dt, n * acc.count, start)]
    out = np.concatenate(rows).reshape(acc.count, n)
    return out[:, 0] if n == 1 else out


def gltf_sample(times: np.ndarray, values: np.ndarray, query: np.ndarray, rotation: bool,
                step: bool = False):
    """LINEAR (or, with ``step``, STEP) sampler evaluated at ``query`` (Q,) seconds, clamped at
    both ends: (Q, C)."""
    k = np.clip(np.searchsorted(times, query, side="right") - 1, 0, len(times) - 1)
    if step:  # each key holds until the next
        return values[k].astype(float)
    k1 = np.minimum(k + 1, len(times) - 1)
    span = np.where(k1 > k, times[k1] - times[k], 1.0)
    t = np.clip(np.where(k1 > k, (query - times[k]) / span, 0.0), 0.0, 1.0)
    a, b = values[k].astype(float), values[k1].astype(float)
    if rotation:
        return quat_slerp(a, b, t)  # any component order: slerp treats all four alike
    return a + t[:, None] * (b - a)


def _trs(t: np.ndarray, q_xyzw: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(Q, 4, 4) column-vector matrices from translations, glTF quaternions and scales."""
    m = np.zeros(q_xyzw.shape[:-1] + (4, 4))
    m[..., :3, :3] = quat_to_matrix(q_xyzw[..., [3, 0, 1, 2]])  # glTF's x, y, z, w order
    m[..., :3, :3] *= s[..., None, :]
    m[..., :3, 3] = t
    m[..., 3, 3] = 1
    return m


def gltf_world_matrices(g, blob: bytes, query: np.ndarray, animation: int = 0) -> np.ndarray:
    """World matrices (Q, nodes, 4, 4) of every node at ``query`` times, by composing each node's
    TRS (animated channels sampled with :func:`gltf_sample`) down the scene graph."""
    nq = len(query)
    nn = len(g.nodes)
    t = np.zeros((nq, nn, 3))
    r = np.zeros((nq, nn, 4))
    r[..., 3] = 1
    s = np.ones((nq, nn, 3))
    for i, node in enumerate(g.nodes):
        assert node.matrix is None, "the writer uses TRS only"
        if node.translation is not None:
            t[:, i] = node.translation
        if node.rotation is not None:
            r[:, i] = node.rotation
        if node.scale is not None:
            s[:, i] = node.scale
    anim = g.animations[animation]
    for ch in anim.channels:
        smp = anim.samplers[ch.sampler]
        times = gltf_accessor(g, blob, smp.input).astype(float)
        vals = gltf_accessor(g, blob, smp.output)
        target = {"translation": t, "rotation": r, "scale": s}[ch.target.path]
        target[:, ch.target.node] = gltf_sample(times, vals, query, ch.target.path == "rotation",
                                                smp.interpolation == "STEP")
    local = _trs(t, r, s)
    world = np.empty_like(local)
    parent = -np.ones(nn, dtype=int)
    for i, node in enumerate(g.nodes):
        for c in node.children or []:
            parent[c] = i
    done = np.zeros(nn, bool)

    def visit(i: int) -> None:
        if done[i]:
            return
        if parent[i] >= 0:
            visit(parent[i])
            world[:, i] = world[:, parent[i]] @ local[:, i]
        else:
            world[:, i] = local[:, i]
        done[i] = True

    for i in range(nn):
        visit(i)
    return world


def gltf_skinned_points(g, blob: bytes, world: np.ndarray, mesh_node: int) -> np.ndarray:
    """Linear blend skinning of a skinned mesh node's POSITION: (Q, V, 3), from the file's
    JOINTS_0, WEIGHTS_0 and inverse bind matrices (spec: sum_k w_k * world_jk * IBM_jk * v)."""
    node = g.nodes[mesh_node]
    skin = g.skins[node.skin]
    prim = g.meshes[node.mesh].primitives[0]
    pos = gltf_accessor(g, blob, prim.attributes.POSITION).astype(float)
    jts = gltf_accessor(g, blob, prim.attributes.JOINTS_0).astype(int)
    wts = gltf_accessor(g, blob, prim.attributes.WEIGHTS_0).astype(float)
    ibm = gltf_accessor(g, blob, skin.inverseBindMatrices).astype(float).reshape(-1, 4, 4)
    ibm = np.transpose(ibm, (0, 2, 1))  # column-major storage
    jm = world[:, skin.joints] @ ibm  # (Q, J, 4, 4)
    ph = np.concatenate([pos, np.ones((len(pos), 1))], -1)
    out = np.zeros((world.shape[0], len(pos), 3))
    for k in range(4):
        mk = jm[:, jts[:, k]]  # (Q, V, 4, 4)
        out += wts[None, :, k, None] * np.einsum("qvab,vb->qva", mk, ph)[..., :3]
    return out


# --- USD read-back through the official UsdSkel API --------------------------------------------

def usd_joint_world_positions(stage, skel_root_path: str, times) -> np.ndarray:
    """World joint positions (Q, J, 3) at the given time codes, via UsdSkel.Cache and
    SkeletonQuery.ComputeJointWorldTransforms (includes the SkelRoot's own transform)."""
    from pxr import Usd, UsdGeom, UsdSkel

    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath(skel_root_path))
    cache.Populate(root, Usd.TraverseInstanceProxies())
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"{skel_root_path}/Skel"))
    query = cache.GetSkelQuery(skel)
    out = []
    xf = UsdGeom.XformCache()
    for tc in times:
        xf.SetTime(Usd.TimeCode(float(tc)))
        m = np.array(query.ComputeJointWorldTransforms(xf), dtype=float)  # row-vector matrices
        out.append(m[:, 3, :3])
    return np.array(out)


def usd_skinned_points(stage, skel_root_path: str, times) -> np.ndarray:
    """Skinned mesh points (Q, V, 3) in world space via UsdSkel's own LBS
    (SkinningQuery.ComputeSkinnedPoints with the skeleton's skinning transforms)."""
    from pxr import Usd, UsdGeom, UsdSkel

    cache = UsdSkel.Cache()
    root = UsdSkel.Root(stage.GetPrimAtPath(skel_root_path))
    cache.Populate(root, Usd.TraverseInstanceProxies())
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(f"{skel_root_path}/Skel"))
    query = cache.GetSkelQuery(skel)
    mesh = stage.GetPrimAtPath(f"{skel_root_path}/Body")
    sq = cache.GetSkinningQuery(mesh)
    points = UsdGeom.Mesh(mesh).GetPointsAttr().Get()
    out = []
    for tc in times:
        t = Usd.TimeCode(float(tc))
        xforms = query.ComputeSkinningTransforms(t)
        pts = type(points)(points)  # a copy: ComputeSkinnedPoints skins in place
        assert sq.ComputeSkinnedPoints(xforms, pts, t)
        skel_to_world = np.array(
            UsdGeom.Xformable(skel.GetPrim()).ComputeLocalToWorldTransform(t), dtype=float)
        p = np.array(pts, dtype=float)
        out.append(p @ skel_to_world[:3, :3] + skel_to_world[3, :3])
    return np.array(out)


def edge_motions() -> list[Motion]:
    """Degenerate but legal takes: one frame; a one-joint skeleton (no bone: a sphere body)."""
    one = synthetic_motion(n_frames=1)
    lone = Motion(Skeleton(names=("root",), parents=np.array([-1]), offsets=np.zeros((1, 3))),
                  fps=30.0, root_translation=np.array([[0.0, 1, 0], [0.1, 1, 0], [0.2, 1, 0]]),
                  rotations=np.tile([1.0, 0, 0, 0], (3, 1, 1)), name="lone")
    return [one, lone]
