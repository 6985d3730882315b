"""Post-processing of sampled clips (section 6 of the paper), NumPy only.

Two optional steps, applied to whole clips ``[V, F, ...]``:

- ``blend``: temporal smoothing of every joint's rotation and of the root path (a Gaussian over
  ``sigma_s`` seconds on sign-aligned quaternions), which removes the frame-to-frame jitter
  that independent per-frame draws leave (the role of the blending of the paper's [27]).
- ``clean_feet``: foot-contact cleanup (the paper's [28]): a foot that is low and slow is in
  contact (thresholds learned from the training takes and stored in the model); during a contact
  the ankle is locked where it landed, on the floor, and the leg is solved by analytic two-bone
  IK, with short blends in and out; outside contacts an ankle below the floor is lifted onto it.

Letters: V variants, F frames, J joints.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import cycle as cy
from . import rotations as rot
from .features import config_to_pose, smooth
from .ik import SOFT_REACH, two_bone_ik
from .kinematics import forward_kinematics
from .skeleton import Skeleton

__all__ = ["Leg", "anchor_root", "blend", "clean_feet", "contact_segments", "finish", "legs_of",
           "solve_legs", "stance_legs", "toe_offset"]


def blend(root_translation: np.ndarray, rotations: np.ndarray, fps: float,
          sigma_s: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed copies of clips: root (V, F, 3) and local rotations (V, F, J, 4).

    Rotations are smoothed as quaternions: signs are aligned along time (``quat_continuous``,
    consecutive frames in one hemisphere), the four components are smoothed with the root
    path's Gaussian, and the result is normalised (the chordal mean of the frames under the
    kernel). Unlike exponential maps, this has no branch to wrap: a map whose angle passes pi
    (a root heading through 180 degrees with some tilt, a twisted forearm) is reset to its
    principal branch by ``expmap_continuous``, and a Gaussian across that reset blended two
    branches into a full turn within a few frames (issue 16: the hip of a 10 s CMU 07 variant
    turned 59.6 degrees in one frame). For a constant-rate turn about a fixed axis the
    symmetric kernel returns the centre frame exactly; for jitter of a few degrees it equals the
    old smoothing to second order. The mean cannot vanish unless the frames under the kernel
    (+-3 sigma, 0.06 s) spread over more than a half turn from the frame itself; there (a
    spin of thousands of degrees per second, nothing to smooth) the frame is kept as it is.
    """
    sig = sigma_s * fps
    if sig <= 0:
        return root_translation.copy(), rotations.copy()
    q = rot.quat_continuous(np.moveaxis(rotations, 1, 0))  # (F, V, J, 4)
    mean = smooth(q, sig)
    ahead = np.sum(mean * q, axis=-1, keepdims=True) > 1e-6
    rots = np.moveaxis(np.where(ahead, rot.quat_normalize(mean), q), 0, 1)
    trans = np.moveaxis(smooth(np.moveaxis(root_translation, 1, 0), sig), 0, 1)
    return trans, rots


@dataclass(frozen=True)
class Leg:
    """The IK chain of one leg: hip, knee and ankle joint indices, the ankle's height above
    the floor when it rests on it (metres), the share of the toe's length that reaches
    forward over the floor when the foot stands (``stance_reach``: 1 for a toe level with the
    ankle) and the toe tip's height above the floor then (``toe_height``, metres; NaN: not
    measured). ``stance_legs`` measures both on the model's mean action."""

    hip: int
    knee: int
    ankle: int
    rest_height: float
    stance_reach: float = 1.0
    toe_height: float = float("nan")


def legs_of(skeleton: Skeleton, feet: tuple[int, ...] | list[int],
            rest_height: np.ndarray) -> list[Leg]:
    """The legs from a model's foot joints: the ankle is a foot joint whose parent is not one."""
    out = []
    for k, f in enumerate(feet):
        p = int(skeleton.parents[f])
        if p in feet or p <= 0 or skeleton.parents[p] <= 0:
            continue
        out.append(Leg(int(skeleton.parents[p]), p, int(f), float(rest_height[k])))
    return out


