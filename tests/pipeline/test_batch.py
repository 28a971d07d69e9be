"""`quadlog batch identify`: errors as rows, drift per vehicle, and the same results on a real
Dask scheduler with two worker processes (one of them killed during the run)."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import write_parquet
from quadlog.model.fleet import FleetRow, drift_check
from quadlog.pipeline.fleet import run_batch_identify
from quadlog.sim import load_scenario, simulate
from tests.paths import REPO, SHARED_DATA

DATA = SHARED_DATA


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> list[str]:
    d = tmp_path_factory.mktemp("fleet")
    paths = []
    for s in range(3):
        p = d / f"good_{s}.parquet"
        write_parquet(
            simulate(load_scenario("excitation"), "drag_utilization", seed=s, duration=20.0).log, p
        )
        paths.append(str(p))
    bad = d / "corrupted.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + os.urandom(500))
    paths.append(str(bad))
    if DATA.is_dir():
        paths.append(str(DATA / "ulog" / "auterion_quad_nogps.ulg"))
    return paths


def test_errors_become_rows_and_the_others_finish(
    fleet: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "fleet.parquet"
    res = CliRunner().invoke(app, ["batch", "identify", *fleet, "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    rows = {Path(r["log"]).name: r for r in d["rows"]}
    for s in range(3):
        r = rows[f"good_{s}.parquet"]
        assert r["error"] is None and abs(r["d1"] / 0.28 - 1) < 0.03
    assert "corrupted.mcap" in rows["corrupted.mcap"]["error"]
    if DATA.is_dir():
        assert "flagged invalid by the autopilot" in rows["auterion_quad_nogps.ulg"]["error"]
    import pyarrow.parquet as pq

    table = pq.read_table(out).to_pylist()
    assert len(table) == len(fleet) and sum(r["error"] is not None for r in table) == len(fleet) - 3
    assert not any(dd["drift"] for dd in d["drift"])  # the same vehicle, the same D
    # --strict: the same table, and exit code 2 with one line naming the first failed log
    out.unlink()
    res = CliRunner().invoke(app, ["batch", "identify", *fleet, "-o", str(out), "--strict"])
    first = next(p for p in fleet if not Path(p).name.startswith("good_"))
    assert res.exit_code == 2, res.output
    last = res.stderr.strip().splitlines()[-1]  # after the table (stderr), the error line
    assert f"--strict: {len(fleet) - 3} of {len(fleet)} logs failed" in last
    assert first in last and "Traceback" not in res.output
    assert len(pq.read_table(out)) == len(fleet)
    res = CliRunner().invoke(app, ["batch", "identify", *fleet, "-o", str(out)])
    assert res.exit_code == 0 and f"{len(fleet) - 3} of {len(fleet)} logs failed" in res.stderr


@pytest.mark.parametrize("threads", [1, 2, 3, 8, 64])
def test_guided_chunks_cover_every_job_once_and_shrink_to_single_jobs(threads: int) -> None:
    from quadlog.pipeline.executor import GUIDED, chunk_sizes

    for n in [0, 1, 2, 5, 7, 25, 100, 101, 1000, 4099]:
        sizes = chunk_sizes(n, threads)
        assert sum(sizes) == n and all(k >= 1 for k in sizes)
        assert sizes == sorted(sizes, reverse=True)
        left = n
        for k in sizes:  # each takes its share of what is left, rounded up
            assert k == -(-left // (GUIDED * threads))
            left -= k
        if n:
            assert sizes[-1] == 1  # the workers finish within one job of each other
        # at most one task per job, and about 2 G T ln(n / T) of them
        assert len(sizes) <= n
        if n >= 10 * threads:
            assert len(sizes) <= 2 * GUIDED * threads * (np.log(n / threads) + 1)
    with pytest.raises(ValueError, match="threads = 0"):
        chunk_sizes(5, 0)


def test_drift_is_flagged_when_d_changes() -> None:
    def row(log: str, t: int, d1: float) -> FleetRow:
        return FleetRow(
            log=log,
            vehicle="v",
            error=None,
            start_time_ns=t,
            d1=d1,
            d1_lo=d1 - 0.002,
            d1_hi=d1 + 0.002,
            d2=0.26,
            d2_lo=0.258,
            d2_hi=0.262,
        )

    rows = [row("a", 1, 0.280), row("b", 2, 0.281), row("c", 3, 0.330)]
    flags = {r.log: r.drift for r in drift_check(rows)}
    assert flags == {"b": False, "c": True}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def _dask_cluster(
    env: dict[str, str] | None = None,
) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """A real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1: yields the
    scheduler address and the processes (scheduler first); all are killed at the end."""
    from distributed import Client

    bindir = Path(sys.executable).parent
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"

    def start(*args: str) -> subprocess.Popen[bytes]:
        return subprocess.Popen(
            [str(bindir / "dask"), *args],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )

    procs = [start("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")]
    try:
        for _ in range(2):
            procs.append(start("worker", addr, "--nthreads", "1", "--no-dashboard"))
        # distributed's Client.__init__ has no annotations; three processes start at once, each
        # importing distributed (and the workers quadlog): tens of seconds on a loaded machine
        with Client(addr, timeout=f"{SLOW_START}s") as probe:  # type: ignore[no-untyped-call]
            probe.wait_for_workers(2, timeout=SLOW_START)
        yield addr, procs
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait(timeout=SLOW_START)


SLOW_START = 240.0
"""Seconds a Dask process, or a condition a test waits for, may take on a loaded machine: a
bound that ends a hang, never a duration a test relies on."""


class _KillWhenBusy:
    """Kills a ``dask worker`` process (the nanny first, or it would restart its worker) and
    its worker process as soon as the scheduler says the worker is running a task: the kill
    lands during the run however slow the machine is, not after a fixed delay. ``tasks``:
    what the worker was running when it was killed."""

    def __init__(self, client: Any, nanny: subprocess.Popen[bytes]) -> None:
        import psutil

        pids = client.run(os.getpid)
        (self.addr,) = [a for a, pid in pids.items() if psutil.Process(pid).ppid() == nanny.pid]
        self.pid, self.nanny, self.client = pids[self.addr], nanny, client
        self.tasks: list[str] = []
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._watch, daemon=True)
        self.thread.start()

    def _watch(self) -> None:
        deadline = time.monotonic() + SLOW_START
        while not self.done.is_set() and time.monotonic() < deadline:
            busy = self.client.processing([self.addr]).get(self.addr)
            if busy:
                self.tasks = list(busy)
                self.nanny.send_signal(signal.SIGKILL)
                os.kill(self.pid, signal.SIGKILL)
                return
            time.sleep(0.005)

    def join(self) -> list[str]:
        """After the run: what the worker was running when it was killed (empty: never)."""
        self.done.set()
        self.thread.join(timeout=SLOW_START)
        return self.tasks


@pytest.mark.slow
def test_real_scheduler_and_workers_give_identical_results_despite_a_killed_worker(
    fleet: list[str], tmp_path: Path
) -> None:
    from quadlog.pipeline.executor import executor

    env = {**os.environ, "QUADLOG_CACHE_DIR": str(tmp_path / "cache")}
    local = run_batch_identify(fleet, {"axes": "xy"}, replay_gains="5inch")
    with _dask_cluster(env) as (addr, procs), contextlib.closing(executor(scheduler=addr)) as c:
        # kill one worker once it runs a task of the batch: its tasks are run again on the other
        killer = _KillWhenBusy(c, procs[1])
        remote = run_batch_identify(fleet, {"axes": "xy"}, client=c, replay_gains="5inch")
        assert killer.join(), "the worker was never given a task to be killed in"
        assert procs[1].poll() is not None  # the worker did die during the batch
    assert len(remote) == len(local)
    for a, b in zip(local, remote, strict=True):
        assert a["log"] == b["log"] and a["error"] == b["error"]
        for k in ("d1", "d2", "d1_lo", "d1_hi", "wso_wind_x", "wso_wind_y"):
            if a.get(k) is not None:
                assert np.float64(a[k]) == np.float64(b[k])  # bitwise identical


@pytest.mark.slow
def test_pipeline_on_a_real_scheduler_matches_the_in_process_run(tmp_path: Path) -> None:
    from quadlog.io import read_log
    from quadlog.pipeline import run_pipeline

    pl = tmp_path / "p.toml"
    pl.write_text(
        '[[identify]]\nvehicle = "5inch"\nscenario = "excitation"\nseed = 7\n'
        '[[tests]]\nscenario = "test3"\nmethods = ["drag_utilization", "wso"]\nseeds = [0, 1, 2]\n'
        '[wind]\nscenario = "test5"\nruns = 3\n'
    )
    local = tmp_path / "local"
    run_pipeline(pl, local)
    from quadlog.pipeline.executor import executor

    with _dask_cluster() as (addr, procs), contextlib.closing(executor(scheduler=addr)) as c:
        remote = tmp_path / "remote"  # executor: as --scheduler does, both workers checked
        killer = _KillWhenBusy(c, procs[2])
        summary = run_pipeline(pl, remote, client=c)
        killed_during_run = bool(killer.join()) and procs[2].poll() is not None
    assert summary["ran"] == ["identify", "tests", "wind", "outputs"]
    assert killed_during_run  # the study finished on the surviving worker
    # every stage ran as Dask tasks, and each gives what the in-process run gave
    for name in ("identify.json", "test5.json"):
        assert json.loads((local / "tables" / name).read_text()) == json.loads(
            (remote / "tables" / name).read_text()
        ), name
    files = sorted(local.glob("logs/**/*.parquet"))
    assert len(files) == 6
    for f in files:
        a = read_log(f)
        b = read_log(remote / f.relative_to(local))
        for c in a.columns:
            assert np.array_equal(a[c], b[c]), (f.name, c)
    # the figures too (drawn as tasks on the workers here, in this process there)
    figs = sorted(p.name for p in (local / "figures").iterdir())
    assert figs == sorted(p.name for p in (remote / "figures").iterdir())
    assert {"error_test3.svg", "rmse_test3.png", "wind_estimate.svg"} <= set(figs)
    for name in figs:
        assert (local / "figures" / name).read_bytes() == (remote / "figures" / name).read_bytes()
    ta = json.loads((local / "tables" / "rmse.json").read_text())
    tb = json.loads((remote / "tables" / "rmse.json").read_text())
    assert ta["groups"] == tb["groups"]
    for ra, rb in zip(ta["logs"], tb["logs"], strict=True):  # per-run metrics, in plan order
        assert Path(ra.pop("log")).relative_to(local) == Path(rb.pop("log")).relative_to(remote)
        assert ra == rb


def test_report_has_a_fleet_section(
    fleet: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "fleet.parquet"
    runner = CliRunner()
    assert runner.invoke(app, ["batch", "identify", *fleet, "-o", str(out)]).exit_code == 0
    html_path = tmp_path / "r.html"
    res = runner.invoke(app, ["report", fleet[0], "--fleet", str(out), "-o", str(html_path)])
    assert res.exit_code == 0, res.output
    html = html_path.read_text()
    assert f"Fleet: {len(fleet)} logs, {len(fleet) - 3} with errors" in html
    assert "corrupted.mcap" in html and html.count("<svg") >= 3


def test_batch_bad_replay_gains_is_one_line_before_any_work(
    fleet: list[str], tmp_path: Path
) -> None:
    out = tmp_path / "fleet.parquet"
    res = CliRunner().invoke(
        app, ["batch", "identify", fleet[0], "-o", str(out), "--replay", "7inch"]
    )
    assert res.exit_code == 2 and "7inch" in res.stderr and "Traceback" not in res.output
    assert len(res.stderr.strip().splitlines()) == 1 and not out.exists()


def test_unreachable_scheduler_and_bad_workers_are_named() -> None:
    from quadlog.pipeline.executor import BatchError, executor

    addr = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens there
    with pytest.raises(BatchError, match=rf"--scheduler {addr}: .*cannot connect"):
        executor(scheduler=addr, timeout=1.0)
    with pytest.raises(BatchError, match="--workers: must be at least 1, got 0"):
        executor(workers=0)
    res = CliRunner().invoke(app, ["run", "paper", "-o", "x", "--workers", "0"])
    assert res.exit_code == 2 and "--workers" in res.stderr


@pytest.mark.slow
def test_a_task_that_kills_every_worker_fails_the_stage_in_one_line() -> None:
    """A task that takes down each worker it lands on (as an out-of-memory kill would) ends
    the stage with an error naming it, after Dask's retries, instead of hanging; the cluster
    keeps its worker for the next stage. Each death is a real worker process exiting and its
    nanny starting another (seconds each on a loaded machine): nothing here waits on time."""
    from quadlog.pipeline.executor import BatchError, executor, map_jobs

    with contextlib.closing(executor(workers=1)) as client:
        assert map_jobs(client, abs, [(-1,), (-2,)]) == [1, 2]
        # 25 jobs on one worker: tasks of 13, 6, 3, 2 and 1 jobs, results in the jobs' order
        seen: list[tuple[int, int]] = []
        out = map_jobs(client, abs, [(-i,) for i in range(25)], lambda s, i, n: seen.append((i, n)))
        assert out == list(range(25)) and seen == [(12, 25), (18, 25), (21, 25), (23, 25), (24, 25)]
        # and they start in the jobs' order (large tasks first), not in the order of their keys
        import time

        started = map_jobs(client, time.monotonic_ns, [()] * 40)
        assert started == sorted(started) and len(set(started)) == 40
        with pytest.raises(BatchError, match="stage tests: a task was lost with every worker"):
            map_jobs(client, os._exit, [(1,)], stage="tests")
        # with a ``lost`` row (as batch identify gives) only that job's row says so
        import operator

        jobs = [(abs, -3), (os._exit, 1), (abs, -4)]
        out = map_jobs(client, operator.call, jobs, per_task=1, lost=lambda job: "lost")
        assert out == [3, "lost", 4]
        with pytest.raises(ValueError, match="invalid literal"):  # fn's own error: as raised
            map_jobs(client, operator.call, [(int, "x")])
        from quadlog.pipeline.executor import JobError

        def why(r: object) -> str | None:
            return r if isinstance(r, str) else None

        with pytest.raises(JobError) as failed:  # a failing result stops the stage
            map_jobs(client, operator.call, [(abs, -1), (str, "bad"), (abs, -2)], failure=why)
        assert failed.value.index == 1 and failed.value.reason == "bad"
        # the nanny restarted its worker after every death (none was given up for lost, as
        # Dask's local cluster does 15 s after a death when the worker is down again then)
        assert map_jobs(client, abs, [(-5,)], stage="next") == [5]
        assert len(client.cluster.workers) == 1


@pytest.mark.slow
def test_local_workers_give_the_in_process_rows_and_use_quadlogs_dask_settings(
    fleet: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import dask

    from quadlog.pipeline.executor import LOCAL_CLUSTER_CONFIG, executor

    monkeypatch.delenv("MALLOC_TRIM_THRESHOLD_", raising=False)
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    with contextlib.closing(executor(workers=2)) as client:
        env = client.run(lambda: os.environ.get("MALLOC_TRIM_THRESHOLD_"))
        assert len(env) == 2 and set(env.values()) == {None}
        for key, want in LOCAL_CLUSTER_CONFIG.items():
            if key.startswith("distributed.nanny.pre-spawn-environ"):
                continue
            seen = client.run(lambda key=key: dask.config.get(key))
            assert set(seen.values()) == {want}, key
    out = tmp_path / "fleet.parquet"
    res = CliRunner().invoke(
        app, ["batch", "identify", *fleet, "-o", str(out), "--workers", "2", "--json"]
    )
    assert res.exit_code == 0, res.output
    remote = json.loads(res.stdout)["rows"]
    local = run_batch_identify(fleet, {"axes": "xy", "wind": False})
    assert [r["log"] for r in remote] == [r["log"] for r in local]
    for a, b in zip(local, remote, strict=True):
        assert a["error"] == b["error"] and a.get("d1") == b.get("d1")


def test_readme_dask_config_for_clusters_is_the_local_clusters_own() -> None:
    import yaml

    from quadlog.pipeline.executor import LOCAL_CLUSTER_CONFIG

    readme = (REPO / "README.md").read_text()
    block = readme.split("```yaml\n", 1)[1].split("```", 1)[0]

    def flat(d: dict[str, Any], pre: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in d.items():
            out.update(flat(v, f"{pre}{k}.") if isinstance(v, dict) else {f"{pre}{k}": v})
        return out

    assert flat(yaml.safe_load(block)) == LOCAL_CLUSTER_CONFIG


@pytest.mark.slow
def test_workers_running_another_quadlog_version_are_named(monkeypatch: pytest.MonkeyPatch) -> None:
    from quadlog.pipeline import executor as ex

    with contextlib.closing(ex.executor(workers=1)) as local:
        addr = local.scheduler.address
        with contextlib.closing(ex.executor(scheduler=addr)) as same:  # same version: fine
            assert set(same.run(ex._worker_version).values()) == {ex._worker_version()}
        monkeypatch.setattr("quadlog._version.software_version", lambda: "0.0-elsewhere")
        with pytest.raises(
            ex.BatchError,
            match=r"--scheduler tcp://.*: worker tcp://\S+ runs quadlog \S+, this machine "
            r"0\.0-elsewhere \(1 of 1 differ\)",
        ):
            ex.executor(scheduler=addr)
        # every task checks its worker too, so one that joined after the client connected
        # (here: the client's version changed after it connected) is named, with no result
        with pytest.raises(
            ex.BatchError,
            match=r"^stage tests: worker tcp://\S+ runs quadlog \S+, this machine "
            r"0\.0-elsewhere: install the same version everywhere",
        ):
            ex.map_jobs(local, abs, [(-1,), (-2,)], stage="tests")


@pytest.mark.slow
def test_closing_stops_a_local_clusters_workers_before_its_scheduler_and_leaves_others_alone() -> (
    None
):
    """Workers first (a heartbeat that meets a closed scheduler prints a traceback); a client
    of someone else's scheduler only disconnects."""
    from quadlog.pipeline.executor import close_executor, executor

    with contextlib.closing(executor(workers=1)) as other:
        remote = executor(scheduler=other.scheduler.address)
        close_executor(remote)
        assert remote.status == "closed" and len(other.scheduler_info()["workers"]) == 1
    local = executor(workers=2)
    seen: list[int] = []
    close = local.close

    def counting_close() -> None:
        seen.append(len(local.scheduler_info()["workers"]))
        close()

    local.close = counting_close
    close_executor(local, timeout=SLOW_START)  # the workers' exits, however slow, are waited for
    del local.close  # the class's own again (Client.__del__ calls it)
    assert seen == [0] and local.status == "closed"


