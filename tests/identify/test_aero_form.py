"""The aero form (rotor-scaled drag, bluff-body drag on the airspeed norm, translational lift
on z) against the simulator's RotorPy-class plant.

Two derivations of the same force: the plant's per-rotor loop (``quadlog.sim.engine``'s
``_rotor_wrench``, reached through ``body_wrench``: each rotor's H-force ``-w_i K u_i``, thrust
``k_f w_i^2 + k_h (u_ix^2 + u_iy^2)``, the parasitic ``-m c |u| u``) and the aero form's
vectorised regressors (``identify.models``: ``-s u_a``, ``-|u| u_a``, ``-(u_x^2 + u_y^2)`` on
z). With the body rate zero every rotor sees the centre's airspeed and the two are the same
force: the fit recovers the plant's coefficients to rounding, ``d_a = k_a rotor_ref / m``,
``c_a`` the plant's, ``k_L = 4 k_h / m``. On a noise-free closed-loop flight (body rates,
rotor lag, the rotor speeds from the commanded thrust) the recovery is within a few per cent
and the 12 m/s wind extrapolated from a 0 + 8 m/s calibration is within 1 %, where the rotor
form (no bluff-body term, no lift) is 10 % off.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.core.laws import law_params, run_wso_model
from quadlog.core.rotations import quat_to_rot
from quadlog.identify.calibrate import Calibration
from quadlog.identify.models import ModelData, fit_model, fit_wind, predict
from quadlog.model.flightlog import FlightLog
from quadlog.sim import engine
from quadlog.sim.scenario import Scenario, load_scenario
from quadlog.sim.simulate import simulate, vehicle_array
from quadlog.workflows.identify import run_identify
from quadlog.workflows.requests import IdentifyRequest

OFFSET = np.array([0.4, -0.35, 0.3])  # m/s^2, the accelerometer offset of the samples


def _plant() -> tuple[Scenario, NDArray[np.float64], NDArray[np.float64]]:
    sc = load_scenario("calibration-study")
    return sc, vehicle_array(sc.vehicle), sc.vehicle.allocation()


def _samples(seed: int, wind: float, n: int = 600) -> ModelData:
    """Random states (tilts up to 0.4 rad, 0-3 m/s, each rotor its own speed, body rate 0)
    in a north wind; the specific force from the plant's own ``body_wrench``."""
    sc, veh, alloc = _plant()
    m = sc.vehicle.mass
    rng = np.random.default_rng(seed)
    wv = np.array([wind, 0.0, 0.0])
    acc = np.empty((n, 3))
    v = rng.uniform(-3.0, 3.0, (n, 3))
    half = rng.uniform(-0.2, 0.2, (n, 3))  # half-angles of the tilt and heading
    q = np.column_stack([np.ones(n), half])
    q /= np.linalg.norm(q, axis=1)[:, None]
    w_rot = rng.uniform(380.0, 620.0, (n, 4))
    for k in range(n):
        x = np.zeros(engine.N_STATE)
        x[3:6], x[6:10], x[13:17] = v[k], q[k], w_rot[k]
        acc[k] = engine.body_wrench(x, veh, alloc, wv)[:3] / m + OFFSET
    thrust = veh[engine.VEH_K_F] * np.sum(w_rot**2, axis=1)  # N, the rotors' own
    t = np.arange(n, dtype=np.float64) * 0.01
    return ModelData(t, acc, v, quat_to_rot(q), thrust, 1.0 / m, w_rot.sum(axis=1), f"s{seed}")


