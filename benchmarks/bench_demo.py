"""The first run after an install: ``quadlog demo`` in a new process with an empty numba cache
(``NUMBA_CACHE_DIR`` and ``QUADLOG_CACHE_DIR`` new: what a fresh install sees), with the
per-stage split, then warm (compiled, new output), then rerun (nothing changed), BEFORE
(``--before``, default the main branch at 68375e4) and AFTER (this tree), in one run of this
script, with the load average.

Each figure is given as wall time and as the CPU time of the demo process: on a shared
machine the wall time drifts with the other load, the CPU time much less. The cold-minus-warm
difference is the compile cost. The study's tables (``tables/rmse.json``, ``rmse.csv``,
``identify.json``, ``test5.json``) of BEFORE and AFTER are compared byte for byte, with the
output folder's name (in the logs' paths) written the same.

Target (issue 26): cold at most 15 s on the quiet 2-core machine, at most 25 s at load 2.

    .venv/bin/python benchmarks/bench_demo.py                 # BEFORE and AFTER, ~3 min quiet
    .venv/bin/python benchmarks/bench_demo.py --before none   # AFTER only
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from revisions import BEFORE_REV, Tree, load, run, trees

TARGET_QUIET_S = 15.0
TARGET_LOAD2_S = 25.0
TABLES = ("tables/rmse.json", "tables/rmse.csv", "tables/identify.json", "tables/test5.json")


def _demo(tree: Tree, out: Path, scratch: Path) -> tuple[float, float, dict[str, object]]:
    """``(wall s, CPU s, the demo's JSON summary)`` of one ``quadlog demo``."""
    env = tree.env(QUADLOG_CACHE_DIR=str(scratch / f"cache-{tree.numba_cache.name}"))
    res = run(tree, ["-m", "quadlog", "demo", "-o", str(out), "--json"], env)
    if res.returncode != 0:
        print(res.stderr[-3000:], file=sys.stderr)
        raise SystemExit(f"{tree.label}: quadlog demo failed with exit {res.returncode}")
    summary: dict[str, object] = json.loads(res.stdout)
    return res.wall, res.cpu, summary


def _stages(summary: dict[str, object]) -> str:
    seconds = summary["seconds"]
    assert isinstance(seconds, dict)
    return ", ".join(f"{k} {v:.1f}" for k, v in seconds.items() if v >= 0.05)


def _verdict(cold: float, load1: float) -> str:
    if load1 <= 1.0:
        ok, limit = cold <= TARGET_QUIET_S, f"<= {TARGET_QUIET_S:g} s quiet"
    elif load1 <= 2.5:
        ok, limit = cold <= TARGET_LOAD2_S, f"<= {TARGET_LOAD2_S:g} s at load 2"
    else:
        return f"[no verdict: load {load1:.1f}, the targets are for load <= 2]"
    return f"[{'PASS' if ok else 'FAIL'} {limit}]"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default=BEFORE_REV, help="revision or source tree; 'none': skip")
    a = ap.parse_args(argv)
    print(f"quadlog demo (paper study), {load()}", flush=True)
    with tempfile.TemporaryDirectory(prefix="quadlog-bench-demo-") as tmp:
        scratch = Path(tmp)
        before, after = trees(a.before if a.before != "none" else BEFORE_REV, scratch)
        chosen = [after] if a.before == "none" else [after, before]
        colds: dict[str, float] = {}
        for tree in chosen:
            load1 = os.getloadavg()[0]
            out = scratch / f"out-{tree.numba_cache.name}"
            cold, cold_cpu, s1 = _demo(tree, out / "cold", scratch)
            warm, warm_cpu, s2 = _demo(tree, out / "warm", scratch)
            rerun, rerun_cpu, s3 = _demo(tree, out / "warm", scratch)
            colds[tree.label] = cold
            print(f"  {tree.label}, load average {load1:.1f} when it started")
            print(
                f"    cold (empty numba cache, new output): {cold:6.1f} s wall, "
                f"{cold_cpu:6.1f} s CPU  {_verdict(cold, load1)}"
            )
            print(f"      {_stages(s1)}")
            print(
                f"    warm (compiled, new output):          {warm:6.1f} s wall, {warm_cpu:6.1f} s CPU"
            )
            print(f"      {_stages(s2)}")
            print(
                f"    rerun (nothing changed):              {rerun:6.1f} s wall, "
                f"{rerun_cpu:6.1f} s CPU  skipped {s3['skipped']}"
            )
            print(
                f"    compile (cold - warm):                {cold - warm:6.1f} s wall, "
                f"{cold_cpu - warm_cpu:6.1f} s CPU",
                flush=True,
            )
        if len(chosen) == 2:
            oa, ob = (scratch / f"out-{t.numba_cache.name}" / "cold" for t in (after, before))
            same = [
                t
                for t in TABLES
                if (oa / t).read_text().replace(str(oa), "OUT")
                == (ob / t).read_text().replace(str(ob), "OUT")
            ]
            print(
                f"  cold AFTER / BEFORE: {colds[after.label] / colds[before.label]:.2f}; "
                f"the study's tables byte-identical: {len(same)} of {len(TABLES)} ({', '.join(same)})"
            )
    print(f"  {load()} at the end")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
