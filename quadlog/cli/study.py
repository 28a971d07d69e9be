"""Studies and batches: ``run``, ``demo``, ``batch identify`` (in process or on Dask)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table
from rich.text import Text

from quadlog.cli._app import (
    AxesOpt,
    JsonOpt,
    MapOpt,
    MassOpt,
    MaxOffsetOpt,
    MaxWindCiOpt,
    MaxWindHOpt,
    MaxWindVOpt,
    MinSpeedOpt,
    NoBiasOpt,
    SchedulerOpt,
    ThrustSourceOpt,
    WindOpt,
    WorkersOpt,
    _emit_json,
    _existing,
    _run,
    _stage_progress,
    _warn,
    app,
    err_console,
    identify_spec,
)
from quadlog.errors import InvalidValueError
from quadlog.model.fleet import FleetRow

batch_app = typer.Typer(
    help="Batches of logs on Dask (in process, local workers or a cluster).", no_args_is_help=True
)
app.add_typer(batch_app, name="batch")


@batch_app.command("identify")
def batch_identify(
    logs: Annotated[list[str], typer.Argument(help="Logs or glob patterns (quoted).")],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="fleet.parquet to write.", readable=False)
    ],
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    wind: WindOpt = False,
    no_bias: NoBiasOpt = False,
    model: Annotated[
        str | None,
        typer.Option(
            "--model",
            help="As identify's: linear (default), quadratic (c_a |u| u_a on the airspeed "
            "norm), rotor or auto (with --known-wind; auto needs two flights, so one log "
            "each fails as its row), or the form of --drag's file.",
        ),
    ] = None,
    known_wind: Annotated[
        str | None,
        typer.Option(
            "--known-wind",
            help="Calibrate each log alone with the wind X,Y,Z (NED, m/s) held (the same for "
            "every log, e.g. 0,0,0 for indoor flights).",
        ),
    ] = None,
    drag: Annotated[
        Path | None,
        typer.Option(
            "--drag",
            help="A calibrated vehicle.toml: with --wind, each log's wind with its model held.",
            readable=False,
        ),
    ] = None,
    wind_window: Annotated[
        float | None,
        typer.Option("--wind-window", help="With --drag: one wind per this many seconds."),
    ] = None,
    axes: AxesOpt = "auto",
    thrust_source: ThrustSourceOpt = "auto",
    min_speed: MinSpeedOpt = 0.0,
    max_wind_horizontal: MaxWindHOpt = 25.0,
    max_wind_vertical: MaxWindVOpt = 5.0,
    max_wind_ci: MaxWindCiOpt = 5.0,
    max_offset: MaxOffsetOpt = 1.5,
    mass: MassOpt = None,
    topic_map: MapOpt = None,
    vehicle: Annotated[
        str | None,
        typer.Option(
            "--vehicle",
            help="The vehicle of every log (else each log says: a ULog's flight controller and "
            "airframe, a map's [vehicle] name); the drift check compares one vehicle's flights.",
        ),
    ] = None,
    replay_gains: Annotated[
        str | None,
        typer.Option(
            "--replay",
            help="Also replay each flight through the WSO with its D: the gains of a bundled "
            "vehicle (5inch, 6inch) or a gains TOML; adds wso_wind_x/y/z.",
        ),
    ] = None,
    strict: Annotated[
        bool,
        typer.Option(
            "--strict",
            help="Exit with code 2 when any log failed (the table is still written, errors "
            "included); the line names the first failed log and how many failed.",
        ),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Identify D for every log: one row per log (errors as rows) and a drift check per vehicle.

    The options and their defaults are those of ``quadlog identify``, and so are the numbers
    (one log at a time); what the data do not determine is empty with the reason in
    ``not_determined`` and the fitted figure in the ``raw_*`` columns.

    A log that cannot be read or fitted becomes a row with its error and the others finish;
    the exit code is 0 unless --strict is given.

    Example: quadlog batch identify "flights/*.ulg" -o fleet.parquet --workers 2 --replay 5inch
    """

    def body() -> None:
        from quadlog.cli.logs import _parse_wind
        from quadlog.io.atomic import check_output_path
        from quadlog.pipeline.executor import dask_client
        from quadlog.pipeline.fleet import (
            check_identify_spec,
            drift_check,
            find_logs,
            run_batch_identify,
            write_fleet,
        )

        spec = identify_spec(
            axes=axes,
            no_bias=no_bias,
            wind=wind,
            model=model,
            min_speed=min_speed,
            thrust_source=thrust_source,
            max_wind_horizontal=max_wind_horizontal,
            max_wind_vertical=max_wind_vertical,
            max_wind_ci=max_wind_ci,
            max_offset=max_offset,
            known_wind=None if known_wind is None else [_parse_wind(known_wind)],
            drag=None if drag is None else os.path.abspath(drag),
            wind_window=wind_window,
        )
        # bad bounds, a bad vehicle.toml or combination are one error here, not one per log
        check_identify_spec(spec)
        if vehicle is not None and not vehicle.strip():
            raise InvalidValueError("--vehicle", "must be a vehicle name, got an empty string")
        check_output_path(output)
        paths = find_logs(logs, Path.cwd())
        check_output_path(output, [*paths, *_existing(topic_map, replay_gains, drag)])
        if topic_map is not None:
            from quadlog.io.profiles import load_map

            load_map(topic_map)  # a bad map is one error here, not one per log
        if replay_gains is not None:
            from quadlog.replay import gains_from_spec

            gains_from_spec(replay_gains)  # likewise bad gains
        with dask_client(workers, scheduler) as client, _stage_progress() as tick:
            rows = run_batch_identify(
                paths,
                spec,
                mass,
                client,
                topic_map=None if topic_map is None else os.path.abspath(topic_map),
                replay_gains=replay_gains
                if replay_gains is None or not replay_gains.endswith(".toml")
                else os.path.abspath(replay_gains),
                progress=tick,
                vehicle=vehicle,
            )
        write_fleet(rows, output)
        drift = drift_check(rows)
        doc = {
            "output": str(output),
            "logs": len(rows),
            "errors": sum(r.get("error") is not None for r in rows),
            "rows": rows,
            "drift": [d_.to_dict() for d_ in drift],
        }
        failed = [r for r in rows if r.get("error") is not None]
        if as_json:
            _emit_json(doc)
        else:
            t = Table("log", "vehicle", "d1", "d2", "error or warnings", title=str(output))
            for r in rows:
                t.add_row(
                    Path(r["log"]).name,
                    str(r.get("vehicle") or "-"),
                    _num(r.get("d1")),
                    _num(r.get("d2")),
                    " | ".join(x for x in (r.get("error"), r.get("warnings")) if x),
                )
            err_console.print(t)
            for d_ in drift:
                if d_.drift:
                    err_console.print(
                        Text.assemble(("drift: ", "yellow"), f"{d_.vehicle} {d_.log}: {d_.detail}")
                    )
        if failed and strict:
            raise InvalidValueError("--strict", _failed_line(failed, len(rows), output))
        if failed and not as_json:
            _warn(
                f"{len(failed)} of {len(rows)} logs failed (their rows say why; --strict "
                f"makes that exit code 2); the table is {output}"
            )

    _run(body)


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.3f}"


