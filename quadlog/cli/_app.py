"""The command line's one error policy, its shared options and the application object.

Exit codes: 0 success, 2 bad input or usage (one line naming the file, topic or value), 1 an
unexpected internal error. With ``--json`` a command prints exactly one JSON object on stdout;
progress and messages go to stderr. Commands live in :mod:`quadlog.cli.logs` (one log or a
few), :mod:`quadlog.cli.flights` and :mod:`quadlog.cli.study` (pipelines and batches).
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
from rich.text import Text

from quadlog.errors import QuadlogError

__all__ = ["app", "err_console", "main"]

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
    Path | None,
    typer.Option(
        "--map", help="Topic map (TOML) for ROS logs, instead of detection.", readable=False
    ),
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
# identify and batch identify: the same options, the same defaults, the same fit
WindOpt = Annotated[
    bool, typer.Option("--wind", help="Estimate a constant wind per log jointly with D.")
]
NoBiasOpt = Annotated[bool, typer.Option("--no-bias", help="No per-axis accelerometer bias term.")]
AxesOpt = Annotated[
    str,
    typer.Option(
        "--axes", help="xy, xyz or auto (xyz when thrust allows, x and y when z does not fit)."
    ),
]
ThrustSourceOpt = Annotated[
    str,
    typer.Option(
        "--thrust-source", help="z axis: auto (rotor speeds if logged), rotor_speeds, thrust."
    ),
]
MinSpeedOpt = Annotated[
    float, typer.Option("--min-speed", help="Use samples above this ground speed (m/s).")
]
MaxWindHOpt = Annotated[
    float,
    typer.Option("--max-wind-horizontal", help="A faster horizontal wind is not determined (m/s)."),
]
MaxWindVOpt = Annotated[
    float,
    typer.Option("--max-wind-vertical", help="A faster vertical wind is not determined (m/s)."),
]
MaxWindCiOpt = Annotated[
    float,
    typer.Option(
        "--max-wind-ci", help="A wind whose 95 % interval is wider than +- this is not determined."
    ),
]
AirDensityOpt = Annotated[
    float,
    typer.Option(
        "--air-density",
        metavar="KG_M3",
        help="Air density the autopilot computes in flight (kg/m^3; EKF2 scales MCOEF by "
        "sqrt(rho / 1.225)).",
    ),
]
MaxOffsetOpt = Annotated[
    float,
    typer.Option(
        "--max-offset",
        help="An accelerometer offset beyond this (m/s^2): the model does not fit that axis.",
    ),
]


def identify_spec(
    *,
    axes: str,
    no_bias: bool,
    wind: bool,
    model: str | None,
    min_speed: float,
    thrust_source: str,
    max_wind_horizontal: float,
    max_wind_vertical: float,
    max_wind_ci: float,
    max_offset: float,
    known_wind: list[tuple[float, float, float]] | None = None,
    drag: str | None = None,
    wind_window: float | None = None,
    thrust_map: str = "scale",
    thrust_model_factor: float = 0.0,
) -> dict[str, Any]:
    """The identify options that ``identify``, ``batch identify`` and a pipeline's ``[logs]``
    share, as plain values (:func:`quadlog.pipeline.fleet.run_identify` takes them, and
    :func:`quadlog.identify.options_from_dict` reads all but the drag-model family's
    ``known_wind``, ``drag`` and ``wind_window``, present only when given). ``model`` None:
    linear, or the calibrated file's form with ``drag``. ``thrust_map`` and
    ``thrust_model_factor`` (calibration options) are present only when not the default."""
    family: dict[str, Any] = {}
    if thrust_map != "scale":
        family["thrust_map"] = thrust_map
    if thrust_model_factor != 0.0:
        family["thrust_model_factor"] = thrust_model_factor
    if known_wind:
        family["known_wind"] = [list(w) for w in known_wind]
    if drag is not None:
        family["drag"] = drag
    if wind_window is not None:
        family["wind_window"] = wind_window
    return family | {
        "axes": axes,
        "bias": not no_bias,
        "wind": wind,
        "model": model,
        "min_speed": min_speed,
        "thrust_source": thrust_source,
        "plausibility": {
            "max_wind_horizontal": max_wind_horizontal,
            "max_wind_vertical": max_wind_vertical,
            "max_wind_ci": max_wind_ci,
            "max_offset": max_offset,
        },
    }


@contextlib.contextmanager
def _stage_progress() -> Iterator[Callable[[str, int, int], None]]:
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


def main() -> None:
    """Entry point of the ``quadlog`` script."""
    try:
        app(standalone_mode=True)
    except SystemExit:
        raise
