"""The requests of quadlog's workflows: one typed object per user question, built from a
command line's options, from a pipeline's TOML or from Python keywords alike.

Every default a command, a batch, a pipeline stage and a report use is the default of a field
here, stated once. A request checks itself on construction (:meth:`IdentifyRequest.check`
runs every combination rule before any log is read), so a bad option is one error, not one
per log.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

from quadlog.errors import InvalidValueError
from quadlog.identify.plausible import Plausibility

if TYPE_CHECKING:
    from quadlog.identify.run import IdentifyOptions

__all__ = [
    "AUTOPILOT_ESTIMATORS",
    "DEFAULT_ESTIMATORS",
    "DEFAULT_METHODS",
    "Autopilot",
    "Axes",
    "GroupBy",
    "IdentifyRequest",
    "Loss",
    "Model",
    "Offsets",
    "ReplayRequest",
    "ReplayThrustSource",
    "ReportRequest",
    "ThrustMap",
    "ThrustSource",
    "TuneRequest",
]


class _Choice(enum.StrEnum):
    """A closed set of option values (a typo on the command line lists them)."""


ChoiceT = TypeVar("ChoiceT", bound=_Choice)
"""One of the choice enums below."""


class Axes(_Choice):
    auto = "auto"
    xy = "xy"
    xyz = "xyz"


class Model(_Choice):
    linear = "linear"
    quadratic = "quadratic"
    rotor = "rotor"
    aero = "aero"
    auto = "auto"


class ThrustMap(_Choice):
    scale = "scale"
    airspeed = "airspeed"


class Offsets(_Choice):
    """A calibration's accelerometer offsets: one per vehicle configuration (``group``,
    shared by its flights and held for its new ones) or one per flight (``per-flight``)."""

    group = "group"
    per_flight = "per-flight"


class ThrustSource(_Choice):
    """identify's z axis: rotor speeds when logged (auto), or the logged thrust."""

    auto = "auto"
    rotor_speeds = "rotor_speeds"
    thrust = "thrust"


class ReplayThrustSource(_Choice):
    """replay's applied thrust: measured rotor speeds, else -acc_z where d3 = 0, else the
    command (auto)."""

    auto = "auto"
    rotor_speeds = "rotor_speeds"
    acc_z = "acc_z"
    command = "command"


class Loss(_Choice):
    l2 = "l2"
    huber = "huber"


class Autopilot(_Choice):
    px4 = "px4"
    ardupilot = "ardupilot"


class GroupBy(_Choice):
    scenario = "scenario"
    vehicle = "vehicle"
    none = "none"


DEFAULT_ESTIMATORS = ("adaptive", "do", "du_do", "wso")
# the paper's seven methods (quadlog.core.laws.METHODS but for "faessler"), written out here
# so that building a request (the command line's start) does not import numba; a test holds
# the two equal
DEFAULT_METHODS = (
    "baseline",
    "compensation",
    "drag_utilization",
    "adaptive",
    "do",
    "du_do",
    "wso",
)
AUTOPILOT_ESTIMATORS = {"px4": "px4_drag", "ardupilot": "ardupilot_drag"}
"""The drag-fusion replica of each autopilot (``replay --estimators``)."""


