"""Commands on logs: ``info``, ``identify``, ``replay``, ``rmse``, ``report``, ``view``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from quadlog.cli._app import (
    JsonOpt,
    MapOpt,
    MassOpt,
    _emit_json,
    _existing,
    _run,
    _warn,
    app,
    err_console,
)
from quadlog.errors import InvalidValueError


@app.command()
def info(
    log: Annotated[
        Path,
        typer.Argument(
            help="A log: MCAP, ROS 1 bag, rosbag2 directory, PX4 ULog, or quadlog Parquet/CSV.",
            readable=False,
        ),
    ],
    topic_map: MapOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Describe a log: format, topics, counts, duration, the profile it would be read with (and
    why), and the FlightLog columns it can fill.

    Example: quadlog info flight.mcap --json
    """

    def body() -> None:
        from quadlog.io.info import describe_source
        from quadlog.io.profiles import load_map

        tmap = load_map(topic_map) if topic_map is not None else None
        d = describe_source(log, tmap)
        if as_json:
            _emit_json(d)
            return
        t = Table(title=str(log), show_header=False)
        for key in (
            "format",
            "profile",
            "profile_reason",
            "duration_s",
            "n_samples",
            "n_messages",
            "size_bytes",
            "sha256",
        ):
            if key in d:
                t.add_row(key, str(d.get(key)))
        err_console.print(t)
        if d.get("topics"):
            tt = Table("topic", "type", "count")
            for tp in d["topics"]:
                tt.add_row(str(tp["topic"]), str(tp["type"]), str(tp["count"]))
            err_console.print(tt)
        for w in d.get("warnings", []):
            _warn(str(w))
        err_console.print("columns: " + (", ".join(d.get("columns", [])) or "none"), soft_wrap=True)

    _run(body)


def _parse_windows(spec: list[str]) -> tuple[tuple[float, float], ...]:
    out = []
    for w in spec:
        try:
            a, b = (float(x) for x in w.split(":"))
        except ValueError:
            raise InvalidValueError(
                "--window", f"expected START:END in seconds, got {w!r}"
            ) from None
        if not b > a:
            raise InvalidValueError("--window", f"END must be after START, got {w!r}")
        out.append((a, b))
    return tuple(out)


