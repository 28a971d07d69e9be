"""The ArduPilot profile: a DataFlash log's raw topics (:mod:`quadlog.io.containers.dataflash`)
into FlightLog columns (:func:`dataflash_to_flightlog_columns`).

ArduPilot is natively NED world (relative to the EKF origin) / FRD body, like PX4 and
:mod:`quadlog.conventions`: no frame conversion, only the choice of sources and alignment (the
PX4 profile's builder, :mod:`quadlog.io.profiles.px4`). A log of a vehicle that is not a
multicopter (Rover, Plane, Sub, ...) is profiled all the same, so that ``info`` and ``report``
describe it, with ``vehicle_class`` and ``vehicle_description`` in the log's metadata; the
plausibility check every fit runs first (:func:`quadlog.model.flightlog.implausible`: identify,
replay, tune) refuses it in one line naming the vehicle type, and so it refuses a log that never
leaves the ground (``airborne_s`` 0: height above the ground level less than 1 m throughout,
the ground level being the 95th percentile of ``p_z``).

Which EKF, which core
    ``AHRS_EKF_TYPE`` (3: EKF3, the ``XKF*`` / ``XKQ`` messages; 2: EKF2, ``NKF*`` / ``NKQ*``),
    else whichever the log holds (EKF3 first). The primary core is the one the EKF logs as
    primary, ``XKF4.PI`` / ``NKF4.PI`` (its most frequent value; a change during the flight
    is reported), else the parameter ``EK3_PRIMARY`` (EKF3), else core 0. Cores are the ``C``
    column of ``XKF1``/``XKF2``/``XKQ`` (Copter >= 4.0) or separate message types on older
    firmware (EKF2: ``NKF1..5`` core 0, ``NKF6..10`` core 1; ``NKQ1``, ``NKQ2``).
    ``info["ekf"]`` says what was chosen and why.

Time base
    The primary core's ``XKF1``/``NKF1`` samples (``TimeUS``), where the attitude also has data:
    position and velocity are then exact, as in the PX4 profile.

Columns (source, method)
    - ``p_*`` (m), ``v_*`` (m/s): ``XKF1.PN,PE,PD`` / ``VN,VE,VD`` of the primary core, exact.
    - ``q_*``: ``XKQ.Q1..Q4`` (EKF3; scalar first, body to NED), else ``NKQ1``/``NKQ2`` (the
      core's), else ``ATT.Roll,Pitch,Yaw`` (degrees, ZYX Euler), slerp.
    - ``omega_*`` (rad/s, FRD), ``acc_*`` (m/s^2, FRD specific force): ``IMU.GyrX..`` /
      ``IMU.AccX..`` of the IMU the primary core uses (core k runs on the k-th IMU set in
      ``EK3_IMU_MASK`` / ``EK2_IMU_MASK``, default 3: core 0 IMU 0, core 1 IMU 1), window mean
      onto the time base; not bias corrected.
    - ``thrust_normalized`` (0..1): ``CTUN.ThO``, the collective thrust demand in ArduPilot's
      thrust space (AP_MotorsMulticopter ``get_throttle()``, linear in thrust: the thrust curve
      ``MOT_THST_EXPO`` and ``MOT_SPIN_*`` are applied after it, on the way to the motors).
      ``thrust`` (N) would be ``m g ThO / MOT_THST_HOVER`` and needs the mass; the hover value
      is in ``info["motor_model"]``.
    - ``motor_command_i`` (0..1, each motor's thrust over its maximum, as PX4's
      ``actuator_motors``): ``RCOU`` of the channel whose ``SERVOn_FUNCTION`` is motor i (33..),
      through the motor model: ``a = (pwm - MOT_PWM_MIN) / (MOT_PWM_MAX - MOT_PWM_MIN)``,
      ``s = (a - MOT_SPIN_MIN) / (MOT_SPIN_MAX - MOT_SPIN_MIN)`` clipped to 0..1, thrust
      ``(1 - e) s + e s^2`` with ``e = MOT_THST_EXPO`` (the inverse of ArduPilot's
      ``apply_thrust_curve_and_volt_scaling``, battery voltage scaling ignored).
    - ``rotor_speed_i`` (rad/s): ``ESC.RPM`` of instance ``i - 1`` * 2 pi / 60, where ESC
      telemetry is logged and not zero. ``info["thrust"]`` lists which thrust sources the log
      gave (``identify`` uses rotor speeds first, then thrust).
    - ``p_d_*``, ``v_d_*``, ``a_d_*``: ``PSCN.TPN``/``PSCE.TPE``/``PSCD.TPD`` (``TVN``... and
      ``TAN``...; Copter >= 4.2), else ``PSC.TPX,TPY`` / ``TVX,TVY`` with ``CTUN.DAlt`` /
      ``CTUN.DCRt`` for the vertical (its height above home moved onto the EKF's origin by the
      median of ``-PD - CTUN.Alt``); ``yaw_d``: ``ATT.DesYaw``. Previous-sample hold; a group
      not logged over the whole time base is left out, the reason in ``info["dropped"]``.
    - ``px4_wind_x``, ``px4_wind_y`` (NED, m/s): the EKF's wind ``XKF2.VWN,VWE`` (``NKF2`` for
      EKF2) of the primary core: the autopilot wind columns, named as PX4's so that every
      consumer treats them alike. Left out, with ``info["autopilot_wind"]["status"] = "not
      estimated by the autopilot"``, where EKF3 drag fusion is off (``EK3_DRAG_BCOEF_X/Y`` and
      ``EK3_DRAG_MCOEF`` 0, or EKF2, which has none) and no airspeed sensor is fitted
      (``ARSPD_TYPE`` 0 or absent), or where the logged wind is exactly 0 throughout: the EKF
      then does not estimate wind, and its zeros are no reference.
    - ``drag_acc_x/y``, ``drag_acc_n``: EKF3's drag samples, 0.2 s means of the primary
      core's IMU (:data:`EKF3_DRAG_WINDOW_S`, :func:`_drag_samples`), what ``ardupilot_drag``
      and ``tune --autopilot ardupilot`` fuse; ``info["drag_samples"]`` says how many.
    - ``acc_bias_x/y/z`` (m/s^2): EKF3's accelerometer bias, ``XKF2.AX/AY/AZ`` of the primary
      core, which the EKF subtracts from each drag sample (EKF2 logs none).
    - ``landed`` (0/1): the land detector's events, ``EV`` 18/11 landed, 28 in air; the EKF's
      wind states are inhibited on the ground. ``info["land_state"]`` lists the events.
    - ``air_density`` (kg/m^3): ``BARO.Press / (287.05 (BARO.Temp + 273.15))`` of the first
      barometer, linear; its mean is ``info["air_density"]``.
    - Simulator logs (SITL): the simulator's own state as a separate truth stream,
      ``p_true_*`` / ``v_true_*`` from ``SIM2`` (relative to home, shifted onto the EKF origin)
      where logged, and ``q_true_*`` from ``SIM.Q1..Q4``; the ``SIM_WIND_*`` parameters in
      ``info["sim_wind"]``, and the wind the simulator applied as ``wind_x, wind_y, wind_z``:
      SITL's wind (``SIM_WIND_SPD`` from ``SIM_WIND_DIR``, degrees true it blows from) scaled,
      for ``SIM_WIND_T = 0`` (square law), by ``sqrt(h / SIM_WIND_T_ALT)`` below
      ``SIM_WIND_T_ALT``, with ``h`` the barometric altitude (``BARO.Alt``, what SITL scales
      with; AP_HAL_SITL ``SITL_State``), and zero before the simulator switches it on (5 s
      after start, then a fast first-order ramp, not modelled). Turbulence
      (``SIM_WIND_TURB``) is not in the column and is reported.

``info`` also holds ``vehicle`` (firmware, vehicle type, frame), ``parameters_from`` and the
PX4 profile's ``rates``/``dropped``/``interpolation``/``columns`` records.
"""

