"""The ``quadlog`` command line: thin wrappers over the library, one error policy.

Exit codes: 0 success, 2 bad input or usage (one line naming the file, topic or value), 1 an
unexpected internal error. With ``--json`` a command prints exactly one JSON object on stdout;
progress and messages go to stderr.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.table import Table
from rich.text import Text

from quadlog.errors import InvalidValueError, QuadlogError

__all__ = ["app", "main"]

app = typer.Typer(
    name="quadlog",
    help="Quadrotor flight logs: rotor drag, wind and drag-aware tracking controllers.\n\n"
    "Example: quadlog sim test1 -o flight.mcap --method drag_utilization",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
# Text is data: nothing printed is parsed as rich markup (a topic "[/]", a directory "x[" or a
# title "[/b]" from a log prints as it is); the few styled words are Text objects
err_console = Console(stderr=True, markup=False, highlight=False)

# options shared by several commands: one declaration each
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
MapOpt = Annotated[
    Path | None, typer.Option("--map", help="Topic map (TOML) for ROS logs, instead of detection.")
]
MassOpt = Annotated[
    float | None, typer.Option("--mass", help="Vehicle mass in kg (for thrust in newtons).")
]
WorkersOpt = Annotated[
    int | None, typer.Option("--workers", help="Start a local Dask cluster of N processes.")
]
SchedulerOpt = Annotated[
    str | None, typer.Option("--scheduler", help="Use an existing scheduler, tcp://HOST:PORT.")
]


@contextlib.contextmanager
def _stage_progress() -> Iterator[Callable[[str, int, int], None]]:
    """Progress bars on stderr, one per stage: yields ``tick(stage, i, n)`` (item i of n done)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bars: dict[str, Any] = {}
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    ) as prog:

        def tick(stage: str, i: int, n: int) -> None:
            if stage not in bars:
                bars[stage] = prog.add_task(stage, total=n)
            prog.update(bars[stage], completed=i + 1, total=n)

        yield tick


T = TypeVar("T")


def _fail(msg: str) -> None:
    # the message is text, not markup: "[logs] mass" must print as it is
    err_console.print(Text.assemble(("quadlog: error: ", "bold red"), msg), soft_wrap=True)


def _warn(msg: str) -> None:
    err_console.print(Text.assemble(("warning: ", "yellow"), msg), soft_wrap=True)


def _run(fn: Callable[[], T]) -> T:
    """Run a command body under the project's error policy (numpy's floating-point warnings
    never reach the user: a result they would concern is flagged in the output instead)."""
    import warnings

    import numpy as np

    try:
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return fn()
    except QuadlogError as err:
        _fail(str(err))
        raise typer.Exit(2) from None
    except KeyboardInterrupt:
        _fail("interrupted")
        raise typer.Exit(130) from None
    except typer.Exit:
        raise
    except Exception as err:
        if os.environ.get("QUADLOG_DEBUG"):
            traceback.print_exc()
        _fail(f"internal error: {type(err).__name__}: {err} (set QUADLOG_DEBUG=1 for a traceback)")
        raise typer.Exit(1) from None


def _emit_json(obj: Any) -> None:
    """One JSON object on stdout; always valid JSON (a non-finite number is written ``null``)."""
    text = json.dumps(
        _finite(obj), indent=2, sort_keys=False, default=_json_default, allow_nan=False
    )
    sys.stdout.write(text + "\n")


def _finite(o: Any) -> Any:
    """``o`` with every non-finite float (NaN, +-inf, numpy ones too) replaced by None."""
    import numpy as np

    if isinstance(o, float | np.floating):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    if isinstance(o, np.ndarray):
        return _finite(o.tolist())
    return o


def _json_default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.floating | np.integer):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    msg = f"not JSON serialisable: {type(o).__name__}"
    raise TypeError(msg)


def _existing(*paths: str | Path | None) -> list[Path]:
    """The given paths that name existing files or directories (inputs an output must not
    overwrite; a bundled name such as ``test1`` or ``5inch`` is no file and is left out)."""
    return [Path(p) for p in paths if p is not None and Path(p).exists()]


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _print_version(value: bool) -> None:
    if value:
        from quadlog._version import software_version

        sys.stdout.write(f"quadlog {software_version()}\n")
        raise typer.Exit(0)


@app.callback()
def _main_options(
    version: Annotated[
        bool,
        typer.Option(
            "--version",
            help="Print quadlog's version and exit.",
            callback=_print_version,
            is_eager=True,
        ),
    ] = False,
) -> None:
    """Quadrotor flight logs: rotor drag, wind and drag-aware tracking controllers.

    Example: quadlog sim test1 -o flight.mcap --method drag_utilization
    """


