"""``quadlog sim`` with the plant options: a bad value is exit 2 and one line; a good one flies."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from tests.paths import REPO

runner = CliRunner()


def _scenario(tmp_path: Path, plant: str) -> Path:
    text = (REPO / "datasets/scenarios/test2.toml").read_text()
    p = tmp_path / "in" / "plant.toml"
    p.parent.mkdir()
    p.write_text(text + f"\n[plant]\n{plant}\n")
    return p


@pytest.mark.parametrize(
    ("plant", "needle"),
    [
        ("thrust_map_error = -0.7", "'plant.thrust_map_error' must be from -0.5 to 0.5"),
        ("rotor_drag = [1e-4, 1e-4]", "'plant.rotor_drag' must be 3 finite numbers"),
        ("battery_sag = true", "'plant.battery_sag' must be a finite number"),
        ("translational_lift = -1.0", "'plant.translational_lift' must be >= 0"),
        ("flaping = 1e-6", "unknown key(s) plant.flaping"),
    ],
)
def test_bad_plant_value_exit_2_one_line(tmp_path: Path, plant: str, needle: str) -> None:
    sc = _scenario(tmp_path, plant)
    out = tmp_path / "out"
    out.mkdir()
    res = runner.invoke(app, ["sim", str(sc), "-o", str(out / "x.parquet")])
    assert res.exit_code == 2, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0] and str(sc) in lines[0], res.stderr
    assert "Traceback" not in res.output
    assert list(out.iterdir()) == []


def test_sim_with_plant_options_flies_and_says_so_in_the_log(tmp_path: Path) -> None:
    sc = _scenario(tmp_path, 'rotor_drag = "from_d"\nthrust_map_error = 0.05')
    out = tmp_path / "x.parquet"
    res = runner.invoke(
        app, ["sim", str(sc), "-o", str(out), "--method", "baseline", "--duration", "2", "--json"]
    )
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["diverged"] is False and d["n_samples"] == 200
    from quadlog.io import read_log

    meta = read_log(out).meta.extra
    assert meta["plant"]["rotor_drag"] == "from_d" and meta["plant"]["thrust_map_error"] == 0.05
