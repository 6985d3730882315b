"""varimo.fast: the compiled backend of the runtime (Numba; ``pip install varimo[fast]``).

``varimo.runtime`` runs on NumPy alone and loads this package only when the compiled backend
is asked for or picked automatically (``varimo.runtime.backend``). It compiles the per-bucket
predictor step of ``Plan.predict_units`` (``kernel.py``) with the counter-based normals
(``rng.py``), and the rest of a frame: clock, config, pose with FK, root (``frame.py``, driven
by ``step.py``); compiled code is cached on disk by Numba, so its compile time is paid once per
machine and source version.
"""

from .bucket import CompiledBucket, prepare
from .step import CompiledFrame, prepare_frame

__all__ = ["CompiledBucket", "CompiledFrame", "prepare", "prepare_frame"]
