"""The semantic mutators (``semantic.py``) in the suite: derandomized, a few examples per kind.

Each drawn config file (topic map, drag file, gains, vehicle, scenario, pipeline) or log
metadata goes through the command that reads it; the answer must be exit 0 with valid JSON and
a sane number, or exit 2 with one line. The full harness draws many more of them.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import write_log
from quadlog.sim import load_scenario, simulate
from tests.fuzz import harness, semantic

runner = CliRunner()


def _few(n: int) -> settings:
    return settings(
        max_examples=n,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=list(HealthCheck),
    )


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("sem")
    run = simulate(load_scenario("excitation-wind"), "wso", seed=2, duration=6.0)
    out = {}
    for s in ("mcap", "parquet"):
        out[s] = d / f"w.{s}"
        write_log(run.log, out[s])
    return out


def _keeps_the_promise(command: str, args: list[str]) -> None:
    res = runner.invoke(app, args)
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise res.exception  # a traceback: the test fails with it
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert res.exit_code in (0, 2), res.output
    if res.exit_code == 2:
        assert len(lines) == 1 and lines[0].startswith("quadlog: error: "), res.stderr
        return
    doc = json.loads(res.stdout, parse_constant=lambda c: pytest.fail(f"bare {c} in JSON"))
    assert harness._absurd(command, doc) == "", doc


def _run_with(files: dict[str, str], args: list[str], command: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for name, text in files.items():
            (d / name).write_bytes(text.replace("{in}", tmp).encode("utf-8", "surrogateescape"))
        _keeps_the_promise(command, [a.replace("{in}", tmp) for a in args])


@_few(4)
@given(semantic.config_strategy("map"))
def test_topic_maps(logs: dict[str, Path], drawn: tuple[str, str]) -> None:
    args = ["identify", str(logs["mcap"]), "--map", "{in}/m.toml", "--json"]
    _run_with({"m.toml": drawn[1]}, args, "identify")


@_few(5)
@given(semantic.config_strategy("drag"))
def test_drag_files(logs: dict[str, Path], drawn: tuple[str, str]) -> None:
    args = ["replay", str(logs["parquet"]), "--drag", "{in}/d.toml", "--preset", "5inch"]
    _run_with({"d.toml": drawn[1]}, [*args, "--json"], "replay")


@_few(5)
@given(semantic.config_strategy("gains"))
def test_gains_files(logs: dict[str, Path], drawn: tuple[str, str]) -> None:
    args = ["replay", str(logs["parquet"]), "--d", "0.3,0.3,0", "--gains", "{in}/g.toml"]
    _run_with({"g.toml": drawn[1]}, [*args, "--json"], "replay")


@_few(3)
@given(semantic.config_strategy("vehicle"))
def test_vehicle_files(drawn: tuple[str, str]) -> None:
    scen = semantic.to_toml(semantic.SCENARIO).replace('"5inch"', '"{in}/v.toml"')
    args = ["sim", "{in}/s.toml", "-o", "{in}/o.parquet", "--duration", "0.5", "--json"]
    _run_with({"v.toml": drawn[1], "s.toml": scen}, args, "sim")


@_few(4)
@given(semantic.config_strategy("scenario"))
def test_scenario_files(drawn: tuple[str, str]) -> None:
    args = ["sim", "{in}/s.toml", "-o", "{in}/o.parquet", "--duration", "0.5", "--json"]
    _run_with({"s.toml": drawn[1]}, args, "sim")


@_few(2)
@given(semantic.config_strategy("pipeline"))
def test_pipeline_files(drawn: tuple[str, str]) -> None:
    scen = semantic.to_toml(semantic.SCENARIO | {"duration": 0.5, "metric_start": 0.2})
    args = ["run", "{in}/c.toml", "-o", "{in}/study", "--json"]
    _run_with({"c.toml": drawn[1], "s.toml": scen}, args, "run")


@_few(6)
@given(semantic.meta_strategy())
def test_log_metadata(logs: dict[str, Path], drawn: tuple[str, str]) -> None:
    data = semantic.parquet_with(logs["parquet"].read_bytes(), drawn[1], None)
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "m.parquet"
        p.write_bytes(data)
        for cmd in ("info", "identify"):
            _keeps_the_promise(cmd, [cmd, str(p), "--json"])


def test_the_mutators_write_what_they_say() -> None:
    """The TOML writer round-trips through tomllib (NaN and infinities included), and the
    mutators reach every kind of bad value."""
    import math
    import tomllib

    doc = {"a": 1, "b": [math.inf, -math.inf, 0.5], "t": {"k": "x\x7fy", "n": {"z": True}}}
    back = tomllib.loads(semantic.to_toml(doc))
    assert back == doc
    assert math.isnan(tomllib.loads(semantic.to_toml({"x": math.nan}))["x"])
    drawn = semantic._draw(semantic.config_strategy("scenario"), 60, 1)
    texts = "\n".join(t for _, t in drawn)
    assert len({w for w, _ in drawn}) > 20  # varied mutations, not one repeated
    assert "nan" in texts or "inf" in texts
