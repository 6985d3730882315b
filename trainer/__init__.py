"""varimo.trainer: readers, features, SLFM fitting and model baking (NumPy + SciPy)."""
from .slfm import SLFM  # noqa: F401
