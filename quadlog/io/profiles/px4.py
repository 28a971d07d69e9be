"""The PX4 profile: a ULog's raw topics (:mod:`quadlog.io.containers.ulog`) into FlightLog
columns (:func:`ulog_to_flightlog_columns`).

PX4 is natively NED world / FRD body, scalar-first Hamilton quaternions rotating body to world,
which is exactly :mod:`quadlog.conventions`: no frame conversion is needed, only alignment.
See :func:`ulog_to_flightlog_columns` for the time base and the source of every column.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog.core.signal import slerp
from quadlog.errors import QuadlogError
from quadlog.io.align import clean_stamps, gaps, interp_linear, previous_sample, window_mean
from quadlog.io.errors import LogReadError
from quadlog.io.raw import RawLog, Series

__all__ = [
    "PX4_PROFILE_TOPICS",
    "SampledSource",
    "SourceBuilder",
    "bin_events",
    "ulog_identity",
    "ulog_to_flightlog_columns",
    "window_means",
]

PX4_PROFILE_TOPICS: tuple[str, ...] = (
    "vehicle_local_position",
    "vehicle_attitude",
    "vehicle_angular_velocity",
    "vehicle_acceleration",
    "sensor_combined",
    "vehicle_thrust_setpoint",
    "actuator_controls_0",
    "actuator_motors",
    "esc_status",
    "trajectory_setpoint",
    "wind",
    "wind_estimate",
    "vehicle_gps_position",
    "sensor_gps",
    "vehicle_air_data",
    "vehicle_land_detected",
    "estimator_selector_status",
    "estimator_sensor_bias",
    "estimator_innovations",
    "ekf2_innovations",
    "estimator_states",
    "estimator_status",
)
"""Topics :func:`ulog_to_flightlog_columns` can use: ``read_ulog(path, PX4_PROFILE_TOPICS)``."""


_INT32_MAX = 2**31 - 1  # PX4's RELATIVE_TIMESTAMP_INVALID
_RPM_TO_RAD_S = 2.0 * np.pi / 60.0

# Alignment tolerances (seconds / multiples of a source's median sample period).
_GAP_FACTOR = 5.0  # a time-base interval longer than 5x its median period is a gap
_HOLD_PERIODS = 5.0  # continuous sources: hold the end value this many periods ...
_HOLD_MIN_S = 2.0  # ... or at least this long beyond the source's span, else drop the column
_STALE_PERIODS = 10.0  # setpoints: older than this many periods ...
_STALE_MIN_S = 2.0  # ... and this long means "no longer published", i.e. not controlled
_WINDOW_BELOW = 0.75  # sources with a period below 0.75 time-base periods are window-averaged


class SampledSource:
    """A topic's times (s from the time-base origin), sorted and strictly increasing
    (:func:`quadlog.io.align.clean_stamps`: repeated stamps keep the first sample)."""

    def __init__(self, series: Series, t0_ns: int, stamp_ns: NDArray[np.int64] | None = None):
        cs = clean_stamps(series.stamp_ns if stamp_ns is None else stamp_ns, t0_ns)
        self.series = series
        self.index = cs.index
        self.t = cs.t
        self.n_dropped = cs.n_duplicates

    def values(self, fields: Sequence[str]) -> NDArray[np.float64]:
        return np.stack([self.series.field(f)[self.index] for f in fields], axis=1)

    @property
    def period(self) -> float | None:
        return float(np.median(np.diff(self.t))) if self.t.shape[0] > 1 else None

    def summary(self) -> dict[str, object]:
        n = int(self.t.shape[0])
        span = float(self.t[-1] - self.t[0]) if n > 1 else 0.0
        out: dict[str, Any] = {"n": n, "rate_hz": (n - 1) / span if span > 0 else None}
        if n > 2:
            dt = np.diff(self.t)
            big = dt > _GAP_FACTOR * np.median(dt)
            out["gaps"] = int(np.count_nonzero(big))
            out["longest_interval_s"] = float(dt.max())
        if self.n_dropped:
            out["dropped_unsorted_or_repeated"] = self.n_dropped
        return out


def _group(names: Sequence[str]) -> str:
    """``("acc_x", "acc_y", "acc_z")`` -> ``"acc"``; a single column is its own group."""
    return names[0].rsplit("_", 1)[0] if len(names) > 1 else names[0]


def _fields_present(series: Series, fields: Sequence[str]) -> bool:
    return all(f in series.fields for f in fields)


def _vec(prefix: str, n: int = 3) -> list[str]:
    return [f"{prefix}[{i}]" for i in range(n)]


class SourceBuilder:
    """Collects columns on the time base, plus the info dict that documents each of them."""

    def __init__(self, raw: RawLog, tb_ns: NDArray[np.int64]) -> None:
        self.raw = raw
        self.t0_ns = int(tb_ns[0])
        self.t = (tb_ns - self.t0_ns).astype(np.float64) / 1e9
        self.base_period = float(np.median(np.diff(self.t))) if self.t.shape[0] > 1 else 0.0
        self.cols: dict[str, NDArray[np.float64]] = {}
        self.sources: dict[str, str] = {}
        self.methods: dict[str, str] = {}
        self.rates: dict[str, Any] = {}
        self.dropped: dict[str, str] = {}
        self.held: dict[str, list[float]] = {}
        self.warnings: list[str] = []

    def source(self, topic: str, stamp_ns: NDArray[np.int64] | None = None) -> SampledSource | None:
        series = self.raw.series.get(topic)
        if series is None or len(series) == 0:
            return None
        src = SampledSource(series, self.t0_ns, stamp_ns)
        self.rates.setdefault(topic, src.summary())
        return src

    def put(
        self, names: Sequence[str], values: NDArray[np.float64], src: Sequence[str], how: str
    ) -> None:
        """Store columns ``names`` (fed by ``src[k]``, "topic.field") and the group's method."""
        for k, name in enumerate(names):
            self.cols[name] = np.ascontiguousarray(values[:, k], dtype=np.float64)
            self.sources[name] = src[k]
        self.methods[_group(names)] = how

    def continuous(
        self,
        names: Sequence[str],
        src: SampledSource,
        fields: Sequence[str],
        scale: float = 1.0,
    ) -> bool:
        """Linear interpolation, or a centred window mean when the source is much faster.

        Non-finite source samples are skipped. Outside the source's span the end value is held
        for at most max(2 s, 5 source periods); a longer overhang drops the column (reported).
        """
        group = _group(names)
        y = src.values(fields) * scale
        ok = np.all(np.isfinite(y), axis=1)
        ts, y = src.t[ok], y[ok]
        if ts.shape[0] < 2:
            self.dropped[group] = f"{src.series.topic}: fewer than 2 finite samples"
            return False
        period = float(np.median(np.diff(ts)))
        lead = max(0.0, float(ts[0] - self.t[0]))
        trail = max(0.0, float(self.t[-1] - ts[-1]))
        limit = max(_HOLD_MIN_S, _HOLD_PERIODS * period)
        if max(lead, trail) > limit:
            self.dropped[group] = (
                f"{src.series.topic} covers {ts[0]:.2f}..{ts[-1]:.2f} s of the time base "
                f"0..{self.t[-1]:.2f} s (more than {limit:.2f} s would have to be held)"
            )
            return False
        if self.base_period > 0 and period < _WINDOW_BELOW * self.base_period:
            out = window_mean(ts, y, self.t, 0.5 * self.base_period)
            how = f"centred window mean over {self.base_period:.3f} s (source {1 / period:.0f} Hz)"
        else:
            out = interp_linear(ts, y, self.t)
            how = "linear"
        if lead > 0 or trail > 0:
            self.held[group] = [lead, trail]
        if max(lead, trail) >= 0.01:
            how += f"; end values held {lead:.2f} s before / {trail:.2f} s after the source"
        if (~ok).any():
            how += f"; {int(np.count_nonzero(~ok))} non-finite source samples skipped"
        if scale != 1.0:
            how += f"; scaled by {scale:.6g}"
        self.put(names, out, [f"{src.series.topic}.{f}" for f in fields], how)
        return True

    def setpoint(self, names: Sequence[str], src: SampledSource, fields: Sequence[str]) -> bool:
        """Zero-order hold (previous sample). NaN, no sample yet, or a stale one (the topic is
        no longer published for max(2 s, 10 periods)) mean "not controlled": the group is
        left out and the reason reported, since FlightLog columns must be finite."""
        group = _group(names)
        y = src.values(fields)
        period = src.period
        stale_after = max(_STALE_MIN_S, _STALE_PERIODS * period if period else 0.0)
        ic, fresh = previous_sample(src.t, self.t, stale_after)
        out = np.where(fresh[:, None], y[ic], np.nan)
        finite = np.all(np.isfinite(out), axis=1)
        if not finite.all():
            per_col = {
                n: round(float(np.mean(np.isfinite(out[:, k]))), 4) for k, n in enumerate(names)
            }
            self.dropped[group] = (
                f"{src.series.topic}.{','.join(fields)}: finite on only "
                f"{100 * finite.mean():.1f}% of the time base (NaN or not yet/no longer "
                f"published = not controlled); per column {per_col}"
            )
            return False
        topic = src.series.topic
        self.put(names, out, [f"{topic}.{f}" for f in fields], "previous (zero-order hold)")
        return True


