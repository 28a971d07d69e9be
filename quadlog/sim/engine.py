"""The closed-loop simulator kernel: 6-DoF rigid body, rotors, sensors and the control loops.

Physics (NED/FRD, SI): ``m a = -f b3 + m g e3 + F_drag``, ``J w_dot = tau - w x J w``, rotor
speeds with a first-order lag towards their commands, thrust ``k_f w_i^2`` per rotor, yaw
torque ``c k_f w_i^2``. Drag ``F_drag = -m R D_eff R^T v_a - m R (C |v_ab| v_ab)`` (the
quadratic bluff-body term per body axis, as PX4 and ArduPilot model it, or on the airspeed
norm, ``C ||v_ab|| v_ab``, when ``quadratic_on_norm``) with
``v_a = v - v_w``, ``v_ab = R^T v_a``; ``D_eff = D (sum w_i)/(4 w_hover)`` when the drag is
rotor-speed dependent (rotor drag is proportional to rotor speed), else ``D``. Integrated with
RK4 at the physics rate, quaternion renormalised every step.

Feedback, as on the paper's vehicles: motion capture at ``mocap_rate`` with latency and noise.
The onboard position and velocity come from one of two estimators. ``differentiate``: velocity
is the first-order low-passed finite difference of successive mocap positions, position is
held between mocap samples. ``complementary``: position and velocity are propagated with the
IMU at the physics rate and corrected by each mocap sample against the estimate at its capture
time; the correction is carried forward over the latency as a re-propagation from the capture
time would (EKF2's output predictor): the propagation is linear in ``(p, v)`` with the IMU as a
known input, so a correction ``(dp, dv)`` at the capture time ``t_c`` is ``(dp + (t - t_c)
dv, dv)`` at ``t``, and it is applied to the current estimate and to every buffered estimate
since ``t_c`` (so the next innovation is taken against the corrected past). The filter's error
dynamics are then those of the undelayed filter, whatever the latency. The IMU runs at the
physics rate with white noise and a constant per-flight bias (and, as an option, the rotors'
vibration in the accelerometer); the onboard attitude estimate is the truth with white noise,
or (an option) a complementary filter: gyro-propagated and pulled towards that noisy attitude.

Divergence: at every translational tick the run is checked against the bounds ``lim`` (true
position error from the reference, onboard position estimate error from the truth, tilt of
``b3`` from the vertical) and for non-finite values; the first bound left ends the run, and
``status`` receives ``(time, cause)`` (:data:`DIVERGENCE_CAUSES`; cause 0: none).

Loops: translational law at ``translation_rate`` (the laws of :mod:`quadlog.core.laws`), thrust
``f = -F . b3`` with the measured attitude, held until the next tick, desired attitude, rates
and accelerations from :func:`quadlog.core.attitude.force_to_attitude` with ``F_dot = m j_d``,
``F_ddot = m s_d``; attitude law (eq. 10) at ``attitude_rate``; rotor thrusts from the inverse
allocation, each clipped to its limits.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.core import laws
from quadlog.core.attitude import attitude_torque, force_to_attitude
from quadlog.core.jit import jit, jit_called, jit_inline
from quadlog.core.laws import observer_init
from quadlog.core.random import std_normal
from quadlog.core.rotations import Mat9, quat_to_rot9, rot9_to_quat
from quadlog.sim.fields import Ref, reference, reference_table, wind_at

# the laws of quadlog.core.laws, called at the translational rate instead of inlined into the
# kernel (with the noise draw and the reference called too, the kernel's compile CPU went from
# 68.9 s to 24.1 s; the flights are bitwise the same and no slower)
desired_force = jit_called(laws.desired_force)
observer_update = jit_called(laws.observer_update)

__all__ = [
    "DIVERGENCE_CAUSES",
    "LIM_LAYOUT",
    "LOG_COLUMNS",
    "N_STATE",
    "VEH_LAYOUT",
    "body_wrench",
    "plant_step",
    "run_closed_loop",
]

N_STATE = 17  # p(3) v(3) q(4) w(3) rotor speeds(4)

VEH_LAYOUT = (
    "mass",
    "jx",
    "jy",
    "jz",
    "k_f",
    "torque_coefficient",
    "motor_tau",
    "w_min",
    "w_max",
    "rotor_dependent",
    "d1",
    "d2",
    "d3",
    "c1",
    "c2",
    "c3",
    "w_hover",
    "quadratic_on_norm",
    "rotor_aero",
    "rotor_drag_x",
    "rotor_drag_y",
    "rotor_drag_z",
    "flapping",
    "translational_lift",
    "thrust_gain",
    "battery_sag",
)
"""The kernel's ``veh`` array. ``rotor_aero`` (0/1) switches on the per-rotor aerodynamics of
:func:`body_wrench` (``rotor_drag_*`` kg/rad, ``flapping`` kg m/rad, ``translational_lift``
kg/m, as RotorPy's ``k_d``, ``k_z``, ``k_flap``, ``k_h``); ``thrust_gain`` is the plant's
thrust coefficient over the nominal one (``1 + thrust_map_error``); ``battery_sag`` (1/s) is
the fraction of the commanded rotor speed lost per second of flight."""
VEH_MASS = VEH_LAYOUT.index("mass")
VEH_J = VEH_LAYOUT.index("jx")  # jx, jy, jz
VEH_K_F = VEH_LAYOUT.index("k_f")
VEH_MOTOR_TAU = VEH_LAYOUT.index("motor_tau")
VEH_W_MIN = VEH_LAYOUT.index("w_min")
VEH_W_MAX = VEH_LAYOUT.index("w_max")
VEH_ROTOR_DEPENDENT = VEH_LAYOUT.index("rotor_dependent")
VEH_D = VEH_LAYOUT.index("d1")  # d1, d2, d3
VEH_C = VEH_LAYOUT.index("c1")  # c1, c2, c3
VEH_W_HOVER = VEH_LAYOUT.index("w_hover")
VEH_QUADRATIC_ON_NORM = VEH_LAYOUT.index("quadratic_on_norm")
VEH_ROTOR_AERO = VEH_LAYOUT.index("rotor_aero")
VEH_ROTOR_DRAG = VEH_LAYOUT.index("rotor_drag_x")  # x, y, z
VEH_FLAPPING = VEH_LAYOUT.index("flapping")
VEH_TRANSLATIONAL_LIFT = VEH_LAYOUT.index("translational_lift")
VEH_THRUST_GAIN = VEH_LAYOUT.index("thrust_gain")
VEH_BATTERY_SAG = VEH_LAYOUT.index("battery_sag")

SENS_LAYOUT = (
    "mocap_div",
    "latency_steps",
    "pos_noise",
    "vel_alpha",
    "att_noise",
    "gyro_noise",
    "gyro_bias",
    "acc_noise",
    "acc_bias",
    "estimator",
    "gain_p",
    "gain_v",
    "acc_vibration",
    "vib_phase_1",
    "vib_phase_2",
    "vib_phase_3",
    "vib_phase_4",
    "attitude_estimator",
    "attitude_gain",
    "acc_offset_x",
    "acc_offset_y",
    "acc_offset_z",
)
"""The kernel's ``sens`` array (:func:`quadlog.sim.simulate.sensor_array`)."""
SENS_MOCAP_DIV = SENS_LAYOUT.index("mocap_div")
SENS_LATENCY_STEPS = SENS_LAYOUT.index("latency_steps")
SENS_POS_NOISE = SENS_LAYOUT.index("pos_noise")
SENS_VEL_ALPHA = SENS_LAYOUT.index("vel_alpha")
SENS_ATT_NOISE = SENS_LAYOUT.index("att_noise")
SENS_GYRO_NOISE = SENS_LAYOUT.index("gyro_noise")
SENS_GYRO_BIAS = SENS_LAYOUT.index("gyro_bias")
SENS_ACC_NOISE = SENS_LAYOUT.index("acc_noise")
SENS_ACC_BIAS = SENS_LAYOUT.index("acc_bias")
SENS_ESTIMATOR = SENS_LAYOUT.index("estimator")
SENS_GAIN_P = SENS_LAYOUT.index("gain_p")
SENS_GAIN_V = SENS_LAYOUT.index("gain_v")
SENS_ACC_VIBRATION = SENS_LAYOUT.index("acc_vibration")
SENS_VIB_PHASE = SENS_LAYOUT.index("vib_phase_1")  # rotors 1..4
SENS_ATTITUDE_ESTIMATOR = SENS_LAYOUT.index("attitude_estimator")
SENS_ATTITUDE_GAIN = SENS_LAYOUT.index("attitude_gain")
SENS_ACC_OFFSET = SENS_LAYOUT.index("acc_offset_x")  # x, y, z: a constant accelerometer offset

LIM_LAYOUT = ("position_error_m", "estimate_error_m", "tilt_rad")
"""The kernel's ``lim`` array: the bounds a run must stay within."""
LIM_POSITION_ERROR = LIM_LAYOUT.index("position_error_m")
LIM_ESTIMATE_ERROR = LIM_LAYOUT.index("estimate_error_m")
LIM_TILT = LIM_LAYOUT.index("tilt_rad")

DIVERGENCE_CAUSES: tuple[str, ...] = (
    "",
    "position error beyond its bound",
    "onboard position estimate off the truth beyond its bound",
    "tilt beyond its bound",
    "non-finite state",
)
"""Meaning of ``status[1]``: index 0 is no divergence."""

LOG_COLUMNS: tuple[str, ...] = (
    "t",
    "p_x",
    "p_y",
    "p_z",
    "v_x",
    "v_y",
    "v_z",
    "q_w",
    "q_x",
    "q_y",
    "q_z",
    "omega_x",
    "omega_y",
    "omega_z",
    "acc_x",
    "acc_y",
    "acc_z",
    "thrust",
    "rotor_speed_1",
    "rotor_speed_2",
    "rotor_speed_3",
    "rotor_speed_4",
    "p_d_x",
    "p_d_y",
    "p_d_z",
    "v_d_x",
    "v_d_y",
    "v_d_z",
    "a_d_x",
    "a_d_y",
    "a_d_z",
    "yaw_d",
    "wind_x",
    "wind_y",
    "wind_z",
    "p_true_x",
    "p_true_y",
    "p_true_z",
    "v_true_x",
    "v_true_y",
    "v_true_z",
    "q_true_w",
    "q_true_x",
    "q_true_y",
    "q_true_z",
    "f_des_x",
    "f_des_y",
    "f_des_z",
    "est_1",
    "est_2",
    "est_3",
    "obs_1",
    "obs_2",
    "obs_3",
)
"""Columns of the kernel's log array, one row per translational-loop tick."""


@jit
def _rotor_wrench(
    x: NDArray[np.float64],
    veh: NDArray[np.float64],
    alloc: NDArray[np.float64],
    kf: float,
    bx: float,
    by: float,
    bz: float,
    ds: float,
    nx: float,
    ny: float,
    nz: float,
) -> tuple[float, float, float, float, float, float]:
    """The wrench with the per-rotor aerodynamics (see :func:`_wrench`), given the body
    airspeed ``(bx, by, bz)`` and the centre-of-mass drag factors. Called, not inlined: the
    default plant's code carries only a call in a branch that is never taken."""
    m = veh[VEH_MASS]
    kdx = veh[VEH_ROTOR_DRAG]
    kdy = veh[VEH_ROTOR_DRAG + 1]
    kdz = veh[VEH_ROTOR_DRAG + 2]
    kfl = veh[VEH_FLAPPING]
    kh = veh[VEH_TRANSLATIONAL_LIFT]
    wx, wy, wz = x[10], x[11], x[12]
    frx = 0.0
    fry = 0.0
    frz = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for i in range(4):
        rx = alloc[2, i]
        ry = -alloc[1, i]
        # u_i = u + w x r_i with r_i = (rx, ry, 0)
        ux = bx - wz * ry
        uy = by + wz * rx
        uz = bz + wx * ry - wy * rx
        wi = x[13 + i]
        ti0 = kf * wi * wi
        fz_i = -wi * kdz * uz - (ti0 + kh * (ux * ux + uy * uy))
        hx = -wi * kdx * ux
        hy = -wi * kdy * uy
        frx += hx
        fry += hy
        frz += fz_i
        tx += ry * fz_i + kfl * wi * uy
        ty += -rx * fz_i - kfl * wi * ux
        tz += rx * hy - ry * hx + alloc[3, i] * ti0
    fbx = -m * (ds * veh[VEH_D] * bx + veh[VEH_C] * nx * bx) + frx
    fby = -m * (ds * veh[VEH_D + 1] * by + veh[VEH_C + 1] * ny * by) + fry
    fbz = -m * (ds * veh[VEH_D + 2] * bz + veh[VEH_C + 2] * nz * bz) + frz
    return (fbx, fby, fbz, tx, ty, tz)


@jit_inline
def _wrench(
    x: NDArray[np.float64],
    r: Mat9,
    veh: NDArray[np.float64],
    alloc: NDArray[np.float64],
    w: tuple[float, float, float],
    aero: bool,
) -> tuple[float, float, float, float, float, float]:
    """Body-frame force (N, gravity excluded) and moment (N m) on the vehicle at state ``x``.

    Without the per-rotor aerodynamics (``aero`` false; ``veh[VEH_ROTOR_AERO] == 0``): rotor
    thrusts ``k_f w_i^2`` along ``-b3``, moments from the allocation, the CoM drag of the module
    docstring. With them, each rotor ``i`` at ``r_i`` (FRD, in the plane of the centre of
    mass, from the allocation's arm geometry) sees the local airspeed ``u_i = u + w x r_i``
    and produces, as RotorPy 3.0.0's ``Multirotor.compute_body_wrench``
    (``rotorpy/vehicles/multirotor.py``) does, rewritten from its z-up FLU body into FRD
    (``B = diag(1, -1, -1)`` is a proper rotation, so cross products carry over; RotorPy's
    ``+z`` thrust is ``-b3`` here):

    - thrust ``T_i = k_f w_i^2 + k_h (u_ix^2 + u_iy^2)`` along ``-b3`` (translational lift);
    - the H-force ``H_i = -w_i K u_i``, ``K = diag(k_dx, k_dy, k_dz)`` (rotor drag in the
      disc plane, induced inflow along the axis), applied at the hub;
    - the flapping moment ``k_flap w_i (u_i x b3)`` (RotorPy's ``-k_flap w_i (u_i x z_FLU)``,
      its sign kept);
    - the moment ``r_i x (H_i - T_i b3)`` and the yaw torque ``spin_i c k_f w_i^2``.

    ``k_f`` is the plant's: the nominal one times ``1 + thrust_map_error``
    (``veh[VEH_THRUST_GAIN]``); the controllers' allocation keeps the nominal one.
    """
    m = veh[VEH_MASS]
    kf = veh[VEH_K_F] * veh[VEH_THRUST_GAIN]
    vax = x[3] - w[0]
    vay = x[4] - w[1]
    vaz = x[5] - w[2]
    # body-frame airspeed R^T v_a
    bx = r[0] * vax + r[3] * vay + r[6] * vaz
    by = r[1] * vax + r[4] * vay + r[7] * vaz
    bz = r[2] * vax + r[5] * vay + r[8] * vaz
    ds = 1.0
    if veh[VEH_ROTOR_DEPENDENT] > 0.0:
        ds = (x[13] + x[14] + x[15] + x[16]) / (4.0 * veh[VEH_W_HOVER])
    if veh[VEH_QUADRATIC_ON_NORM] > 0.0:  # quadratic term on the airspeed norm, c_i |u| u_i
        un = math.sqrt(bx * bx + by * by + bz * bz)
        nx = un
        ny = un
        nz = un
    else:  # per body axis, c_i |u_i| u_i
        nx = abs(bx)
        ny = abs(by)
        nz = abs(bz)
    if aero:
        return _rotor_wrench(x, veh, alloc, kf, bx, by, bz, ds, nx, ny, nz)
    t1 = kf * x[13] * x[13]
    t2 = kf * x[14] * x[14]
    t3 = kf * x[15] * x[15]
    t4 = kf * x[16] * x[16]
    f = t1 + t2 + t3 + t4
    tx = alloc[1, 0] * t1 + alloc[1, 1] * t2 + alloc[1, 2] * t3 + alloc[1, 3] * t4
    ty = alloc[2, 0] * t1 + alloc[2, 1] * t2 + alloc[2, 2] * t3 + alloc[2, 3] * t4
    tz = alloc[3, 0] * t1 + alloc[3, 1] * t2 + alloc[3, 2] * t3 + alloc[3, 3] * t4
    fbx = -m * (ds * veh[VEH_D] * bx + veh[VEH_C] * nx * bx)
    fby = -m * (ds * veh[VEH_D + 1] * by + veh[VEH_C + 1] * ny * by)
    fbz = -m * (ds * veh[VEH_D + 2] * bz + veh[VEH_C + 2] * nz * bz) - f
    return (fbx, fby, fbz, tx, ty, tz)


@jit_inline
def _motor_gain(veh: NDArray[np.float64], t: float) -> float:
    """Battery sag: the rotor speed a command reaches, as a fraction of the command, at ``t``
    (``1 - sag t``, floored at 0; exactly 1 without sag)."""
    return max(1.0 - veh[VEH_BATTERY_SAG] * t, 0.0)


@jit_inline
def _deriv(
    x: NDArray[np.float64],
    out: NDArray[np.float64],
    t: float,
    veh: NDArray[np.float64],
    alloc: NDArray[np.float64],
    cmd: NDArray[np.float64],
    w: tuple[float, float, float],
    aero: bool,
) -> None:
    """State derivative into ``out[:17]``; specific force (body) into ``out[17:20]``."""
    m = veh[VEH_MASS]
    r = quat_to_rot9(x[6], x[7], x[8], x[9])
    fbx, fby, fbz, tx, ty, tz = _wrench(x, r, veh, alloc, w, aero)
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = (r[0] * fbx + r[1] * fby + r[2] * fbz) / m
    out[4] = (r[3] * fbx + r[4] * fby + r[5] * fbz) / m
    out[5] = (r[6] * fbx + r[7] * fby + r[8] * fbz) / m + G
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    wx, wy, wz = x[10], x[11], x[12]
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)
    out[7] = 0.5 * (qw * wx + qy * wz - qz * wy)
    out[8] = 0.5 * (qw * wy - qx * wz + qz * wx)
    out[9] = 0.5 * (qw * wz + qx * wy - qy * wx)
    jx, jy, jz = veh[VEH_J], veh[VEH_J + 1], veh[VEH_J + 2]
    out[10] = (tx - (wy * jz * wz - wz * jy * wy)) / jx
    out[11] = (ty - (wz * jx * wx - wx * jz * wz)) / jy
    out[12] = (tz - (wx * jy * wy - wy * jx * wx)) / jz
    tau_m = veh[VEH_MOTOR_TAU]
    gain = _motor_gain(veh, t)
    for i in range(4):
        out[13 + i] = (cmd[i] * gain - x[13 + i]) / tau_m
    out[17] = fbx / m
    out[18] = fby / m
    out[19] = fbz / m


