"""Plausibility said and enforced: a number the data do not determine is None with the reason,
kept apart under ``raw``, never printed as a result and never exported."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.identify import IdentifyResult, Plausibility, identify, options_from_dict
from quadlog.identify.plausible import axis_misfit, wind_undetermined
from quadlog.io import write_parquet
from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate

B = Plausibility()
NONE3: list[str | None] = [None, None, None]


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))


def test_wind_bounds_are_the_stated_ones() -> None:
    ci = [[0.0, 2.0], [-1.0, 1.0], [-0.5, 0.5]]
    assert wind_undetermined([1.0, 0.0, 0.0], ci, NONE3, B) == NONE3
    # the interval: half-width 5 passes, 5.01 does not (x only)
    out = wind_undetermined([1.0, 0.0, 0.0], [[-4.0, 6.0], [-5.01, 5.01], ci[2]], NONE3, B)
    assert out[0] is None and out[2] is None
    assert out[1] is not None and "+-5.0 m/s, wider than +-5 m/s" in out[1]
    # the horizontal bound is on the speed: (20, 15) is 25 m/s (passes), (20, 15.1) is not
    assert wind_undetermined([20.0, 15.0, 0.0], ci, NONE3, B)[:2] == [None, None]
    out = wind_undetermined([20.0, 15.1, 0.0], ci, NONE3, B)
    assert out[0] == out[1] and out[0] is not None and "physical bound (25 m/s)" in out[0]
    assert "20" not in out[0] and "15" not in out[0]  # the raw wind is not repeated
    assert wind_undetermined([0.0, 0.0, -5.2], ci, NONE3, B)[2] is not None
    assert (
        wind_undetermined([0.0, 0.0, -5.2], ci, NONE3, Plausibility(max_wind_vertical=6))[2] is None
    )
    out = wind_undetermined([0.0, 0.0, None], ci, [None, None, "needs thrust"], B)
    assert out[2] == "unobservable: needs thrust"
    # the hook for a calibrated airspeed range: 25 % beyond it
    assert wind_undetermined([1, 0, 0], ci, NONE3, B, 12.4, (0.0, 10.0)) == NONE3
    out = wind_undetermined([1, 0, 0], ci, NONE3, B, 12.6, (0.0, 10.0))
    assert all(o is not None and "extrapolates more than 25%" in o for o in out)


def test_an_axis_the_model_does_not_fit() -> None:
    assert axis_misfit(0, 0.3, None, [1.5, -1.5], B) is None
    why = axis_misfit(2, 0.3, None, [0.1, -9.8], B)
    assert why is not None and "axis z" in why and "log 1" in why and "-9.80" in why
    assert axis_misfit(1, -0.2, None, [0.0], B, (-0.3, -0.1)) is not None
    why = axis_misfit(1, -0.01, None, [0.0], B, (-0.1, 0.08))
    assert why is not None and "reaches zero" in why
    assert axis_misfit(0, 0.3, -0.01, [0.0], B) is not None  # a negative quadratic term
    with pytest.raises(ValueError, match="max_offset must be a positive number"):
        Plausibility(max_offset=0.0)


@pytest.fixture(scope="module")
def windy() -> FlightLog:
    return simulate(load_scenario("excitation-wind"), "drag_utilization", seed=3).log


def _offset(lg: FlightLog, col: str, by: float) -> FlightLog:
    cols = {k: (lg[k] + by if k == col else lg[k]) for k in lg.columns}
    return FlightLog(cols, lg.meta, source=lg.source)


def test_wind_beyond_a_bound_is_null_with_the_raw_figure_apart(windy: FlightLog) -> None:
    opts = {"axes": "xy", "wind": True, "holdout": 0.0}
    ok = identify([windy], options_from_dict(opts)).to_dict()
    assert ok["wind"][:2] == pytest.approx([1.5, -1.0], abs=0.2)  # the truth, reported
    assert ok["not_determined"] == {
        "wind_z": "unobservable: the vertical wind needs the z axis (thrust)"
    }
    tight = {**opts, "plausibility": {"max_wind_horizontal": 1.0}}
    d = identify([windy], options_from_dict(tight)).to_dict()
    assert d["wind"] == [None, None, None] and d["wind_ci95"] == [None, None, None]
    assert "physical bound (1 m/s)" in d["not_determined"]["wind_x"]
    assert d["raw"]["wind"][:2] == pytest.approx(ok["wind"][:2], rel=1e-12)
    assert d["d"] == ok["d"]  # the drag is unaffected by a verdict on the wind
    narrow = {**opts, "plausibility": {"max_wind_ci": 0.002}}
    d = identify([windy], options_from_dict(narrow)).to_dict()
    assert "wider than +-0.002 m/s" in d["not_determined"]["wind_y"]


def test_console_prints_no_undetermined_wind(windy: FlightLog, tmp_path: Path) -> None:
    p = tmp_path / "w.parquet"
    write_parquet(windy, p)
    args = ["identify", str(p), "--axes", "xy", "--wind", "--max-wind-horizontal", "1"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "wind (NED, m/s): [not determined, not determined, not determined]" in res.stdout
    assert "wind_x not determined: the fitted horizontal wind is faster than" in res.stdout
    js = CliRunner().invoke(app, [*args, "--json"])
    raw = json.loads(js.stdout)["raw"]["wind"]
    for x in raw[:2]:
        assert f"{x:.2f}" not in res.output  # the raw figure is nowhere on the console
    bad = CliRunner().invoke(app, [*args[:-1], "-3"])
    assert bad.exit_code == 2 and "max_wind_horizontal must be a positive number" in bad.stderr


def test_an_offset_beyond_an_accelerometer_leaves_the_axis_out_of_every_export(
    windy: FlightLog, tmp_path: Path
) -> None:
    lg = _offset(windy, "acc_x", 3.0)
    r: IdentifyResult = identify([lg], options_from_dict({"axes": "xy", "wind": True}))
    d = r.to_dict()
    assert d["d"][0] is None and d["d_ci95"][0] is None and d["bias"][0] is None
    # a constant on acc_x moves only the x offset, by exactly that constant (kept under raw)
    base = identify([windy], options_from_dict({"axes": "xy", "wind": True})).to_dict()
    assert d["raw"]["bias"][0] == pytest.approx(base["bias"][0] + 3.0, abs=1e-6)
    assert d["raw"]["d"] == pytest.approx([*base["d"][:2], None], abs=1e-8)
    offset = f"accelerometer offset ({d['raw']['bias'][0]:+.2f} m/s^2)"
    assert offset in d["not_determined"]["d1"]
    assert d["wind"] == [None, None, None]  # the wind needs both horizontal axes
    assert d["not_determined"]["wind_x"] == "unobservable: the model does not fit axis x (see d1)"
    # one wind fitted to both axes: the x axis shaped it, so d2 is not determined either
    assert d["d"][1] is None and "fitted jointly with a wind" in d["not_determined"]["d2"]
    assert d["raw"]["d"][1] == pytest.approx(base["d"][1], abs=1e-8)
    # without the wind, d2 stands on its own (the autopilot export is quadlog tune's own fit,
    # tests/identify/test_autopilot.py); drag.toml leaves d1 out
    r = identify([lg], options_from_dict({"axes": "xy"}))
    d = r.to_dict()
    calm = identify([windy], options_from_dict({"axes": "xy"})).to_dict()
    assert d["d"][0] is None and d["d"][1] == pytest.approx(calm["d"][1], abs=1e-10)
    toml = tomllib.loads(r.to_toml())
    assert toml["drag"]["d"][0] == 0.0 and toml["drag"]["not_identified"] == ["d1", "d3"]
    assert "accelerometer offset" in toml["drag"]["not_determined"]["d1"]
    # a bound the user moves moves the verdict
    wide = identify(
        [lg], options_from_dict({"axes": "xy", "wind": True, "plausibility": {"max_offset": 5}})
    ).to_dict()
    assert wide["d"][0] == pytest.approx(base["d"][0], abs=1e-8)
    assert wide["bias"][0] == pytest.approx(base["bias"][0] + 3.0, abs=1e-6)


def test_fleet_rows_apply_the_same_verdicts_to_the_wso_wind(
    windy: FlightLog, tmp_path: Path
) -> None:
    from quadlog.workflows.fleet import identify_row
    from quadlog.workflows.requests import IdentifyRequest

    p = tmp_path / "w.parquet"
    write_parquet(windy, p)
    ok = identify_row(str(p), IdentifyRequest(axes="xy"), replay_gains="5inch")
    assert ok["error"] is None and ok["wso_wind_x"] is not None
    assert ok["wso_wind_x"] == ok["raw_wso_wind_x"] and ok["wso_not_determined"] == ""
    tight = {"axes": "xy", "plausibility": {"max_wind_horizontal": 1.0}}
    row = identify_row(str(p), IdentifyRequest.from_dict(tight), replay_gains="5inch")
    assert row["wso_wind_x"] is None and row["wso_wind_y"] is None
    assert row["raw_wso_wind_x"] == ok["raw_wso_wind_x"]
    assert "physical bound (1 m/s)" in row["wso_not_determined"]
