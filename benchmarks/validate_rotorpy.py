#!/usr/bin/env python
"""quadlog's plant checked against RotorPy's: the same aerodynamic wrench, the same flight.

Run from the repository root (needs the extra ``bench``, which installs RotorPy)::

    .venv/bin/python benchmarks/validate_rotorpy.py            # both checks, both vehicles
    .venv/bin/python benchmarks/validate_rotorpy.py --quick    # fewer states, a 4 s flight
    .venv/bin/python benchmarks/validate_rotorpy.py --json     # one JSON object on stdout

The reference is RotorPy 3.0.0's ``Multirotor`` (``rotorpy/vehicles/multirotor.py``:
``compute_body_wrench`` and ``step``) with its published vehicles
(``rotorpy/vehicles/hummingbird_params.py``, ``crazyflie_params.py``); quadlog's side is the
vehicle files ``datasets/vehicles/rotorpy-*.toml`` flown by the compiled plant
(``quadlog.sim.engine.body_wrench`` and ``plant_step``, the functions the simulator kernel
integrates). Before anything is compared, every coefficient of the vehicle file is checked
against RotorPy's dictionary (matched parameters).

1. **Wrench.** On sampled states (random attitudes, velocities up to 10 m/s, winds up to
   6 m/s, body rates up to 8 rad/s, rotor speeds across the rotor's range) both models' body
   force and moment (gravity excluded), RotorPy's computed in its z-up FLU frames and
   rotated into FRD. Printed: per component, the largest difference relative to that
   component's RMS over the samples, and the largest relative to the sample's own component
   where it is not near zero. Target: within 1 %. RotorPy's vehicles have no flapping
   (``k_flap = 0``), so a third case sets ``k_flap`` in both models.
2. **Flight.** The same circle and constant wind flown by both plants under one controller,
   RotorPy's ``SE3Control`` (its own gains), at 1 kHz, from the same initial state: RotorPy
   integrates with ``solve_ivp`` (RK45, tightened tolerances so that its integrator error is
   not what is measured; ``--rotorpy-default-tolerances`` keeps its defaults), quadlog with its
   fixed-step RK4. The controller sees each plant's own state, so the two closed loops are
   independent. Printed: the largest position and velocity difference within each second. A
   third flight, quadlog's plant with the ``[plant]`` options off (the hover-equivalent D at
   the centre of mass and the quadratic drag only), shows what the options change.

Conventions: RotorPy's world is z-up and its body FLU; quadlog's are NED and FRD
(``quadlog.conventions``: ``p_ned = T p_enu``, ``R_ned_frd = T R_enu_flu B``). RotorPy's rotors
r1..r4 (front-left, front-right, back-right, back-left) are quadlog's rotors 3, 1, 4, 2 with
the same spin directions. RotorPy's gravity is 9.81 m/s^2, quadlog's 9.80665: RotorPy's
vehicle is given quadlog's value (``Multirotor.g`` and ``weight``) so that the parameters match.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MPLBACKEND", "Agg")  # RotorPy imports matplotlib.pyplot

_REPO = Path(__file__).resolve().parents[1]
if str(_REPO) not in sys.path:
    sys.path.insert(0, str(_REPO))

import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from quadlog.conventions import B_FLU_FRD, T_ENU_NED, G, quat_ned_frd_to_enu_flu  # noqa: E402
from quadlog.sim.engine import N_STATE, body_wrench, plant_step  # noqa: E402
from quadlog.sim.scenario import Plant, Vehicle, load_vehicle  # noqa: E402
from quadlog.sim.simulate import vehicle_array  # noqa: E402

TARGET_REL = 0.01
FLAP_CHECK = 2e-4  # kg m/rad: a flapping coefficient set in both models to check that term
VEHICLES = ("hummingbird", "crazyflie")
# quadlog rotor i is RotorPy rotor Q_TO_RP[i]: quadlog (FR, BL, FL, BR), RotorPy (FL, FR, BR, BL)
Q_TO_RP = np.array([1, 3, 0, 2])
T = T_ENU_NED
B = B_FLU_FRD
Vec = NDArray[np.float64]


def rotorpy_params(name: str) -> dict[str, Any]:
    mod = importlib.import_module(f"rotorpy.vehicles.{name}_params")
    return dict(mod.quad_params)


def check_matched(v: Vehicle, qp: dict[str, Any]) -> list[str]:
    """Every coefficient the two models share, compared; the mismatches, in words."""
    rd = v.plant.rotor_drag
    pairs = {
        "mass": (v.mass, qp["mass"]),
        "Ixx": (v.inertia[0], qp["Ixx"]),
        "Iyy": (v.inertia[1], qp["Iyy"]),
        "Izz": (v.inertia[2], qp["Izz"]),
        "k_eta": (v.k_f, qp["k_eta"]),
        "k_m": (v.torque_coefficient * v.k_f, qp["k_m"]),
        "k_d": (rd[0], qp["k_d"]),
        "k_d (y)": (rd[1], qp["k_d"]),
        "k_z": (rd[2], qp["k_z"]),
        "k_h": (v.plant.translational_lift, qp["k_h"]),
        "k_flap": (v.plant.flapping, qp["k_flap"]),
        "c_Dx": (v.drag_quadratic[0] * v.mass, qp["c_Dx"]),
        "c_Dy": (v.drag_quadratic[1] * v.mass, qp["c_Dy"]),
        "c_Dz": (v.drag_quadratic[2] * v.mass, qp["c_Dz"]),
        "tau_m": (v.motor_time_constant, qp["tau_m"]),
        "rotor_speed_min": (v.min_rotor_speed, qp["rotor_speed_min"]),
        "rotor_speed_max": (v.rotor_max_speed, qp["rotor_speed_max"]),
    }
    bad = [
        f"{k}: quadlog {a:.6g}, RotorPy {b:.6g}"
        for k, (a, b) in pairs.items()
        if not math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-15)
    ]
    if v.drag_quadratic_form != "norm" and np.any(v.drag_quadratic > 0):
        bad.append("quadratic drag is per axis in quadlog, on the airspeed norm in RotorPy")
    # rotor positions: quadlog's from its arm geometry, RotorPy's from its dictionary
    a = v.allocation()
    q_pos = np.column_stack([a[2], -a[1], np.zeros(4)])  # FRD
    rp_pos = np.array([qp["rotor_pos"][k] for k in ("r1", "r2", "r3", "r4")]) @ B.T  # to FRD
    if not np.allclose(q_pos, rp_pos[Q_TO_RP], atol=1e-9):
        bad.append("rotor positions differ")
    spin_q = np.sign(a[3])
    spin_rp = -np.asarray(qp["rotor_directions"], dtype=float)[Q_TO_RP]  # yaw about -z_FRD
    if not np.array_equal(spin_q, spin_rp):
        bad.append("rotor spin directions differ")
    return bad


def rotorpy_vehicle(qp: dict[str, Any], aero: bool = True, **kw: Any) -> Any:
    from rotorpy.vehicles.multirotor import Multirotor

    veh = Multirotor(qp, aero=aero, **kw)
    veh.g = G  # matched gravity (RotorPy hard-codes 9.81)
    veh.weight = np.array([0.0, 0.0, -veh.mass * G])
    return veh


def _rot_ned(q: Vec) -> Vec:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def to_rotorpy_state(x: Vec, wind_ned: Vec) -> dict[str, Vec]:
    """quadlog's state (NED/FRD, quaternion w first, rotors in quadlog's order) as RotorPy's
    state dictionary (z-up/FLU, quaternion [i, j, k, w], rotors in RotorPy's order)."""
    q = quat_ned_frd_to_enu_flu(x[6:10])
    speeds = np.empty(4)
    speeds[Q_TO_RP] = x[13:17]
    return {
        "x": T @ x[0:3],
        "v": T @ x[3:6],
        "q": np.array([q[1], q[2], q[3], q[0]]),
        "w": B @ x[10:13],
        "wind": T @ wind_ned,
        "rotor_speeds": speeds,
    }


def from_rotorpy_state(s: dict[str, Vec]) -> Vec:
    from quadlog.conventions import quat_enu_flu_to_ned_frd

    x = np.zeros(N_STATE)
    x[0:3] = T @ s["x"]
    x[3:6] = T @ s["v"]
    qx, qy, qz, qw = s["q"]
    x[6:10] = quat_enu_flu_to_ned_frd(np.array([qw, qx, qy, qz]))
    x[10:13] = B @ s["w"]
    x[13:17] = np.asarray(s["rotor_speeds"])[Q_TO_RP]
    return x


# --------------------------------------------------------------------------------------------
# 1. wrench


def compare_wrench(name: str, n: int, seed: int, k_flap: float | None = None) -> dict[str, Any]:
    """Both wrenches on ``n`` sampled states; ``k_flap`` (kg m/rad) sets the flapping
    coefficient in both models (RotorPy's vehicle files have 0, which would leave the term
    unchecked)."""
    qp = rotorpy_params(name)
    v = load_vehicle(f"rotorpy-{name}")
    if k_flap is not None:
        qp["k_flap"] = k_flap
        v = dataclasses.replace(v, plant=dataclasses.replace(v.plant, flapping=k_flap))
    mismatch = check_matched(v, qp)
    veh = vehicle_array(v)
    alloc = v.allocation()
    rp = rotorpy_vehicle(qp)
    rng = np.random.default_rng(seed)
    ours = np.empty((n, 6))
    theirs = np.empty((n, 6))
    from scipy.spatial.transform import Rotation

    w_lo, w_hi = max(v.min_rotor_speed, 0.2 * v.rotor_max_speed), v.rotor_max_speed
    for k in range(n):
        x = np.zeros(N_STATE)
        x[0:3] = rng.uniform(-5, 5, 3)
        x[3:6] = rng.uniform(-10, 10, 3)
        q = rng.normal(size=4)
        x[6:10] = q / np.linalg.norm(q) * np.sign(q[0])
        x[10:13] = rng.uniform(-8, 8, 3)
        x[13:17] = rng.uniform(w_lo, w_hi, 4)
        wind = rng.uniform(-6, 6, 3)
        ours[k] = body_wrench(x, veh, alloc, wind)
        s = to_rotorpy_state(x, wind)
        r_rp = Rotation.from_quat(s["q"]).as_matrix()
        u_body = r_rp.T @ (s["v"] - s["wind"])  # RotorPy's own airspeed, as in _s_dot_fn
        f_b, m_b = rp.compute_body_wrench(s["w"], s["rotor_speeds"], u_body)
        theirs[k, :3] = B @ f_b
        theirs[k, 3:] = B @ m_b
    diff = np.abs(ours - theirs)
    rms = np.sqrt(np.mean(theirs**2, axis=0))
    rel_rms = np.max(diff, axis=0) / rms
    big = np.abs(theirs) > 1e-3 * rms
    rel_own = np.array(
        [np.max(diff[big[:, c], c] / np.abs(theirs[big[:, c], c])) for c in range(6)]
    )
    names = ("F_x", "F_y", "F_z", "M_x", "M_y", "M_z")
    worst = float(max(rel_rms.max(), rel_own.max()))
    return {
        "vehicle": name,
        "k_flap_both": k_flap,
        "n_states": n,
        "parameter_mismatches": mismatch,
        "components": {
            c: {
                "rms_rotorpy": float(rms[i]),
                "max_abs_diff": float(np.max(diff[:, i])),
                "max_rel_to_rms": float(rel_rms[i]),
                "max_rel_to_own": float(rel_own[i]),
            }
            for i, c in enumerate(names)
        },
        "worst_relative": worst,
        "pass": worst <= TARGET_REL and not mismatch,
    }


# --------------------------------------------------------------------------------------------
# 2. flight


def _circle(name: str) -> Any:
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj

    radius = 1.5 if name == "hummingbird" else 0.75
    speed = 3.0 if name == "hummingbird" else 1.0
    freq = speed / (2 * math.pi * radius)
    return ThreeDCircularTraj(
        center=np.array([0.0, 0.0, 1.0]),
        radius=np.array([radius, radius, 0.0]),
        freq=np.array([freq, freq, 0.0]),
    ), {"radius_m": radius, "speed_m_s": speed, "height_m": 1.0}


def compare_flight(name: str, duration: float, tight: bool) -> dict[str, Any]:
    from rotorpy.controllers.quadrotor_control import SE3Control

    qp = rotorpy_params(name)
    v_on = load_vehicle(f"rotorpy-{name}")
    v_off = dataclasses.replace(v_on, plant=Plant())
    traj, traj_info = _circle(name)
    wind_rp = np.array([2.0, 1.0, 0.0]) if name == "hummingbird" else np.array([0.5, 0.3, 0.0])
    wind_ned = T @ wind_rp
    dt = 1e-3
    n = round(duration / dt)
    flat0 = traj.update(0.0)
    w_h = math.sqrt(qp["mass"] * G / (4 * qp["k_eta"]))
    init = {
        "x": np.asarray(flat0["x"], dtype=float),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3),
        "wind": wind_rp.copy(),
        "rotor_speeds": np.full(4, w_h),
    }
    kwargs = {"method": "RK45", "rtol": 1e-9, "atol": 1e-11} if tight else None
    rp = rotorpy_vehicle(qp, initial_state=init, integrator_kwargs=kwargs)
    ctrl_rp = SE3Control(qp)
    ctrl_q = SE3Control(qp)
    ctrl_off = SE3Control(qp)
    lo, hi = qp["rotor_speed_min"], qp["rotor_speed_max"]
    s = {k: np.array(val, dtype=float) for k, val in init.items()}
    x_on = from_rotorpy_state(s)
    x_off = x_on.copy()
    veh_on, veh_off = vehicle_array(v_on), vehicle_array(v_off)
    alloc = v_on.allocation()
    p = np.empty((3, n + 1, 3))
    vel = np.empty((3, n + 1, 3))
    p[:, 0] = x_on[0:3]
    vel[:, 0] = 0.0
    t_rp = t_q = 0.0
    for k in range(n):
        t = k * dt
        flat = traj.update(t)
        t0 = time.perf_counter()
        s["wind"] = wind_rp
        c = ctrl_rp.update(t, s, flat)
        s = rp.step(s, c, dt)
        t_rp += time.perf_counter() - t0
        t0 = time.perf_counter()
        for x, ctrl, veh in ((x_on, ctrl_q, veh_on), (x_off, ctrl_off, veh_off)):
            cq = ctrl.update(t, to_rotorpy_state(x, wind_ned), flat)
            cmd = np.clip(np.asarray(cq["cmd_motor_speeds"], dtype=float), lo, hi)[Q_TO_RP]
            x[:] = plant_step(x, t, dt, veh, alloc, cmd, wind_ned)
        t_q += time.perf_counter() - t0
        x_rp = from_rotorpy_state(s)
        p[0, k + 1], vel[0, k + 1] = x_rp[0:3], x_rp[3:6]
        p[1, k + 1], vel[1, k + 1] = x_on[0:3], x_on[3:6]
        p[2, k + 1], vel[2, k + 1] = x_off[0:3], x_off[3:6]
    dp_on = np.linalg.norm(p[1] - p[0], axis=1)
    dv_on = np.linalg.norm(vel[1] - vel[0], axis=1)
    dp_off = np.linalg.norm(p[2] - p[0], axis=1)
    dv_off = np.linalg.norm(vel[2] - vel[0], axis=1)
    per_s = []
    steps = round(1.0 / dt)
    for sec in range(int(duration)):
        win = slice(sec * steps + 1, (sec + 1) * steps + 1)
        per_s.append(
            {
                "second": sec + 1,
                "max_dp_m": float(dp_on[win].max()),
                "max_dv_m_s": float(dv_on[win].max()),
                "max_dp_options_off_m": float(dp_off[win].max()),
                "max_dv_options_off_m_s": float(dv_off[win].max()),
            }
        )
    ref = np.array([traj.update(k * dt)["x"] for k in range(0, n + 1, 10)])
    err_rp = np.linalg.norm(p[0, ::10] - (ref @ T.T), axis=1)
    return {
        "vehicle": name,
        "controller": "rotorpy SE3Control (its gains), on each plant's own true state",
        "trajectory": traj_info,
        "wind_zup_m_s": wind_rp.tolist(),
        "rotorpy_integrator": kwargs or "rotorpy default (RK45, rtol 1e-3, atol 1e-6)",
        "duration_s": duration,
        "per_second": per_s,
        "rotorpy_tracking_rmse_m": float(np.sqrt(np.mean(err_rp**2))),
        "wall_s": {"rotorpy": t_rp, "quadlog_two_plants_python_loop": t_q},
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="50 states, a 4 s flight")
    ap.add_argument("--json", action="store_true", help="one JSON object on stdout")
    ap.add_argument("--states", type=int, default=2000)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--vehicle", choices=VEHICLES, action="append")
    ap.add_argument(
        "--rotorpy-default-tolerances",
        action="store_true",
        help="fly RotorPy with its own solve_ivp tolerances (rtol 1e-3, atol 1e-6)",
    )
    args = ap.parse_args(argv)
    try:
        from importlib import metadata

        rp_version = metadata.version("rotorpy")
    except Exception as exc:
        sys.stderr.write(f"validate_rotorpy: RotorPy is not installed ({exc}); extra 'bench'\n")
        return 2
    n = 50 if args.quick else args.states
    dur = 4.0 if args.quick else args.duration
    out: dict[str, Any] = {"rotorpy_version": rp_version, "target_relative": TARGET_REL}
    say = (lambda s: None) if args.json else (lambda s: sys.stdout.write(s + "\n"))
    say(f"quadlog plant vs RotorPy {rp_version} (matched parameters, gravity {G} m/s^2)")
    out["wrench"] = []
    cases: list[tuple[str, float | None]] = [(name, None) for name in args.vehicle or VEHICLES]
    cases.append((cases[0][0], FLAP_CHECK))
    for name, kfl in cases:
        r = compare_wrench(name, n, args.seed, kfl)
        out["wrench"].append(r)
        what = f"{name}" if kfl is None else f"{name} with k_flap = {kfl:g} kg m/rad in both"
        say(f"\n[1] wrench, {what}, {n} sampled states: " + ("PASS" if r["pass"] else "FAIL"))
        for msg in r["parameter_mismatches"]:
            say(f"    parameter mismatch: {msg}")
        say("    comp     RMS(RotorPy)   max |diff|   max/RMS     max/own")
        for c, d in r["components"].items():
            say(
                f"    {c:4s}  {d['rms_rotorpy']:12.5g}  {d['max_abs_diff']:11.3g}  "
                f"{d['max_rel_to_rms']:9.2e}  {d['max_rel_to_own']:9.2e}"
            )
    out["flight"] = []
    for name in args.vehicle or VEHICLES:
        r = compare_flight(name, dur, not args.rotorpy_default_tolerances)
        out["flight"].append(r)
        ti = r["trajectory"]
        say(
            f"\n[2] flight, {name}: circle r {ti['radius_m']} m at {ti['speed_m_s']} m/s, "
            f"wind {r['wind_zup_m_s']} m/s (z-up), RotorPy SE3Control in both, 1 kHz; "
            f"RotorPy integrator {r['rotorpy_integrator']}"
        )
        say(f"    RotorPy's own tracking RMSE {r['rotorpy_tracking_rmse_m']:.4f} m")
        say("    second  max|dp| m   max|dv| m/s   (options off: max|dp| m, max|dv| m/s)")
        for row in r["per_second"]:
            say(
                f"    {row['second']:6d}  {row['max_dp_m']:9.2e}  {row['max_dv_m_s']:11.2e}"
                f"    ({row['max_dp_options_off_m']:9.2e}, {row['max_dv_options_off_m_s']:9.2e})"
            )
    if args.json:
        sys.stdout.write(json.dumps(out) + "\n")
    ok = all(r["pass"] for r in out["wrench"])
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
