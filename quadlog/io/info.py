"""``describe(path)``: what a log file written by quadlog holds, as a JSON-serialisable dict."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from quadlog.errors import LogValidationError, QuadlogError
from quadlog.io.detect import detect_format
from quadlog.io.errors import LogReadError, escape_controls
from quadlog.io.registry import read_raw

# the readers of one format (pyarrow for tables, mcap, rosbags) are imported by the functions
# that describe that format: `quadlog info` on a ULog loads none of them
from quadlog.model.flightlog import OPTIONAL_GROUPS, REQUIRED_COLUMNS

if TYPE_CHECKING:
    from collections.abc import Mapping

    from quadlog.io.profiles.maps import TopicMap
    from quadlog.io.raw import RawLog

__all__ = ["PROFILE_QUADLOG", "describe", "describe_source"]


def _cleaned(x: object) -> object:
    if isinstance(x, str):
        return escape_controls(x)
    if isinstance(x, dict):
        return {_cleaned(k): _cleaned(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_cleaned(v) for v in x]
    return x


def _clean(d: Mapping[str, object]) -> dict[str, object]:
    """``d`` with the names a log gives escaped (:func:`escape_controls`): topics, types and
    encodings, the warnings and the profile's reason (which quote them), and the vehicle's
    name. The metadata's values stay the data they are (JSON escapes them anyway)."""
    out = dict(d)
    for key in ("topics", "warnings", "profile_reason", "topic_map"):
        if key in out:
            out[key] = _cleaned(out[key])
    meta = out.get("meta")
    if isinstance(meta, dict) and isinstance(meta.get("vehicle"), str):
        out["meta"] = {**meta, "vehicle": escape_controls(meta["vehicle"])}
    return out


PROFILE_QUADLOG = "quadlog-sim"
"""Profile name of files written by quadlog's own writers."""


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _describe_table(path: Path, fmt: str, out: dict[str, Any]) -> None:
    import pyarrow.parquet as pq

    from quadlog.io.containers.tabular import (
        CSV_META_PREFIX,
        PARQUET_META_KEY,
        read_csv,
        read_parquet,
    )

    if fmt == "parquet":
        log = read_parquet(path)
        schema_meta = pq.read_schema(path).metadata or {}
        by_quadlog = PARQUET_META_KEY.encode() in schema_meta
    else:
        log = read_csv(path)
        with path.open("rb") as fh:
            by_quadlog = fh.readline().startswith(CSV_META_PREFIX.encode())
    out["profile"] = PROFILE_QUADLOG if by_quadlog else None
    out["duration_s"] = log.duration
    out["start_time_ns"] = int(log.meta.start_time_ns)
    out["n_samples"] = len(log)
    out["columns"] = log.columns
    out["meta"] = log.meta.to_dict()