@pytest.mark.slow
def test_ctrl_c_during_a_run_on_local_workers_is_one_line_and_leaves_nothing_running(
    tmp_path: Path,
) -> None:
    """Ctrl-C reaches the whole process group (client and workers): the client answers it
    with one line and exit code 130, the workers print nothing and are gone, no file is left
    half-written and the interrupted stage is not marked done."""
    pl = tmp_path / "p.toml"
    pl.write_text(
        f'[[tests]]\nscenario = "test1"\nmethods = ["baseline", "do"]\nseeds = {list(range(300))}\n'
    )
    out = tmp_path / "out"
    exe = Path(sys.executable).with_name("quadlog")
    proc = subprocess.Popen(
        [str(exe), "run", str(pl), "-o", str(out), "--workers", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a terminal's job
    )
    # interrupted once the first flight is written (its 600 flights take minutes)
    deadline = time.monotonic() + SLOW_START
    while not list(out.glob("logs/test1/*.parquet")) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=SLOW_START)
    assert proc.returncode == 130 and err.strip() == "quadlog: error: interrupted", err
    # no process of the group is left running (an exited one may wait a moment to be reaped)
    left = ["?"]
    deadline = time.monotonic() + SLOW_START
    while left and time.monotonic() < deadline:
        ps = subprocess.run(["ps", "-o", "stat=", "-g", str(proc.pid)], capture_output=True)
        left = [s for s in ps.stdout.decode().split() if not s.startswith("Z")]
        time.sleep(0.1)
    assert not left
    assert not [p for p in out.rglob("*") if ".tmp-" in p.name]
    state = (
        json.loads((out / ".quadlog-state.json").read_text())
        if (out / ".quadlog-state.json").is_file()
        else {"stages": {}}
    )
    assert "tests" not in state["stages"]


