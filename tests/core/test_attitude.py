"""Thrust/attitude extraction (flatness) and the geometric attitude law (paper eq. 10)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from quadlog.core.attitude import attitude_torque, force_to_attitude
from quadlog.core.rotations import (
    Quat,
    Vec3,
    quat_exp_integrate,
    quat_to_rot,
    quat_to_rot9,
    rot_to_quat,
)

Arr = NDArray[np.float64]


def _v3(a: Iterable[float]) -> Vec3:
    t = tuple(a)
    assert len(t) == 3
    return t


def _force(t: float, a: float, w: float, yaw_a: float) -> tuple[Arr, Arr, Arr, Vec3]:
    m = 0.65
    acc = np.array(
        [-a * w * w * math.sin(w * t), -a * w * w * math.cos(2 * w * t) * 2, 0.5 * math.sin(t)]
    )
    jerk = np.array(
        [-a * w**3 * math.cos(w * t), 4 * a * w**3 * math.sin(2 * w * t), 0.5 * math.cos(t)]
    )
    snap = np.array(
        [a * w**4 * math.sin(w * t), 8 * a * w**4 * math.cos(2 * w * t), -0.5 * math.sin(t)]
    )
    f = m * acc + np.array([0, 0, -m * 9.80665])
    yaw = (
        yaw_a * math.sin(0.7 * t),
        0.7 * yaw_a * math.cos(0.7 * t),
        -0.49 * yaw_a * math.sin(0.7 * t),
    )
    return f, m * jerk, m * snap, yaw


def _att(t: float, a: float, w: float, yaw_a: float) -> tuple[float, Arr, Arr, Arr, Arr, float]:
    f, fd, fdd, (y, yr, ya) = _force(t, a, w, yaw_a)
    thrust, rd, wd, ad = force_to_attitude(_v3(f), _v3(fd), _v3(fdd), y, yr, ya)
    return thrust, np.array(rd).reshape(3, 3), np.array(wd), np.array(ad), f, y


@settings(max_examples=40, deadline=None)
@given(st.floats(0, 10), st.floats(0.1, 2.0), st.floats(0.5, 3.0), st.floats(0.0, 2.5))
def test_flatness_rates_match_numerical_derivatives(
    t: float, a: float, w: float, yaw_a: float
) -> None:
    thrust, r, wd, ad, f, yaw = _att(t, a, w, yaw_a)
    # the construction: thrust along -b3, heading from yaw, a proper rotation
    np.testing.assert_allclose(-thrust * r[:, 2], f, atol=1e-9)
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) > 0
    assert abs(np.array([math.cos(yaw), math.sin(yaw), 0]) @ r[:, 1]) < 1e-12
    h = 1e-5
    _, rp, wp, _, _, _ = _att(t + h, a, w, yaw_a)
    _, rm, wm, _, _, _ = _att(t - h, a, w, yaw_a)
    wx = r.T @ (rp - rm) / (2 * h)
    np.testing.assert_allclose([wx[2, 1], wx[0, 2], wx[1, 0]], wd, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose((wp - wm) / (2 * h), ad, rtol=1e-4, atol=1e-4)


def _fly_attitude(q0: Quat, seconds: float = 1.5, dt: float = 1e-3) -> Arr:
    j = (0.003, 0.003, 0.0052)
    kw = np.array([40.0, 40.0, 16.0])
    kr = np.array([10.0, 10.0, 4.0])
    k_r = tuple(np.array(j) * kw * kr)
    k_w = tuple(np.array(j) * kw)
    q = q0
    w = (0.0, 0.0, 0.0)
    ident = (1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0)
    psi = []
    for _ in range(int(seconds / dt)):
        r = quat_to_rot9(*q)
        psi.append(0.5 * (3 - (r[0] + r[4] + r[8])))
        tau = attitude_torque(r, w, ident, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), j, k_r, k_w)
        jw = np.array(j) * np.array(w)
        wdot = (np.array(tau) - np.cross(w, jw)) / np.array(j)
        w = tuple(np.array(w) + dt * wdot)
        q = quat_exp_integrate(q, w, dt)
    return np.array(psi)


def test_attitude_law_converges_from_90_degrees() -> None:
    for axis in (
        np.array([1.0, 0, 0]),
        np.array([0, 1.0, 0]),
        np.array([1.0, 1.0, 1.0]) / math.sqrt(3),
    ):
        half = math.pi / 4
        sx, sy, sz = (float(c) for c in math.sin(half) * axis)
        q0 = (math.cos(half), sx, sy, sz)
        psi = _fly_attitude(q0, seconds=2.0)
        assert abs(psi[0] - 1.0) < 1e-9  # Psi = 1 - cos(90 deg)
        assert psi[-1] < 1e-6
        assert np.all(np.diff(psi) <= 1e-12)  # the error function never grows


def test_rotation_round_trip() -> None:
    rng = np.random.default_rng(0)
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    r = quat_to_rot(q)
    np.testing.assert_allclose(
        np.einsum("nij,nkj->nik", r, r), np.broadcast_to(np.eye(3), r.shape), atol=1e-12
    )
    np.testing.assert_allclose(rot_to_quat(r), q, atol=1e-12)
