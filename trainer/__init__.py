"""varimo.trainer: readers, features, SLFM fitting and model baking (NumPy + SciPy)."""
