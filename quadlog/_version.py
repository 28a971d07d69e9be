"""The installed package version and a fingerprint of the code itself, each looked up once."""

from __future__ import annotations

import functools
from importlib import metadata
from pathlib import Path

__all__ = ["code_version", "software_version"]


@functools.cache
def software_version() -> str:
    """The installed quadlog version, ``0+unknown`` when running from a bare checkout."""
    try:
        return metadata.version("quadlog")
    except metadata.PackageNotFoundError:  # pragma: no cover
        return "0+unknown"


@functools.cache
def code_version() -> str:
    """The version plus a hash of every source file of the package (``0.1.0+1a2b3c4d5e6f``).

    Cached results (aligned logs, pipeline stages) are keyed by it, so that a changed reader or
    law never serves results computed by the code before it, even when the version number
    stayed the same (a git checkout, an editable install).
    """
    import xxhash

    root = Path(__file__).resolve().parent
    h = xxhash.xxh3_64()
    for f in sorted(root.rglob("*.py")):
        h.update(f.relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    return f"{software_version()}+{h.hexdigest()[:12]}"
