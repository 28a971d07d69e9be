"""The main job's wall time: ``quadlog demo`` in a new process with an empty numba cache (what
a fresh clone sees after the install), with the per-stage split, then once more warm.

Target (issue 6): under 60 s on this 2-core machine. The host is shared and noisy.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _demo(out: Path, env: dict[str, str]) -> tuple[float, dict[str, object]]:
    exe = Path(sys.executable).with_name("quadlog")
    t0 = time.perf_counter()
    res = subprocess.run(
        [str(exe), "demo", "-o", str(out), "--json"],
        capture_output=True,
        text=True,
        env=env,
        check=False,
    )
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        print(res.stderr[-3000:], file=sys.stderr)
        raise SystemExit(f"quadlog demo failed with exit {res.returncode}")
    return wall, json.loads(res.stdout)


def main() -> int:
    with tempfile.TemporaryDirectory() as tmp:
        env = {
            **os.environ,
            "NUMBA_CACHE_DIR": str(Path(tmp) / "numba"),
            "QUADLOG_CACHE_DIR": str(Path(tmp) / "cache"),
        }
        cold, s1 = _demo(Path(tmp) / "cold", env)
        warm, s2 = _demo(Path(tmp) / "warm", env)
        rerun, s3 = _demo(Path(tmp) / "warm", env)
    print("quadlog demo (paper study), shared noisy machine")
    print(
        f"  cold (empty numba cache, new output): {cold:6.1f} s  "
        f"[{'PASS' if cold < 60 else 'FAIL'} < 60 s]"
    )
    for k, v in s1["seconds"].items():  # type: ignore[union-attr]
        print(f"      {k:9s} {v:6.1f} s")
    print(f"  warm (compiled, new output):          {warm:6.1f} s")
    for k, v in s2["seconds"].items():  # type: ignore[union-attr]
        print(f"      {k:9s} {v:6.1f} s")
    print(f"  rerun (nothing changed):               {rerun:6.1f} s  skipped {s3['skipped']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