@app.command()
def sim(
    scenario: Annotated[
        str,
        typer.Argument(help="Scenario id (test1..test5, hover, excitation, ...) or a TOML file."),
    ],
    output: Annotated[
        Path,
        typer.Option(
            "-o",
            "--output",
            help="Output log; the suffix picks the format: .mcap (ROS 2), .bag (ROS 1), "
            ".parquet, .csv.",
        ),
    ],
    method: Annotated[
        str | None,
        typer.Option(
            "--method", "-m", help="Tracking method (default: the scenario's proposed method)."
        ),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", help="Noise seed.")] = 0,
    duration: Annotated[
        float | None,
        typer.Option("--duration", help="Flight time in seconds (default: the scenario's)."),
    ] = None,
    drag: Annotated[
        Path | None,
        typer.Option(
            "--drag", help="drag.toml (from quadlog identify -o) replacing the vehicle's D."
        ),
    ] = None,
    as_json: JsonOpt = False,
) -> None:
    """Fly a closed-loop simulation and write its log.

    Example: quadlog sim test3 -o wind.mcap --method wso --seed 1
    """

    def body() -> None:
        from quadlog.io import write_log
        from quadlog.io.atomic import check_output_path
        from quadlog.sim import load_scenario, simulate

        check_output_path(output, _existing(scenario, drag))
        sc = load_scenario(scenario)
        if drag is not None:
            import dataclasses

            from quadlog.io.dragfile import read_drag_toml

            sc = dataclasses.replace(
                sc, vehicle=dataclasses.replace(sc.vehicle, drag_d=read_drag_toml(drag))
            )
        m = method or sc.proposed
        run = simulate(sc, m, seed=seed, duration=duration)
        write_log(run.log, output)
        summary = run.summary()
        summary["rmse_m"] = _finite_or_none(run.rmse)
        summary["output"] = str(output)
        summary["title"] = sc.title
        if as_json:
            _emit_json(summary)
            return
        t = Table(title=sc.title, show_header=False)
        t.add_row("method", m)
        t.add_row("seed", str(seed))
        t.add_row(
            "duration",
            f"{run.log.duration:.2f} s ({len(run.log)} samples at {sc.translation_rate:g} Hz)",
        )
        if run.diverged:
            t.add_row("result", Text("diverged", style="red"))
        else:
            t.add_row("RMSE (eq. 28)", f"{run.rmse:.4f} m over t >= {sc.metric_start:g} s")
        if "v_w_hat_mean_last5s" in summary:
            e = summary["v_w_hat_mean_last5s"]
            w = summary["wind_true_mean_last5s"]
            t.add_row("wind estimate (last 5 s)", f"[{e[0]:.2f}, {e[1]:.2f}, {e[2]:.2f}] m/s")
            t.add_row("true wind (last 5 s)", f"[{w[0]:.2f}, {w[1]:.2f}, {w[2]:.2f}] m/s")
            zero = [i for i, d in enumerate(sc.vehicle.drag_d) if d == 0.0]
            if zero:
                axes = ", ".join("xyz"[i] for i in zero)
                t.add_row("note", f"body {axes}: d = 0, wind along it is unobservable")
        if "d_hat_final" in summary:
            d = summary["d_hat_final"]
            t.add_row("d_hat (final)", f"[{d[0]:.3f}, {d[1]:.3f}, {d[2]:.3f}] 1/s")
        t.add_row("log", str(output))
        err_console.print(t)

    _run(body)


@app.command()
def info(
    log: Annotated[
        Path,
        typer.Argument(
            help="A log: MCAP, ROS 1 bag, rosbag2 directory, PX4 ULog, or quadlog Parquet/CSV."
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
    logs: Annotated[list[Path], typer.Argument(help="One or more logs of the same vehicle.")],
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
        list[Path] | None, typer.Option("--validate", help="Held-out log(s) of the same vehicle.")
    ] = None,
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="Write the result as drag.toml.")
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
    log: Annotated[Path, typer.Argument(help="A flight log (any supported format).")],
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="Per-step results (.parquet, .csv, ...).")
    ] = None,
    drag: Annotated[
        Path | None, typer.Option("--drag", help="drag.toml from quadlog identify.")
    ] = None,
    d: Annotated[str | None, typer.Option("--d", help="D as d1,d2,d3 (1/s).")] = None,
    gains: Annotated[
        Path | None, typer.Option("--gains", help="TOML with a [gains] table.")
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
                    "d_hat final [" + ", ".join(f"{x:.3f}" for x in e.d_hat_final) + "] 1/s",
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
    logs: Annotated[list[Path], typer.Argument(help="Flight logs (any supported format).")],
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
    inputs: Annotated[list[Path], typer.Argument(help="Flight logs (any supported format).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="The HTML file to write.")],
    title: Annotated[str, typer.Option("--title", help="Report title.")] = "quadlog report",
    group_by: Annotated[
        str, typer.Option("--group-by", help="scenario, vehicle or none.")
    ] = "scenario",
    topic_map: MapOpt = None,
    fleet: Annotated[
        Path | None, typer.Option("--fleet", help="fleet.parquet from quadlog batch identify.")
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
    logs: Annotated[list[Path], typer.Argument(help="Flight logs (any supported format).")],
    save: Annotated[
        Path | None, typer.Option("--save", help="Write a .rrd file instead of opening the viewer.")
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


batch_app = typer.Typer(
    help="Batches of logs on Dask (in process, local workers or a cluster).", no_args_is_help=True
)
app.add_typer(batch_app, name="batch")


@batch_app.command("identify")
def batch_identify(
    logs: Annotated[list[str], typer.Argument(help="Logs or glob patterns (quoted).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="fleet.parquet to write.")],
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    wind: Annotated[bool, typer.Option("--wind", help="Estimate a constant wind per log.")] = False,
    mass: MassOpt = None,
    topic_map: MapOpt = None,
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

    A log that cannot be read or fitted becomes a row with its error and the others finish;
    the exit code is 0 unless --strict is given.

    Example: quadlog batch identify "flights/*.ulg" -o fleet.parquet --workers 2 --replay 5inch
    """

    def body() -> None:
        from quadlog.io.atomic import check_output_path
        from quadlog.pipeline.executor import dask_client
        from quadlog.pipeline.fleet import drift_check, find_logs, run_batch_identify, write_fleet

        check_output_path(output)
        paths = find_logs(logs, Path.cwd())
        check_output_path(output, [*paths, *_existing(topic_map, replay_gains)])
        if topic_map is not None:
            from quadlog.io.profiles import load_map

            load_map(topic_map)  # a bad map is one error here, not one per log
        if replay_gains is not None:
            from quadlog.replay import gains_from_spec

            gains_from_spec(replay_gains)  # likewise bad gains
        with dask_client(workers, scheduler) as client, _stage_progress() as tick:
            rows = run_batch_identify(
                paths,
                {"axes": "xy", "wind": wind},
                mass,
                client,
                topic_map=None if topic_map is None else os.path.abspath(topic_map),
                replay_gains=replay_gains
                if replay_gains is None or not replay_gains.endswith(".toml")
                else os.path.abspath(replay_gains),
                progress=tick,
            )
        write_fleet(rows, output)
        drift = drift_check(rows)
        doc = {
            "output": str(output),
            "logs": len(rows),
            "errors": sum(r["error"] is not None for r in rows),
            "rows": rows,
            "drift": drift,
        }
        failed = [r for r in rows if r["error"] is not None]
        if as_json:
            _emit_json(doc)
        else:
            t = Table("log", "vehicle", "d1", "d2", "error or warnings", title=str(output))
            for r in rows:
                t.add_row(
                    Path(r["log"]).name,
                    str(r["vehicle"] or "-"),
                    "-" if r.get("d1") is None else f"{r['d1']:.3f}",
                    "-" if r.get("d2") is None else f"{r['d2']:.3f}",
                    " | ".join(x for x in (r["error"], r.get("warnings")) if x),
                )
            err_console.print(t)
            for d_ in drift:
                if d_["drift"]:
                    err_console.print(
                        Text.assemble(
                            ("drift: ", "yellow"), f"{d_['vehicle']} {d_['log']}: {d_['detail']}"
                        )
                    )
        if failed and strict:
            raise InvalidValueError("--strict", _failed_line(failed, len(rows), output))
        if failed and not as_json:
            _warn(
                f"{len(failed)} of {len(rows)} logs failed (their rows say why; --strict "
                f"makes that exit code 2); the table is {output}"
            )

    _run(body)


def _failed_line(failed: list[dict[str, Any]], n: int, table: Path) -> str:
    first = str(failed[0]["error"])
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
    err_console.print(Text.assemble("report: ", (str(summary["report"]), "bold")))


@app.command()
def run(
    pipeline: Annotated[str, typer.Argument(help="Pipeline TOML file, or a bundled name (paper).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Output directory.")],
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    as_json: JsonOpt = False,
) -> None:
    """Run a study defined as data: identification, tests, wind runs, recorded flights ([logs]),
    tables, figures, report.

    Stages whose inputs did not change are skipped on a rerun; with --workers or --scheduler
    every run and every log is a Dask task.

    Example: quadlog run pipelines/paper.toml -o study
    """
    _run(lambda: _run_pipeline_cli(pipeline, output, as_json, workers, scheduler))


@app.command()
def demo(
    output: Annotated[
        Path, typer.Option("-o", "--output", help="Directory for the study's results.")
    ] = Path("quadlog-demo"),
    as_json: JsonOpt = False,
) -> None:
    """Reproduce the paper's study in simulation (pipelines/paper.toml) and say where the report is.

    Example: quadlog demo -o quadlog-demo
    """
    _run(lambda: _run_pipeline_cli("paper", output, as_json))


def main() -> None:
    """Entry point of the ``quadlog`` script."""
    try:
        app(standalone_mode=True)
    except SystemExit:
        raise


if __name__ == "__main__":  # pragma: no cover
    main()