def _positive(name: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
        raise InvalidValueError(name, f"must be a positive number, got {v!r}")
    return float(v)


def _wind3(name: str, w: object) -> tuple[float, float, float]:
    if not isinstance(w, Sequence) or isinstance(w, str) or len(w) != 3:
        raise InvalidValueError(name, f"expected X,Y,Z in m/s (NED), got {w!r}")
    vals = [float(x) for x in w if isinstance(x, int | float) and not isinstance(x, bool)]
    if len(vals) != 3 or not all(math.isfinite(x) for x in vals):
        raise InvalidValueError(name, f"expected X,Y,Z in m/s (NED), got {w!r}")
    return (vals[0], vals[1], vals[2])


def parse_wind(text: str, name: str = "--known-wind") -> tuple[float, float, float]:
    """``"X,Y,Z"`` (m/s, NED) as three finite numbers, else a one-line error naming ``name``."""
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        vals = []
    return _wind3(name, vals if len(vals) == 3 else text)


def parse_windows(spec: Sequence[str]) -> tuple[tuple[float, float], ...]:
    """``START:END`` time windows in seconds (``--window``), each END after its START."""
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


def parse_d(text: str) -> tuple[float, float, float]:
    """``--d d1,d2,d3`` (1/s): three finite numbers."""
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise InvalidValueError("--d", f"expected three numbers d1,d2,d3, got {text!r}") from None
    if len(vals) != 3:
        raise InvalidValueError("--d", f"D has 3 diagonal entries, got {len(vals)}: {text!r}")
    if not all(math.isfinite(x) for x in vals):
        raise InvalidValueError("--d", f"D must be finite, got {text!r}")
    return (vals[0], vals[1], vals[2])


def check_air_density(rho: float | None) -> float | None:
    """``--air-density``: a positive, finite number of kg/m^3 (else a one-line user error);
    None: the log's own air density (else 1.225)."""
    if rho is None:
        return None
    if isinstance(rho, bool) or not (
        isinstance(rho, int | float) and math.isfinite(rho) and rho > 0
    ):
        raise InvalidValueError("--air-density", f"must be a positive number of kg/m^3, got {rho}")
    return float(rho)


def _group_name(g: object) -> str:
    """``--offset-group``: a configuration's label, 1-64 printable characters."""
    ok = (
        isinstance(g, str)
        and 0 < len(g) <= 64
        and g.isprintable()
        and g == g.strip()
        and not set(g) & set("[]")
    )
    if not ok:
        raise InvalidValueError(
            "--offset-group",
            f"must be a name of 1-64 printable characters (no brackets, no surrounding "
            f"spaces), got {g!r}",
        )
    return str(g)


def _enum(kind: type[ChoiceT], name: str, v: object) -> ChoiceT:
    try:
        return kind(str(v.value if isinstance(v, enum.Enum) else v))
    except ValueError:
        choices = ", ".join(c.value for c in kind)
        raise InvalidValueError(name, f"must be one of {choices}, got {v!r}") from None


@dataclasses.dataclass(frozen=True)
class IdentifyRequest:
    """What ``quadlog identify`` (and ``batch identify``, a pipeline's ``[logs]``, a report's
    drag section, ``quadlog.identify(...)``) is asked: the fit's options and the drag-model
    family's (``known_wind``: calibration with winds held, once for all logs or once per log;
    ``drag``: a calibrated vehicle.toml whose model is held while the wind is fitted, one per
    ``wind_window`` seconds).

    ``model`` None means linear, or the calibrated file's form with ``drag``."""

    axes: Axes | str = Axes.auto
    bias: bool = True
    wind: bool = False
    model: Model | str | None = None
    min_speed: float = 0.0
    windows: tuple[tuple[float, float], ...] = ()
    mass: float | None = None
    loss: Loss | str = Loss.l2
    nonneg: bool = False
    thrust_source: ThrustSource | str = ThrustSource.auto
    thrust_map: ThrustMap | str = ThrustMap.scale
    thrust_model_factor: float = 0.0
    plausibility: Plausibility = dataclasses.field(default_factory=Plausibility)
    known_wind: tuple[tuple[float, float, float], ...] = ()
    drag: str | None = None
    wind_window: float | None = None
    offsets: Offsets | str = Offsets.group
    offset_group: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        set_ = object.__setattr__  # frozen: normalise plain values once, here
        set_(self, "axes", _enum(Axes, "--axes", self.axes))
        set_(self, "loss", _enum(Loss, "--loss", self.loss))
        set_(self, "thrust_source", _enum(ThrustSource, "--thrust-source", self.thrust_source))
        set_(self, "thrust_map", _enum(ThrustMap, "--thrust-map", self.thrust_map))
        if self.model is not None:
            set_(self, "model", _enum(Model, "--model", self.model))
        set_(self, "known_wind", tuple(_wind3("--known-wind", w) for w in self.known_wind))
        set_(self, "windows", tuple((float(a), float(b)) for a, b in self.windows))
        if isinstance(self.plausibility, Mapping):
            try:
                set_(self, "plausibility", Plausibility(**dict(self.plausibility)))
            except (TypeError, ValueError) as err:
                raise InvalidValueError("plausibility bounds", str(err)) from None
        if self.mass is not None:
            set_(self, "mass", _positive("--mass", self.mass))
        if self.wind_window is not None:
            set_(self, "wind_window", _positive("--wind-window", self.wind_window))
        if self.drag is not None:
            set_(self, "drag", str(self.drag))
        set_(self, "offsets", _enum(Offsets, "--offsets", self.offsets))
        groups = (self.offset_group,) if isinstance(self.offset_group, str) else self.offset_group
        set_(self, "offset_group", tuple(_group_name(g) for g in groups))

    @property
    def kind(self) -> str:
        """``drag`` (the paper's D, linear or quadratic), ``calibration`` (known winds, or
        ``--model rotor|aero|auto`` which need them) or ``model_wind`` (with ``drag``)."""
        if self.drag is not None:
            return "model_wind"
        if self.known_wind or self.model in (Model.rotor, Model.aero, Model.auto):
            return "calibration"
        return "drag"

    def options(self) -> IdentifyOptions:
        """The fit's options (:class:`quadlog.identify.IdentifyOptions`), after the checks of
        :meth:`check`; with ``drag``, ``model`` None means the file's form (``auto``)."""
        from quadlog.identify.run import IdentifyOptions  # the fit (scipy) only when it runs

        model = str(self.model) if self.model is not None else None
        if model is None:
            model = "auto" if self.kind == "model_wind" else "linear"
        return IdentifyOptions(
            axes=str(self.axes),
            bias=self.bias,
            wind=self.wind,
            model=model,
            min_speed=self.min_speed,
            windows=self.windows,
            mass=self.mass,
            loss=str(self.loss),
            nonneg=self.nonneg,
            thrust_source=str(self.thrust_source),
            thrust_map=str(self.thrust_map),
            thrust_model_factor=self.thrust_model_factor,
            plausibility=self.plausibility,
            offsets=str(self.offsets),
            offset_group=self.offset_group,
        )

    def check(self, n_validate: int = 0) -> None:
        """Every combination rule, before any log is read (one error naming the options)."""
        kind = self.kind
        if kind == "drag" and (self.offset_group or self.offsets != Offsets.group):
            raise InvalidValueError(
                "--offset-group/--offsets",
                "options of a calibration (--known-wind) or of the wind with a calibrated "
                "model (--drag vehicle.toml --wind)",
            )
        if kind == "model_wind" and self.offsets != Offsets.group:
            raise InvalidValueError(
                "--offsets", "a calibration option: with --drag the file's offsets are held"
            )
        if kind == "drag":
            if self.wind_window is not None:
                raise InvalidValueError("--wind-window", "needs --drag vehicle.toml and --wind")
            if self.thrust_map != ThrustMap.scale:
                raise InvalidValueError(
                    "--thrust-map", "a calibration option: needs --known-wind X,Y,Z"
                )
            return
        if n_validate or not self.bias or self.loss != Loss.l2 or self.nonneg:
            raise InvalidValueError(
                "--known-wind/--drag",
                "not combined with --validate, --export, --no-bias, --loss or --nonneg",
            )
        if self.drag is not None and self.known_wind:
            raise InvalidValueError("--drag/--known-wind", "give one of them, not both")
        if kind == "calibration":
            if not self.known_wind:
                raise InvalidValueError(
                    f"--model {self.model}",
                    "needs --known-wind X,Y,Z (0,0,0 for calm or indoor flights)",
                )
            if self.wind_window is not None:
                raise InvalidValueError("--wind-window", "needs --drag vehicle.toml and --wind")
            if self.wind:
                raise InvalidValueError("--wind", "with --known-wind the wind is held, not fitted")
            return
        if not self.wind:
            raise InvalidValueError("--drag", "with identify it fits the wind: add --wind")

    def to_dict(self) -> dict[str, object]:
        """Plain values (JSON, a report's settings); :meth:`from_dict` reads them back."""
        return {
            "axes": str(self.axes),
            "bias": self.bias,
            "wind": self.wind,
            "model": None if self.model is None else str(self.model),
            "min_speed": self.min_speed,
            "windows": [list(w) for w in self.windows],
            "mass": self.mass,
            "loss": str(self.loss),
            "nonneg": self.nonneg,
            "thrust_source": str(self.thrust_source),
            "thrust_map": str(self.thrust_map),
            "thrust_model_factor": self.thrust_model_factor,
            "plausibility": dataclasses.asdict(self.plausibility),
            "known_wind": [list(w) for w in self.known_wind],
            "drag": self.drag,
            "wind_window": self.wind_window,
            "offsets": str(self.offsets),
            "offset_group": list(self.offset_group),
        }

    @classmethod
    def from_dict(cls, spec: Mapping[str, Any]) -> IdentifyRequest:
        """From plain values (:meth:`to_dict`'s, a pipeline's ``[logs]`` table, Python
        keywords); an unknown key is an error naming it."""
        spec = dict(spec)
        names = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(spec) - names)
        if bad:
            raise InvalidValueError("identify options", f"unknown {', '.join(bad)}")
        if "plausibility" in spec and isinstance(spec["plausibility"], Plausibility):
            spec["plausibility"] = dataclasses.asdict(spec["plausibility"])
        if "plausibility" in spec and isinstance(spec["plausibility"], Mapping):
            bounds = {**dataclasses.asdict(Plausibility()), **dict(spec["plausibility"])}
            spec["plausibility"] = bounds
        for key in ("known_wind", "windows"):
            if key in spec and spec[key] is not None:
                spec[key] = tuple(tuple(w) for w in spec[key])
            elif key in spec:
                spec[key] = ()
        if "offset_group" in spec:
            g = spec["offset_group"]
            spec["offset_group"] = () if g is None else ((g,) if isinstance(g, str) else tuple(g))
        return cls(**spec)

    def command_line(self) -> str:
        """The ``quadlog identify`` options that ask for this (a report's settings block says
        how to get its numbers from the command)."""
        d = IdentifyRequest()
        parts: list[str] = []
        if self.axes != d.axes:
            parts.append(f"--axes {self.axes}")
        if not self.bias:
            parts.append("--no-bias")
        if self.wind:
            parts.append("--wind")
        if self.model is not None:
            parts.append(f"--model {self.model}")
        if self.min_speed != d.min_speed:
            parts.append(f"--min-speed {self.min_speed:g}")
        for a, b in self.windows:
            parts.append(f"--window {a:g}:{b:g}")
        if self.mass is not None:
            parts.append(f"--mass {self.mass:g}")
        if self.loss != d.loss:
            parts.append(f"--loss {self.loss}")
        if self.nonneg:
            parts.append("--nonneg")
        if self.thrust_source != d.thrust_source:
            parts.append(f"--thrust-source {self.thrust_source}")
        if self.thrust_map != d.thrust_map:
            parts.append(f"--thrust-map {self.thrust_map}")
        if self.thrust_model_factor:
            parts.append(f"--thrust-model-factor {self.thrust_model_factor:g}")
        if self.offsets != d.offsets:
            parts.append(f"--offsets {self.offsets}")
        for g in self.offset_group:
            parts.append(f"--offset-group {g}")
        for f in (
            "max_wind_horizontal",
            "max_wind_vertical",
            "max_wind_ci",
            "max_offset",
            "extrapolation",
        ):
            v = getattr(self.plausibility, f)
            if v != getattr(d.plausibility, f):
                parts.append(f"--{f.replace('_', '-')} {v:g}")
        for w in self.known_wind:
            parts.append("--known-wind " + ",".join(f"{x:g}" for x in w))
        if self.drag is not None:
            parts.append(f"--drag {self.drag}")
        if self.wind_window is not None:
            parts.append(f"--wind-window {self.wind_window:g}")
        return " ".join(parts)


