"""Sensor and log options a calibration study needs: a constant accelerometer offset per
vehicle configuration (``[sensors] acc_offset``) and a log without rotor columns
(``motor_log = "none"``)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from quadlog.errors import ScenarioError
from quadlog.sim import load_scenario, simulate


def test_acc_offset_adds_to_the_accelerometer_and_nothing_else() -> None:
    """With an estimate that does not integrate the IMU (mocap differencing, attitude from
    the truth) the closed loop is untouched by the offset: the flights are the same and the
    logged accelerometer differs by exactly the offset (to rounding)."""
    sc = load_scenario("hover")
    sc = dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, estimator="differentiate"))
    off = (0.4, -0.35, 0.3)
    with_off = dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, acc_offset=off))
    a = simulate(sc, "baseline", seed=4, duration=3.0).log
    b = simulate(with_off, "baseline", seed=4, duration=3.0).log
    assert np.array_equal(a.p, b.p) and np.array_equal(a.q, b.q)
    diff = b.vec("acc") - a.vec("acc")
    assert diff == pytest.approx(np.broadcast_to(off, diff.shape), abs=1e-12)
    assert tuple(b.meta.extra["sensors"]["acc_offset"]) == off  # the log says so


def test_scenario_reads_acc_offset_and_motor_log(tmp_path: Path) -> None:
    sc = load_scenario("calibration-study")
    assert sc.vehicle.motor_log == "none" and sc.sensors.acc_offset == (0.0, 0.0, 0.0)
    assert sc.vehicle.plant.rotor_drag_from_d and sc.vehicle.plant.translational_lift > 0
    lg = simulate(sc, "baseline", seed=1, duration=1.0).log
    assert not [c for c in lg.columns if c.startswith(("rotor_speed_", "motor_command_"))]
    assert "thrust" in lg
    text = sc.toml_text.replace("acc_offset = [0.0, 0.0, 0.0]", "acc_offset = [0.3, 0.0, -0.5]")
    p = tmp_path / "s.toml"
    p.write_text(text)
    assert load_scenario(str(p)).sensors.acc_offset == (0.3, 0.0, -0.5)
    p.write_text(text.replace("acc_offset = [0.3, 0.0, -0.5]", "acc_offset = [0.3, 0.0]"))
    with pytest.raises(ScenarioError, match="acc_offset"):
        load_scenario(str(p))
    p.write_text(text.replace('motor_log = "none"', 'motor_log = "rpm"'))
    with pytest.raises(
        ScenarioError, match="motor_log' must be one of speeds, commands, both, none"
    ):
        load_scenario(str(p))
