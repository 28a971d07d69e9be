"""Commands on logs: ``info``, ``identify``, ``replay``, ``rmse``, ``report``, ``view``.

Each parses its options, builds its workflow's request, calls the workflow and renders the
result (:mod:`quadlog.cli.render`); the choices are the workflows'."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer

from quadlog.cli._app import (
    CALIBRATION_OPTIONS,
    AirDensityOpt,
    FlightLogsArg,
    GroupByOpt,
    JsonOpt,
    LogArg,
    LogsArg,
    MapOpt,
    MassOpt,
    app,
    emit_json,
    existing_paths,
    identify_options,
    run_command,
)
from quadlog.errors import InvalidValueError
from quadlog.workflows.requests import (
    DEFAULT_ESTIMATORS,
    DEFAULT_METHODS,
    Autopilot,
    GroupBy,
    IdentifyRequest,
    ReplayThrustSource,
)


def _str(p: Path | None) -> str | None:
    return None if p is None else str(p)


@app.command()
def info(
    log: Annotated[
        Path,
        typer.Argument(
            metavar="LOG",
            help="A log: MCAP, ROS 1 bag, rosbag2 directory, PX4 ULog, ArduPilot .BIN or .tlog, or "
            "quadlog Parquet/CSV.",
            readable=False,
        ),
    ],
    topic_map: MapOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Describe a log: format, topics, counts and the columns it fills.

    Its duration, the profile it would be read with and why, and which FlightLog columns it
    can fill (which are derived, with the reader's warnings).

    Example: quadlog info flight.mcap --json
    """

    def body() -> None:
        from quadlog.cli.render import render_info
        from quadlog.io.info import describe_source
        from quadlog.io.profiles import load_map
        from quadlog.workflows.logs import check_map_applies

        check_map_applies(log, _str(topic_map))
        tmap = load_map(topic_map) if topic_map is not None else None
        d = describe_source(log, tmap)
        if as_json:
            emit_json(d)
        else:
            render_info(d, str(log))

    run_command(body)


@app.command()
@identify_options()
def identify(
    logs: LogsArg,
    topic_map: MapOpt = None,
    validate: Annotated[
        list[Path] | None,
        typer.Option(
            "--validate", metavar="LOG", help="Held-out log(s) of the same vehicle.", readable=False
        ),
    ] = None,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            metavar="FILE",
            help="Write drag.toml (or, with --known-wind, vehicle.toml).",
            readable=False,
        ),
    ] = None,
    export: Annotated[
        Autopilot | None,
        typer.Option("--export", help="Also print autopilot parameters, as quadlog tune does."),
    ] = None,
    air_density: AirDensityOpt = None,
    as_json: JsonOpt = False,
    *,
    request: Callable[[], IdentifyRequest],
) -> None:
    """Identify the drag matrix D with 95 % intervals.

    D is mass-normalised (1/s), its drag force -m R D R^T (v - v_w).
    With --wind a constant wind per log; with --known-wind a calibration on flights of known
    wind (-o vehicle.toml); with --drag vehicle.toml --wind the wind of new flights. A number
    the data do not determine is "not determined" with the reason (null in JSON).

    Example: quadlog identify flight.ulg --wind --export px4
    """

    def body() -> None:
        from quadlog.cli.render import render_identify
        from quadlog.identify.calibrate import ModelWind
        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.workflows.identify import IdentifyAnswer, run_identify
        from quadlog.workflows.logs import open_logs
        from quadlog.workflows.requests import TuneRequest
        from quadlog.workflows.tune import tune_logs

        req = request()
        tune_req = TuneRequest(export, None, air_density) if export is not None else None
        if export is not None and req.kind != "drag":
            raise InvalidValueError(
                "--known-wind/--drag",
                "not combined with --validate, --export, --no-bias, --loss or --nonneg",
            )
        req.check(len(validate or []))
        if req.drag is not None and output is not None:
            raise InvalidValueError("-o", "not with --drag (the model is held, nothing is fitted)")
        if output is not None:
            check_output_path(
                output, [*logs, *(validate or []), *existing_paths(topic_map, req.drag)]
            )
        flights = open_logs(logs, _str(topic_map), req.mass)
        held = open_logs(validate or [], _str(topic_map), req.mass)
        res = run_identify(flights, req, held)
        ans = IdentifyAnswer(res)
        if output is not None:
            assert not isinstance(res, ModelWind)  # refused above: nothing is fitted
            with atomic_output(output) as tmp:
                tmp.write_text(res.to_toml())
            ans.output = str(output)
        if tune_req is not None:
            ans.export = tune_logs(flights, tune_req)
        if as_json:
            emit_json(ans.to_dict())
        else:
            render_identify(ans)

    run_command(body)


