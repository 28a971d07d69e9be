"""The first run after an install: ``quadlog demo`` in a new process with an empty numba cache
(what a fresh install sees), with the per-stage split, then warm (compiled, new output), then
rerun (nothing changed), all in one run of this script.

Each figure is given as wall time and as the CPU time of the demo process: on a shared
machine the wall time drifts with the other load, the CPU time much less. The cold-minus-warm
difference is the compile cost.

Target (issue 16): cold at most 30 s on this 2-core machine.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGET_COLD_S = 30.0


def _demo(out: Path, env: dict[str, str]) -> tuple[float, float, dict[str, object]]:
    """``(wall s, CPU s, the demo's JSON summary)`` of one ``quadlog demo``."""
    t0 = time.perf_counter()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    res = subprocess.run(
        [sys.executable, "-m", "quadlog", "demo", "-o", str(out), "--json"],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    if res.returncode != 0:
        print(res.stderr[-3000:], file=sys.stderr)
        raise SystemExit(f"quadlog demo failed with exit {res.returncode}")
    return wall, cpu, json.loads(res.stdout)


def _stages(summary: dict[str, object]) -> None:
    for k, v in summary["seconds"].items():  # type: ignore[attr-defined]
        print(f"      {k:9s} {v:6.1f} s")


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        env = {
            **os.environ,
            "NUMBA_CACHE_DIR": str(Path(tmp) / "numba"),
            "QUADLOG_CACHE_DIR": str(Path(tmp) / "cache"),
        }
        cold, cold_cpu, s1 = _demo(Path(tmp) / "cold", env)
        warm, warm_cpu, s2 = _demo(Path(tmp) / "warm", env)
        rerun, rerun_cpu, s3 = _demo(Path(tmp) / "warm", env)
    load = os.getloadavg()[0]
    print(f"quadlog demo (paper study), {os.cpu_count()} cores, load average now {load:.1f}")
    verdict = "PASS" if cold <= TARGET_COLD_S else "FAIL"
    print(
        f"  cold (empty numba cache, new output): {cold:6.1f} s wall, {cold_cpu:6.1f} s CPU  "
        f"[{verdict} <= {TARGET_COLD_S:g} s wall]"
    )
    _stages(s1)
    print(f"  warm (compiled, new output):          {warm:6.1f} s wall, {warm_cpu:6.1f} s CPU")
    _stages(s2)
    print(
        f"  rerun (nothing changed):              {rerun:6.1f} s wall, {rerun_cpu:6.1f} s CPU  "
        f"skipped {s3['skipped']}"
    )
    print(
        f"  compile (cold - warm):                {cold - warm:6.1f} s wall, "
        f"{cold_cpu - warm_cpu:6.1f} s CPU"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
