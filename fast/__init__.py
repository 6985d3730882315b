"""varimo.fast: the compiled backend of the runtime (Numba; ``pip install varimo[fast]``).

``varimo.runtime`` runs on NumPy alone and loads this package only when the compiled backend
is asked for or picked automatically (``varimo.runtime.backend``). It compiles the per-bucket
predictor step of ``Plan.predict_units`` (``kernel.py``) with the counter-based normals
(``rng.py``), the rest of a frame: clock, config, pose with FK, root (``frame.py``), and the
crowd's feet (``feet.py``), all driven by ``step.py``. Compiled code is cached on disk by
Numba, so its compile time is paid once per machine and source version.

LLVM's SLP vectoriser, which Numba leaves off, is switched on for the process (unless
``NUMBA_SLP_VECTORIZE`` is already set; Numba reads it at every compile): it packs the
kernels' independent scalar operations (3 x 3 rotations, quaternion products, the feet's
two legs) into vector instructions without reordering any floating-point operation, so the
frames are the same bits and a crowd steps faster (benchmarks/results/bench_runtime_*).
"""

import os

os.environ.setdefault("NUMBA_SLP_VECTORIZE", "1")

from .bucket import CompiledBucket, prepare
from .step import CompiledFeet, CompiledFrame, prepare_feet, prepare_frame

__all__ = ["CompiledBucket", "CompiledFeet", "CompiledFrame", "prepare", "prepare_feet",
           "prepare_frame"]