@jit_inline
def _rk4_begin(
    x: NDArray[np.float64],
    kk: NDArray[np.float64],
    t: float,
    veh: NDArray[np.float64],
    cmd: NDArray[np.float64],
) -> None:
    """RK4 stage 0 in ``kk[0]`` was computed with an earlier rotor command (for the IMU): its
    rotor part is refreshed."""
    gain = _motor_gain(veh, t)
    for i in range(4):
        kk[0, 13 + i] = (cmd[i] * gain - x[13 + i]) / veh[VEH_MOTOR_TAU]


@jit_inline
def _rk4_stage(
    x: NDArray[np.float64], kk: NDArray[np.float64], xt: NDArray[np.float64], sg: int, h: float
) -> None:
    """The state at which RK4 stage ``sg`` is evaluated, into ``xt``."""
    for i in range(N_STATE):
        xt[i] = x[i] + h * kk[sg - 1, i]


@jit_inline
def _rk4_end(x: NDArray[np.float64], kk: NDArray[np.float64], dt: float) -> None:
    """The RK4 combination of the four stages into ``x``; the quaternion renormalised."""
    for i in range(N_STATE):
        x[i] += dt / 6.0 * (kk[0, i] + 2.0 * kk[1, i] + 2.0 * kk[2, i] + kk[3, i])
    qn = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= qn


