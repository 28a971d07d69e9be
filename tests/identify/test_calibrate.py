"""``identify --known-wind`` (quadlog.identify.calibrate) on simulated flights: the rotor form
fed by motor commands when a log has no rotor speeds, and the airspeed-dependent thrust map
(``--thrust-map airspeed``), through the library and the command line."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from quadlog.identify import IdentifyError, IdentifyOptions
from quadlog.identify.calibrate import calibrate, wind_with_model
from quadlog.identify.dragfile import read_drag_model
from quadlog.io import write_log
from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate
from quadlog.sim.scenario import Scenario
from tests.identify.cli import one_line_error, replayed_wso, run

OPTS = IdentifyOptions(thrust_source="thrust")  # z axis through the normalised-thrust map


def _without(lg: FlightLog, prefix: str) -> FlightLog:
    return FlightLog({c: lg[c] for c in lg.columns if not c.startswith(prefix)}, lg.meta, lg.source)


def _fly(sc: Scenario, wind: float, seed: int) -> FlightLog:
    sc = dataclasses.replace(sc, wind_base=np.array([wind, 0.0, 0.0, 0.0, 0.0]))
    return simulate(sc, "drag_utilization", seed=seed, duration=25.0).log


@pytest.fixture(scope="module")
def rotor_scenario(tmp_path_factory: pytest.TempPathFactory) -> Scenario:
    """The study's vehicle with linear rotor drag that truly scales with the rotor-speed sum
    (``D sum(w) / (4 w_hover)``, no bluff-body term), climbing and sinking 1.5 m every 4 s so
    that the rotor-speed sum varies by about +-20 %; the log holds motor commands beside the
    rotor speeds."""
    text = load_scenario("wind-study").toml_text
    assert "height_amplitude = 0.5" in text and "height_period = 8.0" in text
    text = text.replace("height_amplitude = 0.5", "height_amplitude = 1.5")
    text = text.replace("height_period = 8.0", "height_period = 4.0")
    p = tmp_path_factory.mktemp("sc") / "rotor-commands.toml"
    p.write_text(text.replace('id = "wind-study"', 'id = "rotor-commands"'))
    sc = load_scenario(str(p))
    veh = dataclasses.replace(
        sc.vehicle, drag_rotor_speed_dependent=True, drag_quadratic=np.zeros(3), motor_log="both"
    )
    return dataclasses.replace(sc, vehicle=veh)


@pytest.fixture(scope="module")
def rotor_logs(rotor_scenario: Scenario) -> list[FlightLog]:
    return [_fly(rotor_scenario, w, 30 + i) for i, w in enumerate((0.0, 8.0, 4.0))]


def test_sim_logs_motor_commands_as_relative_thrust(
    rotor_scenario: Scenario, rotor_logs: list[FlightLog]
) -> None:
    veh = rotor_scenario.vehicle
    lg = rotor_logs[0]
    for i in range(1, 5):
        assert np.array_equal(lg[f"motor_command_{i}"], (lg[f"rotor_speed_{i}"] / 1200.0) ** 2)
    s = sum(lg[f"rotor_speed_{i}"] for i in range(1, 5)) / (4 * veh.hover_speed)
    assert np.percentile(s, 95) - np.percentile(s, 5) > 0.2  # the scale is exercised


def test_rotor_form_from_motor_commands_recovers_d(
    rotor_scenario: Scenario, rotor_logs: list[FlightLog]
) -> None:
    """Calibrated on the calm and the 8 m/s flight from motor commands alone (rotor speeds
    removed). The fit gives d at ``rotor_ref`` (the median command-derived sum); at the
    simulator's reference, the hover speed, it is ``d (4 w_hover / w_max) / rotor_ref``.

    Tolerance 1 %: the fit's own standard deviations are 0.2 % and 0.35 % (0.0005 and 0.0009
    1/s on x and y), and the commands give the very coefficients the rotor speeds give
    (asserted to 1e-9), so the commands add nothing to that noise. The linear form on the
    same flights misses by more on both axes: the rotor-speed scaling is what recovers d."""
    veh = rotor_scenario.vehicle
    opts = dataclasses.replace(OPTS, model="rotor")
    cmd = [_without(lg, "rotor_speed_") for lg in rotor_logs]
    cal = calibrate(cmd[:2], opts, [[0, 0, 0], [8, 0, 0]])
    m = cal.model
    assert m.rotor_input == "motor_commands" and m.rotor_ref is not None
    src = cal.to_dict()["rotor_input"]
    assert src.startswith("motor commands via sqrt((1 - f) x + f x^2) per motor, f = 0")
    assert any("the rotor form's input is motor commands" in w for w in cal.warnings)
    d_hover = m.d[:2] * (4 * veh.hover_speed / veh.rotor_max_speed) / m.rotor_ref
    assert d_hover == pytest.approx([0.25, 0.25], rel=0.01)
    by_speed = calibrate(rotor_logs[:2], opts, [[0, 0, 0], [8, 0, 0]])
    assert by_speed.rotor_source == "rotor speeds"
    assert m.d == pytest.approx(by_speed.model.d, rel=1e-9)
    lin = calibrate(cmd[:2], dataclasses.replace(OPTS, model="linear"), [[0, 0, 0], [8, 0, 0]])
    assert np.all(np.abs(lin.model.d[:2] - 0.25) > np.abs(d_hover - 0.25))
    # the wind of the 4 m/s flight with the model held, from its commands; the source said
    mw = wind_with_model([cmd[2]], opts, m, "vehicle.toml", cal.thrust_input)
    out = mw.to_dict()
    assert out["rotor_input"] == src
    assert out["wind"][0] == pytest.approx(4.0, rel=0.05)
    # a model calibrated on commands is not fed rotor speeds
    with pytest.raises(IdentifyError, match="calibrated on motor commands"):
        wind_with_model(
            [_without(rotor_logs[2], "motor_command_")], opts, m, "v.toml", cal.thrust_input
        )


def test_rotor_form_refused_without_rotor_speeds_commands_or_thrust(
    rotor_logs: list[FlightLog], tmp_path: Path
) -> None:
    bare = _without(_without(rotor_logs[0], "rotor_speed_"), "motor_command_")
    bare = _without(bare, "thrust")
    p = tmp_path / "bare.parquet"
    write_log(bare, p)
    res = run("identify", str(p), "--known-wind", "0,0,0", "--model", "rotor")
    one_line_error(res, "bare.parquet", "rotor_speed_", "motor_command_", "thrust", "none")
    res = run(
        "identify",
        str(p),
        "--known-wind",
        "0,0,0",
        "--model",
        "rotor",
        "--thrust-model-factor",
        "1.5",
    )
    one_line_error(res, "--thrust-model-factor", "from 0 to 1")


def test_rotor_form_from_the_thrust_recovers_d(
    rotor_scenario: Scenario, rotor_logs: list[FlightLog]
) -> None:
    """Neither rotor speeds nor commands logged: the rotor form's input is the logged
    (normalised) thrust, ``omega ~ sqrt(T / T_hover)``. At hover the simulator's drag is
    ``D``, so ``d sqrt(T_hover) / rotor_ref`` must be the true 0.25 1/s (``T_hover`` the
    normalised hover thrust, ``m g / f_max`` through the log's 3 % map). Tolerance 3 %: the
    thrust is the command (the rotors lag it by 50 ms) and ``sqrt`` of the collective is the
    rotor-speed sum only while the four rotors share the thrust equally (the attitude
    torques part them); measured 0.2487 and 0.2509 1/s. The linear form on the same flights
    misses by more on its worse axis (0.2416 1/s on y, 3.4 %)."""
    veh = rotor_scenario.vehicle
    bare = [_without(_without(lg, "rotor_speed_"), "motor_command_") for lg in rotor_logs]
    cal = calibrate(bare[:2], dataclasses.replace(OPTS, model="rotor"), [[0, 0, 0], [8, 0, 0]])
    m = cal.model
    assert (m.rotor_input, m.rotor_thrust) == ("thrust", "thrust_normalized")
    assert m.rotor_ref is not None
    t_hover = veh.mass * 9.80665 / (4 * veh.k_f * veh.rotor_max_speed**2) * 1.03
    d_hover = m.d[:2] * np.sqrt(t_hover) / m.rotor_ref
    assert d_hover == pytest.approx([0.25, 0.25], rel=0.03)
    out = cal.to_dict()
    assert out["model"]["rotor_input"] == "thrust"
    assert out["rotor_input"].startswith("thrust (thrust_normalized) via omega ~ sqrt(T / T_hover)")
    assert any("the rotor form's input is the thrust" in w for w in cal.warnings)
    lin = calibrate(bare[:2], dataclasses.replace(OPTS, model="linear"), [[0, 0, 0], [8, 0, 0]])
    assert np.max(np.abs(lin.model.d[:2] - 0.25)) > np.max(np.abs(d_hover - 0.25))
    mw = wind_with_model([bare[2]], OPTS, m, "vehicle.toml", cal.thrust_input).to_dict()
    assert mw["rotor_input"] == out["rotor_input"]
    assert mw["wind"][0] == pytest.approx(4.0, rel=0.05)


def test_cli_rotor_form_from_commands_file_and_replay(
    rotor_logs: list[FlightLog], tmp_path: Path
) -> None:
    paths = []
    for i, lg in enumerate(rotor_logs):
        p = tmp_path / f"c{i}.parquet"
        write_log(_without(lg, "rotor_speed_"), p)
        paths.append(str(p))
    veh = tmp_path / "vehicle.toml"
    res = run(
        "identify",
        paths[0],
        paths[1],
        "--known-wind",
        "0,0,0",
        "--known-wind",
        "8,0,0",
        "--model",
        "rotor",
        "--thrust-source",
        "thrust",
        "-o",
        str(veh),
    )
    assert res.exit_code == 0, res.output
    assert "rotor form fed by motor commands via sqrt((1 - f) x + f x^2)" in res.stdout
    mdl, *_ = read_drag_model(veh, "rotor")
    assert (mdl.rotor_input, mdl.command_factor) == ("motor_commands", 0.0)
    res = run("identify", paths[2], "--drag", str(veh), "--wind", "--thrust-source", "thrust")
    assert res.exit_code == 0, res.output
    assert "rotor form fed by motor commands" in res.stdout
    wso = replayed_wso(paths[2], veh)
    assert wso["v_w_hat_mean_last5s"][0] == pytest.approx(4.0, rel=0.05)


KU = 0.01  # 1/(m/s): the rotors give 12 % more thrust per command at 12 m/s of airspeed


def _ku_logs(ku: float) -> list[FlightLog]:
    sc = load_scenario("wind-study")
    sc = dataclasses.replace(sc, vehicle=dataclasses.replace(sc.vehicle, thrust_airspeed_error=ku))
    return [_fly(sc, w, 20 + i) for i, w in enumerate((0.0, 4.0, 8.0, 12.0))]


@pytest.fixture(scope="module")
def ku_logs() -> dict[float, list[FlightLog]]:
    return {ku: _ku_logs(ku) for ku in (0.0, KU)}


def test_airspeed_thrust_map_recovered_from_the_simulator(
    ku_logs: dict[float, list[FlightLog]],
) -> None:
    """The same flights (seeds) with k_u = 0.01 and with k_u = 0, each calibrated on the calm
    and the 12 m/s flight. On this simulator k_u = 0 fits to -0.0024 1/(m/s), outside its
    own interval: the logged thrust is the commanded collective (as PX4's
    vehicle_thrust_setpoint), which the rotors follow with a 0.05 s lag (the ratio of specific
    force to logged thrust correlates -0.45 with dT/dt / T at 12 m/s), and the airspeed term
    takes up part of it (with the rotor speeds as thrust input the same flights give
    +0.0006). The lag is the same in both runs, so the difference of the two fits is the k_u
    put in. Tolerance 0.002 1/(m/s): twice the fit's standard deviation (0.001)."""
    opts = dataclasses.replace(OPTS, model="quadratic", thrust_map="airspeed")
    ku_fit = {}
    for ku, lgs in ku_logs.items():
        cal = calibrate([lgs[0], lgs[3]], opts, [[0, 0, 0], [12, 0, 0]])
        tm = cal.to_dict()["thrust_map"]
        assert cal.model.thrust_scale is not None and tm["kind"] == "airspeed"
        assert tm["k_u"] == pytest.approx(cal.model.thrust_airspeed / cal.model.thrust_scale)
        lo, hi = tm["k_u_ci95"]
        assert hi - lo < 0.005
        ku_fit[ku] = tm["k_u"]
    assert ku_fit[KU] - ku_fit[0.0] == pytest.approx(KU, abs=0.002)


def test_cli_airspeed_map_calibration_file_wind_and_replay(
    ku_logs: dict[float, list[FlightLog]], tmp_path: Path
) -> None:
    lgs = ku_logs[KU]
    paths = []
    for i, lg in enumerate(lgs):
        p = tmp_path / f"f{i}.parquet"
        write_log(lg, p)
        paths.append(str(p))
    veh = tmp_path / "vehicle.toml"
    common = ("--model", "quadratic", "--thrust-source", "thrust")
    res = run(
        "identify",
        paths[0],
        paths[3],
        "--known-wind",
        "0,0,0",
        "--known-wind",
        "12,0,0",
        *common,
        "--thrust-map",
        "airspeed",
        "-o",
        str(veh),
    )
    assert res.exit_code == 0, res.output
    assert "thrust map k_T (1 + k_u |u|) T" in res.stdout
    mdl, *_ = read_drag_model(veh, "quadratic")
    assert mdl.thrust_map == "airspeed" and mdl.thrust_airspeed > 0
    assert "thrust_airspeed" in mdl.theta_names
    res = run("identify", paths[2], "--drag", str(veh), "--wind", *common, "--json")
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["wind"][0] == pytest.approx(8.0, rel=0.05)
    assert d["thrust_map"]["kind"] == "airspeed"
    assert "k_Tu |u| T" in d["model"]["equation"]
    wso = replayed_wso(paths[1], veh)
    assert wso["v_w_hat_mean_last5s"][0] == pytest.approx(4.0, rel=0.05)
    # the thrust map is a calibration option
    one_line_error(run("identify", paths[0], "--thrust-map", "airspeed"), "--thrust-map")
    one_line_error(
        run("identify", paths[0], "--known-wind", "0,0,0", "--thrust-map", "cubic"),
        "--thrust-map",
        "'scale', 'airspeed'",
    )


def test_model_auto_writes_the_residual_rms_and_plan_uses_it(
    rotor_logs: list[FlightLog], tmp_path: Path
) -> None:
    """``--model auto`` keeps each form's in-sample residual RMS per axis and its held-out
    RMS (the selection's mean over left-out flights) in vehicle.toml, and ``plan --drag``
    plans with the held-out one (the simulator's accelerometer noise is 0.05 m/s^2 a
    sample: the residual is at least that)."""
    winds = [[0, 0, 0], [8, 0, 0], [4, 0, 0]]
    cal = calibrate(rotor_logs, dataclasses.replace(OPTS, model="auto"), winds)
    sel = cal.selection
    assert sel is not None
    for m in (cal.model, *cal.model.tied):
        assert m.heldout_rms == sel.mean_rms(m.form)
        assert len(m.rmse) == len(m.axes) and min(m.rmse) > 0.05
    veh = tmp_path / "vehicle.toml"
    veh.write_text(cal.to_toml())
    back, *_ = read_drag_model(veh)
    assert back.rmse == cal.model.rmse and back.heldout_rms == cal.model.heldout_rms
    assert [t.heldout_rms for t in back.tied] == [t.heldout_rms for t in cal.model.tied]
    res = run("plan", "--vehicle", "5inch", "--drag", str(veh), "--for", "wind", "--json")
    assert res.exit_code == 0, res.output
    noise = json.loads(res.stdout)["noise"]
    assert noise["sd_m_s2"] == cal.model.heldout_rms
    assert "held-out residual RMS" in noise["source"]
