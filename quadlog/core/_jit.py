"""The decorators every compiled kernel uses: numba's nopython mode with its on-disk cache.

``jit_inline`` additionally inlines the function into its callers at numba's IR level. Use it
for small helpers that take arrays: a plain call passes each array as an exploded struct and
reference-counts it, which costs more than the helper's arithmetic on a per-sample path.
"""

from __future__ import annotations

from typing import Any, TypeVar

import numba

__all__ = ["jit", "jit_inline"]

F = TypeVar("F")


def jit(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, cached on disk, no GIL, numpy error model)."""
    compiled: Any = numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    return compiled  # type: ignore[no-any-return]


def jit_inline(fn: F) -> F:
    """As :func:`jit`, and inlined into compiled callers."""
    compiled: Any = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(fn)
    return compiled  # type: ignore[no-any-return]
