"""Which unit a non-finite frame came from (NumPy only), for the ``NumericalError`` that
``Crowd.step`` and ``clips.sample`` raise instead of returning NaN.

A frame goes non-finite where one unit's predictor does (a predictive mean or spread that
overflows): the first non-finite entry of the agent's newest config (or a phase model's
residual; both are the history's first Dc entries) names the unit whose outputs those are,
the root unit for the root's seven entries. When the config is finite the fault came later
(root integration, foot locking): then the root's values, else the first joint whose rotation
is non-finite. Only called once a frame is known to be bad.

Letters: Dc config entries, J joints.
"""

from __future__ import annotations

import numpy as np

from .features import ROOT_DIMS
from .model_data import ModelData

__all__ = ["bad_joint", "bad_unit"]


def bad_joint(model: ModelData, config: np.ndarray | None, root: np.ndarray,
              rotations: np.ndarray) -> int:
    """The joint (0: the root) first at fault in one agent's frame: ``config`` (Dc,) or None,
    ``root`` its root values (any shape), ``rotations`` (J, 4)."""
    if config is not None:
        bad = np.nonzero(~np.isfinite(config[: model.config_mean.size]))[0]
        if bad.size:
            e = int(bad[0])
            return 0 if e < ROOT_DIMS else 1 + (e - ROOT_DIMS) // 3
    if not np.isfinite(root).all():
        return 0
    bad = np.nonzero(~np.isfinite(rotations.reshape(len(rotations), -1)).all(axis=-1))[0]
    return int(bad[0]) if bad.size else 0


def bad_unit(model: ModelData, config: np.ndarray | None, root: np.ndarray,
             rotations: np.ndarray) -> str:
    """``"unit 'name' (joint j)"`` for the joint ``bad_joint`` finds (a joint no unit predicts
    is named as a held joint)."""
    j = bad_joint(model, config, root, rotations)
    name = model.skeleton.names[j]
    units = {u.unit for u in model.units}
    if j in units:
        return f"unit {name!r} ({'the root' if j == 0 else f'joint {j}'})"
    return f"held joint {name!r} (joint {j}, no unit)"