def _first_source(
    b: SourceBuilder, options: Sequence[tuple[str, Sequence[str]]]
) -> tuple[SampledSource, Sequence[str]] | None:
    for topic, fields in options:
        series = b.raw.series.get(topic)
        if series is not None and len(series) > 0 and _fields_present(series, fields):
            src = b.source(topic)
            if src is not None:
                return src, fields
    return None


def _time_base(
    raw: RawLog,
) -> tuple[NDArray[np.int64], NDArray[np.intp], dict[str, object], Series, Series]:
    for topic in ("vehicle_local_position", "vehicle_attitude"):
        listed = raw.topic_info(topic)
        if listed is None:
            why = "it is not in the log"
        elif listed.count == 0:
            why = "it has no samples"
        elif topic not in raw.series:
            why = "it was not decoded: read with read_ulog(path, PX4_PROFILE_TOPICS)"
        else:
            continue
        raise LogReadError(raw.path, f"the PX4 profile needs topic {topic!r}, but {why}")
    lp = raw.series["vehicle_local_position"]
    att = raw.series["vehicle_attitude"]
    for series, fields in ((lp, ("x", "y", "z", "vx", "vy", "vz")), (att, _vec("q", 4))):
        if not _fields_present(series, fields):
            have = ", ".join(sorted(series.fields)[:40])
            msg = f"topic {series.topic!r} lacks fields {list(fields)} (has: {have})"
            raise LogReadError(raw.path, msg)

    lp_src = SampledSource(lp, 0)
    att_src = SampledSource(att, 0)
    q_ok = np.all(np.isfinite(att_src.values(_vec("q", 4))), axis=1)
    lp_ok = np.all(np.isfinite(lp_src.values(("x", "y", "z", "vx", "vy", "vz"))), axis=1)
    lp_ns = lp.stamp_ns[lp_src.index]
    att_ns = att.stamp_ns[att_src.index][q_ok]
    if att_ns.shape[0] == 0 or not lp_ok.any():
        raise LogReadError(raw.path, "no finite local position or attitude samples")
    lo = max(int(lp_ns[lp_ok][0]), int(att_ns[0]))
    hi = min(int(lp_ns[lp_ok][-1]), int(att_ns[-1]))
    keep = lp_ok & (lp_ns >= lo) & (lp_ns <= hi)
    if np.count_nonzero(keep) < 2:
        msg = "vehicle_local_position and vehicle_attitude overlap in fewer than 2 samples"
        raise LogReadError(raw.path, msg)
    tb = lp_ns[keep]
    lp_idx = lp_src.index[keep]
    info = {
        "topic": "vehicle_local_position",
        "stamp": "timestamp (publication time, us since boot), for every topic",
        "choice": (
            "the local position samples themselves: p and v (the required columns) are then "
            "exact, and only attitude and optional signals are interpolated onto them"
        ),
        "n": int(tb.shape[0]),
        "n_source": len(lp),
        "cropped_to": "span where vehicle_local_position and vehicle_attitude both have data",
        "cropped_start_s": (int(tb[0]) - int(lp_ns[0])) / 1e9,
        "cropped_end_s": (int(lp_ns[-1]) - int(tb[-1])) / 1e9,
        "dropped_nonfinite": int(np.count_nonzero(~lp_ok)),
        "dropped_unsorted_or_repeated": lp_src.n_dropped,
    }
    return tb, lp_idx, info, lp, att


def _frac(x: NDArray[np.bool_]) -> float:
    return float(np.mean(x)) if x.size else 0.0


