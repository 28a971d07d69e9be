"""The command line's one error policy, its shared options and the application object.

Exit codes: 0 success, 2 bad input or usage (one line naming the file, topic or value), 1 an
unexpected internal error. With ``--json`` a command prints exactly one JSON object on stdout;
progress and messages go to stderr. Commands live in :mod:`quadlog.cli.logs` (one log or a
few), :mod:`quadlog.cli.flights` and :mod:`quadlog.cli.study` (pipelines and batches).
"""

from __future__ import annotations

import contextlib
import functools
import inspect
import json
import math
import os
import sys
import traceback
import typing
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypedDict, TypeVar, Unpack

import typer
import typer.core
from rich.console import Console
from rich.text import Text

from quadlog.errors import QuadlogError
from quadlog.workflows.requests import (
    Autopilot,
    Axes,
    GroupBy,
    IdentifyRequest,
    Loss,
    Model,
    Offsets,
    ThrustMap,
    ThrustSource,
    parse_wind,
    parse_windows,
)

if TYPE_CHECKING:
    from typer._click import Context as ClickContext

__all__ = ["app", "err_console", "main", "out_console"]


class _Group(typer.core.TyperGroup):
    """The command group, whose usage errors (an unknown option, a missing argument, a value
    that is not one of the choices) are one line like every other refusal, exit code 2."""

    def main(self, *args: Any, standalone_mode: bool = True, **kwargs: Any) -> Any:
        # typer vendors click (typer._click); its exception classes are click's own API
        from typer._click import exceptions as click_exc

        if not standalone_mode:
            return super().main(*args, standalone_mode=False, **kwargs)  # type: ignore[misc]
        try:
            rv = super().main(*args, standalone_mode=False, **kwargs)  # type: ignore[misc]
        except click_exc.UsageError as err:
            if type(err).__name__ == "NoArgsIsHelpError":  # a bare group: its help, as click
                sys.stderr.write(err.format_message() + "\n")
                sys.exit(2)
            msg = err.format_message().replace("Value error, ", "")
            cmd = err.ctx.command_path if err.ctx is not None else "quadlog"
            _fail(f"{msg} (see {cmd} --help)")
            sys.exit(2)
        except typer.Abort:
            _fail("interrupted")
            sys.exit(130)
        except click_exc.ClickException as err:
            _fail(err.format_message())
            sys.exit(err.exit_code)
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    name="quadlog",
    cls=_Group,
    help="Quadrotor flight logs: rotor drag, wind and drag-aware tracking controllers.\n\n"
    "Example: quadlog sim test1 -o flight.mcap --method drag_utilization",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # help texts are plain text: "[gains]" prints as it is
    context_settings={"help_option_names": ["-h", "--help"]},
)
# Text is data: nothing printed is parsed as rich markup (a topic "[/]", a directory "x[" or a
# title "[/b]" from a log prints as it is); the few styled words are Text objects. Answers
# (tables, headlines) go to stdout; progress, warnings and refusals to stderr.
out_console = Console(markup=False, highlight=False)
err_console = Console(stderr=True, markup=False, highlight=False)


def _no_flag_placeholder(self: typer.core.TyperOption, ctx: ClickContext) -> str | None:
    """A flag takes no value: its help line shows no type placeholder (no ``<bool>``)."""
    if self.is_flag:
        return None
    return _option_type(self, ctx)


def _no_argument_type(self: typer.core.TyperArgument, ctx: ClickContext) -> str | None:
    """An argument's help line names it (``LOG``), without a Python type (``<list[Path]>``)."""
    return None


_option_type = typer.core.TyperOption.display_type_rich
typer.core.TyperOption.display_type_rich = _no_flag_placeholder  # type: ignore[method-assign]
typer.core.TyperArgument.display_type_rich = _no_argument_type  # type: ignore[method-assign, assignment]

