"""Exact identities of the eight laws (DESIGN.md section 2), in the ideal model."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import ArrayLike
from scipy.linalg import expm

from quadlog.conventions import G
from quadlog.core import laws
from quadlog.core.laws import desired_force, law_params, method_id, observer_update
from quadlog.core.rotations import Mat9, Quat, Vec3, quat_to_rot9

M = 0.65
KP = np.array([2.7, 2.6, 1.6])
KD = np.array([10.8, 10.4, 6.4])
D = np.array([0.28, 0.26, 0.0])
PRM = law_params(M, KP, KD, D, [0.07] * 3, [0.4] * 3, [0.4] * 3)

vec = st.tuples(*[st.floats(-5, 5, allow_nan=False) for _ in range(3)])
quat = st.tuples(*[st.floats(-1, 1, allow_nan=False) for _ in range(4)]).filter(
    lambda q: sum(x * x for x in q) > 0.1
)


def _v3(a: Iterable[float]) -> Vec3:
    t = tuple(a)
    assert len(t) == 3
    return t


def _rot(q: Quat) -> Mat9:
    return quat_to_rot9(*q)


def _lam(r: Mat9, x: np.ndarray, d: np.ndarray = D) -> np.ndarray:
    rm = np.array(r).reshape(3, 3)
    lam_x: np.ndarray = M * rm @ np.diag(d) @ rm.T @ x
    return lam_x


def _s_and_ar(
    p: ArrayLike, v: ArrayLike, pd: ArrayLike, vd: ArrayLike, ad: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    p, v, pd, vd, ad = map(np.asarray, (p, v, pd, vd, ad))
    vr = vd + KP * (pd - p)
    ar = ad + KP * (vd - v)
    return vr - v, ar, vr


def _msdot(
    method: str,
    p: Vec3,
    v: Vec3,
    q: Quat,
    pd: Vec3,
    vd: Vec3,
    ad: Vec3,
    x: Vec3 = (0.0, 0.0, 0.0),
    wind: Vec3 = (0.0, 0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray, Mat9, np.ndarray, np.ndarray]:
    """m s_dot when the law's force is applied exactly: m a = F + m g e3 - Lambda (v - v_w)."""
    r = _rot(q)
    f, est = desired_force(method_id(method), PRM, p, v, r, pd, vd, ad, x)
    acc = (np.array(f) + M * G * np.array([0, 0, 1.0]) - _lam(r, np.subtract(v, wind))) / M
    s, ar, vr = _s_and_ar(p, v, pd, vd, ad)
    return M * (ar - acc), s, r, np.array(est), vr