def test_aero_form_is_the_plants_per_rotor_force_exactly() -> None:
    sc, veh, _ = _plant()
    m = sc.vehicle.mass
    cal = [_samples(1, 0.0), _samples(2, 8.0)]
    mdl = fit_model(cal, "aero", [[0.0, 0, 0], [8.0, 0, 0]], axes=(0, 1, 2), groups=["a", "a"])
    assert mdl.rotor_ref is not None
    k = veh[engine.VEH_ROTOR_DRAG : engine.VEH_ROTOR_DRAG + 3]
    # the H-force -k_a sum(w) u_a per mass, with s = sum(w) / rotor_ref: d_a = k_a rotor_ref / m
    assert mdl.d == pytest.approx(k * mdl.rotor_ref / m, rel=1e-9)
    assert mdl.c == pytest.approx(veh[engine.VEH_C : engine.VEH_C + 3], rel=1e-8)
    assert mdl.lift == pytest.approx(4.0 * veh[engine.VEH_TRANSLATIONAL_LIFT] / m, rel=1e-9)
    assert mdl.group_offsets is not None
    assert mdl.group_offsets[0] == pytest.approx(OFFSET, abs=1e-10)
    assert max(mdl.rmse) < 1e-10
    new = _samples(3, 12.0)
    y, p = predict(mdl, new, [12.0, 0.0, 0.0])
    assert float(np.max(np.abs(y - p))) < 1e-9
    # the wind from the held model (the compiled Gauss-Newton with the lift's gradient)
    wf = fit_wind(mdl.for_group("a"), new)
    assert wf.components == 3
    assert wf.wind[0] == pytest.approx([12.0, 0.0, 0.0], abs=1e-7)
    # without the lift (and the bluff-body term) the same samples are not fitted
    rot = fit_model(cal, "rotor", [[0.0, 0, 0], [8.0, 0, 0]], axes=(0, 1, 2), groups=["a", "a"])
    assert rot.rmse[2] > 0.1


def test_aero_vehicle_toml_round_trip(tmp_path: Path) -> None:
    from quadlog.identify.calibrate import model_to_toml
    from quadlog.identify.dragfile import DragFileError, read_drag_model

    cal = [_samples(1, 0.0), _samples(2, 8.0)]
    mdl = fit_model(cal, "aero", [[0.0, 0, 0], [8.0, 0, 0]], axes=(0, 1, 2), groups=["a", "a"])
    p = tmp_path / "vehicle.toml"
    p.write_text(model_to_toml(mdl, "thrust", 0.5, "hb"))
    back = read_drag_model(p, "aero")[0]
    assert back.lift == mdl.lift and np.array_equal(back.c, mdl.c)
    assert back.theta_names == mdl.theta_names and "lift" in back.theta_names
    new = _samples(3, 12.0)
    assert np.array_equal(
        fit_wind(back.for_group("a"), new).wind, fit_wind(mdl.for_group("a"), new).wind
    )
    p.write_text(p.read_text().replace("lift = ", "lift_was = "))
    with pytest.raises(DragFileError, match=r"\(aero\) is missing lift"):
        read_drag_model(p)


def _noise_free(
    winds: tuple[float, ...], offset: NDArray[np.float64] = OFFSET, thrust_error: float = 0.0
) -> dict[float, FlightLog]:
    """The calibration study's flights (baseline controller, an accelerometer offset) without
    any noise or random bias: only the collective thrust logged; ``thrust_error`` the plant's
    thrust over the one the controller's map assumes, less 1 (``[plant] thrust_map_error``)."""
    sc = load_scenario("calibration-study")
    plant = dataclasses.replace(sc.vehicle.plant, thrust_map_error=thrust_error)
    sc = dataclasses.replace(sc, vehicle=dataclasses.replace(sc.vehicle, plant=plant))
    sens = dataclasses.replace(
        sc.sensors,
        pos_noise=0.0,
        att_noise=0.0,
        gyro_noise=0.0,
        gyro_bias=0.0,
        acc_noise=0.0,
        acc_bias=0.0,
        acc_offset=tuple(offset.tolist()),
    )
    out = {}
    for w in winds:
        s2 = dataclasses.replace(sc, sensors=sens, wind_base=np.array([w, 0.0, 0.0, 0.0, 0.0]))
        run = simulate(s2, "baseline", seed=3, duration=20.0)
        assert not run.diverged
        out[w] = run.log
    return out