@app.command()
def replay(
    log: LogArg,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--output",
            metavar="FILE",
            help="Per-step results (.parquet, .csv, .mcap, .bag).",
            readable=False,
        ),
    ] = None,
    drag: Annotated[
        Path | None,
        typer.Option(
            "--drag",
            metavar="FILE",
            help="drag.toml from quadlog identify, or a calibrated vehicle.toml (the WSO then "
            "runs on its force model and thrust map).",
            readable=False,
        ),
    ] = None,
    d: Annotated[
        str | None, typer.Option("--d", metavar="D1,D2,D3", help="D's diagonal (1/s).")
    ] = None,
    gains: Annotated[
        Path | None,
        typer.Option("--gains", metavar="FILE", help="TOML with a [gains] table.", readable=False),
    ] = None,
    preset: Annotated[
        str | None,
        typer.Option(
            "--preset", metavar="NAME", help="Gains of a bundled vehicle: 5inch or 6inch."
        ),
    ] = None,
    estimators: Annotated[
        str,
        typer.Option(
            "--estimators",
            metavar="LIST",
            help="Comma list of adaptive, do, du_do, wso, px4_drag, ardupilot_drag.",
        ),
    ] = ",".join(DEFAULT_ESTIMATORS),
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            metavar="FILE",
            help="Autopilot parameters for px4_drag/ardupilot_drag, over the log's own.",
            readable=False,
        ),
    ] = None,
    air_density: AirDensityOpt = None,
    methods: Annotated[
        str,
        typer.Option(
            "--methods", metavar="LIST", help="Methods whose desired force to compute (comma list)."
        ),
    ] = ",".join(DEFAULT_METHODS),
    topic_map: MapOpt = None,
    mass: MassOpt = None,
    thrust_source: Annotated[
        ReplayThrustSource,
        typer.Option(
            "--thrust-source",
            help="Applied thrust from: auto (measured rotor speeds, else -acc_z where d3 = 0, "
            "else the command), rotor_speeds, acc_z or command.",
        ),
    ] = ReplayThrustSource.auto,
    closed_loop: Annotated[
        bool,
        typer.Option(
            "--closed-loop",
            help="Also re-fly the log's own method with the vehicle model and, when its RMSE "
            "is within --tolerance of the logged one, rank --methods in the WSO's wind.",
        ),
    ] = False,
    tolerance: Annotated[
        float,
        typer.Option(
            "--tolerance",
            metavar="FRACTION",
            help="--closed-loop: relative RMSE error of the re-flight within which the "
            "methods are ranked (0.3 = 30 %).",
        ),
    ] = 0.3,
    offset_group: Annotated[
        str | None,
        typer.Option(
            "--offset-group",
            metavar="NAME",
            help="With a calibrated --drag vehicle.toml: this flight's offset group (as "
            "identify --drag --wind --offset-group).",
        ),
    ] = None,
    d_hat_bound: Annotated[
        float,
        typer.Option(
            "--d-hat-bound",
            metavar="FACTOR",
            help="An adaptive d_hat beyond this many times the prior D is marked diverged.",
        ),
    ] = 5.0,
    as_json: JsonOpt = False,
) -> None:
    """Replay a flight through the paper's observers and controllers.

    Adaptive d_hat, the WSO's wind, the DO's disturbance, every method's desired force beside
    the applied one; px4_drag / ardupilot_drag replay the autopilots' drag fusion with the
    log's (or --params) parameters and with the recommended ones.

    Example: quadlog replay flight.ulg --d 0.3,0.3,0 --preset 5inch -o replay.parquet --json
    """

    def body() -> None:
        from quadlog.cli.render import render_replay
        from quadlog.io import write_log
        from quadlog.io.atomic import check_output_path
        from quadlog.workflows.logs import open_logs
        from quadlog.workflows.replay import replay_log
        from quadlog.workflows.requests import ReplayRequest, parse_d

        req = ReplayRequest(
            drag=_str(drag),
            d=None if d is None else parse_d(d),
            gains=_str(gains),
            preset=preset,
            estimators=tuple(e for e in estimators.split(",") if e),
            methods=tuple(m for m in methods.split(",") if m),
            params=_str(params),
            air_density=air_density,
            mass=mass,
            thrust_source=thrust_source,
            closed_loop=closed_loop,
            tolerance=tolerance,
            d_hat_bound=d_hat_bound,
            offset_group=offset_group,
        )
        if output is not None:
            check_output_path(output, [log, *existing_paths(drag, gains, topic_map, params)])
        (flight,) = open_logs([log], _str(topic_map), mass)
        ans = replay_log(flight, req)
        if output is not None:
            write_log(ans.result.to_flightlog(flight), output)
            ans.output = str(output)
        if as_json:
            emit_json(ans.to_dict())
        else:
            render_replay(ans, str(log))

    run_command(body)


