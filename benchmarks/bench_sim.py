#!/usr/bin/env python
"""Speed benchmark of quadlog's compiled simulator and laws, against RotorPy and plain numpy.

Run from the repository root::

    .venv/bin/python benchmarks/bench_sim.py            # full run (about a minute)
    .venv/bin/python benchmarks/bench_sim.py --quick    # smoke run (a few seconds)
    .venv/bin/python benchmarks/bench_sim.py --json     # one JSON object on stdout

It measures, in one process and one run:

1. the quadlog closed-loop simulator (one vehicle, RK4 physics at the scenario's 1 kHz, the
   paper's Test #1 circle r = 1.8 m at 4 m/s, method ``drag_utilization``): simulated seconds
   per wall second, end to end (``simulate``) and for the compiled kernel alone
   (``quadlog.sim.engine.run_closed_loop``, timed by wrapping the name that
   ``quadlog.sim.simulate`` calls for the duration of the benchmark); once with the default
   plant and once with every ``[plant]`` option on (per-rotor H-force with omega x r,
   flapping, translational lift, thrust-map error, battery sag; quadratic drag on the norm);
2. RotorPy (optional extra ``bench``) flying the same circle at the same 1 kHz step with its own
   SE3 controller and ``Multirotor`` model, normalised the same way;
3. the eight compiled laws of ``quadlog.core.laws.run_law`` over recorded arrays (samples per
   second), beside a plain per-sample numpy loop implementing the same equations, whose output
   is checked against ``run_law`` so that both time the same computation.

The machine running this is usually shared: absolute numbers are noisy; compare the ratios
printed within one run.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import platform
import statistics
import sys
import time
import traceback
from pathlib import Path
from typing import Any

# Headless: RotorPy imports matplotlib.pyplot at import time. Only this process is affected.
os.environ.setdefault("MPLBACKEND", "Agg")

_REPO = Path(__file__).resolve().parents[1]
if str(_REPO) not in sys.path:  # running from a bare checkout without an editable install
    sys.path.insert(0, str(_REPO))

import numpy as np  # noqa: E402

TARGET_SIM_X_REALTIME = 2000.0
TARGET_VS_ROTORPY = 1000.0
TARGET_LAW_SAMPLES_PER_S = 10e6

CIRCLE_RADIUS = 1.8  # m
CIRCLE_SPEED = 4.0  # m/s
CIRCLE_HEIGHT = 1.0  # m (RotorPy is z-up; quadlog's test1 flies at 1 m too)
PHYSICS_RATE = 1000.0  # Hz

# The 5-inch law parameters of the brief.
LAW_MASS = 0.65
LAW_KP = [2.7, 2.6, 1.6]
LAW_KD = [10.8, 10.4, 6.4]
LAW_D = [0.28, 0.26, 0.0]
LAW_GAMMA = [0.07] * 3
LAW_L_DO = [0.4] * 3
LAW_L_WSO = [0.4] * 3


# --------------------------------------------------------------------------------------------
# helpers


def _stats(times: list[float]) -> dict[str, float]:
    return {"median_s": statistics.median(times), "min_s": min(times), "n": len(times)}


def _fmt_rate(x: float | None, unit: str = "") -> str:
    if x is None or not math.isfinite(x):
        return "n/a"
    for div, suf in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= div:
            return f"{x / div:.2f} {suf}{unit}"
    return f"{x:.3g} {unit}"


def _verdict(ok: bool | None) -> str:
    return "n/a " if ok is None else ("PASS" if ok else "FAIL")


# --------------------------------------------------------------------------------------------
# 1. quadlog closed-loop simulator


# Every plant option on (quadlog.sim.scenario.Plant), at magnitudes a 6-inch frame could have:
# the per-rotor H-force equal to the vehicle's D in hover (with omega x r), blade flapping,
# translational lift, a 3 % thrust-map error, battery sag, and quadratic drag on the airspeed norm.
ALL_PLANT_OPTIONS = {
    "rotor_drag": "from_d",
    "flapping": 1e-6,  # kg m/rad
    "translational_lift": 3e-3,  # kg/m
    "thrust_map_error": 0.03,
    "battery_sag": 0.02,  # 1/min
}
ALL_QUADRATIC = [0.01, 0.01, 0.02]  # 1/m, on the airspeed norm


def with_all_plant_options(sc: Any) -> Any:
    """Scenario ``sc`` with every aerodynamic and actuator option of the plant on."""
    import dataclasses

    from quadlog.sim.scenario import Plant

    veh = dataclasses.replace(
        sc.vehicle,
        plant=Plant(
            rotor_drag_from_d=True,
            flapping=ALL_PLANT_OPTIONS["flapping"],
            translational_lift=ALL_PLANT_OPTIONS["translational_lift"],
            thrust_map_error=ALL_PLANT_OPTIONS["thrust_map_error"],
            battery_sag=ALL_PLANT_OPTIONS["battery_sag"],
        ),
        drag_quadratic=np.array(ALL_QUADRATIC),
        drag_quadratic_form="norm",
    )
    assert veh.plant.rotor_aero
    return dataclasses.replace(sc, vehicle=veh)


def bench_quadlog_sim(duration: float, repeats: int, all_options: bool = False) -> dict[str, Any]:
    from quadlog.sim import load_scenario, simulate

    sim_mod = sys.modules[
        "quadlog.sim.simulate"
    ]  # the attribute quadlog.sim.simulate is the function
    sc = load_scenario("test1")
    if all_options:
        sc = with_all_plant_options(sc)
    if abs(sc.physics_rate - PHYSICS_RATE) > 1e-9:
        msg = f"scenario test1 physics rate is {sc.physics_rate} Hz, the benchmark expects 1000 Hz"
        raise RuntimeError(msg)

    t0 = time.perf_counter()
    warm = simulate(sc, "drag_utilization", seed=0, duration=duration)  # numba load/compile
    warmup_s = time.perf_counter() - t0

    kernel_times: list[float] = []
    original = sim_mod.run_closed_loop

    def timed_kernel(*args: Any) -> Any:
        k0 = time.perf_counter()
        out = original(*args)
        kernel_times.append(time.perf_counter() - k0)
        return out

    e2e: list[float] = []
    sim_mod.run_closed_loop = timed_kernel
    try:
        for _ in range(repeats):
            t0 = time.perf_counter()
            run = simulate(sc, "drag_utilization", seed=0, duration=duration)
            e2e.append(time.perf_counter() - t0)
    finally:
        sim_mod.run_closed_loop = original
    if len(kernel_times) != len(e2e):
        msg = "kernel wrapper was not called once per simulate(); kernel time unavailable"
        raise RuntimeError(msg)

    if run.diverged:  # a run cut short would time fewer steps than it claims
        msg = f"the benchmark flight diverged at {run.diverged_at} s ({run.divergence_cause})"
        raise RuntimeError(msg)
    sim_seconds = duration  # the kernel integrates exactly round(duration * physics_rate) steps
    se = _stats(e2e)
    sk = _stats(kernel_times)
    return {
        "scenario": sc.id,
        "vehicle": sc.vehicle.name,
        "plant_options": ALL_PLANT_OPTIONS | {"quadratic_norm": ALL_QUADRATIC}
        if all_options
        else "off (the default plant)",
        "method": "drag_utilization",
        "physics_rate_hz": sc.physics_rate,
        "attitude_rate_hz": sc.attitude_rate,
        "translation_rate_hz": sc.translation_rate,
        "integrator": "RK4 (fixed step)",
        "sim_duration_s": sim_seconds,
        "physics_steps": round(duration * sc.physics_rate),
        "log_rows": len(run.log),
        "rmse_m": float(run.rmse),
        "diverged": bool(run.diverged),
        "same_as_warmup": bool(np.array_equal(run.log.p, warm.log.p)),
        "warmup_s": warmup_s,
        "end_to_end": {
            **se,
            "x_realtime_median": sim_seconds / se["median_s"],
            "x_realtime_best": sim_seconds / se["min_s"],
        },
        "kernel": {
            **sk,
            "x_realtime_median": sim_seconds / sk["median_s"],
            "x_realtime_best": sim_seconds / sk["min_s"],
        },
        "_log": run.log,
    }


# --------------------------------------------------------------------------------------------
# 2. RotorPy


def bench_rotorpy(t_final: float, repeats: int, vehicle: str) -> dict[str, Any]:
    """RotorPy flying the circle at 1 kHz. Raises on any failure (the caller reports why)."""
    from importlib import metadata

    version = metadata.version("rotorpy")
    import importlib

    import rotorpy.environments as rp_env
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.environments import Environment
    from rotorpy.vehicles.multirotor import Multirotor

    try:  # rotorpy 1.x/2.x spell it CircularTraj in some releases; 3.0 has ThreeDCircularTraj
        from rotorpy.trajectories.circular_traj import ThreeDCircularTraj as _Circ

        traj_name = "ThreeDCircularTraj"
    except ImportError:  # pragma: no cover - depends on the installed version
        from rotorpy.trajectories.circular_traj import CircularTraj as _Circ  # type: ignore

        traj_name = "CircularTraj"

    qp = importlib.import_module(f"rotorpy.vehicles.{vehicle}_params").quad_params
    freq = CIRCLE_SPEED / (2.0 * math.pi * CIRCLE_RADIUS)  # Hz

    def make_env() -> Any:
        if traj_name == "ThreeDCircularTraj":
            traj = _Circ(
                center=np.array([0.0, 0.0, CIRCLE_HEIGHT]),
                radius=np.array([CIRCLE_RADIUS, CIRCLE_RADIUS, 0.0]),
                freq=np.array([freq, freq, 0.0]),
                yaw_bool=False,
            )
        else:  # pragma: no cover
            traj = _Circ(
                center=np.array([0.0, 0.0, CIRCLE_HEIGHT]), radius=CIRCLE_RADIUS, freq=freq
            )
        flat0 = traj.update(0.0)
        hover = math.sqrt(qp["mass"] * 9.81 / (qp["num_rotors"] * qp["k_eta"]))
        # start on the circle at the reference velocity, as quadlog's scenario does
        init = {
            "x": np.asarray(flat0["x"], float).copy(),
            "v": np.asarray(flat0["x_dot"], float).copy(),
            "q": np.array([0.0, 0.0, 0.0, 1.0]),  # [i, j, k, w]
            "w": np.zeros(3),
            "wind": np.zeros(3),
            "rotor_speeds": np.full(qp["num_rotors"], hover),
        }
        return Environment(
            vehicle=Multirotor(qp, initial_state=init),
            controller=SE3Control(qp),
            trajectory=traj,
            sim_rate=PHYSICS_RATE,
        )  # t_step = 1/sim_rate = 0.001 s

    # time rotorpy.simulate.simulate (the integration loop) alone as well as Environment.run
    inner_times: list[float] = []
    original = rp_env.simulate

    def timed_simulate(*args: Any, **kw: Any) -> Any:
        k0 = time.perf_counter()
        out = original(*args, **kw)
        inner_times.append(time.perf_counter() - k0)
        return out

    def one_run(tf: float) -> tuple[float, dict[str, Any], float]:
        env = make_env()
        sink = io.StringIO()
        with contextlib.redirect_stdout(sink):
            t0 = time.perf_counter()
            res = env.run(
                t_final=tf,
                use_mocap=False,
                terminate=False,
                plot=False,
                animate_bool=False,
                verbose=False,
            )
            wall = time.perf_counter() - t0
        return wall, res, env.t_step

    one_run(min(0.05, t_final))  # warm-up: imports, first-call caches
    walls: list[float] = []
    rp_env.simulate = timed_simulate
    try:
        for _ in range(repeats):
            wall, res, t_step = one_run(t_final)
            walls.append(wall)
    finally:
        rp_env.simulate = original

    n_samples = len(res["time"])
    sim_seconds = (n_samples - 1) * t_step  # its loop stops at t >= t_final, often one step late
    exit_status = getattr(res["exit"], "name", str(res["exit"]))
    e = np.asarray(res["state"]["x"]) - np.asarray(res["flat"]["x"])
    half = n_samples // 2
    track_rmse = float(np.sqrt(np.mean(np.sum(e[half:] ** 2, axis=1))))
    sw = _stats(walls)
    si = _stats(inner_times)
    return {
        "version": version,
        "vehicle": f"{vehicle}_params",
        "controller": "SE3Control",
        "trajectory": traj_name,
        "freq_hz": freq,
        "t_step_s": t_step,
        "integrator": "scipy solve_ivp RK45 (adaptive) per 1 ms step",
        "t_final_requested_s": t_final,
        "sim_duration_s": sim_seconds,
        "physics_steps": n_samples - 1,
        "exit": exit_status,
        "tracking_rmse_second_half_m": track_rmse,
        "end_to_end": {
            **sw,
            "x_realtime_median": sim_seconds / sw["median_s"],
            "x_realtime_best": sim_seconds / sw["min_s"],
        },
        "simulate_loop": {
            **si,
            "x_realtime_median": sim_seconds / si["median_s"],
            "x_realtime_best": sim_seconds / si["min_s"],
        },
    }


# --------------------------------------------------------------------------------------------
# 3. laws over recorded arrays


def law_inputs(log: Any, n: int) -> dict[str, np.ndarray]:
    """``n`` samples built by tiling a simulated Test #1 log (times kept strictly increasing)."""
    m = len(log)
    reps = -(-n // m)
    dt = float(np.median(np.diff(log.t)))

    def tile(a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, dtype=np.float64)
        out = np.tile(a, (reps, 1)) if a.ndim == 2 else np.tile(a, reps)
        return np.ascontiguousarray(out[:n])

    return {
        "t": np.arange(n, dtype=np.float64) * dt,
        "p": tile(log.p),
        "v": tile(log.v),
        "q": tile(log.q),
        "p_d": tile(log.vec("p_d")),
        "v_d": tile(log.vec("v_d")),
        "a_d": tile(log.vec("a_d")),
        "thrust": tile(log["thrust"]),
    }


def numpy_law(
    method: int,
    prm: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    q: np.ndarray,
    p_d: np.ndarray,
    v_d: np.ndarray,
    a_d: np.ndarray,
    thrust: np.ndarray,
    x0: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The eight laws and observers of ``quadlog.core.laws`` as a plain per-sample numpy loop.

    Written the way one would without a compiler: 3x3 matrices, ``@`` products, ``np.diag``.
    """
    from quadlog.conventions import G

    m = prm[0]
    Kp = np.diag(prm[1:4])
    Kd = np.diag(prm[4:7])
    D = np.diag(prm[7:10])
    Gam = np.diag(prm[10:13])
    Ldo = np.diag(prm[13:16])
    Lw = np.diag(prm[16:19])
    e3 = np.array([0.0, 0.0, 1.0])
    n = t.shape[0]
    F_out = np.empty((n, 3))
    est_out = np.empty((n, 3))
    x_out = np.empty((n, 3))
    x = np.array(x0, dtype=np.float64)
    for k in range(n):
        qw, qx, qy, qz = q[k] / np.linalg.norm(q[k])
        R = np.array(
            [
                [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
                [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
                [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
            ]
        )
        Lam = m * R @ D @ R.T
        vk = v[k]
        e_p = p_d[k] - p[k]
        v_r = v_d[k] + Kp @ e_p
        a_r = a_d[k] + Kp @ (v_d[k] - vk)
        s = v_r - vk
        F0 = -m * G * e3 + m * a_r + Kd @ s
        F1 = F0 + Lam @ v_r
        est = np.zeros(3)
        if method == 0:  # baseline
            F = F0
        elif method == 1:  # compensation
            F = F0 + Lam @ vk
        elif method == 2:  # drag_utilization
            F = F1
        elif method == 3:  # adaptive
            Q = np.diag(R.T @ v_r)
            F = F0 + m * R @ Q @ x
            est = x.copy()
        elif method in (4, 5):  # do, du_do
            dhat = x + m * Ldo @ vk
            F = (F0 if method == 4 else F1) - dhat
            est = dhat
        elif method == 6:  # wso
            vw_hat = x + Lw @ vk
            F = F1 - Lam @ vw_hat
            est = vw_hat
        else:  # faessler: R_ref from the drag's flatness, heading from R
            xh = np.array([R[0, 0], R[1, 0], 0.0]) / np.hypot(R[0, 0], R[1, 0])
            yc = np.array([-xh[1], xh[0], 0.0])
            b1 = np.cross(a_d[k] - G * e3 + D[0, 0] * v_d[k], yc)
            b1 /= np.linalg.norm(b1)
            b2 = np.cross(b1, a_d[k] - G * e3 + D[1, 1] * v_d[k])
            b2 /= np.linalg.norm(b2)
            R_ref = np.column_stack([b1, b2, np.cross(b1, b2)])
            F = F0 + m * R_ref @ D @ R_ref.T @ v_d[k]
        x_out[k] = x
        F_out[k] = F
        est_out[k] = est
        if k + 1 < n:
            dt = t[k + 1] - t[k]
            b3 = R[:, 2]
            fk = thrust[k]
            if np.isnan(fk):
                fk = max(-(F @ b3), 0.0)
            F_app = -fk * b3
            if method == 3:
                Q = np.diag(R.T @ v_r)
                x = np.maximum(x + dt * (Gam @ Q @ (R.T @ s)), 0.0)
            elif method in (4, 5):
                pred = m * Ldo @ vk + F_app + m * G * e3
                if method == 5:
                    pred = pred - Lam @ vk
                x = x + dt * (-Ldo @ x - Ldo @ pred)
            elif method == 6:
                mu_dot = -Lw @ R @ D @ R.T @ x - (1.0 / m) * Lw @ (
                    Lam @ Lw @ vk + F_app - Lam @ vk + m * G * e3
                )
                x = x + dt * mu_dot
    return F_out, est_out, x_out


def bench_laws(
    log: Any, n_law: int, n_numpy: int, repeats: int, numpy_methods: list[str]
) -> dict[str, Any]:
    from quadlog.core.laws import METHODS, law_params, method_id, run_law, run_law_into

    prm = law_params(LAW_MASS, LAW_KP, LAW_KD, LAW_D, LAW_GAMMA, LAW_L_DO, LAW_L_WSO)
    big = law_inputs(log, n_law)
    x0 = np.zeros(3)
    args_order = ("t", "p", "v", "q", "p_d", "v_d", "a_d", "thrust")

    def call(mid: int, arrs: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
        return run_law(mid, prm, *(arrs[k] for k in args_order), x0)

    small = {k: a[:2000] for k, a in big.items()}
    t0 = time.perf_counter()
    for name in METHODS:  # warm-up: load the cached compilation (one specialisation for all)
        call(method_id(name), small)
    warmup_s = time.perf_counter() - t0

    out: dict[str, Any] = {"n_samples": n_law, "warmup_s": warmup_s, "methods": {}}
    bufs = tuple(np.empty((n_law, 3)) for _ in range(3))
    run_law_into(0, prm, *(small[k] for k in args_order), x0, *(b[:2000] for b in bufs))
    for name in METHODS:
        mid = method_id(name)
        times = []
        times_alloc = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            run_law_into(mid, prm, *(big[k] for k in args_order), x0, *bufs)
            times.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            F, _est, _x = call(mid, big)
            times_alloc.append(time.perf_counter() - t0)
        assert np.array_equal(F, bufs[0])
        st = _stats(times)
        sta = _stats(times_alloc)
        out["methods"][name] = {
            **st,
            "samples_per_s_median": n_law / st["median_s"],
            "samples_per_s_best": n_law / st["min_s"],
            "with_allocation_samples_per_s_median": n_law / sta["median_s"],
            "finite": bool(np.all(np.isfinite(F))),
        }

    ref = {k: a[:n_numpy] for k, a in big.items()}
    for name in numpy_methods:
        mid = method_id(name)
        t0 = time.perf_counter()
        Fn, En, Xn = numpy_law(mid, prm, *(ref[k] for k in args_order), x0)
        wall = time.perf_counter() - t0
        Fc, Ec, Xc = call(mid, ref)
        diff = max(
            float(np.max(np.abs(Fn - Fc))),
            float(np.max(np.abs(En - Ec))),
            float(np.max(np.abs(Xn - Xc))),
        )
        rec = out["methods"][name]
        rec["numpy"] = {
            "n_samples": n_numpy,
            "wall_s": wall,
            "samples_per_s": n_numpy / wall,
            "max_abs_diff": diff,
            "matches": diff <= 1e-9,
            "speedup_median": rec["samples_per_s_median"] / (n_numpy / wall),
            "speedup_best": rec["samples_per_s_best"] / (n_numpy / wall),
        }
    return out


# --------------------------------------------------------------------------------------------
# the same kernel at another revision (is the default plant slower than it was?)


def bench_against_revision(rev: str, rounds: int, duration: float) -> dict[str, Any]:
    """The default plant's kernel time at ``rev`` (a git revision of this repository, exported
    with ``git archive`` to a temporary directory) and in this tree, measured in alternating
    subprocesses (``--quick --no-rotorpy --json``, each tree's own bench_sim.py), ``rounds``
    each: the medians of their kernel medians and the ratio."""
    import subprocess
    import tarfile
    import tempfile

    with tempfile.TemporaryDirectory(prefix="quadlog-rev-") as tmp:
        arch = subprocess.run(
            ["git", "-C", str(_REPO), "archive", "--format=tar", rev],
            capture_output=True,
            check=True,
        ).stdout
        with tarfile.open(fileobj=io.BytesIO(arch)) as tf:
            tf.extractall(tmp, filter="data")
        trees = {"this tree": _REPO, rev: Path(tmp)}
        times: dict[str, list[float]] = {k: [] for k in trees}
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        for rnd in range(rounds + 1):  # round 0 compiles (numba caches beside each tree)
            for label, root in trees.items():
                out = subprocess.run(
                    [
                        sys.executable,
                        str(root / "benchmarks" / "bench_sim.py"),
                        "--quick",
                        "--no-rotorpy",
                        "--json",
                        "--sim-duration",
                        str(duration),
                    ],
                    capture_output=True,
                    text=True,
                    check=True,
                    env=env | {"PYTHONPATH": str(root)},
                    cwd=root,
                )
                if rnd > 0:
                    rep = json.loads(out.stdout)
                    times[label].append(rep["quadlog_sim"]["kernel"]["median_s"])
    med = {k: statistics.median(v) for k, v in times.items()}
    return {
        "revision": rev,
        "rounds": rounds,
        "kernel_median_s": med,
        "kernel_runs_s": times,
        "this_over_revision": med["this tree"] / med[rev],
    }


# --------------------------------------------------------------------------------------------
# report


def build_report(args: argparse.Namespace) -> tuple[dict[str, Any], list[str]]:
    import numba

    lines: list[str] = []
    say = lines.append
    report: dict[str, Any] = {
        "quick": bool(args.quick),
        "note": "shared, noisy machine: absolute timings vary run to run; compare the ratios "
        "measured within one run",
        "machine": {
            "python": platform.python_version(),
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "numpy": np.__version__,
            "numba": numba.__version__,
            "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
        },
        "targets": {
            "sim_x_realtime": TARGET_SIM_X_REALTIME,
            "vs_rotorpy": TARGET_VS_ROTORPY,
            "law_samples_per_s": TARGET_LAW_SAMPLES_PER_S,
        },
    }
    mach = report["machine"]
    say("quadlog speed benchmark" + (" (--quick)" if args.quick else ""))
    say(
        "NOTE: this machine is shared and noisy; absolute timings vary from run to run. "
        "Compare the ratios, which are measured within this one run."
    )
    say(
        f"python {mach['python']}, numpy {mach['numpy']}, numba {mach['numba']}, "
        f"{mach['cpu_count']} CPUs, OPENBLAS_CORETYPE="
        f"{mach['OPENBLAS_CORETYPE'] if mach['OPENBLAS_CORETYPE'] is not None else '(unset)'}"
    )
    say("")

    # 1 ---------------------------------------------------------------------------------------
    sim = bench_quadlog_sim(args.sim_duration, args.sim_repeats)
    log = sim.pop("_log")
    report["quadlog_sim"] = sim
    sim_all = bench_quadlog_sim(args.sim_duration, args.sim_repeats, all_options=True)
    sim_all.pop("_log")
    report["quadlog_sim_all_plant_options"] = sim_all
    e2e, ker = sim["end_to_end"], sim["kernel"]
    e2e_all, ker_all = sim_all["end_to_end"], sim_all["kernel"]
    say(
        f"[1] quadlog closed-loop simulator: scenario {sim['scenario']} ({sim['vehicle']}, "
        f"{sim['method']}), circle r {CIRCLE_RADIUS} m at {CIRCLE_SPEED} m/s"
    )
    say(
        f"    physics {sim['physics_rate_hz']:.0f} Hz {sim['integrator']}, attitude "
        f"{sim['attitude_rate_hz']:.0f} Hz, translation/log {sim['translation_rate_hz']:.0f} Hz; "
        f"{sim['sim_duration_s']:.1f} s simulated = {sim['physics_steps']} steps per run, "
        f"{e2e['n']} timed runs after 1 warm-up ({sim['warmup_s']:.2f} s)"
    )
    say(
        f"    rmse {sim['rmse_m']:.4f} m (every plant option on: {sim_all['rmse_m']:.4f} m), "
        f"diverged {sim['diverged']}, repeat identical to warm-up {sim['same_as_warmup']}"
    )
    say(f"    plant options on: {sim_all['plant_options']}")
    say(
        f"    {'':<34}{'median wall':>12}{'min wall':>11}{'x real time (med)':>19}"
        f"{'x real time (best)':>20}"
    )
    for label, r in (
        ("simulate() end-to-end", e2e),
        ("run_closed_loop kernel", ker),
        ("simulate(), plant options on", e2e_all),
        ("kernel, plant options on", ker_all),
    ):
        say(
            f"    {label:<34}{r['median_s'] * 1e3:>9.2f} ms{r['min_s'] * 1e3:>8.2f} ms"
            f"{r['x_realtime_median']:>19.0f}{r['x_realtime_best']:>20.0f}"
        )
    say("")

    # 2 ---------------------------------------------------------------------------------------
    rp: dict[str, Any] | None = None
    if args.no_rotorpy:
        report["rotorpy"] = {"error": "skipped (--no-rotorpy)"}
        say("[2] RotorPy: skipped (--no-rotorpy)")
    else:
        try:
            rp = bench_rotorpy(args.rotorpy_seconds, args.rotorpy_repeats, args.rotorpy_vehicle)
            report["rotorpy"] = rp
        except ImportError as exc:
            why = (
                f"RotorPy is not importable ({exc}); install the benchmark extra: "
                ".venv/bin/pip install rotorpy (extra 'bench' of quadlog)"
            )
            report["rotorpy"] = {"error": why}
        except Exception as exc:
            tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
            report["rotorpy"] = {"error": f"RotorPy run failed: {tb}"}
        if rp is None:
            say(f"[2] RotorPy: NOT MEASURED -- {report['rotorpy']['error']}")
        else:
            say(
                f"[2] RotorPy {rp['version']}: {rp['vehicle']} Multirotor, {rp['controller']}, "
                f"{rp['trajectory']} (r {CIRCLE_RADIUS} m, {rp['freq_hz']:.4f} Hz = "
                f"{CIRCLE_SPEED} m/s), t_step {rp['t_step_s']:g} s, {rp['integrator']}"
            )
            say(
                f"    {rp['sim_duration_s']:.3f} s simulated = {rp['physics_steps']} steps per run "
                f"(t_final {rp['t_final_requested_s']:g} s), exit {rp['exit']}, tracking rmse "
                f"(2nd half) {rp['tracking_rmse_second_half_m']:.4f} m, "
                f"{rp['end_to_end']['n']} timed runs after 1 warm-up"
            )
            say(
                f"    {'':<22}{'median wall':>12}{'min wall':>11}{'x real time (med)':>19}"
                f"{'x real time (best)':>20}"
            )
            for label, r in (
                ("Environment.run()", rp["end_to_end"]),
                ("simulate() loop", rp["simulate_loop"]),
            ):
                say(
                    f"    {label:<22}{r['median_s']:>10.2f} s{r['min_s']:>9.2f} s"
                    f"{r['x_realtime_median']:>19.3f}{r['x_realtime_best']:>20.3f}"
                )
    say("")

    # 3 ---------------------------------------------------------------------------------------
    laws = bench_laws(log, args.n_law, args.n_numpy, args.law_repeats, args.numpy_methods)
    report["laws"] = laws
    say(
        f"[3] compiled laws over {laws['n_samples']:,} recorded samples (Test #1 log "
        f"tiled, 5-inch parameters), {args.law_repeats} timed runs each; numpy per-sample loop "
        f"on {args.n_numpy:,} samples. Times are run_law_into (outputs into reused buffers); "
        f"'alloc/s' is run_law, which also allocates and first-touches three fresh (N, 3) outputs"
    )
    say(
        f"    {'method':<18}{'median':>10}{'best':>10}{'samples/s (med)':>17}"
        f"{'alloc/s':>10}{'numpy loop/s':>14}{'speedup (med)':>15}{'max |diff|':>12}"
    )
    for name, r in laws["methods"].items():
        npr = r.get("numpy")
        np_rate = _fmt_rate(npr["samples_per_s"]) if npr else "-"
        sp = f"{npr['speedup_median']:.0f}x" if npr else "-"
        df = f"{npr['max_abs_diff']:.1e}" if npr else "-"
        say(
            f"    {name:<18}{r['median_s'] * 1e3:>7.1f} ms{r['min_s'] * 1e3:>7.1f} ms"
            f"{_fmt_rate(r['samples_per_s_median']):>17}"
            f"{_fmt_rate(r['with_allocation_samples_per_s_median']):>10}{np_rate:>14}{sp:>15}{df:>12}"
        )
    say("")

    # targets and ratios --------------------------------------------------------------------
    checks: list[dict[str, Any]] = []

    def check(name: str, value: float | None, target: float, unit: str, basis: str) -> None:
        ok = None if value is None else value >= target
        checks.append({"name": name, "value": value, "target": target, "pass": ok, "basis": basis})
        val = "not measured" if value is None else f"{value:,.0f}{unit}"
        say(f"    [{_verdict(ok)}] {name:<44} {val:>18}   (target >= {target:,.0f}{unit}; {basis})")

    ratio_med = ratio_best = ratio_kernel_loop = ratio_all = ratio_all_kernel = None
    if rp is not None:
        ratio_all = e2e_all["x_realtime_median"] / rp["end_to_end"]["x_realtime_median"]
        ratio_all_kernel = ker_all["x_realtime_median"] / rp["simulate_loop"]["x_realtime_median"]
        ratio_med = e2e["x_realtime_median"] / rp["end_to_end"]["x_realtime_median"]
        ratio_best = e2e["x_realtime_best"] / rp["end_to_end"]["x_realtime_best"]
        ratio_kernel_loop = ker["x_realtime_median"] / rp["simulate_loop"]["x_realtime_median"]
    report["ratios"] = {
        "quadlog_vs_rotorpy_end_to_end_median": ratio_med,
        "quadlog_vs_rotorpy_end_to_end_best": ratio_best,
        "quadlog_kernel_vs_rotorpy_loop_median": ratio_kernel_loop,
        "quadlog_all_plant_options_vs_rotorpy_end_to_end_median": ratio_all,
        "quadlog_all_plant_options_kernel_vs_rotorpy_loop_median": ratio_all_kernel,
        "plant_options_on_over_off_kernel_time_median": ker_all["median_s"] / ker["median_s"],
        "law_vs_numpy_median": {
            k: r["numpy"]["speedup_median"] for k, r in laws["methods"].items() if "numpy" in r
        },
        "law_vs_numpy_best": {
            k: r["numpy"]["speedup_best"] for k, r in laws["methods"].items() if "numpy" in r
        },
    }
    say("Ratios (same run):")
    say(
        "    kernel time with every plant option on / off: "
        f"{ker_all['median_s'] / ker['median_s']:.2f} (medians)"
    )
    if rp is not None:
        say(
            f"    quadlog / RotorPy simulated-s per wall-s: {ratio_med:,.0f}x (medians, end to end), "
            f"{ratio_best:,.0f}x (best runs), {ratio_kernel_loop:,.0f}x (kernel vs RotorPy's "
            f"simulate loop, medians)"
        )
        say(
            f"    with every plant option on: {ratio_all:,.0f}x (medians, end to end), "
            f"{ratio_all_kernel:,.0f}x (kernel vs RotorPy's simulate loop, medians)"
        )
    else:
        say("    quadlog / RotorPy: not measured (see [2])")
    for k, r in laws["methods"].items():
        if "numpy" in r:
            npr = r["numpy"]
            say(
                f"    run_law {k:<17} vs numpy loop: {npr['speedup_median']:,.0f}x (median), "
                f"{npr['speedup_best']:,.0f}x (best); outputs agree to {npr['max_abs_diff']:.1e} "
                f"({'OK' if npr['matches'] else 'MISMATCH > 1e-9'})"
            )
    say("")
    say("Targets (PASS/FAIL on medians):")
    check(
        "simulator, simulate() end-to-end, x real time",
        e2e["x_realtime_median"],
        TARGET_SIM_X_REALTIME,
        "x",
        "median",
    )
    check(
        "simulator, compiled kernel alone, x real time",
        ker["x_realtime_median"],
        TARGET_SIM_X_REALTIME,
        "x",
        "median, informational",
    )
    check(
        "simulator vs RotorPy at 1 kHz (end-to-end)",
        ratio_med,
        TARGET_VS_ROTORPY,
        "x",
        "median/median",
    )
    check(
        "simulator, every plant option on, vs RotorPy",
        ratio_all,
        TARGET_VS_ROTORPY,
        "x",
        "median/median, end to end",
    )
    for k, r in laws["methods"].items():
        check(
            f"law {k}, samples/s",
            r["samples_per_s_median"],
            TARGET_LAW_SAMPLES_PER_S,
            "",
            "median, reused output buffers",
        )
    if args.against_rev:
        ar = bench_against_revision(args.against_rev, args.rounds, args.sim_duration)
        report["against_revision"] = ar
        say("")
        say(
            f"Default plant, kernel time, this tree / {ar['revision']}: "
            f"{ar['this_over_revision']:.3f} (median of {ar['rounds']} alternating subprocess "
            f"rounds: {ar['kernel_median_s']['this tree'] * 1e3:.2f} ms against "
            f"{ar['kernel_median_s'][ar['revision']] * 1e3:.2f} ms per "
            f"{args.sim_duration:g} s flight)"
        )
    report["checks"] = checks
    mism = [k for k, r in laws["methods"].items() if "numpy" in r and not r["numpy"]["matches"]]
    if mism:
        say(f"WARNING: numpy reference differs from run_law by more than 1e-9 for {mism}")
    return report, lines


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--quick", action="store_true", help="short smoke run (seconds)")
    ap.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object on stdout (the table goes to stderr)",
    )
    ap.add_argument("--sim-duration", type=float, default=30.0, help="quadlog simulated s per run")
    ap.add_argument("--sim-repeats", type=int, default=None, help="timed quadlog runs (5; quick 3)")
    ap.add_argument(
        "--rotorpy-seconds",
        type=float,
        default=None,
        help="RotorPy simulated s per run (3; quick 1)",
    )
    ap.add_argument(
        "--rotorpy-repeats", type=int, default=None, help="timed RotorPy runs (3; quick 1)"
    )
    ap.add_argument(
        "--rotorpy-vehicle",
        default="hummingbird",
        choices=["hummingbird", "crazyflie", "crazyfliebrushless"],
        help="rotorpy.vehicles.<name>_params (default hummingbird, 0.5 kg)",
    )
    ap.add_argument("--no-rotorpy", action="store_true", help="skip the RotorPy comparison")
    ap.add_argument(
        "--against-rev",
        default=None,
        help="also time the default plant's kernel at this git revision (e.g. dd92f0b), in "
        "alternating subprocesses",
    )
    ap.add_argument("--rounds", type=int, default=5, help="rounds for --against-rev (5)")
    ap.add_argument("--n-law", type=int, default=None, help="samples per law run (1e6; quick 2e5)")
    ap.add_argument("--law-repeats", type=int, default=None, help="timed runs per law (5; quick 3)")
    ap.add_argument(
        "--n-numpy", type=int, default=None, help="samples for the numpy loop (20000; quick 3000)"
    )
    ap.add_argument(
        "--numpy-methods",
        default=None,
        help="comma-separated methods for the numpy loop (default all eight)",
    )
    a = ap.parse_args(argv)
    q = a.quick
    a.sim_repeats = a.sim_repeats or (3 if q else 5)
    a.rotorpy_seconds = a.rotorpy_seconds or (1.0 if q else 3.0)
    a.rotorpy_repeats = a.rotorpy_repeats or (1 if q else 3)
    a.n_law = a.n_law or (200_000 if q else 1_000_000)
    a.law_repeats = a.law_repeats or (3 if q else 5)
    a.n_numpy = a.n_numpy or (3_000 if q else 20_000)
    from quadlog.core.laws import METHODS

    if a.numpy_methods is None:
        a.numpy_methods = list(METHODS)
    else:
        a.numpy_methods = [m.strip() for m in a.numpy_methods.split(",") if m.strip()]
        bad = [m for m in a.numpy_methods if m not in METHODS]
        if bad:
            ap.error(f"unknown method(s) {bad}; known: {', '.join(METHODS)}")
    if a.n_numpy > a.n_law:
        ap.error("--n-numpy must not exceed --n-law")
    return a


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    t0 = time.perf_counter()
    report, lines = build_report(args)
    report["total_wall_s"] = time.perf_counter() - t0
    lines.append(f"total benchmark wall time {report['total_wall_s']:.1f} s")
    if args.json:
        print("\n".join(lines), file=sys.stderr)
        print(json.dumps(report, indent=2, default=float))
    else:
        print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
