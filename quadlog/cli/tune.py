"""``tune``: drag-fusion parameters for PX4 EKF2 or ArduPilot EKF3 from logs of one vehicle."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.table import Table

from quadlog.cli._app import (
    AirDensityOpt,
    JsonOpt,
    MapOpt,
    _emit_json,
    _existing,
    _run,
    _warn,
    app,
    err_console,
)
from quadlog.errors import InvalidValueError

__all__ = ["autopilot_recommendation", "check_air_density", "tune"]


def _current_params(
    logs: list[Path], autopilot: str, params: Path | None
) -> tuple[dict[str, float], str]:
    """The vehicle's current parameters: from ``--params`` when given, else from the first
    ULog's initial parameters (PX4) or the first DataFlash log's PARM records (ArduPilot);
    empty with the reason when neither exists."""
    from quadlog.io.params import read_params_file, read_ulog_parameters

    if params is not None:
        if not params.is_file():
            raise InvalidValueError("--params", f"{params}: no such file")
        return read_params_file(params), str(params)
    ulogs = [p for p in logs if p.suffix.lower() == ".ulg"]
    if autopilot == "px4" and ulogs:
        return read_ulog_parameters(ulogs[0]), f"{ulogs[0]} (initial parameters)"
    bins = [p for p in logs if p.suffix.lower() == ".bin"]
    if autopilot == "ardupilot" and bins:
        from quadlog.io.params import read_dataflash_parameters

        return read_dataflash_parameters(bins[0]), f"{bins[0]} (PARM records at its start)"
    return {}, "unknown (give --params)"


def check_air_density(rho: float) -> float:
    """``--air-density``: a positive, finite number of kg/m^3 (else a one-line user error)."""
    if not (math.isfinite(rho) and rho > 0):
        raise InvalidValueError("--air-density", f"must be a positive number of kg/m^3, got {rho}")
    return rho


def autopilot_recommendation(
    flights: list[Any],
    logs: list[Path],
    autopilot: str,
    params: Path | None = None,
    air_density: float = 1.225,
) -> dict[str, Any]:
    """Fit, recommend and format: the dict ``tune --json`` prints (``identify --export`` uses
    it too). ``flights`` are the opened FlightLogs of ``logs``. PX4: the estimator the
    vehicle's parameters imply (the ECL model when they have no ``EKF2_MCOEF``)."""
    from quadlog.identify.autopilot import AUTOPILOTS
    from quadlog.identify.autopilot import tune as run_tune
    from quadlog.io.params import format_ardupilot_params, format_param_set, format_qgc_params

    if autopilot not in AUTOPILOTS:
        raise InvalidValueError("--autopilot", f"must be px4 or ardupilot, got {autopilot!r}")
    check_air_density(air_density)
    current, where = _current_params(logs, autopilot, params)
    res = run_tune(flights, autopilot, current, air_density=air_density)
    d = res.to_dict()
    rec = res.recommended()
    d["current_from"] = where
    d["param_set"] = format_param_set(rec)
    d["file_text"] = format_qgc_params(rec) if autopilot == "px4" else format_ardupilot_params(rec)
    return d


@app.command()
def tune(
    logs: Annotated[
        list[Path], typer.Argument(help="One or more logs of the same vehicle.", readable=False)
    ],
    autopilot: Annotated[
        str, typer.Option("--autopilot", help="px4 (EKF2) or ardupilot (EKF3).")
    ] = "px4",
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            help="Current parameters: ArduPilot .param/.parm or QGC .params file.",
            readable=False,
        ),
    ] = None,
    topic_map: MapOpt = None,
    air_density: AirDensityOpt = 1.225,
    output: Annotated[
        Path | None,
        typer.Option(
            "-o", "--output", help="Write the recommendation (.params / .param).", readable=False
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Drag-fusion parameters (MCOEF, BCOEF_X/Y, drag noise) fitted to the autopilot's own
    measurement model, with 95 % intervals; only values the data determine are recommended.

    Example: quadlog tune flight.ulg --autopilot px4 -o drag.params
    """

    def body() -> None:
        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.io.ingest import open_log
        from quadlog.io.profiles import load_map

        if autopilot not in ("px4", "ardupilot"):
            raise InvalidValueError("--autopilot", f"must be px4 or ardupilot, got {autopilot!r}")
        check_air_density(air_density)
        if output is not None:
            check_output_path(output, [*logs, *_existing(topic_map, params)])
        tmap = load_map(topic_map) if topic_map is not None else None
        flights = [open_log(p, tmap) for p in logs]
        d = autopilot_recommendation(flights, logs, autopilot, params, air_density)
        if output is not None:
            with atomic_output(output) as tmp:
                tmp.write_text(d["file_text"])
            d["output"] = str(output)
        if as_json:
            _emit_json(d)
            return
        t = Table("parameter", "current", "recommended", "95 % interval", "action", title=autopilot)
        for r in d["parameters"]:
            ci = r["ci95"]
            t.add_row(
                r["name"],
                "-" if r["current"] is None else f"{r['current']:.4g}",
                "-" if r["recommended"] is None else f"{r['recommended']:.4g}",
                "" if ci is None else f"{ci[0]:.4g} .. {ci[1]:.4g}",
                r["action"],
            )
        err_console.print(t)
        for r in d["parameters"]:
            err_console.print(f"{r['name']}: {r['action']}: {r['reason']}", soft_wrap=True)
        m = d["model"]
        r2 = ", ".join(f"{x:.3f}" for x in m["r2"])
        err_console.print(
            f"{d['estimator_model']} at {d['air_density_kg_m3']:g} kg/m^3; {m['n_samples']} "
            f"samples; R^2 (x, y): {r2}; current values: {d['current_from']}",
            soft_wrap=True,
        )
        for w in d["warnings"]:
            _warn(str(w))
        if output is not None:
            err_console.print(f"written: {output}")
        sys.stdout.write(d["param_set"])

    _run(body)
