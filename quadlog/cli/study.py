"""Studies and batches: ``run``, ``demo``, ``batch identify`` (in process or on Dask)."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Annotated

import typer

from quadlog.cli._app import (
    JsonOpt,
    MapOpt,
    SchedulerOpt,
    WorkersOpt,
    app,
    emit_json,
    existing_paths,
    identify_options,
    run_command,
    stage_progress,
    warn,
)
from quadlog.errors import InvalidValueError
from quadlog.model.fleet import FleetRow
from quadlog.workflows.requests import IdentifyRequest

batch_app = typer.Typer(
    help="Batches of logs on Dask (in process or on a cluster).", no_args_is_help=True
)
app.add_typer(batch_app, name="batch")


@batch_app.command("identify")
@identify_options()
def batch_identify(
    logs: Annotated[
        list[str], typer.Argument(metavar="LOG", help="Logs or glob patterns (quoted).")
    ],
    output: Annotated[
        Path,
        typer.Option(
            "-o", "--output", metavar="FILE", help="fleet.parquet to write.", readable=False
        ),
    ],
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    topic_map: MapOpt = None,
    vehicle: Annotated[
        str | None,
        typer.Option(
            "--vehicle",
            metavar="NAME",
            help="The vehicle of every log (else each log says: a ULog's flight controller and "
            "airframe, a map's [vehicle] name); the drift check compares one vehicle's flights.",
        ),
    ] = None,
    replay_gains: Annotated[
        str | None,
        typer.Option(
            "--replay",
            metavar="GAINS",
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
    *,
    request: Callable[[], IdentifyRequest],
) -> None:
    """Identify D for every log, one table row per log.

    On Dask (in this process, local workers or a cluster).
    The options, their defaults and the numbers are those of quadlog identify, one log at a
    time (--known-wind: each log calibrated alone with that wind held); what the data do not
    determine is empty with the reason in not_determined and the fitted figure in the raw_*
    columns. A log that cannot be read or fitted becomes a row with its error and the others
    finish; the exit code is 0 unless --strict is given.

    Example: quadlog batch identify "flights/*.ulg" -o fleet.parquet --workers 2 --replay 5inch
    """

    def body() -> None:
        from quadlog.cli.render import render_batch
        from quadlog.io.atomic import check_output_path
        from quadlog.io.fleet import write_fleet
        from quadlog.model.fleet import drift_check
        from quadlog.pipeline.executor import dask_client
        from quadlog.pipeline.fleet import find_logs, run_batch_identify
        from quadlog.workflows.identify import check_drag_file

        req = request()
        if len(req.known_wind) > 1:
            raise InvalidValueError(
                "--known-wind", "a batch calibrates each log alone: give one wind for all logs"
            )
        # bad bounds, a bad vehicle.toml or combination are one error here, not one per log
        req.check()
        check_drag_file(req)
        if vehicle is not None and not vehicle.strip():
            raise InvalidValueError("--vehicle", "must be a vehicle name, got an empty string")
        check_output_path(output)
        paths = find_logs(logs, Path.cwd())
        check_output_path(output, [*paths, *existing_paths(topic_map, replay_gains, req.drag)])
        if topic_map is not None:
            from quadlog.io.profiles import load_map

            load_map(topic_map)  # a bad map is one error here, not one per log
        if replay_gains is not None:
            from quadlog.replay import gains_from_spec

            gains_from_spec(replay_gains)  # likewise bad gains
        with dask_client(workers, scheduler) as client, stage_progress() as tick:
            rows = run_batch_identify(
                paths,
                req,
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
            emit_json(doc)
        else:
            render_batch(rows, drift, str(output))
        if failed and strict:
            raise InvalidValueError("--strict", _failed_line(failed, len(rows), output))
        if failed and not as_json:
            warn(
                f"{len(failed)} of {len(rows)} logs failed (their rows say why; --strict "
                f"makes that exit code 2); the table is {output}"
            )

    run_command(body)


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
    from quadlog.cli.render import render_pipeline
    from quadlog.pipeline import run_pipeline
    from quadlog.pipeline.executor import dask_client

    with dask_client(workers, scheduler) as client, stage_progress() as tick:
        summary = run_pipeline(pipeline, output, tick, client)
    if as_json:
        emit_json(summary)
    else:
        render_pipeline(summary)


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
    """Run a study defined as data (a pipeline TOML).

    Identification, tests, wind runs, recorded flights (a logs table), tables, figures,
    report.

    Stages whose inputs did not change are skipped on a rerun; with --workers or --scheduler
    every run and every log is a Dask task.

    Example: quadlog run pipelines/paper.toml -o study
    """
    run_command(lambda: _run_pipeline_cli(pipeline, output, as_json, workers, scheduler))


@app.command()
def demo(
    output: Annotated[
        Path,
        typer.Option("-o", "--output", help="Directory for the study's results.", readable=False),
    ] = Path("quadlog-demo"),
    as_json: JsonOpt = False,
) -> None:
    """Reproduce the paper's study in simulation.

    Runs pipelines/paper.toml and says where the report is.

    Example: quadlog demo -o quadlog-demo
    """
    run_command(lambda: _run_pipeline_cli("paper", output, as_json))
