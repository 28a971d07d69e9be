"""The decorators every compiled kernel uses: numba's nopython mode with its on-disk cache.

``jit_inline`` additionally inlines the function into its callers at numba's IR level. Use it
for small helpers that take arrays: a plain call passes each array as an exploded struct and
reference-counts it, which costs more than the helper's arithmetic on a per-sample path.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, TypeVar


def _cache_dir_fallback() -> None:
    """numba caches beside the sources, else in the user's cache directory; where neither can
    be written (an installed package and a read-only HOME) it refuses to compile ("cannot
    cache function ...: no locator available"). Then the cache goes to the temporary directory.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    here = Path(__file__).resolve().parent
    if os.access(here, os.W_OK):
        return
    xdg = os.environ.get("XDG_CACHE_HOME")
    user = Path(xdg) if xdg else Path.home() / ".cache"
    try:
        probe = user if user.exists() else user.parent
    except OSError:  # a HOME the user cannot enter (EACCES)
        probe = None
    if probe is not None and os.access(probe, os.W_OK):
        return
    uid = os.getuid() if hasattr(os, "getuid") else 0
    os.environ["NUMBA_CACHE_DIR"] = str(Path(tempfile.gettempdir()) / f"quadlog-numba-{uid}")


_cache_dir_fallback()

import numba  # noqa: E402  (after the cache directory is settled: numba reads it on import)

__all__ = ["jit", "jit_called", "jit_inline"]

F = TypeVar("F")


def jit(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, cached on disk, no GIL, numpy error model)."""
    compiled: Any = numba.njit(cache=True, nogil=True, error_model="numpy")(fn)
    return compiled  # type: ignore[no-any-return]


def jit_inline(fn: F) -> F:
    """As :func:`jit`, and inlined into compiled callers."""
    compiled: Any = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(fn)
    return compiled  # type: ignore[no-any-return]


def jit_called(fn: F) -> F:
    """The same function as a :func:`jit_inline` one, compiled to be called, not inlined.

    For a caller that runs it rarely (a kernel's translational-rate tick) the call costs
    nothing measurable, while an inlined copy makes the caller's compile slower.
    """
    compiled: Any = numba.njit(cache=True, nogil=True, error_model="numpy")(
        getattr(fn, "py_func", fn)
    )
    return compiled  # type: ignore[no-any-return]
