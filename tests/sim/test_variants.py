"""Scenario variants (the sweep axes of a pipeline's ``[tests.vary]``): each setting changes
exactly what it names, and the thrust-map error gives the hover sag its equation predicts."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from quadlog.conventions import G
from quadlog.errors import ScenarioError
from quadlog.sim import load_scenario, simulate
from quadlog.sim.variants import apply_variation, expand_vary, variant_id


def test_expand_vary_flies_every_combination_in_order() -> None:
    combos = expand_vary({"drag_scale": [1.0, 1.5], "latency": [0.02, 0.06, 0.1]}, "t")
    assert len(combos) == 6
    assert combos[0] == {"drag_scale": 1.0, "latency": 0.02}
    assert combos[1] == {"drag_scale": 1.0, "latency": 0.06}  # the last axis fastest
    assert combos[-1] == {"drag_scale": 1.5, "latency": 0.1}
    assert expand_vary({}, "t") == [{}]
    assert (
        variant_id(
            "test2",
            {
                "drag_scale": 1.5,
                "estimator": "differentiate",
                "latency": 0.06,
                "thrust_map_error": 0.03,
            },
        )
        == "test2-D1.5-diff-L60-T3"
    )


@pytest.mark.parametrize(
    ("vary", "says"),
    [
        ({"wind_speed": [1.0]}, "unknown sweep axis 'wind_speed'"),
        ({"drag_scale": [0.0]}, "drag_scale must be a positive number"),
        ({"estimator": ["kalman"]}, "estimator must be one of complementary, differentiate"),
        ({"latency": [2.0]}, "latency must be a latency from 0 to 1 s"),
        ({"thrust_map_error": [3]}, "thrust_map_error must be a fraction"),
        ({"drag_scale": 1.5}, "vary.drag_scale: must be a non-empty list"),
        ({"drag_scale": [1.5, 1.5]}, "repeats a value"),
    ],
)
def test_bad_sweeps_are_refused_naming_the_axis(vary: dict[str, object], says: str) -> None:
    with pytest.raises(ScenarioError, match=says):
        expand_vary(vary, "tests[0]")


def test_each_setting_changes_what_it_names_and_nothing_else() -> None:
    sc = load_scenario("test4")
    v = apply_variation(
        sc,
        {
            "drag_scale": 1.5,
            "estimator": "differentiate",
            "latency": 0.06,
            "thrust_map_error": 0.03,
            "jet_radius": 0.6,
        },
    )
    assert v.id == "test4-D1.5-diff-L60-T3-R0.6"
    assert np.array_equal(v.vehicle.drag_d, 1.5 * sc.vehicle.drag_d)
    assert v.sensors.estimator == "differentiate" and v.sensors.mocap_latency == 0.06
    assert v.vehicle.plant.thrust_map_error == -0.03 and np.all(v.wind_fans[:, 8] == 0.6)
    assert np.array_equal(np.delete(v.wind_fans, 8, axis=1), np.delete(sc.wind_fans, 8, axis=1))
    same = dataclasses.replace(
        v,
        id=sc.id,
        title=sc.title,
        vehicle=sc.vehicle,
        sensors=sc.sensors,
        wind_fans=sc.wind_fans,
        variant={},
    )
    assert same == sc  # every other field is the very object of the scenario as written
    assert apply_variation(sc, {}) is sc
    with pytest.raises(ScenarioError, match="no fans"):
        apply_variation(load_scenario("test1"), {"jet_radius": 0.6})


def test_a_thrust_map_error_makes_the_baseline_hover_sag_as_predicted() -> None:
    """Rotors that deliver (1 - e) of the commanded thrust: the baseline's hover balance
    (1 - e)(m g - K_D K_P e_z) = m g puts the error at e_z = -m g e / ((1 - e) K_D K_P) (NED,
    the vehicle below its setpoint). The run without the error is subtracted (same seed)."""
    sc = load_scenario("hover")
    calm = dataclasses.replace(sc, wind_base=np.zeros(5))
    e = 0.03
    runs = [
        simulate(apply_variation(calm, {"thrust_map_error": x}), "baseline", seed=0, duration=20.0)
        for x in (0.0, e)
    ]
    ez = []
    for r in runs:
        last = r.log.t >= 15.0
        ez.append(float(np.mean((r.log["p_d_z"] - r.log["p_true_z"])[last])))
    veh = sc.vehicle
    want = -veh.mass * G * e / ((1 - e) * veh.gains.kd[2] * veh.gains.kp[2])
    assert ez[1] - ez[0] == pytest.approx(want, rel=0.01)
    assert runs[1].log.meta.extra["plant"]["thrust_map_error"] == -e
    assert runs[1].log.meta.extra["variant"] == {"thrust_map_error": e}


def test_the_rotor_drag_axis_puts_the_h_force_in_the_plant() -> None:
    """``rotor_drag = "from_d"``: the plant's per-rotor H-force that equals its D in hover (the
    vehicle's plant table otherwise unchanged), named in the id; "none" leaves the plant as the
    vehicle file has it; anything else is refused naming the axis."""
    sc = load_scenario("test2")
    on = apply_variation(sc, {"drag_scale": 1.5, "rotor_drag": "from_d"})
    assert on.id == "test2-D1.5-H1"
    assert on.vehicle.plant.rotor_drag_from_d and on.vehicle.plant.rotor_aero
    assert list(on.vehicle.drag_d) == [1.5 * x for x in sc.vehicle.drag_d]  # what it follows
    off = apply_variation(sc, {"rotor_drag": "none"})
    assert off.id == "test2-H0" and off.vehicle.plant == sc.vehicle.plant
    with pytest.raises(ScenarioError, match="rotor_drag must be one of none, from_d"):
        expand_vary({"rotor_drag": ["on"]}, "p.toml")
