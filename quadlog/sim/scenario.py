"""Scenario and vehicle definitions: TOML files, validated into typed objects and kernel arrays.

A scenario names a vehicle (``datasets/vehicles/NAME.toml``), a reference trajectory, a wind
field, sensor and loop-rate settings, the methods it compares and, for the paper's tests, the
paper's numbers. Every value the paper does not give is written in the vehicle file's
``[assumed]`` table. Units are SI throughout; see ``datasets/scenarios/README.md``.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.core.knots import check_knots, sample_knots
from quadlog.core.laws import METHODS, law_params
from quadlog.core.layout import pack
from quadlog.errors import ScenarioError, UnknownMethodError
from quadlog.model.flightlog import MASS_RANGE
from quadlog.sim.engine import LIM_LAYOUT
from quadlog.sim.fields import MAX_TERMS

__all__ = [
    "Gains",
    "Limits",
    "Plant",
    "Scenario",
    "Sensors",
    "Vehicle",
    "find_scenario",
    "list_scenarios",
    "load_scenario",
    "load_vehicle",
]


# Documented caps: what one simulated flight or one study may ask for. Past them the request is
# refused with one line naming the key, before anything is allocated (a typo such as
# duration = 1e9 would otherwise ask for terabytes, or run for days).
MAX_DURATION_S = 4 * 3600.0  # one flight: four hours
MAX_PHYSICS_RATE_HZ = 100_000.0
MAX_PHYSICS_STEPS = 150_000_000  # duration x physics rate: 4 h at 10 kHz
MAX_RUNS = 1000  # repeats of one scenario in a study
MOTOR_LOGS = ("speeds", "commands", "both", "none")  # which rotor columns a log holds
MAX_LOG_SAMPLES = 4_000_000  # duration x translation (log) rate: 54 columns, 1.7 GB


def check_flight_size(
    src: str, key: str, duration: float, physics_rate: float, log_rate: float | None = None
) -> None:
    """Refuse a flight past the caps (:data:`MAX_DURATION_S`, :data:`MAX_PHYSICS_STEPS`,
    :data:`MAX_LOG_SAMPLES` at the log's rate)."""
    if duration > MAX_DURATION_S:
        raise ScenarioError(
            src, f"{key} {duration:g} s is over the limit of {MAX_DURATION_S:g} s (4 hours)"
        )
    steps = duration * physics_rate
    if steps > MAX_PHYSICS_STEPS:
        raise ScenarioError(
            src,
            f"{key} {duration:g} s at the physics rate {physics_rate:g} Hz is {steps:.3g} steps, "
            f"over the limit of {MAX_PHYSICS_STEPS:.3g}",
        )
    if log_rate is not None and duration * log_rate > MAX_LOG_SAMPLES:
        raise ScenarioError(
            src,
            f"{key} {duration:g} s logged at {log_rate:g} Hz is {duration * log_rate:.3g} samples, "
            f"over the limit of {MAX_LOG_SAMPLES:.3g} (lower 'rates.translation' or the duration)",
        )


# a scenario id names directories and files of a study (DIR/logs/ID/...): no separators,
# no leading dot, nothing a file system could read as a path of its own
_SAFE_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


def _data_dirs(kind: str) -> list[Path]:
    here = Path(__file__).resolve().parent.parent
    return [here.parent / "datasets" / kind, here / "_data" / kind]


def list_scenarios() -> list[str]:
    """Ids of the bundled scenarios."""
    names: set[str] = set()
    for d in _data_dirs("scenarios"):
        if d.is_dir():
            names.update(p.stem for p in d.glob("*.toml"))
    return sorted(names)


def _is_file(p: Path) -> bool:
    """``p.is_file()``, False for a name the system cannot look up (over NAME_MAX: ENAMETOOLONG,
    which ``Path.is_file`` raises) rather than an internal error."""
    try:
        return p.is_file()
    except OSError:
        return False


def _exists(p: Path) -> bool:
    try:
        return p.exists()
    except OSError:
        return False


def find_scenario(name: str) -> Path:
    """Path of a scenario given its id (``test1``) or a path to a TOML file."""
    p = Path(name)
    if p.suffix == ".toml" or _exists(p):
        if not _is_file(p):
            raise ScenarioError(name, "scenario file does not exist")
        return p
    for d in _data_dirs("scenarios"):
        cand = d / f"{name}.toml"
        if _is_file(cand):
            return cand
    known = ", ".join(list_scenarios()) or "none found"
    raise ScenarioError(name, f"unknown scenario; known scenarios: {known}")


def _read_toml(path: Path) -> dict[str, object]:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except OSError as err:
        raise ScenarioError(str(path), f"cannot read: {err.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:  # TOML is UTF-8
        raise ScenarioError(str(path), f"not valid TOML: {err}") from None


class _Table:
    """Typed access to one TOML table, with errors that name the file and the key."""

    def __init__(self, data: dict[str, object], src: str, prefix: str = "") -> None:
        self.data = data
        self.src = src
        self.prefix = prefix
        self.used: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def num(
        self,
        key: str,
        default: float | None = None,
        *,
        positive: bool = False,
        nonneg: bool = False,
    ) -> float:
        self.used.add(key)
        if key not in self.data:
            if default is None:
                raise ScenarioError(self.src, f"missing value '{self._name(key)}'")
            return default
        v = self.data[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ScenarioError(self.src, f"'{self._name(key)}' must be a finite number, got {v!r}")
        if positive and not v > 0:
            raise ScenarioError(self.src, f"'{self._name(key)}' must be positive, got {v!r}")
        if nonneg and v < 0:
            raise ScenarioError(self.src, f"'{self._name(key)}' must be >= 0, got {v!r}")
        return float(v)

    def vec(
        self,
        key: str,
        default: list[float] | None = None,
        n: int = 3,
        *,
        nonneg: bool = False,
        positive: bool = False,
    ) -> NDArray[np.float64]:
        self.used.add(key)
        if key not in self.data:
            if default is None:
                raise ScenarioError(self.src, f"missing value '{self._name(key)}'")
            return np.asarray(default, dtype=np.float64)
        v = self.data[key]
        ok = (
            isinstance(v, list)
            and len(v) == n
            and all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                for x in v
            )
        )
        if not ok:
            raise ScenarioError(
                self.src, f"'{self._name(key)}' must be {n} finite numbers, got {v!r}"
            )
        arr = np.asarray(v, dtype=np.float64)
        if nonneg and np.any(arr < 0):
            raise ScenarioError(self.src, f"'{self._name(key)}' must be >= 0, got {v!r}")
        if positive and np.any(arr <= 0):
            raise ScenarioError(self.src, f"'{self._name(key)}' must be positive, got {v!r}")
        return arr

    def text(self, key: str, default: str | None = None, choices: tuple[str, ...] = ()) -> str:
        self.used.add(key)
        if key not in self.data:
            if default is None:
                raise ScenarioError(self.src, f"missing value '{self._name(key)}'")
            return default
        v = self.data[key]
        if not isinstance(v, str):
            raise ScenarioError(self.src, f"'{self._name(key)}' must be a string, got {v!r}")
        if choices and v not in choices:
            raise ScenarioError(
                self.src, f"'{self._name(key)}' must be one of {', '.join(choices)}, got {v!r}"
            )
        return v

    def flag(self, key: str, default: bool) -> bool:
        self.used.add(key)
        v = self.data.get(key, default)
        if not isinstance(v, bool):
            raise ScenarioError(self.src, f"'{self._name(key)}' must be true or false, got {v!r}")
        return v

    def sub(self, key: str) -> _Table:
        self.used.add(key)
        v = self.data.get(key, {})
        if not isinstance(v, dict):
            raise ScenarioError(self.src, f"'{self._name(key)}' must be a table")
        return _Table(v, self.src, f"{self.prefix}{key}.")

    def check_unknown(self, allowed_extra: tuple[str, ...] = ()) -> None:
        extra = set(self.data) - self.used - set(allowed_extra)
        if extra:
            raise ScenarioError(
                self.src, f"unknown key(s) {', '.join(self._name(k) for k in sorted(extra))}"
            )


@dataclasses.dataclass(frozen=True)
class Gains:
    """Controller gains (paper Table I). Diagonals; SI after :meth:`attitude_si`."""

    kp: NDArray[np.float64]  # 1/s
    kd: NDArray[np.float64]  # N s/m
    kr: NDArray[np.float64]  # as written in the file, see attitude_form
    kw: NDArray[np.float64]
    gamma: NDArray[np.float64]
    l_do: NDArray[np.float64]  # 1/s
    l_wso: NDArray[np.float64]  # dimensionless
    attitude_form: str  # "cascade", "si" or "natural_frequency"
    attitude_wn: NDArray[np.float64]  # rad/s, used by "natural_frequency"
    attitude_damping: float  # used by "natural_frequency"

    def attitude_si(
        self, inertia: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(K_R, K_w)`` of eq. (10) in N m/rad and N m s/rad.

        ``cascade`` reads Table I as an angle loop ``K_R`` (1/s) feeding a rate loop ``K_w``
        (1/s): in eq. (10) form ``K_R,SI = J K_w K_R`` and ``K_w,SI = J K_w`` (critically
        damped at ``sqrt(K_R K_w)`` rad/s for the paper's values). ``si`` uses the numbers as
        given.
        """
        if self.attitude_form == "si":
            return self.kr.copy(), self.kw.copy()
        if self.attitude_form == "natural_frequency":
            wn = self.attitude_wn
            return inertia * wn * wn, 2.0 * self.attitude_damping * inertia * wn
        return inertia * self.kw * self.kr, inertia * self.kw


@dataclasses.dataclass(frozen=True)
class Plant:
    """What the simulated vehicle has beyond the model the laws assume (``[plant]``).

    Every default is off, and with every option off the plant is bitwise the model of
    :mod:`quadlog.sim.engine`'s docstring. The aerodynamic options follow RotorPy 3.0.0's
    ``Multirotor.compute_body_wrench`` (``rotorpy/vehicles/multirotor.py``) and use its
    coefficients and units, so that its vehicle files carry over unchanged:

    - ``rotor_drag`` ``[k_dx, k_dy, k_dz]`` (kg/rad, RotorPy's ``k_d, k_d, k_z``): the H-force
      ``-w_i K u_i`` of each rotor on its local airspeed ``u_i = u + w x r_i`` (rotor drag in
      the disc plane, induced inflow along the axis), scaled by that rotor's speed, applied at
      its hub. With it the plant has no centre-of-mass linear drag: ``drag.d`` is then what the
      laws assume. ``"from_d"``: the H-force that equals ``drag.d`` in hover,
      ``k_i = m d_i / (4 w_hover)``, taken from the vehicle's D when it is flown (so a
      replaced D carries over).
    - ``flapping`` (kg m/rad, ``k_flap``): the blade-flapping moment ``k_flap w_i (u_i x b3)``.
    - ``translational_lift`` (kg/m, ``k_h``): thrust ``+ k_h (u_ix^2 + u_iy^2)`` per rotor.
    - ``thrust_map_error``: the plant's thrust coefficient is ``1 + e`` times the one the
      controllers' allocation uses (a wrong thrust map; -0.5 to 0.5).
    - ``battery_sag`` (1/min): the fraction of the commanded rotor speed the motors lose per
      minute of flight as the battery voltage drops (0 to 0.5; 0.02 is about a 4S pack going
      from 16.4 V to 14.8 V in 5 min).

    Quadratic body drag on the 3-D airspeed norm (RotorPy's ``c_D``) is ``drag.quadratic``
    with ``drag.quadratic_form = "norm"`` (mass-normalised: ``c_D / m``).
    """

    rotor_drag: NDArray[np.float64] = dataclasses.field(
        default_factory=lambda: np.zeros(3)
    )  # kg/rad
    rotor_drag_from_d: bool = False
    flapping: float = 0.0  # kg m/rad
    translational_lift: float = 0.0  # kg/m
    thrust_map_error: float = 0.0
    battery_sag: float = 0.0  # 1/min

    @property
    def rotor_aero(self) -> bool:
        """Whether the per-rotor aerodynamics are on (any of the first three options)."""
        return bool(
            self.rotor_drag_from_d
            or np.any(self.rotor_drag > 0)
            or self.flapping > 0
            or self.translational_lift > 0
        )

    def to_dict(self) -> dict[str, object]:
        return {
            "rotor_drag": "from_d" if self.rotor_drag_from_d else self.rotor_drag.tolist(),
            "flapping": self.flapping,
            "translational_lift": self.translational_lift,
            "thrust_map_error": self.thrust_map_error,
            "battery_sag": self.battery_sag,
        }


def _plant(t: _Table, base: Plant) -> Plant:
    """Parse a ``[plant]`` table over ``base`` (the vehicle's, for a scenario's override)."""
    from_d = base.rotor_drag_from_d
    rd = base.rotor_drag
    if "rotor_drag" in t.data and t.data["rotor_drag"] == "from_d":
        t.used.add("rotor_drag")
        from_d = True
        rd = np.zeros(3)
    elif "rotor_drag" in t.data:
        raw = t.data["rotor_drag"]
        if isinstance(raw, str):
            raise ScenarioError(
                t.src, f"'{t.prefix}rotor_drag' must be 3 numbers >= 0 or \"from_d\", got {raw!r}"
            )
        rd = t.vec("rotor_drag", nonneg=True)
        from_d = False
    p = Plant(
        rotor_drag=rd,
        rotor_drag_from_d=from_d,
        flapping=t.num("flapping", base.flapping, nonneg=True),
        translational_lift=t.num("translational_lift", base.translational_lift, nonneg=True),
        thrust_map_error=t.num("thrust_map_error", base.thrust_map_error),
        battery_sag=t.num("battery_sag", base.battery_sag, nonneg=True),
    )
    t.check_unknown(("notes",))
    if not -0.5 <= p.thrust_map_error <= 0.5:
        raise ScenarioError(
            t.src,
            f"'{t.prefix}thrust_map_error' must be from -0.5 to 0.5, got {p.thrust_map_error:g}",
        )
    if p.battery_sag > 0.5:
        raise ScenarioError(
            t.src,
            f"'{t.prefix}battery_sag' must be from 0 to 0.5 per minute, got {p.battery_sag:g}",
        )
    return p


@dataclasses.dataclass(frozen=True)
class Vehicle:
    """A quadrotor: mass, inertia, rotors, drag and gains. Units SI."""

    name: str
    description: str
    mass: float  # kg
    inertia: NDArray[np.float64]  # diagonal, kg m^2
    arm_length: float  # m, centre to rotor
    thrust_to_weight: float
    motor_time_constant: float  # s, first-order lag of rotor speed
    rotor_max_speed: float  # rad/s
    torque_coefficient: float  # m, yaw torque per unit rotor thrust
    drag_d: NDArray[np.float64]  # 1/s, mass-normalised D diagonal
    drag_rotor_speed_dependent: bool
    drag_quadratic: NDArray[np.float64]  # 1/m, body axes
    gains: Gains
    source: str
    # "axis": c_i |u_i| u_i per body axis (PX4/ArduPilot); "norm": c_i |u| u_i (airspeed norm)
    drag_quadratic_form: str = "axis"
    # logged thrust: "newton" (the thrust column, N) or "normalized" (thrust / maximum thrust,
    # times 1 + thrust_scale_error: a normalised-thrust map that is off by that fraction)
    thrust_log: str = "newton"
    thrust_scale_error: float = 0.0
    # the normalised thrust's map depends on airspeed: the log holds thrust / maximum thrust
    # (times 1 + thrust_scale_error) divided by 1 + thrust_airspeed_error |u| (u the true
    # airspeed, m/s), so that thrust = k_T (1 + k_u |u|) T with k_u = thrust_airspeed_error
    thrust_airspeed_error: float = 0.0
    # rotor columns logged: "speeds" (rotor_speed_*, rad/s), "commands" (motor_command_*,
    # 0..1: each rotor's thrust over its maximum, (w / w_max)^2, as PX4's actuator_motors,
    # from the rotor speed the motor has reached, i.e. without its lag), "both" or "none"
    # (neither: only the collective thrust, as many logs); a scenario's motor_log overrides
    motor_log: str = "speeds"
    plant: Plant = dataclasses.field(default_factory=Plant)
    # N s^2/rad^2 when the file gives it (then thrust_to_weight is derived from it)
    thrust_coefficient: float | None = None
    rotor_min_speed: float | None = None  # rad/s; None: a tenth of rotor_max_speed

    @property
    def k_f(self) -> float:
        """Rotor thrust coefficient, N s^2/rad^2: as given, else from the thrust-to-weight
        ratio."""
        if self.thrust_coefficient is not None:
            return self.thrust_coefficient
        return self.thrust_to_weight * self.mass * G / (4.0 * self.rotor_max_speed**2)

    @property
    def min_rotor_speed(self) -> float:
        """The lowest rotor speed (rad/s) the motors run at."""
        if self.rotor_min_speed is not None:
            return self.rotor_min_speed
        return 0.1 * self.rotor_max_speed

    @property
    def hover_speed(self) -> float:
        return math.sqrt(self.mass * G / (4.0 * self.k_f))

    def allocation(self) -> NDArray[np.float64]:
        """``[f, tau_x, tau_y, tau_z] = A @ T`` for rotor thrusts ``T`` (quad X, PX4 order)."""
        a = self.arm_length / math.sqrt(2.0)
        pos = np.array([[a, a], [-a, -a], [a, -a], [-a, a]])  # front-right, back-left, ...
        spin = np.array([1.0, 1.0, -1.0, -1.0])
        out: NDArray[np.float64] = np.vstack(
            [np.ones(4), -pos[:, 1], pos[:, 0], spin * self.torque_coefficient]
        )
        return out


@dataclasses.dataclass(frozen=True)
class Sensors:
    """Feedback chain: motion capture over a radio link, velocity from it, IMU, attitude.

    Defaults are the project's assumptions for an indoor mocap set-up like the paper's.
    """

    mocap_rate: float = 50.0  # Hz
    mocap_latency: float = 0.02  # s, capture to controller (radio link)
    pos_noise: float = 0.001  # m, std per axis
    vel_filter_hz: float = 15.0  # first-order low-pass on the finite-difference velocity
    att_noise: float = 0.003  # rad, std per axis of the onboard attitude estimate
    gyro_noise: float = 0.005  # rad/s, std per sample
    gyro_bias: float = 0.005  # rad/s, std of the per-flight constant bias
    acc_noise: float = 0.05  # m/s^2, std per sample
    acc_bias: float = 0.05  # m/s^2, std of the per-flight constant bias
    # m/s^2, body FRD: a constant accelerometer offset on top of that bias, the same on every
    # flight of the scenario (one IMU's mounting and calibration: a vehicle configuration's)
    acc_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # onboard position/velocity estimate: "complementary" (IMU-propagated, corrected by the
    # delayed mocap against the estimate at capture time, as flight controllers do) or
    # "differentiate" (position held, velocity = low-passed finite difference of mocap)
    estimator: str = "complementary"
    estimator_bandwidth_hz: float = 2.0  # complementary filter bandwidth
    # m/s^2: each rotor's vibration in the accelerometer at hover speed, at its rotation
    # frequency (an imbalance: in the disc plane rotating with the rotor, and along its axis),
    # scaling with (w / w_hover)^2 and sampled at the physics rate (no anti-alias filter)
    acc_vibration: float = 0.0
    # onboard attitude: "truth" (the true attitude with white noise att_noise) or
    # "complementary" (gyro-propagated, pulled towards that noisy attitude with the bandwidth
    # below: the estimate then lags and carries the gyro bias as an offset bias / (2 pi f))
    attitude_estimator: str = "truth"
    attitude_bandwidth_hz: float = 1.0


@dataclasses.dataclass(frozen=True)
class Limits:
    """The bounds a run must stay within; leaving one ends it, marked diverged (``[limits]``).

    A tracking flight that is this far off has failed whatever the method: the bounds are wide
    so that no flight that recovers is cut, and finite so that a run that blows up is caught
    when it starts to, not reported with an RMSE of kilometres.
    """

    position_error: float = 10.0  # m, true position from the reference
    estimate_error: float = 5.0  # m, onboard position estimate from the true position
    tilt: float = 90.0  # deg, b3 from the vertical (beyond 90: upside down)

    def as_array(self) -> NDArray[np.float64]:
        """The kernel's ``lim`` array (:data:`quadlog.sim.engine.LIM_LAYOUT`)."""
        return pack(
            LIM_LAYOUT,
            {
                "position_error_m": self.position_error,
                "estimate_error_m": self.estimate_error,
                "tilt_rad": math.radians(self.tilt),
            },
        )

    def describe(self, cause: int) -> str:
        """The bound a cause code (``quadlog.sim.engine.DIVERGENCE_CAUSES``) stands for."""
        texts = {
            1: f"position error above {self.position_error:g} m",
            2: f"onboard position estimate more than {self.estimate_error:g} m off the truth",
            3: f"tilt beyond {self.tilt:g} deg",
            4: "non-finite state (the simulation blew up)",
        }
        return texts.get(cause, "unknown cause")


@dataclasses.dataclass(frozen=True)
class Scenario:
    """A closed-loop experiment definition."""

    id: str
    title: str
    vehicle: Vehicle
    methods: tuple[str, ...]
    proposed: str  # the method the scenario showcases (default for `quadlog sim`)
    duration: float  # s
    metric_start: float  # s, RMSE is taken over [metric_start, duration]
    runs: int
    trajectory: dict[str, Any]
    traj_table: NDArray[np.float64]  # (4, 2 + 3 MAX_TERMS)
    wind: dict[str, Any]
    wind_base: NDArray[np.float64]
    wind_fans: NDArray[np.float64]
    wind_gust_scale: float  # s, time scale of the gust spectrum
    sensors: Sensors
    physics_rate: float
    attitude_rate: float
    translation_rate: float
    paper: dict[str, Any]
    source: str
    toml_text: str
    ref_table: NDArray[np.float64] = dataclasses.field(
        default_factory=lambda: np.zeros((0, 19))
    )  # a sampled reference (quadlog.sim.fields.TABLE_COLUMNS) replacing the sinusoids
    limits: Limits = dataclasses.field(default_factory=Limits)
    # the settings a sweep changed (quadlog.sim.variants), empty for the scenario as written
    variant: dict[str, Any] = dataclasses.field(default_factory=dict)

    def law_params(self, method: str) -> NDArray[np.float64]:
        g = self.vehicle.gains
        return law_params(
            self.vehicle.mass, g.kp, g.kd, self.vehicle.drag_d, g.gamma, g.l_do, g.l_wso
        )

    def true_wind_summary(self) -> dict[str, object]:
        return dict(self.wind)


def load_vehicle(name: str, src: str = "") -> Vehicle:
    """Load ``datasets/vehicles/NAME.toml`` (or a path to a vehicle TOML)."""
    p = Path(name)
    if not (p.suffix == ".toml" and _is_file(p)):
        for d in _data_dirs("vehicles"):
            if _is_file(d / f"{name}.toml"):
                p = d / f"{name}.toml"
                break
        else:
            known = sorted({f.stem for d in _data_dirs("vehicles") for f in d.glob("*.toml")})
            raise ScenarioError(
                src or name,
                f"unknown vehicle {name!r} (bundled: {', '.join(known) or 'none'}; or a path to "
                "a vehicle TOML)",
            )
    data = _read_toml(p)
    t = _Table(data, str(p))
    drag = t.sub("drag")
    gains = t.sub("gains")
    ass = t.sub("assumed")
    plant = _plant(t.sub("plant"), Plant())
    g = Gains(
        kp=gains.vec("kp", positive=True),
        kd=gains.vec("kd", positive=True),
        kr=gains.vec("kr", positive=True),
        kw=gains.vec("kw", positive=True),
        gamma=gains.vec("gamma", nonneg=True),
        l_do=gains.vec("l_do", nonneg=True),
        l_wso=gains.vec("l_wso", nonneg=True),
        attitude_form=gains.text(
            "attitude_form", "cascade", ("cascade", "si", "natural_frequency")
        ),
        attitude_wn=gains.vec("attitude_natural_frequency", [0.0, 0.0, 0.0], nonneg=True),
        attitude_damping=gains.num("attitude_damping", 1.0, positive=True),
    )
    gains.check_unknown()
    if g.attitude_form == "natural_frequency" and np.any(g.attitude_wn <= 0):
        raise ScenarioError(str(p), "'gains.attitude_natural_frequency' must be 3 positive numbers")
    mass = ass.num("mass", positive=True)
    w_max = ass.num("rotor_max_speed", positive=True)
    k_thrust: float | None = None
    if "thrust_coefficient" in ass.data:
        if "thrust_to_weight" in ass.data:
            raise ScenarioError(
                str(p), "give 'assumed.thrust_coefficient' or 'assumed.thrust_to_weight', not both"
            )
        k_thrust = ass.num("thrust_coefficient", positive=True)
        twr = 4.0 * k_thrust * w_max**2 / (mass * G)
    else:
        twr = ass.num("thrust_to_weight", positive=True)
    w_lo: float | None = None
    if "rotor_min_speed" in ass.data:
        w_lo = ass.num("rotor_min_speed", nonneg=True)
        if w_lo >= w_max:
            raise ScenarioError(
                str(p),
                f"'assumed.rotor_min_speed' {w_lo:g} rad/s must be below "
                f"'assumed.rotor_max_speed' {w_max:g} rad/s",
            )
    v = Vehicle(
        name=t.text("name", p.stem),
        description=t.text("description", ""),
        mass=mass,
        inertia=ass.vec("inertia", positive=True),
        arm_length=ass.num("arm_length", positive=True),
        thrust_to_weight=twr,
        motor_time_constant=ass.num("motor_time_constant", positive=True),
        rotor_max_speed=w_max,
        torque_coefficient=ass.num("torque_coefficient", positive=True),
        drag_d=drag.vec("d", nonneg=True),
        drag_rotor_speed_dependent=drag.flag("rotor_speed_dependent", False),
        drag_quadratic=drag.vec("quadratic", [0.0, 0.0, 0.0], nonneg=True),
        gains=g,
        source=str(p),
        drag_quadratic_form=drag.text("quadratic_form", "axis", ("axis", "norm")),
        thrust_log=ass.text("thrust_log", "newton", ("newton", "normalized")),
        thrust_scale_error=ass.num("thrust_scale_error", 0.0),
        thrust_airspeed_error=ass.num("thrust_airspeed_error", 0.0),
        motor_log=ass.text("motor_log", "speeds", MOTOR_LOGS),
        plant=plant,
        thrust_coefficient=k_thrust,
        rotor_min_speed=w_lo,
    )
    for tab in (t, drag, ass):
        tab.check_unknown(("notes",))
    lo, hi = MASS_RANGE
    if not lo <= v.mass <= hi:
        raise ScenarioError(
            str(p), f"'assumed.mass' must be from {lo:g} to {hi:g} kg, got {v.mass:g}"
        )
    if v.thrust_to_weight <= 1.0:
        raise ScenarioError(
            str(p),
            f"thrust_to_weight must exceed 1, got {v.thrust_to_weight:g}"
            + (" (from 'assumed.thrust_coefficient')" if k_thrust is not None else ""),
        )
    return v


def _sines(terms: list[tuple[float, float, float]]) -> list[float]:
    row = [0.0] * (2 + 3 * MAX_TERMS)
    row[1] = float(len(terms))
    for k, (a, w, ph) in enumerate(terms):
        row[2 + 3 * k : 5 + 3 * k] = [a, w, ph]
    return row


def _knots(t: _Table) -> NDArray[np.float64]:
    """``[trajectory] kind = "knots"``: the reference through ``knots`` (rows of
    :data:`quadlog.core.knots.KNOT_COLUMNS` numbers, as ``quadlog plan`` writes them), sampled
    at ``rate`` Hz (default 100) by :func:`quadlog.core.knots.sample_knots`."""
    raw = t.data.get("knots")
    t.used.add("knots")
    rows = raw if isinstance(raw, list) else []
    ok = all(
        isinstance(r, list)
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in r)
        for r in rows
    )
    arr = np.asarray(rows if ok and rows else [], dtype=np.float64)
    why = check_knots(arr) if ok else "every knot must be a list of numbers"
    if why is not None:
        raise ScenarioError(t.src, f"'trajectory.knots': {why}")
    rate = t.num("rate", 100.0, positive=True)
    return sample_knots(arr, rate)


def _trajectory(t: _Table) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The sinusoid table, and the sampled reference (0 rows unless ``kind = "knots"``)."""
    kind = t.text("kind", choices=("hover", "circle", "lemniscate", "knots"))
    tab = np.zeros((4, 2 + 3 * MAX_TERMS))
    ref = np.zeros((0, 19))
    if kind == "knots":
        ref = _knots(t)
        tab[0, :] = _sines([])
        tab[1, :] = _sines([])
        tab[2, :] = _sines([])
        tab[3, :] = _sines([])
        tab[:3, 0] = ref[0, 1:4]
        tab[3, 0] = ref[0, 16]
    elif kind == "hover":
        pos = t.vec("position")
        tab[0, :] = _sines([])
        tab[1, :] = _sines([])
        tab[2, :] = _sines([])
        tab[3, :] = _sines([])
        tab[:3, 0] = pos
        tab[3, 0] = t.num("yaw", 0.0)
    elif kind == "circle":
        r = t.num("radius", positive=True)
        speed = t.num("speed", positive=True)
        h = t.num("height", positive=True)
        c = t.vec("center", [0.0, 0.0], n=2)
        w = speed / r
        # p_d = [r sin(w t), r cos(w t), -h] (DESIGN.md), cos = sin(. + pi/2)
        tab[0, :] = _sines([(r, w, 0.0)])
        tab[1, :] = _sines([(r, w, math.pi / 2)])
        tab[2, :] = _sines([])
        tab[3, :] = _sines([])
        tab[0, 0], tab[1, 0], tab[2, 0] = c[0], c[1], -h
        tab[3, 0] = t.num("yaw", 0.0)
    else:  # lemniscate of Gerono with height and yaw excitation
        ax = t.num("size_x", positive=True)
        ay = t.num("size_y", positive=True)
        period = t.num("period", positive=True)
        h = t.num("height", positive=True)
        dz = t.num("height_amplitude", 0.0, nonneg=True)
        pz = t.num("height_period", period, positive=True)
        yaw_amp = t.num("yaw_amplitude", 0.0, nonneg=True)
        yaw_period = t.num("yaw_period", period, positive=True)
        w = 2 * math.pi / period
        tab[0, :] = _sines([(ax, w, 0.0)])
        tab[1, :] = _sines([(ay / 2.0, 2 * w, 0.0)])
        tab[2, :] = _sines([(dz, 2 * math.pi / pz, 0.0)] if dz > 0 else [])
        tab[3, :] = _sines([(yaw_amp, 2 * math.pi / yaw_period, 0.0)] if yaw_amp > 0 else [])
        tab[2, 0] = -h
        tab[3, 0] = t.num("yaw", 0.0)
    t.check_unknown(("notes",))
    return tab, ref


def _wind(t: _Table) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    kind = t.text("kind", "none", ("none", "constant", "gusty", "fans"))
    base = np.zeros(8)
    fans = np.zeros((0, 10))
    scale = t.num("gust_time_scale", 1.0, positive=True)
    if kind in ("constant", "gusty"):
        base[:3] = t.vec("velocity", [0.0, 0.0, 0.0])
    if kind == "gusty":
        base[3] = t.num("gust_std", nonneg=True)
    if kind == "fans":
        raw = t.data.get("fan", [])
        t.used.add("fan")
        if not isinstance(raw, list) or not raw:
            raise ScenarioError(t.src, "wind kind 'fans' needs at least one [[wind.fan]] table")
        rows = []
        for i, fd in enumerate(raw):
            ft = _Table(fd, t.src, f"wind.fan[{i}].")
            pos = ft.vec("position")
            direction = ft.vec("direction", [1.0, 0.0, 0.0])
            nrm = float(np.linalg.norm(direction))
            if nrm == 0:
                raise ScenarioError(t.src, f"wind.fan[{i}].direction must not be zero")
            rows.append(
                [
                    *pos,
                    *(direction / nrm),
                    ft.num("max_speed", positive=True),
                    ft.num("core_length", positive=True),
                    ft.num("radius", positive=True),
                    ft.num("spread", nonneg=True),
                ]
            )
            ft.check_unknown(("notes",))
        fans = np.asarray(rows, dtype=np.float64)
        base[:3] = t.vec("velocity", [0.0, 0.0, 0.0])
        base[3] = t.num("gust_std", 0.0, nonneg=True)
        base[4] = t.num("turbulence", 0.0, nonneg=True)
    # a wind that grows with height (ArduPilot SITL's SIM_WIND_T = 0: exponent 0.5, 60 m)
    law = t.text("height_law", "none", ("none", "power"))
    if law == "power":
        base[5] = t.num("exponent", 0.5, positive=True)
        base[6] = t.num("ref_height", positive=True)
        base[7] = t.num("ground_z", 0.0)
    t.check_unknown(("notes",))
    return base, fans, scale


def load_scenario(name: str) -> Scenario:
    """Load a scenario by id (``test1``) or path; raises :class:`ScenarioError` on bad input."""
    path = find_scenario(name)
    data = _read_toml(path)  # first: says an unreadable or non-UTF-8 file in one line
    text = path.read_text(encoding="utf-8")
    src = str(path)
    t = _Table(data, src)
    vehicle = load_vehicle(t.text("vehicle"), src)
    if "drag" in data:  # per-scenario drag model overrides (e.g. rotor-speed-dependent drag)
        dt_ = t.sub("drag")
        vehicle = dataclasses.replace(
            vehicle,
            drag_d=dt_.vec("d", list(vehicle.drag_d), nonneg=True),
            drag_rotor_speed_dependent=dt_.flag(
                "rotor_speed_dependent", vehicle.drag_rotor_speed_dependent
            ),
            drag_quadratic=dt_.vec("quadratic", list(vehicle.drag_quadratic), nonneg=True),
            drag_quadratic_form=dt_.text(
                "quadratic_form", vehicle.drag_quadratic_form, ("axis", "norm")
            ),
        )
        dt_.check_unknown(("notes",))
    if "plant" in data:  # per-scenario plant options over the vehicle's (e.g. a study's sweep)
        vehicle = dataclasses.replace(vehicle, plant=_plant(t.sub("plant"), vehicle.plant))
    if "motor_log" in data:  # which rotor columns the log holds, over the vehicle's
        vehicle = dataclasses.replace(
            vehicle, motor_log=t.text("motor_log", vehicle.motor_log, MOTOR_LOGS)
        )
    methods = data.get("methods", list(METHODS))
    t.used.add("methods")
    if not isinstance(methods, list) or not methods:
        raise ScenarioError(src, "'methods' must be a non-empty list of method ids")
    for m in methods:
        if m not in METHODS:
            raise ScenarioError(src, str(UnknownMethodError(str(m), METHODS)))
    traj_t = t.sub("trajectory")
    wind_t = t.sub("wind")
    sens_t = t.sub("sensors")
    rates_t = t.sub("rates")
    lim_t = t.sub("limits")
    dl = Limits()
    limits = Limits(
        position_error=lim_t.num("position_error", dl.position_error, positive=True),
        estimate_error=lim_t.num("estimate_error", dl.estimate_error, positive=True),
        tilt=lim_t.num("tilt", dl.tilt, positive=True),
    )
    lim_t.check_unknown(("notes",))
    if limits.tilt > 180.0:
        raise ScenarioError(src, f"'limits.tilt' must be at most 180 deg, got {limits.tilt:g}")
    defaults = Sensors()
    kw: dict[str, Any] = {}
    for f in dataclasses.fields(Sensors):
        if f.name == "estimator":
            kw[f.name] = sens_t.text(f.name, defaults.estimator, ("complementary", "differentiate"))
        elif f.name == "attitude_estimator":
            kw[f.name] = sens_t.text(
                f.name, defaults.attitude_estimator, ("truth", "complementary")
            )
        elif f.name == "acc_offset":
            off = sens_t.vec(f.name, list(defaults.acc_offset))
            kw[f.name] = (float(off[0]), float(off[1]), float(off[2]))
        else:
            kw[f.name] = sens_t.num(f.name, getattr(defaults, f.name), nonneg=True)
    sensors = Sensors(**kw)
    sens_t.check_unknown(("notes",))
    if sensors.mocap_rate <= 0:
        raise ScenarioError(src, "'sensors.mocap_rate' must be positive")
    if sensors.attitude_estimator == "complementary" and sensors.attitude_bandwidth_hz <= 0:
        raise ScenarioError(src, "'sensors.attitude_bandwidth_hz' must be positive")
    physics = rates_t.num("physics", 1000.0, positive=True)
    if physics > MAX_PHYSICS_RATE_HZ:
        raise ScenarioError(
            src, f"'rates.physics' {physics:g} Hz is over the limit of {MAX_PHYSICS_RATE_HZ:g} Hz"
        )
    attitude = rates_t.num("attitude", 1000.0, positive=True)
    translation = rates_t.num("translation", 100.0, positive=True)
    rates_t.check_unknown(("notes",))
    for label, r in (
        ("attitude", attitude),
        ("translation", translation),
        ("sensors.mocap_rate", sensors.mocap_rate),
    ):
        ratio = physics / r
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ScenarioError(
                src, f"'{label}' rate {r} Hz must divide the physics rate {physics} Hz"
            )
    traj, ref = _trajectory(traj_t)
    base, fans, scale = _wind(wind_t)
    paper = data.get("paper", {})
    t.used.add("paper")
    duration = t.num("duration", 30.0, positive=True)
    metric_start = t.num("metric_start", 0.0, nonneg=True)
    check_flight_size(src, "'duration'", duration, physics, translation)
    runs = t.num("runs", 3.0, positive=True)
    if runs != int(runs) or runs > MAX_RUNS:
        raise ScenarioError(
            src, f"'runs' must be a whole number from 1 to {MAX_RUNS}, got {runs:g}"
        )
    if metric_start >= duration:
        raise ScenarioError(
            src, f"'metric_start' {metric_start} must be below 'duration' {duration}"
        )
    sc_id = t.text("id", path.stem)
    if not _SAFE_ID.fullmatch(sc_id):
        raise ScenarioError(
            src,
            f"'id' {sc_id!r} must be 1-64 letters, digits, '_', '-' or '.', starting with a "
            "letter or digit (it names the run's files)",
        )
    sc = Scenario(
        id=sc_id,
        title=t.text("title", path.stem),
        vehicle=vehicle,
        methods=tuple(methods),
        proposed=t.text("proposed", str(methods[0]), tuple(METHODS)),
        duration=duration,
        metric_start=metric_start,
        runs=int(runs),
        trajectory=dict(traj_t.data),
        traj_table=traj,
        wind=dict(wind_t.data) if wind_t.data else {"kind": "none"},
        wind_base=base,
        wind_fans=fans,
        wind_gust_scale=scale,
        sensors=sensors,
        physics_rate=physics,
        attitude_rate=attitude,
        translation_rate=translation,
        paper=paper if isinstance(paper, dict) else {},
        source=src,
        toml_text=text,
        ref_table=ref,
        limits=limits,
    )
    t.check_unknown(("notes", "description"))
    return sc
