"""Forward kinematics sanity on real takes: rigid bones, feet on a floor plane during the CMU 07
walks (and a measurement of how much that floor tilts), and the Daz BVH against the AMC of the
same take.

The floor is only MEASURED here (no levelling): the fitted plane's tilt along the walking
direction is printed for every 07 walk (``pytest -s`` shows the table).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime import rotations as rot
from varimo.runtime.kinematics import bone_lengths, end_site_positions, forward_kinematics
from varimo.runtime.skeleton import Motion
from varimo.trainer.takes import load_take

WALKS = [f"07_{i:02d}" for i in range(1, 12)]  # 07_12 is below: its feet never come to rest
CONTACT_SPEED = 0.3  # m/s: an ankle slower than this is planted (swing is 2-5 m/s)
CONTACT_BAND = 0.03  # m: a slow ankle further than this from the plane is not "low"


def _walk(take: str) -> Motion:
    return load_take(mocap_path("cmu-daz-bvh", "07", f"{take}.bvh"))


@pytest.mark.parametrize("parts,unit", [(("cmu-daz-bvh", "07", "07_01.bvh"), "cm"),
                                        (("cmu-3dsmax-bvh", "131_03.bvh"), "inch/0.45"),
                                        (("cmu-asfamc", "07_01.amc"), "cm"),
                                        (("hdm05", "squat1Reps"), "cm")])
def test_bone_lengths_constant_over_time(parts, unit):
    p = mocap_path(*parts)
    if p.is_dir():
        p = sorted(p.glob("*.amc"))[0]
    m = load_take(p, unit=unit, drop_tpose=False)
    skel = m.skeleton
    pos, wr = forward_kinematics(skel, m.rotations, m.root_translation)
    h = skel.height()
    lengths = bone_lengths(pos, skel.parents)  # (F, J-1)
    rest = np.linalg.norm(skel.offsets[1:], axis=-1)
    # FK composes unit quaternions: lengths hold to rounding (1e-15 of a metre), so 1e-6 of the
    # height is a loose bound that still catches any scaling, shear or unnormalised rotation
    assert np.abs(lengths - rest).max() / h < 1e-6
    ends = end_site_positions(skel, wr, pos)
    end_len = np.linalg.norm(ends - pos[:, skel.end_site_parents], axis=-1)
    assert np.abs(end_len - np.linalg.norm(skel.end_site_offsets, axis=-1)).max() / h < 1e-6
    assert 1.3 < h < 2.0  # a human in metres: the unit is right


def _contacts(m: Motion, feet: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Ankle positions (F, 2, 3) and the mask (F, 2) of slow frames."""
    pos = m.positions()[:, feet]
    speed = np.linalg.norm(np.gradient(pos, axis=0), axis=-1) * m.fps
    return pos, speed < CONTACT_SPEED


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """Least-squares plane ``y = gx x + gz z + c`` through points (N, 3): (gx, gz), c, residuals."""
    a = np.stack([points[:, 0], points[:, 2], np.ones(len(points))], axis=-1)
    coef, *_ = np.linalg.lstsq(a, points[:, 1], rcond=None)
    return coef[:2], float(coef[2]), points[:, 1] - a @ coef


def _floor(m: Motion) -> dict[str, float | np.ndarray]:
    skel = m.skeleton
    pos, slow = _contacts(m, [skel.index("lFoot"), skel.index("rFoot")])
    pts = pos[slow]
    keep = np.ones(len(pts), dtype=bool)
    for _ in range(3):  # slow AND low: drop slow points far from the current plane, refit
        g, c, _ = fit_plane(pts[keep])
        res = pts[:, 1] - (pts[:, [0, 2]] @ g + c)
        keep = np.abs(res) < CONTACT_BAND
    g, c, res = fit_plane(pts[keep])
    heights = pos[..., 1] - (pos[..., [0, 2]] @ g + c)  # (F, 2) ankle height above the plane
    xz = pts[keep][:, [0, 2]]
    u = np.linalg.svd(xz - xz.mean(0), full_matrices=False)[2][0]  # walking direction
    u = u if u @ (pos[-1, 0, [0, 2]] - pos[0, 0, [0, 2]]) > 0 else -u
    along = (xz - xz.mean(0)) @ u
    return {"n": int(keep.sum()), "rms": float(np.sqrt(np.mean(res ** 2))),
            "lowest": heights.min(axis=1), "forward_deg": float(np.degrees(np.arctan(g @ u))),
            "side_deg": float(np.degrees(np.arctan(g @ np.array([-u[1], u[0]])))),
            "rise": float(np.tan(np.arctan(g @ u)) * np.ptp(along)), "span": float(np.ptp(along))}


