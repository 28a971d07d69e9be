"""Ingest speed: quadlog's reader beside raw mcap iteration, mcap_ros2 and rosbags, in one run.

A ROS 2 MCAP of Odometry + Imu (``--messages``, default 1,000,000, half each, zstd chunks) is
generated once into a temporary directory, then:

1. raw ``mcap`` iteration without decoding (the floor: reading and decompressing chunks),
2. ``mcap_ros2`` decoding (``iter_decoded_messages``) on a subset, normalised,
3. ``rosbags`` deserialisation (``typestore.deserialize_cdr``) on a subset, normalised,
4. quadlog ``read_raw`` (decoded into numpy arrays) on every message, with its peak traced
   memory beside the size of the arrays it returns,
5. quadlog ``open_log`` (decode + align into a FlightLog) cold, then reopened from the cache.

Targets (issue 3): >= 1 M messages/s and >= 10x rosbags for read_raw; peak memory <= 3x the
final arrays; cache reopen >= 50x faster than the first read. The machine is shared and
noisy: compare the ratios printed, which are measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path
from typing import Any

import numpy as np


def _probe(k: int) -> float:
    return 12345.678 + 1.0009765625 * k


def _template(
    store: Any, msgtype: str, build: Any, n_fields: int
) -> tuple[bytes, list[int], int, int]:
    """Serialise one message with probe values; return it and the probes' byte offsets."""
    probes = [_probe(j) for j in range(n_fields)]
    raw = bytes(store.serialize_cdr(build(probes, 111111, 222222), msgtype))
    offs = []
    for p in probes:
        pat = struct.pack("<d", p)
        assert raw.count(pat) == 1, "probe not unique"
        offs.append(raw.find(pat))
    sec = raw.find(struct.pack("<i", 111111))
    nsec = raw.find(struct.pack("<I", 222222))
    return raw, offs, sec, nsec