@app.command()
def identify(
    logs: Annotated[
        list[Path], typer.Argument(help="One or more logs of the same vehicle.", readable=False)
    ],
    topic_map: MapOpt = None,
    mass: MassOpt = None,
    wind: Annotated[
        bool, typer.Option("--wind", help="Estimate a constant wind per log jointly with D.")
    ] = False,
    no_bias: Annotated[
        bool, typer.Option("--no-bias", help="No per-axis accelerometer bias term.")
    ] = False,
    model: Annotated[
        str, typer.Option("--model", help="linear, or quadratic (adds PX4/ArduPilot's term).")
    ] = "linear",
    axes: Annotated[str, typer.Option("--axes", help="xy, xyz or auto.")] = "auto",
    loss: Annotated[
        str, typer.Option("--loss", help="l2, or huber (robust to outliers; cvxpy).")
    ] = "l2",
    nonneg: Annotated[bool, typer.Option("--nonneg", help="Constrain d >= 0 (cvxpy).")] = False,
    thrust_source: Annotated[
        str,
        typer.Option(
            "--thrust-source", help="z axis: auto (rotor speeds if logged), rotor_speeds, thrust."
        ),
    ] = "auto",
    min_speed: Annotated[
        float, typer.Option("--min-speed", help="Use samples above this ground speed (m/s).")
    ] = 0.0,
    window: Annotated[
        list[str] | None, typer.Option("--window", help="Time window START:END (s); repeatable.")
    ] = None,
    validate: Annotated[
        list[Path] | None,
        typer.Option("--validate", help="Held-out log(s) of the same vehicle.", readable=False),
    ] = None,
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Write the result as drag.toml.", readable=False),
    ] = None,
    export: Annotated[
        str | None, typer.Option("--export", help="Print autopilot parameters: px4 or ardupilot.")
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Identify the drag matrix D (mass-normalised, 1/s) with 95 % intervals.

    Example: quadlog identify flight.ulg --wind --export px4
    """

    def body() -> None:
        from quadlog.identify import IdentifyOptions
        from quadlog.identify import identify as run_identify
        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.io.ingest import open_log
        from quadlog.io.profiles import load_map

        if export is not None and export not in ("px4", "ardupilot"):
            raise InvalidValueError("--export", f"must be px4 or ardupilot, got {export!r}")
        if mass is not None and not mass > 0:
            raise InvalidValueError("--mass", f"must be a positive number of kg, got {mass}")
        if output is not None:
            check_output_path(output, [*logs, *(validate or []), *_existing(topic_map)])
        tmap = load_map(topic_map) if topic_map is not None else None
        opts = IdentifyOptions(
            axes=axes,
            bias=not no_bias,
            wind=wind,
            model=model,
            min_speed=min_speed,
            windows=_parse_windows(window or []),
            mass=mass,
            loss=loss,
            nonneg=nonneg,
            thrust_source=thrust_source,
        )
        flights = [open_log(p, tmap, mass) for p in logs]
        held = [open_log(p, tmap, mass) for p in (validate or [])]
        res = run_identify(flights, opts, held)
        d = res.to_dict()
        # what a reader found (a truncated file, skipped messages) belongs beside the answer
        d["warnings"] = [
            f"{lg.source}: {w}"
            for lg in flights
            for w in lg.meta.extra.get("reader_warnings") or []
        ] + list(d["warnings"])
        if output is not None:
            with atomic_output(output) as tmp:
                tmp.write_text(res.to_toml())
            d["output"] = str(output)
        if export is not None:
            d["export"] = res.export(export)
        if as_json:
            _emit_json(d)
            return
        t = Table("axis", "d (1/s)", "95 % interval", "R^2", title="drag (mass-normalised)")
        for i in range(3):
            val = d["d"][i]
            if val is None:
                t.add_row("xyz"[i], "not identified", "", "")
                continue
            lo, hi = d["d_ci95"][i]
            r2 = d["r2"][res.fit.axes.index(i)]
            t.add_row("xyz"[i], f"{val:.4f}", f"{lo:.4f} .. {hi:.4f}", f"{r2:.3f}")
        err_console.print(t)
        if d["wind"] is not None:
            w = d["wind"] if isinstance(d["wind"][0], float | None) else d["wind"][0]
            txt = ", ".join("-" if x is None else f"{x:.2f}" for x in w)
            err_console.print(f"wind (NED, m/s): [{txt}]")
        ho = d["validation"].get("holdout")
        if ho:
            r2s = ", ".join("-" if x is None else f"{x:.3f}" for x in ho["r2"])
            err_console.print(f"held-out R^2 ({ho['method']}): {r2s}")
        err_console.print(f"{d['n_samples']} samples; uncertainty: {d['uncertainty']['method']}")
        for w_ in d["warnings"]:
            _warn(str(w_))
        if output is not None:
            err_console.print(f"written: {output}")
        if export is not None:
            sys.stdout.write(d["export"])

    _run(body)


@app.command()
def replay(
    log: Annotated[
        Path, typer.Argument(help="A flight log (any supported format).", readable=False)
    ],
    output: Annotated[
        Path | None,
        typer.Option(
            "-o", "--output", help="Per-step results (.parquet, .csv, ...).", readable=False
        ),
    ] = None,
    drag: Annotated[
        Path | None, typer.Option("--drag", help="drag.toml from quadlog identify.", readable=False)
    ] = None,
    d: Annotated[str | None, typer.Option("--d", help="D as d1,d2,d3 (1/s).")] = None,
    gains: Annotated[
        Path | None, typer.Option("--gains", help="TOML with a [gains] table.", readable=False)
    ] = None,
    preset: Annotated[
        str | None, typer.Option("--preset", help="Gains of a bundled vehicle: 5inch or 6inch.")
    ] = None,
    estimators: Annotated[
        str, typer.Option("--estimators", help="Comma list of adaptive, do, du_do, wso.")
    ] = "adaptive,do,du_do,wso",
    methods: Annotated[
        str, typer.Option("--methods", help="Methods whose desired force to compute (comma list).")
    ] = "baseline,compensation,drag_utilization,adaptive,do,du_do,wso",
    topic_map: MapOpt = None,
    mass: MassOpt = None,
    closed_loop: Annotated[
        bool,
        typer.Option(
            "--closed-loop",
            help="Also fly --methods on the log's reference in the WSO's wind (simulator).",
        ),
    ] = False,
    as_json: JsonOpt = False,
) -> None:
    """Replay a recorded flight through the observers and controllers of the paper.

    Example: quadlog replay flight.ulg --d 0.3,0.3,0 --preset 5inch -o replay.parquet --json
    """

    def body() -> None:
        import numpy as np

        from quadlog.io import write_log
        from quadlog.io.atomic import check_output_path
        from quadlog.io.dragfile import read_drag_toml
        from quadlog.io.ingest import open_log
        from quadlog.io.profiles import load_map
        from quadlog.replay import gains_from_file, gains_from_vehicle
        from quadlog.replay import replay as run_replay
        from quadlog.replay.results import AdaptiveEstimate, WindEstimate

        if output is not None:
            check_output_path(output, [log, *_existing(drag, gains, topic_map)])
        if drag is not None and d is not None:
            raise InvalidValueError("--drag/--d", "give one of them, not both")
        if gains is not None and preset is not None:
            raise InvalidValueError("--gains/--preset", "give one of them, not both")
        if mass is not None and not mass > 0:
            raise InvalidValueError("--mass", f"must be a positive number of kg, got {mass}")
        flight = open_log(log, load_map(topic_map) if topic_map is not None else None, mass)
        if drag is not None:
            dd = read_drag_toml(drag)
        elif d is not None:
            try:
                dd = np.array([float(x) for x in d.split(",")])
            except ValueError:
                raise InvalidValueError(
                    "--d", f"expected three numbers d1,d2,d3, got {d!r}"
                ) from None
            if dd.shape != (3,):
                raise InvalidValueError(
                    "--d", f"D has 3 diagonal entries, got {dd.shape[0]}: {d!r}"
                )
        elif flight.meta.true_d is not None:
            dd = np.asarray(flight.meta.true_d, dtype=float)
        else:
            raise InvalidValueError(str(log), "no D: give --drag drag.toml or --d d1,d2,d3")
        note = None
        if gains is not None:
            g = gains_from_file(str(gains))
        else:
            name = preset or (
                flight.meta.vehicle if flight.meta.vehicle in ("5inch", "6inch") else None
            )
            if name is None:
                name = "5inch"
                note = "no --gains or --preset: the 5-inch gains of the paper's Table I are assumed"
            g = gains_from_vehicle(name)
        res = run_replay(
            flight,
            dd,
            g,
            mass=mass,
            estimators=[e for e in estimators.split(",") if e],
            methods=[m for m in methods.split(",") if m],
        )
        summ = res.summary
        if note:
            summ.warnings.append(note)
        closed = None
        if closed_loop:
            from quadlog.replay import what_if

            if summ.wso is None:
                raise InvalidValueError(
                    "--closed-loop", "needs the WSO's wind estimate: include wso in --estimators"
                )
            closed = what_if(
                flight,
                dd,
                g.vehicle or "5inch",
                mass=mass,
                wind=summ.wso.v_w_hat_mean_last5s,
                methods=[m for m in methods.split(",") if m],
            )
        out = res.to_dict()
        if closed is not None:
            out["closed_loop"] = closed
        if output is not None:
            write_log(res.to_flightlog(flight), output)
            out["output"] = str(output)
        if as_json:
            _emit_json(out)
            return
        t = Table("estimator", "result", title=f"replay of {log}")
        for name_, e in summ.estimators.items():
            if isinstance(e, WindEstimate):
                w = ", ".join(
                    "unobservable" if x is None else f"{x:.2f}" for x in e.v_w_hat_mean_last5s
                )
                t.add_row("wso", f"wind (NED, last 5 s) [{w}] m/s")
                if e.autopilot_wind is not None:
                    a = e.autopilot_wind
                    t.add_row(
                        "",
                        "autopilot wind ["
                        + ", ".join(f"{x:.2f}" for x in a.autopilot_mean)
                        + "], difference ["
                        + ", ".join(f"{x:+.2f}" for x in a.mean_difference)
                        + "]",
                    )
                gc = e.gain_condition
                t.add_row(
                    "",
                    "Theorem 1 gain condition: " + ("holds" if gc.holds else gc.reason or "fails"),
                )
            elif isinstance(e, AdaptiveEstimate):
                t.add_row(
                    "adaptive",
                    "d_hat final ["
                    + ", ".join("-" if x is None else f"{x:.3f}" for x in e.d_hat_final)
                    + "] 1/s",
                )
            else:
                t.add_row(
                    name_,
                    "disturbance (last 5 s) ["
                    + ", ".join(f"{x:.2f}" for x in e.disturbance_mean_last5s)
                    + f"] {e.unit}",
                )
        err_console.print(t)
        if "closed_loop" in out:
            ct = Table("method", "predicted RMSE (m)", title="closed-loop what-if (simulated)")
            for row in out["closed_loop"]["table"]:
                ct.add_row(row["method"], f"{row['rmse_m']:.4f}")
            err_console.print(ct)
            for a_ in out["closed_loop"]["assumptions"]:
                err_console.print(f"assumption: {a_}", soft_wrap=True)
        for w_ in summ.warnings:
            _warn(str(w_))
        if output is not None:
            err_console.print(f"written: {output}")

    _run(body)


@app.command()
def rmse(
    logs: Annotated[
        list[Path], typer.Argument(help="Flight logs (any supported format).", readable=False)
    ],
    group_by: Annotated[
        str, typer.Option("--group-by", help="scenario, vehicle or none.")
    ] = "scenario",
    proposed: Annotated[
        str | None, typer.Option("--proposed", help="Method the improvements are computed for.")
    ] = None,
    start: Annotated[
        float | None, typer.Option("--start", help="Metric window start, s (default: the log's).")
    ] = None,
    topic_map: MapOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """RMSE of the 3-D position error (paper eq. 28) per log, medians per method and the
    improvement of the proposed method over each compared one (paper Fig. 7).

    Example: quadlog rmse runs/*.parquet --group-by scenario --json
    """

    def body() -> None:
        from quadlog.io.ingest import open_log
        from quadlog.io.profiles import load_map
        from quadlog.report import rmse_table

        tmap = load_map(topic_map) if topic_map is not None else None
        table = rmse_table([open_log(p, tmap) for p in logs], group_by, proposed, start)
        d = table.to_dict()
        if as_json:
            _emit_json(d)
            return
        for g in d["groups"]:
            t = Table(
                "method",
                "median RMSE (m)",
                "runs",
                f"{g['proposed'] or '-'} vs it",
                title=f"{group_by}: {g['group']}",
            )
            for m, v in sorted(g["median_rmse_m"].items(), key=lambda kv: kv[1]):
                imp = (g["improvement_percent"] or {}).get(m)
                t.add_row(m, f"{v:.4f}", str(g["runs"][m]), "" if imp is None else f"{imp:+.1f} %")
            err_console.print(t)

    _run(body)


@app.command()
def report(
    inputs: Annotated[
        list[Path], typer.Argument(help="Flight logs (any supported format).", readable=False)
    ],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="The HTML file to write.", readable=False)
    ],
    title: Annotated[str, typer.Option("--title", help="Report title.")] = "quadlog report",
    group_by: Annotated[
        str, typer.Option("--group-by", help="scenario, vehicle or none.")
    ] = "scenario",
    topic_map: MapOpt = None,
    fleet: Annotated[
        Path | None,
        typer.Option("--fleet", help="fleet.parquet from quadlog batch identify.", readable=False),
    ] = None,
) -> None:
    """Write one self-contained HTML report (inline styles and SVG figures, works offline).

    Example: quadlog report runs/*.parquet -o report.html
    """

    def body() -> None:
        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.io.ingest import open_log
        from quadlog.io.profiles import load_map
        from quadlog.report.html import build_report

        check_output_path(output, [*inputs, *_existing(topic_map, fleet)])
        tmap = load_map(topic_map) if topic_map is not None else None
        logs = [open_log(p, tmap) for p in inputs]
        extra = []
        if fleet is not None:
            from quadlog.pipeline.fleet import drift_check, read_fleet
            from quadlog.report.sections import fleet_section

            fleet_rows = read_fleet(fleet)
            extra.append(fleet_section(fleet_rows, drift_check(fleet_rows)))
        html = build_report(
            logs,
            title,
            group_by,
            settings={
                "inputs": [str(p) for p in inputs],
                "group_by": group_by,
                "map": str(topic_map) if topic_map else None,
                "fleet": str(fleet) if fleet else None,
            },
            extra_sections=extra,
        )
        with atomic_output(output) as tmp:
            tmp.write_text(html, encoding="utf-8")
        err_console.print(f"report written: {output}")

    _run(body)


@app.command()
def view(
    logs: Annotated[
        list[Path], typer.Argument(help="Flight logs (any supported format).", readable=False)
    ],
    save: Annotated[
        Path | None,
        typer.Option(
            "--save", help="Write a .rrd file instead of opening the viewer.", readable=False
        ),
    ] = None,
    topic_map: MapOpt = None,
) -> None:
    """Inspect flights in rerun: 3-D paths, vehicle pose and axes, drag and wind arrows, error
    and estimator time series, several logs side by side on one timeline.

    Example: quadlog view wso.parquet du_do.parquet --save flights.rrd
    """

    def body() -> None:
        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.io.ingest import open_log
        from quadlog.io.profiles import load_map
        from quadlog.report.view import record_flights

        if save is not None:
            check_output_path(save, [*logs, *_existing(topic_map)])
            if save.suffix != ".rrd":
                raise InvalidValueError("--save", f"expected a .rrd file, got {save.name!r}")
        tmap = load_map(topic_map) if topic_map is not None else None
        flights = {}
        for p in logs:
            lg = open_log(p, tmap)
            name = lg.meta.method or p.stem
            while name in flights:
                name += "_"
            flights[name] = lg
        if save is None:
            record_flights(flights, spawn=True)
            return
        with atomic_output(save) as tmp:
            rec = record_flights(flights, save=tmp)
            rec.flush()
            rec.disconnect()  # closes the file sink before the rename
        err_console.print(f"recording written: {save}")

    _run(body)
