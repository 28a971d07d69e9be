"""The telemetry profile: a MAVLink ``.tlog`` (:mod:`quadlog.io.containers.tlog`) into FlightLog
columns, where its message rates allow an identification, else a one-line refusal naming the
rates it found.

A ground station logs what the vehicle streams to it (ArduPilot ``SRn_*`` parameters, PX4
``mavlink stream``), often 2 to 10 Hz: too slow for drag. Needed, each at
:data:`MIN_RATE_HZ` or more: ``LOCAL_POSITION_NED`` (NED position and velocity, the time
base), ``ATTITUDE_QUATERNION`` (``q1..q4``, scalar first, body to NED) or ``ATTITUDE``
(roll, pitch, yaw in radians, ZYX), and the specific force, ``HIGHRES_IMU.xacc..zacc``
(m/s^2) or ``SCALED_IMU.xacc..zacc`` (milli-g, times 9.80665e-3). Rates are counts over the
log's span. The body rates come from ``ATTITUDE`` (rad/s) where logged. No thrust: a
telemetry log carries no collective (identify fits x and y).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog.core.rotations import euler_to_quat
from quadlog.core.signal import slerp
from quadlog.io.align import gaps
from quadlog.io.errors import LogReadError
from quadlog.io.profiles.px4 import SourceBuilder
from quadlog.io.raw import RawLog

__all__ = ["MIN_RATE_HZ", "TLOG_PROFILE_TOPICS", "tlog_rates", "tlog_to_flightlog_columns"]

MIN_RATE_HZ = 10.0
"""Hz: the slowest stream an identification is run on (a drag fit needs the specific force
and the velocity to follow the flight's accelerations, a few hertz)."""
TLOG_PROFILE_TOPICS = (
    "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ATTITUDE", "HIGHRES_IMU", "SCALED_IMU",
)  # fmt: skip
_G = 9.80665


def tlog_rates(raw: RawLog) -> dict[str, float]:
    """Messages per second of each of the vehicle's message types, over the log's span."""
    dur = raw.duration_s
    return {t.topic: (t.count / dur if dur > 0 else 0.0) for t in raw.topics}


def _need(raw: RawLog) -> tuple[str, str, str]:
    """The position, attitude and accelerometer messages used, or the refusal with the rates."""
    rates = tlog_rates(raw)

    def ok(name: str) -> bool:
        return rates.get(name, 0.0) >= MIN_RATE_HZ

    att = next((a for a in ("ATTITUDE_QUATERNION", "ATTITUDE") if ok(a)), None)
    imu = next((a for a in ("HIGHRES_IMU", "SCALED_IMU") if ok(a)), None)
    if ok("LOCAL_POSITION_NED") and att is not None and imu is not None:
        return "LOCAL_POSITION_NED", att, imu

    def rate(name: str) -> str:
        return f"{name} {rates[name]:.1f} Hz" if name in rates else f"{name} not logged"

    found = "; ".join(
        rate(n)
        for n in ("LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "ATTITUDE", "HIGHRES_IMU",
                  "SCALED_IMU")
    )  # fmt: skip
    msg = (
        f"telemetry too slow to identify from: needs LOCAL_POSITION_NED, ATTITUDE(_QUATERNION) "
        f"and HIGHRES_IMU or SCALED_IMU at {MIN_RATE_HZ:g} Hz or more; this log has {found}"
    )
    raise LogReadError(raw.path, msg)


def tlog_to_flightlog_columns(
    raw: RawLog,
) -> tuple[dict[str, NDArray[np.float64]], dict[str, object]]:
    """FlightLog columns from a telemetry log read with (at least)
    :data:`TLOG_PROFILE_TOPICS`; raises :class:`LogReadError` (one line, with the rates) when
    the log's streams are too slow or missing."""
    pos, att, imu = _need(raw)
    lp = raw.series[pos]
    order = np.argsort(lp.stamp_ns, kind="stable")
    tb = lp.stamp_ns[order]
    keep = np.r_[True, np.diff(tb) > 0]
    tb = tb[keep]
    b = SourceBuilder(raw, tb)
    b.cols["t"] = b.t.copy()
    b.sources["t"] = f"{pos} receive time"
    idx = order[keep]
    for axis, (pf, vf) in zip("xyz", (("x", "vx"), ("y", "vy"), ("z", "vz")), strict=True):
        b.cols[f"p_{axis}"] = lp.field(pf)[idx]
        b.cols[f"v_{axis}"] = lp.field(vf)[idx]
        b.sources[f"p_{axis}"] = f"{pos}.{pf}"
        b.sources[f"v_{axis}"] = f"{pos}.{vf}"
    b.methods["p"] = b.methods["v"] = "exact (time base)"
    src = b.source(att)
    assert src is not None
    if att == "ATTITUDE_QUATERNION":
        qv = src.values(("q1", "q2", "q3", "q4"))
        names = [f"{att}.q{i}" for i in range(1, 5)]
    else:
        e = src.values(("roll", "pitch", "yaw"))
        qv = euler_to_quat(e[:, 0], e[:, 1], e[:, 2])
        names = ["ATTITUDE.roll,pitch,yaw (ZYX Euler, radians)"] * 4
    okq = np.all(np.isfinite(qv), axis=1) & (np.linalg.norm(qv, axis=1) > 0.5)
    b.put(("q_w", "q_x", "q_y", "q_z"), slerp(src.t[okq], qv[okq], b.t), names, "slerp")
    isrc = b.source(imu)
    assert isrc is not None
    scale = 1.0 if imu == "HIGHRES_IMU" else _G * 1e-3
    b.continuous(("acc_x", "acc_y", "acc_z"), isrc, ("xacc", "yacc", "zacc"), scale=scale)
    asrc = b.source("ATTITUDE")
    if asrc is not None and len(asrc.series) > 1:
        b.continuous(
            ("omega_x", "omega_y", "omega_z"), asrc, ("rollspeed", "pitchspeed", "yawspeed")
        )
    info: dict[str, Any] = {
        "profile": "mavlink-tlog",
        "frames": "NED world (the autopilot's local origin) / FRD body (MAVLink, no conversion)",
        "rates_hz": tlog_rates(raw),
        "min_rate_hz": MIN_RATE_HZ,
        "messages": {"position": pos, "attitude": att, "accelerometer": imu},
        "start_time_ns": b.t0_ns,
        "duration_s": float(b.t[-1]),
        "columns": b.sources,
        "interpolation": b.methods,
        "rates": b.rates,
        "dropped": b.dropped,
        "gaps": gaps(b.t, 5.0),
        "warnings": [
            *b.warnings,
            "telemetry log: receive times (radio latency and jitter), no thrust (x and y only)",
        ],
        "vehicle_system": raw.metadata.get("vehicle_system"),
    }
    return b.cols, info