def test_batch_names_a_missing_log_or_a_plain_directory_before_any_work(
    fleet: list[str], tmp_path: Path
) -> None:
    out = tmp_path / "fleet.parquet"
    runner = CliRunner()
    for bad, why in (
        (str(tmp_path / "nope.mcap"), "no such file"),
        (str(tmp_path), "is a directory, not a rosbag2 bag"),
        (str(tmp_path / "*.ulg"), "the pattern matches no log file"),
    ):
        res = runner.invoke(app, ["batch", "identify", fleet[0], bad, "-o", str(out)])
        assert res.exit_code == 2, res.output
        assert res.stderr.strip().splitlines() == [f"quadlog: error: {bad}: {why}"]
        assert not out.exists()


@pytest.mark.slow
def test_a_failed_stage_stops_the_chunks_still_running_between_their_jobs(tmp_path: Path) -> None:
    """Dask cannot stop a running task: a chunk whose task was cancelled stops itself before
    its next job, so a failure (or Ctrl-C) does not wait for, or write, the rest of it."""
    from quadlog.pipeline.executor import JobError, chunk_sizes, executor, map_jobs

    def job(i: int, where: str, bound: float) -> str | None:
        import pathlib
        import time

        from distributed import get_worker

        if i == 10:
            return "bad"  # the first job of the second chunk fails at once
        if i == 0:
            # the first chunk's first job, on the other worker, runs until the failure has
            # cancelled its task there (the worker's own record of it): the other nine jobs
            # of its chunk are all still to come when it ends
            w = get_worker()
            key = w.get_current_task()
            end = time.monotonic() + bound

            def running() -> bool:
                ts = w.state.tasks.get(key)
                return ts is not None and ts.state == "executing"

            while running() and time.monotonic() < end:
                time.sleep(0.01)
            if running():
                pathlib.Path(where, "never-cancelled").touch()
        if i < 10:
            pathlib.Path(where, f"{i}.done").touch()
        return None

    def executing(dask_worker: Any) -> int:
        return len(dask_worker.state.executing)

    assert chunk_sizes(40, 2)[:2] == [10, 8]
    jobs = [(i, str(tmp_path), SLOW_START) for i in range(40)]
    with contextlib.closing(executor(workers=2)) as client:
        with pytest.raises(JobError) as failed:
            map_jobs(client, job, jobs, failure=lambda r: r)
        assert failed.value.index == 10
        # the first chunk has returned (had it gone on, it would have written 1..9 at once)
        end = time.monotonic() + SLOW_START
        while any(client.run(executing).values()) and time.monotonic() < end:
            time.sleep(0.05)
        assert not any(client.run(executing).values())
    assert not (tmp_path / "never-cancelled").exists()
    assert sorted(int(p.stem) for p in tmp_path.glob("*.done")) == [0]


