"""Scaling on Dask: a 100-run study with 1 and with 2 local worker processes on this 2-core
machine, against plain multiprocessing on the same runs, and the scheduler's overhead per task.

The workers are those ``quadlog run --workers N`` starts (``quadlog.pipeline.executor.dask_client``, with its
``LOCAL_CLUSTER_CONFIG``). The study is ``quadlog run`` on a pipeline of 100 simulated flights (Test #1, five methods x 20
seeds, each 30 s flight written to Parquet). Times are those of the pipeline's tests stage
(``summary["seconds"]["tests"]``), on workers warmed up first (each loads the compiled kernels
once). The peer is :class:`concurrent.futures.ProcessPoolExecutor` with 1 and 2 processes
running the same function on the same runs, one run per call (its best balance: a process
takes the next run the moment it is free): what two processes get from this machine without
any scheduler. The host is shared, so the four set-ups stay up
together and take turns for ``--repeat`` rounds; best-to-best and median-of-rounds ratios are
printed. Before each timed part the file system is synced, so that the kernel's write-back of
the logs an earlier set-up wrote (some 90 MB a set-up, flushed 5-30 s later) does not fall
into the next one's time. The host is a virtual machine on a shared server: the time its
hypervisor takes from the 2 CPUs while they are busy (``steal`` in /proc/stat) is printed per
round and set-up, and the speed-up of the rounds in which it took under 5 %. Target (issue 7):
speed-up of at least 1.7x with 2 workers (PASS/FAIL on all rounds, best-to-best).

    python benchmarks/bench_scale.py [N_RUNS] [--repeat K]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path
from typing import Any


def _noop(i: int) -> int:
    return i


def _cpu_seconds() -> float:
    """This process's CPU time (user + system), run on each worker."""
    import resource

    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _stolen() -> float:
    """Seconds of CPU time the hypervisor has taken from this machine's CPUs so far (the
    ``steal`` column of /proc/stat, all CPUs); nan where there is none."""
    try:
        with open("/proc/stat") as fh:
            fields = fh.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def _single_threaded() -> None:
    """One task per core in the pool's processes, as Dask's OMP_NUM_THREADS=1 (which Arrow's
    thread pool honours) gives its workers: no library uses the other core too."""
    import pyarrow as pa

    pa.set_cpu_count(1)
    pa.set_io_thread_count(1)


