"""Ingest speed: quadlog's reader beside raw mcap iteration, mcap_ros2 and rosbags, in one run.

A ROS 2 MCAP of Odometry + Imu (``--messages``, default 1,000,000, half each, zstd chunks) is
generated once into a temporary directory; with ``--hour``, instead, a one-hour flight of
quadlog's simulator (``excitation`` scenario, 3.6 M messages on 10 topics, JointState rotor
speeds, MultiDOFJointTrajectory setpoints and the Parquet attachment) written by quadlog's
MCAP writer, cached in ``$TMPDIR/quadlog-bench-hour/`` between runs. Then, on the same file:

1. raw ``mcap`` iteration without decoding (the floor: reading and decompressing chunks),
2. ``mcap_ros2`` decoding (``iter_decoded_messages``) on a subset, normalised,
3. ``rosbags`` deserialisation (``typestore.deserialize_cdr``) on a subset, normalised,
4. quadlog ``read_raw`` (every field of the topics the map reads, into numpy arrays),
5. quadlog ``open_log`` end to end, cold and without the cache (decode only the fields the
   roles read, align into a FlightLog); then once storing into the cache, and reopened from it,

each as messages/s and as a ratio to rosbags and to raw iteration, with the peak traced memory
of ``read_raw`` and ``open_log`` beside the size of the arrays they return. ``--identify`` also
runs ``quadlog identify --json`` on the file in a child process (cold cache) and reports its
peak resident memory.

Targets (issue 3): >= 1 M messages/s and >= 10x rosbags for open_log end to end; peak memory
<= 3x the final arrays; cache reopen >= 50x faster than the first read; the one-hour file opens
cold in under 5 s and ``identify`` on it peaks below 1 GB. The machine is shared and noisy:
compare the ratios printed, which are measured in the same run.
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

# the generated messages hold probe values, not a flight: the physics check of the frames
# (open_log refuses a log whose gravity or velocity contradict its declared frames) is off
_NOT_PHYSICAL = {"frame_check": False}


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


def generate_hour(directory: Path) -> Path:
    """The one-hour simulated flight (quadlog's simulator and MCAP writer), made once."""
    path = directory / "excitation_3600s.mcap"
    if not path.exists():
        from quadlog.io import write_log
        from quadlog.sim import load_scenario, simulate

        directory.mkdir(parents=True, exist_ok=True)
        sc = load_scenario("excitation")
        run = simulate(sc, sc.proposed, seed=0, duration=3600.0)
        part = path.with_suffix(".part.mcap")
        write_log(run.log, part)
        part.replace(path)
    return path


def _rate(n: int, s: float) -> float:
    return n / s if s > 0 else float("inf")


def _traced(fn: Any) -> tuple[Any, int]:
    """``fn()`` and its peak traced memory (a separate pass: tracing slows allocation)."""
    tracemalloc.start()
    try:
        out = fn()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return out, peak


def _identify_peak(path: Path, cache: Path) -> tuple[float, int, int]:
    """Wall time, peak RSS (bytes) and exit code of ``quadlog identify --json`` (cold cache),
    the peak of that child alone (``wait4``: RUSAGE_CHILDREN would also count the simulator
    that wrote the one-hour file)."""
    import subprocess

    env = dict(os.environ, QUADLOG_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    child = subprocess.Popen(
        [sys.executable, "-m", "quadlog.cli", "identify", str(path), "--json"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    dt = time.perf_counter() - t0
    return dt, usage.ru_maxrss * 1024, child.returncode


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=1_000_000)
    ap.add_argument("--subset", type=int, default=50_000, help="messages for the slow peers")
    ap.add_argument("--hour", action="store_true", help="the one-hour simulated flight instead")
    ap.add_argument("--identify", action="store_true", help="also identify's peak memory")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    say = (lambda s: print(s, file=sys.stderr)) if a.json else print
    say("quadlog ingest benchmark (shared, noisy machine: compare the ratios)")
    tmp = Path(tempfile.mkdtemp(prefix="quadlog-bench-"))
    os.environ["QUADLOG_CACHE_DIR"] = str(tmp / "cache")
    t0 = time.perf_counter()
    from quadlog.io.profiles import TopicMap, detect_profile
    from quadlog.io.registry import scan_raw

    if a.hour:
        path = generate_hour(Path(tempfile.gettempdir()) / "quadlog-bench-hour")
        tmap = detect_profile(scan_raw(path))
        what = "one-hour simulated flight"
    else:
        path = tmp / "odom_imu.mcap"
        generate(path, a.messages)
        tmap = TopicMap(
            {"pose": "/odom", "velocity": "/odom", "imu": "/imu"}, "enu", "flu", align=_NOT_PHYSICAL
        )
        what = "Odometry + Imu"
    scanned = scan_raw(path)
    n_file = scanned.message_count()
    topics = sorted(set(tmap.topics.values()))
    n_topics = sum(t.count for t in scanned.topics if t.topic in topics)
    say(
        f"{what}: {n_file:,} messages ({path.stat().st_size / 1e6:.0f} MB), {n_topics:,} on the "
        f"{len(topics)} topics the map reads; ready in {time.perf_counter() - t0:.1f} s"
    )
    out: dict[str, Any] = {
        "file": str(path),
        "messages": n_file,
        "map_messages": n_topics,
        "file_bytes": path.stat().st_size,
    }

    from mcap.reader import make_reader

    t0 = time.perf_counter()
    with path.open("rb") as fh:
        n_raw = sum(1 for _ in make_reader(fh).iter_messages())
    out["raw_mcap_msgs_per_s"] = _rate(n_raw, time.perf_counter() - t0)

    from mcap_ros2.decoder import DecoderFactory

    t0 = time.perf_counter()
    with path.open("rb") as fh:
        it = make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
            topics=topics
        )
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
        for sch, _ch, m in make_reader(fh).iter_messages(topics=topics):
            msgs.append((sch.name if sch is not None else "", m.data))
            if len(msgs) >= a.subset:
                break
    types = {name: name if "/msg/" in name else name.replace("/", "/msg/") for name, _ in msgs}
    t0 = time.perf_counter()
    for name, data in msgs:
        ts.deserialize_cdr(data, types[name])
    out["rosbags_msgs_per_s"] = _rate(len(msgs), time.perf_counter() - t0)
    del msgs

    from quadlog.io.ingest import open_log
    from quadlog.io.registry import read_raw

    # warm-up on a small file: imports and the compiled decoder, once per process
    small = tmp / "small.mcap"
    generate(small, 10_000)
    t0 = time.perf_counter()
    read_raw(small, ["/odom", "/imu"])
    open_log(
        small,
        TopicMap({"pose": "/odom", "imu": "/imu"}, "enu", "flu", align=_NOT_PHYSICAL),
        cache=False,
    )
    out["first_read_in_process_s"] = time.perf_counter() - t0

    def arrays_of_raw(raw: Any) -> int:
        return sum(
            a_.nbytes
            for s in raw.series.values()
            for a_ in [s.stamp_ns, s.log_time_ns, *s.fields.values()]
        )

    t0 = time.perf_counter()
    raw = read_raw(path, topics)
    dt = time.perf_counter() - t0
    n_dec = sum(len(s) for s in raw.series.values())
    raw_arrays = arrays_of_raw(raw)
    del raw
    raw, raw_peak = _traced(lambda: read_raw(path, topics))
    del raw
    out.update(
        read_raw_msgs_per_s=_rate(n_dec, dt),
        read_raw_messages=n_dec,
        read_raw_peak_bytes=raw_peak,
        read_raw_array_bytes=raw_arrays,
    )

    # best of three (a shared machine: the least disturbed run), with the CPU time of all
    # threads beside the wall time
    cold, cold_cpu = float("inf"), float("inf")
    for _ in range(3):
        t0, c0 = time.perf_counter(), time.process_time()
        lg = open_log(path, tmap, cache=False)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if wall < cold:
            cold, cold_cpu = wall, cpu
        log_arrays = sum(lg[c].nbytes for c in lg.columns)
        del lg
    lg, log_peak = _traced(lambda: open_log(path, tmap, cache=False))
    del lg
    # the cache: a first open that also stores the result, then the reopen
    t0 = time.perf_counter()
    lg = open_log(path, tmap)
    storing = time.perf_counter() - t0
    t0 = time.perf_counter()
    lg2 = open_log(path, tmap)
    warm = time.perf_counter() - t0
    assert len(lg2) == len(lg) and lg2.meta.extra.get("cache") == "hit"
    del lg, lg2
    out.update(
        open_log_cold_s=cold,
        open_log_cold_cpu_s=cold_cpu,
        open_log_storing_s=storing,
        open_log_cached_s=warm,
        open_log_msgs_per_s=_rate(n_topics, cold),
        open_log_peak_bytes=log_peak,
        flightlog_array_bytes=log_arrays,
    )
    if a.identify:
        dt_id, rss, code = _identify_peak(path, tmp / "identify-cache")
        out.update(identify_s=dt_id, identify_peak_rss_bytes=rss, identify_exit=code)

    r = out
    rb, floor = r["rosbags_msgs_per_s"], r["raw_mcap_msgs_per_s"]

    def line(label: str, rate: float) -> None:
        say(
            f"{label:36s} {rate / 1e6:8.3f} M msg/s  {rate / rb:7.1f}x rosbags  {rate / floor:5.2f}x raw"
        )

    line("raw mcap iteration (no decoding)", floor)
    line(f"mcap_ros2 decoding ({a.subset:,})", r["mcap_ros2_msgs_per_s"])
    line(f"rosbags deserialize_cdr ({a.subset:,})", rb)
    line("quadlog read_raw (all fields)", r["read_raw_msgs_per_s"])
    line("quadlog open_log cold, end to end", r["open_log_msgs_per_s"])
    mem_raw = r["read_raw_peak_bytes"] / r["read_raw_array_bytes"]
    mem_log = r["open_log_peak_bytes"] / r["flightlog_array_bytes"]
    say(
        f"read_raw peak traced memory {r['read_raw_peak_bytes'] / 1e6:.0f} MB = {mem_raw:.2f}x "
        f"its arrays ({r['read_raw_array_bytes'] / 1e6:.0f} MB)"
    )
    say(
        f"open_log peak traced memory {r['open_log_peak_bytes'] / 1e6:.0f} MB = {mem_log:.2f}x "
        f"the FlightLog ({r['flightlog_array_bytes'] / 1e6:.0f} MB)"
    )
    say(
        f"open_log cold (no cache, best of 3) {cold:.2f} s wall, {cold_cpu:.2f} s CPU (all "
        f"threads); storing in the cache {storing:.2f} s, reopened "
        f"from it in {warm * 1e3:.1f} ms ({cold / warm:.0f}x); "
        f"first read in a process (imports, compiled decoder): "
        f"{out['first_read_in_process_s']:.2f} s, not in the rates"
    )
    checks = {
        "open_log >= 1 M msg/s": r["open_log_msgs_per_s"] >= 1e6,
        "open_log >= 10x rosbags": r["open_log_msgs_per_s"] >= 10 * rb,
        "open_log peak <= 3x FlightLog": mem_log <= 3.0,
        "cache >= 50x": cold / warm >= 50,
    }
    if a.hour:
        checks["one-hour file cold < 5 s"] = cold < 5.0
    if a.identify:
        say(
            f"quadlog identify --json (child process, cold): {r['identify_s']:.1f} s, peak RSS "
            f"{r['identify_peak_rss_bytes'] / 1e9:.2f} GB (exit {r['identify_exit']})"
        )
        checks["identify peak < 1 GB"] = r["identify_peak_rss_bytes"] < 1e9
    for k, ok in checks.items():
        say(f"[{'PASS' if ok else 'FAIL'}] {k}")
    out["checks"] = checks
    if a.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