from __future__ import annotations

import math
from typing import Any, TypedDict

import numpy as np
from numpy.typing import NDArray

from quadlog.core.rotations import euler_to_quat
from quadlog.core.signal import slerp
from quadlog.io.align import gaps
from quadlog.io.containers.dataflash import instance_mask
from quadlog.io.errors import LogReadError
from quadlog.io.profiles.px4 import SampledSource, SourceBuilder, bin_events, window_means
from quadlog.io.raw import RawLog, Series

__all__ = [
    "ARDUPILOT_PROFILE_TOPICS",
    "MULTICOPTER",
    "dataflash_to_flightlog_columns",
    "sitl_wind_ned",
    "vehicle_class",
]

ARDUPILOT_PROFILE_TOPICS: tuple[str, ...] = (
    "XKF1", "XKF2", "XKF4", "XKQ", "NKF1", "NKF2", "NKF4", "NKF6", "NKF7", "NKQ", "NKQ1",
    "NKQ2", "ATT", "IMU", "IMU2", "IMU3", "CTUN", "RCOU", "ESC", "PSCN", "PSCE", "PSCD", "PSC",
    "BARO", "SIM", "SIM2", "ORGN", "EV",
)  # fmt: skip
"""Message types :func:`dataflash_to_flightlog_columns` can use."""

MULTICOPTER = "copter"
_AIRBORNE_M = 1.0  # m above the ground level (the 95th percentile of p_z) counts as airborne
_R_AIR = 287.05  # J/(kg K), dry air
_RPM_TO_RAD_S = 2.0 * np.pi / 60.0
_EKF_MSGS = {
    3: {"kf1": "XKF1", "kf2": "XKF2", "kf4": "XKF4", "q": "XKQ", "mask": "EK3_IMU_MASK"},
    2: {"kf1": "NKF1", "kf2": "NKF2", "kf4": "NKF4", "q": "NKQ", "mask": "EK2_IMU_MASK"},
}


def vehicle_class(raw: RawLog) -> tuple[str, str]:
    """``("multicopter", ...)`` for a Copter log, else the vehicle type the firmware names
    (``"rover"``, ``"plane"``, ...; ``"unknown"``), with the firmware string."""
    md = raw.metadata
    kind = md.get("vehicle_type")
    what = str(md.get("firmware") or "firmware not named in the log")
    if kind == MULTICOPTER:
        return "multicopter", what
    return (str(kind) if kind else "unknown"), what


def _params(raw: RawLog) -> dict[str, float]:
    p: dict[str, float] = raw.metadata.get("parameters") or {}
    return p


def _core_series(raw: RawLog, name: str, core: int) -> Series | None:
    """The samples of message ``name`` for EKF ``core``: its ``C`` instance, or, on firmware that
    logs cores as separate types, ``NKF1`` -> ``NKF6`` and ``NKQ`` -> ``NKQ1``/``NKQ2``."""
    s = raw.series.get(name)
    if s is not None and len(s) and "C" in s.fields:
        m = instance_mask(s, core, raw)
        return _subset(s, m) if m.any() else None
    if name.startswith("NKF") and name[3:].isdigit():
        s = raw.series.get(f"NKF{int(name[3:]) + 5 * core}")
    elif name == "NKQ":
        s = raw.series.get(f"NKQ{core + 1}") or (raw.series.get("NKQ") if core == 0 else None)
    elif core != 0:
        return None
    return s if s is not None and len(s) else None


def _subset(s: Series, m: NDArray[np.bool_]) -> Series:
    return Series(
        topic=s.topic,
        msgtype=s.msgtype,
        stamp_ns=s.stamp_ns[m],
        log_time_ns=s.log_time_ns[m],
        fields={k: v[m] for k, v in s.fields.items()},
        frame_id=s.frame_id,
        stamp_source=s.stamp_source,
    )


