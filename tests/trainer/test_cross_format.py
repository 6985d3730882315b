"""The same CMU take in two formats: ``cmu-asfamc/07_TT.amc`` (the original) and
``cmu-daz-bvh/07/07_TT.bvh`` (B. Hahne's Daz-friendly BVH conversion of it).

Correspondence, measured and asserted here:

- Frames: the BVH has one more frame (its frame 1 is a synthetic T-pose); BVH frame k + 1
  (1-based) is AMC frame k, so after dropping BVH frame 1 they align index for index.
- Axes: none changes. Both are y-up; the ASF root (``axis XYZ``, dof applied X, then Y, then Z:
  R = Rz Ry Rx) and the Daz root (``Zrotation Yrotation Xrotation``: R = Rz Ry Rx) are the same
  rotation; measured max difference 8.2e-5 degrees over 07_01 (the BVH prints 6 digits).
- Root translation: the Daz hip joint is not the CMU root (the conversion retargets onto a
  generic figure), so the tracks agree only up to a scale and a shift:
  ``bvh = s * amc + c`` (both in metres, the BVH read as cm) with s = 0.988-0.989 on all five
  takes, residual at most 2.7 cm. So one ASF unit (inch/0.45 = 5.644 cm) is 5.58 Daz BVH units.
- Joints: the Daz figure's rest pose differs (straight legs, where CMU's rest femurs splay 20
  degrees), so knee and hip rotations differ by up to about 12 and 30 degrees; the elbows, whose
  rest arms are horizontal in both, agree to 6.6 degrees (whole local rotation, from the 5th
  frame: frames 2-5 of the BVH blend out of the T-pose).
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.formats import read_amc, read_bvh
from varimo.runtime import rotations as rot

TAKES = ["07_01", "07_02", "07_09", "07_10", "07_11"]
BLEND = 4  # frames after the dropped T-pose that still blend out of it (README: 3 to 4)


def _pair(take: str):
    amc = read_amc(mocap_path("cmu-asfamc", f"{take}.amc"))
    daz = read_bvh(mocap_path("cmu-daz-bvh", "07", f"{take}.bvh"))
    assert daz.n_frames == amc.n_frames + 1
    return amc, daz.slice(1)  # drop exactly BVH frame 1, the synthetic T-pose


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (degrees) of the rotation between unit quaternions a and b, (...)."""
    d = np.abs(np.sum(a * b, axis=-1))
    return np.degrees(2.0 * np.arccos(np.clip(d, 0.0, 1.0)))


@pytest.mark.mocap
@pytest.mark.parametrize("take", TAKES)
def test_root_orientation_agrees_on_every_frame(take):
    amc, daz = _pair(take)
    diff = _angle_deg(amc.rotations[:, 0], daz.rotations[:, 0])
    # 0.01 deg: the BVH prints angles to ~6 significant digits (measured max 8.2e-5 deg);
    # any axis or order error is degrees off
    assert diff.max() < 0.01, f"max root angle difference {diff.max():.3g} deg"
    # a one-frame shift is far outside that tolerance, so the alignment is pinned down
    assert _angle_deg(amc.rotations[1:, 0], daz.rotations[:-1, 0]).max() > 0.1


@pytest.mark.mocap
@pytest.mark.parametrize("take", TAKES)
def test_root_translation_agrees_up_to_scale_and_shift(take):
    amc, daz = _pair(take)
    a, b = amc.root_translation, daz.root_translation  # metres (BVH read as cm)
    f = a.shape[0]
    design = np.zeros((3 * f, 4))
    for k in range(3):
        design[k * f:(k + 1) * f, 0] = a[:, k]
        design[k * f:(k + 1) * f, 1 + k] = 1.0
    coef, *_ = np.linalg.lstsq(design, b.T.reshape(-1), rcond=None)
    resid = np.abs(design @ coef - b.T.reshape(-1)).max()
    scale = coef[0]
    # measured s = 0.988-0.989, residual <= 2.7 cm (retargeting onto another figure); a wrong
    # ASF unit (inches, or cm) would put s at 2.2 or 0.56
    assert 0.97 < scale < 1.01, scale
    assert resid < 0.035, resid
    units_per_asf_unit = scale * amc.skeleton.meters_per_unit / 0.01
    assert 5.4 < units_per_asf_unit < 5.7


@pytest.mark.mocap
@pytest.mark.parametrize("take", TAKES)
def test_elbow_rotations_agree(take):
    """The elbows (1-dof ``rx`` bones inside a rotated axis frame, ``axis 180 -30 -90``) agree
    as whole local rotations: a wrong axis convention turns the flexion about another axis and
    is off by tens of degrees at the 50-degree flexions of these walks."""
    amc, daz = _pair(take)
    for a_name, b_name in (("lradius", "lForeArm"), ("rradius", "rForeArm")):
        qa = amc.rotations[BLEND:, amc.skeleton.index(a_name)]
        qb = daz.rotations[BLEND:, daz.skeleton.index(b_name)]
        assert rot.quat_to_expmap(qa).std(axis=0).max() > 0.05  # the elbow does move
        diff = _angle_deg(qa, qb)
        assert diff.max() < 9.0, f"{a_name}: {diff.max():.2f} deg"  # measured <= 6.54 deg