def ulog_to_flightlog_columns(
    raw: RawLog,
) -> tuple[dict[str, NDArray[np.float64]], dict[str, Any]]:
    """The PX4 profile: FlightLog columns (NED/FRD, SI) from a ULog :class:`RawLog`.

    Time base
        The ``vehicle_local_position`` samples (their ``timestamp``), cropped to the span where
        ``vehicle_attitude`` also has data, and without samples whose position or velocity is
        not finite. Rationale: p and v are the required columns and the ones drag
        identification differentiates, so they stay exactly as the EKF published them (no
        interpolation, no invented samples); every other signal is interpolated onto them.
        The rate is the logged local-position rate (about 10 Hz here; the logger subsamples).
        Every topic is aligned on its ``timestamp`` field (publication time, the one clock all
        PX4 versions log). ``t`` is seconds from the first sample; the absolute stamp of
        ``t = 0`` (ns since boot) is ``info["start_time_ns"]``.

    Columns (source, method)
        - ``p_*``, ``v_*``: local position ``x,y,z`` / ``vx,vy,vz`` (NED, m, m/s), exact.
        - ``q_*``: ``vehicle_attitude.q[0..3]`` (w,x,y,z; FRD body to NED, Hamilton), slerp.
        - ``omega_*`` (rad/s, FRD): ``vehicle_angular_velocity.xyz`` (bias corrected), else
          ``vehicle_attitude.rollspeed,pitchspeed,yawspeed`` (PX4 <= 1.10, bias corrected),
          else ``sensor_combined.gyro_rad``.
        - ``acc_*`` (m/s^2, FRD specific force): ``vehicle_acceleration.xyz``, else
          ``sensor_combined.accelerometer_m_s2`` at its own time stamp (``timestamp +
          accelerometer_timestamp_relative``). PX4's definition of vehicle_acceleration.xyz is
          "bias corrected acceleration (including gravity) in the FRD body frame": "including
          gravity" means it is what the accelerometer reads (the specific force, z about
          -9.8 m/s^2 in hover; checked on the test logs: mean z -9.81 .. -9.87), not the
          kinematic acceleration, so it maps to ``acc_*`` unchanged, like sensor_combined.
        - ``thrust_normalized`` (0..1): ``-vehicle_thrust_setpoint.xyz[2]`` (body z, -1..0),
          else ``actuator_controls_0.control[3]`` (PX4 <= 1.13). ``thrust`` (N) is *not*
          filled: converting needs the vehicle's thrust curve and mass.
        - ``rotor_speed_i`` (rad/s): ``esc_status.esc[i-1].esc_rpm`` * 2 pi / 60, for
          ``esc_count`` ESCs, when any is non-zero (sign as the ESC reports it).
        - ``motor_command_i`` (0..1, relative thrust): ``actuator_motors.control[i-1]`` (PX4
          >= 1.13), for the channels that are finite somewhere; a NaN (PX4: disarmed, motor
          stopped) is 0. PX4 applies its thrust model (``THR_MDL_FAC``) after this topic
          (``FunctionMotors::updateValues``, ``src/lib/mixer_module/functions/
          FunctionMotors.hpp``, PX4-Autopilot commit 2a26f9a6), so these are thrust
          fractions, not the PWM/ESC signal.
        - ``p_d_*``, ``v_d_*``, ``a_d_*``, ``yaw_d``: ``trajectory_setpoint`` (new array fields
          ``position[i]``, ``velocity[i]``, ``acceleration[i]``, ``yaw``, or the old split
          ``x``, ``vx``, ``acc_x``, ``yaw``), previous-sample hold. A group is left out when it
          is not finite on the whole time base (NaN = not controlled), reported in
          ``info["dropped"]``.
        - ``valid_xy``, ``valid_z``, ``valid_v_xy``, ``valid_v_z``, ``dead_reckoning`` (0/1):
          the local position flags at the time-base samples (exact: same topic), when present.
        - ``px4_wind_x``, ``px4_wind_y`` (NED, m/s) and ``px4_wind_var_x/_y`` (m^2/s^2): the
          autopilot's wind estimate, topic ``wind`` (newer PX4) or ``wind_estimate``, fields
          ``windspeed_north/east``, ``variance_north/east``, linear interpolation.

        Continuous signals are interpolated linearly, or by a centred window mean over one
        time-base period when the source is faster (period below 0.75 time-base periods:
        averaging instead of picking samples avoids aliasing sensor noise); the end
        value is held for at most max(2 s, 5 source periods) outside the source's span, else
        the column is dropped. All columns are 1-D float64, finite, of equal length.

    Returns
    -------
    columns, info
        ``info`` (JSON-serialisable) holds ``time_base``, ``start_time_ns``, ``columns``
        (column -> topic.field), ``interpolation`` (group -> method), ``rates`` (per source
        topic: samples, rate, gaps), ``dropped`` (group -> reason), ``validity`` (fractions of
        invalid samples), ``gaps`` (time-base intervals longer than 5x its median period),
        ``estimator_resets`` and ``warnings`` (plain language, e.g. invalid horizontal
        velocity), plus ``raw_warnings`` from the reader.

    Raises
    ------
    LogReadError
        The local position or attitude topic is missing, lacks its fields, or they do not
        overlap.
    """
    tb, lp_idx, tb_info, lp, att = _time_base(raw)
    b = SourceBuilder(raw, tb)
    lp_src = b.source("vehicle_local_position")
    att_src = b.source("vehicle_attitude")
    assert lp_src is not None and att_src is not None

    b.cols["t"] = b.t.copy()
    b.sources["t"] = "vehicle_local_position.timestamp"
    for axis, (pf, vf) in zip("xyz", (("x", "vx"), ("y", "vy"), ("z", "vz")), strict=True):
        b.cols[f"p_{axis}"] = lp.field(pf)[lp_idx]
        b.cols[f"v_{axis}"] = lp.field(vf)[lp_idx]
        b.sources[f"p_{axis}"] = f"vehicle_local_position.{pf}"
        b.sources[f"v_{axis}"] = f"vehicle_local_position.{vf}"
    b.methods["p"] = b.methods["v"] = "exact (time base)"

    qv = att_src.values(_vec("q", 4))
    q_ok = np.all(np.isfinite(qv), axis=1) & (np.linalg.norm(qv, axis=1) > 0.5)
    q = slerp(att_src.t[q_ok], qv[q_ok], b.t)
    q_src = [f"vehicle_attitude.{f}" for f in _vec("q", 4)]
    b.put(("q_w", "q_x", "q_y", "q_z"), q, q_src, "slerp, normalised, w >= 0")

    omega = _first_source(
        b,
        (
            ("vehicle_angular_velocity", _vec("xyz")),
            ("vehicle_attitude", ("rollspeed", "pitchspeed", "yawspeed")),
            ("sensor_combined", _vec("gyro_rad")),
        ),
    )
    if omega is not None:
        b.continuous(("omega_x", "omega_y", "omega_z"), *omega)

    acc_names = ("acc_x", "acc_y", "acc_z")
    acc = _first_source(b, (("vehicle_acceleration", _vec("xyz")),))
    if acc is not None:
        b.continuous(acc_names, *acc)
    elif "sensor_combined" in raw.series and _fields_present(
        raw.series["sensor_combined"], _vec("accelerometer_m_s2")
    ):
        sc = raw.series["sensor_combined"]
        stamp = sc.stamp_ns
        if "accelerometer_timestamp_relative" in sc.fields:
            rel = sc.fields["accelerometer_timestamp_relative"].astype(np.int64)
            stamp = stamp + np.where(rel == _INT32_MAX, 0, rel) * 1000
        src = b.source("sensor_combined", stamp_ns=stamp)
        if src is not None:
            b.continuous(acc_names, src, _vec("accelerometer_m_s2"))

    thrust = _first_source(b, (("vehicle_thrust_setpoint", ("xyz[2]",)),))
    if thrust is not None:
        b.continuous(("thrust_normalized",), *thrust, scale=-1.0)
    else:
        thrust = _first_source(b, (("actuator_controls_0", ("control[3]",)),))
        if thrust is not None:
            b.continuous(("thrust_normalized",), *thrust)

    _rotor_speeds(b)
    _motor_commands(b)
    _setpoints(b)

    flags = (
        ("valid_xy", "xy_valid"),
        ("valid_z", "z_valid"),
        ("valid_v_xy", "v_xy_valid"),
        ("valid_v_z", "v_z_valid"),
        ("dead_reckoning", "dead_reckoning"),
    )
    for col, field in flags:
        if field in lp.fields:
            b.cols[col] = (lp.field(field)[lp_idx] != 0).astype(np.float64)
            b.sources[col] = f"vehicle_local_position.{field}"
            b.methods[col] = "exact (time base)"
        else:
            b.dropped[col] = f"vehicle_local_position has no field {field!r} (older PX4)"

    wind = _first_source(
        b,
        (
            ("wind", ("windspeed_north", "windspeed_east")),
            ("wind_estimate", ("windspeed_north", "windspeed_east")),
        ),
    )
    if wind is not None:
        src, _ = wind
        b.continuous(("px4_wind_x", "px4_wind_y"), src, ("windspeed_north", "windspeed_east"))
        if _fields_present(src.series, ("variance_north", "variance_east")):
            b.continuous(
                ("px4_wind_var_x", "px4_wind_var_y"), src, ("variance_north", "variance_east")
            )

    _air_density(b)
    _land_detector(b)
    _accel_bias(b)
    drag = _drag_samples(b)

    validity = _validity(b, lp, lp_idx)
    info: dict[str, Any] = {
        "profile": "px4",
        "frames": "NED world / FRD body (PX4 native, no conversion)",
        "time_base": tb_info,
        "start_time_ns": b.t0_ns,
        "duration_s": float(b.t[-1]),
        "columns": b.sources,
        "interpolation": b.methods,
        "rates": b.rates,
        "dropped": b.dropped,
        "held_s": b.held,
        "validity": validity,
        "gaps": gaps(b.t, _GAP_FACTOR),
        "estimator_resets": _resets(lp, att, lp_idx, tb),
        "drag_samples": drag,
        "warnings": b.warnings,
        "raw_warnings": list(raw.warnings),
    }
    if raw.metadata.get("is_simulation"):
        b.warnings.append(f"simulated flight: {raw.metadata.get('simulation')}")
    if raw.metadata.get("truncated"):
        b.warnings.append("the ULog file is truncated: the flight ends where the file was cut")
    if raw.metadata.get("file_corruption"):
        b.warnings.append("the ULog file is corrupt: pyulog skipped malformed messages")
    if info["gaps"]:
        longest = max(g["duration_s"] for g in info["gaps"])
        b.warnings.append(
            f"{len(info['gaps'])} gaps in the local position time base (longest {longest:.2f} s)"
        )
    return b.cols, info