class EkfChoice(TypedDict):
    """The EKF whose states the profile reads, its core and IMU, and why each."""

    ekf: int
    ekf_reason: str
    core: int
    core_reason: str
    primary_switches: int
    imu: int
    imu_reason: str
    messages: dict[str, str]


def _choose_ekf(raw: RawLog) -> EkfChoice:
    p = _params(raw)
    etype = p.get("AHRS_EKF_TYPE")
    have3 = "XKF1" in raw.series and len(raw.series["XKF1"]) > 0
    have2 = "NKF1" in raw.series and len(raw.series["NKF1"]) > 0
    if etype in (2.0, 3.0) and (have3 if etype == 3.0 else have2):
        ekf = int(etype)
        why = f"AHRS_EKF_TYPE = {int(etype)}"
    elif have3 or have2:
        ekf = 3 if have3 else 2
        why = f"AHRS_EKF_TYPE = {etype!r} names no logged EKF; EKF{ekf} is the one the log holds"
    else:
        raise LogReadError(
            raw.path,
            "the ArduPilot profile needs the EKF's position and velocity (XKF1 or NKF1), "
            "and the log has neither",
        )
    msgs = _EKF_MSGS[ekf]
    kf4 = raw.series.get(msgs["kf4"])
    core, core_why, switches = 0, "core 0 (no primary logged)", 0
    if kf4 is not None and len(kf4) and "PI" in kf4.fields:
        own = kf4
        if "C" in kf4.fields:  # every core logs the same primary index: read core 0's
            own = _subset(kf4, instance_mask(kf4, 0, raw))
        pi = np.asarray(own.fields["PI"]).astype(np.int64)
        values, counts = np.unique(pi, return_counts=True)
        core = int(values[np.argmax(counts)])
        switches = int(np.count_nonzero(np.diff(pi)))
        core_why = f"{msgs['kf4']}.PI (the primary core the EKF logs; most frequent value)"
    elif ekf == 3 and "EK3_PRIMARY" in p:
        core = int(p["EK3_PRIMARY"])
        core_why = "parameter EK3_PRIMARY"
    mask = int(p.get(msgs["mask"], 3))
    imus = [i for i in range(8) if mask >> i & 1] or [0]
    imu = imus[core] if core < len(imus) else imus[0]
    return {
        "ekf": ekf,
        "ekf_reason": why,
        "core": core,
        "core_reason": core_why,
        "primary_switches": switches,
        "imu": imu,
        "imu_reason": f"core {core} runs on the {core + 1}. IMU set in {msgs['mask']} = {mask}",
        "messages": msgs,
    }


def _imu_series(raw: RawLog, imu: int) -> Series | None:
    s = raw.series.get("IMU")
    if s is not None and len(s) and "I" in s.fields:
        m = instance_mask(s, imu, raw)
        return _subset(s, m) if m.any() else None
    s = raw.series.get("IMU" if imu == 0 else f"IMU{imu + 1}")
    return s if s is not None and len(s) else None


def sitl_wind_ned(
    params: dict[str, float], height: NDArray[np.float64]
) -> tuple[NDArray[np.float64], dict[str, Any]] | None:
    """The wind ArduPilot's SITL applies at barometric height ``height`` (m): ``(n, 3)`` NED m/s
    with its description, or None when the log has no ``SIM_WIND_SPD``. Square law
    (``SIM_WIND_T = 0``): ``SIM_WIND_SPD * sqrt(max(h, 0) / SIM_WIND_T_ALT)`` below
    ``SIM_WIND_T_ALT``; other wind types hold the speed constant (and say so)."""
    if "SIM_WIND_SPD" not in params:
        return None
    spd = float(params["SIM_WIND_SPD"])
    frm = float(params.get("SIM_WIND_DIR", 0.0))
    wtype = int(params.get("SIM_WIND_T", 0))
    t_alt = float(params.get("SIM_WIND_T_ALT", 60.0))
    h = np.maximum(np.asarray(height, dtype=np.float64), 0.0)
    speed = np.full(h.shape, spd)
    if wtype == 0 and t_alt > 0:
        below = h < t_alt
        speed[below] = spd * np.sqrt(h[below] / t_alt)
        model = f"square law: SIM_WIND_SPD * sqrt(h / {t_alt:g} m) below {t_alt:g} m"
    else:
        model = f"SIM_WIND_T = {wtype}: constant with height (not the square law)"
    # SITL: wind_ef = -(cos dir, sin dir, 0) * speed; the air moves towards dir + 180
    d = math.radians(frm)
    w = np.stack([-np.cos(d) * speed, -np.sin(d) * speed, np.zeros_like(speed)], axis=1)
    desc = {
        "SIM_WIND_SPD": spd,
        "SIM_WIND_DIR": frm,
        "SIM_WIND_TURB": params.get("SIM_WIND_TURB"),
        "SIM_WIND_T": wtype,
        "SIM_WIND_T_ALT": t_alt,
        "SIM_WIND_DIR_Z": params.get("SIM_WIND_DIR_Z"),
        "model": model,
        "height": "barometric altitude BARO.Alt (what SITL scales the wind with)",
        "ned_at_full_speed": [-math.cos(d) * spd, -math.sin(d) * spd, 0.0],
    }
    return w, desc


