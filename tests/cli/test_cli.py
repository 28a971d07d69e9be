"""The command line: outputs, JSON contract, and bad input answered with exit code 2."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest
from typer.testing import CliRunner, Result

from quadlog.cli import app
from quadlog.io import read_log, write_csv
from quadlog.sim import load_scenario, simulate

runner = CliRunner()
# edits a CSV log in place: its header, its sixth line as a row, and all its lines
Mutation = Callable[[list[str], list[str], list[str]], None]


def _run(*args: str) -> Result:
    return runner.invoke(app, list(args))


def test_sim_parquet_is_the_simulated_log_exactly(tmp_path: Path) -> None:
    out = tmp_path / "f.parquet"
    res = _run(
        "sim",
        "test1",
        "-o",
        str(out),
        "--method",
        "baseline",
        "--seed",
        "3",
        "--duration",
        "2",
        "--json",
    )
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["method"] == "baseline" and summary["n_samples"] == 200
    back = read_log(out)
    direct = simulate(load_scenario("test1"), "baseline", seed=3, duration=2.0).log
    assert back.equals(direct)
    # 2 s of flight end before the scenario's metric window (t >= 10 s): no RMSE, not a number
    assert summary["rmse_m"] is None


def test_sim_mcap_and_info(tmp_path: Path) -> None:
    out = tmp_path / "f.mcap"
    res = _run("sim", "test3", "-o", str(out), "--duration", "2")
    assert res.exit_code == 0, res.output
    res = _run("info", str(out), "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["format"] == "mcap" and d["profile"] == "quadlog-sim"
    counts = {t["topic"]: t["count"] for t in d["topics"]}
    assert counts["/quadlog/pose"] == 200 and counts["/quadlog/estimate/wind"] == 200
    assert d["meta"]["method"] == "wso"


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["sim", "test42", "-o", "{tmp}/x.mcap"], "unknown scenario"),
        (["sim", "test1", "-o", "{tmp}/x.mcap", "--method", "pid"], "unknown method 'pid'"),
        (["sim", "test1", "-o", "{tmp}/nodir/x.mcap"], "directory does not exist"),
        (["sim", "test1", "-o", "{tmp}/x.txt"], "unknown output format '.txt'"),
        (["sim", "test1", "-o", "{tmp}/x.mcap", "--duration", "-3"], "--duration"),
        (["info", "{tmp}/missing.mcap"], "missing.mcap"),
        (["info", "{paper}"], "not a CSV flight log"),
    ],
)
def test_bad_input_exit_2_one_line_nothing_written(
    tmp_path: Path, args: list[str], needle: str
) -> None:
    foreign = tmp_path.parent / f"{tmp_path.name}-notes.md"  # a foreign text file, outside tmp_path
    foreign.write_text("# Notes\n\nSome prose, not a flight log.\nsecond, line\n")
    argv = [a.replace("{tmp}", str(tmp_path)).replace("{paper}", str(foreign)) for a in args]
    res = _run(*argv)
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0], res.stderr
    assert "Traceback" not in res.output
    assert [p.name for p in tmp_path.iterdir()] == []  # no partial or temporary output


def _csv_with(tmp_path: Path, mutate: Mutation) -> Path:
    lg = simulate(load_scenario("hover"), "baseline", seed=0, duration=1.0).log
    p = tmp_path / "good.csv"
    write_csv(lg, p)
    lines = p.read_text().splitlines()
    header = lines[1].split(",")
    row = lines[5].split(",")
    mutate(header, row, lines)
    lines[5] = ",".join(row)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    return bad


def test_nan_and_non_monotonic_time_are_refused(tmp_path: Path) -> None:
    def put_nan(header: list[str], row: list[str], lines: list[str]) -> None:
        row[header.index("v_y")] = "nan"

    bad = _csv_with(tmp_path, put_nan)
    res = _run("info", str(bad))
    assert res.exit_code == 2 and "v_y" in res.stderr and "not finite" in res.stderr, res.stderr

    def back_in_time(header: list[str], row: list[str], lines: list[str]) -> None:
        row[header.index("t")] = "0.0"

    bad = _csv_with(tmp_path, back_in_time)
    res = _run("info", str(bad))
    assert res.exit_code == 2 and "'t'" in res.stderr and "time" in res.stderr, res.stderr


def test_console_script_help_shows_an_example() -> None:
    exe = Path(sys.executable).with_name("quadlog")
    out = subprocess.run(
        [str(exe), "sim", "--help"],
        capture_output=True,
        text=True,
        env={**os.environ, "COLUMNS": "120"},
        check=False,
    )
    assert out.returncode == 0
    assert "Example: quadlog sim" in out.stdout
