"""Rotations on tuples (for compiled kernels) and on arrays (for users).

Representation, once for the whole module: quaternions are Hamilton, scalar first
``(w, x, y, z)``, and rotate body vectors into the world frame. Inside compiled kernels a
rotation matrix is a row-major 9-tuple ``(r00, r01, r02, r10, ..., r22)`` and a vector a
3-tuple, so that no kernel allocates on the heap per sample. The array functions at the end
work on ``(N, 4)`` quaternions and ``(N, 3, 3)`` matrices.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from quadlog.core.jit import frozen, jit

__all__ = [
    "add3",
    "cross3",
    "dot3",
    "euler_to_quat",
    "hat_vee_error",
    "matmul9",
    "mattmul9",
    "mattvec",
    "matvec",
    "mul3",
    "norm3",
    "qmul_rows",
    "quat_exp_integrate",
    "quat_mul",
    "quat_to_rot",
    "quat_to_rot9",
    "rot9_to_quat",
    "rot_to_quat",
    "scale3",
    "sub3",
]

Vec3 = tuple[float, float, float]
Mat9 = tuple[float, float, float, float, float, float, float, float, float]
Quat = tuple[float, float, float, float]


@jit
def add3(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@jit
def sub3(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@jit
def scale3(k: float, a: Vec3) -> Vec3:
    return (k * a[0], k * a[1], k * a[2])


@jit
def mul3(a: Vec3, b: Vec3) -> Vec3:
    """Element-wise product (a diagonal matrix times a vector)."""
    return (a[0] * b[0], a[1] * b[1], a[2] * b[2])


@jit
def dot3(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@jit
def cross3(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jit
def norm3(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


@jit
def matvec(r: Mat9, v: Vec3) -> Vec3:
    """``R v``."""
    return (
        r[0] * v[0] + r[1] * v[1] + r[2] * v[2],
        r[3] * v[0] + r[4] * v[1] + r[5] * v[2],
        r[6] * v[0] + r[7] * v[1] + r[8] * v[2],
    )


@jit
def mattvec(r: Mat9, v: Vec3) -> Vec3:
    """``R^T v``."""
    return (
        r[0] * v[0] + r[3] * v[1] + r[6] * v[2],
        r[1] * v[0] + r[4] * v[1] + r[7] * v[2],
        r[2] * v[0] + r[5] * v[1] + r[8] * v[2],
    )


@jit
def matmul9(a: Mat9, b: Mat9) -> Mat9:
    """``A B``."""
    return (
        a[0] * b[0] + a[1] * b[3] + a[2] * b[6],
        a[0] * b[1] + a[1] * b[4] + a[2] * b[7],
        a[0] * b[2] + a[1] * b[5] + a[2] * b[8],
        a[3] * b[0] + a[4] * b[3] + a[5] * b[6],
        a[3] * b[1] + a[4] * b[4] + a[5] * b[7],
        a[3] * b[2] + a[4] * b[5] + a[5] * b[8],
        a[6] * b[0] + a[7] * b[3] + a[8] * b[6],
        a[6] * b[1] + a[7] * b[4] + a[8] * b[7],
        a[6] * b[2] + a[7] * b[5] + a[8] * b[8],
    )


@jit
def mattmul9(a: Mat9, b: Mat9) -> Mat9:
    """``A^T B``."""
    return (
        a[0] * b[0] + a[3] * b[3] + a[6] * b[6],
        a[0] * b[1] + a[3] * b[4] + a[6] * b[7],
        a[0] * b[2] + a[3] * b[5] + a[6] * b[8],
        a[1] * b[0] + a[4] * b[3] + a[7] * b[6],
        a[1] * b[1] + a[4] * b[4] + a[7] * b[7],
        a[1] * b[2] + a[4] * b[5] + a[7] * b[8],
        a[2] * b[0] + a[5] * b[3] + a[8] * b[6],
        a[2] * b[1] + a[5] * b[4] + a[8] * b[7],
        a[2] * b[2] + a[5] * b[5] + a[8] * b[8],
    )


@jit
def quat_to_rot9(w: float, x: float, y: float, z: float) -> Mat9:
    """Rotation matrix of a unit quaternion (normalised here, so slightly off inputs are fine)."""
    s = 2.0 / (w * w + x * x + y * y + z * z)
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    return (
        1.0 - (yy + zz),
        xy - wz,
        xz + wy,
        xy + wz,
        1.0 - (xx + zz),
        yz - wx,
        xz - wy,
        yz + wx,
        1.0 - (xx + yy),
    )


@jit
def rot9_to_quat(r: Mat9) -> Quat:
    """Quaternion (scalar part >= 0) of a rotation matrix, Shepperd's method."""
    tr = r[0] + r[4] + r[8]
    if tr > r[0] and tr > r[4] and tr > r[8]:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (r[7] - r[5]) / s, (r[2] - r[6]) / s, (r[3] - r[1]) / s
    elif r[0] > r[4] and r[0] > r[8]:
        s = 2.0 * math.sqrt(1.0 + r[0] - r[4] - r[8])
        w, x, y, z = (r[7] - r[5]) / s, 0.25 * s, (r[1] + r[3]) / s, (r[2] + r[6]) / s
    elif r[4] > r[8]:
        s = 2.0 * math.sqrt(1.0 + r[4] - r[0] - r[8])
        w, x, y, z = (r[2] - r[6]) / s, (r[1] + r[3]) / s, 0.25 * s, (r[5] + r[7]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r[8] - r[0] - r[4])
        w, x, y, z = (r[3] - r[1]) / s, (r[2] + r[6]) / s, (r[5] + r[7]) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