@pytest.mark.data
def test_an_error_row_keeps_what_the_reader_saw() -> None:
    """A truncated MCAP gives too few samples to fit; its row says so and that it was cut."""
    path = DATA / "bags" / "mcap_variants" / "waypoint_example_chunked_zstd_truncated.mcap"
    (row,) = run_batch_identify([str(path)], {"axes": "xy", "wind": False})
    assert "usable samples" in str(row["error"]) and row.get("d1") is None
    assert "file is truncated" in row["warnings"]


@pytest.fixture(scope="module")
def windy_flights(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str], Path]:
    """The wind-study vehicle (d 0.25, c 0.03 on the airspeed norm) in 0 and 8 m/s north
    wind, and a quadratic model calibrated on them with their known winds (vehicle.toml)."""
    import dataclasses

    d = tmp_path_factory.mktemp("windy")
    sc = load_scenario("wind-study")
    paths = []
    for i, w in enumerate((0.0, 8.0)):
        s2 = dataclasses.replace(sc, wind_base=np.array([w, 0.0, 0.0, 0.0, 0.0]))
        p = d / f"w{int(w)}.parquet"
        write_parquet(simulate(s2, "drag_utilization", seed=30 + i, duration=20.0).log, p)
        paths.append(str(p))
    veh = d / "vehicle.toml"
    res = CliRunner().invoke(
        app,
        [
            "identify",
            *paths,
            *("--known-wind", "0,0,0", "--known-wind", "8,0,0"),
            *("--model", "quadratic", "-o", str(veh), "--json"),
        ],
    )
    assert res.exit_code == 0, res.output
    return d, paths, veh


