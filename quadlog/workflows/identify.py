"""``identify``: the drag matrix D (or a calibration, or the wind with a calibrated model)
from logs of one vehicle, for the command, ``batch identify``, a pipeline's ``[logs]`` stage,
the report and Python alike (one request, one function)."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from quadlog.identify import IdentifyResult
from quadlog.identify.calibrate import Calibration, ModelWind
from quadlog.identify.models import DragModel
from quadlog.model.flightlog import FlightLog
from quadlog.workflows.logs import LogInput, open_logs, reader_warnings
from quadlog.workflows.requests import IdentifyRequest

__all__ = ["IdentifyAnswer", "IdentifyOutcome", "identify", "identify_request", "run_identify"]

IdentifyOutcome = IdentifyResult | Calibration | ModelWind
"""What identify answers: the paper's D (:class:`IdentifyResult`), a calibration on known
winds (:class:`Calibration`) or the wind with a calibrated model held (:class:`ModelWind`)."""


def identify_request(request: IdentifyRequest | None = None, **options: object) -> IdentifyRequest:
    """``request`` with ``options`` (:class:`IdentifyRequest`'s fields as keywords) over it."""
    base = request or IdentifyRequest()
    if not options:
        return base
    return IdentifyRequest.from_dict({**_fields(base), **options})


def _fields(r: IdentifyRequest) -> dict[str, object]:
    return {f.name: getattr(r, f.name) for f in dataclasses.fields(r)}


def run_identify(
    flights: Sequence[FlightLog], request: IdentifyRequest, validate: Sequence[FlightLog] = ()
) -> IdentifyOutcome:
    """The computation itself, on opened logs; bad combinations are an
    :class:`~quadlog.errors.InvalidValueError` naming the options."""
    from quadlog.identify import identify as fit_identify
    from quadlog.identify.calibrate import calibrate, wind_with_model

    request.check(len(validate))
    opts = request.options()
    kind = request.kind
    if kind == "drag":
        res: IdentifyOutcome = fit_identify(flights, opts, validate)
    elif kind == "calibration":
        res = calibrate(flights, opts, [tuple(w) for w in request.known_wind])
    else:
        mdl, thr_in, m_file = _held_model(request)
        if opts.mass is None and m_file is not None:
            opts = dataclasses.replace(opts, mass=m_file)
        held = str(request.drag)
        res = wind_with_model(flights, opts, mdl, held, thr_in, request.wind_window)
    # what a reader found (a truncated file, skipped messages) belongs beside the answer
    res.warnings[:0] = reader_warnings(flights)
    return res


def _held_model(request: IdentifyRequest) -> tuple[DragModel, str | None, float | None]:
    """The calibrated model of ``request.drag`` (its form checked against ``--model``), its
    thrust input and mass; an old drag file (no offsets, no covariance) is refused."""
    from quadlog.errors import InvalidValueError
    from quadlog.identify.dragfile import read_drag_model

    assert request.drag is not None
    opts = request.options()
    mdl, thr_in, m_file, _ = read_drag_model(
        request.drag, opts.model if opts.model != "auto" else None
    )
    if not mdl.theta_names:
        raise InvalidValueError(
            request.drag,
            "an old drag file (no offsets, no covariance): calibrate with --known-wind "
            "-o vehicle.toml first",
        )
    return mdl, thr_in, m_file


def check_drag_file(request: IdentifyRequest) -> None:
    """A ``drag`` vehicle.toml that is not a calibrated one is refused before any log is
    read (one error for a batch, not one per log)."""
    if request.drag is not None:
        request.check()
        _held_model(request)


def identify(
    logs: Sequence[LogInput],
    request: IdentifyRequest | None = None,
    *,
    validate: Sequence[LogInput] = (),
    topic_map: str | None = None,
    **options: object,
) -> IdentifyOutcome:
    """Identify D (with 95 % intervals) from ``logs`` of one vehicle: FlightLogs or paths.

    Options as a :class:`IdentifyRequest` or as its fields' keywords
    (``quadlog.identify(logs, wind=True)``, ``known_wind=[(0, 0, 0)]``,
    ``drag="vehicle.toml", wind=True``). ``validate``: held-out logs of the same vehicle."""
    req = identify_request(request, **options)
    req.check(len(validate))
    flights = open_logs(logs, topic_map, req.mass)
    held = open_logs(validate, topic_map, req.mass)
    return run_identify(flights, req, held)


@dataclasses.dataclass
class IdentifyAnswer:
    """``quadlog identify``'s whole answer: the result, and with ``--export`` the autopilot's
    recommendation from the same logs (:class:`quadlog.workflows.tune.TuneAnswer`)."""

    result: IdentifyOutcome
    export: Any = None  # TuneAnswer | None
    output: str | None = None

    def to_dict(self) -> dict[str, Any]:
        d = self.result.to_dict()
        if self.output is not None:
            d["output"] = self.output
        if self.export is not None:
            rec = self.export.to_dict()
            d["export"] = rec["param_set"]
            d["export_parameters"] = rec["parameters"]
            d["export_summary"] = rec["summary"]
            d["export_what_to_fly"] = rec["what_to_fly"]
            d["warnings"] = list(d["warnings"]) + list(rec["warnings"])
        return d
