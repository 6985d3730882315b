"""USD writer (usd-core): a skinned, animated capsule character per take, or a crowd of them.

Conventions chosen (and checked by the tests):

- Units: metres, +y up (``metersPerUnit = 1``, ``upAxis = "Y"``), whatever the source used: a
  Motion is already in metres/y-up, so nothing is converted back. The source unit is kept in the
  root layer's ``customLayerData`` (``varimo:sourceUnit``, ``varimo:sourceMetersPerUnit``).
- Time: frame ``f`` is time code ``f``; ``timeCodesPerSecond = framesPerSecond = fps``,
  ``startTimeCode = 0``, ``endTimeCode = F - 1`` (the longest take in a crowd).
- Bind pose: identity local rotations with the root joint at the skeleton's origin, the pose of
  :func:`varimo.exporters.mesh.capsule_body`. ``restTransforms`` are joint-local (root: identity),
  ``bindTransforms`` skeleton-space. Joint paths are parent-first (``hip/abdomen/chest``), made of
  valid identifiers; the original names are kept in the Skeleton's ``jointNames``.
- Animation: a ``SkelAnimation`` whose ``translations`` (float3), ``rotations`` (quatf, continuous
  hemisphere) and ``scales`` (half3, all ones) are authored at every frame; the root joint's
  translation is the Motion's root translation, every other joint's is its rest offset.
- File format follows the extension: ``.usda`` text, ``.usdc`` binary crate, ``.usd`` binary crate
  (USD's own default for ``.usd``).

Stage layout, one take::

    /Character            SkelRoot (defaultPrim)
        Skel              Skeleton, SkelBindingAPI (skel:animationSource -> /Character/Anim)
        Body              Mesh, SkelBindingAPI (skel:skeleton, jointIndices, jointWeights)
        Anim              SkelAnimation

A crowd of N takes: one prototype ``over /_Character`` (Skel + Body, shared by all agents; one
per distinct skeleton, ``/_Character_0``, ``/_Character_1`` ...; an ``over`` so that it is never
drawn or imported by itself) and ``/Crowd/Agent_000 ...``: SkelRoots that reference the
prototype, are translated to their place (``xformOp:translate``) and each hold their own
``Anim`` to which their ``Skel`` is bound. References are used rather than instancing because
every agent needs its own animation binding, which instance proxies cannot override. Agents
that exist only part of the time (``first_frames``) are animated from their first time code on
and have an animated ``visibility`` on their SkelRoot: ``invisible`` outside their frames.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from varimo.runtime.atomic import replacing
from varimo.runtime.rotations import quat_continuous, quat_normalize
from varimo.runtime.skeleton import Motion, Skeleton

from .mesh import Body, agent_translations, capsule_body
from .motions import as_motion_list, lifetimes, skeleton_groups

USD_SUFFIXES = (".usd", ".usda", ".usdc")


def _pxr():
    try:
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt
    except ImportError as exc:  # the CLI turns this into an install hint
        raise ImportError("writing USD needs usd-core (pip install usd-core)") from exc
    return Gf, Sdf, Tf, Usd, UsdGeom, UsdSkel, Vt


def joint_paths(skeleton: Skeleton) -> list[str]:
    """Parent-first joint paths (J,) of valid USD identifiers, unique among siblings."""
    _, _, tf, _, _, _, _ = _pxr()
    paths: list[str] = []
    used: dict[str, set[str]] = {}
    for j, name in enumerate(skeleton.names):
        p = int(skeleton.parents[j])
        prefix = paths[p] + "/" if p >= 0 else ""
        base = tf.MakeValidIdentifier(name) or f"joint{j}"
        taken = used.setdefault(prefix, set())
        ident, k = base, 2
        while ident in taken:
            ident, k = f"{base}_{k}", k + 1
        taken.add(ident)
        paths.append(prefix + ident)
    return paths


def _translation_matrices(t: np.ndarray):
    gf = _pxr()[0]
    vt = _pxr()[6]
    return vt.Matrix4dArray([gf.Matrix4d(1.0).SetTranslate(gf.Vec3d(*map(float, v))) for v in t])


def _author_character(stage, path: str, skeleton: Skeleton, body: Body) -> None:
    """SkelRoot at ``path`` with its Skeleton ``Skel`` and skinned Mesh ``Body`` (bind pose)."""
    gf, sdf, _, _, usd_geom, usd_skel, vt = _pxr()
    root = usd_skel.Root.Define(stage, path)
    skel = usd_skel.Skeleton.Define(stage, f"{path}/Skel")
    skel.CreateJointsAttr(vt.TokenArray(joint_paths(skeleton)))
    skel.CreateJointNamesAttr(vt.TokenArray(list(skeleton.names)))
    rest_local = np.array(skeleton.offsets, dtype=float)
    rest_local[0] = 0.0  # bind pose: root at the skeleton's origin
    skel.CreateRestTransformsAttr(_translation_matrices(rest_local))
    skel.CreateBindTransformsAttr(_translation_matrices(skeleton.rest_positions()))
    usd_skel.BindingAPI.Apply(skel.GetPrim())

    mesh = usd_geom.Mesh.Define(stage, f"{path}/Body")
    pts = body.vertices.astype(np.float32)
    mesh.CreatePointsAttr(vt.Vec3fArray.FromNumpy(pts))
    mesh.CreateNormalsAttr(vt.Vec3fArray.FromNumpy(body.normals.astype(np.float32)))
    mesh.SetNormalsInterpolation(usd_geom.Tokens.vertex)
    mesh.CreateFaceVertexCountsAttr(vt.IntArray.FromNumpy(np.full(len(body.faces), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(vt.IntArray.FromNumpy(body.faces.reshape(-1).astype(np.int32)))
    mesh.CreateSubdivisionSchemeAttr(usd_geom.Tokens.none)
    mesh.CreateOrientationAttr(usd_geom.Tokens.rightHanded)
    mesh.CreateDisplayColorAttr(vt.Vec3fArray([gf.Vec3f(0.72, 0.74, 0.78)]))
    binding = usd_skel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([sdf.Path(f"{path}/Skel")])
    binding.CreateJointIndicesPrimvar(False, 1).Set(vt.IntArray.FromNumpy(
        body.joint.astype(np.int32)))
    binding.CreateJointWeightsPrimvar(False, 1).Set(vt.FloatArray.FromNumpy(
        np.ones(body.n_vertices, np.float32)))  # rigid: one joint per vertex, weight 1
    binding.CreateGeomBindTransformAttr(gf.Matrix4d(1.0))
    # extent of the bind pose; a moving character's true extent is the skinned one, which USD
    # derives from the skeleton (UsdSkel computes extentsHint from joint transforms) when asked
    mesh.CreateExtentAttr(vt.Vec3fArray([gf.Vec3f(*map(float, pts.min(0))),
                                         gf.Vec3f(*map(float, pts.max(0)))]))
    return root


def _author_animation(stage, path: str, motion: Motion, skeleton_path: str,
                      first: int = 0) -> None:
    """SkelAnimation at ``path`` sampled at every frame (frame f at time code first + f),
    bound to the Skeleton at skeleton_path."""
    _, sdf, _, usd, _, usd_skel, vt = _pxr()
    skel = motion.skeleton
    anim = usd_skel.Animation.Define(stage, path)
    anim.CreateJointsAttr(vt.TokenArray(joint_paths(skel)))
    t_attr = anim.CreateTranslationsAttr()
    r_attr = anim.CreateRotationsAttr()
    s_attr = anim.CreateScalesAttr()
    q = quat_continuous(quat_normalize(motion.rotations))  # (F, J, 4) w, x, y, z
    q_xyzw = np.ascontiguousarray(np.concatenate([q[..., 1:], q[..., :1]], -1), np.float32)
    trans = np.broadcast_to(skel.offsets, (motion.n_frames, skel.n_joints, 3)).copy()
    trans[:, 0] = motion.root_translation
    trans = trans.astype(np.float32)
    ones = vt.Vec3hArray.FromNumpy(np.ones((skel.n_joints, 3), np.float16))
    for f in range(motion.n_frames):
        tc = usd.TimeCode(float(first + f))
        t_attr.Set(vt.Vec3fArray.FromNumpy(trans[f]), tc)
        r_attr.Set(vt.QuatfArray.FromNumpy(q_xyzw[f]), tc)
        s_attr.Set(ones, tc)
    binding = usd_skel.BindingAPI.Apply(stage.GetPrimAtPath(skeleton_path))
    binding.CreateAnimationSourceRel().SetTargets([sdf.Path(path)])


def write_usd(
    motion_or_motions: Motion | Sequence[Motion],
    path: str | Path,
    offsets: np.ndarray | None = None,
    radius: float | None = None,
    crowd: bool | None = None,
    first_frames: Sequence[int] | np.ndarray | None = None,
) -> Path:
    """Write one take (or a crowd of takes) as a USD stage with a skinned capsule character.

    Args:
        motion_or_motions: one Motion, or N Motions sharing one fps (a crowd).
        path: the output, ``.usd``/``.usdc`` (binary) or ``.usda`` (text).
        offsets: (N, 3) where each agent's first-frame root lands on the ground plane, metres
            (see :func:`varimo.exporters.mesh.agent_translations`); default a grid. Crowds only.
        radius: capsule radius in metres, or None for the bone-length rule.
        crowd: force the crowd layout even for one Motion (default: crowd when given a sequence).
        first_frames: (N,) frame (time code) at which each agent of a crowd appears: its motion
            plays from there and the agent is invisible (animated ``visibility``) before it and
            after its last frame. Default: every agent from frame 0 and always visible.

    Returns:
        the path written.
    """
    _, sdf, _, usd, usd_geom, _, _ = _pxr()
    motions = as_motion_list(motion_or_motions)
    path = Path(path)
    if path.suffix.lower() not in USD_SUFFIXES:
        raise ValueError(f"USD output must end in one of {USD_SUFFIXES}; got {path.name!r}")
    fps = {m.fps for m in motions}
    if len(fps) > 1:
        raise ValueError(f"a USD stage has one frame rate; these takes have {sorted(fps)} fps "
                         "(resample them first)")
    is_crowd = (not isinstance(motion_or_motions, Motion)) if crowd is None else bool(crowd)
    if not is_crowd and len(motions) > 1:
        raise ValueError("several motions need crowd=True (or write them one by one)")
    first = lifetimes(motions, first_frames)
    if first_frames is not None and not is_crowd:
        raise ValueError("first_frames needs the crowd layout (crowd=True)")
    path.parent.mkdir(parents=True, exist_ok=True)
    # built in memory, then exported: CreateNew refuses a path whose layer is open in this process
    stage = _new_stage(usd, usd_geom, motions, first)
    if not is_crowd:
        m = motions[0]
        root = _author_character(stage, "/Character", m.skeleton,
                                 capsule_body(m.skeleton, radius))
        _author_animation(stage, "/Character/Anim", m, "/Character/Skel")
        stage.SetDefaultPrim(root.GetPrim())
    else:
        _author_crowd(stage, motions, offsets, radius, first if first_frames is not None
                      else None)
    with replacing(path) as tmp:  # complete or absent (atomic.py)
        if not stage.GetRootLayer().Export(str(tmp)):
            raise OSError(f"USD could not write {path}")
    opened = sdf.Layer.Find(str(path))
    if opened:  # a stage already open on this file in this process would keep the old content
        opened.Reload(force=True)
    return path


def _new_stage(usd, usd_geom, motions: list[Motion], first: np.ndarray):
    """An in-memory stage, y up, metres, timed at the motions' frame rate, with the source
    skeleton's unit and up axis recorded in the layer's custom data."""
    stage = usd.Stage.CreateInMemory()
    usd_geom.SetStageUpAxis(stage, usd_geom.Tokens.y)
    usd_geom.SetStageMetersPerUnit(stage, 1.0)
    rate = float(motions[0].fps)
    stage.SetTimeCodesPerSecond(rate)
    stage.SetFramesPerSecond(rate)
    stage.SetStartTimeCode(0.0)
    last = max(f + m.n_frames for f, m in zip(first, motions, strict=True))
    stage.SetEndTimeCode(float(last - 1))
    skel0 = motions[0].skeleton
    stage.GetRootLayer().customLayerData = {
        "varimo:sourceUnit": skel0.source_unit,
        "varimo:sourceMetersPerUnit": float(skel0.meters_per_unit),
        "varimo:sourceUpAxis": skel0.up_axis,
    }
    return stage


def _author_crowd(stage, motions: list[Motion], offsets: np.ndarray | None,
                  radius: float | None, first: np.ndarray | None) -> None:
    """One character per distinct skeleton, and ``/Crowd/Agent_i`` SkelRoots referencing it,
    each placed and animated by its motion (from time code ``first[i]``, visible only while
    it plays, when ``first`` is given)."""
    gf, sdf, _, _, usd_geom, _, _ = _pxr()
    groups = skeleton_groups(motions)
    protos: dict[int, str] = {}
    for k in sorted(set(groups)):
        proto = f"/_Character_{len(protos)}" if len(set(groups)) > 1 else "/_Character"
        _author_character(stage, proto, motions[k].skeleton,
                          capsule_body(motions[k].skeleton, radius))
        # an `over`, not a `def` or `class`: it composes into every agent by reference but
        # is never traversed itself, so importers do not build an extra idle character
        # (Blender's USD importer does import `class` prims)
        stage.GetPrimAtPath(proto).SetSpecifier(sdf.SpecifierOver)
        protos[k] = proto
    crowd_prim = usd_geom.Xform.Define(stage, "/Crowd")
    stage.SetDefaultPrim(crowd_prim.GetPrim())
    place = agent_translations(motions, offsets)
    width = max(3, len(str(len(motions) - 1)))
    for i, m in enumerate(motions):
        agent = f"/Crowd/Agent_{i:0{width}d}"
        prim = stage.DefinePrim(agent, "SkelRoot")
        prim.GetReferences().AddInternalReference(sdf.Path(protos[groups[i]]))
        usd_geom.Xformable(prim).AddTranslateOp().Set(gf.Vec3d(*map(float, place[i])))
        if m.name:
            prim.SetCustomDataByKey("varimo:take", m.name)
        start = 0 if first is None else int(first[i])
        _author_animation(stage, f"{agent}/Anim", m, f"{agent}/Skel", start)
        if first is not None:
            _author_visibility(usd_geom.Imageable(prim), start, start + m.n_frames,
                               stage.GetEndTimeCode())


def _author_visibility(imageable, start: int, stop: int, end: float) -> None:
    """Animated visibility: invisible before time code ``start`` and from ``stop`` on (if the
    stage lasts that long), inherited (shown) in between. Token attributes hold each sample
    until the next, so three samples say it all."""
    attr = imageable.CreateVisibilityAttr()
    attr.Set("invisible" if start > 0 else "inherited", 0.0)
    if start > 0:
        attr.Set("inherited", float(start))
    if stop <= end:
        attr.Set("invisible", float(stop))