@jit_inline
def _rk4(
    x: NDArray[np.float64],
    kk: NDArray[np.float64],
    xt: NDArray[np.float64],
    t: float,
    dt: float,
    veh: NDArray[np.float64],
    alloc: NDArray[np.float64],
    cmd: NDArray[np.float64],
    w: tuple[float, float, float],
) -> None:
    """One RK4 step of ``x`` in place with the default plant (stage 0 already in ``kk[0]``).
    One call site per stage loop keeps the compiled code small."""
    _rk4_begin(x, kk, t, veh, cmd)
    for sg in range(1, 4):
        h = 0.5 * dt if sg < 3 else dt
        _rk4_stage(x, kk, xt, sg, h)
        _deriv(xt, kk[sg], t + h, veh, alloc, cmd, w, False)
    _rk4_end(x, kk, dt)


@jit
def _deriv_aero(
    x: NDArray[np.float64],
    out: NDArray[np.float64],
    t: float,
    veh: NDArray[np.float64],
    alloc: NDArray[np.float64],
    cmd: NDArray[np.float64],
    w: tuple[float, float, float],
) -> None:
    """:func:`_deriv` with the per-rotor aerodynamics, compiled on its own and called.

    The kernel chooses between the aerodynamic and the default step once per physics step, so
    that its default derivative is compiled with ``aero`` a constant false and runs as it did
    before the options existed (a runtime branch on ``veh`` inside the inlined derivative made
    the default kernel 1.6x slower, 24 against 15 ms of CPU per 30 s flight); the aerodynamic
    code is compiled once, here and in :func:`_rotor_wrench` (inlined into every derivative it
    made the first compile 7.7 s of CPU longer; as it is, 4 s: 15.5 against 19.6 s)."""
    _deriv(x, out, t, veh, alloc, cmd, w, True)


