"""Which backend steps the predictors: NumPy, or the compiled plugin ``varimo.fast``.

``resolve`` is the one place the choice is made. ``"numpy"`` is the runtime's own code;
``"compiled"`` the Numba kernels of ``varimo.fast`` (``pip install varimo[fast]``); ``"auto"``
(the default) the compiled one when Numba can be imported, else NumPy. The environment
variable ``VARIMO_BACKEND`` sets the default for ``"auto"`` (to compare backends without
changing code). The plugin is looked up with ``importlib`` and imported only when it is
picked: importing Numba takes a noticeable fraction of a second, which a NumPy-only user
should not pay.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
from types import ModuleType

from .errors import VarimoError

__all__ = ["BACKENDS", "ENV", "compiled_module", "resolve"]

BACKENDS = ("auto", "numpy", "compiled")
ENV = "VARIMO_BACKEND"
_INSTALL = "pip install varimo[fast]"


def _numba_present() -> bool:
    """Whether Numba can be imported, without importing it (``sys.modules['numba'] = None``
    counts as absent, as the import would fail)."""
    try:
        return importlib.util.find_spec("numba") is not None
    except (ImportError, ValueError):  # a None in sys.modules, or a broken entry
        return False


def resolve(backend: str | None = "auto") -> str:
    """``"numpy"`` or ``"compiled"``: what ``backend`` (one of ``BACKENDS``; None is
    ``"auto"``) means here. ``"auto"`` follows ``VARIMO_BACKEND`` when set, else picks the
    compiled backend when Numba is present. Raises VarimoError for ``"compiled"`` without
    Numba, ValueError for an unknown name."""
    backend = "auto" if backend is None else backend
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}; got {backend!r}")
    if backend == "auto":
        env = os.environ.get(ENV, "").strip().lower() or "auto"
        if env not in BACKENDS:
            raise ValueError(f"{ENV} must be one of {BACKENDS}; got {env!r}")
        if env != "auto":
            return resolve(env)
        return "compiled" if _numba_present() else "numpy"
    if backend == "compiled" and not _numba_present():
        raise VarimoError("the compiled backend needs Numba, which is not installed: "
                          f"{_INSTALL} (or use backend='numpy')")
    return backend


def compiled_module() -> ModuleType:
    """The ``varimo.fast`` plugin (imported on first use; Numba compiles lazily)."""
    try:
        return importlib.import_module("varimo.fast")
    except ImportError as exc:
        raise VarimoError(f"the compiled backend could not be loaded ({exc}): "
                          f"{_INSTALL} (or use backend='numpy')") from exc