@settings(max_examples=60, deadline=None)
@given(vec, vec, quat, vec, vec, vec)
def test_drag_utilization_closes_loop_with_drag_as_damping(
    p: Vec3, v: Vec3, q: Quat, pd: Vec3, vd: Vec3, ad: Vec3
) -> None:
    msd, s, r, _, _ = _msdot("drag_utilization", p, v, q, pd, vd, ad)
    np.testing.assert_allclose(msd, -(KD * s) - _lam(r, s), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(vec, vec, quat, vec, vec, vec)
def test_baseline_and_compensation(p: Vec3, v: Vec3, q: Quat, pd: Vec3, vd: Vec3, ad: Vec3) -> None:
    msd, s, r, _, _ = _msdot("baseline", p, v, q, pd, vd, ad)
    # m s_dot = -K_D s - F_w with F_w = -Lambda v in zero wind
    np.testing.assert_allclose(msd, -(KD * s) + _lam(r, np.asarray(v)), atol=1e-9)
    msd, s, r, _, _ = _msdot("compensation", p, v, q, pd, vd, ad)
    np.testing.assert_allclose(msd, -(KD * s), atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(vec, vec, quat, vec, vec, vec, vec)
def test_wso_with_exact_wind_estimate_cancels_wind(
    p: Vec3, v: Vec3, q: Quat, pd: Vec3, vd: Vec3, ad: Vec3, wind: Vec3
) -> None:
    # with v_w_hat = v_w the WSO closes the same loop as drag-utilization in zero wind
    mu = tuple(np.asarray(wind) - PRM[16:19] * np.asarray(v))
    msd, s, r, est, _ = _msdot("wso", p, v, q, pd, vd, ad, x=mu, wind=wind)
    np.testing.assert_allclose(est, wind, atol=1e-12)
    np.testing.assert_allclose(msd, -(KD * s) - _lam(r, s), atol=1e-9)


def _euler_plant_observer(
    method: str, q: Quat, wind: np.ndarray, steps: int, dt: float, d: np.ndarray = D
) -> tuple[np.ndarray, Mat9]:
    """Fly the ideal translational model (fixed attitude) with Euler, the observer alongside."""
    prm = law_params(M, KP, KD, d, [0.07] * 3, [0.4] * 3, [0.4] * 3)
    mid = method_id(method)
    r = _rot(q)
    p = np.zeros(3)
    v = np.array([0.3, -0.2, 0.1])
    x = laws.observer_init(mid, prm, _v3(v), (0.0, 0.0, 0.0))
    ests = []
    for _ in range(steps):
        f, est = desired_force(mid, prm, _v3(p), _v3(v), r, (0, 0, 0), (0, 0, 0), (0, 0, 0), x)
        ests.append(np.array(est))
        fw = -_lam(r, v - wind, d)
        acc = (np.array(f) + M * G * np.array([0, 0, 1.0]) + fw) / M
        x = observer_update(mid, prm, _v3(p), _v3(v), r, (0, 0, 0), (0, 0, 0), _v3(f), x, dt)
        p = p + dt * v
        v = v + dt * acc
    return np.array(ests), r


def test_wso_error_decays_at_L_Lambda_over_m_and_stays_where_d_is_zero() -> None:
    q = (math.cos(0.3), 0.2, math.sin(0.3), 0.1)
    wind = np.array([2.0, -1.0, 0.5])
    dt = 1e-3
    ests, r = _euler_plant_observer("wso", q, wind, 4000, dt)
    rm = np.array(r).reshape(3, 3)
    a = 0.4 * rm @ np.diag(D) @ rm.T  # (1/m) L Lambda with L = 0.4 I
    e = wind - ests
    # exact discrete identity of forward Euler: e_{k+1} = (I - dt A) e_k
    step = np.eye(3) - dt * a
    np.testing.assert_allclose(e[1:], e[:-1] @ step.T, atol=1e-10)
    # and the continuous rate: e(t) = expm(-A t) e(0) within the Euler error
    t = 3999 * dt
    np.testing.assert_allclose(e[-1], expm(-a * t) @ e[0], atol=2e-3)
    # along body z (d3 = 0) the error does not decay at all
    b3 = rm[:, 2]
    np.testing.assert_allclose(e @ b3, e[0] @ b3, atol=1e-9)
    # along body x it decays at l*d1
    b1 = rm[:, 0]
    assert e[-1] @ b1 == pytest.approx(math.exp(-0.4 * 0.28 * t) * (e[0] @ b1), rel=2e-3)


def test_do_tracks_a_constant_disturbance() -> None:
    q = (1.0, 0.0, 0.0, 0.0)
    wind = np.array([1.5, 0.7, 0.0])
    dt = 1e-3
    # DO with zero drag model: the lumped disturbance is F_w, constant at constant v - v_w
    d_flat = np.array([0.28, 0.26, 0.1])
    ests, r = _euler_plant_observer("do", q, wind, 20000, dt, d=d_flat)
    # at the end the vehicle is at rest (s -> 0): F_w = Lambda v_w
    fw_end = _lam(r, wind, d_flat)
    np.testing.assert_allclose(ests[-1], fw_end, rtol=2e-3, atol=2e-3)
    ests2, r = _euler_plant_observer("du_do", q, wind, 20000, dt, d=d_flat)
    np.testing.assert_allclose(ests2[-1], fw_end, rtol=2e-3, atol=2e-3)


@settings(max_examples=60, deadline=None)
@given(vec, vec, quat, vec, vec, vec, st.tuples(*[st.floats(0.05, 1.0) for _ in range(3)]))
def test_adaptive_lyapunov_derivative(
    p: Vec3, v: Vec3, q: Quat, pd: Vec3, vd: Vec3, ad: Vec3, dhat: Vec3
) -> None:
    """V2 = m/2 s's + m/2 d~' Gamma^-1 d~ has V2_dot = -s'(K_D + Lambda)s <= 0 (no projection)."""
    dh = np.asarray(dhat)
    msd, s, r, _, _ = _msdot("adaptive", p, v, q, pd, vd, ad, x=_v3(dh))
    dt = 1e-7
    nx = np.array(
        observer_update(method_id("adaptive"), PRM, p, v, r, pd, vd, (0, 0, 0), _v3(dh), dt)
    )
    if np.any(nx == 0.0):  # projection active: the identity needs the unprojected law
        return
    ddot = (nx - dh) / dt
    gamma = PRM[10:13]
    dtil = D - dh
    v2dot = s @ msd - M * dtil @ (ddot / gamma)
    lam_s = _lam(r, s)
    assert v2dot == pytest.approx(-(s @ (KD * s)) - s @ lam_s, rel=1e-6, abs=1e-7)
    assert v2dot <= 1e-7


def test_adaptive_projection_keeps_d_hat_nonnegative() -> None:
    r = _rot((1.0, 0.0, 0.0, 0.0))
    # s and v_r of opposite sign drive d_hat down
    nx = observer_update(
        method_id("adaptive"),
        PRM,
        (0, 0, 0),
        (2.0, 2.0, 2.0),
        r,
        (0.0, 0, 0),
        (1.0, 1.0, 1.0),
        (0, 0, 0),
        (0.01, 0.01, 0.01),
        1.0,
    )
    assert min(nx) == 0.0


def test_run_law_equals_the_step_functions() -> None:
    rng = np.random.default_rng(3)
    n = 200
    t = np.cumsum(rng.uniform(0.005, 0.015, n))
    p, v, pd, vd, ad = (rng.normal(size=(n, 3)) for _ in range(5))
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    thrust = rng.uniform(3, 10, n)
    for name in laws.METHODS:
        mid = method_id(name)
        f_all, _, x_all = laws.run_law(mid, PRM, t, p, v, q, pd, vd, ad, thrust, np.zeros(3))
        x = (0.0, 0.0, 0.0)
        for k in range(n):
            r = quat_to_rot9(*q[k])
            f, _ = desired_force(
                mid, PRM, tuple(p[k]), tuple(v[k]), r, tuple(pd[k]), tuple(vd[k]), tuple(ad[k]), x
            )
            # compiled in another context (FMA contraction may differ): equal to rounding
            np.testing.assert_allclose(f_all[k], f, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(x_all[k], x, rtol=1e-12, atol=1e-12)
            b3 = np.array([r[2], r[5], r[8]])
            if k + 1 < n:
                x = observer_update(
                    mid,
                    PRM,
                    tuple(p[k]),
                    tuple(v[k]),
                    r,
                    tuple(pd[k]),
                    tuple(vd[k]),
                    tuple(-thrust[k] * b3),
                    x,
                    t[k + 1] - t[k],
                )


def test_law_params_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match="kp must have 3 entries"):
        law_params(1.0, [1, 2], [1, 2, 3], [0, 0, 0])
    with pytest.raises(ValueError, match="mass must be positive"):
        law_params(0.0, [1, 2, 3], [1, 2, 3], [0, 0, 0])
    with pytest.raises(ValueError, match="unknown method"):
        method_id("pid")


@settings(max_examples=60, deadline=None)
@given(vec, vec, quat, vec, vec, vec)
def test_faessler_with_no_drag_is_the_baseline_bitwise(
    p: Vec3, v: Vec3, q: Quat, pd: Vec3, vd: Vec3, ad: Vec3
) -> None:
    prm0 = law_params(M, KP, KD, [0.0, 0.0, 0.0])
    r = _rot(q)
    base, _ = desired_force(method_id("baseline"), prm0, p, v, r, pd, vd, ad, (0.0, 0.0, 0.0))
    fa, est = desired_force(method_id("faessler"), prm0, p, v, r, pd, vd, ad, (0.0, 0.0, 0.0))
    assert np.array_equal(fa, base) and est == (0.0, 0.0, 0.0)


@settings(max_examples=60, deadline=None)
@given(vec, vec, st.floats(-math.pi, math.pi), st.floats(0.0, 0.6), st.floats(0.0, 0.6))
def test_faessler_on_its_reference_attitude_meets_the_reference_exactly(
    vd: Vec3, ad: Vec3, yaw: float, d1: float, d2: float
) -> None:
    """On the reference (p = p_d, v = v_d) with the attitude R_ref that the drag's flatness
    gives, the desired force lies along -b3 (the rotors can produce it) and the plant
    ``m a = F + m g e3 - m R D R^T v`` meets ``a_d`` exactly: the drag is cancelled."""
    d = np.array([d1, d2, 0.1])
    prm = law_params(M, KP, KD, d)
    heading = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    r_ref = laws.reference_attitude(_v3(d), vd, ad, _rot(heading))
    rm = np.array(r_ref).reshape(3, 3)
    assert np.allclose(rm.T @ rm, np.eye(3), atol=1e-12) and np.linalg.det(rm) > 0
    pd = (0.3, -1.0, -2.0)
    f, _ = desired_force(method_id("faessler"), prm, pd, vd, r_ref, pd, vd, ad, (0.0, 0.0, 0.0))
    fv = np.asarray(f)
    b3 = rm[:, 2]
    assert np.allclose(np.cross(fv, b3), 0.0, atol=1e-9 * max(1.0, float(np.linalg.norm(fv))))
    acc = (fv + M * G * np.array([0.0, 0.0, 1.0]) - M * rm @ np.diag(d) @ rm.T @ np.asarray(vd)) / M
    np.testing.assert_allclose(acc, ad, atol=1e-9)
    # the heading is kept: b1 has no component along y_c of the vehicle's yaw
    assert abs(rm[:, 0] @ np.array([-math.sin(yaw), math.cos(yaw), 0.0])) < 1e-9