def _time_base(
    raw: RawLog, ekf: EkfChoice
) -> tuple[NDArray[np.int64], Series, Series | None, str]:
    kf1 = _core_series(raw, ekf["messages"]["kf1"], ekf["core"])
    if kf1 is None:
        raise LogReadError(
            raw.path, f"no {ekf['messages']['kf1']} samples of EKF core {ekf['core']}"
        )
    qname = ekf["messages"]["q"]
    qs = _core_series(raw, qname, ekf["core"])
    att_src = "quaternion"
    if qs is None or not all(f in qs.fields for f in ("Q1", "Q2", "Q3", "Q4")):
        qs = raw.series.get("ATT")
        att_src = "euler"
        if qs is None or len(qs) == 0:
            raise LogReadError(raw.path, f"no attitude: neither {qname} nor ATT is logged")
    src = SampledSource(kf1, 0)
    ok = np.all(np.isfinite(src.values(("PN", "PE", "PD", "VN", "VE", "VD"))), axis=1)
    ns = kf1.stamp_ns[src.index]
    lo = max(int(ns[ok][0]) if ok.any() else 0, int(qs.stamp_ns.min()))
    hi = min(int(ns[ok][-1]) if ok.any() else 0, int(qs.stamp_ns.max()))
    keep = ok & (ns >= lo) & (ns <= hi)
    if np.count_nonzero(keep) < 2:
        raise LogReadError(
            raw.path, f"{kf1.topic} and the attitude overlap in fewer than 2 samples"
        )
    idx = src.index[keep]
    sub = _subset(kf1, np.isin(np.arange(len(kf1)), idx))
    return sub.stamp_ns, sub, qs, att_src


def dataflash_to_flightlog_columns(
    raw: RawLog,
) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:
    """The ArduPilot profile: FlightLog columns (NED/FRD, SI) from a DataFlash :class:`RawLog`
    read with (at least) :data:`ARDUPILOT_PROFILE_TOPICS`. See the module for every column.

    Raises
    ------
    LogReadError
        No EKF position/velocity or attitude; they do not overlap. (A log of another vehicle
        than a multicopter is profiled all the same, for ``info`` and ``report``;
        ``info["vehicle_class"]`` names it and the plausibility check that identify, replay and
        tune run first, :func:`quadlog.model.flightlog.implausible`, refuses it.)
    """
    p = _params(raw)
    kind, firmware = vehicle_class(raw)
    ekf = _choose_ekf(raw)
    tb, kf1, qs, att_src = _time_base(raw, ekf)
    b = SourceBuilder(raw, tb)
    core = ekf["core"]
    b.cols["t"] = b.t.copy()
    b.sources["t"] = f"{kf1.topic}.TimeUS (core {core})"
    for axis, (pf, vf) in zip("xyz", (("PN", "VN"), ("PE", "VE"), ("PD", "VD")), strict=True):
        b.cols[f"p_{axis}"] = kf1.field(pf)
        b.cols[f"v_{axis}"] = kf1.field(vf)
        b.sources[f"p_{axis}"] = f"{kf1.topic}.{pf}"
        b.sources[f"v_{axis}"] = f"{kf1.topic}.{vf}"
    b.methods["p"] = b.methods["v"] = "exact (time base)"
    b.rates[kf1.topic] = SampledSource(kf1, b.t0_ns).summary()

    assert qs is not None
    q_src = SampledSource(qs, b.t0_ns)
    b.rates.setdefault(qs.topic, q_src.summary())
    if att_src == "quaternion":
        qv = q_src.values(("Q1", "Q2", "Q3", "Q4"))
        names = [f"{qs.topic}.Q{i}" for i in range(1, 5)]
    else:
        e = np.radians(q_src.values(("Roll", "Pitch", "Yaw")))
        qv = euler_to_quat(e[:, 0], e[:, 1], e[:, 2])
        names = ["ATT.Roll,Pitch,Yaw (ZYX Euler, degrees)"] * 4
    ok = np.all(np.isfinite(qv), axis=1) & (np.linalg.norm(qv, axis=1) > 0.5)
    b.put(("q_w", "q_x", "q_y", "q_z"), slerp(q_src.t[ok], qv[ok], b.t), names,
          "slerp, normalised, w >= 0")  # fmt: skip

    imu = _imu_series(raw, ekf["imu"])
    if imu is not None:
        isrc = SampledSource(imu, b.t0_ns)
        b.rates.setdefault(f"{imu.topic}[{ekf['imu']}]", isrc.summary())
        b.continuous(("omega_x", "omega_y", "omega_z"), isrc, ("GyrX", "GyrY", "GyrZ"))
        b.continuous(("acc_x", "acc_y", "acc_z"), isrc, ("AccX", "AccY", "AccZ"))
        drag_facts = _drag_samples(b, imu, p)
    else:
        b.dropped["acc"] = b.dropped["omega"] = f"IMU {ekf['imu']} is not logged"
        drag_facts = {"why": f"IMU {ekf['imu']} is not logged"}
    _ekf_accel_bias(b, raw, ekf)
    landed_facts = _land_state(b, raw)

    thrust_sources: list[str] = []
    ctun = b.source("CTUN")
    if (
        ctun is not None
        and "ThO" in ctun.series.fields
        and b.continuous(("thrust_normalized",), ctun, ("ThO",))
    ):
        thrust_sources.append("thrust_normalized from CTUN.ThO (collective, thrust space)")
    motor = _motor_model(p)
    if _motor_commands(b, p, motor):
        thrust_sources.append("motor_command_i from RCOU through the motor model")
    if _rotor_speeds(b, raw):
        thrust_sources.append("rotor_speed_i from ESC.RPM")
    _setpoints(b, raw, ekf)
    wind_info = _autopilot_wind(b, raw, p, ekf)
    rho = _air_density(b, raw)
    sim = _truth(b, raw, p)

    ground = float(np.percentile(b.cols["p_z"], 95))  # NED: the lowest heights flown
    up = (ground - b.cols["p_z"]) > _AIRBORNE_M
    dt = np.diff(b.t, append=b.t[-1])
    airborne_s = float(np.sum(dt[up]))
    info: dict[str, Any] = {
        "profile": "ardupilot",
        "vehicle_class": kind,
        "vehicle_description": firmware,
        "airborne_s": airborne_s,
        "airborne_rule": f"more than {_AIRBORNE_M:g} m above the 95th percentile of p_z",
        "frames": "NED world (EKF origin) / FRD body (ArduPilot native, no conversion)",
        "vehicle": {
            "firmware": raw.metadata.get("firmware"),
            "vehicle_type": raw.metadata.get("vehicle_type"),
            "frame": raw.metadata.get("frame"),
            "is_simulation": raw.metadata.get("is_simulation"),
        },
        "ekf": {k: v for k, v in ekf.items() if k != "messages"},
        "attitude": f"{qs.topic} ({'quaternion' if att_src == 'quaternion' else 'Euler angles'})",
        "time_base": {
            "topic": kf1.topic,
            "core": core,
            "n": int(tb.shape[0]),
            "choice": "the primary core's EKF samples: p and v exact, the rest interpolated",
        },
        "start_time_ns": b.t0_ns,
        "duration_s": float(b.t[-1]),
        "thrust": thrust_sources or ["none logged"],
        "motor_model": motor,
        "autopilot_wind": wind_info,
        "drag_samples": drag_facts,
        "land_state": landed_facts,
        "air_density": rho,
        "sim_wind": sim,
        "columns": b.sources,
        "interpolation": b.methods,
        "rates": b.rates,
        "dropped": b.dropped,
        "held_s": b.held,
        "gaps": gaps(b.t, 5.0),
        "warnings": b.warnings,
        "raw_warnings": list(raw.warnings),
        "parameters_from": "PARM records (the values the log starts with)",
    }
    if ekf["primary_switches"]:
        b.warnings.append(
            f"the EKF's primary core changed {ekf['primary_switches']} times during the log; "
            f"core {core} (the most frequent) is used throughout"
        )
    if raw.metadata.get("is_simulation"):
        b.warnings.append("simulated flight (ArduPilot SITL), not a real vehicle")
    if raw.metadata.get("skipped_bytes"):
        b.warnings.append("the DataFlash file is damaged: see the reader's warning")
    return b.cols, info


