"""Package namespaces whose names are imported on first use (PEP 562 module ``__getattr__``).

A package's ``__init__`` re-exports the public names of its modules; importing every module up
front would make ``import quadlog.io.info`` load numba, scipy and every reader. Instead the
package lists where each name lives and :func:`lazy_names` returns its ``__getattr__``, which
imports that module when the name is first read and keeps the value in the package (a second
read is a plain attribute). ``from quadlog.identify import IdentifyOptions`` works as before;
type checkers see the names through the package's ``if TYPE_CHECKING:`` imports.

A name that is also the name of the module defining it (``quadlog.sim.simulate``, the
function, in the module ``quadlog.sim.simulate``) stays the function: importing the module
sets it as an attribute of its package, which the package then ignores for that name (the
module stays in ``sys.modules``; import from it, ``from quadlog.sim.simulate import X``).
"""

from __future__ import annotations

import importlib
import sys
import types
from collections.abc import Callable, Mapping

__all__ = ["lazy_names"]


class _Package(types.ModuleType):
    """A package whose own names win over its submodules of the same name."""

    _module_names: frozenset[str] = frozenset()

    def __setattr__(self, name: str, value: object) -> None:
        if name in self._module_names and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


def lazy_names(package: str, names: Mapping[str, str]) -> Callable[[str], object]:
    """The ``__getattr__`` of ``package``: ``names`` maps each public name to its module, or
    to ``module:name`` for a name the package gives a value of another name (an alias)."""
    shadowed = frozenset(n for n, m in names.items() if m == f"{package}.{n}")
    if shadowed:
        mod = sys.modules[package]
        mod.__class__ = _Package
        mod.__dict__["_module_names"] = shadowed
        for n in shadowed:  # a submodule imported before this ran
            if isinstance(mod.__dict__.get(n), types.ModuleType):
                del mod.__dict__[n]

    def lazy_getattr(name: str) -> object:
        module = names.get(name)
        if module is None:
            msg = f"module {package!r} has no attribute {name!r}"
            raise AttributeError(msg)
        module, _, attr = module.partition(":")
        value = getattr(importlib.import_module(module), attr or name)
        setattr(sys.modules[package], name, value)
        return value

    return lazy_getattr
