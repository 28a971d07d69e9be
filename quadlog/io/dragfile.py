"""``drag.toml``: the file ``quadlog identify -o`` writes and the simulator and replay read."""

from __future__ import annotations

import math
import os
import tomllib
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import MAX_DRAG_D
from quadlog.io.errors import LogReadError

__all__ = ["read_drag_toml"]


def read_drag_toml(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """The diagonal of D (mass-normalised, 1/s) from a drag file; errors name the file."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise LogReadError(str(p), "drag file does not exist") from None
    except OSError as err:
        raise LogReadError(str(p), f"cannot read drag file: {err.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:  # TOML is UTF-8
        raise LogReadError(str(p), f"drag file is not valid TOML: {err}") from None
    d = data.get("drag", {}).get("d") if isinstance(data.get("drag"), dict) else None
    ok = (
        isinstance(d, list)
        and len(d) == 3
        and all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in d
        )
    )
    if not ok:
        raise LogReadError(str(p), f"[drag] d must be 3 finite numbers (1/s), got {d!r}")
    arr = np.asarray(d, dtype=np.float64)
    if np.any(arr < 0) or np.any(arr > MAX_DRAG_D):
        raise LogReadError(
            str(p), f"[drag] d must be from 0 to {MAX_DRAG_D:g} (mass-normalised, 1/s), got {d!r}"
        )
    return arr
