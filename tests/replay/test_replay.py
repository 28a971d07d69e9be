"""Replay: the simulator's own observer states, constant wind in hover, real-log comparison."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import write_parquet
from quadlog.model.flightlog import FlightLog
from quadlog.replay import ReplayError, gains_from_vehicle, replay
from quadlog.sim import load_scenario, simulate
from tests.paths import SHARED_DATA

DATA = SHARED_DATA


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))


@pytest.mark.parametrize(
    ("scenario", "method", "col", "logged"),
    [
        ("hover", "wso", "v_w_hat", "v_w_hat"),
        ("test3", "du_do", "dist_hat_du_do", "dist_hat"),
        ("test1", "do", "dist_hat_do", "dist_hat"),
    ],
)
def test_replay_reproduces_the_simulators_observer_states(
    scenario: str, method: str, col: str, logged: str
) -> None:
    sc = load_scenario(scenario)
    lg = simulate(sc, method, seed=3, duration=8.0).log
    # the simulator's observer saw the commanded thrust: replay it on the same input
    r = replay(lg, sc.vehicle.drag_d, gains_from_vehicle(sc.vehicle.name), thrust_source="command")
    for c in "xyz":
        np.testing.assert_allclose(r.columns[f"{col}_{c}"], lg[f"{logged}_{c}"], atol=1e-9, rtol=0)
        np.testing.assert_allclose(
            r.columns[f"f_des_{method}_{c}"], lg[f"f_des_{c}"], atol=1e-9, rtol=0
        )


def test_adaptive_replay_reproduces_d_hat() -> None:
    sc = load_scenario("test1")
    lg = simulate(sc, "adaptive", seed=0, duration=8.0).log
    r = replay(lg, sc.vehicle.drag_d, gains_from_vehicle("6inch"))
    for i in (1, 2, 3):
        np.testing.assert_allclose(r.columns[f"d_hat_{i}"], lg[f"d_hat_{i}"], atol=1e-9, rtol=0)


def test_hover_in_constant_wind_observable_axes_within_5_percent() -> None:
    sc = load_scenario("hover")
    lg = simulate(sc, "drag_utilization", seed=1).log  # the WSO did not fly: pure replay
    r = replay(lg, sc.vehicle.drag_d, gains_from_vehicle("5inch"), estimators=["wso"])
    w = r.to_dict()["estimators"]["wso"]
    est = w["v_w_hat_mean_last5s"]
    assert abs(est[0] / 2.0 - 1) < 0.05 and abs(est[1] / -1.0 - 1) < 0.05
    assert est[2] is None  # d3 = 0: vertical wind unobservable, not a number
    assert w["observable"]["body"] == [True, True, False]
    assert any("unobservable" in n for n in w["observable"]["notes"])
    assert w["gain_condition"]["holds"] is False and "cannot hold" in w["gain_condition"]["reason"]
    assert w["gain_condition"]["on_axes_with_drag"]["holds"] is True
    assert w["time_constant_s"][0] == pytest.approx(1 / (0.4 * 0.28))


def test_bad_input_says_what_can_still_run(tmp_path: Path) -> None:
    sc = load_scenario("hover")
    lg = simulate(sc, "baseline", seed=0, duration=3.0).log
    keep = {
        k: lg[k] for k in lg.columns if k != "thrust" and not k.startswith(("rotor_speed", "acc_"))
    }
    with pytest.raises(
        ReplayError, match=r"no thrust channel .* only the desired forces and the adaptive law"
    ):
        replay(FlightLog(keep, lg.meta), sc.vehicle.drag_d, gains_from_vehicle("5inch"))
    nosp = {k: lg[k] for k in lg.columns if not k.startswith(("p_d", "v_d", "a_d"))}
    r = replay(FlightLog(nosp, lg.meta), sc.vehicle.drag_d, gains_from_vehicle("5inch"))
    assert "adaptive" not in r.to_dict()["estimators"] and "wso" in r.to_dict()["estimators"]
    assert any("no setpoints" in w for w in r.to_dict()["warnings"])
    p = tmp_path / "h.parquet"
    write_parquet(lg, p)
    runner = CliRunner()
    res = runner.invoke(app, ["replay", str(p), "--d", "0.3,0.3"])
    assert res.exit_code == 2 and "D has 3 diagonal entries" in res.stderr
    res = runner.invoke(app, ["replay", str(p), "--d", "0.3,-0.3,0"])
    assert res.exit_code == 2 and "from 0 to 10 1/s, got [0.3, -0.3, 0.0]" in res.stderr
    out = tmp_path / "r.parquet"
    res = runner.invoke(app, ["replay", str(p), "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["d"] == [0.28, 0.26, 0.0] and out.is_file()


@pytest.mark.data
def test_wso_beside_the_autopilots_wind_estimate(tmp_path: Path) -> None:
    path = DATA / "ulog" / "auterion_quad_dragfusion.ulg"
    out = tmp_path / "r.parquet"
    res = CliRunner().invoke(
        app,
        ["replay", str(path), "--d", "0.3,0.3,0", "--preset", "5inch", "-o", str(out), "--json"],
    )
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    ap = d["estimators"]["wso"]["autopilot_wind"]
    assert ap["autopilot_mean"][0] == pytest.approx(-0.5, abs=0.3)  # manifest: N -0.51, E -1.72
    assert ap["autopilot_mean"][1] == pytest.approx(-1.7, abs=0.3)
    assert len(ap["mean_difference"]) == 2 and len(ap["rms_difference"]) == 2
    from quadlog.io import read_log

    back = read_log(out)
    assert {"px4_wind_x", "v_w_hat_x", "v_w_hat_y"} <= set(back.columns)


def test_closed_loop_what_if_predicts_the_flight_it_came_from() -> None:
    sc = load_scenario("test1")
    seeds = (0, 1, 2)
    actual = float(np.median([simulate(sc, "baseline", seed=s).rmse for s in seeds]))
    lg = simulate(sc, "baseline", seed=0).log
    from quadlog.replay import what_if

    res = what_if(
        lg,
        sc.vehicle.drag_d,
        "6inch",
        mass=None,
        wind=[0.0, 0.0, 0.0],
        methods=["baseline", "drag_utilization"],
        seeds=seeds,
    ).to_dict()
    rows = {r["method"]: r for r in res["table"]}
    # same vehicle model, the reference re-sampled from the log: the same RMSE within 15 %
    # (the what-if's metric window is the first 30 % cut instead of 10 s, so not identical)
    assert rows["baseline"]["rmse_m"] == pytest.approx(actual, rel=0.15)
    assert rows["drag_utilization"]["rmse_m"] < rows["baseline"]["rmse_m"]
    assert res["best"] == "drag_utilization"
    assert any("constant wind" in a for a in res["assumptions"])


def test_closed_loop_cli(tmp_path: Path) -> None:
    sc = load_scenario("test3")
    p = tmp_path / "t3.parquet"
    write_parquet(simulate(sc, "drag_utilization", seed=0, duration=20.0).log, p)
    res = CliRunner().invoke(
        app, ["replay", str(p), "--closed-loop", "--methods", "drag_utilization,wso", "--json"]
    )
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    table = {r["method"]: r["rmse_m"] for r in d["closed_loop"]["table"]}
    assert table["wso"] < table["drag_utilization"]  # in the estimated wind, the WSO helps
    res = CliRunner().invoke(app, ["replay", str(p), "--closed-loop", "--estimators", "do"])
    assert res.exit_code == 2 and "include wso" in res.stderr


def test_plot_delegates_to_the_report_layer(tmp_path: Path) -> None:
    sc = load_scenario("hover")
    lg = simulate(sc, "drag_utilization", seed=0, duration=10.0).log
    r = replay(lg, sc.vehicle.drag_d, gains_from_vehicle("5inch"))
    fig = r.plot()
    axes = fig.get_axes()
    assert len(axes) == 4  # wso, adaptive, do, du_do
    labels = [ln.get_label() for ln in axes[0].get_lines()]
    assert labels == ["WSO x", "WSO y"]  # the unobservable vertical wind is not drawn
    out = tmp_path / "replay.png"
    fig.savefig(out)
    assert out.stat().st_size > 10_000
    assert "t" in r.to_frame().columns and len(r.to_frame()) == len(lg)


def test_wso_start_up_transient_is_quantified_and_warned_about() -> None:
    """The WSO starts at zero and its error decays as exp(-t / tau), tau = 1 / (l_wso d): a
    30 s flight's last-5 s mean still misses a part of the wind that these bounds predict."""
    import math

    sc = load_scenario("excitation-wind")
    g = gains_from_vehicle("5inch")
    short = simulate(sc, "drag_utilization", seed=0, duration=30.0).log
    w = replay(short, [0.28, 0.26, 0.0], g, estimators=["wso"], methods=[]).to_dict()
    wso = w["estimators"]["wso"]
    taus = wso["time_constant_s"]
    assert taus[:2] == pytest.approx([1 / (0.4 * 0.28), 1 / (0.4 * 0.26)])
    into = short.t[short.t >= short.t[-1] - 5.0][0] - short.t[0]  # where the last-5 s mean starts
    assert wso["unsettled_fraction"] == pytest.approx(math.exp(-into / taus[1]), rel=1e-9)
    for i in (0, 1):
        missing = 1 - wso["v_w_hat_mean_last5s"][i] / sc.wind_base[i]
        assert math.exp(-30.0 / taus[i]) < missing < math.exp(-25.0 / taus[i])  # window 25-30 s
    assert any(x.startswith("WSO not settled") and "7 %" in x for x in w["warnings"])
    assert wso["convergence_time_s"][:2] == [None, None]  # 7 % off: not converged, no time
    long = simulate(sc, "drag_utilization", seed=0, duration=90.0).log
    summ = replay(long, [0.28, 0.26, 0.0], g, estimators=["wso"], methods=[]).summary
    assert not any("not settled" in x for x in summ.warnings)
    w = summ.to_dict()
    est = w["estimators"]["wso"]["v_w_hat_mean_last5s"]
    np.testing.assert_allclose(est[:2], sc.wind_base[:2], atol=0.01)
    conv = w["estimators"]["wso"]["convergence_time_s"]
    assert all(20 < c < 60 for c in conv[:2])  # 5 % of the final value: about 3 tau = 27-29 s


