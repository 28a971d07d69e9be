"""The ``quadlog`` command line: thin wrappers over the workflows (:mod:`quadlog.workflows`),
one error policy (:mod:`quadlog.cli._app`), the console form of each result
(:mod:`quadlog.cli.render`), one module per group of commands."""

from __future__ import annotations

from quadlog.cli import flights, logs, plan, study, tune  # noqa: F401  (registers the commands, in order)
from quadlog.cli._app import app, emit_json, main

__all__ = ["app", "emit_json", "main"]
