"""Atomic file output: write to a hidden temporary file beside the target, then rename.

Nothing half-written is ever left at the target path: on success the temporary file replaces
the target with :func:`os.replace` (atomic on POSIX and Windows within one directory); on any
exception it is removed and the target is untouched.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

from quadlog.errors import OutputError

__all__ = ["atomic_output", "check_output_path"]


def check_output_path(path: str | os.PathLike[str]) -> Path:
    """Check that ``path`` can be written (parent exists, is writable, path is not a directory).

    Returns the path as :class:`~pathlib.Path`; raises :class:`~quadlog.errors.OutputError`
    with the reason in plain words otherwise.
    """
    target = Path(path)
    parent = target.parent
    if target.is_dir():
        raise OutputError(str(path), "is an existing directory")
    if not parent.exists():
        raise OutputError(str(path), f"directory does not exist: {str(parent)!r}")
    if not parent.is_dir():
        raise OutputError(str(path), f"parent is not a directory: {str(parent)!r}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(str(path), f"permission denied: cannot write in {str(parent)!r}")
    return target


def _temp_name(target: Path) -> Path:
    # Keep the suffix: some libraries choose their format from it (rosbags wants '.mcap').
    for _ in range(100):
        candidate = target.with_name(f".{target.stem}.tmp-{secrets.token_hex(6)}{target.suffix}")
        if not candidate.exists():
            return candidate
    raise OutputError(str(target), "cannot find a free temporary file name")  # pragma: no cover


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path in the directory of ``path``; rename it over ``path`` on success.

    The temporary path does not exist yet when yielded (some writers, e.g. rosbags, refuse to
    overwrite), it is hidden (``.NAME.tmp-<random>SUFFIX``) and keeps the suffix of ``path``.
    If the body raises, the temporary file is removed and the exception propagates; the target
    is left as it was.

    Raises
    ------
    OutputError
        Before anything is written, if the parent directory does not exist or is not writable,
        or ``path`` is an existing directory; and if the final rename fails.
    """
    target = check_output_path(path)
    tmp = _temp_name(target)
    try:
        yield tmp
        if not tmp.exists():
            raise OutputError(str(path), "the writer produced no file")
        try:
            os.replace(tmp, target)
        except OSError as err:
            reason = "permission denied" if err.errno in {errno.EACCES, errno.EPERM} else str(err)
            raise OutputError(str(path), reason) from err
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
