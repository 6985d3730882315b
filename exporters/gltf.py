"""glTF 2.0 writer (pygltflib): a skinned, animated capsule character per take, or a crowd.

Conventions chosen (and checked by the tests with the Khronos validator and a read-back):

- glTF is metres and +y up by definition, which is what a Motion holds: nothing is converted.
- Scene: per agent an ``Agent_###`` node (translation = its place in the crowd, zero for one take)
  whose child is the root joint node; joint nodes carry the bind pose as their static TRS (local
  translation = the rest offset, root at the origin, identity rotations). The skinned mesh node
  sits at the scene root without a transform, as the spec asks; it shares the capsule mesh of its
  skeleton with every agent on that skeleton, and the inverse bind matrices (column-major
  inverses of the bind pose world matrices) are shared the same way.
- Mesh: POSITION, NORMAL, JOINTS_0 (the single joint of each vertex) and WEIGHTS_0 ``(1, 0, 0, 0)``;
  triangles, counter-clockwise outside; one light grey material.
- Animation: ONE animation holding the channels of every agent so that a crowd plays together.
  Per agent: a LINEAR rotation sampler for every joint (x, y, z, w, normalised, sign-continuous
  along time) and a LINEAR translation sampler for the root joint; input times ``f / fps``
  (strictly increasing, with min and max). A crowd of takes of different lengths simply ends each
  agent's channels at its last frame. Agents that exist only part of the time
  (``first_frames``) start their channels at their first frame and get a STEP scale sampler on
  their ``Agent_###`` node: scale 0 (the skinned body collapses to a point) outside their frames.
- ``.glb`` puts the binary buffer in the BIN chunk; ``.gltf`` embeds it as a base64 data URI so
  that one output is one file.
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from varimo.runtime.atomic import replacing
from varimo.runtime.rotations import quat_continuous, quat_normalize
from varimo.runtime.skeleton import Motion

from .mesh import agent_translations, capsule_body
from .motions import as_motion_list, lifetimes, skeleton_groups

GLTF_SUFFIXES = (".glb", ".gltf")
_FLOAT, _UBYTE, _USHORT, _UINT = 5126, 5121, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_NCOMP = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _gltf():
    try:
        import pygltflib
    except ImportError as exc:  # the CLI turns this into an install hint
        raise ImportError("writing glTF needs pygltflib (pip install pygltflib)") from exc
    return pygltflib


class _Buffer:
    """Accumulates one binary buffer: one 4-byte aligned bufferView per accessor."""

    def __init__(self, g) -> None:
        self.g = g
        self.blob = bytearray()
        self.views: list = []
        self.accessors: list = []

    def add(self, data: np.ndarray, component: int, kind: str, target: int | None = None,
            minmax: bool = False) -> int:
        lib = _gltf()
        dtype = {_FLOAT: np.float32, _UBYTE: np.uint8, _USHORT: np.uint16, _UINT: np.uint32}
        arr = np.ascontiguousarray(data, dtype=dtype[component])
        ncomp = _NCOMP[kind]
        count = arr.size // ncomp
        pad = (-len(self.blob)) % 4
        self.blob.extend(b"\0" * pad)
        raw = arr.tobytes()
        self.views.append(lib.BufferView(buffer=0, byteOffset=len(self.blob),
                                         byteLength=len(raw), target=target))
        self.blob.extend(raw)
        acc = lib.Accessor(bufferView=len(self.views) - 1, byteOffset=0, componentType=component,
                           count=count, type=kind)
        if minmax:
            flat = arr.reshape(count, ncomp)
            cast = float if component == _FLOAT else int
            acc.min = [cast(v) for v in flat.min(axis=0)]
            acc.max = [cast(v) for v in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _column_major(m: np.ndarray) -> np.ndarray:
    """(N, 4, 4) column-vector matrices to (N, 16) glTF column-major order."""
    return np.transpose(m, (0, 2, 1)).reshape(-1, 16)


def _add_mesh(g, buf: _Buffer, motion: Motion, radius: float | None, material: int) -> tuple:
    """The capsule mesh of ``motion.skeleton`` and its inverse bind matrices: (mesh, ibm)."""
    lib = _gltf()
    skel = motion.skeleton
    body = capsule_body(skel, radius)
    n = body.n_vertices
    joints = np.zeros((n, 4), dtype=np.int64)
    joints[:, 0] = body.joint
    weights = np.zeros((n, 4))
    weights[:, 0] = 1.0  # rigid binding: normalised trivially
    attrs = lib.Attributes(
        POSITION=buf.add(body.vertices, _FLOAT, "VEC3", _ARRAY_BUFFER, minmax=True),
        NORMAL=buf.add(body.normals, _FLOAT, "VEC3", _ARRAY_BUFFER),
        JOINTS_0=buf.add(joints, _UBYTE if skel.n_joints <= 256 else _USHORT, "VEC4",
                         _ARRAY_BUFFER),
        WEIGHTS_0=buf.add(weights, _FLOAT, "VEC4", _ARRAY_BUFFER),
    )
    index_type = _USHORT if n <= 65535 else _UINT
    indices = buf.add(body.faces.reshape(-1), index_type, "SCALAR", _ELEMENT_ARRAY_BUFFER)
    g.meshes.append(lib.Mesh(name=f"{motion.name or 'character'}_body", primitives=[
        lib.Primitive(attributes=attrs, indices=indices, material=material, mode=4)]))
    # bind pose world matrices: identity rotations, translation = rest position (root at origin)
    inv = np.tile(np.eye(4), (skel.n_joints, 1, 1))
    inv[:, :3, 3] = -skel.rest_positions()
    ibm = buf.add(_column_major(inv), _FLOAT, "MAT4")
    return len(g.meshes) - 1, ibm


def _add_agent(g, buf: _Buffer, motion: Motion, name: str, place: np.ndarray, mesh: int,
               ibm: int, anim, start: int = 0) -> tuple[int, int]:
    """Joint nodes, skin, skinned mesh node and animation channels of one agent (its frame f
    at time (start + f) / fps); its node and its body node."""
    lib = _gltf()
    skel = motion.skeleton
    first = len(g.nodes)
    for j in range(skel.n_joints):
        t = [0.0, 0.0, 0.0] if j == 0 else [float(v) for v in skel.offsets[j]]
        g.nodes.append(lib.Node(name=skel.names[j], translation=t, children=[]))
    for j in range(1, skel.n_joints):
        g.nodes[first + int(skel.parents[j])].children.append(first + j)
    for j in range(skel.n_joints):
        if not g.nodes[first + j].children:
            g.nodes[first + j].children = None
    agent = len(g.nodes)
    g.nodes.append(lib.Node(name=name, translation=[float(v) for v in place], children=[first]))
    g.skins.append(lib.Skin(name=f"{name}_skin", inverseBindMatrices=ibm, skeleton=first,
                            joints=list(range(first, first + skel.n_joints))))
    body = len(g.nodes)
    g.nodes.append(lib.Node(name=f"{name}_body", mesh=mesh, skin=len(g.skins) - 1))

    times = (start + np.arange(motion.n_frames, dtype=np.float64)) / motion.fps
    t_acc = buf.add(times, _FLOAT, "SCALAR", minmax=True)
    q = quat_continuous(quat_normalize(motion.rotations))  # (F, J, 4) w, x, y, z
    q_xyzw = np.concatenate([q[..., 1:], q[..., :1]], axis=-1)
    samplers, channels = anim.samplers, anim.channels
    out = buf.add(motion.root_translation, _FLOAT, "VEC3")
    samplers.append(lib.AnimationSampler(input=t_acc, output=out, interpolation="LINEAR"))
    channels.append(lib.AnimationChannel(
        sampler=len(samplers) - 1,
        target=lib.AnimationChannelTarget(node=first, path="translation")))
    for j in range(skel.n_joints):
        out = buf.add(q_xyzw[:, j], _FLOAT, "VEC4")
        samplers.append(lib.AnimationSampler(input=t_acc, output=out, interpolation="LINEAR"))
        channels.append(lib.AnimationChannel(
            sampler=len(samplers) - 1,
            target=lib.AnimationChannelTarget(node=first + j, path="rotation")))
    return agent, body


def _add_lifetime(buf: _Buffer, anim, node: int, start: int, stop: int, fps: float,
                  end: int) -> None:
    """A STEP scale channel on ``node``: 0 before frame ``start`` and from ``stop`` on (when
    the animation lasts that long), 1 in between (keys half a frame before those frames).
    STEP holds each key until the next and a sampler holds its first key before it, so at
    most three keys say it all."""
    lib = _gltf()
    keys = [(0, 0.0), (start, 1.0)] if start > 0 else [(0, 1.0)]
    if stop < end:
        keys.append((stop, 0.0))
    # each key half a frame early: a player sampling at frame times then sees the change at
    # its frame whichever way float32 rounds the key's time
    times = np.array([max(k - 0.5, 0.0) for k, _ in keys]) / fps
    scale = np.repeat(np.array([[s] for _, s in keys]), 3, axis=1)
    anim.samplers.append(lib.AnimationSampler(
        input=buf.add(times, _FLOAT, "SCALAR", minmax=True),
        output=buf.add(scale, _FLOAT, "VEC3"), interpolation="STEP"))
    anim.channels.append(lib.AnimationChannel(
        sampler=len(anim.samplers) - 1,
        target=lib.AnimationChannelTarget(node=node, path="scale")))


def write_gltf(
    motion_or_motions: Motion | Sequence[Motion],
    path: str | Path,
    offsets: np.ndarray | None = None,
    radius: float | None = None,
    first_frames: Sequence[int] | np.ndarray | None = None,
) -> Path:
    """Write one take (or a crowd of N takes) as glTF 2.0 with a skinned capsule character each.

    Args:
        motion_or_motions: one Motion or N Motions (a crowd; frame rates may differ).
        path: ``.glb`` (binary) or ``.gltf`` (JSON with the buffer embedded as a data URI).
        offsets: (N, 3) where each agent's first-frame root lands on the ground plane, metres
            (see :func:`varimo.exporters.mesh.agent_translations`); default a grid for a crowd
            and the take's own place for a single Motion.
        radius: capsule radius in metres, or None for the bone-length rule.
        first_frames: (N,) frame at which each agent of a crowd appears: its channels start
            there (time first / fps) and its node is scaled to 0 before it and after its last
            frame. Default: every agent from time 0 and always shown. Needs one frame rate.

    Returns:
        the path written.
    """
    lib = _gltf()
    motions = as_motion_list(motion_or_motions)
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in GLTF_SUFFIXES:
        raise ValueError(f"glTF output must end in one of {GLTF_SUFFIXES}; got {path.name!r}")
    single = isinstance(motion_or_motions, Motion)
    first = lifetimes(motions, first_frames)
    if first_frames is not None and (single or len({m.fps for m in motions}) > 1):
        raise ValueError("first_frames needs a crowd (a sequence of Motions) on one frame rate")
    end = int(max(f + m.n_frames for f, m in zip(first, motions, strict=True)))
    if single and offsets is None:
        place = np.zeros((1, 3))
    else:
        place = agent_translations(motions, offsets)
    g = lib.GLTF2(asset=lib.Asset(version="2.0", generator="varimo"), scene=0,
                  scenes=[], nodes=[], meshes=[], skins=[], animations=[], materials=[])
    g.materials.append(lib.Material(
        name="capsule", doubleSided=False,
        pbrMetallicRoughness=lib.PbrMetallicRoughness(
            baseColorFactor=[0.72, 0.74, 0.78, 1.0], metallicFactor=0.0, roughnessFactor=0.8)))
    buf = _Buffer(g)
    anim = lib.Animation(name=motions[0].name if single and motions[0].name else "crowd"
                         if not single else "take", samplers=[], channels=[])
    groups = skeleton_groups(motions)
    shared: dict[int, tuple[int, int]] = {}
    roots: list[int] = []
    width = max(3, len(str(len(motions) - 1)))
    for i, m in enumerate(motions):
        if groups[i] not in shared:
            shared[groups[i]] = _add_mesh(g, buf, motions[groups[i]], radius, 0)
        mesh, ibm = shared[groups[i]]
        agent, body = _add_agent(g, buf, m, f"Agent_{i:0{width}d}", place[i], mesh, ibm, anim,
                                 int(first[i]))
        if first_frames is not None:
            _add_lifetime(buf, anim, agent, int(first[i]), int(first[i]) + m.n_frames, m.fps,
                          end)
        if m.name:
            g.nodes[agent].extras = {"take": m.name}
        roots.extend([agent, body])
    g.animations.append(anim)
    skel0 = motions[0].skeleton
    g.scenes.append(lib.Scene(name="varimo", nodes=roots, extras={
        "sourceUnit": skel0.source_unit, "sourceMetersPerUnit": float(skel0.meters_per_unit),
        "sourceUpAxis": skel0.up_axis}))
    g.bufferViews = buf.views
    g.accessors = buf.accessors
    blob = bytes(buf.blob) + b"\0" * ((-len(buf.blob)) % 4)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".glb":
        g.buffers = [lib.Buffer(byteLength=len(blob))]
        g.set_binary_blob(blob)
        with replacing(path) as tmp:  # complete or absent (atomic.py)
            g.save_binary(str(tmp))
    else:
        uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode("ascii")
        g.buffers = [lib.Buffer(byteLength=len(blob), uri=uri)]
        with replacing(path) as tmp:
            g.save_json(str(tmp))
    return path