def test_typed_summary_and_its_json_say_the_same() -> None:
    """The summary is read by attribute; its to_dict() is the --json contract."""
    import json

    from quadlog.replay.results import AdaptiveEstimate, DisturbanceEstimate, WindEstimate

    sc = load_scenario("excitation-wind")
    lg = simulate(sc, "wso", seed=0, duration=8.0).log
    res = replay(lg, [0.28, 0.26, 0.0], gains_from_vehicle("5inch"))
    summ = res.summary
    d = json.loads(json.dumps(res.to_dict()))
    assert isinstance(summ.estimators["wso"], WindEstimate) and summ.wso is not None
    assert isinstance(summ.estimators["adaptive"], AdaptiveEstimate)
    assert isinstance(summ.estimators["do"], DisturbanceEstimate)
    assert d["estimators"]["wso"]["v_w_hat_mean_last5s"] == summ.wso.v_w_hat_mean_last5s
    assert d["estimators"]["adaptive"]["d_hat_final"] == summ.estimators["adaptive"].d_hat_final
    gc = d["estimators"]["wso"]["gain_condition"]
    # d3 = 0: Theorem 1 cannot hold, and the JSON says why, with the axes that have drag
    assert gc["holds"] is False and "d_i = 0" in gc["reason"] and "on_axes_with_drag" in gc
    assert "required_min_L" not in gc and "autopilot_wind" not in d["estimators"]["wso"]
    assert set(d["methods"]) == set(summ.methods) and d["n_samples"] == len(lg)


