"""The command line as the calibration tests drive it: a run, the one-line refusal, and the
WSO's wind from a replay with a calibrated vehicle file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from typer.testing import CliRunner, Result

from quadlog.cli import app
from quadlog.sim import load_scenario

runner = CliRunner()


def run(*args: str) -> Result:
    return runner.invoke(app, list(args))


def one_line_error(res: Result, *words: str) -> None:
    """Exit code 2 and one line on stderr holding every one of ``words``."""
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    for w in words:
        assert w in lines[0], lines[0]


def replayed_wso(log: str | Path, vehicle_toml: str | Path) -> dict[str, Any]:
    """``quadlog replay LOG --drag vehicle.toml --estimators wso --json``'s WSO summary, with
    the wind-study vehicle's gains."""
    gains = load_scenario("wind-study").vehicle.source
    res = run(
        "replay",
        str(log),
        "--drag",
        str(vehicle_toml),
        "--gains",
        gains,
        "--estimators",
        "wso",
        "--methods",
        "",
        "--json",
    )
    assert res.exit_code == 0, res.output
    rep = json.loads(res.stdout)
    wso: dict[str, Any] = (
        rep["summary"]["estimators"]["wso"] if "summary" in rep else rep["estimators"]["wso"]
    )
    return wso
