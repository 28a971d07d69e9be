"""The simulator's plant options (``[plant]``) and sensor options (IMU vibration, the attitude
filter): exact identities of the per-rotor wrench, the actuator options, the loader's refusals,
and the default plant held bit for bit."""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.errors import ScenarioError
from quadlog.sim import load_scenario, simulate
from quadlog.sim.engine import N_STATE, VEH_LAYOUT, body_wrench, plant_step
from quadlog.sim.scenario import Plant, Vehicle, load_vehicle
from quadlog.sim.simulate import vehicle_array

GOLDEN = Path(__file__).with_name("golden")


def _state(
    v_body: tuple[float, float, float],
    rates: tuple[float, float, float],
    speeds: tuple[float, float, float, float],
) -> NDArray[np.float64]:
    """A level state (identity attitude: body = world) with these velocity, rates and rotors."""
    x = np.zeros(N_STATE)
    x[3:6] = v_body
    x[6] = 1.0
    x[10:13] = rates
    x[13:17] = speeds
    return x


def _rotors(v: Vehicle) -> NDArray[np.float64]:
    """Rotor positions (FRD, m), in the allocation's order, from the arm geometry."""
    a = v.arm_length / math.sqrt(2.0)
    return np.array([[a, a, 0.0], [-a, -a, 0.0], [a, -a, 0.0], [-a, a, 0.0]])


