"""varimo.runtime: what an engine imports. NumPy only.

Skeleton and Motion data, rotation conversions, forward kinematics, partitions, and (from the
model-file work on) loading a trained model and sampling variants.
"""

from .crowd import Crowd
from .kinematics import end_site_positions, forward_kinematics
from .model import Model, load
from .skeleton import Motion, Skeleton

__all__ = ["Crowd", "Model", "Motion", "Skeleton", "end_site_positions", "forward_kinematics",
           "load"]
