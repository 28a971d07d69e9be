"""Cross-checks of a flight's winds: the verdict rule, and the causes the data show."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import write_parquet
from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate
from quadlog.workflows.crosscheck import WindSource, compare_winds
from tests.paths import SHARED_DATA

runner = CliRunner()


def test_two_estimates_agree_exactly_when_their_intervals_overlap() -> None:
    a = WindSource("a", (1.0, 2.0, None), (0.3, 0.1, None), "test")
    b = WindSource("b", (1.5, 2.5, 0.0), (0.2, 0.3, 0.1), "test")
    c = WindSource("c", (None, None, None), (None, None, None), "test", "no number")
    checks = compare_winds([a, b, c], {("b", "a"): ["a cause"]})
    assert [(k.a, k.b, k.component) for k in checks] == [("a", "b", "x"), ("a", "b", "y")]
    x, y = checks
    assert x.agree and x.difference == pytest.approx(-0.5) and x.limit == pytest.approx(0.5)
    assert x.causes == ()  # agreeing needs no cause
    assert not y.agree and "disagree by 0.50 m/s" in y.verdict and y.causes == ("a cause",)
    lone = compare_winds([a, WindSource("d", (9.0, None, None), (0.1, None, None), "t")])
    assert not lone[0].agree and lone[0].causes == ("no cause this log shows",)


@pytest.fixture(scope="module")
def windy(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[float]]:
    """A simulated flight in a constant wind, as a recorded log (no method, no true D)."""
    sc = load_scenario("excitation-wind")
    lg = simulate(sc, "drag_utilization", seed=0, duration=60.0).log
    meta = dataclasses.replace(lg.meta, method=None, extra={})
    p = tmp_path_factory.mktemp("cc") / "windy.parquet"
    write_parquet(FlightLog(lg.to_dict(), meta, source=str(p)), p)
    return p, [float(x) for x in sc.wind_base]


def test_the_fitted_wind_and_the_wso_agree_on_a_flight_that_determines_both(
    windy: tuple[Path, list[float]], tmp_path: Path
) -> None:
    p, truth = windy
    drag = tmp_path / "d.toml"
    drag.write_text("[drag]\nd = [0.28, 0.26, 0.0]\n")  # the vehicle's D, for the WSO
    res = runner.invoke(app, ["analyse", str(p), "--drag", str(drag), "--axes", "xy", "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    src = {w["name"]: w for w in d["winds"]}
    assert src["fitted"]["missing"] is None and src["wso"]["missing"] is None
    for name in ("fitted", "wso"):
        for j in (0, 1):
            v, h = src[name]["wind"][j], src[name]["half_width_95"][j]
            assert abs(v - truth[j]) <= max(h, 0.05 * abs(truth[j])) + 0.1, (name, j, v, h)
    pair = [c for c in d["cross_checks"] if {c["a"], c["b"]} == {"fitted", "wso"}]
    assert [c["component"] for c in pair] == ["x", "y"] and all(c["agree"] for c in pair)
    # the console says the same, on stdout: the count of disagreements over every pair
    text = runner.invoke(app, ["analyse", str(p), "--drag", str(drag), "--axes", "xy"]).stdout
    bad = sum(not c["agree"] for c in d["cross_checks"])
    n = len(d["cross_checks"])
    summary = (
        f"{bad} of {n} comparisons disagree beyond both intervals"
        if bad
        else f"all {n} comparisons agree within their intervals"
    )
    assert summary in text and "fitted / wso" in text


NOGPS = SHARED_DATA / "ulog" / "auterion_quad_nogps.ulg"
DRAGFUSION = SHARED_DATA / "ulog" / "auterion_quad_dragfusion.ulg"


@pytest.mark.data
def test_no_replica_wind_from_invalid_velocity_and_disagreements_carry_a_cause() -> None:
    if not NOGPS.is_file() or not DRAGFUSION.is_file():
        pytest.skip(f"{SHARED_DATA} is absent (real third-party logs are not in the repository)")
    res = runner.invoke(app, ["analyse", str(NOGPS), "--json"])
    assert res.exit_code == 0, res.output
    src = {w["name"]: w for w in json.loads(res.stdout)["winds"]}
    assert src["px4_drag"]["wind"] == [None, None, None]
    assert "velocity is invalid" in src["px4_drag"]["missing"]
    res = runner.invoke(app, ["analyse", str(DRAGFUSION), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    for c in d["cross_checks"]:
        if not c["agree"]:
            assert c["likely_causes"] and c["likely_causes"] != ["no cause this log shows"], c
    # the replica replay refuses here (fed 1 in 4 of the fused drag samples) gives no wind to
    # compare either: one set of gates for replay and the cross-checks
    rep = runner.invoke(
        app, ["replay", str(DRAGFUSION), "--d", "0.3,0.3,0", "--estimators", "px4_drag", "--json"]
    )
    est = json.loads(rep.stdout)["estimators"]["px4_drag"]
    src = {w["name"]: w for w in d["winds"]}
    if est.get("refused"):
        assert src["px4_drag"]["wind"] == [None, None, None]
        assert src["px4_drag"]["missing"] == est["refused"]
        assert not any("px4_drag" in (c["a"], c["b"]) for c in d["cross_checks"])
    else:
        assert src["px4_drag"]["wind"][:2] == pytest.approx(est["v_w_hat_mean_last5s"], abs=1.0)


def test_a_source_without_a_number_is_not_compared() -> None:
    """A NaN on either side (a replica that fused nothing) gives no verdict, never
    'disagree by nan'."""
    a = WindSource("a", (1.0, math.nan, None), (0.2, 0.2, None), "a")
    b = WindSource("b", (1.1, 2.0, None), (0.2, 0.2, None), "b")
    got = compare_winds([a, b])
    assert [c.component for c in got] == ["x"] and got[0].agree