def _reference_wrench(
    v: Vehicle, x: NDArray[np.float64], wind: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The per-rotor model written out with numpy vectors, for a level state."""
    pl = v.plant
    kmat = np.diag(pl.rotor_drag)
    kf = v.k_f * (1.0 + pl.thrust_map_error)
    u = x[3:6] - wind
    om = x[10:13]
    e3 = np.array([0.0, 0.0, 1.0])
    spin = np.array([1.0, 1.0, -1.0, -1.0])
    f = np.zeros(3)
    m = np.zeros(3)
    for i, r in enumerate(_rotors(v)):
        w = x[13 + i]
        ui = u + np.cross(om, r)
        thrust = kf * w * w + pl.translational_lift * (ui[0] ** 2 + ui[1] ** 2)
        fi = -w * kmat @ ui - thrust * e3
        f += fi
        m += np.cross(r, fi) + pl.flapping * w * np.cross(ui, e3)
        m[2] += spin[i] * v.torque_coefficient * kf * w * w
    cd = np.asarray(v.drag_quadratic)
    f += -v.mass * cd * np.linalg.norm(u) * u  # the hummingbird's quadratic drag is on the norm
    return np.concatenate([f, m])


def test_default_plant_is_bitwise_the_model_before_the_options() -> None:
    """Four scenarios (linear, rotor-speed-dependent and quadratic drag, observers in the
    loop) fly bit for bit as they did before the plant options existed (dd92f0b)."""
    sys.path.insert(0, str(GOLDEN))
    try:
        from make_plant_golden import OUT, flights
    finally:
        sys.path.remove(str(GOLDEN))
    with np.load(OUT) as g:
        want = {k: g[k] for k in g.files}
    got = flights()
    assert sorted(got) == sorted(want)
    for k, arr in got.items():
        np.testing.assert_array_equal(arr, want[k], err_msg=k)


def test_per_rotor_wrench_is_the_written_out_model() -> None:
    """Every option on (H-force with omega x r, lift, flapping, thrust-map error): the kernel's
    wrench equals the model written out with vectors, on varied states."""
    base = load_vehicle("rotorpy-hummingbird")
    v = dataclasses.replace(
        base,
        plant=dataclasses.replace(
            base.plant, flapping=2e-4, thrust_map_error=0.07, translational_lift=5e-3
        ),
    )
    veh = vehicle_array(v)
    alloc = v.allocation()
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = _state(
            tuple(rng.uniform(-8, 8, 3)),
            tuple(rng.uniform(-6, 6, 3)),
            tuple(rng.uniform(200, 1400, 4)),
        )
        wind = rng.uniform(-5, 5, 3)
        got = body_wrench(x, veh, alloc, wind)
        np.testing.assert_allclose(got, _reference_wrench(v, x, wind), rtol=1e-12, atol=1e-15)


def test_h_force_from_d_is_the_centre_of_mass_drag_in_hover() -> None:
    """``rotor_drag = "from_d"``: with every rotor at hover speed and no body rate, the summed
    H-force is ``-m D u`` exactly (to rounding), the same as the plant without the option."""
    v0 = load_vehicle("5inch")
    v1 = dataclasses.replace(v0, plant=Plant(rotor_drag_from_d=True))
    d = np.array([0.28, 0.26, 0.1])
    v0 = dataclasses.replace(v0, drag_d=d)
    v1 = dataclasses.replace(v1, drag_d=d)
    wh = v0.hover_speed
    x = _state((3.0, -2.0, 0.5), (0.0, 0.0, 0.0), (wh, wh, wh, wh))
    wind = np.array([1.0, 0.5, -0.2])
    a = body_wrench(x, vehicle_array(v0), v0.allocation(), wind)
    b = body_wrench(x, vehicle_array(v1), v1.allocation(), wind)
    np.testing.assert_allclose(b[:3], a[:3], rtol=1e-13)
    np.testing.assert_allclose(
        b[:3],
        [-v0.mass * d[0] * 2.0, v0.mass * d[1] * 2.5, -v0.mass * d[2] * 0.7 - v0.mass * G],
        rtol=1e-13,
    )
    # the linear CoM drag is not added beside the H-force
    assert vehicle_array(v1)[VEH_LAYOUT.index("d1")] == 0.0


def test_body_rate_alone_gives_h_force_moments_but_no_net_force() -> None:
    """Equal rotor speeds in still air with a body rate: the omega x r airspeeds cancel in the
    sum of forces (sum r_i = 0) but not in the moment, ``-w sum r_i x K (omega x r_i)``."""
    v = load_vehicle("rotorpy-hummingbird")
    wh = v.hover_speed
    om = np.array([2.0, -1.0, 3.0])
    x = _state((0.0, 0.0, 0.0), tuple(om), (wh, wh, wh, wh))
    got = body_wrench(x, vehicle_array(v), v.allocation(), np.zeros(3))
    np.testing.assert_allclose(got[:2], 0.0, atol=1e-15)
    kmat = np.diag(v.plant.rotor_drag)
    want = sum(np.cross(r, -wh * kmat @ np.cross(om, r)) for r in _rotors(v))
    # the thrust moments cancel too (equal speeds); yaw torques cancel pairwise
    np.testing.assert_allclose(got[3:], want, rtol=1e-12, atol=1e-18)
    assert np.all(np.abs(got[3:]) > 0)


def test_thrust_map_error_scales_the_plant_thrust_not_the_allocation() -> None:
    v = load_vehicle("6inch")
    ve = dataclasses.replace(v, plant=Plant(thrust_map_error=-0.1))
    ws = (900.0, 1000.0, 1100.0, 1200.0)
    x = _state((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), ws)
    a = body_wrench(x, vehicle_array(v), v.allocation(), np.zeros(3))
    b = body_wrench(x, vehicle_array(ve), ve.allocation(), np.zeros(3))
    assert a[2] == pytest.approx(-v.k_f * sum(w * w for w in ws), rel=1e-14)
    np.testing.assert_allclose(b, 0.9 * a, rtol=1e-14)
    # the kernel's k_f (the controllers' map) is the nominal one
    assert vehicle_array(ve)[VEH_LAYOUT.index("k_f")] == v.k_f


def test_battery_sag_lowers_the_speed_a_command_reaches() -> None:
    """Rotor speeds settle at ``cmd (1 - sag t / 60)``: after 30 s at 0.1/min, 95 %."""
    v = dataclasses.replace(load_vehicle("5inch"), plant=Plant(battery_sag=0.1))
    veh = vehicle_array(v)
    alloc = v.allocation()
    cmd = np.full(4, 1500.0)
    x = _state((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1500.0,) * 4)
    dt = 1e-3
    t = 29.0
    x[13:17] = 1500.0 * (1.0 - 0.1 * t / 60.0)
    while t < 30.0 - 1e-9:  # 1 s, 40 motor time constants: settled to the moving target
        x = plant_step(x, t, dt, veh, alloc, cmd, np.zeros(3))
        t += dt
    # a ramp target lags by tau times its slope
    lag = v.motor_time_constant * 1500.0 * 0.1 / 60.0
    np.testing.assert_allclose(x[13:17], 1500.0 * 0.95 + lag, rtol=2e-5)


def test_options_change_a_flight_and_the_log_records_them() -> None:
    sc = load_scenario("test2")
    base = simulate(sc, "baseline", seed=0, duration=4.0)
    v = dataclasses.replace(
        sc.vehicle, plant=Plant(rotor_drag_from_d=True, translational_lift=2e-6)
    )
    on = simulate(dataclasses.replace(sc, vehicle=v), "baseline", seed=0, duration=4.0)
    assert not on.diverged
    assert not np.array_equal(on.log.vec("p_true"), base.log.vec("p_true"))
    assert on.log.meta.extra["plant"]["rotor_drag"] == "from_d"
    assert base.log.meta.extra["plant"]["translational_lift"] == 0.0


def test_rotorpy_vehicle_files_carry_rotorpy_coefficients() -> None:
    hb = load_vehicle("rotorpy-hummingbird")
    assert hb.k_f == 5.57e-6 and hb.min_rotor_speed == 0.0 and hb.rotor_max_speed == 1500.0
    assert hb.torque_coefficient * hb.k_f == pytest.approx(1.36e-7, rel=1e-8)
    assert hb.plant.rotor_drag.tolist() == [1.19e-4, 1.19e-4, 2.32e-4]
    assert hb.plant.translational_lift == 3.39e-3
    # the laws' D is the H-force's hover equivalent, 4 k w_hover / m
    want = 4.0 * hb.plant.rotor_drag * hb.hover_speed / hb.mass
    np.testing.assert_allclose(hb.drag_d, want, rtol=1e-4)
    np.testing.assert_allclose(hb.drag_quadratic * hb.mass, [0.5e-2, 0.5e-2, 1e-2])
    cf = load_vehicle("rotorpy-crazyflie")
    want = 4.0 * cf.plant.rotor_drag * cf.hover_speed / cf.mass
    np.testing.assert_allclose(cf.drag_d, want, rtol=1e-3)
    assert cf.k_f == 2.3e-8 and cf.motor_time_constant == 0.072


def _vehicle_file(tmp_path: Path, extra: str, assumed: str = "") -> Path:
    text = (Path(__file__).parents[2] / "datasets/vehicles/5inch.toml").read_text()
    text = text.replace("[assumed]\n", f"{extra}\n[assumed]\n{assumed}")
    p = tmp_path / "veh.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("extra", "assumed", "msg"),
    [
        ("[plant]\nthrust_map_error = 0.8\n", "", "'plant.thrust_map_error' must be from -0.5"),
        ("[plant]\nbattery_sag = -0.1\n", "", "'plant.battery_sag' must be >= 0"),
        ("[plant]\nbattery_sag = 0.9\n", "", "'plant.battery_sag' must be from 0 to 0.5"),
        ('[plant]\nrotor_drag = "fromd"\n', "", "'plant.rotor_drag' must be 3 numbers"),
        ("[plant]\nrotor_drag = [1e-4, -1e-4, 0]\n", "", "'plant.rotor_drag' must be >= 0"),
        ("[plant]\nflapping = nan\n", "", "'plant.flapping' must be a finite number"),
        ("[plant]\nlift = 1.0\n", "", "unknown key(s) plant.lift"),
        ("", "thrust_coefficient = 1e-6\n", "not both"),
        ("", "rotor_min_speed = 5000.0\n", "'assumed.rotor_min_speed' 5000 rad/s must be below"),
    ],
)
def test_bad_plant_values_are_refused_in_one_line(
    tmp_path: Path, extra: str, assumed: str, msg: str
) -> None:
    p = _vehicle_file(tmp_path, extra, assumed)
    with pytest.raises(ScenarioError) as err:
        load_vehicle(str(p))
    text = str(err.value)
    assert msg in text and str(p) in text and "\n" not in text, text


def test_scenario_plant_table_overrides_the_vehicle_keys_it_names(tmp_path: Path) -> None:
    text = (Path(__file__).parents[2] / "datasets/scenarios/test2.toml").read_text()
    p = tmp_path / "sc.toml"
    p.write_text(
        text.replace('vehicle = "5inch"', 'vehicle = "rotorpy-hummingbird"')
        + "\n[plant]\nthrust_map_error = 0.05\n"
    )
    sc = load_scenario(str(p))
    assert sc.vehicle.plant.thrust_map_error == 0.05
    assert sc.vehicle.plant.rotor_drag.tolist() == [1.19e-4, 1.19e-4, 2.32e-4]


def _still_hover(
    tmp_path: Path, vibration: float, estimator: str, extra: str = "", gyro_bias: float = 0.0
) -> Path:
    p = tmp_path / f"still-{vibration}-{estimator}-{abs(hash(extra))}.toml"
    p.write_text(
        f"""id = "still"
vehicle = "5inch"
methods = ["baseline"]
duration = 3.0
[trajectory]
kind = "hover"
position = [0.0, 0.0, -1.0]
[wind]
kind = "none"
[sensors]
pos_noise = 0.0
att_noise = 0.0
gyro_noise = 0.0
gyro_bias = {gyro_bias}
acc_noise = 0.0
acc_bias = 0.0
estimator = "{estimator}"
acc_vibration = {vibration}
{extra}"""
    )
    return p


def test_imu_vibration_is_the_rotors_imbalance_at_their_angles(tmp_path: Path) -> None:
    """Noise-free hover, velocity from mocap (the accelerometer is not fed back): the flight
    is bit for bit the same with vibration, and the accelerometer differs by exactly
    ``a sum_i (w_i / w_h)^2 (cos phi_i, s_i sin phi_i, sin phi_i)`` at the rotor angles
    ``phi_i = phi_i0 + w_i t``."""
    from quadlog.sim.simulate import rotor_phases

    amp = 0.8
    off = simulate(load_scenario(str(_still_hover(tmp_path, 0.0, "differentiate"))), "baseline")
    on = simulate(load_scenario(str(_still_hover(tmp_path, amp, "differentiate"))), "baseline")
    np.testing.assert_array_equal(on.log.vec("p_true"), off.log.vec("p_true"))
    np.testing.assert_array_equal(
        on.log.vec("rotor_speed", ("1", "2", "3", "4")),
        off.log.vec("rotor_speed", ("1", "2", "3", "4")),
    )
    w = on.log.vec("rotor_speed", ("1", "2", "3", "4"))
    v = load_vehicle("5inch")
    assert np.ptp(w) < 1e-6 * v.hover_speed  # a still hover: the rotors' speeds are constant
    phi = rotor_phases(0)[None, :] + w * on.log.t[:, None]
    g2 = (w / v.hover_speed) ** 2
    spin = np.sign(v.allocation()[3])
    want = amp * np.column_stack(
        [
            np.sum(g2 * np.cos(phi), axis=1),
            np.sum(g2 * spin * np.sin(phi), axis=1),
            np.sum(g2 * np.sin(phi), axis=1),
        ]
    )
    got = on.log.vec("acc") - off.log.vec("acc")
    np.testing.assert_allclose(got, want, atol=1e-6 * amp)
    assert np.sqrt(np.mean(got**2)) > 0.1 * amp


def test_imu_vibration_reaches_the_estimate_through_the_filter(tmp_path: Path) -> None:
    """With the IMU-propagated estimate the vibration is fed back: the estimate's error from
    the truth grows over the noise-free flight's."""
    runs = {
        a: simulate(load_scenario(str(_still_hover(tmp_path, a, "complementary"))), "baseline")
        for a in (0.0, 3.0)
    }
    err = {
        a: float(np.sqrt(np.mean((r.log.p - r.log.vec("p_true")) ** 2))) for a, r in runs.items()
    }
    assert err[3.0] > 10 * max(err[0.0], 1e-9), err


def test_attitude_filter_carries_the_gyro_bias_as_bias_over_gain(tmp_path: Path) -> None:
    """A still hover with only a gyro bias: the filter's error from the true attitude settles
    at ``b / k`` (``k = 2 pi f``), the first-order filter's steady state; the default estimate
    (the truth, noise off) has none."""
    f_hz = 0.5
    k = 2.0 * math.pi * f_hz
    extra = f'attitude_estimator = "complementary"\nattitude_bandwidth_hz = {f_hz}\n'
    sc = load_scenario(str(_still_hover(tmp_path, 0.0, "complementary", extra, 0.02)))
    sc = dataclasses.replace(sc, duration=12.0)
    lg = simulate(sc, "baseline", seed=2).log
    last = lg.t >= 10.0
    q_est, q_true = lg.q[last], lg.vec("q_true", ("w", "x", "y", "z"))[last]
    # rotation vector of conj(q_true) * q_est, small angle: 2 * vector part
    w, x, y, z = q_true.T
    mw, mx, my, mz = q_est.T
    sgn = np.sign(w * mw + x * mx + y * my + z * mz)
    err = (
        2.0
        * sgn[:, None]
        * np.column_stack(
            [
                w * mx - x * mw - y * mz + z * my,
                w * my - y * mw - z * mx + x * mz,
                w * mz - z * mw - x * my + y * mx,
            ]
        )
    )
    bias = np.mean(lg.vec("omega")[last], axis=0)  # a still vehicle: the gyro reads its bias
    assert np.all(np.abs(bias) > 1e-4), bias
    np.testing.assert_allclose(np.mean(err, axis=0), bias / k, rtol=0.02, atol=1e-6)
    plain = simulate(load_scenario(str(_still_hover(tmp_path, 0.0, "complementary"))), "baseline")
    dq = plain.log.q - plain.log.vec("q_true", ("w", "x", "y", "z"))
    assert np.max(np.abs(dq)) == 0.0


def test_bad_attitude_estimator_is_refused(tmp_path: Path) -> None:
    p = _still_hover(tmp_path, 0.0, "complementary", 'attitude_estimator = "ekf"\n')
    with pytest.raises(ScenarioError, match=r"'sensors\.attitude_estimator' must be one of"):
        load_scenario(str(p))