@dataclasses.dataclass(frozen=True)
class TuneRequest:
    """``quadlog tune`` (and ``identify --export``, the report's tuning section): which
    autopilot (None: the one that wrote the logs, PX4 for logs no autopilot wrote), the current
    parameters' file (over the log's own), the air density the autopilot computes in flight."""

    autopilot: Autopilot | str | None = None
    params: str | None = None
    air_density: float | None = None
    # per log the wind (NED, m/s) held during the fit, None: fitted; one entry: for every log
    known_wind: tuple[tuple[float, float, float] | None, ...] = ()

    def __post_init__(self) -> None:
        if self.autopilot is not None:
            object.__setattr__(self, "autopilot", _enum(Autopilot, "--autopilot", self.autopilot))
        object.__setattr__(self, "air_density", check_air_density(self.air_density))
        if self.params is not None:
            object.__setattr__(self, "params", str(self.params))
        object.__setattr__(
            self,
            "known_wind",
            tuple(None if w is None else _wind3("--known-wind", w) for w in self.known_wind),
        )

    def winds_for(self, n_logs: int) -> list[tuple[float, float] | None] | None:
        """The horizontal known wind per log (None: fitted), or None when none is held."""
        if not self.known_wind:
            return None
        kw = list(self.known_wind)
        if len(kw) == 1:
            kw = kw * n_logs
        if len(kw) != n_logs:
            msg = f"give it once for all logs or once per log: {len(kw)} for {n_logs} logs"
            raise InvalidValueError("--known-wind", msg)
        return [None if w is None else (w[0], w[1]) for w in kw]


