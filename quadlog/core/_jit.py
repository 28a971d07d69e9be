"""The one decorator every compiled kernel uses: numba's nopython mode with its on-disk cache."""

from __future__ import annotations

from typing import Any, TypeVar

import numba

__all__ = ["jit"]

F = TypeVar("F")


def jit(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, cached on disk, no GIL, numpy error model)."""
    compiled: Any = numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    return compiled  # type: ignore[no-any-return]