def _rotor_speeds(b: SourceBuilder) -> None:
    series = b.raw.series.get("esc_status")
    if series is None or len(series) == 0:
        return
    n_esc = int(np.max(series.field("esc_count"))) if "esc_count" in series.fields else 8
    fields = [f"esc[{i}].esc_rpm" for i in range(n_esc) if f"esc[{i}].esc_rpm" in series.fields]
    if not fields:
        b.dropped["rotor_speed"] = "esc_status has no esc_rpm fields"
        return
    if not np.any(np.stack([series.field(f) for f in fields]) != 0):
        b.dropped["rotor_speed"] = "esc_status.esc_rpm is zero throughout (no ESC telemetry)"
        return
    src = b.source("esc_status")
    if src is None:
        return
    names = [f"rotor_speed_{i + 1}" for i in range(len(fields))]
    if b.continuous(names, src, fields, scale=_RPM_TO_RAD_S):
        b.methods["rotor_speed"] += " (rpm to rad/s)"


def _motor_commands(b: SourceBuilder) -> None:
    series = b.raw.series.get("actuator_motors")
    if series is None or len(series) == 0:
        return
    fields = [
        f
        for f in (f"control[{i}]" for i in range(16))
        if f in series.fields and bool(np.any(np.isfinite(series.field(f))))
    ]
    if not fields:
        b.dropped["motor_command"] = "actuator_motors.control is NaN throughout (no motors)"
        return
    # NaN is PX4's "disarmed" (motor stopped): thrust 0, so that the column stays finite
    zeroed = {f: np.nan_to_num(series.field(f), nan=0.0) for f in fields}
    src = SampledSource(dataclasses.replace(series, fields=zeroed), b.t0_ns)
    b.rates.setdefault("actuator_motors", src.summary())
    names = [f"motor_command_{i + 1}" for i in range(len(fields))]
    b.continuous(names, src, fields)


