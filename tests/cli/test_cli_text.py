"""Text is data: log-derived strings print as they are, JSON is always JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app, emit_json
from quadlog.io import write_log
from quadlog.sim import load_scenario, simulate

runner = CliRunner()


def test_markup_like_names_print_as_they_are(tmp_path: Path) -> None:
    d = tmp_path / "x["
    d.mkdir()
    res = runner.invoke(app, ["info", str(d)])
    assert res.exit_code == 2
    assert str(d) in res.output and "MarkupError" not in res.output
    log = simulate(load_scenario("hover"), "baseline", seed=0, duration=1.0).log
    odd = tmp_path / "[bold]f[red].parquet"
    write_log(log, odd)
    res = runner.invoke(app, ["info", str(odd)])
    assert res.exit_code == 0, res.output
    assert "[bold]f[red]" in res.output  # the title, literally (not bold, not red)


def test_json_is_always_valid(capsys: pytest.CaptureFixture[str]) -> None:
    emit_json(
        {"a": math.nan, "b": [1.0, math.inf, np.float64("-inf")], "c": np.array([np.nan, 2])}
    )
    text = capsys.readouterr().out
    assert json.loads(text) == {"a": None, "b": [1.0, None, None], "c": [None, 2.0]}
    assert "NaN" not in text and "Infinity" not in text
