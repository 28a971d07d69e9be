"""Scaling on Dask: a 100-run study (simulated flights, each written to Parquet) with 1 and with
2 local worker processes on this 2-core machine, and the scheduler's overhead per task.

Workers are warmed up first (they load the compiled kernels once), so the times compare the
study itself. Target (issue 7): speed-up of at least 1.7x with 2 workers.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path


def _noop(i: int) -> int:
    return i


def _busy(n: int) -> int:
    """Pure CPU work: what two processes can get from this machine's two cores."""
    s = 0
    for i in range(n):
        s += i
    return s


def _single_threaded() -> None:
    """One task per core: keep each worker's libraries from using the other core too."""
    import pyarrow as pa

    pa.set_cpu_count(1)
    pa.set_io_thread_count(1)


def main() -> int:
    from distributed import Client, LocalCluster

    from quadlog.pipeline import fly_and_write

    n_runs = int(sys.argv[1]) if len(sys.argv) > 1 else 100
    times = {}
    busy: dict[int, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            with (
                LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
                ) as cluster,
                Client(cluster) as client,
            ):
                client.run(_single_threaded)
                warm = client.map(
                    fly_and_write,
                    ["test1"] * workers,
                    ["baseline"] * workers,
                    list(range(workers)),
                    [None] * workers,
                    [f"{tmp}/warm_{workers}_{i}.parquet" for i in range(workers)],
                    pure=False,
                )
                client.gather(warm)
                t0 = time.perf_counter()
                futs = client.map(
                    fly_and_write,
                    ["test1"] * n_runs,
                    ["drag_utilization"] * n_runs,
                    list(range(n_runs)),
                    [None] * n_runs,
                    [f"{tmp}/w{workers}_{i}.parquet" for i in range(n_runs)],
                    pure=False,
                )
                errors = [e for e in client.gather(futs) if e is not None]
                times[workers] = time.perf_counter() - t0
                t0 = time.perf_counter()
                client.gather(client.map(_busy, [3_000_000] * 20, pure=False))
                busy[workers] = time.perf_counter() - t0
                if errors:
                    raise SystemExit(f"failed runs: {errors[:3]}")
                if workers == 2:
                    k = 2000
                    t0 = time.perf_counter()
                    client.gather(client.map(_noop, range(k), pure=False))
                    overhead = (time.perf_counter() - t0) / k
        inproc_t0 = time.perf_counter()
        for i in range(10):
            fly_and_write("test1", "drag_utilization", i, None, str(Path(tmp) / f"ip_{i}.parquet"))
        per_run = (time.perf_counter() - inproc_t0) / 10
    speedup = times[1] / times[2]
    print("Dask scaling, shared noisy 2-core machine")
    print(f"  {n_runs} runs (Test #1, drag-utilization, 30 s flights written to Parquet)")
    print(f"  1 worker : {times[1]:6.2f} s")
    print(
        f"  2 workers: {times[2]:6.2f} s   speed-up {speedup:.2f}x  "
        f"[{'PASS' if speedup >= 1.7 else 'FAIL'} >= 1.7x]"
    )
    machine = busy[1] / busy[2]
    print(
        f"  the machine itself: 20 pure-CPU tasks scale {machine:.2f}x from 1 to 2 processes; "
        f"the study reaches {speedup / machine:.0%} of that"
    )
    print(f"  in process, one run: {per_run * 1e3:.1f} ms")
    print(f"  scheduler overhead per (no-op) task with 2 workers: {overhead * 1e3:.2f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
