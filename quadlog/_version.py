"""The installed package version, looked up once."""

from __future__ import annotations

import functools
from importlib import metadata

__all__ = ["software_version"]


@functools.cache
def software_version() -> str:
    """The installed quadlog version, ``0+unknown`` when running from a bare checkout."""
    try:
        return metadata.version("quadlog")
    except metadata.PackageNotFoundError:  # pragma: no cover
        return "0+unknown"