@jit
def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a * b``."""
    return (
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    )


@jit
def quat_exp_integrate(q: Quat, w: Vec3, dt: float) -> Quat:
    """``q * exp(w dt / 2)``: attitude after rotating at body rate ``w`` for ``dt`` seconds."""
    ang = norm3(w) * dt
    if ang < 1e-12:
        dq = (1.0, 0.5 * w[0] * dt, 0.5 * w[1] * dt, 0.5 * w[2] * dt)
    else:
        k = math.sin(0.5 * ang) / (ang / dt)
        dq = (math.cos(0.5 * ang), k * w[0], k * w[1], k * w[2])
    out = quat_mul(q, dq)
    n = math.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2 + out[3] ** 2)
    return (out[0] / n, out[1] / n, out[2] / n, out[3] / n)


@jit
def hat_vee_error(r: Mat9, rd: Mat9) -> Vec3:
    """``(1/2) (R^T R_d - R_d^T R)^vee``, the attitude error of the paper's eq. (10)."""
    m = mattmul9(r, rd)  # R^T R_d; R_d^T R is its transpose
    return (0.5 * (m[7] - m[5]), 0.5 * (m[2] - m[6]), 0.5 * (m[3] - m[1]))


def quat_to_rot(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(N, 4)`` (or ``(4,)``) unit quaternions, scalar first, to ``(N, 3, 3)`` matrices."""
    qq = np.asarray(q, dtype=np.float64)
    qq = qq / np.linalg.norm(qq, axis=-1, keepdims=True)
    w, x, y, z = qq[..., 0], qq[..., 1], qq[..., 2], qq[..., 3]
    r = np.empty((*qq.shape[:-1], 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - w * z)
    r[..., 0, 2] = 2 * (x * z + w * y)
    r[..., 1, 0] = 2 * (x * y + w * z)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - w * x)
    r[..., 2, 0] = 2 * (x * z - w * y)
    r[..., 2, 1] = 2 * (y * z + w * x)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def rot_to_quat(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(N, 3, 3)`` (or ``(3, 3)``) rotation matrices to quaternions with ``w >= 0``."""
    rr = np.asarray(r, dtype=np.float64)
    flat = rr.reshape(-1, 9)
    out = np.empty((flat.shape[0], 4))
    for i in range(flat.shape[0]):
        out[i] = rot9_to_quat(tuple(flat[i]))
    return out.reshape((*rr.shape[:-2], 4))


@jit
def _qmul_rows_kernel(
    a: NDArray[np.float64], b: NDArray[np.float64], out: NDArray[np.float64]
) -> None:
    for i in range(a.shape[0]):
        aw, ax, ay, az = a[i, 0], a[i, 1], a[i, 2], a[i, 3]
        bw, bx, by, bz = b[i, 0], b[i, 1], b[i, 2], b[i, 3]
        out[i, 0] = aw * bw - ax * bx - ay * by - az * bz
        out[i, 1] = aw * bx + ax * bw + ay * bz - az * by
        out[i, 2] = aw * by - ax * bz + ay * bw + az * bx
        out[i, 3] = aw * bz + ax * by - ay * bx + az * bw


def qmul_rows(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row by row Hamilton products of ``(n, 4)`` quaternions (scalar first), compiled: the
    numpy expression of :func:`quadlog.conventions._qmul` evaluated in the same order (no
    fused multiply-adds), so bitwise the same values without its ``(n,)`` temporaries."""
    out = np.empty(a.shape, dtype=np.float64)
    _qmul_rows_kernel(frozen(a), frozen(b), out)  # one signature, whatever made a and b
    return out


def euler_to_quat(
    roll: NDArray[np.float64], pitch: NDArray[np.float64], yaw: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Scalar-first quaternions ``(N, 4)`` of ZYX (yaw, pitch, roll) Euler angles in radians,
    body FRD to world NED: the attitude convention of PX4 and ArduPilot's logged angles."""
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    out: NDArray[np.float64] = np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )
    return out