def _setpoints(b: SourceBuilder) -> None:
    series = b.raw.series.get("trajectory_setpoint")
    if series is None or len(series) == 0:
        b.dropped["setpoints"] = "no trajectory_setpoint topic"
        return
    src = b.source("trajectory_setpoint")
    assert src is not None
    groups = (
        ("p_d", (_vec("position"), ("x", "y", "z"))),
        ("v_d", (_vec("velocity"), ("vx", "vy", "vz"))),
        ("a_d", (_vec("acceleration"), ("acc_x", "acc_y", "acc_z"))),
    )
    for group, variants in groups:
        fields = next((f for f in variants if _fields_present(series, f)), None)
        if fields is None:
            b.dropped[group] = "trajectory_setpoint has neither the array nor the split fields"
            continue
        b.setpoint([f"{group}_{a}" for a in "xyz"], src, fields)
    if "yaw" in series.fields:
        b.setpoint(["yaw_d"], src, ["yaw"])
    else:
        b.dropped["yaw_d"] = "trajectory_setpoint has no yaw field"


def _gps_summary(b: SourceBuilder) -> dict[str, object] | None:
    for topic in ("vehicle_gps_position", "sensor_gps"):
        series = b.raw.series.get(topic)
        if series is not None and len(series) > 0 and "fix_type" in series.fields:
            fix = series.field("fix_type")
            out: dict[str, Any] = {
                "topic": topic,
                "frac_3d_fix": _frac(fix >= 3),
                "max_fix_type": int(fix.max()),
                "utc_minus_boot_ns": None,  # GPS UTC time minus the boot clock, where it has one
            }
            if "time_utc_usec" in series.fields:
                utc = np.asarray(series.fields["time_utc_usec"], dtype=np.int64)
                ok = utc > 0
                if np.any(ok):
                    diff = utc[ok] * 1000 - series.stamp_ns[ok]
                    out["utc_minus_boot_ns"] = int(np.median(diff))
            return out
    return None


def _validity(b: SourceBuilder, lp: Series, lp_idx: NDArray[np.intp]) -> dict[str, object]:
    out: dict[str, Any] = {}
    for name in ("xy_valid", "z_valid", "v_xy_valid", "v_z_valid"):
        if name in lp.fields:
            out[f"frac_invalid_{name.removesuffix('_valid')}"] = _frac(lp.field(name)[lp_idx] == 0)
    if "dead_reckoning" in lp.fields:
        out["frac_dead_reckoning"] = _frac(lp.field("dead_reckoning")[lp_idx] != 0)
    gps = _gps_summary(b)
    out["gps"] = gps
    bad = out.get("frac_invalid_v_xy")
    if bad:
        why = []
        if gps is not None and gps["frac_3d_fix"] == 0.0:
            why.append("no GPS fix")
        if out.get("frac_dead_reckoning", 0.0) >= 0.5:
            why.append("dead reckoning")
        reason = f" ({', '.join(why)})" if why else ""
        pct = f"{100 * bad:.0f}%" if bad >= 0.01 else f"{100 * bad:.2f}%"
        if bad >= 0.5:
            tail = "drag and wind cannot be identified from this log"
        else:
            tail = "exclude samples with valid_v_xy == 0 before identifying drag or wind"
        b.warnings.append(f"horizontal velocity invalid for {pct} of the flight{reason}: {tail}")
    frac_vz = out.get("frac_invalid_v_z")
    if frac_vz:
        b.warnings.append(f"vertical velocity invalid for {100 * frac_vz:.1f}% of the flight")
    return out


def _resets(
    lp: Series, att: Series, lp_idx: NDArray[np.intp], tb: NDArray[np.int64]
) -> dict[str, int]:
    """Number of estimator resets (a reset counter changes) inside the time base."""
    out: dict[str, int] = {}
    for name in ("xy_reset_counter", "z_reset_counter", "vxy_reset_counter", "vz_reset_counter"):
        if name in lp.fields:
            c = lp.field(name)[lp_idx]
            out[name] = int(np.count_nonzero(np.diff(c)))
    if "quat_reset_counter" in att.fields:
        order = np.argsort(att.stamp_ns, kind="stable")
        inside = (att.stamp_ns[order] >= tb[0]) & (att.stamp_ns[order] <= tb[-1])
        c = att.field("quat_reset_counter")[order][inside]
        out["quat_reset_counter"] = int(np.count_nonzero(np.diff(c)))
    return out


def ulog_identity(metadata: dict[str, Any], info: dict[str, Any]) -> tuple[str | None, int, str]:
    """Which vehicle flew a ULog and when: ``(vehicle, start_time_ns, clock)``.

    The vehicle is the flight controller's ``sys_uuid`` with the airframe
    (``SYS_AUTOSTART``): one board moved to another airframe is another vehicle. The start is
    UTC nanoseconds from the GPS time (``time_utc_usec`` against the boot clock) when the log
    has it; else 0 with ``clock`` saying so (PX4's ``time_ref_utc`` is a time-zone offset, not
    a date)."""
    inf = metadata.get("info") or {}
    params = metadata.get("parameters") or {}
    uuid = inf.get("sys_uuid")
    airframe = params.get("SYS_AUTOSTART")
    vehicle = None
    if uuid:
        name = str(inf.get("sys_name") or "PX4")
        vehicle = f"{name} {uuid}" + (f" airframe {int(airframe)}" if airframe is not None else "")
    gps = (info.get("validity") or {}).get("gps") or {}
    offset = gps.get("utc_minus_boot_ns")
    boot_start = int(info.get("start_time_ns") or 0)
    if offset is not None:
        return vehicle, int(offset) + boot_start, f"GPS time ({gps.get('topic')}.time_utc_usec)"
    return vehicle, 0, "none: no GPS time in the log (its boot clock only)"


# --- what the EKF's drag fusion is fed, and what it estimated alongside ---------------------

DRAG_WINDOW_IMU_SAMPLES = 5
"""IMU samples per drag sample: EKF2's ``setDragData`` (PX4/PX4-Autopilot
``src/modules/ekf2/EKF/estimator_interface.cpp``, the versions read with
``CONFIG_EKF2_DRAG_FUSION``) accumulates the delta velocity of every IMU sample it receives,
resets on a clipping sample, and pushes the mean ``sum(dv) / sum(dt)`` once
``min_sample_ratio = max(ceil(imu_buffer_length / obs_buffer_length), 5)`` samples are in; with
these logs' delays the buffer ratio is 2, so 5. PX4-ECL ``EKF/estimator_interface.cpp``
``setIMUData`` (commit 199634e6b66feb189754b7c113f0bc33a4bcc247) does the same on the
filter-rate (down-sampled) IMU samples."""
_AT_RATE_COVERAGE = 0.5  # sensor_combined whose integrals cover this much of the log: at rate
_DRAG_FUSION_AID_BIT = 1 << 5  # EKF2_AID_MASK bit 5 (MASK_USE_DRAG, PX4-ECL EKF/common.h)
_REBUILT_COVERAGE = 0.5  # rebuilt samples at least half the EKF's fused ones: trusted
_WIND_STATES = (22, 23)  # north, east wind in the EKF's state vector (ECL and EKF2 alike)


