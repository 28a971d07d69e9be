"""Thrust and attitude from a desired force (differential flatness), and the attitude law.

Frames as in :mod:`quadlog.conventions`. The desired body z axis is ``b3_d = -F/|F|``; the
heading is fixed by the desired yaw ``psi`` through ``x_c = (cos psi, sin psi, 0)``:
``b2_d = b3_d x x_c / |b3_d x x_c|``, ``b1_d = b2_d x b3_d``.

Feed-forward body rates and accelerations follow from differentiating that construction
(exact formulas, derived in the docstring of :func:`force_to_attitude`) given the first two
derivatives of the desired force. The caller supplies them; the simulator uses the
reference-trajectory approximation ``F_dot = m j_d``, ``F_ddot = m s_d`` (jerk and snap of the
reference; the feedback terms' derivatives are left out, as is usual in flatness-based
tracking). Singular only where ``b1_d`` is orthogonal to ``x_c`` (body x vertical).
"""

from __future__ import annotations

import math

from quadlog.core.jit import jit
from quadlog.core.rotations import (
    Mat9,
    Vec3,
    add3,
    cross3,
    dot3,
    hat_vee_error,
    mattvec,
    matvec,
    mul3,
    norm3,
    scale3,
    sub3,
)

__all__ = ["attitude_torque", "force_to_attitude"]


@jit
def force_to_attitude(
    f: Vec3,
    f_dot: Vec3,
    f_ddot: Vec3,
    yaw: float,
    yaw_rate: float,
    yaw_acc: float,
) -> tuple[float, Mat9, Vec3, Vec3]:
    """Desired thrust magnitude, attitude, body rates and body accelerations.

    Parameters are the desired force ``F`` (N, world) with its first and second time
    derivatives, and the desired yaw (rad) with its rate and acceleration.

    Returns ``(|F|, R_d, w_d, alpha_d)``; ``R_d`` is a row-major 9-tuple, ``w_d`` (rad/s) and
    ``alpha_d`` (rad/s^2) are in the desired body frame.

    With ``F = -T b3`` and ``b3_dot = w2 b1 - w1 b2`` (body rates ``w``):
    ``T_dot = -b3.F_dot``, ``w1 = b2.F_dot/T``, ``w2 = -b1.F_dot/T``; differentiating once more,
    ``alpha1 = (b2.F_ddot - 2 T_dot w1)/T + w2 w3`` and
    ``alpha2 = -(b1.F_ddot + 2 T_dot w2)/T - w1 w3``. The yaw constraint ``x_c . b2 = 0`` gives
    ``w3 = (psi_dot y_c.b2 + w1 x_c.b3)/(x_c.b1)`` and, differentiated, ``alpha3``.
    """
    t = norm3(f)
    if t < 1e-9:
        t = 1e-9
    z = scale3(-1.0 / t, f)
    cy, sy = math.cos(yaw), math.sin(yaw)
    xc = (cy, sy, 0.0)
    yc = (-sy, cy, 0.0)
    yb = cross3(z, xc)
    nyb = norm3(yb)
    if nyb < 1e-9:  # body z along x_c: heading undefined; keep any orthogonal frame
        yb = cross3(z, yc)
        nyb = norm3(yb)
    yb = scale3(1.0 / nyb, yb)
    xb = cross3(yb, z)
    rd = (xb[0], yb[0], z[0], xb[1], yb[1], z[1], xb[2], yb[2], z[2])

    t_dot = -dot3(z, f_dot)
    w1 = dot3(yb, f_dot) / t
    w2 = -dot3(xb, f_dot) / t
    cxb = dot3(xc, xb)
    if abs(cxb) < 1e-9:
        cxb = 1e-9
    w3 = (yaw_rate * dot3(yc, yb) + w1 * dot3(xc, z)) / cxb

    a1 = (dot3(yb, f_ddot) - 2.0 * t_dot * w1) / t + w2 * w3
    a2 = -(dot3(xb, f_ddot) + 2.0 * t_dot * w2) / t - w1 * w3
    xc_dot = scale3(yaw_rate, yc)
    yc_dot = scale3(-yaw_rate, xc)
    xb_dot = sub3(scale3(w3, yb), scale3(w2, z))
    yb_dot = add3(scale3(-w3, xb), scale3(w1, z))
    zb_dot = sub3(scale3(w2, xb), scale3(w1, yb))
    num = (
        yaw_acc * dot3(yc, yb)
        + yaw_rate * (dot3(yc_dot, yb) + dot3(yc, yb_dot))
        + a1 * dot3(xc, z)
        + w1 * (dot3(xc_dot, z) + dot3(xc, zb_dot))
        - w3 * (dot3(xc_dot, xb) + dot3(xc, xb_dot))
    )
    a3 = num / cxb
    return t, rd, (w1, w2, w3), (a1, a2, a3)


@jit
def attitude_torque(
    r: Mat9,
    w: Vec3,
    rd: Mat9,
    w_d: Vec3,
    alpha_d: Vec3,
    j: Vec3,
    k_r: Vec3,
    k_w: Vec3,
) -> Vec3:
    """Geometric attitude law, the paper's eq. (10), body frame, N m.

    ``tau = K_R e_R + K_w (w_d - w) + w x J w - J (w x R^T R_d w_d - R^T R_d alpha_d)`` with
    ``e_R = (1/2)(R^T R_d - R_d^T R)^vee``. ``J``, ``K_R`` and ``K_w`` are diagonals in SI
    (kg m^2, N m/rad, N m s/rad).
    """
    e_r = hat_vee_error(r, rd)
    # R^T R_d x = R^T (R_d x)
    rtrd_wd = mattvec(r, matvec(rd, w_d))
    rtrd_ad = mattvec(r, matvec(rd, alpha_d))
    jw = mul3(j, w)
    ff = mul3(j, sub3(cross3(w, rtrd_wd), rtrd_ad))
    return sub3(add3(add3(mul3(k_r, e_r), mul3(k_w, sub3(w_d, w))), cross3(w, jw)), ff)
