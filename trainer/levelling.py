"""Preparing takes before anything is learned: foot contacts and floor levelling.

The CMU capture floors tilt (the 07 walks climb about 14 cm over a few metres) and takes may sit
at different heights (``07_12`` is about 97 cm lower). A model trained on raw takes would learn
those as random height changes, so each take is levelled: a plane is fitted to its foot contacts
and the take is rotated and shifted so that plane becomes y = 0.

Letters: F frames, J joints, K foot points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from varimo.runtime import rotations as rot
from varimo.runtime.errors import VarimoError
from varimo.runtime.kinematics import end_site_positions, forward_kinematics
from varimo.runtime.partitions import Partitions
from varimo.runtime.skeleton import Motion, Skeleton


def foot_joints(skeleton: Skeleton, partitions: Partitions) -> list[int]:
    """The foot joints of each leg: its last (deepest) joint, and that joint's parent when the
    last joint is a toe (a bone shorter than a fifth of the leg).

    CMU Daz legs end at the foot (ankle) with an end site at the toe; ASF and 3dsMax legs end at
    the toes, after the ankle.
    """
    out: list[int] = []
    depth = skeleton.depth()
    for leg in ("right_leg", "left_leg"):
        members = partitions.members(leg)
        if not members:
            raise VarimoError(f"the skeleton has no {leg.replace('_', ' ')} partition, so foot "
                              "contacts cannot be found; give an explicit partition mapping")
        leaf = max(members, key=lambda j: (depth[j], j))
        out.append(leaf)
        leg_len = sum(float(np.linalg.norm(skeleton.offsets[j])) for j in members[1:])
        parent = int(skeleton.parents[leaf])
        if parent in members and np.linalg.norm(skeleton.offsets[leaf]) < 0.2 * leg_len:
            out.append(parent)
    return out


def foot_points(motion: Motion, feet: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """World positions (F, K, 3) of the foot joints and the end sites hanging from them, and
    each point's role (K,): points of the left and right foot with the same role (ankle, toe,
    toe tip) share a rest height above the floor.

    ``feet`` lists each leg's foot joints leaf first (as ``foot_joints`` returns them).
    """
    skel = motion.skeleton
    pos, wr = forward_kinematics(skel, motion.rotations, motion.root_translation)
    ends = end_site_positions(skel, wr, pos)
    pts: list[np.ndarray] = []
    roles: list[int] = []
    leaf_rank = 0
    for j in feet:
        is_leaf = not skel.children(j)
        if is_leaf:
            leaf_rank = 0
        pts.append(pos[:, j])
        roles.append(leaf_rank)
        leaf_rank += 1
        for e in np.nonzero(skel.end_site_parents == j)[0]:
            pts.append(ends[:, e])
            roles.append(100)  # an end site: the toe tip
    _, role_ids = np.unique(roles, return_inverse=True)
    return np.stack(pts, axis=1), role_ids


@dataclass(frozen=True)
class ContactThresholds:
    """A foot point is in contact when it is within ``height`` metres of the lowest level its
    take reaches and moves slower than ``speed`` metres per second along the ground."""

    height: float = 0.05
    speed: float = 0.35


def detect_contacts(points: np.ndarray, fps: float,
                    thresholds: ContactThresholds = ContactThresholds(),
                    floor_height: np.ndarray | None = None) -> np.ndarray:
    """Contact flags (F, K) of foot points (F, K, 3).

    ``floor_height`` (F, K) is the floor's height under each point (0 on a levelled take, the
    default); a point is in contact within ``thresholds.height`` of it while slower than
    ``thresholds.speed`` along the ground.
    """
    y = points[..., 1] - (0.0 if floor_height is None else floor_height)
    vel = np.zeros(points.shape[:2])
    if points.shape[0] > 1:
        d = np.linalg.norm(np.diff(points[..., [0, 2]], axis=0), axis=-1) * fps
        vel[1:] = d
        vel[0] = d[0]
    return (y < thresholds.height) & (vel < thresholds.speed)


class NoContacts(VarimoError):
    """Too few foot contacts to fit a floor to (``level_take`` then falls back): ``found``
    (< 3) foot points within 15 cm of their lowest level while slower than ``speed`` m/s."""

    def __init__(self, found: int, speed: float):
        self.found, self.speed = found, speed
        super().__init__(f"only {found} foot-contact points found (a foot point within 15 cm of "
                         f"its lowest level while slower than {speed:.2f} m/s); cannot fit a "
                         "floor")


@dataclass(frozen=True)
class LevelReport:
    """How a take was levelled: the floor plane's tilt (degrees) and the height shift (metres)
    that moved it to y = 0, the contact count and the RMS distance of contacts to the plane;
    ``fallback`` says why and how the floor was placed without contacts (empty when it was
    fitted to them)."""

    name: str
    tilt_deg: float
    shift_m: float
    contacts: int
    rms_m: float
    climb_m: float
    fallback: str = ""

    def line(self) -> str:
        if self.fallback:
            return (f"{self.name}: {self.fallback}; shifted {self.shift_m * 100:+.1f} cm, rms "
                    f"{self.rms_m * 100:.2f} cm over {self.contacts} lowest points")
        return (f"{self.name}: floor tilt {self.tilt_deg:.2f} deg (climbs {self.climb_m * 100:.1f}"
                f" cm over the take), shifted {self.shift_m * 100:+.1f} cm, {self.contacts} contact"
                f" points, rms {self.rms_m * 100:.2f} cm")


def fit_floor(points: np.ndarray, roles: np.ndarray, fps: float,
              thresholds: ContactThresholds = ContactThresholds()
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Fit the floor under foot points (F, K, 3).

    Model: a contact of point k lies at ``y = a x + b z + c + h_r(k)``, a plane plus the rest
    height of the point's role r(k) (an ankle joint sits centimetres above the toe). Left and
    right feet share the role heights: with a height per point the sideways tilt of the floor
    could not be told from a difference between the two feet. Pass 1 takes slow points within
    15 cm of each point's lowest level as contacts; each further pass solves the least-squares
    problem for (a, b, c, h) and re-detects contacts against the plane, so a tilted floor is
    followed along the whole take.

    Returns the contact flags (F, K), the plane's unit normal (3,), the heights h (K,) (with
    c absorbed so that min h = 0) per point and the rms residual (m).
    """
    f, k = points.shape[:2]
    n_roles = int(roles.max()) + 1
    base = np.percentile(points[..., 1], 2, axis=0)
    # A take whose feet never slow down below the threshold (07_12 "brisk walk" keeps them above
    # 1 m/s) still has its slowest moments on the floor: relax to the 15th percentile of speed.
    speed = np.linalg.norm(np.diff(points[..., [0, 2]], axis=0), axis=-1) * fps
    thresholds = ContactThresholds(thresholds.height,
                                   max(thresholds.speed, float(np.percentile(speed, 15))))
    contacts = detect_contacts(points, fps, ContactThresholds(0.15, thresholds.speed),
                               np.broadcast_to(base, (f, k)))
    coef = np.zeros(2)
    h = base.copy()
    rms = 0.0
    last = contacts
    for it in range(3):
        fi, ki = np.nonzero(contacts)
        if len(fi) < 3:
            if it == 0:
                raise NoContacts(len(fi), thresholds.speed)
            # the refined contacts vanished (09_10: feet never slow, a lead of odd frames):
            # keep the previous pass's plane
            contacts = last
            break
        last = contacts
        p = points[fi, ki]
        # Only slopes along directions the contacts span by at least 0.5 m are fitted: a walk
        # in a line cannot tell a sideways tilt from a difference between the two feet, and an
        # in-place take (squat, hop) cannot tell any tilt.
        xz = p[:, [0, 2]] - p[:, [0, 2]].mean(0)
        _, sv, vt = np.linalg.svd(xz, full_matrices=False)
        spread = 4.0 * sv / np.sqrt(len(p))  # about +-2 standard deviations
        dirs = vt[spread > 0.5]
        a = np.zeros((len(fi), len(dirs) + n_roles))
        a[:, :len(dirs)] = xz @ dirs.T
        a[np.arange(len(fi)), len(dirs) + roles[ki]] = 1.0
        sol, *_ = np.linalg.lstsq(a, p[:, 1], rcond=None)
        grad = sol[:len(dirs)] @ dirs if len(dirs) else np.zeros(2)
        sol = np.concatenate([grad, sol[len(dirs):] - grad @ p[:, [0, 2]].mean(0)])
        a = np.c_[p[:, 0], p[:, 2], a[:, len(dirs):]]
        coef = sol[:2]
        # roles never seen in contact keep their lowest level as their rest height
        seen = np.isin(np.arange(n_roles), roles[ki])
        fallback = base - (coef[0] * points[..., 0] + coef[1] * points[..., 2]).mean(0)
        h = np.where(seen[roles], sol[2:][roles], fallback)
        res = p[:, 1] - a @ sol
        rms = float(np.sqrt(np.mean(res ** 2)))
        floor = coef[0] * points[..., 0] + coef[1] * points[..., 2] + h[None, :]
        contacts = detect_contacts(points, fps, thresholds, floor)
    normal = np.array([-coef[0], 1.0, -coef[1]])
    return contacts, normal / np.linalg.norm(normal), h - h.min(), rms


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Quaternion (4,) of the shortest rotation taking unit vector a to unit vector b."""
    q = np.concatenate([[1.0 + float(a @ b)], np.cross(a, b)])
    return rot.quat_normalize(q)


def lowest_floor(points: np.ndarray, roles: np.ndarray, share: float = 5.0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """A level floor under foot points (F, K, 3) that have no contacts: the lowest ``share``
    percent of each point's frames stand in for them, and each role's rest height is the mean
    of its points' lowest heights. Returned as ``fit_floor`` returns a fit (flags of the lowest
    frames (F, K), the normal +y, heights (K,) with min 0, the rms of the lowest points about
    their role's height).

    Not tilted: a tilt needs points known to be on the floor along a path (``fit_floor`` fits
    one only along directions its contacts span by 0.5 m), and the lowest points of a take
    whose feet never rest on it (09_10, a run whose feet lift 1.2 m and are never slower than
    2 m/s within 15 cm of their lowest level) are where the swing is lowest, not where the
    floor is.
    """
    y = points[..., 1]
    low = y <= np.percentile(y, share, axis=0)
    role_h = np.array([y[:, roles == r][low[:, roles == r]].mean()
                       for r in range(int(roles.max()) + 1)])
    h = role_h[roles]
    rms = float(np.sqrt(np.mean((y - h)[low] ** 2)))
    return low, np.array([0.0, 1.0, 0.0]), h - h.min(), rms


def level_take(motion: Motion, feet: list[int],
               thresholds: ContactThresholds = ContactThresholds()) -> tuple[Motion, LevelReport]:
    """Rotate and shift a take so the plane fitted to its foot contacts becomes y = 0; a take
    without contacts is shifted level onto its lowest foot points (``lowest_floor``, said in
    the report's ``fallback``)."""
    pts, roles = foot_points(motion, feet)
    fallback = ""
    try:
        contacts, normal, heights, rms = fit_floor(pts, roles, motion.fps, thresholds)
    except NoContacts as exc:
        contacts, normal, heights, rms = lowest_floor(pts, roles)
        fallback = (f"no floor fitted (only {exc.found} foot-contact points: a foot point "
                    f"within 15 cm of its lowest level while slower than {exc.speed:.2f} m/s), "
                    "so it is level under the lowest 5 % of each foot point's heights")
    q = _rotation_between(normal, np.array([0.0, 1.0, 0.0]))
    rots = motion.rotations.copy()
    rots[:, 0] = rot.quat_mul(q, rots[:, 0])
    trans = rot.quat_apply(q, motion.root_translation)
    new_pts = rot.quat_apply(q, pts)
    # the lowest-resting foot point (a toe) touches y = 0 when in contact
    low = new_pts[..., 1] - heights[None, :]
    shift = -float(np.median(low[contacts]))
    trans[:, 1] += shift
    # how much the floor climbs along the take's own path before levelling
    path = motion.root_translation[:, [0, 2]]
    slope = np.array([-normal[0], -normal[2]]) / normal[1]
    climb = float(abs((path[-1] - path[0]) @ slope))
    tilt = float(np.degrees(np.arccos(np.clip(normal[1], -1.0, 1.0))))
    out = Motion(motion.skeleton, motion.fps, trans, rots, motion.name, motion.source,
                 **({"meta": dict(motion.meta)} if getattr(motion, "meta", None) else {}))
    return out, LevelReport(motion.name, tilt, shift, int(contacts.sum()), rms, climb, fallback)
