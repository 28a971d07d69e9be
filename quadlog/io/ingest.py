"""``open_log``: any supported log into a validated FlightLog, saying what it chose and why.

Formats: the project's own Parquet/CSV (exact), MCAP (ROS 2 CDR, ROS 1, JSON), ROS 1 bags,
rosbag2 directories, PX4 ULog and ArduPilot DataFlash (``.BIN``, the ArduPilot profile), every
one read through the reader registry (:func:`quadlog.io.registry.read_raw`) and made a
FlightLog by a profile from the RawLog it returns. ROS logs go through a
:class:`~quadlog.io.profiles.maps.TopicMap` (a built-in profile detected from the topics, or a
user map) and the explicit alignment of :mod:`quadlog.io.align`; every choice is recorded in
``meta.extra``.
"""

from __future__ import annotations

import os

from quadlog.errors import LogValidationError
from quadlog.io.align import (
    AlignSettings,
)
from quadlog.io.errors import LogReadError
from quadlog.io.profiles.maps import TopicMap, detect_profile
from quadlog.io.profiles.ros import build_flightlog, used_fields
from quadlog.io.raw import RawLog
from quadlog.model.flightlog import FlightLog, LogMeta, check_log, time_base_evidence

__all__ = ["flightlog_from_ros_topics", "open_log", "read_quadlog_ros"]


def _with_mass(log: FlightLog, mass: float | None) -> FlightLog:
    """The log with the user's mass (``--mass``) in place of the one it recorded."""
    if mass is not None and log.meta.mass != mass:
        import dataclasses

        log.meta = dataclasses.replace(log.meta, mass=float(mass))
    return log


def _written_by_quadlog(scanned: RawLog, chosen: TopicMap) -> bool:
    """quadlog's own file: its topics, and its marker (the MCAP metadata record ``quadlog``,
    the bag's ``/quadlog/metadata`` topic), not merely topics that happen to be named so."""
    if scanned.format not in ("mcap", "ros1bag") or chosen.profile != "quadlog-sim":
        return False
    from quadlog.io.profiles.quadlog import META_RECORD, TOPIC_META

    if scanned.format == "mcap":
        # a complete file only: a truncated one is read from its topics, up to the cut, with
        # the reader's warning (its exact table, at the end of the file, is lost anyway)
        complete = scanned.metadata.get("summary") is True
        return complete and META_RECORD in scanned.metadata_records
    return scanned.topic_info(TOPIC_META) is not None


def _check_time_base(log: FlightLog, path: str | os.PathLike[str]) -> None:
    """The time-base check of :func:`~quadlog.model.flightlog.check_log`, worded as for the
    project's own files (whose readers run it before the FlightLog is built)."""
    why = time_base_evidence(log.t)
    if why is not None:
        raise LogValidationError("t", None, why, str(path))


def _read_own(path: str | os.PathLike[str], exact: bool) -> FlightLog:
    """quadlog's own MCAP or ROS 1 bag through the containers: the attachment (CRC checked),
    the metadata records, the bag's String topics and the numeric topics are read here and
    handed to the quadlog profile in a RawLog; the profile opens nothing."""
    from quadlog.errors import QuadlogError
    from quadlog.io.containers.mcap import check_mcap_complete
    from quadlog.io.detect import detect_format
    from quadlog.io.errors import check_input_file
    from quadlog.io.profiles import quadlog as own
    from quadlog.io.registry import read_raw, scan_raw

    p = check_input_file(path)
    kind = detect_format(p)
    if kind not in ("mcap", "ros1bag"):
        raise LogReadError(str(path), f"not an MCAP file or ROS 1 bag (the content is {kind})")
    try:
        if kind == "mcap":
            check_mcap_complete(p)
            head = read_raw(p, (), attachments=(own.ATTACHMENT_NAME,) if exact else ())
            log = own.restore_exact(head) if exact else None
            if log is not None:
                return log
        else:
            head = scan_raw(p)
        raw = read_raw(p, own.numeric_topics(head), texts=own.TEXT_TOPICS)
        return own.flightlog_from_quadlog_topics(raw)
    except QuadlogError:
        raise
    except Exception as err:  # a reader leaks nothing but LogReadError (lz4 raises RuntimeError)
        what = "MCAP file" if kind == "mcap" else "ROS 1 bag"
        reason = f"corrupt or truncated {what} ({own.first_line(err)})"
        raise LogReadError(str(path), reason) from err


