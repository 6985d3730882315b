"""varimo: endless natural variants of a motion-capture action.

The distribution has three parts, one per top-level folder of the source tree:

- ``varimo.runtime`` (NumPy only): skeleton, rotations, kinematics, model loading and sampling.
- ``varimo.trainer`` (NumPy + SciPy): readers, features, SLFM fitting, model baking.
- ``varimo.exporters``: BVH, USD and glTF writers and headless previews.
"""

__version__ = "0.1.0"
