"""One way in: the same file gives the same numbers through every door, and the public API."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import quadlog
from quadlog.cli import app
from quadlog.io import open_log, read_log, write_log
from quadlog.model.flightlog import FlightLog, LogMeta
from quadlog.report import rmse_table
from quadlog.sim import SimRun, load_scenario, simulate

runner = CliRunner()


@pytest.fixture(scope="module")
def one_flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[SimRun, dict[str, Path]]:
    """One simulated Test #3 flight (WSO, seed 2) as MCAP, ROS 1 bag, Parquet and CSV."""
    d = tmp_path_factory.mktemp("doors")
    run = simulate(load_scenario("test3"), "wso", seed=2, duration=12.0)
    paths = {}
    for suffix in ("mcap", "bag", "parquet", "csv"):
        paths[suffix] = d / f"flight.{suffix}"
        write_log(run.log, paths[suffix])
    return run, paths


def test_every_container_of_one_flight_gives_the_same_log(
    one_flight: tuple[SimRun, dict[str, Path]], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    run, paths = one_flight
    logs = {k: open_log(p) for k, p in paths.items()}
    for k in ("mcap", "parquet", "csv"):
        assert logs[k].equals(run.log), k  # bitwise, metadata included
    bag = logs["bag"]  # rebuilt from its topics: same columns, values to rounding
    assert bag.columns == run.log.columns
    assert bag.meta.to_dict() == run.log.meta.to_dict()
    for c in run.log.columns:
        if c == "yaw_d":  # comes back wrapped to (-pi, pi]
            d = np.angle(np.exp(1j * (bag[c] - run.log[c])))
            assert np.max(np.abs(d)) < 1e-12
        else:
            np.testing.assert_allclose(bag[c], run.log[c], rtol=1e-12, atol=1e-9, err_msg=c)
    # read_log is the same door
    assert read_log(paths["mcap"]).equals(logs["mcap"])


def test_rmse_scenario_method_seed_agree_across_containers_and_commands(
    one_flight: tuple[SimRun, dict[str, Path]], tmp_path: Path
) -> None:
    run, paths = one_flight
    rows = {}
    for k, p in paths.items():
        res = runner.invoke(app, ["rmse", str(p), "--json"])
        assert res.exit_code == 0, res.output
        (row,) = json.loads(res.stdout)["logs"]
        rows[k] = row
    for k, row in rows.items():
        assert row["scenario"] == "test3" and row["method"] == "wso" and row["seed"] == 2, k
        assert row["rmse_m"] == pytest.approx(run.rmse, rel=1e-9), k
    # the library's table from open_log equals the command's
    table = rmse_table([open_log(paths["mcap"])], "scenario", None, None).to_dict()
    assert table["logs"][0]["rmse_m"] == rows["mcap"]["rmse_m"]
    # and the report prints the same number
    out = tmp_path / "r.html"
    res = runner.invoke(app, ["report", str(paths["mcap"]), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert f"{rows['mcap']['rmse_m']:.4f}" in out.read_text()


def test_the_pipeline_reads_its_logs_through_the_same_door(tmp_path: Path) -> None:
    from quadlog.pipeline import run_pipeline

    pipe = tmp_path / "p.toml"
    pipe.write_text('[[tests]]\nscenario = "hover"\nmethods = ["wso"]\nseeds = [0]\n')
    out = tmp_path / "out"
    run_pipeline(pipe, out)
    (logf,) = (out / "logs").rglob("*.parquet")
    table = json.loads((out / "tables" / "rmse.json").read_text())
    res = runner.invoke(app, ["rmse", str(logf), "--json"])
    assert json.loads(res.stdout)["logs"][0]["rmse_m"] == table["logs"][0]["rmse_m"]


def test_flightlog_slicing_by_index_mask_and_time(make_log: Callable[..., FlightLog]) -> None:
    log = make_log(n=400)
    part = log[100:200]
    assert isinstance(part, FlightLog) and len(part) == 100
    assert np.array_equal(part["p_x"], log["p_x"][100:200])
    assert part.meta.to_dict() == log.meta.to_dict() and part.meta is not log.meta
    t0, t1 = float(log.t[50]), float(log.t[80])
    win = log.between(t0, t1)
    assert len(win) == 30 and win.t[0] == t0 and win.t[-1] < t1
    masked = log[log["p_z"] > 0]
    assert len(masked) == int(np.count_nonzero(log["p_z"] > 0))
    picked = log[np.array([3, 7, 9])]
    assert np.array_equal(picked.t, log.t[[3, 7, 9]])
    with pytest.raises(ValueError, match="step must be positive"):
        log[::-1]
    with pytest.raises(ValueError, match="end must be after the start"):
        log.between(5.0, 1.0)
    from quadlog.errors import LogValidationError

    with pytest.raises(LogValidationError, match="no samples"):
        log.between(1e6, 2e6)
    with pytest.raises(LogValidationError, match="goes backwards"):
        log[np.array([5, 2])]


def test_logmeta_is_a_read_only_mapping() -> None:
    meta = LogMeta(vehicle="5inch", scenario="test3", seed=4)
    assert meta["scenario"] == "test3" and meta.get("seed") == 4 and "vehicle" in meta
    assert dict(meta)["vehicle"] == "5inch" and len(meta) == len(dict(meta))
    assert list(meta)[:3] == ["vehicle", "mass", "method"]
    with pytest.raises(KeyError, match="no field 'nope'"):
        meta["nope"]
    with pytest.raises(TypeError):
        meta["seed"] = 5  # type: ignore[index]
    assert meta == LogMeta(vehicle="5inch", scenario="test3", seed=4)


def test_version_everywhere() -> None:
    from importlib.metadata import version

    assert quadlog.__version__ == version("quadlog")
    res = runner.invoke(app, ["--version"])
    assert res.exit_code == 0 and res.stdout.strip() == f"quadlog {quadlog.__version__}"
    mod = subprocess.run(
        [sys.executable, "-m", "quadlog", "--version"], capture_output=True, text=True, check=False
    )
    assert mod.returncode == 0 and mod.stdout.strip() == f"quadlog {quadlog.__version__}"


def test_top_level_api_runs_the_real_functions() -> None:
    run = quadlog.simulate(quadlog.load_scenario("hover"), "baseline", seed=0, duration=1.0)
    assert isinstance(run.log, quadlog.FlightLog)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        quadlog.nothing  # noqa: B018


def test_a_cut_copy_of_quadlogs_own_mcap_is_read_up_to_the_cut(
    one_flight: tuple[SimRun, dict[str, Path]], tmp_path: Path
) -> None:
    """The exact restore needs the complete file (its table is at the end): a cut copy is read
    from its topics up to the cut, with the reader's warning, not refused."""
    run, paths = one_flight
    raw = paths["mcap"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: len(raw) // 2])
    lg = open_log(cut, cache=False)
    assert 0 < len(lg) < len(run.log)
    assert any("truncated" in w for w in lg.meta.extra.get("reader_warnings", []))
    np.testing.assert_allclose(lg["p_x"], run.log["p_x"][: len(lg)], atol=1e-9)