def _failed_line(failed: list[FleetRow], n: int, table: Path) -> str:
    first = str(failed[0].get("error"))
    if failed[0]["log"] not in first:
        first = f"{failed[0]['log']}: {first}"
    return f"{len(failed)} of {n} logs failed (all are rows of {table}); the first: {first}"


def _run_pipeline_cli(
    pipeline: str,
    output: Path,
    as_json: bool,
    workers: int | None = None,
    scheduler: str | None = None,
) -> None:
    from quadlog.pipeline import run_pipeline
    from quadlog.pipeline.executor import dask_client

    with dask_client(workers, scheduler) as client, _stage_progress() as tick:
        summary = run_pipeline(pipeline, output, tick, client)
    if as_json:
        _emit_json(summary)
        return
    ran = ", ".join(summary["ran"]) or "nothing (all stages up to date)"
    err_console.print(f"stages run: {ran}")
    if summary["skipped"]:
        err_console.print(f"unchanged, skipped: {', '.join(summary['skipped'])}")
    shown = 20  # a sweep can have hundreds: the first ones, then a count
    for d in summary["diverged"][:shown]:
        at = d["diverged_at_s"]
        when = "" if at is None else f" at t = {at:.2f} s"
        err_console.print(
            Text(
                f"diverged: {d['scenario']} {d['method']} seed {d['seed']}{when}: "
                f"{d['divergence_cause']} (left out of the medians)",
                style="red",
            ),
            soft_wrap=True,
        )
    if len(summary["diverged"]) > shown:
        err_console.print(
            Text(
                f"... and {len(summary['diverged']) - shown} more diverged runs (tables/rmse.json)",
                style="red",
            )
        )
    gap = summary.get("paper_gap")
    if gap is not None:
        for c in gap["closest"]:
            err_console.print(
                f"paper's gap, {', '.join(c['tests'])}: closest in magnitude: "
                f"{c['by_magnitude']} (x{c['by_magnitude_factor']:.2f} off); in ordering: "
                f"{c['by_ordering']} ({c['by_ordering_agreed']} of {c['orderings_total']} "
                f"agreed, {c['by_ordering_contradicted']} contradicted)",
                soft_wrap=True,
            )
        err_console.print(f"paper's gap table: {gap['table']}")
    err_console.print(Text.assemble("report: ", (str(summary["report"]), "bold")))


@app.command()
def run(
    pipeline: Annotated[str, typer.Argument(help="Pipeline TOML file, or a bundled name (paper).")],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Output directory.", readable=False)
    ],
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Run a study defined as data: identification, tests, wind runs, recorded flights
    (a logs table), tables, figures, report.

    Stages whose inputs did not change are skipped on a rerun; with --workers or --scheduler
    every run and every log is a Dask task.

    Example: quadlog run pipelines/paper.toml -o study
    """
    _run(lambda: _run_pipeline_cli(pipeline, output, as_json, workers, scheduler))


@app.command()
def demo(
    output: Annotated[
        Path,
        typer.Option("-o", "--output", help="Directory for the study's results.", readable=False),
    ] = Path("quadlog-demo"),
    as_json: JsonOpt = False,
) -> None:
    """Reproduce the paper's study in simulation (pipelines/paper.toml) and say where the report is.

    Example: quadlog demo -o quadlog-demo
    """
    _run(lambda: _run_pipeline_cli("paper", output, as_json))