def read_quadlog_ros(path: str | os.PathLike[str]) -> FlightLog:
    """Read a file written by :func:`~quadlog.io.writers.ros.write_mcap` or ``write_bag``.

    MCAP: the ``flightlog.parquet`` attachment restores the log exactly (bitwise, with its
    metadata); without it the log is rebuilt from the topics. Bag: rebuilt from the topics and
    the ``/quadlog/metadata`` message (see :func:`flightlog_from_ros_topics`).
    """
    return _read_own(path, exact=True)


def flightlog_from_ros_topics(path: str | os.PathLike[str]) -> FlightLog:
    """Rebuild a FlightLog from quadlog's ROS topics alone (ENU/FLU -> NED/FRD), MCAP or ROS 1
    bag, ignoring the MCAP attachment (see
    :func:`~quadlog.io.profiles.quadlog.flightlog_from_quadlog_topics`)."""
    return _read_own(path, exact=False)


def _quadlog_own(path: str | os.PathLike[str], mass: float | None) -> FlightLog:
    """A log quadlog wrote: restored exactly from its attachment (MCAP, CRC checked), else
    rebuilt from its topics with the metadata it recorded (ROS 1 bag). Either way it is the
    FlightLog that was written, columns and metadata, as through every other door; nothing is
    added to its metadata, so that it stays equal to the Parquet of the same flight."""
    return _with_mass(read_quadlog_ros(path), mass)


def _through_columns(raw: RawLog, tmap: TopicMap, mass: float | None) -> FlightLog:
    """A lab's table (CSV or Parquet) through the ``[columns]`` of its map, checked against
    physics like every log read through a map."""
    from quadlog.io.profiles.columns import flightlog_from_table
    from quadlog.io.profiles.tables import table_of

    assert tmap.columns is not None
    log = flightlog_from_table(
        table_of(raw), tmap.columns, mass if mass is not None else tmap.mass, tmap.vehicle_name
    )
    st = AlignSettings.from_table(tmap.align)
    _check_time_base(log, raw.path)
    why = check_log(log, st.frame_check)
    if why is not None:
        raise LogReadError(
            raw.path,
            f"frames look wrong: {why}; check [frames] in the column map {tmap.columns.source} "
            "([align] frame_check = false reads it as declared)",
        )
    return log


def _ardupilot_vehicle(metadata: dict[str, object]) -> str | None:
    """The firmware and frame a DataFlash log names (ArduPilot logs no airframe id)."""
    parts = [str(metadata[k]) for k in ("firmware", "frame") if metadata.get(k)]
    return " ".join(parts) or None