@jit
def _rk4_aero(
    x: NDArray[np.float64],
    kk: NDArray[np.float64],
    xt: NDArray[np.float64],
    t: float,
    dt: float,
    veh: NDArray[np.float64],
    alloc: NDArray[np.float64],
    cmd: NDArray[np.float64],
    w: tuple[float, float, float],
) -> None:
    """:func:`_rk4` with the per-rotor aerodynamics (:func:`_deriv_aero`, called)."""
    _rk4_begin(x, kk, t, veh, cmd)
    for sg in range(1, 4):
        h = 0.5 * dt if sg < 3 else dt
        _rk4_stage(x, kk, xt, sg, h)
        _deriv_aero(xt, kk[sg], t + h, veh, alloc, cmd, w)
    _rk4_end(x, kk, dt)


@jit
def body_wrench(
    x: NDArray[np.float64],
    veh: NDArray[np.float64],
    alloc: NDArray[np.float64],
    wind: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The plant's body-frame wrench ``[F_x, F_y, F_z, M_x, M_y, M_z]`` (N, N m; FRD; gravity
    excluded) at state ``x`` (:data:`N_STATE` values: p, v, q, w, rotor speeds) in the world
    wind ``wind`` (NED, m/s): the function the kernel integrates, for tests and validation."""
    r = quat_to_rot9(x[6], x[7], x[8], x[9])
    fw = _wrench(x, r, veh, alloc, (wind[0], wind[1], wind[2]), veh[VEH_ROTOR_AERO] > 0.0)
    out = np.empty(6)
    for i in range(6):
        out[i] = fw[i]
    return out


@jit
def plant_step(
    x: NDArray[np.float64],
    t: float,
    dt: float,
    veh: NDArray[np.float64],
    alloc: NDArray[np.float64],
    cmd: NDArray[np.float64],
    wind: NDArray[np.float64],
) -> NDArray[np.float64]:
    """The state after one RK4 physics step of ``dt`` from ``x`` at ``t`` with rotor speed
    commands ``cmd`` (rad/s) and the world wind ``wind`` held over the step: the kernel's own
    integrator, for driving the plant from outside (validation against other simulators)."""
    xs = np.zeros(20)
    for i in range(N_STATE):
        xs[i] = x[i]
    kk = np.zeros((4, 20))
    xt = np.zeros(20)
    w = (wind[0], wind[1], wind[2])
    if veh[VEH_ROTOR_AERO] > 0.0:
        _deriv_aero(xs, kk[0], t, veh, alloc, cmd, w)
        _rk4_aero(xs, kk, xt, t, dt, veh, alloc, cmd, w)
    else:
        _deriv(xs, kk[0], t, veh, alloc, cmd, w, False)
        _rk4(xs, kk, xt, t, dt, veh, alloc, cmd, w)
    return xs[:N_STATE].copy()


@jit
def _normal3(st: NDArray[np.uint64]) -> tuple[float, float, float]:
    """Three standard normal draws, in order (one generator site). Called, not inlined: the
    kernel draws at eight places, and eight inlined copies of the ziggurat cost a third of
    the kernel's compile time (68 s of CPU against 47 s) for no speed."""
    a = 0.0
    b = 0.0
    c = 0.0
    for i in range(3):
        z = std_normal(st)
        if i == 0:
            a = z
        elif i == 1:
            b = z
        else:
            c = z
    return (a, b, c)