@pytest.mark.parametrize("take", WALKS)
def test_walk_feet_stay_on_a_fitted_floor_plane(take):
    f = _floor(_walk(take))
    print(f"{take}: {f['n']} contacts, rms {100 * f['rms']:.2f} cm, lowest ankle "
          f"{100 * f['lowest'].min():+.1f}..{100 * f['lowest'].max():+.1f} cm; floor tilt "
          f"{f['forward_deg']:.2f} deg along the walk (rises {100 * f['rise']:.1f} cm over "
          f"{f['span']:.2f} m), {f['side_deg']:+.1f} deg sideways (ill-determined)")
    assert f["n"] >= 50
    assert f["rms"] < 0.015  # measured 0.4-0.9 cm: planted ankles do sit on one plane
    # one foot is always planted while walking: the lower ankle stays within a few cm of the
    # plane on every frame (measured -2.1..+2.9 cm)
    assert np.abs(f["lowest"]).max() < 0.04
    # the capture floor is not level (README): it rises ~1.1 degrees along every 07 walk
    assert 0.5 < f["forward_deg"] < 2.0


def test_walk_floor_is_not_level_without_a_fit():
    """Without the plane the lowest ankle climbs several centimetres over a walk (why each
    take's floor must be levelled before training)."""
    m = _walk("07_05")
    skel = m.skeleton
    pos, slow = _contacts(m, [skel.index("lFoot"), skel.index("rFoot")])
    y = pos[..., 1][slow]
    t = np.broadcast_to(np.arange(m.n_frames)[:, None], slow.shape)[slow]
    climb = np.polyfit(t, y, 1)[0] * (m.n_frames - 1)
    print(f"07_05: planted ankles climb {100 * climb:.1f} cm over the take")
    assert climb > 0.05


def test_brisk_walk_07_12_is_unusual():
    """07_12 (README: root track ~97 cm lower): its ankles never get slower than 0.3 m/s and
    lift ~70 cm, so it is left out of the floor-plane test above."""
    m = _walk("07_12")
    skel = m.skeleton
    pos, slow = _contacts(m, [skel.index("lFoot"), skel.index("rFoot")])
    assert not slow.any()
    assert np.median(m.root_translation[:, 1]) < -0.05  # the other walks' hips are at ~0.8 m


def test_daz_bvh_matches_the_amc_of_the_same_take():
    """07_01 exists as Daz BVH (cm, generic figure) and as the original AMC (inch/0.45, the
    subject's bones): BVH frame t+1 is AMC frame t, the root rotations agree and the root
    travels the same distance, which confirms reading the BVH as centimetres."""
    bvh = load_take(mocap_path("cmu-daz-bvh", "07", "07_01.bvh"), drop_tpose=False)
    amc = load_take(mocap_path("cmu-asfamc", "07_01.amc"))
    assert bvh.n_frames == amc.n_frames + 1
    d = rot.quat_mul(rot.quat_conj(amc.rotations[:, 0]), bvh.rotations[1:, 0])
    angle = np.degrees(2 * np.arctan2(np.linalg.norm(d[:, 1:], axis=-1), np.abs(d[:, 0])))
    assert angle.max() < 1e-3  # measured 5e-5 deg: the same root rotation, 6-digit text
    travel_b = np.linalg.norm(bvh.root_translation[-1] - bvh.root_translation[1])
    travel_a = np.linalg.norm(amc.root_translation[-1] - amc.root_translation[0])
    assert abs(travel_b / travel_a - 1) < 0.05  # measured 3.53 m vs 3.58 m
