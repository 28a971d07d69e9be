"""Wind that changes with height (identify --wind): the wind per height band and the fitted
power law on a simulated climb through ArduPilot SITL's square-law gradient, against the
simulator's own wind; no gradient reported in a wind that does not change with height."""

from __future__ import annotations

import dataclasses

import numpy as np

from quadlog.identify import IdentifyOptions, identify
from quadlog.model.flightlog import FlightLog
from quadlog.sim.scenario import load_scenario
from quadlog.sim.simulate import simulate

_FLIGHTS: dict[str, FlightLog] = {}


def _flight(gradient: bool) -> FlightLog:
    key = "gradient" if gradient else "uniform"
    if key not in _FLIGHTS:
        sc = load_scenario("excitation-gradient")  # 3 m .. 29 m, [4, -3] m/s * sqrt(h / 60 m)
        if not gradient:
            sc = dataclasses.replace(sc, wind_base=np.array([2.0, -1.5, 0, 0, 0, 0, 0, 0]))
        _FLIGHTS[key] = simulate(sc, "drag_utilization", seed=0).log
    return _FLIGHTS[key]


def test_bands_and_power_law_recover_the_square_law() -> None:
    log = _flight(True)
    d = identify([log], IdentifyOptions(wind=True)).to_dict()
    prof = d["wind_by_height"]
    assert prof["changes_with_height"] and prof["p_value"] < 1e-6
    h = -log["p_z"]
    truth = np.hypot(log["wind_x"], log["wind_y"])
    lows = []
    for b in prof["bands"]:
        inside = (h >= b["lo"]) & (h <= b["hi"])
        assert abs(b["speed"] - float(np.mean(truth[inside]))) < 0.1, b
        assert b["wind"][2] is None  # d3 ~ 0: the vertical wind is not determined
        lows.append(b["lo"])
    assert lows == sorted(lows) and prof["bands"][0]["lo"] < 4 and prof["bands"][-1]["hi"] > 28
    pr = prof["profile"]
    assert pr["alpha_ci95"][0] < 0.5 < pr["alpha_ci95"][1]  # SITL's sqrt(h / 60 m)
    at60 = pr["speed_ref"] * (60.0 / pr["h_ref"]) ** pr["alpha"]
    assert abs(at60 - 5.0) < 0.25  # |(4, -3)| m/s at the reference height
    assert any("changes with height" in w for w in d["warnings"])


def test_a_wind_that_does_not_change_with_height_is_said_so() -> None:
    d = identify([_flight(False)], IdentifyOptions(wind=True)).to_dict()
    prof = d["wind_by_height"]
    assert not prof["changes_with_height"], prof["verdict"]
    assert "no change of the wind with height" in prof["verdict"]
    for b in prof["bands"]:
        assert b["ci95"][0][0] - 0.05 < 2.0 < b["ci95"][0][1] + 0.05


def test_a_level_flight_has_no_bands() -> None:
    log = simulate(load_scenario("excitation-wind"), "drag_utilization", seed=0).log
    d = identify([log], IdentifyOptions(wind=True)).to_dict()
    why = d["wind_by_height"]["not_determined"]
    assert "spans only" in why and "need 5 m" in why