@jit
def _ref(traj: NDArray[np.float64], tab: NDArray[np.float64], t: float) -> Ref:
    """The reference: a sampled table when one is given (a recorded flight), else sinusoids.

    Called, not inlined (three call sites, each would carry both references: 17 s of compile
    CPU); it runs at the translational rate, where a call costs nothing measurable."""
    if tab.shape[0] > 0:
        return reference_table(tab, t)
    return reference(traj, t)


@jit_inline
def _noisy_quat(
    qw: float, qx: float, qy: float, qz: float, sigma: float, st: NDArray[np.uint64]
) -> tuple[float, float, float, float]:
    if sigma <= 0.0:
        return (qw, qx, qy, qz)
    # q * (1, n/2), normalised: a small rotation error n ~ N(0, sigma^2) per body axis
    nq = _normal3(st)
    hx = 0.5 * sigma * nq[0]
    hy = 0.5 * sigma * nq[1]
    hz = 0.5 * sigma * nq[2]
    w = qw - qx * hx - qy * hy - qz * hz
    x = qx + qw * hx + qy * hz - qz * hy
    y = qy + qw * hy - qx * hz + qz * hx
    z = qz + qw * hz + qx * hy - qy * hx
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        n = -n
    return (w * n, x * n, y * n, z * n)


@jit
def _attitude_filter_step(
    q: tuple[float, float, float, float],
    gyro: tuple[float, float, float],
    q_m: tuple[float, float, float, float],
    k: float,
    dt: float,
) -> tuple[float, float, float, float]:
    """One step of the complementary attitude filter: ``q`` propagated over ``dt`` with the
    body rate ``gyro + k e``, ``e`` the rotation vector (small angle) from ``q`` to the
    measured attitude ``q_m``. Its error from the truth obeys ``d_dot = b - k d`` for a gyro
    bias ``b``: a first-order lag of ``1/k`` and a steady offset ``b/k``."""
    w, x, y, z = q
    mw, mx, my, mz = q_m
    # q_e = conj(q) * q_m
    ew = w * mw + x * mx + y * my + z * mz
    ex = w * mx - x * mw - y * mz + z * my
    ey = w * my - y * mw - z * mx + x * mz
    ez = w * mz - z * mw - x * my + y * mx
    sg = 2.0 if ew >= 0.0 else -2.0
    ox = gyro[0] + k * sg * ex
    oy = gyro[1] + k * sg * ey
    oz = gyro[2] + k * sg * ez
    h = 0.5 * dt
    nw = w + h * (-x * ox - y * oy - z * oz)
    nx = x + h * (w * ox + y * oz - z * oy)
    ny = y + h * (w * oy - x * oz + z * ox)
    nz = z + h * (w * oz + x * oy - y * ox)
    n = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    return (nw * n, nx * n, ny * n, nz * n)


@jit
def _vibration(
    x: NDArray[np.float64],
    phase: NDArray[np.float64],
    amp: float,
    w_hover: float,
    alloc: NDArray[np.float64],
) -> tuple[float, float, float]:
    """The rotors' vibration in the accelerometer (FRD, m/s^2): per rotor ``i`` at angle
    ``phi_i``, ``amp (w_i / w_hover)^2 (cos phi_i, s_i sin phi_i, sin phi_i)`` with ``s_i`` its
    spin direction (an imbalance force rotating in the disc plane, and its axial part).
    Called, not inlined (only flights with vibration pay for it)."""
    ax = 0.0
    ay = 0.0
    az = 0.0
    for i in range(4):
        g = x[13 + i] / w_hover
        a = amp * g * g
        c = math.cos(phase[i])
        sn = math.sin(phase[i])
        s_i = 1.0 if alloc[3, i] > 0.0 else -1.0
        ax += a * c
        ay += a * s_i * sn
        az += a * sn
    return (ax, ay, az)