def generate(path: Path, n_messages: int) -> None:
    from mcap.writer import CompressionType, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    Header = T["std_msgs/msg/Header"]
    Time = T["builtin_interfaces/msg/Time"]
    V3 = T["geometry_msgs/msg/Vector3"]
    Pt = T["geometry_msgs/msg/Point"]
    Q = T["geometry_msgs/msg/Quaternion"]

    def odom(v: list[float], sec: int, nsec: int) -> Any:
        pose = T["geometry_msgs/msg/Pose"](Pt(*v[0:3]), Q(*v[3:7]))
        tw = T["geometry_msgs/msg/Twist"](V3(*v[7:10]), V3(*v[10:13]))
        return T["nav_msgs/msg/Odometry"](
            Header(Time(sec, nsec), "map"),
            "base_link",
            T["geometry_msgs/msg/PoseWithCovariance"](pose, np.zeros(36)),
            T["geometry_msgs/msg/TwistWithCovariance"](tw, np.zeros(36)),
        )

    def imu(v: list[float], sec: int, nsec: int) -> Any:
        return T["sensor_msgs/msg/Imu"](
            Header(Time(sec, nsec), "base_link"),
            Q(*v[0:4]),
            np.zeros(9),
            V3(*v[4:7]),
            np.zeros(9),
            V3(*v[7:10]),
            np.zeros(9),
        )

    half = n_messages // 2
    rng = np.random.default_rng(0)
    t_ns = 1_700_000_000_000_000_000 + np.arange(half, dtype=np.int64) * 1_000_000  # 1 kHz
    specs = [("/odom", "nav_msgs/msg/Odometry", odom, 13), ("/imu", "sensor_msgs/msg/Imu", imu, 10)]
    with path.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD, chunk_size=4 * 1024 * 1024)
        w.start(profile="ros2", library="quadlog bench_ingest")
        chans = []
        bufs = []
        for topic, mt, build, nf in specs:
            text, _ = ts.generate_msgdef(mt, ros_version=2)
            sid = w.register_schema(name=mt, encoding="ros2msg", data=text.encode())
            chans.append(w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid))
            tpl, offs, so, no = _template(ts, mt, build, nf)
            buf = np.frombuffer(tpl * half, dtype=np.uint8).reshape(half, len(tpl)).copy()
            vals = rng.normal(size=(half, nf))
            qs = slice(3, 7) if topic == "/odom" else slice(0, 4)  # unit quaternions (w first)
            vals[:, qs] /= np.linalg.norm(vals[:, qs], axis=1, keepdims=True)
            for j, off in enumerate(offs):
                buf[:, off : off + 8] = vals[:, j : j + 1].astype("<f8").view(np.uint8)
            buf[:, so : so + 4] = (
                (t_ns // 1_000_000_000).astype("<i4").reshape(-1, 1).view(np.uint8)
            )
            buf[:, no : no + 4] = (t_ns % 1_000_000_000).astype("<u4").reshape(-1, 1).view(np.uint8)
            bufs.append(buf)
        for k in range(half):
            for c, buf in zip(chans, bufs, strict=True):
                w.add_message(
                    c, log_time=int(t_ns[k]), data=buf[k].tobytes(), publish_time=int(t_ns[k])
                )
        w.finish()


def _rate(n: int, s: float) -> float:
    return n / s if s > 0 else float("inf")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=1_000_000)
    ap.add_argument("--subset", type=int, default=50_000, help="messages for the slow peers")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    say = (lambda s: print(s, file=sys.stderr)) if a.json else print
    say("quadlog ingest benchmark (shared, noisy machine: compare the ratios)")
    tmp = Path(tempfile.mkdtemp(prefix="quadlog-bench-"))
    os.environ["QUADLOG_CACHE_DIR"] = str(tmp / "cache")
    path = tmp / "odom_imu.mcap"
    t0 = time.perf_counter()
    generate(path, a.messages)
    say(
        f"generated {a.messages:,} messages ({path.stat().st_size / 1e6:.0f} MB) in {time.perf_counter() - t0:.1f} s"
    )
    out: dict[str, Any] = {"messages": a.messages, "file_bytes": path.stat().st_size}

    from mcap.reader import make_reader

    t0 = time.perf_counter()
    with path.open("rb") as fh:
        n_raw = sum(1 for _ in make_reader(fh).iter_messages())
    out["raw_mcap_msgs_per_s"] = _rate(n_raw, time.perf_counter() - t0)

    from mcap_ros2.decoder import DecoderFactory

    t0 = time.perf_counter()
    with path.open("rb") as fh:
        it = make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
        n = 0
        for _ in it:
            n += 1
            if n >= a.subset:
                break
    out["mcap_ros2_msgs_per_s"] = _rate(n, time.perf_counter() - t0)

    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    with path.open("rb") as fh:
        msgs = []
        for _s, ch, m in make_reader(fh).iter_messages():
            msgs.append((ch.topic, m.data))
            if len(msgs) >= a.subset:
                break
    types = {"/odom": "nav_msgs/msg/Odometry", "/imu": "sensor_msgs/msg/Imu"}
    t0 = time.perf_counter()
    for topic, data in msgs:
        ts.deserialize_cdr(data, types[topic])
    out["rosbags_msgs_per_s"] = _rate(len(msgs), time.perf_counter() - t0)

    from quadlog.io.ingest import open_log
    from quadlog.io.profiles import TopicMap
    from quadlog.io.sources import read_raw

    # warm-up on a small file of the same types: imports and decoder set-up, once per process
    small = tmp / "small.mcap"
    generate(small, 10_000)
    t0 = time.perf_counter()
    read_raw(small, ["/odom", "/imu"])
    out["first_read_in_process_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    raw = read_raw(path, ["/odom", "/imu"])
    dt = time.perf_counter() - t0
    n_dec = sum(len(s) for s in raw.series.values())
    arrays = sum(
        a_.nbytes
        for s in raw.series.values()
        for a_ in [s.stamp_ns, s.log_time_ns, *s.fields.values()]
    )
    del raw
    # memory in a second, separate pass: tracing slows allocation, so it is not timed
    tracemalloc.start()
    raw = read_raw(path, ["/odom", "/imu"])
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del raw
    out.update(
        read_raw_msgs_per_s=_rate(n_dec, dt),
        read_raw_messages=n_dec,
        peak_traced_bytes=peak,
        final_array_bytes=arrays,
    )

    tmap = TopicMap({"pose": "/odom", "velocity": "/odom", "imu": "/imu"}, "enu", "flu")
    t0 = time.perf_counter()
    lg = open_log(path, tmap)
    cold = time.perf_counter() - t0
    t0 = time.perf_counter()
    lg2 = open_log(path, tmap)
    warm = time.perf_counter() - t0
    assert len(lg2) == len(lg)
    out.update(open_log_cold_s=cold, open_log_cached_s=warm, flightlog_rows=len(lg))

    r = out
    say(f"raw mcap iteration (no decoding)   {r['raw_mcap_msgs_per_s'] / 1e6:8.2f} M msg/s")
    say(f"mcap_ros2 decoding ({a.subset:,})      {r['mcap_ros2_msgs_per_s'] / 1e6:8.3f} M msg/s")
    say(f"rosbags deserialize_cdr ({a.subset:,}) {r['rosbags_msgs_per_s'] / 1e6:8.3f} M msg/s")
    say(
        f"quadlog read_raw (all, to numpy)   {r['read_raw_msgs_per_s'] / 1e6:8.2f} M msg/s "
        f"({r['read_raw_msgs_per_s'] / r['rosbags_msgs_per_s']:.0f}x rosbags, "
        f"{r['read_raw_msgs_per_s'] / r['mcap_ros2_msgs_per_s']:.0f}x mcap_ros2, "
        f"{r['read_raw_msgs_per_s'] / r['raw_mcap_msgs_per_s']:.2f}x raw iteration)"
    )
    ratio_mem = r["peak_traced_bytes"] / r["final_array_bytes"]
    say(
        f"peak traced memory {r['peak_traced_bytes'] / 1e6:.0f} MB = {ratio_mem:.2f}x the final arrays "
        f"({r['final_array_bytes'] / 1e6:.0f} MB)"
    )
    say(
        f"(first read in a process, 10k messages, imports and decoder set-up: "
        f"{out['first_read_in_process_s'] * 1e3:.0f} ms; not in the rate above)"
    )
    say(f"open_log cold {cold:.2f} s, from cache {warm * 1e3:.1f} ms ({cold / warm:.0f}x)")
    checks = {
        ">= 1 M msg/s": r["read_raw_msgs_per_s"] >= 1e6,
        ">= 10x rosbags": r["read_raw_msgs_per_s"] >= 10 * r["rosbags_msgs_per_s"],
        "peak <= 3x arrays": ratio_mem <= 3.0,
        "cache >= 50x": cold / warm >= 50,
    }
    for k, ok in checks.items():
        say(f"[{'PASS' if ok else 'FAIL'}] {k}")
    out["checks"] = checks
    if a.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
