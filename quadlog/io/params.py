"""Autopilot parameter files: read a vehicle's current parameters, write a recommendation.

- PX4: a ULog's initial parameters (pyulog ``initial_parameters``), and QGroundControl's
  ``.params`` files: ``#`` comment lines, then one tab-separated line per parameter,
  ``vehicle-id  component-id  name  value  type`` (type 9 = MAV_PARAM_TYPE_REAL32,
  6 = INT32).
- ArduPilot: a DataFlash log's ``PARM`` records (the values it starts with), and ``.param``
  (Mission Planner, ``NAME,VALUE``) and ``.parm`` (MAVProxy, ``NAME VALUE``) files, ``#``
  comments.
- ``param set NAME VALUE`` lines (PX4's shell and MAVProxy both read them).

Every reader raises :class:`~quadlog.errors.InvalidValueError` naming the file and line of what
does not parse.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from pathlib import Path

from quadlog.errors import InvalidValueError

__all__ = [
    "format_ardupilot_params",
    "format_param_set",
    "format_qgc_params",
    "read_ardupilot_params",
    "read_dataflash_parameters",
    "read_log_parameters",
    "read_params_file",
    "read_qgc_params",
    "read_ulog_parameters",
]

_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,15}$")
QGC_REAL32 = 9


def _value(path: Path, lineno: int, name: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise InvalidValueError(
            f"{path}:{lineno}", f"value of {name} is not a number: {text!r}"
        ) from None
    if not math.isfinite(v):
        raise InvalidValueError(f"{path}:{lineno}", f"value of {name} is not finite: {text!r}")
    return v


def _lines(path: Path) -> list[tuple[int, str]]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise InvalidValueError(str(path), f"cannot read the parameter file: {err}") from None
    out = []
    for i, line in enumerate(text.splitlines(), 1):
        s = line.strip()
        if s and not s.startswith("#"):
            out.append((i, s))
    if not out:
        raise InvalidValueError(str(path), "no parameters in the file")
    return out


def _name(path: Path, lineno: int, name: str) -> str:
    if not _NAME.match(name):
        raise InvalidValueError(f"{path}:{lineno}", f"not a parameter name: {name!r}")
    return name


def read_qgc_params(path: str | Path) -> dict[str, float]:
    """A QGroundControl ``.params`` file: ``{name: value}``."""
    p = Path(path)
    out: dict[str, float] = {}
    for i, s in _lines(p):
        f = s.split("\t")
        if len(f) != 5:
            raise InvalidValueError(
                f"{p}:{i}",
                f"expected 5 tab-separated fields (vehicle, component, name, value, type), "
                f"got {len(f)}",
            )
        for k in (0, 1, 4):
            if not f[k].strip().isdigit():
                raise InvalidValueError(f"{p}:{i}", f"field {k + 1} is not an integer: {f[k]!r}")
        name = _name(p, i, f[2].strip())
        out[name] = _value(p, i, name, f[3].strip())
    return out


def read_ardupilot_params(path: str | Path) -> dict[str, float]:
    """An ArduPilot ``.param``/``.parm`` file (``NAME,VALUE`` or ``NAME VALUE``)."""
    p = Path(path)
    out: dict[str, float] = {}
    for i, s in _lines(p):
        f = [x for x in re.split(r"[,\s]+", s) if x]
        if len(f) != 2:
            raise InvalidValueError(f"{p}:{i}", f"expected NAME,VALUE, got {s[:60]!r}")
        name = _name(p, i, f[0])
        out[name] = _value(p, i, name, f[1])
    return out


def read_params_file(path: str | Path) -> dict[str, float]:
    """Either format, told apart by the first parameter line (tabs: QGroundControl)."""
    p = Path(path)
    first = _lines(p)[0][1]
    return read_qgc_params(p) if "\t" in first else read_ardupilot_params(p)


def read_ulog_parameters(path: str | Path) -> dict[str, float]:
    """The parameters a PX4 ULog starts with (its ``initial_parameters``)."""
    from pyulog import ULog

    try:
        # the definitions section holds them: its data (a ten-minute log's 1 s) is not read
        ulog = ULog(str(path), message_name_filter_list=[], parse_header_only=True)
    except Exception as err:  # pyulog raises bare exceptions on a damaged header
        raise InvalidValueError(str(path), f"cannot read the ULog's parameters: {err}") from None
    return {str(k): float(v) for k, v in ulog.initial_parameters.items()}


def read_dataflash_parameters(path: str | Path) -> dict[str, float]:
    """The parameters an ArduPilot DataFlash log starts with (its first ``PARM`` of each name)."""
    from quadlog.io.containers.dataflash import scan_dataflash
    from quadlog.io.errors import LogReadError

    try:
        params: dict[str, float] = scan_dataflash(path).metadata["parameters"]
    except LogReadError as err:
        raise InvalidValueError(
            str(path), f"cannot read the log's parameters: {err.reason}"
        ) from None
    return dict(params)


def read_log_parameters(path: str | Path) -> dict[str, float] | None:
    """The parameters a flight log records (PX4 ULog, ArduPilot DataFlash), None for a format
    that records none."""
    from quadlog.io.detect import detect_format

    fmt = detect_format(path)
    if fmt == "ulog":
        return read_ulog_parameters(path)
    if fmt == "dataflash":
        return read_dataflash_parameters(path)
    return None


def _num(v: float) -> str:
    return f"{v:.6g}"


def format_qgc_params(values: Mapping[str, float], vehicle: int = 1, component: int = 1) -> str:
    """QGroundControl's ``.params`` text for ``values`` (all written as REAL32)."""
    head = [
        "# Onboard parameters for Vehicle 1 (written by quadlog tune)",
        "#",
        "# Vehicle-Id Component-Id Name Value Type",
    ]
    body = [f"{vehicle}\t{component}\t{k}\t{_num(v)}\t{QGC_REAL32}" for k, v in values.items()]
    return "\n".join(head + body) + "\n"


def format_ardupilot_params(values: Mapping[str, float]) -> str:
    """ArduPilot ``NAME,VALUE`` lines."""
    return "".join(f"{k},{_num(v)}\n" for k, v in values.items())


def format_param_set(values: Mapping[str, float]) -> str:
    """``param set NAME VALUE`` lines."""
    return "".join(f"param set {k} {_num(v)}\n" for k, v in values.items())