def _positive_series(series: Series, field: str) -> Series:
    """``series`` with ``field`` NaN where it is not a positive number (skipped downstream)."""
    x = np.asarray(series.field(field), dtype=np.float64)
    fixed = np.where(np.isfinite(x) & (x > 0), x, np.nan)
    return dataclasses.replace(series, fields={**series.fields, field: fixed})


def _air_density(b: SourceBuilder) -> None:
    """``air_density`` (kg/m^3): ``vehicle_air_data.rho``, the density the EKF's drag fusion
    uses (EKF2 and the ECL: ``rho = max(_air_density, 0.1)``), linear."""
    series = b.raw.series.get("vehicle_air_data")
    if series is None or len(series) == 0 or "rho" not in series.fields:
        b.dropped["air_density"] = "no vehicle_air_data.rho (the density the EKF uses)"
        return
    src = SampledSource(_positive_series(series, "rho"), b.t0_ns)
    b.rates.setdefault("vehicle_air_data", src.summary())
    b.continuous(("air_density",), src, ("rho",))


def _land_detector(b: SourceBuilder) -> None:
    """``landed`` (0/1): ``vehicle_land_detected.landed``, the flag the EKF takes its in-air
    state from (it fuses drag only in air), previous-sample hold (the topic is published on
    change and about once a second); before its first message, that message's value."""
    series = b.raw.series.get("vehicle_land_detected")
    if series is None or len(series) == 0 or "landed" not in series.fields:
        b.dropped["landed"] = "no vehicle_land_detected.landed"
        return
    src = b.source("vehicle_land_detected")
    assert src is not None
    y = (src.series.field("landed")[src.index] != 0).astype(np.float64)
    ic, have = previous_sample(src.t, b.t, np.inf)
    b.cols["landed"] = np.where(have, y[ic], y[0])
    b.sources["landed"] = "vehicle_land_detected.landed"
    b.methods["landed"] = "previous (zero-order hold); before the first message, its value"


def _primary(b: SourceBuilder, topic: str) -> tuple[str, str]:
    """The series key of the primary estimator's instance of ``topic`` (multi-EKF: the
    ``estimator_selector_status.primary_instance`` most often selected) and how it was chosen."""
    sel = b.raw.series.get("estimator_selector_status")
    if sel is None or len(sel) == 0 or "primary_instance" not in sel.fields:
        return topic, "instance 0 (no estimator_selector_status)"
    inst, counts = np.unique(sel.field("primary_instance").astype(np.int64), return_counts=True)
    k = int(inst[int(np.argmax(counts))])
    if inst.size > 1:
        b.warnings.append(
            f"the primary estimator changed during the log (instances {inst.tolist()}): the "
            f"EKF's bias and drag innovations are read from instance {k}, primary most often"
        )
    return (topic if k == 0 else f"{topic}_{k}"), f"instance {k} (estimator_selector_status)"


def _accel_bias(b: SourceBuilder) -> None:
    """``acc_bias_x/y/z`` (m/s^2, FRD): the primary EKF's accelerometer bias,
    ``estimator_sensor_bias.accel_bias`` (PX4 v1.12+), linear; the drag measurement the EKF
    fuses is ``accel - accel_bias``."""
    key, how = _primary(b, "estimator_sensor_bias")
    series = b.raw.series.get(key)
    fields = _vec("accel_bias")
    if series is None or len(series) == 0 or not _fields_present(series, fields):
        b.dropped["acc_bias"] = (
            "no estimator_sensor_bias.accel_bias (PX4 before v1.12 logs the delta-velocity "
            "bias per filter step, estimator_status.states[13..15], not its period)"
        )
        return
    src = SampledSource(series, b.t0_ns)
    b.rates.setdefault(key, src.summary())
    if b.continuous(("acc_bias_x", "acc_bias_y", "acc_bias_z"), src, fields):
        b.methods["acc_bias"] += f"; {how}"


def window_means(
    ts: NDArray[np.float64],
    acc: NDArray[np.float64],
    dt: NDArray[np.float64],
    bad: NDArray[np.bool_],
    gap: NDArray[np.bool_],
    k: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A firmware's drag samples from IMU samples ``acc`` at ``ts`` (periods ``dt``): the mean
    ``sum(a dt) / sum(dt)`` of each window of ``k`` consecutive good samples, at the mean time
    of its samples, as the EKF's accumulator forms them (PX4 EKF2 ``setDragData``, ArduPilot
    EKF3 ``SampleDragData``). A run of good samples starts after a bad sample or at a logging
    ``gap``, and windows are counted inside each run from its start (the accumulator after its
    reset); a bad sample only ever opens a run and is left out; a window cut short by the next
    run is dropped. Returns (times, means), one row per complete window."""
    start = bad | gap
    start[0] = True
    run = np.cumsum(start)
    first = np.flatnonzero(start)
    pos = np.arange(ts.shape[0]) - first[run - 1] - bad[first].astype(np.int64)[run - 1]
    ok = ~bad
    win = np.where(ok, run * (ts.shape[0] + 1) + pos // k, -1)
    _, inv, cnt = np.unique(win[ok], return_inverse=True, return_counts=True)
    full = cnt == k
    dv = np.stack([np.bincount(inv, weights=acc[ok, j] * dt[ok]) for j in (0, 1)], axis=1)
    sdt = np.bincount(inv, weights=dt[ok])
    tm = np.bincount(inv, weights=ts[ok]) / cnt
    means: NDArray[np.float64] = dv[full] / sdt[full, None]
    times: NDArray[np.float64] = tm[full]
    return times, means


def bin_events(
    t: NDArray[np.float64], te: NDArray[np.float64], ye: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Events at times ``te`` with values ``ye`` (n, k), each given to its nearest time-base
    sample: per sample the mean of its events (0 where none) and their count."""
    n = t.shape[0]
    half = 0.5 * float(np.median(np.diff(t))) if n > 1 else 0.0
    keep = (te >= t[0] - half) & (te <= t[-1] + half)
    te, ye = te[keep], ye[keep]
    idx = np.searchsorted(0.5 * (t[1:] + t[:-1]), te) if n > 1 else np.zeros(te.size, np.intp)
    count = np.bincount(idx, minlength=n).astype(np.float64)
    out = np.zeros((n, ye.shape[1]))
    for j in range(ye.shape[1]):
        out[:, j] = np.bincount(idx, weights=ye[:, j], minlength=n)
    np.divide(out, count[:, None], out=out, where=count[:, None] > 0)
    return out, count


