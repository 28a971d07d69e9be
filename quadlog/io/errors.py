"""Errors raised by the readers and writers in :mod:`quadlog.io`."""

from __future__ import annotations

from quadlog.errors import QuadlogError

__all__ = ["LogReadError"]


class LogReadError(QuadlogError, ValueError):
    """A log file cannot be read: missing, empty, truncated, of an unknown format, or malformed.

    ``str()`` is one line naming the file and what is wrong.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(path, reason)

    def __str__(self) -> str:
        return f"{self.path}: cannot read log: {self.reason}"
