"""The drag-model family (quadlog.identify.models) and the WSO on a calibrated force model.

Exact identities (the model WSO is eq. 20 when c = 0 and s = 1) and recovered parameters
against known truth on synthetic data generated from the models' own equations.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from quadlog.core.laws import WSO, law_params, run_law, run_wso_model
from quadlog.core.rotations import quat_to_rot
from quadlog.identify.models import (
    ModelData,
    fit_model,
    fit_wind,
    predict,
    rotor_from_commands,
    select_model,
)


def _flight(
    seed: int,
    wind: tuple[float, float, float],
    d: tuple[float, float, float] = (0.25, 0.25, 0.0),
    c: tuple[float, float, float] = (0.03, 0.03, 0.0),
    rotor: bool = False,
    offset: tuple[float, float, float] = (0.04, -0.08, 0.02),
    n: int = 4000,
    noise: float = 0.05,
    ku: float = 0.0,
) -> ModelData:
    """Figure-eights at constant heading with small tilts; specific force from the model."""
    rng = np.random.default_rng(seed)
    t = np.asarray(np.arange(n) * 0.01, dtype=np.float64)
    ph = rng.uniform(0, 2 * np.pi)
    v = np.stack([1.8 * np.cos(0.8 * t + ph), 1.2 * np.cos(1.6 * t), 0.4 * np.sin(0.8 * t)], axis=1)
    roll = 0.15 * np.sin(0.9 * t + ph)
    pitch = 0.2 * np.sin(0.7 * t) - 0.02 * wind[0]
    q = np.stack(
        [
            np.cos(roll / 2) * np.cos(pitch / 2),
            np.sin(roll / 2) * np.cos(pitch / 2),
            np.cos(roll / 2) * np.sin(pitch / 2),
            -np.sin(roll / 2) * np.sin(pitch / 2),
        ],
        axis=1,
    )
    r = quat_to_rot(q)
    u = np.einsum("nji,nj->ni", r, v - np.asarray(wind))
    un = np.linalg.norm(u, axis=1)
    w_rot = 4 * 600.0 * (1.0 + 0.1 * np.sin(1.3 * t))
    s = w_rot / 2400.0 if rotor else np.ones(n)
    cc = np.array([c[0], c[1], 0.0])
    acc = -(np.asarray(d) * s[:, None] * u + cc * un[:, None] * u) + np.asarray(offset)
    f_per_m = 9.80665 + 0.5 * np.sin(0.5 * t)
    acc[:, 2] = -(d[2] * s * u[:, 2]) + offset[2] - f_per_m
    acc += noise * rng.standard_normal(acc.shape)
    # a normalised thrust: the fit finds the map, f/m = 23.8 (1 + ku |u|) T
    thr = np.asarray(f_per_m / (23.8 * (1.0 + ku * un)), dtype=np.float64)
    return ModelData(t, acc, v, r, thr, None, w_rot if rotor else None, f"f{seed}")


def test_quadratic_model_recovered_with_known_wind() -> None:
    data = [_flight(1, (0.0, 0.0, 0.0)), _flight(2, (12.0, 0.0, 0.0))]
    m = fit_model(data, "quadratic", [[0, 0, 0], [12, 0, 0]], axes=(0, 1, 2))
    assert m.d[:2] == pytest.approx([0.25, 0.25], abs=0.01)
    assert m.c[:2] == pytest.approx([0.03, 0.03], abs=0.002)
    assert m.thrust_scale == pytest.approx(23.8, rel=0.005)
    assert m.offset == pytest.approx([0.04, -0.08, 0.02], abs=0.02)
    assert m.airspeed_range[1] > 12.0


def test_held_model_wind_within_tolerance_and_interval_covers() -> None:
    data = [_flight(1, (0.0, 0.0, 0.0)), _flight(2, (12.0, 0.0, 0.0))]
    m = fit_model(data, "quadratic", [[0, 0, 0], [12, 0, 0]], axes=(0, 1, 2))
    for seed, w in ((3, 4.0), (4, 8.0)):
        wf = fit_wind(m, _flight(seed, (w, 1.0, 0.0)))
        assert wf.components == 2  # d3 = 0: the vertical wind is not estimated
        assert wf.wind[0, :2] == pytest.approx([w, 1.0], abs=0.05 * w)
        lo, hi = wf.ci95()[0, 0]
        assert lo < w < hi
        # the calibration's uncertainty is included: the interval is wider than the data's
        assert wf.cov[0, 0, 0] > wf.cov_data[0, 0, 0]


def test_wind_per_window() -> None:
    m = fit_model(
        [_flight(1, (0.0, 0.0, 0.0)), _flight(2, (8.0, 0.0, 0.0))],
        "linear",
        [[0, 0, 0], [8, 0, 0]],
        axes=(0, 1),
    )
    wf = fit_wind(m, _flight(5, (0.0, 0.0, 0.0), c=(0.0, 0.0, 0.0)), window=10.0)
    assert wf.wind.shape == (4, 3)
    assert wf.windows[1, 0] == pytest.approx(10.0)


def test_selection_picks_the_generating_form() -> None:
    winds = [[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [8.0, 0.0, 0.0], [12.0, 0.0, 0.0]]
    for form, c, rotor in (
        ("quadratic", (0.03, 0.03, 0.0), False),
        ("linear", (0.0, 0.0, 0.0), False),
        ("rotor", (0.0, 0.0, 0.0), True),
    ):
        data = [_flight(10 + k, (w[0], 0.0, 0.0), c=c, rotor=rotor) for k, w in enumerate(winds)]
        sel = select_model(data, winds, axes=(0, 1))
        assert sel.chosen == form, (form, {f: sel.mean_rms(f) for f in sel.forms})


def _wso_inputs(seed: int) -> tuple[NDArray[np.float64], ...]:
    rng = np.random.default_rng(seed)
    n = 500
    t = np.cumsum(rng.uniform(0.005, 0.015, n))
    v = rng.normal(0, 2, (n, 3))
    q = rng.normal(0, 1, (n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    thrust = rng.uniform(5, 30, n)
    return t, v, q, thrust


def test_model_wso_is_eq20_when_c_is_zero_bitwise() -> None:
    t, v, q, thrust = _wso_inputs(0)
    prm = law_params(2.5, [1, 1, 1], [1, 1, 1], [0.3, 0.25, 0.1], l_wso=[2.0, 1.5, 1.0])
    x0 = np.array([0.3, -0.2, 0.1])
    z = np.zeros((len(t), 3))
    _, est, x = run_law(WSO, prm, t, z, v, q, z, z, z, thrust, x0)
    est2, x2 = run_wso_model(prm, np.zeros(3), t, v, q, thrust, np.ones(len(t)), x0)
    assert np.array_equal(est, est2)
    assert np.array_equal(x, x2)


def test_model_wso_applies_the_models_offset_as_a_force_beside_the_thrust() -> None:
    """A body-z offset b_z is the force m b_z along b3: the same as a thrust of T - m b_z
    (to rounding); a zero offset changes nothing, bit for bit; a horizontal offset moves the
    estimate (it is applied, not ignored)."""
    t, v, q, thrust = _wso_inputs(3)
    m = 2.5
    prm = law_params(m, [1, 1, 1], [1, 1, 1], [0.3, 0.25, 0.1], l_wso=[2.0, 1.5, 1.0])
    x0 = np.array([0.3, -0.2, 0.1])
    c = np.zeros(3)
    s = np.ones(len(t))
    bz = 0.7
    est_b, x_b = run_wso_model(prm, c, t, v, q, thrust, s, x0, 0.0, np.array([0.0, 0.0, bz]))
    est_t, x_t = run_wso_model(prm, c, t, v, q, thrust - m * bz, s, x0)
    np.testing.assert_allclose(est_b, est_t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x_b, x_t, rtol=0, atol=1e-9)
    est_0, _ = run_wso_model(prm, c, t, v, q, thrust, s, x0, 0.0, np.zeros(3))
    est_n, _ = run_wso_model(prm, c, t, v, q, thrust, s, x0)
    assert np.array_equal(est_0, est_n)
    est_x, _ = run_wso_model(prm, c, t, v, q, thrust, s, x0, 0.0, np.array([0.5, 0.0, 0.0]))
    assert float(np.max(np.abs(est_x - est_n))) > 0.01


def test_model_wso_converges_to_a_constant_wind_on_the_quadratic_model() -> None:
    """Integrate the true dynamics of the quadratic model; the observer finds the wind."""
    m, d, c, w = (
        2.5,
        np.array([0.25, 0.25, 0.1]),
        np.array([0.03, 0.03, 0.0]),
        np.array([8.0, -3.0, 0.0]),
    )
    n, dt = 6000, 0.005
    t = np.asarray(np.arange(n) * dt, dtype=np.float64)
    v = np.zeros((n, 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    r = quat_to_rot(q)
    thrust = np.full(n, m * 9.80665, dtype=np.float64)
    for k in range(n - 1):  # level attitude, free drift in the wind
        u = r[k].T @ (v[k] - w)
        fw = -m * r[k] @ (d * u + c * np.linalg.norm(u) * u)
        v[k + 1] = v[k] + dt * (fw + np.array([0, 0, m * 9.80665]) - thrust[k] * r[k][:, 2]) / m
    prm = law_params(m, [1, 1, 1], [1, 1, 1], d, l_wso=[2.0, 2.0, 2.0])
    est, _ = run_wso_model(prm, c, t, v, q, thrust, np.ones(n), -2.0 * v[0])
    assert est[-1] == pytest.approx(w, abs=0.02)


@pytest.mark.parametrize("form", ["linear", "quadratic", "rotor", "aero"])
def test_vehicle_toml_round_trip(form: str, tmp_path: Path) -> None:
    from quadlog.identify.calibrate import model_to_toml
    from quadlog.identify.dragfile import read_drag_model

    rotor = form in ("rotor", "aero")
    data = [_flight(1, (0.0, 0.0, 0.0), rotor=rotor), _flight(2, (8.0, 0.0, 0.0), rotor=rotor)]
    m = fit_model(data, form, [[0, 0, 0], [8, 0, 0]], axes=(0, 1, 2))
    p = tmp_path / "vehicle.toml"
    p.write_text(model_to_toml(m, "thrust_normalized", 2.5, 'x "quoted"'))
    back, thr_in, mass, name = read_drag_model(p, form)
    assert (thr_in, mass, name) == ("thrust_normalized", 2.5, 'x "quoted"')
    for f in ("d", "c", "offset", "cov", "lift", "offset_dof"):
        assert np.array_equal(getattr(back, f), getattr(m, f), equal_nan=True), f
    assert back.theta_names == m.theta_names and back.axes == m.axes
    assert (back.thrust_scale, back.rotor_ref) == (m.thrust_scale, m.rotor_ref)
    assert back.airspeed_range == m.airspeed_range
    # the held-model wind is the same from the file as from the fit
    new = _flight(3, (4.0, 0.0, 0.0), rotor=rotor)
    assert np.array_equal(fit_wind(back, new).wind, fit_wind(m, new).wind)


@pytest.mark.parametrize("factor", [0.0, 0.3, 1.0])
def test_rotor_from_commands_inverts_px4s_thrust_model(factor: float) -> None:
    """Commands made from known rotor speeds through PX4's thrust model (rel_thrust = f x^2
    + (1 - f) x, thrust ~ w^2, solved for x as FunctionMotors::updateValues does) give back
    the rotor-speed sum over the maximum speed."""
    rng = np.random.default_rng(7)
    w_max = 1200.0
    w = rng.uniform(300.0, 1150.0, (4, 500))
    rel = (w / w_max) ** 2
    if factor > 0:
        a, b = factor, 1.0 - factor
        x = -b / (2 * a) + np.sqrt(b * b / (4 * a * a) + rel / a)
    else:
        x = rel
    got = rotor_from_commands(x, factor)
    assert got == pytest.approx(w.sum(axis=0) / w_max, rel=1e-12)
    # a NaN (PX4: disarmed) and a negative command count as a stopped motor
    assert rotor_from_commands(np.array([[np.nan], [-0.1], [0.25], [1.0]]), 0.0)[0] == 1.5
    with pytest.raises(ValueError, match="from 0 to 1"):
        rotor_from_commands(x, 1.5)


def test_rotor_form_from_commands_equals_rotor_speeds() -> None:
    """The rotor form only sees sum(w) / rotor_ref: commands that are (w / w_max)^2 give the
    same coefficients as the rotor speeds themselves (to rounding)."""
    data = [_flight(1, (0.0, 0.0, 0.0), rotor=True), _flight(2, (8.0, 0.0, 0.0), rotor=True)]
    m = fit_model(data, "rotor", [[0, 0, 0], [8, 0, 0]])
    assert m.rotor_input == "rotor_speeds"
    cmd = []
    for dd in data:
        assert dd.rotor is not None
        x = np.tile(((dd.rotor / 4.0) / 1200.0) ** 2, (4, 1))  # four equal rotors
        cmd.append(
            ModelData(
                dd.t,
                dd.acc,
                dd.v,
                dd.r,
                dd.thrust,
                dd.thrust_scale,
                rotor_from_commands(x),
                dd.name,
                "motor commands via ...",
            )
        )
    mc = fit_model(cmd, "rotor", [[0, 0, 0], [8, 0, 0]])
    assert mc.rotor_input == "motor_commands"
    assert mc.d == pytest.approx(m.d, rel=1e-9)
    assert mc.rotor_ref is not None and m.rotor_ref is not None
    assert mc.rotor_ref == pytest.approx(m.rotor_ref / 1200.0, rel=1e-12)
    with pytest.raises(ValueError, match="rotor inputs differ"):
        fit_model([data[0], cmd[1]], "rotor", [[0, 0, 0], [8, 0, 0]])


WINDS3 = [[0.0, 0.0, 0.0], [6.0, 0.0, 0.0], [12.0, 0.0, 0.0]]


def _ku_fit(ku: float) -> tuple[float, float, float]:
    data = [_flight(40 + k, (w[0], 0.0, 0.0), ku=ku) for k, w in enumerate(WINDS3)]
    m = fit_model(data, "quadratic", WINDS3, axes=(0, 1, 2), thrust_map="airspeed")
    rel = m.thrust_airspeed_relative()
    assert rel is not None
    return rel[0], rel[1], float(m.thrust_scale or 0.0)


def test_airspeed_thrust_map_recovered() -> None:
    """f/m = k_T (1 + k_u |u|) T with k_u = 0.01 (1/(m/s)): recovered within its interval
    (the data's own uncertainty; the z offset 0.02 m/s^2 the map absorbs moves k_T by
    0.02 / g, 0.2 %)."""
    ku, sd, kt = _ku_fit(0.01)
    assert abs(ku - 0.01) < 1.96 * sd
    assert sd < 0.001  # determined: the flights span 0 to 13 m/s of airspeed
    assert kt == pytest.approx(23.8, rel=0.005)


def test_airspeed_thrust_map_interval_covers_zero_without_it() -> None:
    ku, sd, _ = _ku_fit(0.0)
    assert abs(ku) < 1.96 * sd


def test_airspeed_map_enters_the_wind_fit_and_the_prediction() -> None:
    """The held airspeed map's |u| depends on the wind: the Gauss-Newton wind (a nonlinear
    fit) finds the wind of a flight with the map, and the scale-only model of the same
    flights predicts the z axis worse."""
    data = [_flight(40 + k, (w[0], 0.0, 0.0), ku=0.01) for k, w in enumerate(WINDS3)]
    m = fit_model(data, "quadratic", WINDS3, axes=(0, 1, 2), thrust_map="airspeed")
    m0 = fit_model(data, "quadratic", WINDS3, axes=(0, 1, 2))
    new = _flight(50, (9.0, 1.0, 0.0), ku=0.01)
    wf = fit_wind(m, new, components=2)
    lo, hi = wf.ci95()[0, 0]
    assert lo < 9.0 < hi and wf.wind[0, 0] == pytest.approx(9.0, abs=0.1)
    y, p = predict(m, new, [9.0, 1.0, 0.0])
    y0, p0 = predict(m0, new, [9.0, 1.0, 0.0])
    rms = float(np.sqrt(np.mean((y[:, 2] - p[:, 2]) ** 2)))
    rms0 = float(np.sqrt(np.mean((y0[:, 2] - p0[:, 2]) ** 2)))
    assert rms < 0.5 * rms0


def test_airspeed_map_vehicle_toml_round_trip_and_old_files(tmp_path: Path) -> None:
    from quadlog.identify.calibrate import model_to_toml
    from quadlog.identify.dragfile import DragFileError, read_drag_model

    data = [_flight(40 + k, (w[0], 0.0, 0.0), ku=0.01) for k, w in enumerate(WINDS3)]
    m = fit_model(data, "quadratic", WINDS3, axes=(0, 1, 2), thrust_map="airspeed")
    p = tmp_path / "vehicle.toml"
    text = model_to_toml(m, "thrust_normalized", 2.5, None)
    p.write_text(text)
    back, *_ = read_drag_model(p, "quadratic")
    assert (back.thrust_map, back.thrust_airspeed) == ("airspeed", m.thrust_airspeed)
    assert back.theta_names == m.theta_names and np.array_equal(back.cov, m.cov)
    new = _flight(51, (5.0, 0.0, 0.0), ku=0.01)
    assert np.array_equal(fit_wind(back, new).wind, fit_wind(m, new).wind)
    # a file without thrust_map (written before it existed) reads as the scale-only map
    m0 = fit_model(data[:2], "quadratic", WINDS3[:2], axes=(0, 1, 2))
    old = "".join(
        ln for ln in model_to_toml(m0, None, None, None).splitlines(True) if "thrust_map" not in ln
    )
    p.write_text(old)
    assert read_drag_model(p)[0].thrust_map == "scale"
    # an airspeed map without its coefficient is refused, naming what is missing
    p.write_text(text.replace("thrust_airspeed = ", "not_it = "))
    with pytest.raises(DragFileError, match="missing thrust_airspeed"):
        read_drag_model(p)
    p.write_text(text.replace('thrust_map = "airspeed"', 'thrust_map = "cubic"'))
    with pytest.raises(DragFileError, match="thrust_map must be one of scale, airspeed"):
        read_drag_model(p)


def test_model_wso_with_the_airspeed_thrust_map() -> None:
    """A vehicle holds its position in a constant wind, tilted so that its thrust balances
    drag and weight; its rotors deliver that thrust at a command the map reads low by 1 + k_u
    |u| (the log holds F / (1 + k_u |u|)). The WSO step with k_u finds the wind; with the
    scale map alone (k_u = 0) the estimate is off."""
    from quadlog.core.rotations import rot_to_quat

    m, d, w, ku = 2.5, np.array([0.25, 0.25, 0.1]), np.array([6.0, -3.0, 0.5]), 0.01
    g = 9.80665
    r = np.eye(3)
    for _ in range(100):  # the attitude (yaw 0) whose b3 carries the force balance
        a = g * np.array([0.0, 0.0, 1.0]) - r @ (d * (r.T @ -w))
        b3 = a / np.linalg.norm(a)
        b1 = np.array([1.0, 0.0, 0.0]) - b3[0] * b3
        b1 /= np.linalg.norm(b1)
        r = np.column_stack([b1, np.cross(b3, b1), b3])
    f = m * float(np.linalg.norm(a))
    n = 20000
    t = np.asarray(np.arange(n) * 0.005, dtype=np.float64)
    v = np.zeros((n, 3))
    q = np.tile(rot_to_quat(r[None])[0], (n, 1))
    thrust = np.full(n, f / (1.0 + ku * float(np.linalg.norm(w))))
    prm = law_params(m, [1, 1, 1], [1, 1, 1], d, l_wso=[2.0, 2.0, 2.0])
    est, _ = run_wso_model(prm, np.zeros(3), t, v, q, thrust, np.ones(n), np.zeros(3), ku)
    assert est[-1] == pytest.approx(w, abs=0.01)
    est0, _ = run_wso_model(prm, np.zeros(3), t, v, q, thrust, np.ones(n), np.zeros(3))
    assert float(np.linalg.norm(est0[-1] - w)) > 1.0