def _json(*args: str) -> dict[str, Any]:
    res = CliRunner().invoke(app, list(args))
    assert res.exit_code == 0, res.output
    out: dict[str, Any] = json.loads(res.stdout)
    return out


@pytest.mark.parametrize(
    "family",
    [
        ["--drag", "VEH", "--wind"],
        ["--drag", "VEH", "--wind", "--model", "quadratic", "--max-wind-ci", "0.01"],
        ["--known-wind", "8,0,0", "--model", "quadratic"],
        ["--known-wind", "8,0,0", "--model", "linear"],
    ],
)
def test_identify_and_batch_identify_give_the_same_model_family_numbers(
    family: list[str], windy_flights: tuple[Path, list[str], Path], tmp_path: Path
) -> None:
    """``batch identify`` takes identify's model-family options through the same spec and
    function (``pipeline.fleet.run_identify``): bitwise the numbers ``identify`` gives for the
    same log, the held-model wind and its bounds, and a calibration with a known wind."""
    _, paths, veh = windy_flights
    opts = [str(veh) if a == "VEH" else a for a in family]
    log = paths[1]
    one = _json("identify", log, *opts, "--json")
    out = tmp_path / "fleet.parquet"
    (row,) = _json("batch", "identify", log, "-o", str(out), *opts, "--json")["rows"]
    assert row["error"] is None, row["error"]
    kind = "model_wind" if "--drag" in opts else "calibration"
    assert row["kind"] == kind and row["model_form"] == one["model"]["form"]
    for i in range(3):
        assert row[f"d{i + 1}"] == one["d"][i]
        if one["d_ci95"][i] is not None:
            assert [row[f"d{i + 1}_lo"], row[f"d{i + 1}_hi"]] == one["d_ci95"][i]
    if one["c"] is not None:
        assert [row["c1"], row["c2"]] == one["c"][:2]
    if kind == "model_wind":
        (win,) = one["windows"]
        assert [row[f"raw_wind_{c}"] for c in "xyz"] == win["raw"]["wind"]
        want = one["wind"] or [None, None, None]
        assert [row[f"wind_{c}"] for c in "xyz"] == want
        if "0.01" in opts:  # the tighter interval bound of the command line holds in both
            assert one["wind"] is None and "95 % interval wider" in row["not_determined"]
        else:
            assert abs(one["wind"][0] - 8.0) < 0.4  # the 8 m/s flight's wind
    else:
        assert row["known_wind"] == "[[8.0, 0.0, 0.0]]"