def open_log(
    path: str | os.PathLike[str],
    tmap: TopicMap | None = None,
    mass: float | None = None,
    settings: AlignSettings | None = None,
    *,
    cache: bool = True,
) -> FlightLog:
    """Open any supported log as a FlightLog.

    The project's own Parquet/CSV come back exactly; other tables (a lab's export) are read
    through the ``[columns]`` of ``tmap``. ROS logs (MCAP, bag, rosbag2) are decoded
    for the topics of ``tmap`` (or of the profile detected from their topics) and aligned;
    PX4 ULog uses the PX4 profile. With ``cache`` the aligned result is kept in the user's
    cache directory (:mod:`quadlog.io.cache`) and reused while the file and the settings are
    unchanged. Raises :class:`LogReadError` (one line) for bad input.
    """
    from quadlog.io.detect import detect_format
    from quadlog.io.registry import read_raw, scan_raw

    fmt = detect_format(path)
    if fmt in ("parquet", "csv"):
        table = read_raw(path)
        if tmap is not None and tmap.columns is not None:
            return _through_columns(table, tmap, mass)
        from quadlog.io.profiles.tables import flightlog_from_own_table

        return _with_mass(flightlog_from_own_table(table), mass)
    key = None
    if cache:
        from quadlog.io.cache import cache_key, load_cached

        key = cache_key(
            path,
            {
                "map": tmap.to_dict() if tmap is not None else None,
                "mass": mass,
                "settings": settings.to_dict() if settings is not None else None,
            },
        )
        hit = load_cached(key)
        if hit is not None:
            hit.meta.extra["cache"] = "hit"
            hit.meta.extra["source"] = str(path)  # a moved copy: the path it was opened by
            hit.source = str(path)
            return hit
    if fmt == "ulog":
        from quadlog.io.profiles.px4 import (
            PX4_PROFILE_TOPICS,
            ulog_identity,
            ulog_to_flightlog_columns,
        )

        raw = read_raw(path, PX4_PROFILE_TOPICS, candidates=True)
        cols, info = ulog_to_flightlog_columns(raw)
        vehicle, start_ns, clock = ulog_identity(raw.metadata, info)
        meta = LogMeta(
            vehicle=vehicle,
            mass=mass,
            start_time_ns=start_ns,
            extra={
                "source": str(path),
                "format": "ulog",
                "profile": "px4-ulog",
                "profile_reason": "PX4 ULog file",
                "ulog": info,
                "start_time_source": clock,
                "reader_warnings": list(raw.warnings),
            },
        )
        log = FlightLog(cols, meta, source=str(path))
    elif fmt == "dataflash":
        from quadlog.io.profiles.ardupilot import (
            ARDUPILOT_PROFILE_TOPICS,
            dataflash_to_flightlog_columns,
        )

        raw = read_raw(path, ARDUPILOT_PROFILE_TOPICS, candidates=True)
        cols, info = dataflash_to_flightlog_columns(raw)
        sim_wind = info.get("sim_wind")
        meta = LogMeta(
            vehicle=_ardupilot_vehicle(raw.metadata),
            mass=mass,
            true_wind=sim_wind,
            extra={
                "source": str(path),
                "format": "dataflash",
                "profile": "ardupilot",
                "profile_reason": "ArduPilot DataFlash log",
                "vehicle_class": info["vehicle_class"],
                "vehicle_description": info["vehicle_description"],
                "airborne_s": info["airborne_s"],
                "ardupilot": info,
                "parameters": raw.metadata.get("parameters") or {},
                "start_time_source": "none: the log's boot clock (TimeUS)",
                "reader_warnings": list(raw.warnings),
            },
        )
        log = FlightLog(cols, meta, source=str(path))
    elif fmt == "tlog":
        from quadlog.io.profiles.mavlink import TLOG_PROFILE_TOPICS, tlog_to_flightlog_columns

        raw = read_raw(path, TLOG_PROFILE_TOPICS)
        cols, info = tlog_to_flightlog_columns(raw)
        meta = LogMeta(
            vehicle=f"MAVLink system {info.get('vehicle_system')}",
            mass=mass,
            start_time_ns=t0 if isinstance(t0 := info["start_time_ns"], int) else 0,
            extra={
                "source": str(path),
                "format": "tlog",
                "profile": "mavlink-tlog",
                "profile_reason": "MAVLink telemetry log",
                "mavlink": info,
                "start_time_source": "the ground station's receive time (Unix)",
                "reader_warnings": list(raw.warnings),
            },
        )
        log = FlightLog(cols, meta, source=str(path))
    else:
        scanned = scan_raw(path)
        chosen = tmap if tmap is not None else detect_profile(scanned)
        if tmap is None and settings is None and _written_by_quadlog(scanned, chosen):
            return _quadlog_own(path, mass)  # exact as it is: not cached (nor marked a hit)
        raw = read_raw(path, topics=sorted(set(chosen.topics.values())), fields=used_fields(chosen))
        try:
            log = build_flightlog(raw, chosen, settings, mass, consume=True)
        except KeyError as err:  # a role mapped to a topic of another kind (imu -> a pose)
            what = err.args[0] if err.args else str(err)
            raise LogReadError(
                str(path), f"{what}; does the topic map give each role the right topic?"
            ) from None
    st = settings or (AlignSettings.from_table(tmap.align) if tmap is not None else None)
    _check_time_base(log, path)
    why = check_log(log, st is None or st.frame_check)
    if why is not None:
        raise LogReadError(
            str(path),
            f"frames look wrong: {why}; declare them in a topic map ([frames], --map FILE; "
            "[align] frame_check = false reads it as declared)",
        )
    if key is not None:
        from quadlog.io.cache import store_cached

        store_cached(key, log)
    return log
