"""Length units of motion files and frame rates from frame times.

BVH states no length unit, so readers and writers take one: a name from :data:`UNITS` or metres
per unit as a number (:func:`resolve_unit`). A BVH ``Frame Time`` is printed with few digits, so
:func:`snap_fps` turns it back into the rate it was written from.
"""

from __future__ import annotations

import numpy as np

__all__ = ["UNITS", "resolve_unit", "snap_fps"]

#: Metres per unit for the unit names ``read_bvh`` / ``write_bvh`` accept. ``"inch/0.45"`` is the
#: CMU ASF length unit (``:length 0.45`` of inches), used by the cgspeed 3dsMax conversions.
UNITS: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "inch/0.45": 0.0254 / 0.45,
}


def resolve_unit(unit: str | float) -> tuple[str, float]:
    """``(source_unit label, metres per unit)`` for a unit name from :data:`UNITS` or a number."""
    if isinstance(unit, str):
        key = unit.strip().lower()
        if key not in UNITS:
            raise ValueError(f"unknown unit {unit!r}; use one of {sorted(UNITS)} or metres per "
                             "unit as a number")
        return key, UNITS[key]
    if isinstance(unit, bool) or not isinstance(unit, (int, float, np.floating, np.integer)):
        raise ValueError(f"unit must be a name from {sorted(UNITS)} or a number; got {unit!r}")
    mpu = float(unit)
    if not (np.isfinite(mpu) and mpu > 0):
        raise ValueError(f"metres per unit must be a positive number; got {unit!r}")
    return f"{mpu:g}m", mpu


def snap_fps(frame_time: float) -> float:
    """Frames per second from a frame time: ``1 / frame_time`` snapped to the nearest integer
    when within 0.01 % of it (``.0083333`` -> 120.0), else to an NTSC rate ``n * 1000 / 1001``
    within 0.01 %, else kept. A frame time that is not positive, or so small (a denormal) that
    the rate is not finite, raises ValueError (the BVH reader checks its range first)."""
    ft = float(frame_time)
    # 1 / 1e-310 is inf, and round(inf) would raise OverflowError
    fps = 1.0 / ft if ft > 0 else float("nan")
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"frame time must be a positive number of seconds with a finite "
                         f"rate; got {frame_time!r}")
    n = round(fps)
    if n >= 1 and abs(fps - n) <= 1e-4 * fps:
        return float(n)
    m = round(fps * 1001.0 / 1000.0)
    ntsc = m * 1000.0 / 1001.0
    if m >= 1 and abs(fps - ntsc) <= 1e-4 * fps:
        return ntsc
    return fps
