"""``tune``: drag-fusion parameters for PX4 EKF2 or ArduPilot EKF3 from logs of one vehicle."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from quadlog.cli._app import (
    AirDensityOpt,
    AutopilotOpt,
    JsonOpt,
    LogsArg,
    MapOpt,
    app,
    emit_json,
    existing_paths,
    run_command,
)
from quadlog.workflows.requests import Autopilot

__all__ = ["tune"]


@app.command()
def tune(
    logs: LogsArg,
    autopilot: AutopilotOpt = Autopilot.px4,
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            metavar="FILE",
            help="Current parameters (ArduPilot .param/.parm or QGC .params), over the log's own.",
            readable=False,
        ),
    ] = None,
    topic_map: MapOpt = None,
    air_density: AirDensityOpt = None,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            metavar="FILE",
            help="Write the recommendation (.params / .param).",
            readable=False,
        ),
    ] = None,
    known_wind: Annotated[
        list[str] | None,
        typer.Option(
            "--known-wind",
            metavar="X,Y,Z|fit",
            help="The wind (NED, m/s) held during the fit, once for all logs or once per log "
            "in order; fit: that log's wind is fitted (the default).",
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Recommend an autopilot's drag-fusion parameters.

    Fitted to the autopilot's own measurement model, with 95 % intervals: MCOEF, BCOEF_X/Y
    and the drag noise. Only values the data determine are recommended, and the answer is
    always stated ("keep current" with the reason when nothing is).

    Example: quadlog tune flight.ulg --autopilot px4 -o drag.params

    Calm flights hold their wind: quadlog tune calm1.BIN calm2.BIN windy.BIN --autopilot
    ardupilot --known-wind 0,0,0 --known-wind 0,0,0 --known-wind fit
    """

    def body() -> None:
        from quadlog.cli.render import render_tune
        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.workflows.logs import open_logs
        from quadlog.workflows.requests import TuneRequest, parse_wind
        from quadlog.workflows.tune import tune_logs

        winds = tuple(None if w == "fit" else parse_wind(w) for w in known_wind or [])
        req = TuneRequest(
            autopilot, None if params is None else str(params), air_density, known_wind=winds
        )
        if output is not None:
            check_output_path(output, [*logs, *existing_paths(topic_map, params)])
        ans = tune_logs(open_logs(logs, None if topic_map is None else str(topic_map)), req)
        if output is not None:
            with atomic_output(output) as tmp:
                tmp.write_text(ans.file_text())
            ans.output = str(output)
        if as_json:
            emit_json(ans.to_dict())
        else:
            render_tune(ans)

    run_command(body)
