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

from quadlog._private_dir import private_dir


def _compile_cache() -> bool:
    """Whether numba may cache compiled code on disk, settling where.

    numba caches beside the sources, else in the user's cache directory; where neither can be
    written (an installed package and a read-only HOME) it refuses to compile ("cannot cache
    function ...: no locator available"). Then the cache goes to ``quadlog-numba-<uid>`` in
    the temporary directory, but only as a folder the user owns with mode 0700 (checked with
    ``lstat``: numba unpickles the index files it finds there, so a folder another local user
    made, or could write into, would run their code); else nothing is cached on disk.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return True
    here = Path(__file__).resolve().parent
    if os.access(here, os.W_OK):
        return True
    xdg = os.environ.get("XDG_CACHE_HOME")
    user = Path(xdg) if xdg else Path.home() / ".cache"
    try:
        probe = user if user.exists() else user.parent
    except OSError:  # a HOME the user cannot enter (EACCES)
        probe = None
    if probe is not None and os.access(probe, os.W_OK):
        return True
    uid = os.getuid() if hasattr(os, "getuid") else 0
    fallback = Path(tempfile.gettempdir()) / f"quadlog-numba-{uid}"
    if not private_dir(fallback):
        return False
    os.environ["NUMBA_CACHE_DIR"] = str(fallback)
    return True


CACHE = _compile_cache()
"""Whether compiled kernels are cached on disk (``cache=`` of every ``numba.njit``)."""

import numba  # noqa: E402  (after the cache directory is settled: numba reads it on import)

__all__ = ["CACHE", "jit", "jit_called", "jit_inline"]

F = TypeVar("F")


def jit(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, cached on disk, no GIL, numpy error model)."""
    compiled: Any = numba.njit(cache=CACHE, nogil=True, error_model="numpy")(fn)
    return compiled  # type: ignore[no-any-return]


def jit_inline(fn: F) -> F:
    """As :func:`jit`, and inlined into compiled callers."""
    compiled: Any = numba.njit(cache=CACHE, nogil=True, error_model="numpy", inline="always")(fn)
    return compiled  # type: ignore[no-any-return]


def jit_called(fn: F) -> F:
    """The same function as a :func:`jit_inline` one, compiled to be called, not inlined.

    For a caller that runs it rarely (a kernel's translational-rate tick) the call costs
    nothing measurable, while an inlined copy makes the caller's compile slower.
    """
    compiled: Any = numba.njit(cache=CACHE, nogil=True, error_model="numpy")(
        getattr(fn, "py_func", fn)
    )
    return compiled  # type: ignore[no-any-return]
