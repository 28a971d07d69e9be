"""Folders quadlog keeps files in that other local users must not be able to plant files in:
the compile cache (numba unpickles its index files, so a planted one runs code) and the log
cache (a planted entry would be read as a flight log).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

__all__ = ["private_dir"]


def private_dir(path: Path, create: bool = True) -> bool:
    """Whether ``path`` is a folder only this user can write into, by ``lstat``: a directory,
    not a symlink, owned by the user, with no write permission for group or others; its mode
    is then made 0700. An absent folder is created with mode 0700 when ``create`` (its parents
    as usual). False: keep no files there (and read none from it).

    Where the system has no user ids (Windows) the user's own profile folders are trusted.
    """
    if not hasattr(os, "getuid"):
        return True
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        if not create:
            return False
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            os.mkdir(path, 0o700)
        except FileExistsError:
            pass  # made meanwhile, by us or by someone else: checked below
        except OSError:
            return False
        try:
            st = os.lstat(path)
        except OSError:
            return False
    except OSError:
        return False
    if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.getuid():
        return False
    if st.st_mode & 0o022:
        return False  # others could have written into it already: nothing there is ours
    if st.st_mode & 0o077:
        # readable by others, writable by the owner alone: tighten it (through a descriptor
        # opened without following a symlink, so it is the folder just checked)
        try:
            fd = os.open(path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
        except OSError:
            return False
        try:
            again = os.fstat(fd)
            if (again.st_dev, again.st_ino, again.st_uid) != (st.st_dev, st.st_ino, st.st_uid):
                return False
            os.fchmod(fd, 0o700)
        except OSError:
            return False
        finally:
            os.close(fd)
    return True