@pytest.mark.slow
def test_noise_free_flights_recover_the_plant_and_extrapolate(tmp_path: Path) -> None:
    """Calibrated on noise-free 0 + 8 m/s flights (through vehicle.toml, as the CLI): the aero
    form's coefficients are the plant's within a few per cent (the body rates' terms ``w x
    r_i`` and the rotors' lag are what is left out) and the 4 and 12 m/s winds within 1 %;
    the rotor form misses the 12 m/s wind by more than 5 % (measured 11 %: the bluff-body
    drag and the lift it lacks grow with the airspeed)."""
    sc, veh, _ = _plant()
    m = sc.vehicle.mass
    logs = _noise_free((0.0, 4.0, 8.0, 12.0))
    err: dict[str, dict[float, float]] = {}
    for form in ("aero", "rotor"):
        cal = run_identify(
            [logs[0.0], logs[8.0]],
            IdentifyRequest(model=form, known_wind=((0.0, 0.0, 0.0), (8.0, 0.0, 0.0))),
        )
        assert isinstance(cal, Calibration)
        path = tmp_path / f"{form}.toml"
        path.write_text(cal.to_toml())
        mdl = cal.model
        if form == "aero":
            assert mdl.rotor_ref is not None and mdl.group_offsets is not None
            # s = sqrt(T) / rotor_ref and sum(w) / (4 w_hover) = sqrt(T / (m g)): the hover d
            hover_d = mdl.d * math.sqrt(m * G) / mdl.rotor_ref
            assert hover_d == pytest.approx(sc.vehicle.drag_d, rel=0.03)
            assert mdl.c[:2] == pytest.approx(veh[engine.VEH_C : engine.VEH_C + 2], rel=0.05)
            assert mdl.lift == pytest.approx(4.0 * veh[engine.VEH_TRANSLATIONAL_LIFT] / m, rel=0.03)
            assert mdl.group_offsets[0][:2] == pytest.approx(OFFSET[:2], abs=0.05)
        err[form] = {}
        for w in (4.0, 12.0):
            res = run_identify([logs[w]], IdentifyRequest(drag=str(path), wind=True))
            raw = res.to_dict()["windows"][0]["raw"]["wind"][0]
            err[form][w] = abs(raw - w) / w
    assert err["aero"][4.0] < 0.01 and err["aero"][12.0] < 0.01, err
    assert err["rotor"][12.0] > 0.05, err


def test_model_wso_holds_the_true_wind_on_the_aero_force_exactly() -> None:
    """The WSO on the aero force (lift included) started at the true wind stays there to
    rounding on velocities integrated (forward Euler, the observer's own step) from that
    force: ``mu`` then moves by ``-L (v_{k+1} - v_k)`` exactly. The lift is even in the
    airspeed, the rest odd: with its sign wrong (or the lift left out) the estimate moves."""
    m, dt, n = 0.5, 0.002, 4000
    d = np.array([0.45, 0.45, 0.88])
    c = np.array([0.01, 0.01, 0.02])
    kl, w = 0.027, np.array([8.0, -2.0, 0.3])
    t = np.asarray(np.arange(n) * dt, dtype=np.float64)
    roll, pitch = 0.1 * np.sin(2.1 * t), -0.3 + 0.1 * np.sin(1.3 * t)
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
    s = np.asarray(1.0 + 0.1 * np.sin(0.7 * t), dtype=np.float64)
    thrust = np.asarray(m * G * (1.1 + 0.1 * np.sin(1.7 * t)), dtype=np.float64)
    v = np.zeros((n, 3))
    v[0] = [1.0, 0.5, 0.0]
    for k in range(n - 1):
        u = r[k].T @ (v[k] - w)
        h = d * s[k] * u + c * np.linalg.norm(u) * u
        h[2] += kl * (u[0] ** 2 + u[1] ** 2)
        f = -m * r[k] @ h - thrust[k] * r[k][:, 2] + np.array([0.0, 0.0, m * G])
        v[k + 1] = v[k] + dt * f / m
    l_w = np.array([0.5, 0.6, 0.7])
    prm = law_params(m, [1, 1, 1], [1, 1, 1], d, l_wso=l_w.tolist())
    x0 = w - l_w * v[0]
    est, _ = run_wso_model(prm, c, t, v, q, thrust, s, x0, 0.0, None, kl)
    assert float(np.max(np.abs(est - w))) < 1e-9
    for wrong in (0.0, -kl):
        est_w, _ = run_wso_model(prm, c, t, v, q, thrust, s, x0, 0.0, None, wrong)
        assert float(np.max(np.abs(est_w - w))) > 0.05