# options shared by several commands: one declaration each
LogsArg = Annotated[
    list[Path],
    typer.Argument(metavar="LOG", help="One or more logs of the same vehicle.", readable=False),
]
LogArg = Annotated[
    Path, typer.Argument(metavar="LOG", help="A flight log (any supported format).", readable=False)
]
FlightLogsArg = Annotated[
    list[Path],
    typer.Argument(metavar="LOG", help="Flight logs (any supported format).", readable=False),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
MapOpt = Annotated[
    Path | None,
    typer.Option(
        "--map",
        metavar="FILE",
        help="Topic map (TOML) for ROS logs and CSV/Parquet exports, instead of detection.",
        readable=False,
    ),
]
MassOpt = Annotated[
    float | None,
    typer.Option("--mass", metavar="KG", help="Vehicle mass in kg (for thrust in newtons)."),
]
WorkersOpt = Annotated[
    int | None,
    typer.Option("--workers", metavar="N", help="Start a local Dask cluster of N processes."),
]
SchedulerOpt = Annotated[
    str | None,
    typer.Option("--scheduler", metavar="ADDR", help="Use an existing scheduler, tcp://HOST:PORT."),
]
AirDensityOpt = Annotated[
    float | None,
    typer.Option(
        "--air-density",
        metavar="KG_M3",
        help="Air density the autopilot computes in flight (kg/m^3; EKF2 scales MCOEF by "
        "sqrt(rho / 1.225)); default: the log's own (PX4 vehicle_air_data.rho), else 1.225.",
    ),
]
AutopilotOpt = Annotated[
    Autopilot, typer.Option("--autopilot", help="px4 (EKF2) or ardupilot (EKF3).")
]
GroupByOpt = Annotated[
    GroupBy, typer.Option("--group-by", help="Group runs by scenario, vehicle or none.")
]


class _OptionInfo(TypedDict, total=False):
    """The ``typer.Option`` settings identify's options use."""

    help: str
    metavar: str
    readable: bool


def _identify_parameters() -> list[inspect.Parameter]:
    """identify's options, declared once: ``identify``, ``batch identify`` and ``report``
    take them all (:func:`identify_options`)."""
    kw = inspect.Parameter.KEYWORD_ONLY
    d = IdentifyRequest()
    b = d.plausibility

    def opt(
        name: str, typ: object, default: object, *decl: str, **info: Unpack[_OptionInfo]
    ) -> inspect.Parameter:
        return inspect.Parameter(
            name, kw, default=default, annotation=Annotated[typ, typer.Option(*decl, **info)]
        )

    return [
        opt(
            "wind", bool, d.wind, "--wind", help="Estimate a constant wind per log jointly with D."
        ),
        opt("no_bias", bool, not d.bias, "--no-bias", help="No per-axis accelerometer bias term."),
        opt(
            "model",
            Model | None,
            None,
            "--model",
            help="linear (default), quadratic (adds the bluff-body term), rotor (rotor-speed "
            "scaled), aero (rotor-speed scaled, bluff-body term and translational lift on z) "
            "or auto (leave-one-flight-out choice); rotor, aero and auto need --known-wind; "
            "with --drag, the file's form.",
        ),
        opt(
            "known_wind",
            list[str] | None,
            None,
            "--known-wind",
            metavar="X,Y,Z",
            help="Calibration: the wind (NED, m/s) held during the fit; once for all logs or "
            "once per log in order (0,0,0 for calm or indoor flights).",
        ),
        opt(
            "drag",
            Path | None,
            None,
            "--drag",
            metavar="FILE",
            help="A calibrated vehicle.toml: with --wind, fit only the wind.",
            readable=False,
        ),
        opt(
            "wind_window",
            float | None,
            None,
            "--wind-window",
            metavar="S",
            help="With --drag: one wind per this many seconds.",
        ),
        opt(
            "offset_group",
            list[str] | None,
            None,
            "--offset-group",
            metavar="NAME",
            help="With --known-wind or --drag: the vehicle configuration (sensor mounting, "
            "firmware, controller) whose one accelerometer offset the log shares; once for "
            "all logs or once per log in order (default: one for all).",
        ),
        opt(
            "offsets",
            Offsets,
            d.offsets,
            "--offsets",
            help="With --known-wind: group (one offset per --offset-group, held for its new "
            "flights) or per-flight (each flight its own, a new flight their mean).",
        ),
        opt(
            "thrust_map",
            ThrustMap,
            d.thrust_map,
            "--thrust-map",
            help="With --known-wind: the z axis's thrust map, scale (k_T T) or airspeed "
            "(k_T (1 + k_u |u|) T).",
        ),
        opt(
            "thrust_model_factor",
            float,
            d.thrust_model_factor,
            "--thrust-model-factor",
            metavar="F",
            help="--model rotor from motor commands x: thrust ~ (1-f) x + f x^2 (PX4's "
            "THR_MDL_FAC); 0 for PX4's actuator_motors (already thrust).",
        ),
        opt(
            "axes",
            Axes,
            d.axes,
            "--axes",
            help="xy, xyz or auto (xyz when thrust allows, x and y when z does not fit).",
        ),
        opt("loss", Loss, d.loss, "--loss", help="l2, or huber (robust to outliers; cvxpy)."),
        opt("nonneg", bool, d.nonneg, "--nonneg", help="Constrain d >= 0 (cvxpy)."),
        opt(
            "thrust_source",
            ThrustSource,
            d.thrust_source,
            "--thrust-source",
            help="z axis: auto (rotor speeds if logged), rotor_speeds or thrust.",
        ),
        opt(
            "min_speed",
            float,
            d.min_speed,
            "--min-speed",
            metavar="M_S",
            help="Use samples above this ground speed (m/s).",
        ),
        opt(
            "max_wind_horizontal",
            float,
            b.max_wind_horizontal,
            "--max-wind-horizontal",
            metavar="M_S",
            help="A faster horizontal wind is not determined (m/s).",
        ),
        opt(
            "max_wind_vertical",
            float,
            b.max_wind_vertical,
            "--max-wind-vertical",
            metavar="M_S",
            help="A faster vertical wind is not determined (m/s).",
        ),
        opt(
            "max_wind_ci",
            float,
            b.max_wind_ci,
            "--max-wind-ci",
            metavar="M_S",
            help="A wind whose 95 % interval is wider than +- this is not determined (m/s).",
        ),
        opt(
            "max_offset",
            float,
            b.max_offset,
            "--max-offset",
            metavar="M_S2",
            help="An accelerometer offset beyond this (m/s^2): the model does not fit that axis.",
        ),
        opt(
            "extrapolation",
            float,
            b.extrapolation,
            "--extrapolation",
            metavar="FRACTION",
            help="With --drag: a flight whose airspeed (95th percentile, the wind at the far "
            "end of its interval) exceeds the calibrated range by more than this: not "
            "determined.",
        ),
        opt(
            "window",
            list[str] | None,
            None,
            "--window",
            metavar="START:END",
            help="Time window in seconds; repeatable.",
        ),
        opt(
            "mass",
            float | None,
            None,
            "--mass",
            metavar="KG",
            help="Vehicle mass in kg (for thrust in newtons).",
        ),
    ]


_IDENTIFY_PARAMETERS = _identify_parameters()
IDENTIFY_OPTION_NAMES = tuple(p.name for p in _IDENTIFY_PARAMETERS)


def identify_request(**kw: Any) -> IdentifyRequest:
    """The :class:`IdentifyRequest` of identify's command-line options (paths made absolute,
    for workers elsewhere)."""
    import os

    drag = kw["drag"]
    bounds = (
        "max_wind_ci",
        "max_wind_horizontal",
        "max_wind_vertical",
        "max_offset",
        "extrapolation",
    )
    plausibility: Any = {k: kw[k] for k in bounds}  # checked by the request, one line
    return IdentifyRequest(
        axes=kw["axes"],
        bias=not kw["no_bias"],
        wind=kw["wind"],
        model=kw["model"],
        min_speed=kw["min_speed"],
        windows=parse_windows(kw["window"] or []),
        mass=kw["mass"],
        loss=kw["loss"],
        nonneg=kw["nonneg"],
        thrust_source=kw["thrust_source"],
        thrust_map=kw["thrust_map"],
        thrust_model_factor=kw["thrust_model_factor"],
        plausibility=plausibility,
        known_wind=tuple(parse_wind(w) for w in kw["known_wind"] or []),
        drag=None if drag is None else os.path.abspath(drag),
        wind_window=kw["wind_window"],
        offsets=kw["offsets"],
        offset_group=tuple(kw["offset_group"] or ()),
    )


F = TypeVar("F", bound=Callable[..., object])

CALIBRATION_OPTIONS = (
    "known_wind",
    "drag",
    "wind_window",
    "thrust_map",
    "thrust_model_factor",
    "offset_group",
    "offsets",
    "extrapolation",
)
"""identify's drag-model family options (calibration, the wind with a calibrated model)."""


def identify_options(*, exclude: tuple[str, ...] = ()) -> Callable[[F], F]:
    """Give a command identify's options (declared once, in :func:`_identify_parameters`),
    but for ``exclude`` (left at their defaults): the command's own ``request`` parameter
    receives a function that builds them into one :class:`IdentifyRequest` when the command
    body runs (so a bad value is the command's one-line error)."""
    given = [p for p in _IDENTIFY_PARAMETERS if p.name not in exclude]
    defaults = {p.name: p.default for p in _IDENTIFY_PARAMETERS if p.name in exclude}

    def decorate(fn: F) -> F:
        sig = inspect.signature(fn)
        own = [p for n, p in sig.parameters.items() if n != "request"]
        hints = typing.get_type_hints(fn, include_extras=True)

        @functools.wraps(fn)
        def wrapper(**kw: object) -> object:
            opts = {**defaults, **{p.name: kw.pop(p.name) for p in given}}
            return fn(request=lambda: identify_request(**opts), **kw)

        params = [
            p.replace(
                annotation=hints.get(p.name, p.annotation), kind=inspect.Parameter.KEYWORD_ONLY
            )
            for p in own
        ]
        wrapper.__signature__ = sig.replace(parameters=[*params, *given])  # type: ignore[attr-defined]
        wrapper.__annotations__ = {p.name: p.annotation for p in [*params, *given]}
        del wrapper.__wrapped__  # typer must read the wrapper's signature, not fn's
        return typing.cast(F, wrapper)

    return decorate


@contextlib.contextmanager
def stage_progress() -> Iterator[Callable[[str, int, int], None]]:
    """Progress bars on stderr, one per stage: yields ``tick(stage, i, n)`` (item i of n done)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    bars: dict[str, Any] = {}
    prog = Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    )

    def tick(stage: str, i: int, n: int) -> None:
        if not bars:  # shown from the first item on: an early refusal stays one line
            prog.start()
        if stage not in bars:
            bars[stage] = prog.add_task(stage, total=n)
        prog.update(bars[stage], completed=i + 1, total=n)

    try:
        yield tick
    finally:
        if bars:
            prog.stop()


T = TypeVar("T")


# characters that end a line for str.splitlines() (a key or a file name can hold them)
_LINE_BREAKS: dict[int, str] = {
    ord(c): f"\\u{ord(c):04x}" for c in "\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029"
}


def _one_line(msg: str) -> str:
    """``msg`` with every line-breaking character escaped: an error is one line."""
    return msg.translate(_LINE_BREAKS)


def _fail(msg: str) -> None:
    # the message is text, not markup: "[logs] mass" must print as it is
    err_console.print(
        Text.assemble(("quadlog: error: ", "bold red"), _one_line(msg)), soft_wrap=True
    )


def warn(msg: str) -> None:
    err_console.print(Text.assemble(("warning: ", "yellow"), msg), soft_wrap=True)


def run_command(fn: Callable[[], T]) -> T:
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


def emit_json(obj: object) -> None:
    """One JSON object on stdout; always valid JSON (a non-finite number is written ``null``)."""
    text = json.dumps(
        _finite(obj), indent=2, sort_keys=False, default=_json_default, allow_nan=False
    )
    sys.stdout.write(text + "\n")


def _finite(o: object) -> object:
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


def _json_default(o: object) -> object:
    import numpy as np

    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.floating | np.integer):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    msg = f"not JSON serialisable: {type(o).__name__}"
    raise TypeError(msg)


def existing_paths(*paths: str | Path | None) -> list[Path]:
    """The given paths that name existing files or directories (inputs an output must not
    overwrite; a bundled name such as ``test1`` or ``5inch`` is no file and is left out)."""
    return [Path(p) for p in paths if p is not None and Path(p).exists()]


def finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def _print_version(value: bool) -> None:
    if value:
        from quadlog._version import software_version

        sys.stdout.write(f"quadlog {software_version()}\n")
        raise typer.Exit(0)


def _set_max_expansion(value: float | None) -> float | None:
    """``--max-expansion N``: how many times its stored size a compressed chunk may expand to
    (every container's decompression budget, :mod:`quadlog.io.containers`), for this run."""
    if value is not None:
        if not (math.isfinite(value) and value >= 1.0):
            _fail(f"--max-expansion: must be a number of times >= 1, got {value}")
            raise typer.Exit(2)
        from quadlog.io.raw import MAX_EXPANSION_ENV

        os.environ[MAX_EXPANSION_ENV] = repr(float(value))
    return value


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
    max_expansion: Annotated[
        float | None,
        typer.Option(
            "--max-expansion",
            metavar="N",
            help="A compressed chunk may expand to at most N times its stored size "
            "(default 64; also QUADLOG_MAX_EXPANSION).",
            callback=_set_max_expansion,
        ),
    ] = None,
) -> None:
    """Quadrotor flight logs: rotor drag, wind and drag-aware tracking controllers.

    Example: quadlog sim test1 -o flight.mcap --method drag_utilization
    """


def main() -> None:
    """Entry point of the ``quadlog`` script."""
    try:
        app(standalone_mode=True)
    except SystemExit:
        raise