def test_the_logs_stage_takes_the_model_family_options(
    windy_flights: tuple[Path, list[str], Path], tmp_path: Path
) -> None:
    """A pipeline's ``[logs]`` with ``drag`` and ``wind``: the fleet rows are batch identify's
    (the same function, the same spec), and a change of the vehicle.toml reruns the stage."""
    import shutil

    import pyarrow.parquet as pq

    from quadlog.pipeline import run_pipeline

    _, paths, veh = windy_flights
    mine = tmp_path / "veh.toml"
    shutil.copy(veh, mine)
    p = tmp_path / "p.toml"
    p.write_text(
        f'title = "windy"\n[logs]\npaths = {json.dumps(paths)}\ndrag = "veh.toml"\nwind = true\n'
    )
    s = run_pipeline(p, tmp_path / "out")
    assert s["ran"] == ["logs", "outputs"]
    rows = {
        r["log"]: r
        for r in pq.read_table(tmp_path / "out" / "tables" / "fleet.parquet").to_pylist()
    }
    batch = {
        r["log"]: r
        for r in _json(
            "batch",
            "identify",
            *paths,
            "-o",
            str(tmp_path / "b.parquet"),
            "--drag",
            str(mine),
            "--wind",
            "--json",
        )["rows"]
    }
    for log in paths:
        for k in ("kind", "model_form", "d1", "d2", "c1", "c2", "wind_x", "wind_y", "raw_wind_x"):
            assert rows[log][k] == batch[log][k], (log, k)
    s = run_pipeline(p, tmp_path / "out")
    assert "logs" not in s["ran"]
    mine.write_text(mine.read_text() + "\n")
    s = run_pipeline(p, tmp_path / "out")
    assert "logs" in s["ran"]