def _pipeline(path: Path, n_runs: int) -> None:
    methods = ["baseline", "compensation", "do", "drag_utilization", "adaptive"]
    per = max(1, n_runs // len(methods))
    path.write_text(
        f'title = "scale"\n[[tests]]\nscenario = "test1"\nmethods = {methods!r}\n'
        f"seeds = {list(range(per))!r}\n".replace("'", '"')
    )


def _pool_run(job: tuple[str, str, int, None, str]) -> str | None:
    from quadlog.pipeline.stages.tests import fly_and_write

    return fly_and_write(*job)


def _pool_run_cpu(job: tuple[str, str, int, None, str]) -> tuple[str | None, float]:
    """The run's error (or None) and the CPU time the process spent on it."""
    t0 = time.process_time()
    err = _pool_run(job)
    return err, time.process_time() - t0


def main() -> int:
    import statistics
    from concurrent.futures import ProcessPoolExecutor

    from quadlog.pipeline import run_pipeline
    from quadlog.pipeline.executor import chunk_sizes, dask_client
    from quadlog.pipeline.stages.tests import fly_and_write

    ap = argparse.ArgumentParser()
    ap.add_argument("n_runs", nargs="?", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    n = args.n_runs // 5 * 5

    dask_t: dict[int, list[float]] = {1: [], 2: []}
    metrics_t: dict[int, list[float]] = {1: [], 2: []}
    whole_t: dict[int, list[float]] = {1: [], 2: []}
    pool_t: dict[int, list[float]] = {1: [], 2: []}
    cpu_t: dict[int, list[float]] = {1: [], 2: []}
    pool_cpu: dict[int, list[float]] = {1: [], 2: []}
    steal_t: dict[tuple[str, int], list[float]] = {
        (k, w): [] for k in ("dask", "pool") for w in (1, 2)
    }
    overhead = float("nan")
    with tempfile.TemporaryDirectory() as tmp:
        pl = Path(tmp) / "scale.toml"
        _pipeline(pl, n)
        jobs = [
            ("test1", m, s, None, f"{tmp}/pool/{m}_{s}.parquet")
            for m in ("baseline", "compensation", "do", "drag_utilization", "adaptive")
            for s in range(n // 5)
        ]
        # the set-ups take turns, round after round, so that the host's load changes hit them
        # alike; only the one measured is up (idle Dask processes still tick and would steal
        # CPU from the measured one)
        for r in range(args.repeat):
            for workers in (1, 2):
                warm = [
                    ("test1", "baseline", i, None, f"{tmp}/warm_{workers}_{i}.parquet")
                    for i in range(workers)
                ]
                with dask_client(workers) as client:  # as quadlog run --workers does
                    client.gather(client.map(_pool_run, warm, pure=False))
                    os.sync()  # the earlier set-ups' logs reach the disk before, not during
                    c0 = client.run(_cpu_seconds)
                    s0 = _stolen()
                    c1: dict[str, float] = {}

                    def tick(
                        stage: str, i: int, k: int, client: Any = client, c1: dict = c1
                    ) -> None:
                        if stage == "tests" and i == k - 1:  # the last flight is written
                            c1.update(client.run(_cpu_seconds))
                            c1["stolen"] = _stolen()

                    summary = run_pipeline(pl, Path(tmp) / f"w{workers}_r{r}", tick, client=client)
                    cpu_t[workers].append(sum(c1[w] - c0[w] for w in c0) / n)
                    steal_t[("dask", workers)].append(
                        (c1["stolen"] - s0) / (2 * summary["seconds"]["tests"])
                    )
                    sec = summary["seconds"]
                    dask_t[workers].append(sec["tests"])
                    metrics_t[workers].append(sec["metrics"])
                    whole_t[workers].append(sum(sec.values()))
                    if workers == 2 and r == args.repeat - 1:
                        k = 2000
                        t0 = time.perf_counter()
                        client.gather(client.map(_noop, range(k), pure=False))
                        overhead = (time.perf_counter() - t0) / k
                with ProcessPoolExecutor(workers, initializer=_single_threaded) as pool:
                    list(pool.map(_pool_run, warm))
                    os.sync()
                    s0 = _stolen()
                    t0 = time.perf_counter()
                    done = list(pool.map(_pool_run_cpu, jobs))
                    pool_t[workers].append(time.perf_counter() - t0)
                    steal_t[("pool", workers)].append((_stolen() - s0) / (2 * pool_t[workers][-1]))
                    errors = [e for e, _ in done if e]
                    pool_cpu[workers].append(sum(c for _, c in done) / n)
                if errors:
                    raise SystemExit(f"failed runs: {errors[:3]}")
        fly_and_write("test1", "baseline", 0, None, str(Path(tmp) / "ip_warm.parquet"))
        t0 = time.perf_counter()
        for i in range(10):
            fly_and_write("test1", "drag_utilization", i, None, str(Path(tmp) / f"ip_{i}.parquet"))
        per_run = (time.perf_counter() - t0) / 10

    def ratio(d: dict[int, list[float]]) -> tuple[float, float]:
        best = min(d[1]) / min(d[2])
        paired = statistics.median(a / b for a, b in zip(d[1], d[2], strict=True))
        return best, paired

    best, paired = ratio(dask_t)
    pbest, ppaired = ratio(pool_t)
    fmt = ", ".join
    print("Dask scaling, shared noisy 2-core machine")
    print(
        f"  study: {n} runs (Test #1, 5 methods x {n // 5} seeds, 30 s flights written to "
        f"Parquet), {args.repeat} rounds alternating the set-ups"
    )
    print(
        f"  quadlog run, 1 worker : best {min(dask_t[1]):5.2f} s  ({fmt(f'{x:.2f}' for x in dask_t[1])})"
    )
    print(
        f"  quadlog run, 2 workers: best {min(dask_t[2]):5.2f} s  ({fmt(f'{x:.2f}' for x in dask_t[2])})"
    )
    print(
        f"    speed-up {best:.2f}x best-to-best, {paired:.2f}x median of the rounds  "
        f"[{'PASS' if best >= 1.7 else 'FAIL'} >= 1.7x]"
    )
    mb, _ = ratio(metrics_t)
    wb, wp = ratio(whole_t)
    print(
        f"  per-run metrics stage ({n} logs read, RMSE rows): 1 worker {min(metrics_t[1]):.2f} s, "
        f"2 workers {min(metrics_t[2]):.2f} s, {mb:.2f}x best-to-best"
    )
    print(
        f"  whole study (every stage; figures and recording as tasks, the HTML in the "
        f"client, fresh workers importing matplotlib): "
        f"{min(whole_t[1]):.2f} s vs {min(whole_t[2]):.2f} s, {wb:.2f}x best-to-best, "
        f"{wp:.2f}x median"
    )
    print(
        f"  peer, plain ProcessPoolExecutor on the same runs: 1 process best "
        f"{min(pool_t[1]):.2f} s ({fmt(f'{x:.2f}' for x in pool_t[1])}), 2 processes "
        f"{min(pool_t[2]):.2f} s ({fmt(f'{x:.2f}' for x in pool_t[2])})"
    )
    print(
        f"    speed-up {pbest:.2f}x best-to-best, {ppaired:.2f}x median; Dask reaches "
        f"{best / pbest:.0%} of it (2 workers: Dask {min(dask_t[2]) / min(pool_t[2]):.2f}x "
        "the pool's time)"
    )
    c1, c2 = statistics.median(cpu_t[1]), statistics.median(cpu_t[2])
    p1, p2 = statistics.median(pool_cpu[1]), statistics.median(pool_cpu[2])
    print(
        f"  CPU time per run in the tests stage (median of rounds): Dask workers (all their "
        f"threads) {c1 * 1e3:.1f} ms with 1, {c2 * 1e3:.1f} ms with 2 "
        f"({100 * (c2 / c1 - 1):+.0f} %); pool processes {p1 * 1e3:.1f} ms with 1, "
        f"{p2 * 1e3:.1f} ms with 2 ({100 * (p2 / p1 - 1):+.0f} %): what two busy cores cost each "
        "other's runs"
    )
    print(
        "  CPU time the hypervisor took from this machine's 2 CPUs while the runs ran (steal, "
        "/proc/stat), share of 2 x the wall time per round: "
        + "; ".join(
            f"{k} {w}: {fmt(f'{100 * x:.0f} %' for x in steal_t[(k, w)])}"
            for k in ("dask", "pool")
            for w in (1, 2)
        )
    )
    calm = [
        r
        for r in range(len(dask_t[1]))
        if steal_t[("dask", 1)][r] < 0.05 and steal_t[("dask", 2)][r] < 0.05
    ]
    if calm:
        print(
            f"  rounds in which the hypervisor took under 5 % from both Dask set-ups: "
            f"{len(calm)} of {len(dask_t[1])}, speed-up "
            + fmt(f"{dask_t[1][r] / dask_t[2][r]:.2f}x" for r in calm)
        )
    else:
        print(f"  no round of {len(dask_t[1])} had under 5 % taken by the hypervisor")
    ceiling = 2 * c1 / c2
    print(
        f"  ceiling that rise sets for 2 Dask workers (2 / CPU-time ratio): {ceiling:.2f}x; "
        f"reached {best / ceiling:.0%} best-to-best (1.7x needs a rise of 18 % at most)"
    )
    print(
        f"  in process, one run: {per_run * 1e3:.1f} ms (1 worker: {min(dask_t[1]) / n * 1e3:.1f} ms a run)"
    )
    print(
        f"  {n} runs in {len(chunk_sizes(n, 2))} Dask tasks with 2 workers "
        f"({', '.join(map(str, chunk_sizes(n, 2)))} runs); scheduler "
        f"overhead per (no-op) task: {overhead * 1e3:.2f} ms"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
