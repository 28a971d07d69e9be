"""Atomic file output: write to a hidden temporary file beside the target, then rename.

Nothing half-written is ever left at the target path: on success the temporary file replaces
the target with :func:`os.replace` (atomic on POSIX and Windows within one directory); on any
exception it is removed and the target is untouched. A process killed mid-write (``kill -9``)
leaves its temporary file; the next write of the same target removes it (the temporary's name
carries the host and process id of its writer, so a temporary of a process still running is
never touched).

An output is never one of the command's inputs: :func:`check_output_path` refuses a path that
is an input file (also through a symbolic or hard link) or lies inside an input directory (a
rosbag2 bag), before anything is written.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import secrets
import socket
from collections.abc import Iterable, Iterator
from pathlib import Path

from quadlog.errors import OutputError

__all__ = ["atomic_output", "check_output_path", "clean_stale_temporaries", "is_same_or_inside"]

InputPaths = Iterable[str | os.PathLike[str]]


def _resolve(p: Path) -> Path:
    try:
        return p.resolve()
    except (OSError, RuntimeError):  # a symlink loop: compare the path as written
        return p.absolute()


def is_same_or_inside(path: str | os.PathLike[str], other: str | os.PathLike[str]) -> bool:
    """True when ``path`` is the file ``other`` (through links too) or lies inside the
    directory ``other``."""
    a, b = Path(path), Path(other)
    with contextlib.suppress(OSError):
        if a.exists() and b.exists() and os.path.samefile(a, b):
            return True
    ra, rb = _resolve(a), _resolve(b)
    return ra == rb or (b.is_dir() and rb in ra.parents)


def check_output_path(path: str | os.PathLike[str], inputs: InputPaths = ()) -> Path:
    """Check that ``path`` can be written (parent exists, is writable, path is not a directory)
    and is none of ``inputs`` (nor inside an input directory).

    Returns the path as :class:`~pathlib.Path`; raises :class:`~quadlog.errors.OutputError`
    with the reason in plain words otherwise.
    """
    target = Path(path)
    parent = target.parent
    try:
        limit = os.pathconf(parent if parent.is_dir() else ".", "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    # the temporary beside it is named .NAME.tmp-HOST-PID-RANDOM.SUFFIX: 40 bytes more at most
    if len(os.fsencode(target.name)) + 40 > limit:
        raise OutputError(
            str(path),
            f"file name too long ({len(os.fsencode(target.name))} bytes; at most {limit - 40})",
        )
    for inp in inputs:
        if is_same_or_inside(target, inp):
            inside = Path(inp).is_dir() and _resolve(target) != _resolve(Path(inp))
            what = (
                f"inside the input directory {str(inp)!r}" if inside else f"the input {str(inp)!r}"
            )
            raise OutputError(str(path), f"is {what}; refusing to overwrite an input")
    try:
        target.stat()
    except FileNotFoundError:
        pass
    except OSError as err:
        raise OutputError(str(path), err.strerror or str(err)) from None
    if target.is_dir():
        raise OutputError(str(path), "is an existing directory")
    if not parent.exists():
        raise OutputError(str(path), f"directory does not exist: {str(parent)!r}")
    if not parent.is_dir():
        raise OutputError(str(path), f"parent is not a directory: {str(parent)!r}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(str(path), f"permission denied: cannot write in {str(parent)!r}")
    return target


def _host_tag() -> str:
    return hashlib.blake2b(socket.gethostname().encode(), digest_size=3).hexdigest()


def _temp_name(target: Path) -> Path:
    # Keep the suffix: some libraries choose their format from it (rosbags wants '.mcap').
    # The writer's host and pid are in the name so that a later run can tell a dead writer's
    # leftover from a temporary that is being written right now.
    tag = f"{_host_tag()}-{os.getpid()}"
    for _ in range(100):
        candidate = target.with_name(
            f".{target.stem}.tmp-{tag}-{secrets.token_hex(6)}{target.suffix}"
        )
        if not candidate.exists():
            return candidate
    raise OutputError(str(target), "cannot find a free temporary file name")  # pragma: no cover


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def clean_stale_temporaries(target: Path) -> list[Path]:
    """Remove the temporaries of ``target`` left by writers on this host that are no longer
    running (killed mid-write); returns what was removed."""
    removed: list[Path] = []
    prefix = f".{target.stem}.tmp-{_host_tag()}-"
    try:
        entries = list(target.parent.iterdir())
    except OSError:
        return removed
    for e in entries:
        name = e.name
        if not (name.startswith(prefix) and name.endswith(target.suffix)):
            continue
        rest = name[len(prefix) :].split("-", 1)
        if len(rest) != 2 or not (rest[0].isascii() and rest[0].isdigit()):
            continue
        pid = int(rest[0])
        if pid == os.getpid() or _pid_alive(pid):
            continue
        with contextlib.suppress(OSError):
            e.unlink()
            removed.append(e)
    return removed


_NO_ROOM = {
    errno.ENOSPC: "no space left on the device (the old file, if any, is left as it was)",
    errno.EDQUOT: "the disk quota is exceeded (the old file, if any, is left as it was)",
    errno.EFBIG: "the file is larger than the file-size limit allows (ulimit -f)",
    errno.EROFS: "the file system is read-only",
}
"""Write errors that mean there is no room for the output, and how a refusal says them."""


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
    clean_stale_temporaries(target)
    tmp = _temp_name(target)
    try:
        try:
            yield tmp
        except OSError as err:
            # the disk filled or a limit cut the write: the output named, in one line
            if isinstance(err, OutputError) or err.errno not in _NO_ROOM:
                raise
            raise OutputError(str(path), _NO_ROOM[err.errno]) from err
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