def stance_legs(model, legs: tuple[Leg, ...] | list[Leg]) -> list[Leg]:
    """``legs`` with their stance measured on the model's mean action (a phase model's, at
    64 phases; else the mean config), over the quarter of it where that ankle is lowest
    (medians): ``stance_reach``, the share of the toe's length reaching forward over the floor
    (``Leg.stance_reach``; a skeleton whose toe joint sits below the ankle reads under 1 with
    the foot flat, HDM05 0.8, so steepness is measured against it), and ``toe_height``, the
    ankle's rest height plus the toe tip's height over the ankle (the rest height itself
    without a toe)."""
    if not legs:
        return []
    spec = model.phase
    if spec is None:
        cfg = model.config_mean[None]
    else:
        top = 2.0 * np.pi if spec.clock.kind == cy.CYCLIC else np.pi
        phase = np.linspace(0.0, top, 64, endpoint=False)
        cfg = spec.cycle.mean(phase, np.exp(spec.clock.log_rate_mean))
        cfg = np.where(model.modelled, cfg, model.config_mean)
    q, h = config_to_pose(cfg, model.n_joints, model.reference)
    root = np.stack([np.zeros_like(h), h, np.zeros_like(h)], axis=-1)
    pos, wr = forward_kinematics(model.skeleton, q, root)
    out = []
    for g in legs:
        off = toe_offset(model.skeleton, g.ankle)
        length = float(np.linalg.norm(off))
        if length < 1e-6:
            out.append(replace(g, stance_reach=1.0, toe_height=g.rest_height))
            continue
        d = rot.quat_apply(wr[:, g.ankle], off)
        reach = np.linalg.norm(d[:, [0, 2]], axis=-1) / length
        low = pos[:, g.ankle, 1] <= np.percentile(pos[:, g.ankle, 1], 25)
        out.append(replace(g, stance_reach=float(np.clip(np.median(reach[low]), 0.05, 1.0)),
                           toe_height=g.rest_height + float(np.median(d[low, 1]))))
    return out


def toe_offset(skeleton: Skeleton, ankle: int) -> np.ndarray:
    """The toe tip's offset (3,) from the ankle in the ankle's frame: its child joint (a toe
    joint) or its end site; zeros when it has neither."""
    kids = skeleton.children(ankle)
    if kids:
        return skeleton.offsets[kids[0]]
    ends = np.nonzero(skeleton.end_site_parents == ankle)[0]
    return skeleton.end_site_offsets[ends[0]] if ends.size else np.zeros(3)


#: a foot's steepness: the share of the toe's length reaching forward over the floor, over the
#: leg's ``stance_reach``. At the first share and above the toe is cleared by pitching the foot
#: up, at the second and below by raising the ankle, blended between. The blend is wide because
#: a walk's push-off steepens the foot from 0.9 to 0.2 in a quarter of a second with its toe
#: in the floor: over a zone a third as wide the shift turned the knee faster than any take
STEEP = (0.9, 0.1)