@app.command()
@identify_options(exclude=CALIBRATION_OPTIONS)
def analyse(
    log: LogArg,
    topic_map: MapOpt = None,
    drag: Annotated[
        Path | None,
        typer.Option(
            "--drag",
            metavar="FILE",
            help="drag.toml (D, 1/s) for the WSO (else the D identified from the log).",
            readable=False,
        ),
    ] = None,
    air_density: AirDensityOpt = None,
    as_json: JsonOpt = False,
    *,
    request: Callable[[], IdentifyRequest],
) -> None:
    """Compare every wind estimate of one flight, with intervals.

    The fitted wind (identify --wind with these options), the WSO, the autopilot's logged
    wind and the replica of its drag fusion, each with its 95 % interval; per pair and
    component "agree", or "disagree by X m/s (beyond both intervals)" with the likely cause
    the data show (an accelerometer offset, an unsettled observer, replica inputs, invalid
    velocity, a small heading span).

    Example: quadlog analyse flight.ulg --json
    """

    def body() -> None:
        from quadlog.cli.render import render_analysis
        from quadlog.identify.dragfile import read_drag_toml
        from quadlog.workflows.analyse import analyse_log
        from quadlog.workflows.logs import open_logs
        from quadlog.workflows.requests import check_air_density

        ident = request()
        ident.check()
        check_air_density(air_density)
        dd = read_drag_toml(drag) if drag is not None else None
        (flight,) = open_logs([log], _str(topic_map), ident.mass)
        an = analyse_log(flight, dd, air_density=air_density, identify=ident)
        if as_json:
            emit_json(an.to_dict())
        else:
            render_analysis(an, str(log))

    run_command(body)