@pytest.mark.slow
@pytest.mark.parametrize("case", ["accelerometer", "thrust"])
def test_the_wso_holds_only_the_part_of_the_offset_that_is_a_force(
    case: str, tmp_path: Path
) -> None:
    """An accelerometer offset moves no air: the WSO (which sees forces through the velocity)
    must not apply it, while a thrust-map error (the plant's thrust 5 % above the logged
    one: a z offset of -0.48 m/s^2 in the fit, a real force) it must. The calibration cannot
    tell the two apart, the flight's own velocity can (replay.run.sensor_offset): the WSO's
    calm wind within 0.05 m/s in both cases (applying the whole offset gave -0.82, +0.68,
    -0.28 m/s with the accelerometer offset; applying none, -0.54 m/s vertical with the
    thrust error)."""
    from quadlog.workflows.replay import replay_log
    from quadlog.workflows.requests import ReplayRequest

    if case == "accelerometer":
        logs = _noise_free((0.0, 4.0))
    else:
        logs = _noise_free((0.0, 4.0), offset=np.zeros(3), thrust_error=0.05)
    kw = ((0.0, 0.0, 0.0), (4.0, 0.0, 0.0))
    cal = run_identify([logs[0.0], logs[4.0]], IdentifyRequest(model="aero", known_wind=kw))
    assert isinstance(cal, Calibration)
    if case == "thrust":
        assert cal.model.offset[2] == pytest.approx(-0.05 * G, rel=0.05)
    path = tmp_path / "vehicle.toml"
    path.write_text(cal.to_toml())
    gains = load_scenario("calibration-study").vehicle.source
    rep = replay_log(
        logs[0.0], ReplayRequest(drag=str(path), estimators=("wso",), methods=(), gains=gains)
    )
    wso = rep.result.summary.wso
    assert wso is not None
    assert np.abs(np.asarray(wso.v_w_hat_mean_last5s_raw)).max() < 0.05


def test_what_if_plant_from_a_thrust_fed_aero_model() -> None:
    """The what-if flies the calibrated model on the simulator's plant: a thrust-fed rotor
    scale ``sqrt(T) / rotor_ref`` is the simulator's ``sum(w) / (4 w_hover) = sqrt(T /
    T_hover)`` times ``sqrt(T_hover) / rotor_ref`` (it was scaled by ``4 w_hover /
    rotor_ref``, rad/s over sqrt(N)), and the aero form's lift is the plant's ``k_h = k_L m /
    4``."""
    from quadlog.replay.whatif import _plant

    sc = load_scenario("calibration-study")
    m = sc.vehicle.mass
    cal = [_samples(1, 0.0), _samples(2, 8.0)]
    fed = [
        dataclasses.replace(d, rotor=np.sqrt(np.asarray(d.thrust)), rotor_source="thrust (thrust)")
        for d in cal
    ]
    mdl = fit_model(fed, "aero", [[0.0, 0, 0], [8.0, 0, 0]], axes=(0, 1, 2), groups=["a", "a"])
    assert mdl.rotor_input == "thrust" and mdl.rotor_ref is not None
    ref = mdl.rotor_ref
    mdl = dataclasses.replace(mdl, rotor_thrust="thrust")
    veh2, what = _plant(sc.vehicle, np.clip(mdl.d, 0.0, None), mdl, m)
    for thrust in (0.7 * m * G, m * G, 1.6 * m * G):
        sim = veh2.drag_d * math.sqrt(thrust / (m * G))  # the simulator's D sum(w) / (4 w_h)
        assert sim == pytest.approx(mdl.d * math.sqrt(thrust) / ref, rel=1e-12)
    assert veh2.drag_rotor_speed_dependent
    assert veh2.plant.translational_lift == pytest.approx(mdl.lift * m / 4.0, rel=1e-12)
    assert "translational lift" in what
