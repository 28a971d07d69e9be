"""quadlog: quadrotor flight logs in, answers out (rotor drag, wind, tracking controllers).

The public API, importable from the top level::

    import quadlog

    log = quadlog.open_log("flight.mcap")              # any supported log -> FlightLog
    run = quadlog.simulate(quadlog.load_scenario("test3"), "wso", seed=1)
    res = quadlog.identify([log])                      # D with 95 % intervals
    rep = quadlog.replay(log, [0.28, 0.26, 0.0], quadlog.gains_from_vehicle("5inch"))
    quadlog.__version__

Names are resolved on first use, so ``import quadlog`` stays cheap (the command line starts
without loading numba, pyarrow or the readers it does not need).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from quadlog._version import software_version

if TYPE_CHECKING:
    from quadlog.identify import IdentifyOptions, identify
    from quadlog.io import open_log, read_raw, write_log
    from quadlog.model.flightlog import FlightLog, LogMeta
    from quadlog.replay import gains_from_vehicle, replay
    from quadlog.sim import load_scenario, load_vehicle, simulate

__version__: str = software_version()

_LAZY: dict[str, str] = {
    "open_log": "quadlog.io",
    "read_raw": "quadlog.io",
    "write_log": "quadlog.io",
    "FlightLog": "quadlog.model.flightlog",
    "LogMeta": "quadlog.model.flightlog",
    "simulate": "quadlog.sim",
    "load_scenario": "quadlog.sim",
    "load_vehicle": "quadlog.sim",
    "identify": "quadlog.identify",
    "IdentifyOptions": "quadlog.identify",
    "replay": "quadlog.replay",
    "gains_from_vehicle": "quadlog.replay",
}

__all__ = [
    "FlightLog",
    "IdentifyOptions",
    "LogMeta",
    "__version__",
    "gains_from_vehicle",
    "identify",
    "load_scenario",
    "load_vehicle",
    "open_log",
    "read_raw",
    "replay",
    "simulate",
    "write_log",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        msg = f"module 'quadlog' has no attribute {name!r}"
        raise AttributeError(msg)
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