EKF3_DT = 0.012
"""s: EKF3's target filter period (``EKF_TARGET_DT``, AP_NavEKF3_core.h)."""
EKF3_DRAG_WINDOW_S = 0.2 - 0.5 * EKF3_DT
"""s: EKF3's drag-sample window. ``NavEKF3_core::SampleDragData``
(``libraries/AP_NavEKF3/AP_NavEKF3_Measurements.cpp``, ArduPilot/ardupilot commit
8b65b877ff9b105b5efb7fc57d40ee4b92e11a33) accumulates the x and y delta velocity of every IMU
sample it is given and their ``delVelDT``, and once the summed time exceeds
``0.2 - 0.5 EKF_TARGET_DT`` pushes the mean ``sum(dv) / sum(dt)`` (at the mean of the samples'
times) and resets; ``FuseDragForces`` (``AP_NavEKF3_AirDataFusion.cpp``, commit
11adc5b2533ace26f93607e50d1f6f5386f953d3) fuses each such sample once, less
``accel_bias / dtEkfAvg`` (the bias the EKF logs as ``XKF2.AX/AY``, m/s^2), and only while its
wind states are not inhibited (in air). It samples only while a drag coefficient is set
(``BCOEF > 1`` or ``MCOEF > 0.001``); the replica forms the same samples whatever the
parameters, so that a recommended setting can be replayed."""
_EV_LANDED = {18: 1.0, 11: 1.0, 28: 0.0}  # LAND_COMPLETE, DISARMED -> landed; NOT_LANDED -> air


def _drag_samples(b: SourceBuilder, imu: Series, p: dict[str, float]) -> dict[str, object]:
    """``drag_acc_x/y`` (m/s^2, FRD, the raw specific force: bias not removed) and
    ``drag_acc_n``: EKF3's drag samples (:data:`EKF3_DRAG_WINDOW_S`) rebuilt from the IMU the
    primary core uses, as logged: windows of consecutive ``IMU`` samples whose summed periods
    first exceed the window (a logging gap, a period over 1.5 times the median, starts a new
    window), each ``sum(a dt) / sum(dt)`` at its samples' mean time, given to the nearest
    time-base sample (mean and count there). The log's ``IMU.AccX/AccY`` are the
    accelerometer's filtered output at the log rate (``INS_ACCEL_FILTER``), not the EKF's delta
    velocities; their mean over the window is what the EKF's mean over the same 0.2 s is, up to
    the filter's few-millisecond lag."""
    src = SampledSource(imu, b.t0_ns)
    acc = src.values(("AccX", "AccY"))
    ts = src.t
    if ts.shape[0] < 2:
        return {"why": f"{imu.topic}: fewer than 2 samples"}
    step = np.diff(ts)
    period = float(np.median(step))
    dt = np.r_[period, step]
    gap = np.zeros(ts.shape[0], dtype=bool)
    gap[1:] = step > 1.5 * period
    bad = ~np.all(np.isfinite(acc), axis=1)
    k = int(np.floor(EKF3_DRAG_WINDOW_S / period)) + 1 if period > 0 else 1
    tm, mean = window_means(ts, acc, dt, bad, gap, k)
    vals, count = bin_events(b.t, tm, mean)
    b.put(
        ("drag_acc_x", "drag_acc_y", "drag_acc_n"),
        np.column_stack([vals, count]),
        [f"{imu.topic}.AccX", f"{imu.topic}.AccY", f"{imu.topic} (drag samples per sample)"],
        f"EKF3's drag samples (SampleDragData): means of {k} consecutive logged IMU samples "
        f"({k * period:.3f} s > {EKF3_DRAG_WINDOW_S:.3f} s), each at its mean time, given to the "
        "nearest time-base sample (mean there; 0 where drag_acc_n is 0)",
    )
    on = any(p.get(n, 0.0) > 1.0 for n in ("EK3_DRAG_BCOEF_X", "EK3_DRAG_BCOEF_Y")) or (
        p.get("EK3_DRAG_MCOEF", 0.0) > 0.001
    )
    return {
        "source": f"{imu.topic} AccX/AccY of the primary core's IMU",
        "imu_rate_hz": 1.0 / period if period > 0 else None,
        "window_imu_samples": k,
        "window_s": k * period,
        "firmware_window_s": EKF3_DRAG_WINDOW_S,
        "n_samples": int(tm.shape[0]),
        "logging_gaps": int(np.count_nonzero(gap)),
        "fused_onboard": on,
        "note": "the logged IMU is the filtered accelerometer at the log rate; the window mean "
        "stands for EKF3's mean of its delta velocities over the same window",
    }


