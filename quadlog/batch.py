"""Fleet-scale work on Dask: one row per log with errors as rows, drift per vehicle, and the
task mapping every pipeline stage uses.

``executor(workers, scheduler)`` gives a ``dask.distributed.Client``: an existing scheduler
(``tcp://HOST:PORT``), a local cluster of ``workers`` processes, or ``None`` to run in this
process. ``map_jobs`` runs independent jobs (flights, logs) in order, grouped into tasks that
shrink towards the end (guided self-scheduling: the workers finish together). Tasks are pure
functions of their inputs (a path and options, a scenario and a seed), so a task whose worker
dies is simply run again elsewhere by the scheduler, and results do not depend on where they
ran. A cluster that fails (every worker lost, the scheduler gone) ends the call with a
:class:`BatchError` that names the stage.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadlog.errors import InvalidValueError, QuadlogError

__all__ = [
    "BatchError",
    "JobError",
    "check_workers",
    "chunk_sizes",
    "close_executor",
    "dask_client",
    "drift_check",
    "executor",
    "find_logs",
    "identify_one",
    "map_jobs",
    "run_batch_identify",
    "write_fleet",
]


class BatchError(InvalidValueError):
    """Bad input to batch: names the value or file and the reason."""


class JobError(Exception):
    """A job of :func:`map_jobs` gave a failing result: its index, the job and why."""

    def __init__(self, index: int, job: tuple[Any, ...], reason: str) -> None:
        super().__init__(index, job, reason)
        self.index, self.job, self.reason = index, job, reason


def identify_one(
    path: str,
    options: dict[str, Any],
    mass: float | None,
    topic_map: str | None = None,
    replay_gains: str | None = None,
) -> dict[str, Any]:
    """One row: D with intervals, wind, fit quality and warnings, or the error of this log.

    With ``replay_gains`` (a bundled vehicle's name, or a gains TOML file) the flight is also
    replayed through the wind speed observer with the D just identified, and the WSO's mean
    wind over the last 5 s is added (``wso_wind_*``; None on an axis the flight cannot
    observe), with ``wso_unsettled_fraction``, the part of a constant wind the observer's
    start-up transient still hides from that mean, and the replay's warnings. A replay that
    fails leaves the identification and says why in ``replay_error``.
    """
    from quadlog.identify import IdentifyOptions, identify
    from quadlog.io.ingest import open_log
    from quadlog.io.profiles import load_map

    row: dict[str, Any] = {"log": path, "vehicle": None, "start_time_ns": None, "error": None}
    reader: list[str] = []
    try:
        tmap = load_map(topic_map) if topic_map is not None else None
        lg = open_log(path, tmap, mass, cache=False)
        reader = [str(w) for w in lg.meta.extra.get("reader_warnings") or []]
        row["vehicle"] = lg.meta.vehicle or Path(path).parent.name
        row["start_time_ns"] = int(lg.meta.start_time_ns)
        r = identify([lg], IdentifyOptions(**options))
        d = r.to_dict()
        for i in range(3):
            row[f"d{i + 1}"] = d["d"][i]
            ci = d["d_ci95"][i]
            row[f"d{i + 1}_lo"] = None if ci is None else ci[0]
            row[f"d{i + 1}_hi"] = None if ci is None else ci[1]
        w = d["wind"]
        for j, c in enumerate("xyz"):
            row[f"wind_{c}"] = None if w is None else w[j]
        row["r2_x"], row["r2_y"] = d["r2"][0], d["r2"][1]
        row["n_samples"] = d["n_samples"]
        row["warnings"] = " | ".join(d["warnings"])
    except Exception as err:
        row["error"] = _error_text(err)
        if reader:  # what the reader saw may be why (a truncated file: too few samples)
            row["warnings"] = " | ".join(reader)
        return row
    if replay_gains is not None:
        row.update(_replay_wso(lg, [row["d1"], row["d2"], row["d3"]], replay_gains, mass))
    return row


def _error_text(err: Exception) -> str:
    """A row's error: quadlog's own message for bad input, else marked as an internal error
    (a row, not a crash: the other logs finish)."""
    if isinstance(err, QuadlogError):
        return str(err)
    return f"internal error: {type(err).__name__}: {err}"


def _replay_wso(lg: Any, d: list[float | None], gains: str, mass: float | None) -> dict[str, Any]:
    from quadlog.replay import gains_from_spec, replay

    out: dict[str, Any] = {f"wso_wind_{c}": None for c in "xyz"}
    out["replay_error"] = None
    out["wso_unsettled_fraction"] = None
    out["replay_warnings"] = ""
    if d[0] is None or d[1] is None:
        out["replay_error"] = "no D identified in x and y: the WSO needs it"
        return out
    try:
        res = replay(
            lg,
            [d[0], d[1], d[2] or 0.0],
            gains_from_spec(gains),
            mass=mass,
            estimators=["wso"],
            methods=[],
        )
    except Exception as err:
        out["replay_error"] = _error_text(err)
        return out
    wso = res.summary["estimators"].get("wso")
    if wso is None:
        out["replay_error"] = "; ".join(res.summary["warnings"]) or "the WSO could not run"
        return out
    for j, c in enumerate("xyz"):
        out[f"wso_wind_{c}"] = wso["v_w_hat_mean_last5s"][j]
    out["wso_unsettled_fraction"] = wso.get("unsettled_fraction")
    out["replay_warnings"] = " | ".join(res.summary["warnings"])
    return out


LOCAL_CLUSTER_CONFIG: dict[str, Any] = {
    # Dask sets MALLOC_TRIM_THRESHOLD_=65536 in its workers. Setting it also switches off
    # glibc's dynamic mmap threshold, so every array above 128 KiB (a log's columns) is mapped
    # and unmapped afresh: runs were 12 % slower with it (1.58-1.65 s against 1.28-1.50 s for
    # 100 runs on 2 workers). quadlog's tasks are short and array-sized; glibc's own tuning
    # suits them.
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
    # the statistical profiler samples each busy worker's stack every 10 ms
    "distributed.worker.profile.enabled": False,
    # one task in hand per worker thread, not 1.1 (rounded up: 2): when a log takes its
    # worker down, no innocent task held by the same worker is blamed with it
    "distributed.scheduler.worker-saturation": 1.0,
    # Background work each Dask process does while the runs compute. Each wake-up of a
    # worker's event loop also takes the GIL from the task thread. With Dask's defaults an
    # idle 2-worker cluster kept 9 % of a core busy: the client process (scheduler and
    # nannies) 5.0 %, the workers 4.3 %. With these settings it was 1.3 %, and per-run time on
    # 2 busy workers was 5-13 % lower, level with a plain process pool.
    "distributed.admin.tick.interval": "500ms",  # event-loop health check (20 ms); a metric
    "distributed.admin.system-monitor.interval": "5s",  # CPU/network samples (500 ms)
    "distributed.worker.memory.monitor-interval": "500ms",  # memory limits, nanny too (100 ms)
    # moves replicas of results between workers; quadlog's results are small and gathered
    "distributed.scheduler.active-memory-manager.start": False,
}
"""Dask settings for the local clusters quadlog starts (``--workers N``); the README shows
the same as a YAML file for workers started with ``dask worker``."""


def executor(
    workers: int | None = None, scheduler: str | None = None, timeout: float = 20.0
) -> Any:
    """A Dask client for ``scheduler`` or a local cluster of ``workers``; None: in process.

    Raises :class:`BatchError` (naming the option) for ``workers < 1``, both options at once,
    or a scheduler that cannot be reached within ``timeout`` seconds."""
    if workers is not None and workers < 1:
        raise BatchError("--workers", f"must be at least 1, got {workers}")
    if workers is not None and scheduler is not None:
        raise BatchError("--workers/--scheduler", "give one of them, not both")
    if scheduler is None and not workers:
        return None
    import importlib

    dist: Any = importlib.import_module("distributed")
    Client = dist.Client
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=f"{timeout}s")
        except (OSError, ValueError, TypeError) as err:
            raise BatchError(
                f"--scheduler {scheduler}",
                f"cannot connect ({err}); is `dask scheduler` running there and reachable?",
            ) from None
        try:
            check_workers(client, scheduler)
        except BatchError:
            client.close()
            raise
        return client
    dask: Any = importlib.import_module("dask")
    # Ctrl-C is the client's to answer: the workers it starts ignore it (not those of a
    # cluster started by hand, which are stopped with it)
    local_only = {"distributed.worker.preload": ["quadlog._dask_worker"]}
    with dask.config.set({**LOCAL_CLUSTER_CONFIG, **local_only}):
        # the client owns its cluster: closing it stops the workers
        return Client(
            n_workers=int(workers or 1),
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            # the workers' own warnings (a task cancelled on Ctrl-C, memory use) are Dask's
            # internals: quadlog reports what they mean (a row's error, a stage that failed)
            silence_logs=logging.ERROR,
        )


def close_executor(client: Any, timeout: float = 10.0) -> None:
    """Close a client from :func:`executor`. A local cluster's workers are stopped first, each
    after the task it is running (up to ``timeout`` seconds; after Ctrl-C the stage's other
    tasks are already cancelled): a worker killed mid-task would leave its output's temporary
    file behind, and one whose heartbeat is in flight when the scheduler closes logs a
    traceback to the terminal (a known race in Dask, dask/distributed#7105). Only then is the
    scheduler closed. A client of a scheduler elsewhere only disconnects (the cluster is not
    ours to stop)."""
    import time

    cluster = getattr(client, "cluster", None)
    try:
        if cluster is not None:
            with contextlib.suppress(Exception):
                end = time.monotonic() + timeout
                # a task whose future was cancelled still runs to its end on its worker
                while any(client.run(_executing).values()) and time.monotonic() < end:
                    time.sleep(0.05)
                cluster.scale(0)
                while cluster.workers and time.monotonic() < end:  # nannies gone: exited
                    time.sleep(0.02)
    finally:
        client.close()


def _executing(dask_worker: Any) -> int:
    """How many tasks the worker is running now (``client.run`` passes the worker)."""
    return len(dask_worker.state.executing)


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """:func:`executor` as a context: yields the client (None: in process) and closes it with
    :func:`close_executor`, whether the body finished, failed or was interrupted."""
    client = executor(workers, scheduler)
    try:
        yield client
    finally:
        if client is not None:
            close_executor(client)


def find_logs(patterns: Sequence[str], base: Path) -> list[str]:
    """The logs that ``patterns`` name (files, or glob patterns relative to ``base``), as
    absolute paths (workers elsewhere read them), each once where patterns overlap. A glob
    keeps files and rosbag2 bag directories; a pattern that matches no log, a named file that
    does not exist, or a directory that is not a bag raises :class:`BatchError` naming it."""
    import glob
    import os

    from quadlog.io.sources import source_format

    def is_bag(p: str) -> bool:
        try:
            return source_format(p) == "rosbag2"
        except QuadlogError:
            return False

    out: list[str] = []
    seen: set[str] = set()
    for pat in patterns:
        rel = not Path(pat).is_absolute()
        if any(ch in pat for ch in "*?["):
            full = f"{glob.escape(str(base))}/{pat}" if rel else pat
            hits = [h for h in sorted(glob.glob(full)) if Path(h).is_file() or is_bag(h)]
            if not hits:
                raise BatchError(pat, "the pattern matches no log file")
        else:
            full = str(base / pat) if rel else pat
            if Path(full).is_dir() and not is_bag(full):
                raise BatchError(pat, "is a directory, not a rosbag2 bag")
            if not Path(full).exists():
                raise BatchError(pat, "no such file")
            hits = [full]
        for h in map(os.path.normpath, map(os.path.abspath, hits)):
            if h not in seen:
                seen.add(h)
                out.append(h)
    return out


def _worker_version() -> str:
    from quadlog._version import software_version

    return software_version()


def check_workers(client: Any, scheduler: str) -> None:
    """Every worker connected now runs this quadlog version (results are only the same
    wherever they ran if the code is); a worker without quadlog, or with another version, is
    named. Workers that join later are checked by each task :func:`map_jobs` gives them."""
    from quadlog._version import software_version

    mine = software_version()
    try:
        theirs = client.run(_worker_version)
    except Exception as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else ""
        raise BatchError(
            f"--scheduler {scheduler}",
            f"a worker cannot run quadlog ({type(err).__name__}: {first}); install quadlog "
            f"{mine} on every worker",
        ) from None
    other = {w: v for w, v in theirs.items() if v != mine}
    if other:
        w, v = sorted(other.items())[0]
        raise BatchError(
            f"--scheduler {scheduler}",
            f"worker {w} runs quadlog {v}, this machine {mine} ({len(other)} of "
            f"{len(theirs)} differ): install the same version everywhere",
        )


def run_batch_identify(
    paths: Sequence[str],
    options: dict[str, Any] | None = None,
    mass: float | None = None,
    client: Any = None,
    *,
    topic_map: str | None = None,
    replay_gains: str | None = None,
    progress: Callable[[str, int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Rows in the order of ``paths``; on Dask when a client is given, one task per log (a log
    that takes down every worker that reads it becomes a row with that error)."""
    opts = dict(options or {})
    jobs = [(p, opts, mass, topic_map, replay_gains) for p in paths]
    return map_jobs(
        client,
        identify_one,
        jobs,
        progress or (lambda _s, _i, _n: None),
        "logs",
        per_task=1,  # one task per log: a log that takes its worker down costs only its row
        lost=_lost_row,
    )


def _lost_row(job: tuple[Any, ...]) -> dict[str, Any]:
    return {
        "log": job[0],
        "vehicle": None,
        "start_time_ns": None,
        "error": "every worker that read this log died (4 in a row): it needs more memory "
        "than a worker has, or it crashes the reader",
    }


GUIDED = 2
"""Guided self-scheduling: each task takes ``1 / (GUIDED * threads)`` of the jobs not yet
grouped (see :func:`chunk_sizes`)."""


def chunk_sizes(n: int, threads: int) -> list[int]:
    """How ``n`` independent jobs are grouped into Dask tasks for ``threads`` worker threads:
    guided self-scheduling, as OpenMP's ``schedule(guided)``. Each task takes
    ``ceil(left / (GUIDED * threads))`` of the ``left`` jobs not yet grouped, so the first
    tasks are large (few tasks: the scheduler's few milliseconds each stay negligible) and the
    last are single jobs, which the scheduler hands to whichever worker is free, so all
    workers finish within about one job of each other. With equal tasks, the one worker still
    busy on the last would idle the others for up to a whole task. The sizes sum to ``n``
    and never increase; about ``2 * GUIDED * threads * ln(n / threads)`` tasks in all."""
    if n < 0 or threads < 1:
        raise ValueError(f"chunk_sizes: n = {n}, threads = {threads}")
    sizes = []
    left = n
    while left:
        k = -(-left // (GUIDED * threads))
        sizes.append(k)
        left -= k
    return sizes


_MISMATCH = "quadlog version mismatch:"


def _chunk_task(version: str) -> Callable[[Callable[..., Any], list[tuple[Any, ...]]], list[Any]]:
    """The Dask task that runs a chunk of jobs, after checking that its worker runs quadlog
    ``version``: every worker is checked, also those that join after the client connected.

    A closure, so Dask sends its code with the task (cloudpickle, by value): the check runs
    whatever quadlog the worker has installed, or none."""

    def run_chunk(fn: Callable[..., Any], jobs: list[tuple[Any, ...]]) -> list[Any]:
        try:
            from quadlog._version import software_version

            theirs = software_version()
        except ImportError:
            theirs = "(none: it cannot import quadlog)"
        if theirs != version:
            try:
                from distributed import get_worker

                where = f"worker {get_worker().address}"
            except (ImportError, ValueError):
                where = "a worker"
            raise RuntimeError(f"{_MISMATCH} {where} runs quadlog {theirs}, this machine {version}")
        out = []
        for job in jobs:
            if _cancelled():
                break  # its result is dropped: the rest of the chunk need not run
            out.append(fn(*job))
        return out

    def _cancelled() -> bool:
        """The task was cancelled while it runs (Ctrl-C, a failed stage): Dask cannot stop a
        running task, so it stops itself between jobs."""
        try:
            from distributed import get_worker

            w = get_worker()
            ts = w.state.tasks.get(w.get_current_task())
        except Exception:  # not on a worker (no task state to look at)
            return False
        return ts is None or ts.state in ("cancelled", "released", "forgotten")

    return run_chunk


def map_jobs(
    client: Any,
    fn: Callable[..., Any],
    jobs: list[tuple[Any, ...]],
    tick: Callable[[str, int, int], None] = lambda _s, _i, _n: None,
    stage: str = "",
    *,
    per_task: int | None = None,
    lost: Callable[[tuple[Any, ...]], Any] | None = None,
    failure: Callable[[Any], str | None] | None = None,
) -> list[Any]:
    """``[fn(*job) for job in jobs]``, in order: in this process without a client, else as
    Dask tasks.

    ``fn`` must be a pure function of its arguments, so where a job ran never changes its
    result. Jobs are grouped ``per_task`` to a task, or by :func:`chunk_sizes` (the default:
    large tasks first, single jobs last), and tasks start in job order. A task whose worker
    dies is run again on another (Dask's ``allowed-failures``, 3 by default); one that has
    taken down every worker it ran on gives ``lost(job)`` for each of its jobs when ``lost`` is
    given (a row that says so), else a :class:`BatchError` naming the stage. An error raised by
    ``fn`` itself is not retried and propagates. Either way (and on Ctrl-C) the stage's other
    tasks are cancelled, and a task already running stops before its next job.

    ``failure(result)`` says why a result is a failure (None: it is not): the first one (in
    job order in process, the first to finish on Dask) raises :class:`JobError` at once, and
    the jobs not yet run are not run."""
    n = len(jobs)
    if client is None or n == 0:
        out = []
        for j, job in enumerate(jobs):
            out.append(fn(*job))
            why = failure(out[-1]) if failure is not None else None
            if why is not None:
                raise JobError(j, job, why)
            tick(stage, j, n)
        return out
    import importlib

    as_completed: Any = importlib.import_module("distributed").as_completed
    if per_task is None:
        sizes = chunk_sizes(n, max(1, sum(client.nthreads().values())))
    else:
        k = max(1, int(per_task))
        sizes = [min(k, n - a) for a in range(0, n, k)]
    starts = [0, *itertools.accumulate(sizes)][:-1]
    chunks = [jobs[a : a + k] for a, k in zip(starts, sizes, strict=True)]
    # client.map gives its tasks priorities in list order: the large ones start first
    task = _chunk_task(_worker_version())
    futures = client.map(task, [fn] * len(chunks), chunks, pure=False)
    where = {f.key: k for k, f in enumerate(futures)}
    results: list[list[Any]] = [[] for _ in chunks]
    done = 0
    try:
        for fut in as_completed(futures):
            k = where[fut.key]
            try:
                results[k] = fut.result()
            except Exception as err:
                if lost is None or type(err).__name__ != "KilledWorker":
                    raise
                results[k] = [lost(job) for job in chunks[k]]
            if failure is not None:
                for i, r in enumerate(results[k]):
                    why = failure(r)
                    if why is not None:
                        raise JobError(starts[k] + i, chunks[k][i], why)
            done += len(chunks[k])
            tick(stage, done - 1, n)
    except BaseException as err:
        with contextlib.suppress(Exception):
            client.cancel(futures)  # no task of the stage starts any more (Ctrl-C included)
        if not isinstance(err, Exception):
            raise
        name = type(err).__name__
        if isinstance(err, RuntimeError) and str(err).startswith(_MISMATCH):
            raise BatchError(
                f"stage {stage or 'batch'}",
                f"{str(err).removeprefix(_MISMATCH).strip()}: install the same version "
                "everywhere (the stage's other tasks were cancelled)",
            ) from None
        if not (type(err).__module__.startswith("distributed") or "Cancelled" in name):
            raise  # the task's own error (a bug): not the cluster's
        if name == "KilledWorker":
            reason = (
                "a task was lost with every worker that ran it (4 in a row: out of memory, "
                "or killed); the stage's other tasks were cancelled"
            )
        else:
            first = str(err).strip().splitlines()[0] if str(err).strip() else ""
            reason = f"lost the Dask cluster during the run ({name}{': ' if first else ''}{first})"
        raise BatchError(f"stage {stage or 'batch'}", reason) from None
    return [r for chunk in results for r in chunk]


def drift_check(rows: Sequence[dict[str, Any]], z: float = 3.0) -> list[dict[str, Any]]:
    """Per vehicle, in time order: a flight whose d1 or d2 leaves the interval of the vehicle's
    pooled estimate from the earlier flights by more than ``z`` combined standard errors."""
    out = []
    ok = [r for r in rows if r.get("error") is None and r.get("d1") is not None]
    for veh in sorted({str(r["vehicle"]) for r in ok}):
        flights = sorted(
            (r for r in ok if str(r["vehicle"]) == veh),
            key=lambda r: (r["start_time_ns"] or 0, r["log"]),
        )
        for k in range(1, len(flights)):
            cur = flights[k]
            prev = flights[:k]
            flags = []
            for name in ("d1", "d2"):
                sd = [(p[f"{name}_hi"] - p[f"{name}_lo"]) / 3.92 for p in prev]
                w = np.array([1 / max(s, 1e-9) ** 2 for s in sd])
                pooled = float(np.sum(w * np.array([p[name] for p in prev])) / w.sum())
                se_pool = float(1 / np.sqrt(w.sum()))
                se_cur = (cur[f"{name}_hi"] - cur[f"{name}_lo"]) / 3.92
                score = (cur[name] - pooled) / float(np.hypot(se_pool, se_cur))
                if abs(score) > z:
                    flags.append(
                        f"{name} {cur[name]:.3f} vs {pooled:.3f} before (z = {score:+.1f})"
                    )
            out.append(
                {
                    "vehicle": veh,
                    "log": cur["log"],
                    "drift": bool(flags),
                    "detail": "; ".join(flags),
                }
            )
    return out


def write_fleet(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """``fleet.parquet``: one row per log (errors included), written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from quadlog.io.atomic import atomic_output

    cols = sorted({k for r in rows for k in r}, key=lambda k: (k != "log", k))
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    with atomic_output(path) as tmp:
        pq.write_table(table, tmp)
