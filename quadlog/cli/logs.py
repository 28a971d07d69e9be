"""Commands on logs: ``info``, ``identify``, ``replay``, ``rmse``, ``report``, ``view``."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.table import Table

from quadlog.cli._app import (
    AirDensityOpt,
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
    ThrustSourceOpt,
    WindOpt,
    _emit_json,
    _existing,
    _run,
    _warn,
    app,
    err_console,
    identify_spec,
)
from quadlog.errors import InvalidValueError

if TYPE_CHECKING:
    from quadlog.replay.whatif import WhatIf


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


def _parse_wind(w: str) -> tuple[float, float, float]:
    try:
        vals = [float(x) for x in w.split(",")]
    except ValueError:
        vals = []
    if len(vals) != 3 or not all(math.isfinite(x) for x in vals):
        raise InvalidValueError("--known-wind", f"expected X,Y,Z in m/s (NED), got {w!r}")
    return (vals[0], vals[1], vals[2])


def _print_model_result(kind: str, res: Any, output: Path | None, as_json: bool) -> None:
    """``identify`` with the drag-model family: a calibration (``--known-wind``, written to
    ``-o vehicle.toml``) or the wind with a calibrated model (``--drag vehicle.toml
    --wind``), as JSON or on the console."""
    from quadlog.io.atomic import atomic_output

    d = res.to_dict()
    if kind == "calibration" and output is not None:
        with atomic_output(output) as tmp:
            tmp.write_text(res.to_toml())
        d["output"] = str(output)
    drag = None if kind == "calibration" else res.model_file
    if as_json:
        _emit_json(d)
        return
    if drag is None:
        t = Table(
            "axis", "d (1/s)", "c (1/m)", "offset (m/s^2)", title=f"{d['model']['form']} model"
        )
        for i in range(3):
            if d["d"][i] is None:
                continue
            c = d["c"][i]
            t.add_row(
                "xyz"[i],
                f"{d['d'][i]:.4f}",
                "-" if c is None else f"{c:.4f}",
                "-" if d["offset"][i] is None else f"{d['offset'][i]:.3f}",
            )
        err_console.print(t)
        if d.get("rotor_input"):
            err_console.print(f"rotor form fed by {d['rotor_input']}", soft_wrap=True)
        tm = d.get("thrust_map")
        if tm is not None and tm["kind"] == "airspeed":
            lo, hi = tm["k_u_ci95"]
            err_console.print(
                f"thrust map k_T (1 + k_u |u|) T: k_T {tm['k_T']:.5g}, k_u {tm['k_u']:.5f} "
                f"1/(m/s) (95 % {lo:.5f} .. {hi:.5f})",
                soft_wrap=True,
            )
        if d["selection"] is not None:
            for f, v in d["selection"]["mean_heldout_rms"].items():
                err_console.print(f"held-out RMS {f}: {v:.4f} m/s^2")
    else:
        rin = d.get("rotor_input")
        for r_ in rin if isinstance(rin, list) else [rin]:
            if r_:
                err_console.print(f"rotor form fed by {r_}", soft_wrap=True)
        for w_ in d["windows"] if isinstance(d["windows"][0], dict) else d["windows"][0]:
            if w_["wind"] is None:
                err_console.print(
                    f"wind t {w_['t'][0]:.1f}-{w_['t'][1]:.1f} s: not determined "
                    f"({w_['not_determined']})"
                )
            else:
                txt = ", ".join("-" if x is None else f"{x:.2f}" for x in w_["wind"])
                err_console.print(f"wind t {w_['t'][0]:.1f}-{w_['t'][1]:.1f} s (NED, m/s): [{txt}]")
    for w_ in d["warnings"]:
        _warn(str(w_))
    if output is not None:
        err_console.print(f"written: {output}")


@app.command()
def identify(
    logs: Annotated[
        list[Path], typer.Argument(help="One or more logs of the same vehicle.", readable=False)
    ],
    topic_map: MapOpt = None,
    mass: MassOpt = None,
    wind: WindOpt = False,
    no_bias: NoBiasOpt = False,
    model: Annotated[
        str | None,
        typer.Option(
            "--model",
            help="linear (default), quadratic (adds the bluff-body term), rotor (rotor-speed "
            "scaled; with --known-wind) or auto (leave-one-flight-out selection; with "
            "--known-wind).",
        ),
    ] = None,
    known_wind: Annotated[
        list[str] | None,
        typer.Option(
            "--known-wind",
            help="Calibration: the wind X,Y,Z (NED, m/s) held during the fit; once for all logs "
            "or once per log in order (0,0,0 for calm or indoor flights).",
        ),
    ] = None,
    drag: Annotated[
        Path | None,
        typer.Option(
            "--drag",
            help="A calibrated vehicle.toml: with --wind, fit only the wind.",
            readable=False,
        ),
    ] = None,
    wind_window: Annotated[
        float | None,
        typer.Option("--wind-window", help="With --drag: one wind per this many seconds."),
    ] = None,
    thrust_map: Annotated[
        str,
        typer.Option(
            "--thrust-map",
            help="With --known-wind: the z axis's thrust map, scale (k_T T) or airspeed "
            "(k_T (1 + k_u |u|) T).",
        ),
    ] = "scale",
    thrust_model_factor: Annotated[
        float,
        typer.Option(
            "--thrust-model-factor",
            help="--model rotor from motor commands x (no rotor speeds): thrust ~ (1-f) x + "
            "f x^2 (PX4's THR_MDL_FAC); 0 for PX4's actuator_motors (already thrust).",
        ),
    ] = 0.0,
    axes: AxesOpt = "auto",
    loss: Annotated[
        str, typer.Option("--loss", help="l2, or huber (robust to outliers; cvxpy).")
    ] = "l2",
    nonneg: Annotated[bool, typer.Option("--nonneg", help="Constrain d >= 0 (cvxpy).")] = False,
    thrust_source: ThrustSourceOpt = "auto",
    min_speed: MinSpeedOpt = 0.0,
    max_wind_horizontal: MaxWindHOpt = 25.0,
    max_wind_vertical: MaxWindVOpt = 5.0,
    max_wind_ci: MaxWindCiOpt = 5.0,
    max_offset: MaxOffsetOpt = 1.5,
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
        str | None,
        typer.Option(
            "--export", help="Print autopilot parameters (as quadlog tune): px4 or ardupilot."
        ),
    ] = None,
    air_density: AirDensityOpt = 1.225,
    as_json: JsonOpt = False,
) -> None:
    """Identify the drag matrix D (mass-normalised, 1/s) with 95 % intervals.

    Example: quadlog identify flight.ulg --wind --export px4
    """

    def body() -> None:
        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.io.ingest import open_log
        from quadlog.io.profiles import load_map
        from quadlog.pipeline.fleet import run_identify

        if export is not None and export not in ("px4", "ardupilot"):
            raise InvalidValueError("--export", f"must be px4 or ardupilot, got {export!r}")
        if export is not None:
            from quadlog.cli.tune import check_air_density

            check_air_density(air_density)
        if mass is not None and not mass > 0:
            raise InvalidValueError("--mass", f"must be a positive number of kg, got {mass}")
        if output is not None:
            check_output_path(output, [*logs, *(validate or []), *_existing(topic_map, drag)])
        tmap = load_map(topic_map) if topic_map is not None else None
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
            known_wind=[_parse_wind(w) for w in known_wind or []],
            drag=None if drag is None else str(drag),
            wind_window=wind_window,
            thrust_map=thrust_map,
            thrust_model_factor=thrust_model_factor,
        )
        spec.update(
            {"windows": _parse_windows(window or []), "mass": mass, "loss": loss, "nonneg": nonneg}
        )
        family = drag is not None or bool(known_wind) or model in ("rotor", "auto")
        if family and export is not None:
            raise InvalidValueError(
                "--known-wind/--drag",
                "not combined with --validate, --export, --no-bias, --loss or --nonneg",
            )
        if drag is not None and output is not None:
            raise InvalidValueError("-o", "not with --drag (the model is held, nothing is fitted)")
        flights = [open_log(p, tmap, mass) for p in logs]
        held = [open_log(p, tmap, mass) for p in (validate or [])]
        kind, res = run_identify(flights, spec, held)
        if kind != "drag":
            _print_model_result(kind, res, output, as_json)
            return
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
            from quadlog.cli.tune import autopilot_recommendation

            rec = autopilot_recommendation(flights, logs, export, air_density=air_density)
            d["export"] = rec["param_set"]
            d["export_parameters"] = rec["parameters"]
            d["warnings"] = list(d["warnings"]) + list(rec["warnings"])
        if as_json:
            _emit_json(d)
            return
        t = Table("axis", "d (1/s)", "95 % interval", "R^2", title="drag (mass-normalised)")
        why = d["not_determined"]
        for i in range(3):
            val = d["d"][i]
            if val is None:
                fitted = i in res.fit.axes
                t.add_row("xyz"[i], "not determined" if fitted else "not identified", "", "")
                continue
            lo, hi = d["d_ci95"][i]
            r2 = d["r2"][res.fit.axes.index(i)]
            t.add_row("xyz"[i], f"{val:.4f}", f"{lo:.4f} .. {hi:.4f}", f"{r2:.3f}")
        err_console.print(t)
        if d["wind"] is not None:
            rows = d["wind"] if len(res.fit.log_names) > 1 else [d["wind"]]
            for k, w in enumerate(rows):
                txt = ", ".join("not determined" if x is None else f"{x:.2f}" for x in w)
                who = f" {res.sources[k]}" if len(rows) > 1 else ""
                err_console.print(f"wind{who} (NED, m/s): [{txt}]", soft_wrap=True)
        for key, reason in why.items():
            err_console.print(f"{key} not determined: {reason}", soft_wrap=True)
        for line in _identify_headlines(d):
            err_console.print(line, soft_wrap=True)
        err_console.print(f"{d['n_samples']} samples; uncertainty: {d['uncertainty']['method']}")
        for w_ in [*d["warnings"], *_quadratic_warnings(d)]:
            _warn(str(w_))
        if output is not None:
            err_console.print(f"written: {output}")
        if export is not None:
            sys.stdout.write(d["export"])

    _run(body)


def _fmt_r2(r2: list[float | None] | None) -> str:
    return ", ".join("-" if x is None else f"{x:.3f}" for x in (r2 or []))


def _identify_headlines(d: dict[str, Any]) -> list[str]:
    """The lines under identify's table: the quadratic term and every held-out score of the
    JSON (the time split of one log, each ``--validate`` log)."""
    out = []
    quad = d.get("quadratic")
    if quad:
        txt = ", ".join(f"{k} {'-' if v is None else f'{v:.3e}'}" for k, v in sorted(quad.items()))
        out.append(f"quadratic drag c_a |u| u_a (1/m): {txt}")
    val = d.get("validation") or {}
    ho = val.get("holdout")
    if ho:
        out.append(f"held-out R^2 ({ho['method']}): {_fmt_r2(ho.get('r2'))}")
    for v in val.get("logs") or []:
        if v.get("error"):
            out.append(f"held-out {v['source']}: {v['error']}")
        else:
            out.append(f"held-out R^2 {v['source']} ({v['method']}): {_fmt_r2(v.get('r2'))}")
    return out


def _quadratic_warnings(d: dict[str, Any]) -> list[str]:
    """A negative quadratic coefficient is drag that pushes: not physical, a sign of a model
    that does not fit (or of too little speed range to separate the two terms)."""
    quad = d.get("quadratic") or {}
    return [
        f"quadratic coefficient {k} = {v:.3e} 1/m is negative (drag cannot push): not a "
        "physical coefficient; do not use it as an autopilot parameter"
        for k, v in sorted(quad.items())
        if v is not None and v < 0
    ]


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
        Path | None,
        typer.Option(
            "--drag",
            help="drag.toml from quadlog identify, or a calibrated vehicle.toml (the WSO then "
            "runs on its force model and thrust map).",
            readable=False,
        ),
    ] = None,
    d: Annotated[str | None, typer.Option("--d", help="D as d1,d2,d3 (1/s).")] = None,
    gains: Annotated[
        Path | None, typer.Option("--gains", help="TOML with a [gains] table.", readable=False)
    ] = None,
    preset: Annotated[
        str | None, typer.Option("--preset", help="Gains of a bundled vehicle: 5inch or 6inch.")
    ] = None,
    estimators: Annotated[
        str,
        typer.Option(
            "--estimators",
            help="Comma list of adaptive, do, du_do, wso, px4_drag, ardupilot_drag.",
        ),
    ] = "adaptive,do,du_do,wso",
    params: Annotated[
        Path | None,
        typer.Option(
            "--params",
            help="Autopilot parameters for px4_drag/ardupilot_drag (default: the ULog's own).",
            readable=False,
        ),
    ] = None,
    air_density: AirDensityOpt = 1.225,
    methods: Annotated[
        str, typer.Option("--methods", help="Methods whose desired force to compute (comma list).")
    ] = "baseline,compensation,drag_utilization,adaptive,do,du_do,wso",
    topic_map: MapOpt = None,
    mass: MassOpt = None,
    thrust_source: Annotated[
        str,
        typer.Option(
            "--thrust-source",
            help="Applied thrust from: auto (measured rotor speeds, else -acc_z where d3 = 0, "
            "else the command), rotor_speeds, acc_z or command.",
        ),
    ] = "auto",
    closed_loop: Annotated[
        bool,
        typer.Option(
            "--closed-loop",
            help="Also re-fly the log's own method with the vehicle model (simulator) and, "
            "when its RMSE is within --tolerance of the logged one, rank --methods on the "
            "log's reference in the WSO's wind.",
        ),
    ] = False,
    tolerance: Annotated[
        float,
        typer.Option(
            "--tolerance",
            help="--closed-loop: relative RMSE error of the re-flight within which the "
            "methods are ranked (0.3 = 30 %).",
        ),
    ] = 0.3,
    d_hat_bound: Annotated[
        float,
        typer.Option(
            "--d-hat-bound",
            help="An adaptive d_hat beyond this many times the prior D is marked diverged.",
        ),
    ] = 5.0,
    as_json: JsonOpt = False,
) -> None:
    """Replay a recorded flight through the observers and controllers of the paper.

    Example: quadlog replay flight.ulg --d 0.3,0.3,0 --preset 5inch -o replay.parquet --json
    """

    def body() -> None:
        import numpy as np

        from quadlog.identify.dragfile import read_drag_model
        from quadlog.io import write_log
        from quadlog.io.atomic import check_output_path
        from quadlog.io.ingest import open_log
        from quadlog.io.profiles import load_map
        from quadlog.replay import DRAG_ESTIMATORS, gains_from_file, gains_from_vehicle
        from quadlog.replay import replay as run_replay
        from quadlog.replay.results import AdaptiveEstimate, DragFusionEstimate, WindEstimate

        if output is not None:
            check_output_path(output, [log, *_existing(drag, gains, topic_map, params)])
        if drag is not None and d is not None:
            raise InvalidValueError("--drag/--d", "give one of them, not both")
        if gains is not None and preset is not None:
            raise InvalidValueError("--gains/--preset", "give one of them, not both")
        if mass is not None and not mass > 0:
            raise InvalidValueError("--mass", f"must be a positive number of kg, got {mass}")
        from quadlog.cli.tune import check_air_density

        check_air_density(air_density)
        flight = open_log(log, load_map(topic_map) if topic_map is not None else None, mass)
        est_list = [e for e in estimators.split(",") if e]
        method_list = [m for m in methods.split(",") if m]
        drag_params = None
        drag_from = None
        wanted = [e for e in est_list if e in DRAG_ESTIMATORS]
        if wanted:  # a ULog's own parameters, and those of --params over them
            from quadlog.cli.tune import _current_params

            drag_params, drag_from = _current_params([log], "px4", None)
            if params is not None:
                more, where = _current_params([log], "ardupilot", params)
                drag_params = {**drag_params, **more}
                drag_from = where if not drag_params else f"{drag_from}; {where}"
        model = None
        thr_in = None
        model_mass = None
        if drag is not None:
            model, thr_in, model_mass, _ = read_drag_model(drag)
            dd = np.clip(model.d, 0.0, None)
            if not model.theta_names:  # an old drag.toml: the paper's linear D only
                model = None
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
        elif est_list and all(e in DRAG_ESTIMATORS for e in est_list):
            dd = np.zeros(3)  # the drag-fusion replicas need no D (nor any desired force)
            method_list = []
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
            estimators=est_list,
            methods=method_list,
            model=model,
            thrust_input=thr_in,
            drag_params=drag_params,
            thrust_source=thrust_source,
            air_density=air_density,
            d_hat_bound=d_hat_bound,
        )
        summ = res.summary
        if note and method_list:
            summ.warnings.append(note)
        if drag_from is not None:
            summ.warnings.append(f"drag-fusion parameters from: {drag_from}")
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
                mass=mass if mass is not None else model_mass,
                wind=summ.wso,
                methods=[m for m in methods.split(",") if m],
                model=model,
                tolerance=tolerance,
                d_hat_bound=d_hat_bound,
            )
        out = res.to_dict()
        if closed is not None:
            out["closed_loop"] = closed.to_dict()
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
                    f"{x:.2f}" if x is not None else "not determined" if ok else "unobservable"
                    for x, ok in zip(e.v_w_hat_mean_last5s, e.observable.world, strict=True)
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
                t.add_row(
                    "",
                    "time constant 1/(L d) ["
                    + ", ".join("-" if x is None else f"{x:.1f}" for x in e.time_constant_s)
                    + "] s"
                    + (
                        ""
                        if e.unsettled_fraction is None
                        else f"; still unsettled at the end: {100 * e.unsettled_fraction:.1f} %"
                    ),
                )
            elif isinstance(e, DragFusionEstimate):
                runs = [("current parameters", e)]
                if e.recommended is not None:
                    runs.append(("recommended parameters", e.recommended.estimate))
                for k_, (what, r_) in enumerate(runs):
                    w = ", ".join(f"{x:.2f}" for x in r_.v_w_hat_mean_last5s)
                    b_ = r_.accel_bias_last5s
                    t.add_row(
                        name_ if k_ == 0 else "",
                        f"{r_.model}, {what}: wind (N, E, last 5 s) [{w}] m/s"
                        + (
                            ""
                            if b_ is None
                            else "; accelerometer bias (body x, y) ["
                            + ", ".join(f"{x:+.3f}" for x in b_)
                            + "] m/s^2"
                        ),
                    )
                    refs = []
                    if r_.autopilot_wind is not None:
                        a_w = r_.autopilot_wind
                        refs.append(("logged autopilot", a_w.autopilot_mean, a_w.rms_difference))
                    if r_.wso_wind is not None:
                        refs.append(("WSO", r_.wso_wind.wso_mean, r_.wso_wind.rms_difference))
                    for ref, ref_mean, rms in refs:
                        t.add_row(
                            "",
                            f"  {ref} wind ["
                            + ", ".join(f"{x:.2f}" for x in ref_mean)
                            + "], RMS difference ["
                            + ", ".join(f"{x:.2f}" for x in rms)
                            + "] m/s (second half)",
                        )
                if e.recommended is not None:
                    for n_ in e.recommended.notes:
                        t.add_row("", f"  recommended run: {n_}")
                elif e.recommended_why is not None:
                    t.add_row("", e.recommended_why)
            elif isinstance(e, AdaptiveEstimate):
                t.add_row(
                    "adaptive",
                    "d_hat final ["
                    + ", ".join("-" if x is None else f"{x:.3f}" for x in e.d_hat_final)
                    + "] 1/s"
                    + (f"; DIVERGED ({', '.join(e.diverged_axes)})" if e.diverged else ""),
                )
            else:
                t.add_row(
                    name_,
                    "disturbance (last 5 s) ["
                    + ", ".join(f"{x:.2f}" for x in e.disturbance_mean_last5s)
                    + f"] {e.unit}",
                )
            if isinstance(e, DragFusionEstimate):
                continue  # a replica's convergence is its RMS difference to the logged wind
            conv = e.convergence_time_s
            t.add_row(
                "",
                "converged after ["
                + ", ".join("not" if x is None else f"{x:.1f}" for x in conv)
                + "] s",
            )
        err_console.print(t)
        if summ.thrust is not None:
            err_console.print(f"thrust ({summ.thrust_source}): {summ.thrust}", soft_wrap=True)
        if closed is not None:
            _print_what_if(closed)
        for w_ in summ.warnings:
            _warn(str(w_))
        if output is not None:
            err_console.print(f"written: {output}")

    _run(body)


def _print_what_if(closed: WhatIf) -> None:
    """The checked what-if on the console: the re-flight against the log, then the ranking
    (or why there is none)."""
    c = closed.check
    pred, rel, rng = c.predicted_rmse_m, c.relative_error, c.predicted_range_m
    ck = Table("", "logged", "re-flown (simulated)", title=f"check: {c.method} re-flown")
    ck.add_row(
        "RMSE (m)",
        f"{c.logged_rmse_m:.4f}",
        "diverged"
        if pred is None or rel is None or rng is None
        else f"{pred:.4f} ({100 * rel:+.0f} %, range {rng[0]:.4f}-{rng[1]:.4f})",
    )
    for b in c.error_spectrum:
        lo, pr = b.logged_rms_m, b.predicted_rms_m
        ck.add_row(
            f"error {b.band_hz[0]:g}-{b.band_hz[1]:g} Hz (m)",
            "-" if lo is None else f"{lo:.4f}",
            "-" if pr is None else f"{pr:.4f}",
        )
    err_console.print(ck)
    err_console.print(f"method: {c.method} ({c.method_from})", soft_wrap=True)
    for z in closed.wind_zeroed:
        err_console.print(f"wind {z['axis']} set to 0: {z['reason']}", soft_wrap=True)
    if closed.table is not None:
        ct = Table("method", "predicted RMSE (m)", title="closed-loop what-if (simulated)")
        for row in closed.table:
            v_ = row.rmse_m
            ct.add_row(row.method, "diverged" if v_ is None else f"{v_:.4f}")
        err_console.print(ct)
    if closed.reason is not None:
        _warn(f"no ranking: {closed.reason}")
    for a_ in closed.assumptions:
        err_console.print(f"assumption: {a_}", soft_wrap=True)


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
        if as_json:
            _emit_json(table.to_dict())
            return
        from quadlog.report.claims import bootstrap_text, improvement_text, summary_line
        from quadlog.report.figures import method_label

        for g in table.groups:
            t = Table(
                "method",
                "median RMSE (m)",
                "95 % interval",
                "runs",
                f"{method_label(g.proposed) if g.proposed else '-'} vs it [95 %]",
                title=f"{group_by}: {g.group}",
            )
            imp_ci = g.intervals.improvement_ci95 or {}
            dist = g.intervals.improvement_distinguishable or {}
            for m, v in sorted(g.median_rmse_m.items(), key=lambda kv: kv[1]):
                imp = (g.improvement_percent or {}).get(m)
                ci = g.intervals.median_rmse_ci95.get(m)
                t.add_row(
                    method_label(m),
                    f"{v:.4f}",
                    "-" if ci is None else f"{ci[0]:.4f} .. {ci[1]:.4f}",
                    str(g.runs[m]),
                    improvement_text(imp, imp_ci.get(m), dist.get(m)),
                )
            for m, n in sorted(g.diverged.items()):
                if n and m not in g.median_rmse_m:
                    t.add_row(method_label(m), "diverged", "-", "0", "")
            err_console.print(t)
            err_console.print(summary_line(g, group_by), soft_wrap=True)
            err_console.print(bootstrap_text(g.intervals.bootstrap), soft_wrap=True)
            for m, n in sorted(g.diverged.items()):
                if n:
                    _warn(f"{m}: {n} run(s) diverged, left out of the median")
        for row in table.rows:
            if row.diverged:
                _warn(f"{row.log}: {row.rmse_reason}")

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
    drag: Annotated[
        Path | None,
        typer.Option(
            "--drag", help="drag.toml (D, 1/s) for the WSO on recorded flights.", readable=False
        ),
    ] = None,
) -> None:
    """Write one self-contained HTML report (inline styles and SVG figures, works offline).

    A recorded flight (a log that is no simulated run of a method) gets the sections its data
    allow: data, drag identification, wind, observers, tracking; each missing one says why.
    Simulated runs are compared by RMSE per scenario and method.

    Example: quadlog report flight.ulg -o report.html --drag vehicle.toml
    """

    def body() -> None:
        from quadlog.identify.dragfile import read_drag_toml
        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.io.ingest import open_log
        from quadlog.io.profiles import load_map
        from quadlog.pipeline.logreport import report_blocks
        from quadlog.report.html import build_report

        check_output_path(output, [*inputs, *_existing(topic_map, fleet, drag)])
        dd = read_drag_toml(drag) if drag is not None else None  # before any log is read
        tmap = load_map(topic_map) if topic_map is not None else None
        logs = [open_log(p, tmap) for p in inputs]
        recorded = [lg for lg in logs if lg.meta.method is None]
        blocks = report_blocks(recorded, dd)
        if not blocks and not any(lg.has("p_d") for lg in logs) and fleet is None:
            raise InvalidValueError(
                str(inputs[0]), "nothing to report: no recorded flight and no run with setpoints"
            )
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
                "drag": str(drag) if drag else None,
            },
            extra_sections=extra,
            log_blocks=blocks,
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
    drag: Annotated[
        Path | None,
        typer.Option(
            "--drag", help="drag.toml (D, 1/s) for the WSO on recorded flights.", readable=False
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
    """Inspect flights in rerun: 3-D paths, vehicle pose and axes, drag and wind arrows, error
    and estimator time series, several logs side by side on one timeline. A recorded flight
    also gets the estimates its data allow: the wind fitted with D, the WSO's (with a known D)
    and the autopilot's, d_hat, the DO's disturbance and the drag model's residual.

    Example: quadlog view wso.parquet du_do.parquet --save flights.rrd
    """

    def body() -> None:
        from quadlog.io.atomic import atomic_output, check_output_path
        from quadlog.io.ingest import open_log
        from quadlog.io.profiles import load_map
        from quadlog.report.view import record_flights, viewer_or_error

        if save is None:
            viewer_or_error()  # no display or no viewer: say so before reading any log
        else:
            check_output_path(save, [*logs, *_existing(topic_map)])
            if save.suffix != ".rrd":
                raise InvalidValueError("--save", f"expected a .rrd file, got {save.name!r}")
        dd = None
        if drag is not None:
            from quadlog.identify.dragfile import read_drag_toml

            dd = read_drag_toml(drag)
        tmap = load_map(topic_map) if topic_map is not None else None
        flights = {}
        for p in logs:
            lg = open_log(p, tmap)
            if estimates and lg.meta.method is None:
                from quadlog.model.flightlog import FlightLog
                from quadlog.pipeline.logreport import analyse_log

                extra = analyse_log(lg, dd).extra_columns()
                extra = {k: v for k, v in extra.items() if k not in lg}
                lg = FlightLog({**lg.to_dict(), **extra}, lg.meta, source=lg.source)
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