def _ekf_accel_bias(b: SourceBuilder, raw: RawLog, ekf: EkfChoice) -> None:
    """``acc_bias_x/y/z`` (m/s^2, FRD): EKF3's accelerometer bias, ``XKF2.AX/AY/AZ`` of the
    primary core (``getAccelBias``: ``accel_bias / dtEkfAvg``, logged in 0.01 m/s^2), linear.
    EKF2 logs only ``NKF2.AZbias``: no horizontal bias, the group is left out."""
    if ekf["ekf"] != 3:
        b.dropped["acc_bias"] = "EKF2 logs no horizontal accelerometer bias (NKF2.AZbias only)"
        return
    kf2 = _core_series(raw, "XKF2", ekf["core"])
    if kf2 is None or not {"AX", "AY", "AZ"} <= set(kf2.fields):
        b.dropped["acc_bias"] = "XKF2.AX/AY/AZ not logged"
        return
    src = SampledSource(kf2, b.t0_ns)
    if b.continuous(("acc_bias_x", "acc_bias_y", "acc_bias_z"), src, ("AX", "AY", "AZ")):
        b.methods["acc_bias"] += f"; XKF2 core {ekf['core']}"


def _land_state(b: SourceBuilder, raw: RawLog) -> dict[str, object]:
    """``landed`` (0/1): the vehicle's land detector as its events log it, ``EV.Id``
    ``LAND_COMPLETE`` (18) and ``DISARMED`` (11) landed, ``NOT_LANDED`` (28) in air (AP_Logger
    ``LogEvent``), previous-event hold, landed before the first (a vehicle starts on the
    ground). The EKF's in-air state (``onGround``, which inhibits its wind states) follows the
    vehicle's ``get_likely_flying``, which Copter's land detector sets."""
    ev = raw.series.get("EV")
    if ev is None or len(ev) == 0 or "Id" not in ev.fields:
        b.dropped["landed"] = "no EV (event) records"
        return {"why": "no EV records"}
    ids = np.asarray(ev.fields["Id"]).astype(np.int64)
    m = np.isin(ids, list(_EV_LANDED))
    if not m.any():
        b.dropped["landed"] = "no land-detector event (EV 18, 28, 11) in the log"
        return {"why": "no land-detector event"}
    te = (ev.stamp_ns[m] - b.t0_ns) / 1e9
    ye = np.array([_EV_LANDED[int(i)] for i in ids[m]])
    ic = np.searchsorted(te, b.t, side="right") - 1
    b.cols["landed"] = np.where(ic >= 0, ye[np.maximum(ic, 0)], 1.0)
    b.sources["landed"] = "EV.Id (18 LAND_COMPLETE, 11 DISARMED: landed; 28 NOT_LANDED: in air)"
    b.methods["landed"] = "previous event held; landed before the first"
    return {
        "events": [[float(t), int(i)] for t, i in zip(te, ids[m], strict=True)],
        "in_air_s": float(np.sum(np.diff(b.t, append=b.t[-1])[b.cols["landed"] == 0])),
    }


def _motor_model(p: dict[str, float]) -> dict[str, object]:
    keys = ("MOT_THST_HOVER", "MOT_THST_EXPO", "MOT_SPIN_ARM", "MOT_SPIN_MIN", "MOT_SPIN_MAX",
            "MOT_PWM_MIN", "MOT_PWM_MAX", "MOT_HOVER_LEARN", "MOT_BAT_VOLT_MAX")  # fmt: skip
    out: dict[str, Any] = {k: p[k] for k in keys if k in p}
    out["thrust_newton"] = "m g thrust_normalized / MOT_THST_HOVER (needs the mass)"
    return out


def _motor_channels(p: dict[str, float]) -> list[int]:
    """RCOU channel (1-based) of motor 1, 2, ...: ``SERVOn_FUNCTION`` = 32 + motor, else the
    first four channels (older firmware without SERVOn_FUNCTION)."""
    by_motor = {
        int(v) - 32: int(k[5:].split("_")[0])
        for k, v in p.items()
        if k.startswith("SERVO") and k.endswith("_FUNCTION") and 33 <= v <= 40
    }
    if by_motor:
        return [by_motor[m] for m in sorted(by_motor) if m in range(1, len(by_motor) + 1)]
    return [1, 2, 3, 4]


def _motor_commands(b: SourceBuilder, p: dict[str, float], motor: dict[str, object]) -> bool:
    rc = b.raw.series.get("RCOU")
    if rc is None or len(rc) == 0:
        return False
    pmin = p.get("MOT_PWM_MIN", 0.0) or p.get("RC3_MIN", 1100.0)
    pmax = p.get("MOT_PWM_MAX", 0.0) or p.get("RC3_MAX", 1900.0)
    smin, smax = p.get("MOT_SPIN_MIN", 0.15), p.get("MOT_SPIN_MAX", 0.95)
    expo = p.get("MOT_THST_EXPO", 0.65)
    chans = [c for c in _motor_channels(p) if f"C{c}" in rc.fields]
    if not chans or pmax <= pmin or smax <= smin:
        b.dropped["motor_command"] = (
            "no motor channels or an empty PWM/spin range in the parameters"
        )
        return False
    motor["pwm_range_used"] = [pmin, pmax]
    motor["channels"] = chans
    fields = {}
    for i, c in enumerate(chans):
        a = (rc.field(f"C{c}") - pmin) / (pmax - pmin)
        s = np.clip((a - smin) / (smax - smin), 0.0, 1.0)
        fields[f"m{i}"] = (1.0 - expo) * s + expo * s * s
    src = SampledSource(Series(rc.topic, rc.msgtype, rc.stamp_ns, rc.log_time_ns, fields), b.t0_ns)
    b.rates.setdefault("RCOU", src.summary())
    names = [f"motor_command_{i + 1}" for i in range(len(chans))]
    ok = b.continuous(names, src, list(fields))
    if ok:
        b.methods["motor_command"] += f" (RCOU C{chans} through MOT_PWM/SPIN/THST_EXPO)"
    return ok


