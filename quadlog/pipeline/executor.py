"""The task mapping every pipeline stage uses, on Dask or in this process.

``executor(workers, scheduler)`` gives a ``dask.distributed.Client``: an existing scheduler
(``tcp://HOST:PORT``), a local cluster of ``workers`` processes, or ``None`` to run in this
process. ``map_jobs`` runs independent jobs (flights, logs) in order, grouped into tasks that
shrink towards the end (guided self-scheduling: the workers finish together). Tasks are pure
functions of their inputs (a path and options, a scenario and a seed), so a task whose worker
dies is simply run again elsewhere by the scheduler, and results do not depend on where they
ran. A cluster that fails (every worker lost, the scheduler gone) ends the call with a
:class:`BatchError` that names the stage. Every worker is checked to run this quadlog version.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

from quadlog.errors import InvalidValueError

if TYPE_CHECKING:
    from distributed import Worker

__all__ = [
    "GUIDED",
    "LOCAL_CLUSTER_CONFIG",
    "BatchError",
    "JobError",
    "check_workers",
    "chunk_sizes",
    "close_executor",
    "dask_client",
    "executor",
    "map_jobs",
]


R = TypeVar("R")
"""What a job of :func:`map_jobs` gives."""
J = TypeVar("J", bound=tuple[object, ...])
"""A job of :func:`map_jobs`: the arguments of one call."""


T = TypeVar("T")


class DaskFuture(Protocol):
    """What :func:`map_jobs` reads of a ``distributed.Future``: its key."""

    @property
    def key(self) -> object: ...


class DaskClient(Protocol):
    """What quadlog calls on a ``distributed.Client`` (:func:`executor` gives one)."""

    def run(self, function: Callable[..., T], /) -> dict[str, T]: ...
    def nthreads(self) -> dict[str, int]: ...
    def map(
        self, func: Callable[..., object], /, *iterables: Sequence[object], pure: bool = ...
    ) -> list[DaskFuture]: ...
    def cancel(self, futures: list[DaskFuture], /) -> object: ...
    def close(self) -> object: ...


class BatchError(InvalidValueError):
    """Bad input to batch: names the value or file and the reason."""


class JobError(Exception):
    """A job of :func:`map_jobs` gave a failing result: its index, the job and why."""

    def __init__(self, index: int, job: tuple[object, ...], reason: str) -> None:
        super().__init__(index, job, reason)
        self.index, self.job, self.reason = index, job, reason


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
    # A local cluster closes a worker's nanny for good when, 15 s after the worker died, no
    # worker of its name is connected (dask/distributed#2990). The nanny restarts its worker
    # itself; one that is down again at that instant (a log that takes down every worker it
    # lands on, each restart slow on a loaded machine) would be closed, and with the last
    # nanny gone the stage's tasks would wait for a worker forever. Dask reads this when a
    # worker is lost, not when the cluster starts: set for the process, not in the block below.
    dask.config.set({"distributed.deploy.lost-worker-timeout": "3650 days"})
    with dask.config.set({**LOCAL_CLUSTER_CONFIG, **local_only}):
        # the client owns its cluster: closing it stops the workers
        return Client(
            n_workers=int(workers or 1),
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            # no dashboard, and the scheduler's HTTP routes on a free port: two runs at once
            # (or a cluster already on 8787) do not warn that port 8787 is taken
            scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
            # the workers' own warnings (a task cancelled on Ctrl-C, memory use) are Dask's
            # internals: quadlog reports what they mean (a row's error, a stage that failed)
            silence_logs=logging.ERROR,
        )


def close_executor(client: DaskClient, timeout: float = 10.0) -> None:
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


def _executing(dask_worker: Worker) -> int:
    """How many tasks the worker is running now (``client.run`` passes the worker)."""
    return len(dask_worker.state.executing)


@contextlib.contextmanager
def dask_client(
    workers: int | None = None, scheduler: str | None = None
) -> Iterator[Any]:
    """:func:`executor` as a context: yields the client (None: in process) and closes it with
    :func:`close_executor`, whether the body finished, failed or was interrupted."""
    client = executor(workers, scheduler)
    try:
        yield client
    finally:
        if client is not None:
            close_executor(client)


def _worker_version() -> str:
    from quadlog._version import software_version

    return software_version()


def check_workers(client: DaskClient, scheduler: str) -> None:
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


def _chunk_task(
    version: str,
) -> Callable[[Callable[..., object], Sequence[tuple[object, ...]]], list[object]]:
    """The Dask task that runs a chunk of jobs, after checking that its worker runs quadlog
    ``version``: every worker is checked, also those that join after the client connected.

    A closure, so Dask sends its code with the task (cloudpickle, by value): the check runs
    whatever quadlog the worker has installed, or none."""

    def run_chunk(fn: Callable[..., object], jobs: Sequence[tuple[object, ...]]) -> list[object]:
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
    client: DaskClient | None,
    fn: Callable[..., R],
    jobs: Sequence[J],
    tick: Callable[[str, int, int], None] = lambda _s, _i, _n: None,
    stage: str = "",
    *,
    per_task: int | None = None,
    lost: Callable[[J], R] | None = None,
    failure: Callable[[R], str | None] | None = None,
) -> list[R]:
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