@dataclasses.dataclass(frozen=True)
class ReplayRequest:
    """``quadlog replay``: which D (``drag`` file, ``d`` given, else the log's true D for a
    simulated run), which gains (``gains`` file, ``preset`` vehicle, else the rule of
    :func:`quadlog.workflows.replay.choose_gains`), which estimators and methods, the
    autopilot parameters and air density for the drag-fusion replicas, and the checked
    what-if (``closed_loop``)."""

    drag: str | None = None
    d: tuple[float, float, float] | None = None
    gains: str | None = None
    preset: str | None = None
    estimators: tuple[str, ...] = DEFAULT_ESTIMATORS
    methods: tuple[str, ...] = DEFAULT_METHODS
    params: str | None = None
    air_density: float | None = None
    mass: float | None = None
    thrust_source: ReplayThrustSource | str = ReplayThrustSource.auto
    closed_loop: bool = False
    tolerance: float = 0.3
    d_hat_bound: float = 5.0
    offset_group: str | None = None  # the calibrated model's offset group of this flight

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if self.drag is not None and self.d is not None:
            raise InvalidValueError("--drag/--d", "give one of them, not both")
        if self.gains is not None and self.preset is not None:
            raise InvalidValueError("--gains/--preset", "give one of them, not both")
        if self.mass is not None:
            set_(self, "mass", _positive("--mass", self.mass))
        set_(self, "air_density", check_air_density(self.air_density))
        set_(
            self,
            "thrust_source",
            _enum(ReplayThrustSource, "--thrust-source", self.thrust_source),
        )
        if isinstance(self.estimators, str):
            set_(self, "estimators", tuple(e for e in self.estimators.split(",") if e))
        if isinstance(self.methods, str):
            set_(self, "methods", tuple(m for m in self.methods.split(",") if m))
        if self.d is not None:
            d = self.d if not isinstance(self.d, str) else parse_d(self.d)
            set_(self, "d", tuple(float(x) for x in d))
        for key in ("drag", "gains", "params"):
            v = getattr(self, key)
            if v is not None:
                set_(self, key, str(v))


@dataclasses.dataclass(frozen=True)
class ReportRequest:
    """``quadlog report``: the identify options of the drag section (identify's own
    defaults: the same options give the same numbers as ``quadlog identify``), a drag file for
    the WSO, the tuning section's autopilot parameters and air density, title and grouping."""

    identify: IdentifyRequest = dataclasses.field(default_factory=IdentifyRequest)
    drag: str | None = None
    tune: TuneRequest = dataclasses.field(default_factory=TuneRequest)
    title: str = "quadlog report"
    group_by: GroupBy | str = GroupBy.scenario

    def __post_init__(self) -> None:
        object.__setattr__(self, "group_by", _enum(GroupBy, "--group-by", self.group_by))
        if self.drag is not None:
            object.__setattr__(self, "drag", str(self.drag))