def _at_rate_samples(b: SourceBuilder) -> dict[str, object]:
    """``drag_acc_x/y`` (m/s^2, FRD, the raw specific force: bias not removed) and
    ``drag_acc_n``: the drag samples the EKF forms from the IMU (see
    :data:`DRAG_WINDOW_IMU_SAMPLES`), rebuilt from ``sensor_combined`` where it is logged at its
    rate: windows of that many consecutive samples, none containing a clipping sample
    (``accelerometer_clipping``) or a logging gap (a sample the log dropped), each the
    ``sum(a dt) / sum(dt)`` over its samples at the mean of their times; given to the nearest
    time-base sample (mean and count there)."""
    sc = b.raw.series.get("sensor_combined")
    need = (*_vec("accelerometer_m_s2"), "accelerometer_integral_dt")
    if sc is None or len(sc) < 2 or not _fields_present(sc, need):
        return {"why": "no sensor_combined with accelerometer_m_s2 and its integral_dt"}
    stamp = sc.stamp_ns
    if "accelerometer_timestamp_relative" in sc.fields:
        rel = sc.fields["accelerometer_timestamp_relative"].astype(np.int64)
        stamp = stamp + np.where(rel == _INT32_MAX, 0, rel) * 1000
    src = SampledSource(sc, b.t0_ns, stamp)
    acc = src.values(_vec("accelerometer_m_s2"))[:, :2]
    dt = src.values(("accelerometer_integral_dt",))[:, 0] * 1e-6
    ts = src.t
    span = float(ts[-1] - ts[0])
    coverage = float(np.sum(dt[dt > 0]) / span) if span > 0 else 0.0
    rate = (ts.shape[0] - 1) / span if span > 0 else 0.0
    period = float(np.median(dt)) if dt.size else 0.0
    facts: dict[str, Any] = {"rate_hz": rate, "coverage": coverage, "integral_s": period}
    if coverage < _AT_RATE_COVERAGE:
        facts["why"] = (
            f"sensor_combined is logged at {rate:.1f} Hz, one {1000 * period:.0f} ms integral "
            f"per sample ({100 * coverage:.0f} % of the time covered): not the IMU samples "
            "whose means the EKF fuses"
        )
        return facts
    clip = np.zeros(ts.shape[0], dtype=bool)
    if "accelerometer_clipping" in sc.fields:
        clip = src.values(("accelerometer_clipping",))[:, 0] != 0
    bad = clip | ~np.all(np.isfinite(acc), axis=1) | ~(dt > 0)
    gap = np.zeros(ts.shape[0], dtype=bool)
    gap[1:] = np.diff(ts) > 1.5 * np.maximum(dt[1:], 1e-6)  # a logged sample is missing
    tm, mean = window_means(ts, acc, dt, bad, gap, DRAG_WINDOW_IMU_SAMPLES)
    vals, count = bin_events(b.t, tm, mean)
    b.put(
        ("drag_acc_x", "drag_acc_y", "drag_acc_n"),
        np.column_stack([vals, count]),
        [
            "sensor_combined.accelerometer_m_s2[0]",
            "sensor_combined.accelerometer_m_s2[1]",
            "sensor_combined (drag samples per time-base sample)",
        ],
        f"the EKF's drag samples: means of {DRAG_WINDOW_IMU_SAMPLES} consecutive IMU samples "
        "(none clipping, no logging gap), each at its mean time, given to the nearest "
        "time-base sample (mean there; 0 where drag_acc_n is 0)",
    )
    facts.update(
        {
            "window_imu_samples": DRAG_WINDOW_IMU_SAMPLES,
            "n_samples": int(tm.shape[0]),
            "clipping_imu_samples": int(np.count_nonzero(clip)),
            "logging_gaps": int(np.count_nonzero(gap)),
        }
    )
    return facts


def _drag_fusion_on(params: Mapping[str, float]) -> bool:
    ctrl = params.get("EKF2_DRAG_CTRL")
    if ctrl is not None:
        return float(ctrl) > 0
    mask = params.get("EKF2_AID_MASK")
    return mask is not None and (int(mask) & _DRAG_FUSION_AID_BIT) != 0


def _horizon_lag(
    b: SourceBuilder, states: SampledSource, innov: Series, innov_idx: NDArray[np.intp]
) -> tuple[float, str]:
    """How far the EKF's fusion time horizon lies behind the innovations' publication: their
    ``timestamp - timestamp_sample`` where logged, else the lag at which the logged delayed
    velocity states (``states[4..5]``) best match the local position velocity (least squares
    over 0 .. 0.5 s in 5 ms steps)."""
    if "timestamp_sample" in innov.fields:
        lag = (innov.stamp_ns[innov_idx] - innov.field("timestamp_sample")[innov_idx]) / 1e9
        return float(np.median(lag)), "timestamp - timestamp_sample of the innovations"
    lp = b.raw.series["vehicle_local_position"]
    lps = SampledSource(lp, b.t0_ns)
    v_out = lps.values(("vx", "vy"))
    v_st = states.values(("states[4]", "states[5]"))
    inside = (states.t > lps.t[0] + 0.5) & (states.t < lps.t[-1])
    lags = np.arange(0.0, 0.5001, 0.005)
    miss = [
        float(np.mean((interp_linear(lps.t, v_out, states.t[inside] - g) - v_st[inside]) ** 2))
        for g in lags
    ]
    return float(lags[int(np.argmin(miss))]), (
        "the lag at which the delayed velocity states best match vehicle_local_position "
        "(least squares, 0 .. 0.5 s)"
    )