@jit_inline
def _bound_left(
    x: NDArray[np.float64],
    p_est: tuple[float, float, float],
    pd: tuple[float, float, float],
    f: tuple[float, float, float],
    xo: tuple[float, float, float],
    lim: NDArray[np.float64],
    cos_tilt: float,
) -> int:
    """The first bound the state has left (a :data:`DIVERGENCE_CAUSES` index), or 0."""
    tot = 0.0
    for i in range(N_STATE):
        tot += x[i]
    tot += p_est[0] + p_est[1] + p_est[2] + f[0] + f[1] + f[2] + xo[0] + xo[1] + xo[2]
    if not math.isfinite(tot):
        return 4
    ex = x[0] - pd[0]
    ey = x[1] - pd[1]
    ez = x[2] - pd[2]
    if ex * ex + ey * ey + ez * ez > lim[LIM_POSITION_ERROR] * lim[LIM_POSITION_ERROR]:
        return 1
    ex = p_est[0] - x[0]
    ey = p_est[1] - x[1]
    ez = p_est[2] - x[2]
    if ex * ex + ey * ey + ez * ez > lim[LIM_ESTIMATE_ERROR] * lim[LIM_ESTIMATE_ERROR]:
        return 2
    # R33 = 1 - 2 (qx^2 + qy^2) for a unit quaternion: the world z of b3
    r33 = 1.0 - 2.0 * (x[7] * x[7] + x[8] * x[8])
    if r33 < cos_tilt:
        return 3
    return 0


