"""Flat parameter arrays for the compiled kernels, each defined once by a layout.

A layout is a tuple of names (``quadlog.core.laws.PARAM_LAYOUT``,
``quadlog.sim.engine.VEH_LAYOUT``, ...). The kernels read an entry through a module-level
integer constant taken from the layout (``VEH_MASS = VEH_LAYOUT.index("mass")``; numba freezes
global integers into the compiled code, so a named index costs nothing at run time), and the
builders fill the array by name with :func:`pack`, so the order is written in one place.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["entries", "pack"]


def pack(layout: Sequence[str], values: Mapping[str, float]) -> NDArray[np.float64]:
    """The array of ``layout`` with ``values`` by name; every name exactly once."""
    missing = [k for k in layout if k not in values]
    extra = [k for k in values if k not in layout]
    if missing or extra:
        msg = f"layout mismatch: missing {missing}, unknown {extra}"
        raise ValueError(msg)
    return np.array([values[k] for k in layout], dtype=np.float64)


def entries(
    names: Sequence[str], values: Sequence[float] | NDArray[np.float64]
) -> dict[str, float]:
    """``{names[i]: values[i]}`` for a vector's entries (``("d1", "d2", "d3"), d``)."""
    if len(names) != len(values):
        msg = f"{len(names)} names for {len(values)} values"
        raise ValueError(msg)
    return {k: float(v) for k, v in zip(names, values, strict=True)}
