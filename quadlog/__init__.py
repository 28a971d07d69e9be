"""quadlog: quadrotor flight logs in, answers out (rotor drag, wind, tracking controllers).

The public API, importable from the top level in any order::

    import quadlog

    log = quadlog.open_log("flight.mcap")              # any supported log -> FlightLog
    res = quadlog.identify([log], wind=True)           # D with 95 % intervals, and the wind
    rep = quadlog.replay(log, d=(0.28, 0.26, 0.0))     # the paper's observers on the flight
    rec = quadlog.tune(["flight.ulg"], autopilot="px4")  # drag-fusion parameters
    run = quadlog.simulate(quadlog.load_scenario("test3"), "wso", seed=1)
    quadlog.report([log], "report.html")               # one self-contained HTML file
    quadlog.__version__

Every function takes keyword options or the request object of its workflow
(:mod:`quadlog.workflows`: ``IdentifyRequest``, ``ReplayRequest``, ``TuneRequest``,
``ReportRequest``); every result has ``to_dict()`` (the command's JSON), ``to_frame()`` and a
short repr, and ``plot()`` where a figure exists.

Names are resolved on first use, so ``import quadlog`` stays cheap (the command line starts
without loading numba, pyarrow or the readers it does not need).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from quadlog.identify import IdentifyOptions
    from quadlog.io import read_raw, write_log
    from quadlog.io.ingest import open_log
    from quadlog.model.flightlog import FlightLog, LogMeta
    from quadlog.replay import gains_from_vehicle
    from quadlog.sim import load_scenario, load_vehicle, simulate
    from quadlog.workflows.identify import identify
    from quadlog.workflows.replay import replay
    from quadlog.workflows.report import report
    from quadlog.workflows.requests import (
        IdentifyRequest,
        ReplayRequest,
        ReportRequest,
        TuneRequest,
    )
    from quadlog.workflows.tune import tune

__version__: str
"""The installed version (looked up on first use: ``importlib.metadata`` is not free)."""

_LAZY: dict[str, str] = {
    "open_log": "quadlog.io.ingest",
    "read_raw": "quadlog.io",
    "write_log": "quadlog.io",
    "FlightLog": "quadlog.model.flightlog",
    "LogMeta": "quadlog.model.flightlog",
    "simulate": "quadlog.sim",
    "load_scenario": "quadlog.sim",
    "load_vehicle": "quadlog.sim",
    "IdentifyOptions": "quadlog.identify",
    "gains_from_vehicle": "quadlog.replay",
    "IdentifyRequest": "quadlog.workflows.requests",
    "ReplayRequest": "quadlog.workflows.requests",
    "TuneRequest": "quadlog.workflows.requests",
    "ReportRequest": "quadlog.workflows.requests",
    # the workflows' functions (the subpackages identify, replay and report share their names:
    # _Package keeps an import of those from replacing the functions)
    "identify": "quadlog.workflows.identify",
    "replay": "quadlog.workflows.replay",
    "tune": "quadlog.workflows.tune",
    "report": "quadlog.workflows.report",
}

__all__ = [
    "FlightLog",
    "IdentifyOptions",
    "IdentifyRequest",
    "LogMeta",
    "ReplayRequest",
    "ReportRequest",
    "TuneRequest",
    "__version__",
    "gains_from_vehicle",
    "identify",
    "load_scenario",
    "load_vehicle",
    "open_log",
    "read_raw",
    "replay",
    "report",
    "simulate",
    "tune",
    "write_log",
]


_FUNCTIONS = frozenset({"identify", "replay", "tune", "report"})


class _Package(types.ModuleType):
    """The ``quadlog`` module. Importing a subpackage sets it as an attribute of its parent
    (``import quadlog.identify`` would replace the function ``quadlog.identify`` with the
    subpackage); for the public functions' names that attribute is not set, so the names
    always resolve to the functions (the subpackages stay in ``sys.modules``: use ``from
    quadlog.identify import run``, not ``import quadlog.identify.run as run``)."""

    def __setattr__(self, name: str, value: object) -> None:
        if name in _FUNCTIONS and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str) -> object:
    if name == "__version__":
        from quadlog._version import software_version

        globals()[name] = software_version()
        return globals()[name]
    module = _LAZY.get(name)
    if module is None:
        msg = f"module 'quadlog' has no attribute {name!r}"
        raise AttributeError(msg)
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY, "__version__"})
