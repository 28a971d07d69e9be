"""``plan``: a flight designed so that D, the wind and an autopilot's drag parameters are
determined, written as missions a ground station loads (:mod:`quadlog.plan` designs it,
:mod:`quadlog.io.writers.mission` writes it).

A typed request in (:class:`PlanRequest`, every default stated once here), a typed answer out
(:class:`PlanAnswer`). Outputs by the suffix of each path: ``.plan`` (QGroundControl),
``.waypoints`` / ``.txt`` (``QGC WPL 110``), ``.csv`` (the reference trajectory), ``.toml``
(a quadlog scenario that flies the reference in the simulator).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from quadlog.errors import InvalidValueError, QuadlogError
from quadlog.io.writers.mission import (
    CMD_CHANGE_SPEED,
    CMD_CONDITION_YAW,
    CMD_RTL,
    CMD_TAKEOFF,
    CMD_WAYPOINT,
    FRAME_MISSION,
    FRAME_RELATIVE_ALT,
    MissionItem,
)
from quadlog.plan import PURPOSES, Limits, Plan, PlanError, PlanVehicle, Space
from quadlog.workflows.requests import Autopilot

__all__ = [
    "DEFAULT_BOX",
    "DEFAULT_NOISE",
    "OUTPUT_SUFFIXES",
    "PlanAnswer",
    "PlanRequest",
    "mission_items",
    "parse_box",
    "parse_expected_wind",
    "parse_home",
    "parse_noise",
    "plan",
]

DEFAULT_BOX = (30.0, 30.0, 10.0)  # m: room when neither --box nor --radius is given
RADIUS_HEIGHT = 10.0  # m: the cylinder's height with --radius
DEFAULT_TILT = 35.0  # deg: at most, and never beyond the vehicle's thrust-to-weight limit
DEFAULT_SPEED = 15.0  # m/s: the fastest pass considered without --max-speed
DEFAULT_YAW_RATE = 90.0  # deg/s
# residual noise without a calibrated vehicle file: 0.3 m/s^2 with a 20 ms correlation time,
# typical of a multirotor's filtered accelerometer in flight (vibration, gusts, model error)
DEFAULT_NOISE = (0.3, 0.02)
OUTPUT_SUFFIXES = (".plan", ".waypoints", ".txt", ".csv", ".toml")


def _numbers(text: str, name: str, n: int, what: str) -> list[float]:
    try:
        vals = [float(x) for x in str(text).split(",")]
    except ValueError:
        vals = []
    if len(vals) != n or not all(math.isfinite(x) for x in vals):
        raise InvalidValueError(name, f"expected {what}, got {text!r}")
    return vals


def parse_box(text: str) -> tuple[float, float, float]:
    """``--box X,Y,Z`` (m): three positive numbers."""
    v = _numbers(text, "--box", 3, "X,Y,Z in metres (north, east, up)")
    if min(v) <= 0:
        raise InvalidValueError("--box", f"every side must be positive, got {text!r}")
    return (v[0], v[1], v[2])


def parse_home(text: str) -> tuple[float, float, float]:
    """``--home LAT,LON,ALT`` (deg, deg, m above mean sea level) on the globe."""
    from quadlog.plan.mission import check_home

    v = _numbers(text, "--home", 3, "LAT,LON,ALT (deg, deg, m above mean sea level)")
    why = check_home(v[0], v[1], v[2])
    if why is not None:
        raise InvalidValueError("--home", why)
    return (v[0], v[1], v[2])


def parse_expected_wind(text: str) -> tuple[float, float, float]:
    """``--expected-wind W`` (a speed, m/s, from the north: planned as ``(W, 0, 0)`` NED) or
    ``X,Y,Z`` (m/s NED, the velocity of the air)."""
    parts = str(text).split(",")
    if len(parts) == 1:
        v = _numbers(text, "--expected-wind", 1, "a speed W or X,Y,Z in m/s")
        if v[0] < 0:
            raise InvalidValueError("--expected-wind", f"a speed must be >= 0, got {text!r}")
        return (v[0], 0.0, 0.0)
    w = _numbers(text, "--expected-wind", 3, "a speed W or X,Y,Z in m/s (NED)")
    return (w[0], w[1], w[2])


def parse_noise(text: str) -> tuple[float, float]:
    """``--noise SD[,TAU]``: the residual's standard deviation (m/s^2) and correlation time (s;
    default the white noise of a 100 Hz log, 0.005 s)."""
    parts = str(text).split(",")
    v = _numbers(text, "--noise", len(parts), "SD or SD,TAU (m/s^2, s)") if len(parts) <= 2 else []
    if not v:
        raise InvalidValueError("--noise", f"expected SD or SD,TAU, got {text!r}")
    tau = v[1] if len(v) == 2 else 0.005
    if v[0] <= 0 or tau <= 0:
        raise InvalidValueError("--noise", f"both numbers must be positive, got {text!r}")
    return (v[0], tau)


@dataclasses.dataclass(frozen=True)
class PlanRequest:
    """What ``quadlog plan`` is asked: the vehicle (a bundled name or a vehicle TOML), an
    optional calibrated model (``drag``: identify's drag.toml or calibrate's vehicle.toml: its
    D, quadratic term and residual RMS), what the flight is for, the room (``box`` X, Y, Z or
    ``radius``), the limits, the expected wind, a time budget, the home position and the
    autopilot the mission is for."""

    vehicle: str
    drag: str | None = None
    purpose: str = "all"
    box: tuple[float, float, float] | None = None
    radius: float | None = None
    max_speed: float | None = None
    max_tilt: float | None = None  # deg
    expected_wind: tuple[float, float, float] = (0.0, 0.0, 0.0)
    duration: float | None = None
    home: tuple[float, float, float] | None = None
    autopilot: Autopilot | str = Autopilot.px4
    noise: tuple[float, float] | None = None  # m/s^2, s (over the drag file's)
    outputs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        try:
            ap = Autopilot(str(getattr(self.autopilot, "value", self.autopilot)))
        except ValueError:
            raise InvalidValueError(
                "--autopilot", f"must be px4 or ardupilot, got {self.autopilot!r}"
            ) from None
        set_(self, "autopilot", ap)
        if self.purpose not in PURPOSES:
            raise InvalidValueError(
                "--for", f"must be one of {', '.join(PURPOSES)}, got {self.purpose!r}"
            )
        if self.box is not None and self.radius is not None:
            raise InvalidValueError("--box/--radius", "give one of them, not both")
        for name, val in (
            ("--radius", self.radius),
            ("--max-speed", self.max_speed),
            ("--max-tilt", self.max_tilt),
            ("--duration", self.duration),
        ):
            if val is not None and not (math.isfinite(val) and val > 0):
                raise InvalidValueError(name, f"must be a positive number, got {val!r}")
        if self.max_tilt is not None and self.max_tilt >= 90:
            raise InvalidValueError("--max-tilt", f"must be below 90 deg, got {self.max_tilt:g}")
        for out in self.outputs:
            if Path(out).suffix.lower() not in OUTPUT_SUFFIXES:
                raise InvalidValueError(
                    "-o",
                    f"{out}: the suffix picks the format, one of {', '.join(OUTPUT_SUFFIXES)}",
                )
        needs_home = [o for o in self.outputs if Path(o).suffix.lower() != ".csv"]
        needs_home = [o for o in needs_home if Path(o).suffix.lower() != ".toml"]
        if needs_home and self.home is None:
            raise InvalidValueError(
                "--home", f"a mission ({needs_home[0]}) needs the home position LAT,LON,ALT"
            )

    def command_line(self) -> str:
        """The ``quadlog plan`` command that makes this plan."""
        parts = ["quadlog plan", f"--vehicle {self.vehicle}"]
        if self.drag is not None:
            parts.append(f"--drag {self.drag}")
        parts.append(f"--for {self.purpose}")
        if self.radius is not None:
            parts.append(f"--radius {self.radius:g}")
        elif self.box is not None:
            parts.append("--box " + ",".join(f"{x:g}" for x in self.box))
        if any(self.expected_wind):
            parts.append("--expected-wind " + ",".join(f"{x:g}" for x in self.expected_wind))
        for opt, val in (
            ("--max-speed", self.max_speed),
            ("--max-tilt", self.max_tilt),
            ("--duration", self.duration),
        ):
            if val is not None:
                parts.append(f"{opt} {val:g}")
        if self.home is not None:
            parts.append("--home " + ",".join(f"{x:.10g}" for x in self.home))
        parts.append(f"--autopilot {self.autopilot}")
        parts += [f"-o {o}" for o in self.outputs]
        return " ".join(parts)


def _vehicle(req: PlanRequest) -> tuple[PlanVehicle, str]:
    """The planner's vehicle and the name a scenario gives it (the file's path or its name)."""
    from quadlog.sim.scenario import load_vehicle

    try:
        veh = load_vehicle(req.vehicle, "--vehicle")
    except QuadlogError as err:
        raise InvalidValueError("--vehicle", str(err).removeprefix("--vehicle: ")) from None
    d = tuple(float(x) for x in veh.drag_d)
    c = tuple(float(x) for x in veh.drag_quadratic)
    # a vehicle with a bluff-body term is fitted with it (identify --model quadratic): a linear
    # fit would fold it into D
    form = "quadratic" if max(c[0], c[1]) > 0 else "linear"
    noise, tau = DEFAULT_NOISE
    default = f"default {noise:g} m/s^2, {1000 * tau:g} ms"
    source = f"{default}: no calibrated vehicle file (give --drag vehicle.toml or --noise)"
    model_note = None
    calibrated = None
    if req.drag is not None:
        from quadlog.identify.dragfile import read_drag_model

        model, _, _, _ = read_drag_model(req.drag)
        d = tuple(float(x) for x in model.d)
        c = tuple(float(x) for x in model.c)
        form = "quadratic" if model.form in ("quadratic", "aero") else "linear"
        model_note = _model_note(model.form, req.drag)
        calibrated = model.form
        assumed = f"{1000 * tau:g} ms correlation time assumed"
        if model.heldout_rms is not None:
            noise = model.heldout_rms
            source = (
                f"the held-out residual RMS of {req.drag} (the mean over --model auto's "
                f"left-out calibration flights, fitted axes), {assumed}"
            )
        elif model.rmse:
            noise = float(np.sqrt(np.mean(np.square(model.rmse))))
            source = (
                f"the in-sample residual RMS of {req.drag} (fitted axes; no held-out RMS: "
                f"not calibrated with --model auto), {assumed}"
            )
        else:
            source = (
                f"{default}: {req.drag} has no residual RMS (a drag.toml, or a vehicle.toml "
                "written before quadlog kept it; give --noise)"
            )
    if req.noise is not None:
        noise, tau = req.noise
        source = f"--noise {noise:g},{tau:g}"
    pv = PlanVehicle(
        name=veh.name,
        mass=veh.mass,
        thrust_to_weight=veh.thrust_to_weight,
        d=(d[0], d[1], d[2]),
        c=(c[0], c[1], c[2]),
        form=form,
        noise=noise,
        noise_time=tau,
        noise_source=source,
        calibrated_form=calibrated,
        form_note=model_note,
        # identify leaves z out when d3 comes out below zero: a vehicle without vertical drag
        # (d3 = 0) is planned on x and y
        z_axis=d[2] > 0,
    )
    bundled = not (Path(req.vehicle).suffix == ".toml" and Path(req.vehicle).is_file())
    return pv, req.vehicle if bundled else str(Path(req.vehicle).resolve())


def _model_note(form: str, path: str) -> str | None:
    """What of a calibrated ``form`` the plan leaves out (None: the whole model is planned)."""
    if form == "rotor":
        return (
            f"{path} holds a rotor model (D scaled by sum(w)/rotor_ref): planned as linear "
            "with the scale at 1 (rotor_ref is the calibration's median rotor-speed sum); the "
            "half-widths are for identify --model linear"
        )
    if form == "aero":
        return (
            f"{path} holds an aero model (D scaled by sum(w)/rotor_ref, c |u| u, lift on z): "
            "planned as quadratic with the scale at 1 (rotor_ref is the calibration's median "
            "rotor-speed sum) and without the lift term; the half-widths are for identify "
            "--model quadratic"
        )
    return None


@dataclasses.dataclass
class PlanAnswer:
    """The plan, the request and the files written."""

    request: PlanRequest
    plan: Plan
    written: list[str] = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict[str, object]:
        p = self.plan
        tune_params = _tune_parameters(p, str(self.request.autopilot))
        return {
            "vehicle": p.vehicle.name,
            "for": p.purpose,
            "autopilot": str(self.request.autopilot),
            "room": p.space.describe(),
            "duration_s": p.duration,
            "heading_span_deg": p.heading_span,
            "airspeed_range_m_s": list(p.airspeed),
            "expected_wind_m_s": list(p.limits.wind),
            "max_ground_speed_m_s": p.ground_speed_max,
            "max_tilt_deg": p.tilt_max,
            "limits": {
                "max_speed_m_s": p.limits.max_speed,
                "max_tilt_deg": math.degrees(p.limits.max_tilt),
                "accel_m_s2": p.limits.accel,
            },
            "inside_room": p.outside == 0.0,
            "model": {
                "planned": p.vehicle.form,
                "calibrated": p.vehicle.calibrated_form,
                "note": p.vehicle.form_note,
            },
            "noise": {
                "sd_m_s2": p.vehicle.noise,
                "correlation_time_s": p.vehicle.noise_time,
                "source": p.vehicle.noise_source,
            },
            "predicted": [
                {
                    "model": q.model,
                    "quantity": _label(q.name),
                    "expected": q.value,
                    "half_width_95": q.half_width,
                    "target": q.target if math.isfinite(q.target) else None,
                    "met": q.met if math.isfinite(q.target) else None,
                }
                for q in p.predictions
            ],
            "tune_parameters": tune_params,
            "legs": [
                {
                    "start_s": t0,
                    "duration_s": leg.duration,
                    "kind": leg.kind,
                    "course_deg": math.degrees(leg.course) % 360.0,
                    "speed_m_s": leg.speed,
                    "yaw_deg": math.degrees(leg.yaw) % 360.0,
                    "reason": leg.reason,
                }
                for leg, t0 in p.legs
            ],
            "notes": list(p.notes),
            "command": self.request.command_line(),
            "written": list(self.written),
        }


def _label(name: str) -> str:
    return name.replace("[0]", "")


def _tune_parameters(p: Plan, autopilot: str) -> list[dict[str, object]]:
    """The autopilot parameters' predicted values and 95 % intervals (BCOEF = 1/k: the
    interval of ``k`` inverted; unbounded where it reaches zero), or "switched off"."""
    prefix = "EKF2_" if autopilot == "px4" else "EK3_DRAG_"
    out: list[dict[str, object]] = []
    for q in p.predictions:
        if q.model != "tune":
            continue
        if q.name == "mcoef":
            name, unit = f"{prefix}MCOEF", "1/s"
            val: float | None = q.value
            ci: list[float | None] = [q.value - q.half_width, q.value + q.half_width]
        else:
            name, unit = f"{prefix}BCOEF_{q.name[-1].upper()}", "kg/m^2"
            k_lo, k_hi = q.value - q.half_width, q.value + q.half_width
            val = 1.0 / q.value if q.value > 0 else None
            ci = [1.0 / k_hi if k_hi > 0 else None, 1.0 / k_lo if k_lo > 0 else None]
        if q.note:
            out.append(
                {
                    "name": name,
                    "unit": unit,
                    "expected": 0.0,
                    "ci95": None,
                    "half_width_95": None,
                    "action": "disable (0)",
                    "note": "tune will switch this term off: its predicted 95 % interval "
                    f"reaches zero (pseudo-true {q.value:.4g}, +- {q.half_width:.3g})",
                }
            )
            continue
        lo, hi = ci
        hw = (hi - lo) / 2 if lo is not None and hi is not None else None
        out.append(
            {
                "name": name,
                "unit": unit,
                "expected": val,
                "ci95": ci,
                "half_width_95": hw,
                "action": "set",
                "note": None,
            }
        )
    return out


def _space(req: PlanRequest) -> Space:
    if req.radius is not None:
        return Space(2 * req.radius, 2 * req.radius, RADIUS_HEIGHT, radius=req.radius)
    box = req.box if req.box is not None else DEFAULT_BOX
    return Space(box[0], box[1], box[2])


def plan(req: PlanRequest) -> PlanAnswer:
    """Design the flight (raises :class:`InvalidValueError` naming the limit and the number
    for limits that cannot hold it) and write each output."""
    veh, veh_name = _vehicle(req)
    space = _space(req)
    if space.high - space.low < 1.0 or min(space.x, space.y) <= 2 * space.margin:
        raise InvalidValueError(
            "--box" if req.radius is None else "--radius",
            f"{space.describe()} leaves no room inside the {space.margin:g} m margin "
            "(at least 2 m across and 3 m high)",
        )
    vehicle_tilt = math.degrees(veh.tilt_limit)
    notes: list[str] = []
    tilt = DEFAULT_TILT if req.max_tilt is None else req.max_tilt
    if tilt > vehicle_tilt:
        notes.append(
            f"tilt limited to {vehicle_tilt:.1f} deg: beyond it 80 % of the thrust of a "
            f"thrust-to-weight {veh.thrust_to_weight:.2g} vehicle no longer holds height"
        )
        tilt = vehicle_tilt
    lim = Limits(
        max_speed=DEFAULT_SPEED if req.max_speed is None else req.max_speed,
        max_tilt=math.radians(tilt),
        accel=5.0,
        yaw_rate=math.radians(DEFAULT_YAW_RATE),
        wind=req.expected_wind,
    )
    from quadlog.plan.design import design

    try:
        result = design(
            veh,
            space,
            lim,
            req.purpose,
            str(req.autopilot),
            req.duration,
            speed_given=req.max_speed is not None,
        )
    except PlanError as err:
        raise InvalidValueError(err.key, err.reason) from None
    result.notes.extend(notes)
    if veh.form_note is not None:
        result.notes.append(veh.form_note)
    if veh.form == "quadratic" and req.purpose != "tune":
        result.notes.append(
            "the vehicle has a quadratic (bluff-body) drag term: the identify half-widths are "
            "for identify --wind --model quadratic"
        )
    if req.expected_wind == (0.0, 0.0, 0.0):
        result.notes.append(
            "calm air expected (no --expected-wind): the wind is fitted all the same"
        )
    ans = PlanAnswer(req, result)
    _write(ans, veh_name)
    return ans


def _write(ans: PlanAnswer, vehicle_name: str) -> None:
    from quadlog.io.atomic import check_output_path

    req = ans.request
    for out in req.outputs:
        check_output_path(out, [p for p in (req.drag, req.vehicle) if p and Path(p).exists()])
    if any(Path(o).suffix.lower() in (".plan", ".waypoints", ".txt") for o in req.outputs):
        from quadlog.plan.mission import tangent_error

        far = float(np.max(np.linalg.norm(ans.plan.knots[:, 1:3], axis=1)))
        assert req.home is not None
        err = tangent_error(req.home[0], far)
        ans.plan.notes.append(
            "mission: local NED to latitude/longitude on the tangent plane at home (flat "
            f"earth, WGS-84 radii; {far:.0f} m from home at most, an error of about "
            f"{1000 * err:.2g} mm); the autopilot flies the waypoints with its own "
            "accelerations, close to the planned reference (the .csv and .toml carry it exactly)"
        )
    for out in req.outputs:
        suffix = Path(out).suffix.lower()
        if suffix == ".plan":
            _write_qgc(ans, out)
        elif suffix in (".waypoints", ".txt"):
            from quadlog.io.writers.mission import write_wpl

            assert req.home is not None
            write_wpl(out, mission_items(ans.plan, req.home), req.home)
        elif suffix == ".csv":
            from quadlog.io.writers.mission import write_trajectory_csv

            write_trajectory_csv(
                out, ans.plan.table(50.0), req.home, [f"made by: {req.command_line()}"]
            )
        else:
            from quadlog.io.writers.mission import write_scenario

            stem = "".join(ch if ch.isalnum() or ch in "_-." else "-" for ch in Path(out).stem)
            write_scenario(
                out,
                scenario_id=(stem or "plan")[:64].lstrip(".-_") or "plan",
                title=f"quadlog plan for {req.purpose}: {ans.plan.space.describe()}",
                vehicle=vehicle_name,
                knots=ans.plan.knots,
                wind=ans.plan.limits.wind,
            )
        ans.written.append(str(out))


def mission_items(p: Plan, home: tuple[float, float, float]) -> list[MissionItem]:
    """Take-off, then per waypoint the speed (when it changes), the heading and the waypoint,
    then return to launch (:mod:`quadlog.plan.mission`)."""
    from quadlog.plan.mission import ned_to_geodetic, waypoints

    nan = math.nan
    wps = waypoints(p)
    geo = ned_to_geodetic(home, np.asarray([w.ned for w in wps]))
    first = ned_to_geodetic(home, np.asarray([[0.0, 0.0, p.knots[0, 3]]]))[0]
    items: list[MissionItem] = [
        MissionItem(
            CMD_TAKEOFF,
            FRAME_RELATIVE_ALT,
            (0.0, 0.0, 0.0, nan, float(first[0]), float(first[1]), float(first[2])),
        ),
    ]
    speed = None
    yaw = None
    for w, g in zip(wps, geo, strict=True):
        if speed is None or abs(w.speed - speed) > 1e-6:
            items.append(
                MissionItem(
                    CMD_CHANGE_SPEED, FRAME_MISSION, (1.0, w.speed, -1.0, 0.0, 0.0, 0.0, 0.0)
                )
            )
            speed = w.speed
        if yaw is None or abs(w.yaw - yaw) > 1e-6:
            items.append(
                MissionItem(
                    CMD_CONDITION_YAW,
                    FRAME_MISSION,
                    (w.yaw, DEFAULT_YAW_RATE, 0.0, 0.0, 0.0, 0.0, 0.0),
                )
            )
            yaw = w.yaw
        items.append(
            MissionItem(
                CMD_WAYPOINT,
                FRAME_RELATIVE_ALT,
                (w.hold, 0.5, 0.0, w.yaw, float(g[0]), float(g[1]), float(g[2])),
            )
        )
    items.append(MissionItem(CMD_RTL, FRAME_MISSION, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)))
    return items


def _write_qgc(ans: PlanAnswer, out: str) -> None:
    from quadlog.io.writers.mission import qgc_plan, write_qgc_plan
    from quadlog.plan.mission import ned_to_geodetic

    req = ans.request
    assert req.home is not None
    sp = ans.plan.space
    if sp.radius is not None:
        ang = np.linspace(0, 2 * math.pi, 24, endpoint=False)
        corners = np.stack([sp.radius * np.cos(ang), sp.radius * np.sin(ang), np.zeros(24)], axis=1)
    else:
        hx, hy = sp.x / 2, sp.y / 2
        corners = np.array([[hx, -hy, 0], [hx, hy, 0], [-hx, hy, 0], [-hx, -hy, 0]], dtype=float)
    fence = [(float(a), float(b)) for a, b, _ in ned_to_geodetic(req.home, corners)]
    doc = qgc_plan(
        mission_items(ans.plan, req.home),
        req.home,
        str(req.autopilot),
        cruise_speed=max(ans.plan.ground_speed_max, 1.0),
        hover_speed=max(ans.plan.ground_speed_max, 1.0),
        fence=fence,
    )
    write_qgc_plan(out, doc)