@jit
def run_closed_loop(
    method: int,
    prm: NDArray[np.float64],
    veh: NDArray[np.float64],
    alloc: NDArray[np.float64],
    alloc_inv: NDArray[np.float64],
    k_r: NDArray[np.float64],
    k_w: NDArray[np.float64],
    sens: NDArray[np.float64],
    traj: NDArray[np.float64],
    ref_tab: NDArray[np.float64],
    wbase: NDArray[np.float64],
    fans: NDArray[np.float64],
    gust_time_scale: float,
    dt: float,
    n_steps: int,
    att_div: int,
    ctrl_div: int,
    est0: NDArray[np.float64],
    st: NDArray[np.uint64],
    lim: NDArray[np.float64],
    status: NDArray[np.float64],
    rotor_aero: bool | None,
) -> NDArray[np.float64]:
    """Fly one closed-loop run; returns the log array (rows per translational tick,
    columns :data:`LOG_COLUMNS`).

    ``rotor_aero``: ``True`` for a plant with the per-rotor aerodynamics
    (``veh[VEH_ROTOR_AERO] > 0``), ``None`` for one without. It selects the kernel's
    specialisation by its type: numba removes the branches ``rotor_aero is not None`` while
    compiling (its dead-branch pruning of arguments that are None), so the default plant's
    kernel is compiled without :func:`_deriv_aero`, :func:`_rk4_aero` and
    :func:`_rotor_wrench` (about a fifth of the kernel's compile time), and the aerodynamic
    one is a second specialisation, compiled only by a run that flies it.

    ``lim`` holds the bounds (:data:`LIM_LAYOUT`); ``status`` (2,) receives the time (s) and
    the cause code (:data:`DIVERGENCE_CAUSES`) of a divergence, ``(nan, 0)`` when none. A
    diverged run's log ends at the tick where the bound was left (that row included).
    """
    status[0] = np.nan
    status[1] = 0.0
    cos_tilt = math.cos(min(lim[LIM_TILT], math.pi))
    m = veh[VEH_MASS]
    kf = veh[VEH_K_F]
    w_min = veh[VEH_W_MIN]
    w_max = veh[VEH_W_MAX]
    mocap_div = int(sens[SENS_MOCAP_DIV])
    lat = int(sens[SENS_LATENCY_STEPS])
    pos_noise = sens[SENS_POS_NOISE]
    vel_alpha = sens[SENS_VEL_ALPHA]
    att_noise = sens[SENS_ATT_NOISE]
    gyro_noise = sens[SENS_GYRO_NOISE]
    acc_noise = sens[SENS_ACC_NOISE]
    est_mode = int(sens[SENS_ESTIMATOR])
    gain_p = sens[SENS_GAIN_P]
    gain_v = sens[SENS_GAIN_V]
    vib = sens[SENS_ACC_VIBRATION]
    vib_ph = np.zeros(4)
    for i in range(4):
        vib_ph[i] = sens[SENS_VIB_PHASE + i]
    att_filter = sens[SENS_ATTITUDE_ESTIMATOR] > 0.0
    att_gain = sens[SENS_ATTITUDE_GAIN]
    n3 = _normal3(st)
    gb = (n3[0] * sens[SENS_GYRO_BIAS], n3[1] * sens[SENS_GYRO_BIAS], n3[2] * sens[SENS_GYRO_BIAS])
    n3 = _normal3(st)
    # the per-flight random bias plus the constant offset of the IMU's mounting/calibration
    ab = (
        n3[0] * sens[SENS_ACC_BIAS] + sens[SENS_ACC_OFFSET],
        n3[1] * sens[SENS_ACC_BIAS] + sens[SENS_ACC_OFFSET + 1],
        n3[2] * sens[SENS_ACC_BIAS] + sens[SENS_ACC_OFFSET + 2],
    )
    j = (veh[VEH_J], veh[VEH_J + 1], veh[VEH_J + 2])
    gphi = math.exp(-dt / gust_time_scale)
    gsig = math.sqrt(1.0 - gphi * gphi)
    gusty = wbase[3] > 0.0 or wbase[4] > 0.0
    gst = (0.0, 0.0, 0.0)
    if gusty:
        gst = _normal3(st)
    kr = (k_r[0], k_r[1], k_r[2])
    kw = (k_w[0], k_w[1], k_w[2])

    # initial state: on the reference, attitude and rotor speeds of the feed-forward force
    p0, v0, a0, j0, s0, yaw0, yr0, ya0 = _ref(traj, ref_tab, 0.0)
    f_ff = (m * a0[0], m * a0[1], m * a0[2] - m * G)
    fd0 = (m * j0[0], m * j0[1], m * j0[2])
    fdd0 = (m * s0[0], m * s0[1], m * s0[2])
    thr0, rd0, wd0, _ = force_to_attitude(f_ff, fd0, fdd0, yaw0, yr0, ya0)
    q0 = rot9_to_quat(rd0)
    q_f = q0  # the attitude filter's estimate (used when sensors.attitude_estimator is on)
    x = np.zeros(20)
    x[0], x[1], x[2] = p0
    x[3], x[4], x[5] = v0
    x[6], x[7], x[8], x[9] = q0
    x[10], x[11], x[12] = wd0
    w_init = math.sqrt(max(thr0, 0.0) / (4.0 * kf))
    for i in range(4):
        x[13 + i] = w_init
    cmd = np.full(4, w_init)
    tb = np.zeros(4)
    ty = np.zeros(4)
    kk = np.zeros((4, 20))  # RK4 stage derivatives (and the specific force in 17:20)
    xt = np.zeros(20)

    # ring buffers over the mocap latency: true positions (slot k % nh holds step k; before
    # t = 0 the vehicle was on the reference) and onboard estimates (for the innovation)
    nh = lat + 1
    hist = np.zeros((nh, 3))
    for i in range(-lat, 0):
        pr = _ref(traj, ref_tab, i * dt)[0]
        hist[i % nh, 0], hist[i % nh, 1], hist[i % nh, 2] = pr
    p_meas = p0
    phat = np.zeros((nh, 3))
    phat[0, 0], phat[0, 1], phat[0, 2] = p0
    p_prev = p0
    v_est = v0

    n_log = (n_steps + ctrl_div - 1) // ctrl_div
    log = np.zeros((n_log, 54))
    row = 0
    ctrl_dt = ctrl_div * dt
    # observer state whose estimate output is est0 at the initial velocity
    xo = observer_init(method, prm, v0, (est0[0], est0[1], est0[2]))
    f_cmd = thr0
    rd = rd0
    wd = (0.0, 0.0, 0.0)
    ad = (0.0, 0.0, 0.0)
    for k in range(n_steps):
        t = k * dt
        slot = k % nh
        hist[slot, 0] = x[0]
        hist[slot, 1] = x[1]
        hist[slot, 2] = x[2]
        # wind at the vehicle, held over the physics step (its constant part scaled with the
        # height where the scenario has a height law); gusts are a first-order
        # Gauss-Markov (Dryden-type) process of unit variance per axis
        wnow = wind_at(wbase, fans, gst, (x[0], x[1], x[2]))
        if gusty:
            n3g = _normal3(st)
            gst = (
                gphi * gst[0] + gsig * n3g[0],
                gphi * gst[1] + gsig * n3g[1],
                gphi * gst[2] + gsig * n3g[2],
            )
        # IMU and attitude estimate
        if rotor_aero is not None:  # the per-rotor aerodynamics (called, see _deriv_aero)
            _deriv_aero(x, kk[0], t, veh, alloc, cmd, wnow)
        else:
            _deriv(x, kk[0], t, veh, alloc, cmd, wnow, False)
        n3i = _normal3(st)
        gyro = (
            x[10] + gb[0] + n3i[0] * gyro_noise,
            x[11] + gb[1] + n3i[1] * gyro_noise,
            x[12] + gb[2] + n3i[2] * gyro_noise,
        )
        n3a = _normal3(st)
        acc = (
            kk[0, 17] + ab[0] + n3a[0] * acc_noise,
            kk[0, 18] + ab[1] + n3a[1] * acc_noise,
            kk[0, 19] + ab[2] + n3a[2] * acc_noise,
        )
        if vib > 0.0:
            av = _vibration(x, vib_ph, vib, veh[VEH_W_HOVER], alloc)
            acc = (acc[0] + av[0], acc[1] + av[1], acc[2] + av[2])
            for i in range(4):  # rotor angles, advanced over the step
                vib_ph[i] += x[13 + i] * dt
        q_meas = _noisy_quat(x[6], x[7], x[8], x[9], att_noise, st)
        q_est = q_f if att_filter else q_meas
        r_est = quat_to_rot9(q_est[0], q_est[1], q_est[2], q_est[3])
        b3 = (r_est[2], r_est[5], r_est[8])
        # delayed motion capture
        ks = k - lat
        if ks % mocap_div == 0:
            n3m = _normal3(st)
            pm = (
                hist[ks % nh, 0] + n3m[0] * pos_noise,
                hist[ks % nh, 1] + n3m[1] * pos_noise,
                hist[ks % nh, 2] + n3m[2] * pos_noise,
            )
            if est_mode == 0:
                # velocity: low-passed finite difference of mocap; position held
                mdt = mocap_div * dt
                v_est = (
                    v_est[0] + vel_alpha * ((pm[0] - p_prev[0]) / mdt - v_est[0]),
                    v_est[1] + vel_alpha * ((pm[1] - p_prev[1]) / mdt - v_est[1]),
                    v_est[2] + vel_alpha * ((pm[2] - p_prev[2]) / mdt - v_est[2]),
                )
                p_prev = pm
                p_meas = pm
            else:
                # complementary filter: innovation against the estimate at the capture time
                # (before t = 0 the vehicle was on the reference and the estimate exact), the
                # correction carried forward to now and into the buffered estimates since then
                j_h = ks % nh
                if ks >= 0:
                    inn = (pm[0] - phat[j_h, 0], pm[1] - phat[j_h, 1], pm[2] - phat[j_h, 2])
                else:
                    inn = (pm[0] - hist[j_h, 0], pm[1] - hist[j_h, 1], pm[2] - hist[j_h, 2])
                dp = (gain_p * inn[0], gain_p * inn[1], gain_p * inn[2])
                dv = (gain_v * inn[0], gain_v * inn[1], gain_v * inn[2])
                for jj in range(max(ks, 0), k + 1):
                    tau_c = (jj - ks) * dt
                    sl = jj % nh
                    phat[sl, 0] += dp[0] + tau_c * dv[0]
                    phat[sl, 1] += dp[1] + tau_c * dv[1]
                    phat[sl, 2] += dp[2] + tau_c * dv[2]
                tau_c = (k - ks) * dt
                p_meas = (
                    p_meas[0] + dp[0] + tau_c * dv[0],
                    p_meas[1] + dp[1] + tau_c * dv[1],
                    p_meas[2] + dp[2] + tau_c * dv[2],
                )
                v_est = (v_est[0] + dv[0], v_est[1] + dv[1], v_est[2] + dv[2])
        if k % ctrl_div == 0:
            pd, vd, a_d, jd, sd, yaw, yaw_rate, yaw_acc = _ref(traj, ref_tab, t)
            f, est = desired_force(method, prm, p_meas, v_est, r_est, pd, vd, a_d, xo)
            fd1 = (m * jd[0], m * jd[1], m * jd[2])
            fd2 = (m * sd[0], m * sd[1], m * sd[2])
            _, rd, wd, ad = force_to_attitude(f, fd1, fd2, yaw, yaw_rate, yaw_acc)
            f_cmd = max(-(f[0] * b3[0] + f[1] * b3[1] + f[2] * b3[2]), 0.0)
            lr = log[row]
            lr[0] = t
            lr[1], lr[2], lr[3] = p_meas
            lr[4], lr[5], lr[6] = v_est
            lr[7], lr[8], lr[9], lr[10] = q_est
            lr[11], lr[12], lr[13] = gyro
            lr[14], lr[15], lr[16] = acc
            lr[17] = f_cmd
            lr[18], lr[19], lr[20], lr[21] = x[13], x[14], x[15], x[16]
            lr[22], lr[23], lr[24] = pd
            lr[25], lr[26], lr[27] = vd
            lr[28], lr[29], lr[30] = a_d
            lr[31] = yaw
            lr[32], lr[33], lr[34] = wnow
            for i in range(10):
                lr[35 + i] = x[i]
            lr[45], lr[46], lr[47] = f
            lr[48], lr[49], lr[50] = est
            lr[51], lr[52], lr[53] = xo
            row += 1
            cause = _bound_left(x, p_meas, pd, f, xo, lim, cos_tilt)
            if cause > 0:
                status[0] = t
                status[1] = cause
                return log[:row]
            f_app = (-f_cmd * b3[0], -f_cmd * b3[1], -f_cmd * b3[2])
            xo = observer_update(method, prm, p_meas, v_est, r_est, pd, vd, f_app, xo, ctrl_dt)
        if k % att_div == 0:
            tau = attitude_torque(r_est, gyro, rd, wd, ad, j, kr, kw)
            # rotor thrusts: collective and roll/pitch first, yaw scaled down to fit the limits
            t_min = kf * w_min * w_min
            t_max = kf * w_max * w_max
            lam = 1.0
            for i in range(4):
                base_i = (
                    alloc_inv[i, 0] * f_cmd + alloc_inv[i, 1] * tau[0] + alloc_inv[i, 2] * tau[1]
                )
                yaw_i = alloc_inv[i, 3] * tau[2]
                tb[i] = base_i
                ty[i] = yaw_i
                if yaw_i > 0.0 and base_i + yaw_i > t_max:
                    lam = min(lam, max(t_max - base_i, 0.0) / yaw_i)
                elif yaw_i < 0.0 and base_i + yaw_i < t_min:
                    lam = min(lam, max(base_i - t_min, 0.0) / -yaw_i)
            for i in range(4):
                ti = min(max(tb[i] + lam * ty[i], t_min), t_max)
                cmd[i] = math.sqrt(ti / kf)
        if att_filter:
            q_f = _attitude_filter_step(q_f, gyro, q_meas, att_gain, dt)
        if est_mode == 1:
            # propagate the estimate with the IMU: a = R acc + g e3
            aw = (
                r_est[0] * acc[0] + r_est[1] * acc[1] + r_est[2] * acc[2],
                r_est[3] * acc[0] + r_est[4] * acc[1] + r_est[5] * acc[2],
                r_est[6] * acc[0] + r_est[7] * acc[1] + r_est[8] * acc[2] + G,
            )
            p_meas = (
                p_meas[0] + dt * v_est[0] + 0.5 * dt * dt * aw[0],
                p_meas[1] + dt * v_est[1] + 0.5 * dt * dt * aw[1],
                p_meas[2] + dt * v_est[2] + 0.5 * dt * dt * aw[2],
            )
            v_est = (v_est[0] + dt * aw[0], v_est[1] + dt * aw[1], v_est[2] + dt * aw[2])
            ph = (k + 1) % nh
            phat[ph, 0], phat[ph, 1], phat[ph, 2] = p_meas
        if rotor_aero is not None:
            _rk4_aero(x, kk, xt, t, dt, veh, alloc, cmd, wnow)
        else:
            _rk4(x, kk, xt, t, dt, veh, alloc, cmd, wnow)
        if not (math.isfinite(x[0]) and math.isfinite(x[6])):
            status[0] = t + dt
            status[1] = 4.0
            return log[:row]
    return log[:row]
