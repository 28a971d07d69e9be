"""The decorators every compiled kernel uses: numba's nopython mode with its on-disk cache.

``jit_inline`` additionally inlines the function into its callers at numba's IR level. Use it
for small helpers that take arrays: a plain call passes each array as an exploded struct and
reference-counts it, which costs more than the helper's arithmetic on a per-sample path.
"""

from __future__ import annotations

import functools
import os
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import TypeVar, cast

import numpy as np
from numpy.typing import NDArray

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

__all__ = ["CACHE", "Kernel", "frozen", "jit", "jit_called", "jit_inline", "numba_module"]

F = TypeVar("F")

_numba: ModuleType | None = None
_MAKING = threading.RLock()


def numba_module() -> ModuleType:
    """numba, imported on first use (after the cache folder is settled: numba reads it on
    import), with :class:`Kernel` made known to its type inference."""
    global _numba
    if _numba is None:
        import numba
        from numba.extending import typeof_impl

        @typeof_impl.register(Kernel)
        def _typeof_kernel(val: Kernel, c: object) -> object:
            # a kernel that calls another sees the other's dispatcher: its type, its
            # inlining (InlineInlinables reads ``targetoptions`` and ``py_func``), its cache
            return typeof_impl(val.dispatcher, c)

        _numba = numba
    return _numba


class Kernel:
    """A compiled kernel whose numba dispatcher is made on first use.

    Decorating a function imports nothing: numba (about a quarter of a second) is imported,
    and the dispatcher made, when the kernel is first called, when another kernel that calls
    it is compiled, or when one of the dispatcher's attributes (``signatures``, ``stats``,
    ...) is read. So a module of kernels (``quadlog.core.rotations``) can be imported by code
    that uses only its numpy functions, and a command that calls no kernel never loads numba.
    Compilation is lazy as with a plain ``numba.njit``: per signature, on the first call.
    """

    def __init__(self, fn: Callable[..., object], options: dict[str, object]) -> None:
        functools.update_wrapper(self, fn)
        self._fn = fn
        self._options = options
        self._dispatcher: Callable[..., object] | None = None

    @property
    def py_func(self) -> Callable[..., object]:
        """The Python function (as numba's ``py_func``), without making the dispatcher."""
        return self._fn

    @property
    def dispatcher(self) -> Callable[..., object]:
        """numba's dispatcher of the kernel (made now if not yet)."""
        if self._dispatcher is None:
            with _MAKING:  # two threads at a first call: one dispatcher (one compile)
                if self._dispatcher is None:
                    self._dispatcher = numba_module().njit(**self._options)(self._fn)
        return self._dispatcher

    def __call__(self, *args: object, **kwargs: object) -> object:
        return self.dispatcher(*args, **kwargs)

    def __getattr__(self, name: str) -> object:
        if name.startswith("__") or name in ("_fn", "_options", "_dispatcher"):
            raise AttributeError(name)
        return getattr(self.dispatcher, name)

    def __reduce__(self) -> tuple[Callable[[str, str], object], tuple[str, str]]:
        # pickled by reference, as a plain function is: the module attribute is this kernel
        return (_kernel_named, (self._fn.__module__, self._fn.__qualname__))

    def __repr__(self) -> str:
        return f"<kernel {self._fn.__module__}.{self._fn.__qualname__}>"


def _kernel_named(module: str, qualname: str) -> object:
    import importlib

    obj: object = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


_OPTIONS: dict[str, object] = {"cache": CACHE, "nogil": True, "error_model": "numpy"}


def jit(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, cached on disk, no GIL, numpy error model)."""
    return cast(F, Kernel(cast(Callable[..., object], fn), dict(_OPTIONS)))


def jit_inline(fn: F) -> F:
    """As :func:`jit`, and inlined into compiled callers."""
    return cast(F, Kernel(cast(Callable[..., object], fn), {**_OPTIONS, "inline": "always"}))


def jit_called(fn: F) -> F:
    """The same function as a :func:`jit_inline` one, compiled to be called, not inlined.

    For a caller that runs it rarely (a kernel's translational-rate tick) the call costs
    nothing measurable, while an inlined copy makes the caller's compile slower.
    """
    py = cast(Callable[..., object], getattr(fn, "py_func", fn))
    return cast(F, Kernel(py, dict(_OPTIONS)))


def frozen(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """An input array of a kernel in the one numba type it is compiled for, whatever made it:
    float64, C-contiguous, read-only (a view; copied only when not C-contiguous float64).

    numba compiles a kernel once per argument type, and an array's type holds its layout
    and whether it is writable: the same log's time column is writable when just decoded and
    read-only when it comes from the log cache (a view of the cache file), so a kernel fed
    both compiled twice, and a cached replay of a log compiled its kernel again. Passing every
    input through this, the first compile is the only one. The values are the same.
    """
    view = np.ascontiguousarray(values, dtype=np.float64).view()
    view.flags.writeable = False
    return view
