"""The simulated drag-model study of issue 13 (small: 25 s flights), through the library and
the command line: a 2.5 kg vehicle with bluff-body drag on the airspeed norm and a
normalised-thrust log whose map reads 3 % high, at constant heading in 0, 4, 8 and 12 m/s.

Calibrated on the calm and the 12 m/s flight (known winds), the 4 and 8 m/s winds come out
within 5 % by ``identify`` and by the WSO on the same model; ``auto`` picks the generating
(quadratic) model by leave-one-flight-out error; the linear D calibrated on the calm flight
is right on another calm flight and "not determined" beyond its airspeed range.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from quadlog.identify import IdentifyOptions
from quadlog.identify.calibrate import calibrate, wind_with_model
from quadlog.identify.dragfile import read_drag_model, read_drag_toml
from quadlog.io import write_log
from quadlog.model.flightlog import FlightLog
from quadlog.replay import gains_from_file, replay
from quadlog.sim import load_scenario, simulate
from tests.identify.cli import one_line_error, replayed_wso, run

WINDS = (0.0, 4.0, 8.0, 12.0)
OPTS = IdentifyOptions(thrust_source="thrust")  # z axis through the normalised-thrust map


def _fly(wind: float, seed: int) -> FlightLog:
    sc = load_scenario("wind-study")
    sc = dataclasses.replace(sc, wind_base=np.array([wind, 0.0, 0.0, 0.0, 0.0]))
    return simulate(sc, "drag_utilization", seed=seed, duration=25.0).log


@pytest.fixture(scope="module")
def logs() -> list[FlightLog]:
    return [_fly(w, 20 + i) for i, w in enumerate(WINDS)]


def test_sim_logs_the_normalised_thrust_through_a_map_off_by_3_percent(
    logs: list[FlightLog],
) -> None:
    lg = logs[0]
    assert "thrust" not in lg and "thrust_normalized" in lg
    veh = load_scenario("wind-study").vehicle
    f_max = 4 * veh.k_f * veh.rotor_max_speed**2
    cal = calibrate(
        [logs[0], logs[3]], dataclasses.replace(OPTS, model="quadratic"), [[0, 0, 0], [12, 0, 0]]
    )
    # the fitted map is the true one, f / m per unit of the log: f_max / (1.03 m)
    assert cal.model.thrust_scale == pytest.approx(f_max / (1.03 * veh.mass), rel=0.01)
    assert cal.model.c[:2] == pytest.approx([0.03, 0.03], abs=0.002)
    assert cal.model.d[:2] == pytest.approx([0.25, 0.25], abs=0.01)


def test_calibrated_quadratic_model_gives_the_other_winds_within_5_percent(
    logs: list[FlightLog],
) -> None:
    cal = calibrate(
        [logs[0], logs[3]], dataclasses.replace(OPTS, model="quadratic"), [[0, 0, 0], [12, 0, 0]]
    )
    gains = gains_from_file(load_scenario("wind-study").vehicle.source)
    for k in (1, 2):
        w = WINDS[k]
        win = wind_with_model([logs[k]], OPTS, cal.model, "cal", cal.thrust_input).to_dict()
        assert win["wind"] is not None, win["windows"][0]["not_determined"]
        assert win["wind"][0] == pytest.approx(w, rel=0.05)
        lo, hi = win["wind_ci95"][0]
        assert lo < win["wind"][0] < hi
        rep = replay(
            logs[k],
            cal.model.d.clip(0),
            gains,
            estimators=["wso"],
            methods=[],
            model=cal.model,
            thrust_input=cal.thrust_input,
        )
        wso = rep.summary.wso
        assert wso is not None and wso.v_w_hat_mean_last5s[0] is not None
        assert wso.v_w_hat_mean_last5s[0] == pytest.approx(w, rel=0.05)


def test_auto_picks_the_generating_model(logs: list[FlightLog]) -> None:
    cal = calibrate(logs, dataclasses.replace(OPTS, model="auto"), [[w, 0, 0] for w in WINDS])
    assert cal.selection is not None and cal.selection.chosen == "quadratic"
    assert cal.model.form == "quadratic"


def test_linear_d_right_inside_its_range_and_not_determined_outside(
    logs: list[FlightLog],
) -> None:
    cal = calibrate([logs[0]], dataclasses.replace(OPTS, model="linear"), [[0, 0, 0]])
    calm = wind_with_model([_fly(0.0, 77)], OPTS, cal.model, "cal", cal.thrust_input).to_dict()
    assert calm["wind"] is not None
    assert np.hypot(*calm["wind"][:2]) < 0.5
    for k in (1, 2, 3):
        d = wind_with_model([logs[k]], OPTS, cal.model, "cal", cal.thrust_input).to_dict()
        assert d["wind"] is None and d["wind_ci95"] is None
        assert "beyond the calibrated range" in d["windows"][0]["not_determined"]
        assert d["windows"][0]["raw"]["wind"][0] is not None  # kept apart, not printed


def test_cli_calibrate_file_round_trip_wind_and_replay(
    logs: list[FlightLog], tmp_path: Path
) -> None:
    paths = []
    for w, lg in zip(WINDS, logs, strict=True):
        p = tmp_path / f"w{int(w)}.parquet"
        write_log(lg, p)
        paths.append(str(p))
    veh = tmp_path / "vehicle.toml"
    res = run(
        "identify",
        paths[0],
        paths[3],
        "--known-wind",
        "0,0,0",
        "--known-wind",
        "12,0,0",
        "--model",
        "quadratic",
        "--thrust-source",
        "thrust",
        "-o",
        str(veh),
        "--json",
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    direct = calibrate(
        [logs[0], logs[3]], dataclasses.replace(OPTS, model="quadratic"), [[0, 0, 0], [12, 0, 0]]
    )
    mdl, thr_in, mass, name = read_drag_model(veh, "quadratic")
    assert np.array_equal(mdl.d, direct.model.d) and np.array_equal(mdl.c, direct.model.c)
    assert np.array_equal(mdl.cov, direct.model.cov)
    assert mdl.thrust_scale == direct.model.thrust_scale and thr_in == "thrust_normalized"
    assert mass == 2.5 and name == "wind-2p5kg"
    assert out["d"] == direct.to_dict()["d"]
    # the old reader still reads the extended file: its linear part
    assert np.array_equal(read_drag_toml(veh), np.clip(direct.model.d, 0, None))
    res = run(
        "identify", paths[1], "--drag", str(veh), "--wind", "--thrust-source", "thrust", "--json"
    )
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert d["wind"][0] == pytest.approx(4.0, rel=0.05) and d["wind"][2] is None
    res = run(
        "identify",
        paths[1],
        "--drag",
        str(veh),
        "--wind",
        "--thrust-source",
        "thrust",
        "--wind-window",
        "10",
        "--json",
    )
    assert res.exit_code == 0, res.output
    assert len(json.loads(res.stdout)["windows"]) == 3
    wso = replayed_wso(paths[2], veh)
    assert wso["v_w_hat_mean_last5s"][0] == pytest.approx(8.0, rel=0.05)

    # bad input: exit 2 and one line naming what is wrong
    one_line_error(
        run(
            "identify",
            paths[0],
            paths[1],
            "--known-wind",
            "0,0,0",
            "--known-wind",
            "4,0,0",
            "--known-wind",
            "8,0,0",
        ),
        "--known-wind",
        "3 times for 2 logs",
    )
    one_line_error(run("identify", paths[0], "--known-wind", "0,0"), "--known-wind", "X,Y,Z")
    one_line_error(
        run("identify", paths[1], "--drag", str(veh), "--wind", "--model", "linear"),
        str(veh),
        "quadratic model, not the linear",
    )
    bad = tmp_path / "bad.toml"
    bad.write_text(
        "\n".join(ln for ln in veh.read_text().splitlines() if not ln.startswith("c = "))
    )
    one_line_error(run("identify", paths[1], "--drag", str(bad), "--wind"), str(bad), "missing c")
    old = tmp_path / "drag.toml"
    old.write_text("[drag]\nd = [0.25, 0.25, 0.0]\n")
    one_line_error(
        run("identify", paths[1], "--drag", str(old), "--wind"), str(old), "old drag file"
    )
    one_line_error(run("identify", paths[0], "--model", "auto"), "--model auto", "--known-wind")