@app.command()
def rmse(
    logs: FlightLogsArg,
    group_by: GroupByOpt = GroupBy.scenario,
    proposed: Annotated[
        str | None,
        typer.Option("--proposed", metavar="METHOD", help="Method the improvements are for."),
    ] = None,
    start: Annotated[
        float | None,
        typer.Option("--start", metavar="S", help="Metric window start, s (default: the log's)."),
    ] = None,
    topic_map: MapOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Tracking RMSE per log, the medians and the improvements.

    The RMSE of the 3-D position error (the paper's eq. 28) per log, the median per method
    over repeats, and the improvement of the proposed method over each compared one, with
    95 % bootstrap intervals paired by seed.

    Example: quadlog rmse runs/*.parquet --group-by scenario --json
    """

    def body() -> None:
        from quadlog.cli.render import render_rmse
        from quadlog.report import rmse_table
        from quadlog.workflows.logs import open_logs

        table = rmse_table(open_logs(logs, _str(topic_map)), group_by.value, proposed, start)
        if as_json:
            emit_json(table.to_dict())
        else:
            render_rmse(table, group_by.value)

    run_command(body)


@app.command()
@identify_options(exclude=CALIBRATION_OPTIONS)
def report(
    inputs: FlightLogsArg,
    output: Annotated[
        Path,
        typer.Option(
            "-o", "--output", metavar="FILE", help="The HTML file to write.", readable=False
        ),
    ],
    title: Annotated[str, typer.Option("--title", help="Report title.")] = "quadlog report",
    group_by: GroupByOpt = GroupBy.scenario,
    topic_map: MapOpt = None,
    fleet: Annotated[
        Path | None,
        typer.Option(
            "--fleet",
            metavar="FILE",
            help="fleet.parquet from quadlog batch identify.",
            readable=False,
        ),
    ] = None,
    report_drag: Annotated[
        Path | None,
        typer.Option(
            "--drag",
            metavar="FILE",
            help="drag.toml (D, 1/s) for the WSO on recorded flights.",
            readable=False,
        ),
    ] = None,
    *,
    request: Callable[[], IdentifyRequest],
) -> None:
    """Write a self-contained HTML report.

    Inline styles and SVG figures: it works offline.
    A recorded flight gets the sections its data allow (data, drag identification with
    identify's options, wind, observers, autopilot tuning, tracking), each missing one named
    with its reason; simulated runs are compared by RMSE per scenario and method. The
    settings block lists every default used, and the identify command that gives the same
    numbers.

    Example: quadlog report flight.ulg -o report.html --wind
    """

    def body() -> None:
        from quadlog.identify.dragfile import read_drag_toml
        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.workflows.logs import open_logs
        from quadlog.workflows.report import prefetch, report_html
        from quadlog.workflows.requests import ReportRequest

        ident = request()
        ident.check()
        req = ReportRequest(ident, _str(report_drag), title=title, group_by=group_by)
        check_output_path(output, [*inputs, *existing_paths(topic_map, fleet, report_drag)])
        if report_drag is not None:
            read_drag_toml(report_drag)  # before any log is read
        prefetch(inputs)  # matplotlib's import and the inputs' SHA-256, beside the reading
        flights = open_logs(inputs, _str(topic_map), ident.mass)
        html = report_html(
            flights,
            req,
            inputs=[str(p) for p in inputs],
            topic_map=_str(topic_map),
            fleet=_str(fleet),
        )
        with atomic_output(output) as tmp:
            tmp.write_text(html, encoding="utf-8")
        from quadlog.cli.render import say

        say(f"report written: {output}")

    run_command(body)


@app.command()
def view(
    logs: FlightLogsArg,
    save: Annotated[
        Path | None,
        typer.Option(
            "--save",
            metavar="FILE.rrd",
            help="Write a .rrd file instead of opening the viewer.",
            readable=False,
        ),
    ] = None,
    topic_map: MapOpt = None,
    drag: Annotated[
        Path | None,
        typer.Option(
            "--drag",
            metavar="FILE",
            help="drag.toml (D, 1/s) for the WSO on recorded flights.",
            readable=False,
        ),
    ] = None,
    estimates: Annotated[
        bool,
        typer.Option(
            "--estimates/--no-estimates",
            help="On recorded flights: identify D and replay the observers for the recording.",
        ),
    ] = True,
) -> None:
    """Inspect flights in the rerun viewer, or save a recording.

    Paths, pose, drag and wind arrows, estimator time series; several logs side by side on
    one timeline. A recorded flight also gets the estimates its data allow: the wind fitted
    with D, the WSO's (with a known D) and the autopilot's, d_hat, the DO's disturbance and
    the drag model's residual.

    Example: quadlog view wso.parquet du_do.parquet --save flights.rrd
    """

    def body() -> None:
        import numpy as np
        from numpy.typing import NDArray

        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.report.view import record_flights, save_recording, viewer_or_error
        from quadlog.workflows.logs import open_logs

        if save is None:
            viewer_or_error()  # no display or no viewer: say so before reading any log
        else:
            check_output_path(save, [*logs, *existing_paths(topic_map)])
            if save.suffix != ".rrd":
                raise InvalidValueError("--save", f"expected a .rrd file, got {save.name!r}")
        dd = None
        if drag is not None:
            from quadlog.identify.dragfile import read_drag_toml

            dd = read_drag_toml(drag)
        flights = {}
        gappy: dict[str, dict[str, NDArray[np.float64]]] = {}
        for p, lg in zip(logs, open_logs(logs, _str(topic_map)), strict=True):
            more: dict[str, NDArray[np.float64]] = {}
            if estimates and lg.meta.method is None:
                from quadlog.model.flightlog import FlightLog
                from quadlog.workflows.analyse import analyse_log

                extra = analyse_log(lg, dd).extra_columns()
                extra = {k: v for k, v in extra.items() if k not in lg}
                # series undefined on some samples (a replica outside the flight) go beside
                # the log: a FlightLog's columns are finite
                more = {k: v for k, v in extra.items() if not np.all(np.isfinite(v))}
                kept = {k: v for k, v in extra.items() if k not in more}
                lg = FlightLog({**lg.to_dict(), **kept}, lg.meta, source=lg.source)
            name = lg.meta.method or p.stem
            while name in flights:
                name += "_"
            flights[name] = lg
            gappy[name] = more
        if save is None:
            record_flights(flights, spawn=True, extras=gappy)
            return
        with atomic_output(save) as tmp:
            save_recording(flights, tmp, extras=gappy, target=save)
        from quadlog.cli.render import say

        say(f"recording written: {save}")

    run_command(body)
