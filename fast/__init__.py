"""varimo.fast: the compiled backend of the runtime (Numba; ``pip install varimo[fast]``).

``varimo.runtime`` runs on NumPy alone and loads this package only when the compiled backend
is asked for or picked automatically (``varimo.runtime.backend``). It compiles the per-bucket
predictor step of ``Plan.predict_units`` (``kernel.py``) with the counter-based normals
(``rng.py``), the rest of a frame: clock, config, pose with FK, root (``frame.py``), and the
crowd's feet (``feet.py``) and floor (``floor.py``) and a one-shot action's end
(``oneshot.py``), all driven by ``step.py``, and a planted
crowd's steady frames in one call (``planted.py``). Compiled code is cached on disk by Numba,
so its compile time is paid once per machine and source version (``cache.py`` drops
the package's cache when any source it was built from changes).

LLVM's SLP vectoriser, which Numba leaves off, is switched on for the process (unless
``NUMBA_SLP_VECTORIZE`` is already set; Numba reads it at every compile): it packs the
kernels' independent scalar operations (3 x 3 rotations, quaternion products, the feet's
two legs) into vector instructions without reordering any floating-point operation, so the
frames are the same bits and a crowd steps faster (benchmarks/results/bench_runtime_*).
"""

import os

os.environ.setdefault("NUMBA_SLP_VECTORIZE", "1")

from pathlib import Path  # noqa: E402

import varimo.runtime as _runtime  # noqa: E402

from . import (  # noqa: E402
    bucket,
    feet,
    floor,
    frame,
    kernel,
    lanes,
    oneshot,
    planted,
    rng,
    scalar,
    step,
    vexp,
)
from .bucket import CompiledBucket, prepare  # noqa: E402
from .cache import FROZEN, cache_dirs, drop_stale  # noqa: E402
from .floor import floor_step  # noqa: E402
from .planted import PlantedRun, prepare_planted  # noqa: E402
from .step import CompiledFeet, CompiledFrame, prepare_feet, prepare_frame  # noqa: E402

# before any kernel is first called, so none is loaded from a stale cache (cache.py: Numba
# checks a function's own file only)
_HERE = Path(__file__).parent
for _dir in cache_dirs([bucket, feet, floor, frame, kernel, lanes, oneshot, planted, rng, scalar,
                        step, vexp]) or {_HERE / "__pycache__"}:
    drop_stale(_dir, [*_HERE.glob("*.py"), *(Path(_runtime.__file__).parent / f for f in FROZEN)])

__all__ = ["CompiledBucket", "CompiledFeet", "CompiledFrame", "PlantedRun", "prepare",
           "floor_step", "prepare_feet", "prepare_frame", "prepare_planted"]
