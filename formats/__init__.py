"""varimo.formats: reading and writing motion files. NumPy only.

BVH (:func:`read_bvh`, :func:`write_bvh`) and Acclaim ASF/AMC (:func:`parse_asf`,
:func:`read_asf`, :func:`read_amc`, :func:`find_asf`) as varimo Skeletons and Motions in metres,
y-up. The readers return every frame of a file; what to drop from a take (a synthetic T-pose
lead) is the trainer's policy (``varimo.trainer.takes``). The readers refuse hostile input
(FIFOs, devices, files over 256 MiB, more than 1 024 joints or depth 256, absurd frame counts and
times, bones over 1 000 m, root positions beyond 100 km) with a FormatError before allocating for
it: see :mod:`varimo.formats.limits`.
"""

from .amc import DEFAULT_FPS, find_asf, fps_from_name, read_amc
from .asf import AsfBone, AsfSkeleton, parse_asf, read_asf
from .bvh_read import read_bvh
from .bvh_write import continuous_euler, resolve_channels, write_bvh
from .units import UNITS, resolve_unit, snap_fps

__all__ = ["DEFAULT_FPS", "UNITS", "AsfBone", "AsfSkeleton", "continuous_euler", "find_asf",
           "fps_from_name", "parse_asf", "read_amc", "read_asf", "read_bvh", "resolve_channels",
           "resolve_unit", "snap_fps", "write_bvh"]