def _rotor_speeds(b: SourceBuilder, raw: RawLog) -> bool:
    esc = raw.series.get("ESC")
    if esc is None or len(esc) == 0 or "RPM" not in esc.fields:
        return False
    inst = np.asarray(esc.fields.get("Instance", np.zeros(len(esc))))
    ids = sorted(int(i) for i in np.unique(inst))
    if not np.any(esc.field("RPM") != 0):
        b.dropped["rotor_speed"] = "ESC.RPM is zero throughout (no ESC telemetry)"
        return False
    done = []
    for k in ids:
        s = _subset(esc, inst == k)
        src = SampledSource(s, b.t0_ns)
        if b.continuous((f"rotor_speed_{k + 1}",), src, ("RPM",), scale=_RPM_TO_RAD_S):
            done.append(k)
    if done:
        b.methods["rotor_speed"] = f"ESC.RPM per Instance {done}, rpm to rad/s, linear/window"
    return bool(done)


def _setpoints(b: SourceBuilder, raw: RawLog, ekf: EkfChoice) -> None:
    att = b.source("ATT")
    if all(
        b.raw.series.get(t) is not None and len(b.raw.series[t]) for t in ("PSCN", "PSCE", "PSCD")
    ):
        srcs = [b.source(t) for t in ("PSCN", "PSCE", "PSCD")]
        for group, pre in (("p_d", "TP"), ("v_d", "TV"), ("a_d", "TA")):
            cols = []
            for s, ax in zip(srcs, "NED", strict=True):
                assert s is not None
                y = s.values((f"{pre}{ax}",))[:, 0]
                cols.append(_hold(b, s.t, y))
            _put_setpoint(b, group, cols, [f"PSC{ax}.{pre}{ax}" for ax in "NED"])
    elif b.raw.series.get("PSC") is not None and len(b.raw.series["PSC"]):
        psc = b.source("PSC")
        ctun = b.source("CTUN")
        assert psc is not None
        if ctun is None:
            b.dropped["p_d"] = b.dropped["v_d"] = "PSC without CTUN: no vertical target"
        else:
            alt = ctun.values(("Alt",))[:, 0]
            pd_at = np.interp(ctun.t, b.t, b.cols["p_z"])
            offset = float(np.median(-pd_at - alt))
            dalt = ctun.values(("DAlt",))[:, 0]
            dcrt = ctun.values(("DCRt",))[:, 0] * _mult(raw, "CTUN", "DCRt")

            def held(src: SampledSource, f: str) -> NDArray[np.float64]:
                return _hold(b, src.t, src.values((f,))[:, 0])

            z_src = f"-(CTUN.DAlt + {offset:.3f} m, home to EKF origin)"
            p_cols = [held(psc, "TPX"), held(psc, "TPY"), _hold(b, ctun.t, -(dalt + offset))]
            _put_setpoint(b, "p_d", p_cols, ["PSC.TPX", "PSC.TPY", z_src])
            v_cols = [held(psc, "TVX"), held(psc, "TVY"), _hold(b, ctun.t, -dcrt)]
            _put_setpoint(b, "v_d", v_cols, ["PSC.TVX", "PSC.TVY", "-CTUN.DCRt"])
            b.dropped["a_d"] = "PSC has no vertical acceleration target"
    else:
        b.dropped["setpoints"] = "no PSCN/PSCE/PSCD or PSC messages"
    if att is not None and "DesYaw" in att.series.fields:
        y = np.radians(att.values(("DesYaw",))[:, 0])
        yaw = _hold(b, att.t, np.angle(np.exp(1j * y)))
        _put_setpoint(b, "yaw_d", [yaw], ["ATT.DesYaw (degrees to radians)"])


def _mult(raw: RawLog, topic: str, col: str) -> float:
    m = ((raw.metadata.get("multipliers") or {}).get(topic) or {}).get(col)
    return float(m) if m not in (None, 0.0) else 1.0


def _hold(b: SourceBuilder, ts: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.float64]:
    """Previous-sample hold onto the time base; NaN before the first sample and where the
    source is silent for more than max(2 s, 10 periods) (not controlled then)."""
    from quadlog.io.align import previous_sample

    period = float(np.median(np.diff(ts))) if ts.shape[0] > 1 else 0.0
    ic, fresh = previous_sample(ts, b.t, max(2.0, 10.0 * period))
    return np.where(fresh, y[ic], np.nan)


def _put_setpoint(
    b: SourceBuilder, group: str, cols: list[NDArray[np.float64]], src: list[str]
) -> None:
    names = [group] if group == "yaw_d" else [f"{group}_{a}" for a in "xyz"]
    y = np.stack(cols, axis=1)
    finite = np.all(np.isfinite(y), axis=1)
    if not finite.all():
        b.dropped[group] = (
            f"{', '.join(src)}: logged on only {100 * finite.mean():.1f}% of the time base "
            "(ArduPilot logs position targets only while its position controller runs)"
        )
        return
    b.put(names, y, src, "previous (zero-order hold)")