def _describe_mcap(path: Path, out: dict[str, Any]) -> None:
    from mcap.reader import make_reader

    from quadlog.io.containers.mcap import check_mcap_complete
    from quadlog.io.profiles import quadlog as ros

    source = str(path)
    check_mcap_complete(path)
    with path.open("rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise LogReadError(source, "MCAP file has no summary section (not written by quadlog)")
        stats = summary.statistics
        topics = []
        for cid, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            topics.append(
                {
                    "topic": channel.topic,
                    "type": schema.name if schema is not None else None,
                    "count": int(stats.channel_message_counts.get(cid, 0)),
                    "encoding": channel.message_encoding,
                }
            )
        records = {rec.name: dict(rec.metadata) for rec in reader.iter_metadata()}
    out["topics"] = sorted(topics, key=lambda x: x["topic"])
    out["mcap_profile"] = header.profile
    out["library"] = header.library
    if stats.message_count:
        out["duration_s"] = (stats.message_end_time - stats.message_start_time) / 1e9
        out["start_time_ns"] = int(stats.message_start_time)
    record = records.get(ros.META_RECORD)
    if record is not None:
        meta = ros.meta_from_record(record, source)
        if record.get("software", "").startswith("quadlog"):
            out["profile"] = PROFILE_QUADLOG
        out["meta"] = meta.to_dict()
        out["start_time_ns"] = int(meta.start_time_ns)
        if "columns" in record:
            out["columns"] = ros.columns_from_json(record["columns"], source)
    counts = {t["topic"]: t["count"] for t in out["topics"]}
    if ros.TOPIC_POSE in counts:
        out["n_samples"] = counts[ros.TOPIC_POSE]


def _describe_bag(path: Path, out: dict[str, Any]) -> None:
    from rosbags.rosbag1 import Reader

    from quadlog.io.containers.tabular import meta_from_json
    from quadlog.io.profiles import quadlog as ros

    source = str(path)
    with Reader(path) as reader:
        out["topics"] = sorted(
            (
                {
                    "topic": c.topic,
                    "type": c.msgtype.replace("/msg/", "/"),
                    "count": int(c.msgcount),
                    "encoding": "ros1",
                }
                for c in reader.connections
            ),
            key=lambda x: x["topic"],
        )
        if reader.message_count:
            # rosbags reports end_time one nanosecond after the last message.
            out["duration_s"] = (reader.end_time - 1 - reader.start_time) / 1e9
            out["start_time_ns"] = int(reader.start_time)
    from quadlog.io.containers.bag import read_bag

    texts = read_bag(path, (), texts=ros.TEXT_TOPICS).texts
    if ros.TOPIC_META in texts:
        meta = meta_from_json(texts[ros.TOPIC_META], source, f"topic {ros.TOPIC_META}")
        out["profile"] = PROFILE_QUADLOG
        out["meta"] = meta.to_dict()
        out["start_time_ns"] = int(meta.start_time_ns)
    if ros.TOPIC_COLUMNS in texts:
        out["columns"] = ros.columns_from_json(texts[ros.TOPIC_COLUMNS], source)
    counts = {t["topic"]: t["count"] for t in out["topics"]}
    if ros.TOPIC_POSE in counts:
        out["n_samples"] = counts[ros.TOPIC_POSE]


def describe(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Describe a log written by quadlog (MCAP, ROS 1 bag, Parquet or CSV).

    Returns a JSON-serialisable dict with the keys ``path``, ``format`` (``mcap``, ``ros1bag``,
    ``parquet`` or ``csv``), ``size_bytes``, ``sha256``, ``profile`` (``"quadlog-sim"`` when
    written by quadlog, else None), ``duration_s``, ``start_time_ns`` (the log's absolute
    start, ``meta.start_time_ns``), ``n_samples``, ``topics`` (list of ``topic``, ``type``,
    ``count``, ``encoding``; empty for tables), ``columns`` (the FlightLog columns the file
    can fill) and ``meta`` (the LogMeta dict, or None). MCAP adds ``mcap_profile`` and
    ``library`` from its header.

    For MCAP the counts are the summary's ``channel_message_counts``; for bags the
    connections' message counts. ``duration_s`` of ROS files comes from the message stamps
    (nanosecond resolution); of tables, from ``t``.

    Raises
    ------
    LogReadError
        Missing, empty, truncated, or not a log (one line naming the file); a table that is
        not a valid FlightLog is reported as a LogReadError too.
    """
    p = Path(path)
    fmt = detect_format(p)
    out: dict[str, Any] = {
        "path": str(path),
        "format": fmt,
        "size_bytes": p.stat().st_size,
        "sha256": _sha256(p),
        "profile": None,
        "duration_s": None,
        "start_time_ns": None,
        "n_samples": None,
        "topics": [],
        "columns": [],
        "meta": None,
    }
    if fmt in {"parquet", "csv"}:
        try:
            _describe_table(p, fmt, out)
        except LogValidationError as err:
            at = f" at sample {err.index}" if err.index is not None else ""
            reason = f"not a valid flight log: column {err.column!r}{at}: {err.reason}"
            raise LogReadError(str(path), reason) from err
    else:
        try:
            if fmt == "mcap":
                _describe_mcap(p, out)
            else:
                _describe_bag(p, out)
        except QuadlogError:
            raise
        except Exception as err:  # nothing but LogReadError leaves a reader (lz4: RuntimeError)
            from quadlog.io.profiles.quadlog import first_line

            what = "MCAP file" if fmt == "mcap" else "ROS 1 bag"
            raise LogReadError(
                str(path), f"corrupt or truncated {what} ({first_line(err)})"
            ) from err
    out = _clean(out)
    json.dumps(out)  # fail here, not in the caller, if something is not serialisable
    return out


_G = OPTIONAL_GROUPS
# the FlightLog columns each role's topic fills (the model's own column groups)
_ROLE_COLUMNS: dict[str, list[str]] = {
    "pose": [c for c in REQUIRED_COLUMNS if not c.startswith("v_")],
    "velocity": [c for c in REQUIRED_COLUMNS if c.startswith("v_")],
    "imu": [*_G["omega"], *_G["acc"]],
    "setpoint": [*_G["p_d"], *_G["v_d"], *_G["a_d"], *_G["yaw_d"]],
    "rotor_speeds": ["rotor_speed_*"],
    "wind": list(_G["wind"]),
}


def _describe_through_columns(
    path: str | os.PathLike[str], fmt: str, tmap: TopicMap
) -> dict[str, object]:
    """A lab's table read through the ``[columns]`` of its map: the FlightLog columns it fills,
    which of them are derived, and the reader's warnings."""
    from quadlog.io.ingest import open_log

    log = open_log(path, tmap)
    p = Path(path)
    return _clean(
        {
            "path": str(path),
            "format": fmt,
            "size_bytes": p.stat().st_size,
            "sha256": _sha256(p),
            "profile": log.meta.extra.get("profile"),
            "profile_reason": log.meta.extra.get("profile_reason"),
            "duration_s": log.duration,
            "start_time_ns": int(log.meta.start_time_ns),
            "n_samples": len(log),
            "topics": [],
            "columns": log.columns,
            "derived": list(log.meta.derived),
            "warnings": list(log.meta.extra.get("warnings", [])),
            "meta": log.meta.to_dict(),
        }
    )


def _describe_dataflash(path: str | os.PathLike[str], raw: RawLog, out: dict[str, Any]) -> None:
    """An ArduPilot log: message types with their rates, firmware, vehicle and EKF, airborne
    time, and the FlightLog columns the ArduPilot profile fills (a Rover's too: it is described,
    the fits refuse it)."""
    from quadlog.io.profiles.ardupilot import (
        ARDUPILOT_PROFILE_TOPICS,
        dataflash_to_flightlog_columns,
    )

    md = raw.metadata
    dur = raw.duration_s
    for t in out["topics"]:
        t["rate_hz"] = round(t["count"] / dur, 3) if dur > 0 else None
    params = md.get("parameters") or {}
    out["ardupilot"] = {
        "firmware": md.get("firmware"),
        "vehicle_type": md.get("vehicle_type"),
        "frame": md.get("frame"),
        "ekf_type": params.get("AHRS_EKF_TYPE"),
        "is_simulation": md.get("is_simulation"),
        "n_parameters": len(params),
    }
    out["profile"] = "ardupilot"
    try:
        prof = read_raw(path, ARDUPILOT_PROFILE_TOPICS, candidates=True)
        _instance_rates(out["topics"], prof, dur)
        cols, info = dataflash_to_flightlog_columns(prof)
    except QuadlogError as err:
        out["profile_reason"] = str(err)
        return
    out["profile_reason"] = "ArduPilot DataFlash log"
    out["columns"] = list(cols)
    out["ardupilot"].update(
        {
            "vehicle_class": info["vehicle_class"],
            "airborne_s": info["airborne_s"],
            "ekf": info["ekf"],
            "thrust": info["thrust"],
            "autopilot_wind": info["autopilot_wind"],
            "air_density": info["air_density"],
            "sim_wind": info["sim_wind"],
        }
    )
    out["warnings"] += [w for w in info.get("warnings", []) if w not in out["warnings"]]


def _describe_tlog(path: str | os.PathLike[str], raw: RawLog, out: dict[str, Any]) -> None:
    """A telemetry log: the vehicle's messages with their rates, and whether they allow an
    identification (else the profile's one-line refusal with the rates)."""
    from quadlog.io.profiles.mavlink import (
        TLOG_PROFILE_TOPICS,
        tlog_rates,
        tlog_to_flightlog_columns,
    )

    rates = tlog_rates(raw)
    for t in out["topics"]:
        t["rate_hz"] = round(rates.get(t["topic"], 0.0), 3)
    out["profile"] = "mavlink-tlog"
    try:
        cols, info = tlog_to_flightlog_columns(read_raw(path, TLOG_PROFILE_TOPICS))
    except LogReadError as err:
        out["profile_reason"] = err.reason
        out["identification"] = {"possible": False, "why": err.reason}
        return
    out["profile_reason"] = "MAVLink telemetry log"
    out["columns"] = list(cols)
    out["identification"] = {"possible": True, "messages": info["messages"]}


def _instance_rates(topics: list[dict[str, Any]], raw: RawLog, dur: float) -> None:
    """For a topic logged per instance (IMU ``I``, EKF core ``C``, ``ESC.Instance``) among
    those ``raw`` read: how many instances, and the rate of each (the count over the
    instances, per second)."""
    fields = raw.metadata.get("instance_fields") or {}
    for t in topics:
        s = raw.series.get(t["topic"])
        f = fields.get(t["topic"]) or next(
            (c for c in ("I", "C", "Instance") if s is not None and c in s.fields), None
        )
        if s is None or f is None or f not in s.fields or len(s) == 0:
            continue
        ids, counts = np.unique(np.asarray(s.fields[f]), return_counts=True)
        t["instances"] = int(ids.shape[0])
        if dur > 0:
            t["rate_hz_per_instance"] = round(float(counts.mean()) / dur, 3)


def describe_source(path: str | os.PathLike[str], tmap: TopicMap | None = None) -> dict[str, Any]:
    """Describe any supported log: the project's own files via :func:`describe`; ROS logs and
    PX4 ULog by their topics (the file's own counts), the profile that would be used and why,
    and the FlightLog columns it can fill. ``tmap`` is a :class:`~quadlog.io.profiles.TopicMap`.
    """
    from quadlog.io.detect import detect_format
    from quadlog.io.profiles import detect_profile
    from quadlog.io.registry import scan_raw

    fmt = detect_format(path)
    if fmt in {"parquet", "csv"} and tmap is not None and tmap.columns is not None:
        return _describe_through_columns(path, fmt, tmap)
    if fmt in {"parquet", "csv"}:
        return describe(path)
    if fmt in {"mcap", "ros1bag"} and tmap is None:
        try:
            own = describe(path)
        except QuadlogError:
            own = {}  # not readable as a complete quadlog file: the general reader says why
        if own.get("profile") == "quadlog-sim":
            own["profile_reason"] = "written by quadlog (metadata record)"
            return own
    profile_raw = None
    if fmt == "ulog":
        # a ULog has no index: its scan parses the whole file, as the read does. The read of
        # the profile's topics lists every topic with its count, the metadata and warnings the
        # scan would (scan_ulog is that read without series): one parse, not two
        from quadlog.io.profiles.px4 import PX4_PROFILE_TOPICS

        profile_raw = read_raw(path, PX4_PROFILE_TOPICS, candidates=True)
        raw = profile_raw
    else:
        raw = scan_raw(path)
    p = Path(path)
    size = (
        p.stat().st_size
        if p.is_file()
        else sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
    )
    out: dict[str, Any] = {
        "path": str(path),
        "format": fmt,
        "size_bytes": size,
        "sha256": _sha256(p) if p.is_file() else None,
        "duration_s": raw.duration_s,
        "start_time_ns": raw.start_ns,
        "n_messages": raw.message_count(),
        "topics": [
            {
                "topic": t.topic,
                "type": t.msgtype,
                "count": t.count,
                "encoding": t.encoding,
                "connections": t.connections,
            }
            for t in raw.topics
        ],
        "warnings": list(raw.warnings),
        "profile": None,
        "profile_reason": None,
        "columns": [],
        "metadata": {k: v for k, v in raw.metadata.items() if k != "parameters"},
    }
    if profile_raw is not None:
        from quadlog.io.profiles.px4 import ulog_to_flightlog_columns

        cols_px4, ulog_info = ulog_to_flightlog_columns(profile_raw)
        out["profile"] = "px4-ulog"
        out["profile_reason"] = "PX4 ULog file"
        out["columns"] = list(cols_px4)
        out["warnings"] += [w for w in ulog_info.get("warnings", []) if w not in out["warnings"]]
    elif fmt == "dataflash":
        _describe_dataflash(path, raw, out)
    elif fmt == "tlog":
        _describe_tlog(path, raw, out)
    else:
        try:
            chosen = tmap if tmap is not None else detect_profile(raw)
        except QuadlogError as err:
            out["profile_reason"] = str(err)
        else:
            out["profile"] = chosen.profile
            out["profile_reason"] = chosen.reason
            out["topic_map"] = chosen.topics
            cols: list[str] = []
            for role in chosen.topics:
                if role == "thrust":
                    cols.append(
                        "thrust_normalized" if chosen.thrust_units == "normalized" else "thrust"
                    )
                else:
                    cols += _ROLE_COLUMNS.get(role, [])
            if "velocity" not in chosen.topics:
                cols += ["v_x", "v_y", "v_z"]
                out["derived"] = ["v_x", "v_y", "v_z"]
            out["columns"] = cols
    out = _clean(out)
    json.dumps(out, default=str)
    return out
