"""Errors raised by the readers and writers in :mod:`quadlog.io`."""

from __future__ import annotations

import os
import re
import stat
from pathlib import Path

from quadlog.errors import QuadlogError

__all__ = ["LogReadError", "check_input_file", "escape_controls"]

# what a terminal acts on rather than shows: C0/C1 controls (ESC starts the sequences that set
# a window's title or clear the screen), DEL, line and paragraph separators, and the bidi
# overrides that reorder what is shown
_CONTROLS = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029\u200e\u200f\u202a-\u202e\u2066-\u2069]")


def _escape_one(m: re.Match[str]) -> str:
    c = ord(m.group())
    return f"\\u{c:04x}"  # as the CLI and JSON write them


def escape_controls(text: str) -> str:
    """``text`` with every control character written as its escape (``\\x1b``, ``\\u2028``):
    names from a log (topics, types, vehicles, metadata) are shown, never acted on."""
    return _CONTROLS.sub(_escape_one, text)


class LogReadError(QuadlogError, ValueError):
    """A log file cannot be read: missing, empty, truncated, of an unknown format, or malformed.

    ``str()`` is one line naming the file and what is wrong.
    """

    def __init__(self, path: str, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(path, reason)

    def __str__(self) -> str:
        # names from a log (topics, types) end up in reasons: shown, never acted on
        return escape_controls(f"{self.path}: cannot read log: {self.reason}")


def check_input_file(path: str | os.PathLike[str]) -> Path:
    """The path as :class:`Path` if it is an existing, non-empty regular file, else LogReadError."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise LogReadError(str(path), "file does not exist") from None
    except OSError as err:  # a name over NAME_MAX, a symlink loop, no permission
        raise LogReadError(str(path), f"cannot access file: {err.strerror or err}") from None
    if stat.S_ISDIR(st.st_mode):
        raise LogReadError(str(path), "is a directory, not a log file")
    size = st.st_size
    if size == 0:
        raise LogReadError(str(path), "file is empty")
    return p