def _rebuilt_samples(b: SourceBuilder) -> dict[str, Any]:
    """``px4_drag_meas_x/y`` (m/s^2, FRD, bias already removed by the EKF) and
    ``px4_drag_meas_n``: the drag measurement the EKF fused, rebuilt from its logged innovation
    and states, ``mea_acc = pred_acc - innov`` (PX4-ECL ``EKF/drag_fusion.cpp``, commit
    005df7a88196cae6f95e29f83a486b5e832c8da8, and EKF2 ``drag_fusion.cpp``:
    ``innovation = pred_acc - mea_acc``), with the prediction from the logged delayed-horizon
    states (quaternion ``states[0..3]``, velocity ``states[4..6]``, wind ``states[22..23]``,
    linear between their samples) and the log's own parameters at the median logged air
    density; each at its fusion time (publication minus the time-horizon lag, see
    :func:`_horizon_lag`), given to the nearest time-base sample. Only innovations whose
    axes are not both exactly 0 (never computed) are used."""
    params = b.raw.metadata.get("parameters") or {}
    if not _drag_fusion_on(params):
        return {"why": "drag fusion was off (EKF2_DRAG_CTRL / EKF2_AID_MASK bit 5)"}
    for topic, fields in (
        ("ekf2_innovations", ("drag_innov[0]", "drag_innov[1]")),
        ("estimator_innovations", ("drag[0]", "drag[1]")),
    ):
        key = topic if topic == "ekf2_innovations" else _primary(b, topic)[0]
        inn = b.raw.series.get(key)
        if inn is not None and len(inn) > 0 and _fields_present(inn, fields):
            break
    else:
        return {"why": "no drag innovations logged (ekf2_innovations / estimator_innovations)"}
    st_fields = (*_vec("states", 7), *(f"states[{i}]" for i in _WIND_STATES))
    st = None
    for topic in ("estimator_status", "estimator_states"):
        key_s = topic if topic == "estimator_status" else _primary(b, topic)[0]
        cand = b.raw.series.get(key_s)
        if cand is not None and len(cand) > 1 and _fields_present(cand, st_fields):
            st = SampledSource(cand, b.t0_ns)
            break
    if st is None:
        return {"why": "no EKF states logged (estimator_status / estimator_states .states)"}
    isrc = SampledSource(inn, b.t0_ns)
    innov = isrc.values(fields)
    used = np.all(np.isfinite(innov), axis=1) & np.any(innov != 0, axis=1)
    used &= (isrc.t >= st.t[0]) & (isrc.t <= st.t[-1])
    if not used.any():
        return {"why": f"{inn.topic}: no drag innovation was computed"}
    # the firmware's model (compiled kernels) only for a log that fused drag
    from quadlog.core.rotations import quat_to_rot
    from quadlog.identify.autopilot import px4_firmware_specific_force

    te = isrc.t[used]
    x = interp_linear(st.t, st.values(st_fields), te)
    q = x[:, :4] / np.linalg.norm(x[:, :4], axis=1, keepdims=True)
    rel = x[:, 4:7].copy()
    rel[:, :2] -= x[:, 7:9]
    u = np.einsum("nji,nj->ni", quat_to_rot(q), rel)
    rho = b.cols.get("air_density")
    rho_used = float(np.median(rho)) if rho is not None else 1.225
    try:
        pred = px4_firmware_specific_force(u, params, rho_used)
    except QuadlogError as err:
        return {"why": f"cannot predict the EKF's drag: {err}"}
    meas = pred - innov[used]
    ok = np.all(np.isfinite(meas), axis=1)
    lag, lag_how = _horizon_lag(b, st, inn, isrc.index[used])
    vals, count = bin_events(b.t, te[ok] - lag, meas[ok])
    b.put(
        ("px4_drag_meas_x", "px4_drag_meas_y", "px4_drag_meas_n"),
        np.column_stack([vals, count]),
        [f"{inn.topic}.{fields[0]}", f"{inn.topic}.{fields[1]}", f"{inn.topic} (per sample)"],
        f"the EKF's drag measurement rebuilt as pred - innov from {inn.topic} and "
        f"{st.series.topic}.states at the log's parameters and {rho_used:.4g} kg/m^3, at the "
        f"fusion time ({lag:.3f} s before publication), given to the nearest time-base sample",
    )
    # the EKF fuses a drag sample every 5 filter steps at least (module constant); its step:
    # EKF2_PREDICT_US, else the slowest of the ECL's FILTER_UPDATE_PERIOD_MS read (8, 10 and
    # 12 ms: PX4-ECL EKF/estimator_interface.h, e.g. 12 at 39ed74ea6d9b8601df323564296ede2caeb6d6e0)
    step = float(params.get("EKF2_PREDICT_US", 12000.0)) * 1e-6
    fused_hz = 1.0 / (DRAG_WINDOW_IMU_SAMPLES * step)
    air = te[ok]
    span = float(air[-1] - air[0]) if air.size > 1 else 0.0
    logged_hz = (air.size - 1) / span if span > 0 else 0.0
    coverage = logged_hz / fused_hz
    return {
        "innovations": inn.topic,
        "states": st.series.topic,
        "logged_rate_hz": logged_hz,
        "fused_rate_hz_at_least": fused_hz,
        "coverage": coverage,
        "n_samples": int(np.count_nonzero(ok)),
        "horizon_lag_s": lag,
        "horizon_lag_from": lag_how,
        "air_density_kg_m3": rho_used,
        "air_density_from": "vehicle_air_data.rho (median)" if rho is not None else "1.225",
    }


def _drag_samples(b: SourceBuilder) -> dict[str, object]:
    """The drag samples the EKF fuses, as far as the log holds them (see
    :func:`_at_rate_samples` and :func:`_rebuilt_samples`), and whether a replica fed from this
    log can be trusted (``trusted``; ``why_not`` in one sentence when it cannot)."""
    at_rate = _at_rate_samples(b)
    rebuilt = _rebuilt_samples(b)
    out: dict[str, Any] = {"sensor_combined": at_rate, "rebuilt": rebuilt}
    out["trusted"] = True
    if "drag_acc_x" in b.cols:
        out["source"] = "sensor_combined"
    elif "px4_drag_meas_x" in b.cols:
        out["source"] = "rebuilt"
        if rebuilt["coverage"] < _REBUILT_COVERAGE:
            out["trusted"] = False
            out["why_not"] = (
                f"it is fed 1 in {1 / rebuilt['coverage']:.0f} of the drag samples the EKF "
                f"fused ({rebuilt['innovations']} logged at {rebuilt['logged_rate_hz']:.1f} Hz, "
                f"fusion at {rebuilt['fused_rate_hz_at_least']:.0f} Hz or more), and the EKF's "
                "wind also moves with its GPS velocity fusion through the wind-velocity "
                "covariance, which a two-state replica does not carry"
            )
    else:
        out["source"] = None
        out["trusted"] = False
        out["why_not"] = f"{at_rate['why']}, and {rebuilt['why']}"
    return out
