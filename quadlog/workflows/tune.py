"""``tune``: an autopilot's drag-fusion parameters from logs of one vehicle (the command,
``identify --export``, the report's tuning section and the replicas' parameters alike).

The vehicle's current parameters are found by one rule (:func:`current_parameters`) for every
kind of log: those a log carries for the autopilot asked about (a PX4 ULog's initial
parameters; any log whose reader put them in its metadata), with ``--params`` over them."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from quadlog.errors import InvalidValueError, QuadlogError
from quadlog.identify.autopilot import TuneResult
from quadlog.model.flightlog import FlightLog
from quadlog.workflows.logs import LogInput, open_logs
from quadlog.workflows.requests import TuneRequest

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "TuneAnswer",
    "current_parameters",
    "log_autopilot",
    "log_parameters",
    "tune",
    "tune_logs",
]


def log_autopilot(log: FlightLog) -> str | None:
    """The autopilot that wrote ``log`` (its parameters are that autopilot's), if known."""
    from quadlog.identify.excitation import log_autopilot

    return log_autopilot(log.meta.extra.get("format"), log.meta.extra.get("autopilot"))


def log_parameters(log: FlightLog, autopilot: str) -> tuple[dict[str, float] | None, str]:
    """The ``autopilot`` parameters ``log`` carries and where from: ``{}`` with the reason when
    it carries none for that autopilot; None with the reason when they cannot be read."""
    if log_autopilot(log) != autopilot:
        return {}, f"{Path(log.source).name or 'the log'} carries no {autopilot} parameters"
    held = log.meta.extra.get("parameters")
    if isinstance(held, Mapping) and held:
        return {str(k): float(v) for k, v in held.items()}, f"{log.source} (logged parameters)"
    src = Path(log.source) if log.source else None
    if src is None or not src.is_file():
        return {}, f"{log.source or 'the log'}: its file is not at hand to read parameters from"
    try:
        from quadlog.io.params import read_log_parameters

        found = read_log_parameters(src)
    except QuadlogError as err:
        return None, str(err)
    if found is None:
        return {}, f"{log.source} records no parameters"
    what = "initial parameters" if autopilot == "px4" else "PARM records at its start"
    return found, f"{log.source} ({what})"


def current_parameters(
    flights: Sequence[FlightLog], autopilot: str, params: str | None = None
) -> tuple[dict[str, float], str]:
    """The vehicle's current ``autopilot`` parameters: the first log's own that it carries
    (see :func:`log_parameters`), with the ``params`` file's values over them; ``{}`` and
    "unknown (give --params)" when neither exists."""
    values: dict[str, float] = {}
    where: list[str] = []
    for lg in flights:
        found, src = log_parameters(lg, autopilot)
        if found:
            values, where = dict(found), [src]
            break
    if params is not None:
        from quadlog.io.params import read_params_file

        p = Path(params)
        if not p.is_file():
            raise InvalidValueError("--params", f"{params}: no such file")
        values.update(read_params_file(p))
        where.append(str(params))
    return values, "; ".join(where) if where else "unknown (give --params)"


@dataclasses.dataclass
class TuneAnswer:
    """The recommendation: the fit (:class:`quadlog.identify.autopilot.TuneResult`), where
    the current values came from, and the parameter file's text. ``summary`` states the
    answer in one line, also when nothing is recommended ("keep current: <reasons>")."""

    result: TuneResult
    current_from: str
    output: str | None = None

    @property
    def autopilot(self) -> str:
        return self.result.fit.autopilot

    @property
    def recommended(self) -> dict[str, float]:
        return self.result.recommended()

    @property
    def summary(self) -> str:
        rows = self.result.rows
        changed = [r for r in rows if r.recommended is not None]
        if changed:
            return "recommended: " + ", ".join(f"{r.name} {r.recommended:.4g}" for r in changed)
        why = "; ".join(f"{r.name}: {r.reason}" for r in rows)
        return f"keep current: nothing is determined well enough to change ({why})"

    def param_set(self) -> str:
        """``param set`` lines for a ground station console (a comment line when none)."""
        from quadlog.io.params import format_param_set

        rec = self.recommended
        if not rec:
            return f"# {self.summary}\n"
        return format_param_set(rec)

    def file_text(self) -> str:
        """The parameter file: QGroundControl ``.params`` (PX4) or ``NAME,VALUE``
        (ArduPilot); with nothing to change it says so in a comment and holds no parameter."""
        from quadlog.io.params import format_ardupilot_params, format_qgc_params

        rec = self.recommended
        text = format_qgc_params(rec) if self.autopilot == "px4" else format_ardupilot_params(rec)
        if not rec:
            text = f"# {self.summary}\n" + text
        return text

    def to_dict(self) -> dict[str, Any]:
        d = self.result.to_dict()
        d["current_from"] = self.current_from
        d["summary"] = self.summary
        d["param_set"] = self.param_set()
        d["file_text"] = self.file_text()
        if self.output is not None:
            d["output"] = self.output
        return d

    def __repr__(self) -> str:
        return f"TuneAnswer({self.autopilot}: {self.summary})"

    def to_frame(self) -> pd.DataFrame:
        return self.result.to_frame()


def tune_logs(flights: Sequence[FlightLog], request: TuneRequest) -> TuneAnswer:
    """Fit and recommend on opened logs (``identify --export`` and ``tune`` alike)."""
    from quadlog.identify.autopilot import tune as fit_tune

    ap = str(request.autopilot)
    current, where = current_parameters(flights, ap, request.params)
    res = fit_tune(
        flights,
        ap,
        current,
        air_density=request.air_density,
        known_wind=request.winds_for(len(flights)),
    )
    return TuneAnswer(res, where)


def tune(
    logs: Sequence[LogInput],
    request: TuneRequest | None = None,
    *,
    topic_map: str | None = None,
    **options: object,
) -> TuneAnswer:
    """Drag-fusion parameters for ``autopilot`` (``px4`` or ``ardupilot``) from ``logs`` of one
    vehicle (FlightLogs or paths), with 95 % intervals; only what the data determine is
    recommended. Options as a :class:`TuneRequest` or its fields' keywords."""
    req = request or TuneRequest()
    if options:
        fields = {f.name: getattr(req, f.name) for f in dataclasses.fields(req)}
        req = TuneRequest(**{**fields, **options})
    return tune_logs(open_logs(logs, topic_map), req)
