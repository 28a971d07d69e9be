"""``report``: one self-contained HTML file from logs (``quadlog report``, ``quadlog.report``).

This workflow gathers what the report shows (the logs, each recorded flight's analysis with
the same identify options as the command, the paper's numbers of the scenarios the simulated
runs fly, the fleet table) and hands it to :mod:`quadlog.report.html`, which fetches nothing
itself. Every default it uses is in the settings block."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from quadlog.errors import InvalidValueError
from quadlog.model.flightlog import FlightLog
from quadlog.workflows.logs import LogInput, open_logs
from quadlog.workflows.requests import IdentifyRequest, ReportRequest

__all__ = ["paper_numbers", "prefetch", "report", "report_html"]


def prefetch(inputs: Sequence[LogInput]) -> None:
    """Begin beside reading ``inputs`` what their report needs regardless (matplotlib's
    import, the inputs' SHA-256): :func:`quadlog.report.html.prefetch`."""
    from quadlog.report.html import prefetch as start

    start([lg for lg in inputs if not isinstance(lg, FlightLog)])


def paper_numbers(logs: Sequence[FlightLog]) -> dict[str, dict[str, float]]:
    """The paper's Table II RMSE (m) per bundled scenario the simulated runs fly."""
    from quadlog.errors import QuadlogError
    from quadlog.sim import load_scenario

    out: dict[str, dict[str, float]] = {}
    for sid in sorted({str(lg.meta.scenario) for lg in logs if lg.meta.scenario}):
        try:
            paper = load_scenario(sid).paper.get("rmse", {})
        except (QuadlogError, OSError):
            continue  # a scenario that is not bundled: no paper numbers beside it
        if isinstance(paper, dict) and paper:
            out[sid] = {str(k): float(v) for k, v in paper.items()}
    return out


def report_html(
    logs: Sequence[FlightLog],
    request: ReportRequest,
    *,
    inputs: Sequence[str] = (),
    topic_map: str | None = None,
    fleet: str | None = None,
) -> str:
    """The report of opened logs as one HTML string."""
    from quadlog.identify.dragfile import read_drag_toml
    from quadlog.report.html import build_report
    from quadlog.workflows.analyse import report_blocks

    dd = read_drag_toml(request.drag) if request.drag is not None else None
    recorded = [lg for lg in logs if lg.meta.method is None]
    blocks = report_blocks(recorded, dd, request.identify)
    if not blocks and not any(lg.has("p_d") for lg in logs) and fleet is None:
        raise InvalidValueError(
            str(inputs[0]) if inputs else "report",
            "nothing to report: no recorded flight and no run with setpoints",
        )
    extra = []
    if fleet is not None:
        from quadlog.io.fleet import read_fleet
        from quadlog.model.fleet import drift_check
        from quadlog.report.sections import fleet_section

        fleet_rows = read_fleet(fleet)
        extra.append(fleet_section(fleet_rows, drift_check(fleet_rows)))
    return build_report(
        logs,
        request.title,
        str(request.group_by),
        settings=_settings(request, inputs, topic_map, fleet, bool(recorded)),
        extra_sections=extra,
        log_blocks=blocks,
        papers=paper_numbers(logs),
    )


def _settings(
    request: ReportRequest,
    inputs: Sequence[str],
    topic_map: str | None,
    fleet: str | None,
    recorded: bool,
) -> dict[str, object]:
    out: dict[str, Any] = {
        "inputs": list(inputs),
        "group_by": str(request.group_by),
        "map": topic_map,
        "fleet": fleet,
        "drag": request.drag,
    }
    if recorded:
        ident = request.identify
        opts = ident.command_line()
        out["identify"] = f"quadlog identify LOG {opts}".strip() + (
            " (a constant wind fitted jointly with D)"
            if ident.wind
            else " (no wind fitted: D in still air; report --wind fits one)"
        )
        out["identify options"] = ident.to_dict()
        out["observer gains"] = (
            "the log's vehicle's when it is one of the paper's (5inch, 6inch), else the "
            "paper's 5-inch Table I values"
        )
        out["autopilot parameters"] = (
            "the log's own (a PX4 ULog's or an ArduPilot log's PARM), else the autopilot "
            "estimator's defaults (PX4 EKF2 or ArduPilot EKF3); air density "
            + (
                "the log's own"
                if request.tune.air_density is None
                else f"{request.tune.air_density:g} kg/m^3"
            )
        )
    return out


def report(
    logs: Sequence[LogInput],
    output: str | None = None,
    request: ReportRequest | None = None,
    *,
    topic_map: str | None = None,
    fleet: str | None = None,
    **options: object,
) -> str:
    """The report of ``logs`` (FlightLogs or paths) as HTML text, also written to ``output``
    (atomically) when given. Options: a :class:`ReportRequest`, or its fields as keywords
    (``title``, ``group_by``, ``drag``) and identify's (``wind=True``, ...)."""
    req = request or ReportRequest()
    if options:
        fields = {f.name: getattr(req, f.name) for f in dataclasses.fields(req)}
        ident = {k: v for k, v in options.items() if k not in fields}
        own = {k: v for k, v in options.items() if k in fields}
        if ident:
            base = {f.name: getattr(req.identify, f.name) for f in dataclasses.fields(req.identify)}
            own["identify"] = IdentifyRequest.from_dict({**base, **ident})
        req = ReportRequest(**{**fields, **own})
    inputs = [lg.source if isinstance(lg, FlightLog) else str(lg) for lg in logs]
    if req.drag is not None:
        from quadlog.identify.dragfile import read_drag_toml

        read_drag_toml(req.drag)  # a bad drag file is refused before any log is read
    prefetch(logs)
    flights = open_logs(logs, topic_map)
    html = report_html(flights, req, inputs=inputs, topic_map=topic_map, fleet=fleet)
    if output is not None:
        from quadlog.io.atomic import atomic_output

        with atomic_output(output) as tmp:
            tmp.write_text(html, encoding="utf-8")
    return html
