"""The checked what-if: a log flown on a plant the nominal model does not describe (D 1.5x the
controller's, 40 ms of mocap latency). With the nominal model the re-flight of the log's own
method misses the logged RMSE and nothing is ranked; with D identified on the log it matches,
and its predictions for every method match what the true plant gives them."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.identify import identify
from quadlog.io import write_parquet
from quadlog.model.flightlog import FlightLog
from quadlog.replay import gains_from_vehicle, replay, what_if
from quadlog.sim import Scenario, load_scenario, simulate

METHODS = ["baseline", "compensation", "drag_utilization", "adaptive", "faessler"]
SEEDS = (0, 1, 2)
DURATION = 15.0


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))


def _true_plant() -> tuple[Scenario, np.ndarray]:
    sc = load_scenario("test1")
    nominal = sc.vehicle.drag_d.copy()
    plant = dataclasses.replace(
        sc,
        vehicle=dataclasses.replace(sc.vehicle, drag_d=1.5 * nominal),
        sensors=dataclasses.replace(sc.sensors, mocap_latency=0.04),
    )
    return plant, nominal


@pytest.fixture(scope="module")
def flown() -> tuple[FlightLog, Scenario, np.ndarray]:
    """Test #1 flown with drag-utilization on the heavier-drag plant, its controllers on the
    nominal D (as the paper's were, if its fitted D was low)."""
    plant, nominal = _true_plant()
    log = simulate(plant, "drag_utilization", seed=7, duration=DURATION, controller_d=nominal).log
    return log, plant, nominal


def _what_if(log: FlightLog, d: np.ndarray) -> dict[str, object]:
    wso = replay(log, d, gains_from_vehicle("6inch"), estimators=["wso"], methods=[]).summary.wso
    return what_if(log, d, "6inch", mass=None, wind=wso, methods=METHODS, seeds=SEEDS).to_dict()


def test_the_nominal_model_is_caught_and_ranks_nothing(
    flown: tuple[FlightLog, Scenario, np.ndarray],
) -> None:
    log, _, nominal = flown
    out = _what_if(log, nominal)
    c = out["check"]
    assert isinstance(c, dict)
    assert c["method"] == "drag_utilization" and c["method_from"] == "the log's metadata"
    assert c["controller_d"] == pytest.approx(nominal.tolist())  # from the log's metadata
    logged, pred = c["logged_rmse_m"], c["predicted_rmse_m"]
    # the nominal plant has a third less drag than the true one: it predicts too little error
    assert pred < logged and c["relative_error"] < -c["tolerance"]
    assert c["within_tolerance"] is False
    assert out["ranked"] is False and out["table"] is None and out["best"] is None
    reason = out["reason"]
    assert isinstance(reason, str)
    assert f"the re-flight's RMSE is {pred:.4f} m against the logged {logged:.4f} m" in reason
    assert reason.endswith("the prediction cannot be trusted")
    # the shortfall is in the lap band, where the unmodelled drag acts (0.35 Hz)
    lap = c["error_spectrum"][1]
    assert lap["band_hz"] == [0.1, 1.0] and lap["ratio"] < 1.0 - c["tolerance"]


def test_the_identified_model_passes_the_check_and_predicts_the_true_plant(
    flown: tuple[FlightLog, Scenario, np.ndarray],
) -> None:
    log, plant, _ = flown
    d = np.clip(np.asarray(identify([log]).to_dict()["d"], dtype=float), 0.0, None)
    assert d[:2] == pytest.approx(plant.vehicle.drag_d[:2], rel=0.03)
    out = _what_if(log, d)
    c = out["check"]
    assert isinstance(c, dict)
    assert abs(c["relative_error"]) <= c["tolerance"] and c["within_tolerance"] is True
    assert out["ranked"] is True and out["reason"] is None
    rows = out["table"]
    assert isinstance(rows, list) and {r["method"] for r in rows} == set(METHODS)
    assert [r["rmse_m"] for r in rows] == sorted(r["rmse_m"] for r in rows)
    assert out["best"] == rows[0]["method"]
    # what every method would really do on the true plant with the calibrated D: each
    # prediction lies within the stated tolerance of it
    for r in rows:
        truth = [
            simulate(plant, r["method"], seed=s, duration=DURATION, controller_d=d) for s in SEEDS
        ]
        start = 0.3 * (DURATION - 0.01)
        real = float(
            np.median(
                [
                    np.sqrt(
                        np.mean(np.sum((t.log.vec("p_d") - t.log.p)[t.log.t >= start] ** 2, axis=1))
                    )
                    for t in truth
                ]
            )
        )
        assert r["rmse_m"] == pytest.approx(real, rel=c["tolerance"]), r["method"]
    said = out["assumptions"]
    assert isinstance(said, list)
    assert any("check first: drag_utilization" in a for a in said)
    assert any("40 ms latency" in a for a in said)  # the log's own sensors


def test_cli_refuses_to_rank_on_the_nominal_model_and_ranks_on_the_identified_one(
    flown: tuple[FlightLog, Scenario, np.ndarray], tmp_path: Path
) -> None:
    log, _, nominal = flown
    p = tmp_path / "flight.parquet"
    write_parquet(log, p)
    d_arg = ",".join(f"{x:g}" for x in nominal)
    run = CliRunner().invoke(
        app,
        ["replay", str(p), "--d", d_arg, "--closed-loop", "--methods", "baseline,drag_utilization"],
    )
    assert run.exit_code == 0, run.output
    assert "no ranking: the re-flight's RMSE is" in run.stderr
    assert "closed-loop what-if (simulated)" not in run.output
    js = CliRunner().invoke(
        app, ["replay", str(p), "--d", d_arg, "--closed-loop", "--json", "--tolerance", "0.9"]
    )
    assert js.exit_code == 0, js.output
    wide = json.loads(js.stdout)["closed_loop"]
    assert wide["check"]["tolerance"] == 0.9 and wide["ranked"] is True  # a looser tolerance
    drag = tmp_path / "drag.toml"
    ident = CliRunner().invoke(app, ["identify", str(p), "-o", str(drag)])
    assert ident.exit_code == 0, ident.output
    js = CliRunner().invoke(
        app,
        [
            "replay",
            str(p),
            "--drag",
            str(drag),
            "--closed-loop",
            "--json",
            "--methods",
            "baseline,drag_utilization",
        ],
    )
    assert js.exit_code == 0, js.output
    cl = json.loads(js.stdout)["closed_loop"]
    assert cl["ranked"] is True and cl["best"] == "drag_utilization"
    assert abs(cl["check"]["relative_error"]) <= 0.3
    bad = CliRunner().invoke(app, ["replay", str(p), "--closed-loop", "--tolerance", "0"])
    assert bad.exit_code == 2 and "--tolerance" in bad.stderr


def test_a_diverging_adaptive_d_hat_is_flagged(tmp_path: Path) -> None:
    """Replayed with a prior D twenty times too small, the adaptive law climbs past 5x that
    prior (it integrates the drag the prior leaves out): diverged, with the axes named; with
    the true D it stays inside and is not flagged."""
    sc = load_scenario("test1")
    log = simulate(sc, "adaptive", seed=0, duration=15.0).log
    g = gains_from_vehicle("6inch")
    small = sc.vehicle.drag_d / 20.0
    est = replay(log, small, g, estimators=["adaptive"], methods=[]).summary
    a = est.estimators["adaptive"]
    assert a.to_dict()["diverged"] is True and a.to_dict()["diverged_axes"] == ["d1", "d2"]
    assert a.to_dict()["plausible_max"] == pytest.approx((5 * small[[0, 1, 0]]).tolist())
    assert any("adaptive: d_hat diverged" in w for w in est.warnings)
    ok = replay(log, sc.vehicle.drag_d, g, estimators=["adaptive"], methods=[]).summary
    assert ok.estimators["adaptive"].to_dict()["diverged"] is False
    assert not any("diverged" in w for w in ok.warnings)
    p = tmp_path / "a.parquet"
    write_parquet(log, p)
    d_arg = ",".join(f"{x:g}" for x in small)
    res = CliRunner().invoke(app, ["replay", str(p), "--d", d_arg, "--estimators", "adaptive"])
    assert res.exit_code == 0 and "DIVERGED (d1, d2)" in res.stdout
    res = CliRunner().invoke(app, ["replay", str(p), "--d", d_arg, "--d-hat-bound", "1"])
    assert res.exit_code == 2 and "--d-hat-bound" in res.stderr


def test_winds_the_flight_cannot_tell_never_reach_the_simulator() -> None:
    """In hover with d3 = 0 the vertical wind is unobservable: zeroed, and said so; a
    component beyond identify's physical bounds (not determined) is zeroed with its figure."""
    from quadlog.replay import wind_for_simulator
    from quadlog.replay.results import WindEstimate

    sc = load_scenario("hover")
    g = gains_from_vehicle("5inch")
    # 12 s: the last-5 s window starts 7 s in, before the WSO's 8.9 s time constant: its
    # horizontal wind is not determined (not settled), and the simulator gets none of it
    short = simulate(sc, "wso", seed=0, duration=12.0).log
    early = replay(short, sc.vehicle.drag_d, g, estimators=["wso"]).summary.wso
    assert early is not None and early.v_w_hat_mean_last5s == [None, None, None]
    assert early.not_determined is not None and "not settled" in early.not_determined["wind_x"]
    used, zeroed = wind_for_simulator(early)
    assert used == [0.0, 0.0, 0.0] and [z["axis"] for z in zeroed] == ["x", "y", "z"]
    log = simulate(sc, "wso", seed=0, duration=30.0).log
    est = replay(log, sc.vehicle.drag_d, g, estimators=["wso"]).summary
    assert est.wso is not None
    used, zeroed = wind_for_simulator(est.wso)
    assert used[2] == 0.0 and used[:2] == est.wso.v_w_hat_mean_last5s[:2]
    assert zeroed == [
        {"axis": "z", "reason": "unobservable (d3 = 0: vertical wind exerts no modelled force)"}
    ]
    odd = dataclasses.replace(
        est.wso,
        v_w_hat_mean_last5s=[None, est.wso.v_w_hat_mean_last5s[1], None],
        v_w_hat_mean_last5s_raw=[31.0, *est.wso.v_w_hat_mean_last5s_raw[1:]],
    )
    assert isinstance(odd, WindEstimate)
    used, zeroed = wind_for_simulator(odd)
    assert used[0] == 0.0 and zeroed[0]["axis"] == "x"
    assert "not determined: the observer's 31.00 m/s" in zeroed[0]["reason"]
    out = what_if(
        log, sc.vehicle.drag_d, "5inch", mass=None, wind=est.wso, methods=["wso"]
    ).to_dict()
    assert out["wind"]["used_m_s"][2] == 0.0 and out["wind"]["zeroed"][0]["axis"] == "z"
    assert any("z unobservable (d3 = 0" in a for a in out["assumptions"])