def _lift_toe(skeleton: Skeleton, legs: list[Leg], target: np.ndarray,
              foot_world: np.ndarray, off: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
    """Ankle targets ``[..., G, 3]`` and world foot rotations ``[..., G, 4]`` of ``legs`` with
    the toe tip at or above the floor (y = 0), for ankles meant to be at ``target``.

    A foot that reaches forward (flat, or nearly) is pitched up about the ankle until its toe
    touches the floor, keeping the toe's ground direction. A steep foot (pointing down, as at
    a push-off) keeps its orientation and the ankle is raised instead, the heel up: pitching it
    up swung the toe forward by up to its length and dropped it back as soon as the ankle rose
    (13-18 cm pops in one frame on HDM05 hops); between ``STEEP``'s two shares the two blend.
    Both are continuous in the pose and nothing moves where the toe is clear. ``off``: the
    legs' toe offsets (G, 3) (``toe_offset``) when the caller has them."""
    if off is None:
        off = np.array([toe_offset(skeleton, g.ankle) for g in legs])  # (G, 3)
    length = np.linalg.norm(off, axis=-1)
    d = rot.quat_apply(foot_world, off)
    low = (target[..., 1] + d[..., 1] < 0.0) & (length > 1e-6)
    if not np.any(low):
        return target, foot_world
    safe = np.where(length > 1e-6, length, 1.0)
    flat = d * np.array([1.0, 0.0, 1.0])
    fn = np.linalg.norm(flat, axis=-1)
    reach = fn / safe / np.array([max(g.stance_reach, 1e-3) for g in legs])
    pitch = np.clip((reach - STEEP[1]) / (STEEP[0] - STEEP[1]), 0.0, 1.0)
    deficit = np.where(low, -(target[..., 1] + d[..., 1]), 0.0)
    target = np.array(target, dtype=float)
    target[..., 1] += (1.0 - pitch) * deficit  # the steep share: the ankle rises
    low &= pitch > 0.0
    if not np.any(low):
        return target, foot_world
    y_new = np.clip(-target[..., 1], -length, length)
    horiz = flat / np.maximum(fn, 1e-9)[..., None]  # reach > STEEP[1]: well defined
    d_new = horiz * np.sqrt(np.maximum(length ** 2 - y_new ** 2, 0.0))[..., None]
    d_new[..., 1] = y_new
    a, b = d / safe[:, None], d_new / safe[:, None]
    q = rot.quat_normalize(np.concatenate(
        [1.0 + np.sum(a * b, axis=-1, keepdims=True), np.cross(a, b)], axis=-1))
    return target, np.where(low[..., None], rot.quat_mul(q, foot_world), foot_world)


def contact_segments(flags: np.ndarray) -> list[tuple[int, int]]:
    """Runs [start, stop) of True in a boolean sequence (F,)."""
    d = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return list(zip(np.nonzero(d == 1)[0].tolist(), np.nonzero(d == -1)[0].tolist(),
                    strict=True))


def anchor_root(skeleton: Skeleton, legs: list[Leg], root_translation: np.ndarray,
                rotations: np.ndarray, fps: float, contact_height: float = 0.05,
                smooth_s: float = 0.03) -> np.ndarray:
    """Root paths (V, F, 3) re-integrated so that a planted foot does not slide.

    The root's ground velocity is sampled by its own predictor and the legs by theirs, so the
    stride and the speed can disagree (a skating foot). While an ankle is within
    ``contact_height`` of its rest height (full weight below half of it), the root's ground
    velocity is taken from that foot: minus the ankle's velocity relative to the root, which
    keeps the ankle still. The result is smoothed over ``smooth_s`` seconds and integrated;
    heights are not changed.

    On the captured CMU walks themselves this gives 80-90 % of the captured root speed: their
    feet slide (17 cm/s during contact) because the Daz conversion put the takes on a generic
    skeleton whose legs are not the subject's; anchored variants walk a little slower than the
    takes and slide less than they do.
    """
    pos, _ = forward_kinematics(skeleton, rotations, root_translation)
    v_root = np.diff(root_translation[..., [0, 2]], axis=-2) * fps  # (V, F-1, 2)
    num = np.zeros_like(v_root)
    den = np.zeros(v_root.shape[:-1])
    for leg in legs:
        rel = pos[..., leg.ankle, :] - pos[..., 0, :]
        v_rel = np.diff(rel[..., [0, 2]], axis=-2) * fps
        y = 0.5 * (pos[..., 1:, leg.ankle, 1] + pos[..., :-1, leg.ankle, 1]) - leg.rest_height
        w = np.clip((contact_height - y) / (0.5 * contact_height), 0.0, 1.0)
        num += w[..., None] * -v_rel
        den += w
    total = np.minimum(den, 1.0)[..., None]
    v_feet = num / np.maximum(den, 1e-9)[..., None]
    v_new = (1.0 - total) * v_root + total * v_feet
    v_new = np.moveaxis(smooth(np.moveaxis(v_new, -2, 0), smooth_s * fps), 0, -2)
    out = root_translation.copy()
    start = root_translation[..., :1, [0, 2]]
    out[..., 1:, 0] = start[..., 0] + np.cumsum(v_new[..., 0], axis=-1) / fps
    out[..., 1:, 2] = start[..., 1] + np.cumsum(v_new[..., 1], axis=-1) / fps
    return out


def clean_feet(skeleton: Skeleton, legs: list[Leg], root_translation: np.ndarray,
               rotations: np.ndarray, fps: float, contact_height: float = 0.05,
               contact_speed: float = 0.35, blend_s: float = 0.05) -> np.ndarray:
    """Local rotations (V, F, J, 4) with planted feet; the root path is left as it is."""
    rots = rotations.copy()
    nb = max(int(round(blend_s * fps)), 1)
    # one FK and one solve for all legs: the legs are disjoint chains, so one leg's IK moves
    # nothing another leg's solve reads
    pos, wr = forward_kinematics(skeleton, rots, root_translation)
    if not legs:
        return rots
    targets = []
    for leg in legs:
        ankle = pos[..., leg.ankle, :]
        speed = np.zeros(ankle.shape[:2])
        speed[:, 1:] = np.linalg.norm(np.diff(ankle[..., [0, 2]], axis=1), axis=-1) * fps
        speed[:, 0] = speed[:, 1] if speed.shape[1] > 1 else 0.0
        contact = (ankle[..., 1] < leg.rest_height + contact_height) & (speed < contact_speed)
        target = ankle.copy()
        weight = np.zeros(ankle.shape[:2])
        f = ankle.shape[1]
        for v in range(ankle.shape[0]):
            for s, e in contact_segments(contact[v]):
                locked = np.array([ankle[v, s, 0], leg.rest_height, ankle[v, s, 2]])
                lo, hi = max(s - nb, 0), min(e + nb, f)
                w = np.ones(hi - lo)
                ramp_in = np.arange(lo, s)
                w[: len(ramp_in)] = (ramp_in - (s - nb) + 1) / (nb + 1)
                ramp_out = np.arange(e, hi)
                w[len(w) - len(ramp_out):] = 1 - (ramp_out - e + 1) / (nb + 1)
                keep = w > weight[v, lo:hi]
                idx = np.arange(lo, hi)[keep]
                target[v, idx] = (1 - w[keep, None]) * ankle[v, idx] + w[keep, None] * locked
                weight[v, idx] = w[keep]
        target[..., 1] = np.maximum(target[..., 1], leg.rest_height)  # never below the floor
        targets.append(target)
    # exact, as the clean-up's locks have always been (the streamed lock eases them in)
    solve_legs(skeleton, legs, pos, wr, rots, np.stack(targets, axis=-2), soft=0.0)
    return rots


def solve_legs(skeleton: Skeleton, legs: list[Leg], pos: np.ndarray, wr: np.ndarray,
               rots: np.ndarray, target: np.ndarray, soft: float = SOFT_REACH) -> None:
    """Put the ankles of ``legs`` (G) on ``target`` [..., G, 3] (near full reach: towards it,
    ``soft``) by two-bone IK, in place in
    the local rotations ``rots`` [..., J, 4] (world positions ``pos`` [..., J, 3] and rotations
    ``wr`` [..., J, 4] of the pose ``rots`` holds, FK'd for at least the legs and their
    parents; the legs must be disjoint chains). A foot keeps its world orientation where its toe
    is clear; else a flat foot is pitched up and a steep one raised until it is
    (``_lift_toe``); legs whose ankle is already on its target and whose toe is clear are left
    bit for bit. A nearly straight knee is first flexed towards the toes (``ik.prebend``); a
    target nearing a leg's full reach is eased in (``ik.soft_reach``; ``soft`` 0: reached)."""
    hips = [g.hip for g in legs]
    knees = [g.knee for g in legs]
    ankles = [g.ankle for g in legs]
    ankle = pos[..., ankles, :]
    off = np.array([toe_offset(skeleton, a) for a in ankles])  # (G, 3)
    target, foot_w = _lift_toe(skeleton, legs, target, wr[..., ankles, :], off)
    moved = np.linalg.norm(target - ankle, axis=-1) > 1e-7
    moved |= np.any(np.abs(foot_w - wr[..., ankles, :]) > 1e-9, axis=-1)
    if not np.any(moved):
        return
    hip_w, knee_w0 = wr[..., hips, :], wr[..., knees, :]
    bend = rot.quat_apply(hip_w, np.array([1.0, 0.0, 0.0]))
    toes = rot.quat_apply(wr[..., ankles, :], off)  # knees bend towards the toes
    a_new, b_new = two_bone_ik(pos[..., hips, :], pos[..., knees, :], ankle, target, hip_w,
                               knee_w0, rots[..., hips, :], rots[..., knees, :], bend, toes,
                               soft)
    parent_w = wr[..., [int(skeleton.parents[h]) for h in hips], :]
    knee_w = rot.quat_mul(rot.quat_mul(parent_w, a_new), b_new)
    c_new = rot.quat_mul(rot.quat_conj(knee_w), foot_w)
    sel = moved[..., None]
    rots[..., hips, :] = np.where(sel, a_new, rots[..., hips, :])
    rots[..., knees, :] = np.where(sel, b_new, rots[..., knees, :])
    rots[..., ankles, :] = np.where(sel, c_new, rots[..., ankles, :])


def finish(model, root_translation: np.ndarray, rotations: np.ndarray, smooth: bool = True,
           feet: bool = True, anchor: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The section-6 post-processing of sampled clips (V, F, ...) as ``Model.sample`` applies
    it: ``blend`` if ``smooth``; ``anchor_root`` if ``anchor``; ``clean_feet`` if ``feet``."""
    trans, rots = root_translation, rotations
    if smooth:
        trans, rots = blend(trans, rots, model.fps)
    if feet and model.feet:
        legs = stance_legs(model, legs_of(model.skeleton, model.feet, model.foot_rest_height))
        if anchor:
            trans = anchor_root(model.skeleton, legs, trans, rots, model.fps,
                                model.contact_height)
        rots = clean_feet(model.skeleton, legs, trans, rots, model.fps, model.contact_height,
                          model.contact_speed)
    return trans, rots
