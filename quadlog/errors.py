"""The error hierarchy. Every error the user can cause derives from :class:`QuadlogError`.

Each concrete error also derives from the matching builtin, keeps its facts as attributes, and
pickles (so it crosses process boundaries in distributed runs).
"""

from __future__ import annotations

__all__ = [
    "InvalidValueError",
    "LogValidationError",
    "MetadataError",
    "OutputError",
    "QuadlogError",
    "ScenarioError",
    "UnknownMethodError",
]


class QuadlogError(Exception):
    """Base of all errors caused by bad input; the CLI turns them into exit code 2."""


class ScenarioError(QuadlogError, ValueError):
    """A scenario or vehicle definition is missing, unreadable or inconsistent."""

    def __init__(self, source: str, reason: str) -> None:
        self.source = source
        self.reason = reason
        super().__init__(source, reason)

    def __str__(self) -> str:
        return f"{self.source}: {self.reason}"


class UnknownMethodError(QuadlogError, ValueError):
    """A method id that is not one of the known methods."""

    def __init__(self, method: str, known: tuple[str, ...]) -> None:
        self.method = method
        self.known = known
        super().__init__(method, known)

    def __str__(self) -> str:
        return f"unknown method {self.method!r}; known methods: {', '.join(self.known)}"


class LogValidationError(QuadlogError, ValueError):
    """A flight log fails validation; names the column and the first bad sample."""

    def __init__(self, column: str, index: int | None, reason: str, source: str = "") -> None:
        self.column = column
        self.index = index
        self.reason = reason
        self.source = source
        super().__init__(column, index, reason, source)

    def __str__(self) -> str:
        where = f"{self.source}: " if self.source else ""
        at = f" at sample {self.index}" if self.index is not None else ""
        return f"{where}column {self.column!r}{at}: {self.reason}"


class OutputError(QuadlogError, OSError):
    """An output path cannot be written."""

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(path, reason)

    def __str__(self) -> str:
        return f"{self.path}: cannot write output: {self.reason}"


class InvalidValueError(QuadlogError, ValueError):
    """A command-line or API value that is out of range (names the option and the reason)."""

    def __init__(self, what: str, reason: str) -> None:
        self.what = what
        self.reason = reason
        super().__init__(what, reason)

    def __str__(self) -> str:
        return f"{self.what}: {self.reason}"


class MetadataError(QuadlogError, ValueError):
    """A log's metadata value of the wrong type or out of range (names the key and the value)."""

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(key, reason)

    def __str__(self) -> str:
        return f"metadata {self.key!r}: {self.reason}"