def _autopilot_wind(
    b: SourceBuilder, raw: RawLog, p: dict[str, float], ekf: EkfChoice
) -> dict[str, object]:
    name = ekf["messages"]["kf2"]
    drag_on = ekf["ekf"] == 3 and any(
        p.get(k, 0.0) > 0 for k in ("EK3_DRAG_BCOEF_X", "EK3_DRAG_BCOEF_Y", "EK3_DRAG_MCOEF")
    )
    airspeed = p.get("ARSPD_TYPE", p.get("ARSPD_ENABLE", 0.0)) not in (0.0, None)
    kf2 = _core_series(raw, name, ekf["core"])
    reason = None
    if kf2 is None or not {"VWN", "VWE"} <= set(kf2.fields):
        reason = f"{name}.VWN/VWE not logged"
    elif not drag_on and not airspeed:
        why_drag = (
            "EKF2 has no drag fusion"
            if ekf["ekf"] == 2
            else "EK3_DRAG_BCOEF_X/Y and EK3_DRAG_MCOEF are 0"
        )
        reason = (
            f"drag fusion off ({why_drag}) and no airspeed sensor (ARSPD_TYPE 0): "
            "the EKF keeps its wind at 0"
        )
    elif not (np.any(kf2.field("VWN") != 0) or np.any(kf2.field("VWE") != 0)):
        reason = f"{name}.VWN/VWE are exactly 0 throughout"
    if reason is not None:
        b.dropped["px4_wind"] = f"not estimated by the autopilot: {reason}"
        return {
            "status": "not estimated by the autopilot",
            "reason": reason,
            "drag_fusion": drag_on,
            "airspeed_sensor": airspeed,
        }
    assert kf2 is not None
    src = SampledSource(kf2, b.t0_ns)
    b.continuous(("px4_wind_x", "px4_wind_y"), src, ("VWN", "VWE"))
    return {"status": "estimated", "source": f"{name}.VWN,VWE core {ekf['core']}",
            "drag_fusion": drag_on, "airspeed_sensor": airspeed}  # fmt: skip


def _air_density(b: SourceBuilder, raw: RawLog) -> dict[str, object] | None:
    baro = raw.series.get("BARO")
    if baro is None or len(baro) == 0 or not {"Press", "Temp"} <= set(baro.fields):
        b.dropped["air_density"] = "BARO Press/Temp not logged"
        return None
    s = _subset(baro, instance_mask(baro, 0, raw))
    rho = s.field("Press") / (_R_AIR * (s.field("Temp") + 273.15))
    src = SampledSource(
        Series(s.topic, s.msgtype, s.stamp_ns, s.log_time_ns, {"rho": rho}), b.t0_ns
    )
    if not b.continuous(("air_density",), src, ("rho",)):
        return None
    b.sources["air_density"] = "BARO[0].Press / (287.05 (BARO[0].Temp + 273.15))"
    return {"mean": float(np.mean(b.cols["air_density"])), "unit": "kg/m^3",
            "source": b.sources["air_density"]}  # fmt: skip


def _truth(b: SourceBuilder, raw: RawLog, p: dict[str, float]) -> dict[str, object] | None:
    if not raw.metadata.get("is_simulation"):
        return None
    sim2 = b.source("SIM2")
    if sim2 is not None:
        pt = sim2.values(("PN", "PE", "PD"))  # relative to home: moved onto the EKF origin
        at = (
            np.interp(sim2.t, b.t, b.cols["p_x"]),
            np.interp(sim2.t, b.t, b.cols["p_y"]),
            np.interp(sim2.t, b.t, b.cols["p_z"]),
        )
        off = np.median(np.stack(at, axis=1) - pt, axis=0)
        fields = {f"p{i}": pt[:, i] + off[i] for i in range(3)}
        fields.update({f"v{i}": sim2.values((f,))[:, 0] for i, f in enumerate(("VN", "VE", "VD"))})
        s = Series(
            "SIM2",
            "ardupilot/SIM2",
            sim2.series.stamp_ns[sim2.index],
            sim2.series.stamp_ns[sim2.index],
            fields,
        )
        src = SampledSource(s, b.t0_ns)
        b.continuous(("p_true_x", "p_true_y", "p_true_z"), src, ("p0", "p1", "p2"))
        b.continuous(("v_true_x", "v_true_y", "v_true_z"), src, ("v0", "v1", "v2"))
    sim = b.source("SIM")
    if sim is not None and {"Q1", "Q2", "Q3", "Q4"} <= set(sim.series.fields):
        qv = sim.values(("Q1", "Q2", "Q3", "Q4"))
        ok = np.all(np.isfinite(qv), axis=1) & (np.linalg.norm(qv, axis=1) > 0.5)
        if np.count_nonzero(ok) >= 2:
            b.put(("q_true_w", "q_true_x", "q_true_y", "q_true_z"), slerp(sim.t[ok], qv[ok], b.t),
                  [f"SIM.Q{i}" for i in range(1, 5)], "slerp (simulator truth)")  # fmt: skip
    baro = raw.series.get("BARO")
    if baro is None or len(baro) == 0 or "Alt" not in baro.fields:
        return None
    s0 = _subset(baro, instance_mask(baro, 0, raw))
    h = np.interp(b.t, (s0.stamp_ns - b.t0_ns) / 1e9, s0.field("Alt"))
    res = sitl_wind_ned(p, h)
    if res is None:
        return None
    w, desc = res
    b.put(("wind_x", "wind_y", "wind_z"), w, ["SIM_WIND_* at BARO[0].Alt"] * 3, desc["model"])
    desc["height_flown_m"] = {
        "median": float(np.median(h)), "min": float(h.min()), "max": float(h.max()),
    }  # fmt: skip
    if desc.get("SIM_WIND_TURB"):
        b.warnings.append(f"SIM_WIND_TURB = {desc['SIM_WIND_TURB']}: turbulence is not in wind_*")
    return desc
