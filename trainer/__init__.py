"""varimo.trainer: take loading (on the readers of varimo.formats), features, SLFM fitting and
model baking (NumPy + SciPy)."""
from .slfm import SLFM  # noqa: F401
