"""Report speed and memory: ``quadlog report`` on a one-hour log, this tree beside a base one.

The log is the one-hour simulated flight of ``bench_ingest.py --hour`` (quadlog's simulator,
``excitation`` scenario, 360,000 samples at 100 Hz on 10 topics = 3.6 M messages, 300 MB MCAP
with its Parquet attachment), made once and kept in ``$TMPDIR/quadlog-bench-hour/``. The base
is a revision of this repository (default ``68375e4``, the main branch before the report work)
exported with ``git archive`` into a temporary folder and run through ``PYTHONPATH``, so both
sides run with the same interpreter, packages and machine, in the same run.

Each side runs ``python -m quadlog report LOG -o OUT`` in a child process: once untimed (numba's
on-disk cache and the page cache warm for both), then ``--rounds`` times, taking turns. Per
round it prints the load average, the wall time, the CPU time (user + system) and the child's
peak resident memory (``wait4``'s ``ru_maxrss`` and ``ru_utime``/``ru_stime``: the child
alone); then the medians, the largest peak and the ratios.
``--ulog FILE`` adds the same for a ULog (its aligned log cached after the warm-up run, as for
any second report of a log); with ``--ulog-minutes 10`` the ULog is first made ten minutes long
by repeating its data with shifted timestamps (the shared ULogs last 44-93 s; PX4 Flight Review
serves a ten-minute log's report in seconds). The report's text outside its figures is compared between the
sides too: the numbers must not move.

Targets (issue 26): the one-hour log to ``report.html`` in under 3 s and under 500 MB peak.
The machine is shared (2 cores, other jobs): compare the ratios, measured in the same rounds.

Usage: python benchmarks/bench_report.py [--rounds 3] [--base-rev 68375e4] [--json]
       [--ulog ../shared/data/ulog/fsyrh_octo_log61.ulg --ulog-minutes 10]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))


def export_tree(rev: str, into: Path) -> Path:
    """The files of ``rev`` (``git archive``) in ``into``; the folder to put on PYTHONPATH."""
    into.mkdir(parents=True, exist_ok=True)
    archive = into / "tree.tar"
    with archive.open("wb") as fh:
        subprocess.run(["git", "-C", str(REPO), "archive", rev], stdout=fh, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(into, filter="data")
    archive.unlink()
    return into


def tiled_ulog(src: Path, minutes: float, directory: Path) -> Path:
    """A real ULog made ``minutes`` long by repeating its data (pyulog, every ``timestamp``
    and ``timestamp_sample`` field shifted by the copies before it); made once."""
    import numpy as np
    from pyulog import ULog

    u = ULog(str(src))
    span = u.last_timestamp - u.start_timestamp + 1_000_000
    k = max(1, round(minutes * 60e6 / span))
    path = directory / f"{src.stem}_x{k}.ulg"
    if path.exists():
        return path
    for d in u.data_list:
        d.data = {
            name: np.concatenate(
                [
                    arr + np.asarray(i * span, dtype=arr.dtype)
                    if name in ("timestamp", "timestamp_sample")
                    else arr
                    for i in range(k)
                ]
            )
            for name, arr in d.data.items()
        }
    u._last_timestamp = u.last_timestamp + (k - 1) * span  # pyulog's own field: the new end
    directory.mkdir(parents=True, exist_ok=True)
    part = path.with_suffix(".part")
    u.write_ulog(str(part))
    part.replace(path)
    return path


def run_report(tree: Path, log: Path, out: Path, cache: Path) -> tuple[float, float, float, int]:
    """Wall time (s), CPU time (s, user + system: less shaken by other jobs than the wall
    time), peak RSS (MB) and exit code of ``quadlog report`` in a child."""
    env = dict(os.environ, PYTHONPATH=str(tree), QUADLOG_CACHE_DIR=str(cache))
    t0 = time.perf_counter()
    child = subprocess.Popen(
        [sys.executable, "-m", "quadlog", "report", str(log), "-o", str(out)],
        env=env,
        cwd=str(tree),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    _, status, usage = os.wait4(child.pid, 0)
    dt = time.perf_counter() - t0
    assert child.stderr is not None
    err = child.stderr.read().decode(errors="replace")
    child.stderr.close()
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        print(f"report failed ({tree}): {err.strip()[-400:]}", file=sys.stderr)
    return dt, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024, code


def report_text(html: str) -> str:
    """The report without figures, decimation sentences and time of generation."""
    html = re.sub(r"<svg.*?</svg>", "", html, flags=re.S)
    html = re.sub(r" ?Decimated for drawing: [^<]*?Every number uses all samples\.", "", html)
    return re.sub(r"generated \d{4}-\d\d-\d\d \d\d:\d\d UTC", "", html)


def compare(name: str, log: Path, trees: dict[str, Path], rounds: int, tmp: Path) -> dict:
    """Warm-up, then ``rounds`` alternating runs of each tree on ``log``."""
    say = print if not ARGS.json else (lambda s: print(s, file=sys.stderr))
    cache = {k: tmp / f"cache-{name}-{k}" for k in trees}
    out = {k: tmp / f"{name}-{k}.html" for k in trees}
    for k, tree in trees.items():
        cache[k].mkdir(mode=0o700, exist_ok=True)
        run_report(tree, log, out[k], cache[k])  # untimed: compile cache, page cache
    rows: dict[str, list[tuple[float, float, float]]] = {k: [] for k in trees}
    say(f"\n{name}: {log} ({log.stat().st_size / 1e6:.0f} MB)")
    say(
        f"{'round':>5}  {'load':>5}  " + "  ".join(f"{k + ' (wall, CPU, peak)':>28}" for k in trees)
    )
    for r in range(rounds):
        load = os.getloadavg()[0]
        cells = []
        for k, tree in trees.items() if r % 2 == 0 else reversed(trees.items()):
            dt, cpu, mb, code = run_report(tree, log, out[k], cache[k])
            if code != 0:
                raise SystemExit(1)
            rows[k].append((dt, cpu, mb))
        for k in trees:
            dt, cpu, mb = rows[k][-1]
            cells.append(f"{dt:6.2f} s {cpu:6.2f} s {mb:5.0f} MB")
        say(f"{r + 1:>5}  {load:5.2f}  " + "  ".join(f"{c:>28}" for c in cells))
    res: dict[str, object] = {"log": str(log), "load_end": os.getloadavg()[0]}
    for k in trees:
        res[k] = {
            "median_s": statistics.median(dt for dt, _, _ in rows[k]),
            "best_s": min(dt for dt, _, _ in rows[k]),
            "median_cpu_s": statistics.median(cpu for _, cpu, _ in rows[k]),
            "peak_mb": max(mb for _, _, mb in rows[k]),
        }
    base, new = res["before"], res["after"]
    assert isinstance(base, dict) and isinstance(new, dict)
    same = report_text(out["before"].read_text()) == report_text(out["after"].read_text())
    res["same_numbers"] = same
    say(
        f"median {base['median_s']:.2f} s -> {new['median_s']:.2f} s "
        f"({base['median_s'] / new['median_s']:.2f}x faster; best {base['best_s']:.2f} -> "
        f"{new['best_s']:.2f} s); CPU {base['median_cpu_s']:.2f} s -> {new['median_cpu_s']:.2f} s; "
        f"peak {base['peak_mb']:.0f} MB -> {new['peak_mb']:.0f} MB; "
        f"report text outside the figures {'identical' if same else 'DIFFERS'}"
    )
    return res


def main(argv: list[str] | None = None) -> int:
    global ARGS
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--base-rev", default="68375e4", help="the revision to compare with")
    ap.add_argument("--ulog", type=Path, help="also the report of this ULog")
    ap.add_argument(
        "--ulog-minutes",
        type=float,
        default=0.0,
        help="made this long by repeating its data (the shared ULogs last 44-93 s)",
    )
    ap.add_argument("--json", action="store_true")
    ARGS = ap.parse_args(argv)
    say = print if not ARGS.json else (lambda s: print(s, file=sys.stderr))
    from bench_ingest import generate_hour

    hour = generate_hour(Path(tempfile.gettempdir()) / "quadlog-bench-hour")
    tmp = Path(tempfile.mkdtemp(prefix="quadlog-bench-report-"))
    trees = {"before": export_tree(ARGS.base_rev, tmp / "base"), "after": REPO}
    say(
        f"quadlog report benchmark: before = {ARGS.base_rev}, after = this tree; "
        f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f} (shared machine: compare ratios)"
    )
    results = {"hour": compare("one-hour MCAP", hour, trees, ARGS.rounds, tmp)}
    if ARGS.ulog is not None:
        ulog = ARGS.ulog
        if ARGS.ulog_minutes > 0:
            ulog = tiled_ulog(
                ulog, ARGS.ulog_minutes, Path(tempfile.gettempdir()) / "quadlog-bench-ulog"
            )
        results["ulog"] = compare("ULog", ulog, trees, ARGS.rounds, tmp)
    h = results["hour"]["after"]
    assert isinstance(h, dict)
    checks = {
        "one-hour report < 3 s (median)": h["median_s"] < 3.0,
        "one-hour report peak < 500 MB": h["peak_mb"] < 500.0,
        "same numbers as before": all(bool(r["same_numbers"]) for r in results.values()),
    }
    for what, ok in checks.items():
        say(f"[{'PASS' if ok else 'FAIL'}] {what}")
    if ARGS.json:
        print(json.dumps({"results": results, "checks": checks}, indent=2))
    return 0


ARGS = argparse.Namespace()

if __name__ == "__main__":
    raise SystemExit(main())