@pytest.mark.data
def test_an_adaptive_d_hat_outside_rotor_drag_is_not_reported() -> None:
    """On a real PX4 flight the adaptive law integrates the tracking error PX4's controller
    left and runs past any rotor drag (27 1/s on x): null with the reason, not a number."""
    from quadlog.conventions import MAX_DRAG_D
    from quadlog.io import open_log
    from quadlog.replay.results import AdaptiveEstimate

    lg = open_log(DATA / "ulog" / "auterion_quad_dragfusion.ulg")
    res = replay(lg, [0.3, 0.3, 0.0], gains_from_vehicle("5inch"))
    ad = res.summary.estimators["adaptive"]
    assert isinstance(ad, AdaptiveEstimate)
    raw = ad.d_hat_final_raw
    for j in range(3):
        if 0.0 <= raw[j] <= MAX_DRAG_D:
            assert ad.d_hat_final[j] == raw[j]
        else:
            assert ad.d_hat_final[j] is None and ad.convergence_time_s[j] is None
    assert any(not 0.0 <= x <= MAX_DRAG_D for x in raw)  # the case this guards
    assert any(w.startswith("adaptive: d_hat left the range") for w in res.summary.warnings)


def test_a_wso_wind_beyond_the_physical_bounds_is_not_determined() -> None:
    """A velocity biased by 40 m/s makes the observer explain it as wind: a horizontal wind
    no vehicle flies in (identify's 25 m/s bound) is null, its figure kept under ``_raw`` and
    the reason said; the vertical component, inside its bound, stays."""
    from quadlog.model.flightlog import FlightLog
    from quadlog.replay import gains_from_spec
    from quadlog.replay import replay as run_replay
    from quadlog.sim import load_scenario, simulate

    lg = simulate(load_scenario("test3"), "wso", seed=0, duration=20.0).log
    d = lg.meta.true_d
    assert d is not None
    good = run_replay(lg, d, gains_from_spec("5inch"), estimators=["wso"], methods=[])
    assert good.summary.wso is not None
    assert all(x is not None for x in good.summary.wso.v_w_hat_mean_last5s[:2])
    cols = {c: lg[c].copy() for c in lg.columns}
    cols["v_x"] = cols["v_x"] + 40.0
    res = run_replay(
        FlightLog(cols, lg.meta), d, gains_from_spec("5inch"), estimators=["wso"], methods=[]
    )
    w = res.summary.wso
    assert w is not None
    assert w.v_w_hat_mean_last5s[:2] == [None, None]
    assert w.v_w_hat_mean_last5s_raw[0] > 25.0
    assert w.v_w_hat_mean_last5s[2] == w.v_w_hat_mean_last5s_raw[2]
    said = [x for x in res.summary.warnings if "not determined" in x]
    assert len(said) == 2 and all("physical bound (25 m/s)" in x for x in said)
