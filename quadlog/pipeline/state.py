"""A run's bookkeeping: stage keys, the state file of finished stages, atomic writers, and
what every stage is given (:class:`StageRun`) and gives back (:class:`Outcome`).

Each stage's key is a hash of its configuration, the software version and the keys of the
stages it depends on; ``DIR/.quadlog-state.json`` records the keys of finished stages.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from quadlog._version import code_version

__all__ = ["Outcome", "StageRun", "State", "error_of", "stage_key", "write_json", "write_text"]

Tick = Callable[[str, int, int], None]


def stage_key(*parts: object) -> str:
    h = hashlib.sha256()
    h.update(json.dumps([code_version(), *parts], sort_keys=True, default=str).encode())
    return h.hexdigest()[:16]


def write_text(path: Path, text: str) -> None:
    from quadlog.io.atomic import atomic_output

    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: Path, obj: object) -> None:
    write_text(path, json.dumps(obj, indent=2, default=_np) + "\n")


def _np(o: object) -> object:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.floating | np.integer):
        return o.item()
    raise TypeError(type(o).__name__)


@dataclasses.dataclass
class State:
    """``DIR/.quadlog-state.json``: the key of every finished stage."""

    path: Path
    keys: dict[str, str]

    @classmethod
    def load(cls, out: Path) -> State:
        p = out / ".quadlog-state.json"
        try:
            keys = json.loads(p.read_text())["stages"]
        except (OSError, ValueError, KeyError, TypeError):
            keys = {}
        return cls(p, dict(keys))

    def done(self, stage: str, key: str) -> bool:
        return self.keys.get(stage) == key

    def begin(self, stage: str) -> None:
        """The stage is running: until it is marked again it counts as not done (a stage that
        fails half-way must not be skipped later, whatever its configuration is then)."""
        if self.keys.pop(stage, None) is not None:
            write_json(self.path, {"stages": self.keys})

    def mark(self, stage: str, key: str) -> None:
        self.keys[stage] = key
        write_json(self.path, {"stages": self.keys})


@dataclasses.dataclass(frozen=True)
class StageRun:
    """What every stage is given: the output directory, the state file, the Dask client (None:
    in process), the progress callback and the timer (``lap(name)`` ends a timed part)."""

    out: Path
    state: State
    client: Any
    tick: Tick
    lap: Callable[[str], None]


@dataclasses.dataclass(frozen=True)
class Outcome:
    """A stage's key (its dependents' keys include it) and what it did: ``ran``, ``skipped``
    (its key and outputs were there) or None (nothing to do: the pipeline has no such
    table)."""

    key: str
    status: Literal["ran", "skipped"] | None


def error_of(result: Mapping[str, object]) -> str | None:
    """Why a task's result is a failure (its ``error``), or None: ``map_jobs``'s ``failure``."""
    err = result.get("error")
    return None if err is None else str(err)
