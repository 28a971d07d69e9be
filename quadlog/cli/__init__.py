"""The ``quadlog`` command line: thin wrappers over the workflows (:mod:`quadlog.workflows`),
one error policy (:mod:`quadlog.cli._app`), the console form of each result
(:mod:`quadlog.cli.render`), one module per group of commands.

``quadlog --version`` alone is answered before the command line is built (typer, rich and
the commands' modules are not imported for it); ``app`` and ``emit_json`` are imported, with
every command registered, on first use."""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from quadlog.cli._app import app, emit_json

__all__ = ["app", "emit_json", "main"]


def __getattr__(name: str) -> object:
    if name not in ("app", "emit_json"):
        msg = f"module {__name__!r} has no attribute {name!r}"
        raise AttributeError(msg)
    # the command modules register their commands, in order
    from quadlog.cli import _app, flights, logs, plan, study, tune  # noqa: F401

    value: object = getattr(_app, name)
    globals()[name] = value
    return value


def main() -> None:
    """Entry point of the ``quadlog`` script."""
    if sys.argv[1:] == ["--version"]:  # as the option's callback answers, without the app
        from quadlog._version import software_version

        sys.stdout.write(f"quadlog {software_version()}\n")
        sys.exit(0)
    # the command modules register their commands, in order
    from quadlog.cli import _app, flights, logs, plan, study, tune  # noqa: F401

    _app.main()
