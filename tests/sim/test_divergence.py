"""Runs that fail are caught (time and cause, in the run, its log, `sim`, `run`, the what-if), and
the complementary filter has no latency cliff."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import read_log
from quadlog.report.rmse import RmseRow, table_from_rows
from quadlog.sim import load_scenario, simulate
from quadlog.sim.scenario import Limits
from tests.paths import REPO

ROOT = REPO


@pytest.fixture
def unstable(tmp_path: Path) -> Path:
    """Test #1 on a 6-inch whose motors lag by 0.3 s (instead of 35 ms): the attitude loop is
    unstable, the vehicle flips within about a second."""
    veh = (ROOT / "datasets" / "vehicles" / "6inch.toml").read_text()
    assert "motor_time_constant = 0.035" in veh
    vpath = tmp_path / "laggy.toml"
    vpath.write_text(veh.replace("motor_time_constant = 0.035", "motor_time_constant = 0.3"))
    sc = (ROOT / "datasets" / "scenarios" / "test1.toml").read_text()
    for old, new in (
        ('id = "test1"', 'id = "unstable"'),
        ('vehicle = "6inch"', f"vehicle = '{vpath}'"),
        ("duration = 30.0", "duration = 4.0"),
        ("metric_start = 10.0", "metric_start = 1.0"),
    ):
        assert old in sc
        sc = sc.replace(old, new)
    p = tmp_path / "unstable.toml"
    p.write_text(sc)
    return p


def test_an_unstable_run_ends_diverged_with_time_and_cause(unstable: Path) -> None:
    sc = load_scenario(str(unstable))
    run = simulate(sc, "baseline", seed=0)
    assert run.diverged and run.diverged_at is not None
    assert 0.0 < run.diverged_at < 4.0
    assert run.divergence_cause == "tilt beyond 90 deg"
    # the log ends at the tick where the bound was left, and its last attitude is past it
    assert run.log.t[-1] == pytest.approx(run.diverged_at)
    qx, qy = run.log["q_true_x"][-1], run.log["q_true_y"][-1]
    assert 1.0 - 2.0 * (qx**2 + qy**2) < 0.0  # R33 < 0: b3 points up
    s = run.summary()
    assert s["rmse_m"] is None and "diverged at t =" in s["rmse_reason"]
    assert run.log.meta.extra["diverged_at_s"] == run.diverged_at


def test_a_tighter_bound_catches_the_same_run_earlier(unstable: Path) -> None:
    sc = load_scenario(str(unstable))
    wide = simulate(sc, "baseline", seed=0)
    tight = simulate(dataclasses.replace(sc, limits=Limits(tilt=30.0)), "baseline", seed=0)
    assert tight.divergence_cause == "tilt beyond 30 deg"
    assert tight.diverged_at is not None and wide.diverged_at is not None
    assert tight.diverged_at < wide.diverged_at


def test_a_stable_run_is_not_cut(tmp_path: Path) -> None:
    run = simulate(load_scenario("test1"), "drag_utilization", seed=0, duration=3.0)
    assert not run.diverged and run.diverged_at is None and len(run.log) == 300


def test_sim_reports_the_divergence(unstable: Path, tmp_path: Path) -> None:
    out = tmp_path / "u.parquet"
    res = CliRunner().invoke(app, ["sim", str(unstable), "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["diverged"] is True and d["rmse_m"] is None
    assert 0.0 < d["diverged_at_s"] < 4.0 and d["divergence_cause"] == "tilt beyond 90 deg"
    ex = read_log(out).meta.extra  # the written log says so too
    assert ex["diverged"] is True and ex["diverged_at_s"] == d["diverged_at_s"]
    assert ex["divergence_cause"] == d["divergence_cause"]
    res = CliRunner().invoke(app, ["sim", str(unstable), "-o", str(tmp_path / "u2.mcap")])
    assert res.exit_code == 0
    assert f"diverged at t = {d['diverged_at_s']:.2f} s" in res.output
    assert read_log(tmp_path / "u2.mcap").meta.extra["divergence_cause"] == "tilt beyond 90 deg"


def test_run_counts_and_excludes_diverged_runs(unstable: Path, tmp_path: Path) -> None:
    p = tmp_path / "p.toml"
    p.write_text(
        f"[[tests]]\nscenario = '{unstable}'\nmethods = ['baseline', 'faessler']\nseeds = [0]\n"
    )
    res = CliRunner().invoke(app, ["run", str(p), "-o", str(tmp_path / "out"), "--json"])
    assert res.exit_code == 0, res.output
    s = json.loads(res.stdout)
    assert {(d["method"], d["divergence_cause"]) for d in s["diverged"]} == {
        ("baseline", "tilt beyond 90 deg"),
        ("faessler", "tilt beyond 90 deg"),
    }
    assert all(0.0 < d["diverged_at_s"] < 4.0 for d in s["diverged"])
    table = json.loads((tmp_path / "out" / "tables" / "rmse.json").read_text())
    g = table["groups"][0]
    assert g["median_rmse_m"] == {} and g["diverged"] == {"baseline": 1, "faessler": 1}
    assert all(r["rmse_m"] is None and r["diverged_at_s"] < 1.0 for r in table["logs"])
    assert all(r["raw_rmse_m"] is None for r in table["logs"])  # it ended before the window
    assert "diverged" in (tmp_path / "out" / "report.html").read_text()


def test_rmse_table_leaves_diverged_runs_out_of_the_median() -> None:
    def row(m: str, mu: float | None, seed: int) -> RmseRow:
        return RmseRow(f"{m}{seed}", "s", None, m, seed, mu, "true", 0.0, 4.0, mu is None)

    rows = [row("a", 0.1, 0), row("a", 0.3, 1), row("a", None, 2), row("b", 0.2, 0)]
    g = table_from_rows(rows, proposed="b").groups[0]
    assert g.median_rmse_m == {"a": pytest.approx(0.2), "b": 0.2}
    assert g.runs == {"a": 2, "b": 1} and g.diverged == {"a": 1, "b": 0}


def test_what_if_whose_re_flight_diverges_ranks_nothing(unstable: Path) -> None:
    """The check comes first: the log's own method (baseline) re-flown on the unstable
    vehicle model flips on every seed, so no method is flown, ranked or named best."""
    from quadlog.replay import what_if

    log = simulate(load_scenario("test1"), "baseline", seed=0, duration=4.0).log
    sc = load_scenario(str(unstable))
    out = what_if(
        log,
        np.array([0.32, 0.31, 0.0]),
        sc.vehicle.source,
        mass=None,
        wind=[0.0, 0.0, None],
        methods=["baseline", "drag_utilization"],
        seeds=(0, 1),
    ).to_dict()
    assert out["best"] is None and out["table"] is None and out["ranked"] is False
    c = out["check"]
    assert c["method"] == "baseline" and c["predicted_rmse_m"] is None
    assert c["predicted_runs_m"] == [None, None] and out["diverged_runs"] == 2
    assert [d["cause"] for d in c["divergences"]] == ["tilt beyond 90 deg"] * 2
    assert "diverged on every seed" in out["reason"] and "cannot be trusted" in out["reason"]
    assert out["wind"]["zeroed"] == [{"axis": "z", "reason": "not given (None): set to 0"}]


@pytest.mark.parametrize("latency", [0.06, 0.1, 0.15])
def test_complementary_filter_flies_test1_at_long_latencies(latency: float) -> None:
    """Before the correction was carried over the latency, 55 ms flew and 60 ms blew up (an
    estimate error of about 1e28). Now the estimate's error stays at the IMU's drift over the
    latency, and the RMSE grows smoothly."""
    sc = load_scenario("test1")
    dur = 14.0
    ref = simulate(sc, "drag_utilization", seed=0, duration=dur)
    late = dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, mocap_latency=latency))
    run = simulate(late, "drag_utilization", seed=0, duration=dur)
    assert not run.diverged and len(run.log) == 1400
    est_err = np.linalg.norm(run.log.p - run.log.vec("p_true"), axis=1)
    assert np.max(est_err) < 0.02  # m: centimetre-level at 150 ms, as at 20 ms
    assert ref.rmse < run.rmse < 1.6 * ref.rmse
