"""The names and shapes of a model file's members, from the format alone (NumPy only).

``read_model_file`` accepts only the members ``docs/model-format.md`` lists: a name that the
format could hold is checked from the zip directory before anything is read (``plausible``),
and once the header is parsed every member must belong to a unit and case the header lists
(``expected``). ``expected_shape`` gives each array's dimensions as far as the header fixes
them, so a member's ``.npy`` header is checked against them before its data is allocated; the
exact shapes are checked again by ``model.model_from_file_data``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from .features import config_size

__all__ = ["HEADER", "expected", "expected_shape", "plausible"]

HEADER = "header.json"
#: members every model may hold; None stands for a length the header does not fix
_FIXED: dict[str, tuple[str | None, ...]] = {
    HEADER: (None,), "config_mean": ("dc",), "modelled": ("dc",), "first/index": (None,),
    "first/mean": (None,), "first/cov": (None, None), "feet/rest_height": (None,),
    "skeleton/offsets": ("j", "3"), "skeleton/end_site_parents": (None,),
    "skeleton/end_site_offsets": (None, "3"), "cycle/coef": (None, "dc"),
    "start/index": (None,), "start/cov": (None, None), "texture/std": ("dc",),
    "config/reference": ("j", "4"), "feet/floor": (None, None)}
_UNIT: dict[str, tuple[str | None, ...]] = {
    "outputs": (None,), "rho": (None,), "scale": (None,), "cov_cap": (),
    "guard_whiten": (None, None), "guard_unwhiten": (None, None), "guard_limit": (None,),
    "guard_step": (None,), "profile": (None,)}
_PREDICTOR: dict[str, tuple[str | None, ...]] = {
    "inputs": (None,), "W": (None, None), "lengthscales": (None, None), "noise": (None,),
    "Z": (None, None, None), "R": (None, None, None), "B": (None, None, None),
    "mw": (None, None), "s_K": (), "s_V": (), "x_mean": (None,), "x_scale": (None,),
    "y_mean": (None,), "y_scale": (None,), "sparse": ()}
_NAME = re.compile(r"u(\d{1,6})/(?:c(\d{1,2})/)?([A-Za-z_]+)")


def _template(name: str) -> tuple[str | None, ...] | None:
    if name in _FIXED:
        return _FIXED[name]
    m = _NAME.fullmatch(name)
    if m is None:
        return None
    table = _UNIT if m.group(2) is None else _PREDICTOR
    return table.get(m.group(3))


def plausible(name: str) -> bool:
    """Whether the format has an array of this name (``u{j}/...``, ``u{j}/c{case}/...``)."""
    return _template(name) is not None


def _ints(v: Any) -> list[int]:
    return [x for x in v if isinstance(x, int) and not isinstance(x, bool)] if isinstance(
        v, list) else []


def expected(header: Mapping[str, Any]) -> set[str]:
    """The member names the header's units and cases account for (a malformed entry adds
    none: ``model_from_file_data`` then names the field)."""
    out = set(_FIXED)
    units = header.get("units")
    for u in units if isinstance(units, list) else []:
        if not isinstance(u, dict) or _ints([u.get("unit")]) == []:
            continue
        j = u["unit"]
        out.update(f"u{j}/{a}" for a in _UNIT)
        for case in _ints(u.get("cases")):
            out.update(f"u{j}/c{case}/{a}" for a in _PREDICTOR)
    return out


def expected_shape(name: str, header: Mapping[str, Any]) -> tuple[int | None, ...] | None:
    """The member's shape as far as the header fixes it (None: the name is not the format's)."""
    t = _template(name)
    if t is None:
        return None
    skel = header.get("skeleton")
    names = skel.get("names") if isinstance(skel, dict) else None
    j = len(names) if isinstance(names, list) and names else None
    sizes = {"3": 3, "4": 4, "j": j, "dc": None if j is None else config_size(j), None: None}
    return tuple(sizes[s] for s in t)
