"""The translational tracking laws (the paper's seven and one comparator from outside it) and
their observers, as pure step functions.

Conventions are those of :mod:`quadlog.conventions` (NED/FRD, ``D`` mass-normalised in 1/s,
``Lambda = m R D R^T`` in kg/s). With ``e_p = p_d - p``, ``v_r = v_d + K_P e_p``,
``a_r = a_d + K_P (v_d - v)`` and ``s = v_r - v``, every method returns a desired force ``F``
(world frame, N):

============== ====================================================================
method id      desired force
============== ====================================================================
baseline       ``F0 = -m g e3 + m a_r + K_D s``                       (paper eq. 6)
compensation   ``F0 + Lambda v``                       (feed-forward drag cancelling)
drag_utiliz.   ``F1 = F0 + Lambda v_r``                               (paper eq. 11)
adaptive       ``F0 + m R Q d_hat``, ``Q = diag(R^T v_r)``      (paper eq. 14 and 17)
do             ``F0 - dhat_DO`` (lumped disturbance observer)
du_do          ``F1 - dhat_DO`` (observer on the wind part only)
wso            ``F2 = F1 - Lambda v_w_hat``                       (paper eq. 20, 21)
faessler       ``F0 + m R_ref D R_ref^T v_d``   (reference-based drag compensation)
============== ====================================================================

``faessler`` is the rotor-drag feed-forward of Faessler, Franchi and Scaramuzza (2018,
"Differential flatness of quadrotor dynamics subject to rotor drag"), the comparator most of
the field uses: the drag is cancelled as the reference would meet it, with the reference's
velocity ``v_d`` and the attitude ``R_ref`` that the flatness of the drag model gives for the
reference. In NED/FRD with ``m a = -f b3 + m g e3 - m R D R^T v``, projecting on ``b1`` and
``b2`` gives ``b1 . alpha = 0`` and ``b2 . beta = 0`` with ``alpha = a_d - g e3 + d1 v_d`` and
``beta = a_d - g e3 + d2 v_d``; with the heading axis ``y_c``:
``b1 = (alpha x y_c)/|.|``, ``b2 = (b1 x beta)/|.|``, ``b3 = b1 x b2`` (their eqs. 14-16). The
feed-forward ``m (a_d - g e3) + m R_ref D R_ref^T v_d`` then lies along ``-b3_ref`` exactly, so
a vehicle on the reference with that attitude meets ``a_d`` exactly. The heading ``y_c`` is
taken from the vehicle's attitude (the laws do not receive the reference yaw; the heading only
enters through ``d1 - d2``, and on the reference the two coincide). With ``D = 0`` the law is
``baseline``.

Observer states (one 3-vector per method, ``x``):

- ``adaptive``: ``x = d_hat`` (1/s); ``d_hat_dot = Gamma Q R^T s`` (the mass factor of the
  paper's law is absorbed in ``Gamma``), projected onto ``d_hat >= 0`` after each step.
- ``do``: ``x = z`` (N), ``dhat = z + m L_DO v``,
  ``z_dot = -L_DO z - L_DO (m L_DO v + F_app + m g e3)``, so ``dhat_dot = L_DO (F_w - dhat)``.
- ``du_do``: as ``do`` with the model drag ``-Lambda v`` moved into the prediction, so that
  ``dhat`` estimates only the wind part ``Lambda v_w``.
- ``wso``: ``x = mu`` (m/s), ``v_w_hat = mu + L v``,
  ``mu_dot = -(1/m) L Lambda mu - (1/m) L (Lambda L v + F_app - Lambda v + m g e3)``, so that in
  constant wind ``e_dot = -(1/m) L Lambda e`` for ``e = v_w - v_w_hat``.

``wso`` on a calibrated force model (:func:`wso_model_update`): the drag force
``F_w = -m R h(u)``, ``u = R^T (v - v_w)``, ``h_i(u) = d_i s u_i + c_i |u| u_i`` (``s`` the
rotor-speed scale, 1 without it), and ``mu_dot = -(1/m) L (F_app + m g e3 + F_w(v_w_hat))``,
so that ``v_w_hat_dot = (1/m) L (F_w - F_w(v_w_hat))``. With every ``c_i = 0`` and ``s = 1`` it
is the WSO above, operation for operation.

``F_app`` is the force the vehicle applies, ``-f b3``: in the simulator the commanded collective
thrust along the measured ``b3``; in a replay the logged thrust along the logged ``b3``. The
observers are integrated with forward Euler at the translational-loop period, as an onboard
implementation would.

The parameter vector ``prm`` (see :func:`law_params`) is laid out as
``[m, kp(3), kd(3), d(3), gamma(3), l_do(3), l_wso(3)]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.core.jit import jit, jit_inline
from quadlog.core.layout import entries, pack
from quadlog.core.rotations import (
    Mat9,
    Vec3,
    add3,
    cross3,
    mattvec,
    matvec,
    mul3,
    norm3,
    quat_to_rot9,
    scale3,
    sub3,
)

__all__ = [
    "ADAPTIVE",
    "BASELINE",
    "COMPENSATION",
    "DF_GATE",
    "DF_Q_RATE",
    "DF_R_ACC",
    "DF_STOP",
    "DM_DENSITY",
    "DM_KIND",
    "DM_K_X",
    "DM_K_Y",
    "DM_MCOEF",
    "DM_USE_BX",
    "DM_USE_BY",
    "DM_USE_M",
    "DO",
    "DRAG_EKF2",
    "DRAG_FILTER_LAYOUT",
    "DRAG_MODEL_LAYOUT",
    "DRAG_MODEL_LEN",
    "DRAG_PER_AXIS",
    "DRAG_UTILIZATION",
    "DU_DO",
    "FAESSLER",
    "METHODS",
    "N_PARAMS",
    "PARAM_LAYOUT",
    "P_D",
    "P_GAMMA",
    "P_KD",
    "P_KP",
    "P_L_DO",
    "P_L_WSO",
    "P_MASS",
    "WSO",
    "desired_force",
    "drag_filter",
    "drag_model",
    "drag_specific_force",
    "lambda_times",
    "law_params",
    "method_id",
    "observer_init",
    "observer_update",
    "reference_attitude",
    "run_drag_fusion",
    "run_law",
    "run_law_into",
    "run_wso_model",
    "wso_model_update",
]

BASELINE = 0
COMPENSATION = 1
DRAG_UTILIZATION = 2
ADAPTIVE = 3
DO = 4
DU_DO = 5
WSO = 6
FAESSLER = 7

METHODS: tuple[str, ...] = (
    "baseline",
    "compensation",
    "drag_utilization",
    "adaptive",
    "do",
    "du_do",
    "wso",
    "faessler",
)
"""Method ids in the order of their integer codes."""

PARAM_LAYOUT: tuple[str, ...] = (
    "mass",
    *(f"{gain}_{axis}" for gain in ("kp", "kd", "d", "gamma", "l_do", "l_wso") for axis in "xyz"),
)
"""The laws' ``prm`` vector (:func:`law_params`): the mass (kg), then the diagonals of ``K_P``,
``K_D``, ``D``, ``Gamma``, ``L_DO`` and the WSO's ``L``, x y z each. The kernels read it
through the indices below (the first entry of each diagonal)."""
P_MASS = PARAM_LAYOUT.index("mass")
P_KP = PARAM_LAYOUT.index("kp_x")
P_KD = PARAM_LAYOUT.index("kd_x")
P_D = PARAM_LAYOUT.index("d_x")
P_GAMMA = PARAM_LAYOUT.index("gamma_x")
P_L_DO = PARAM_LAYOUT.index("l_do_x")
P_L_WSO = PARAM_LAYOUT.index("l_wso_x")
N_PARAMS = len(PARAM_LAYOUT)


def method_id(name: str) -> int:
    """Integer code of a method id; raises ``ValueError`` for an unknown one."""
    try:
        return METHODS.index(name)
    except ValueError:
        msg = f"unknown method {name!r}; known methods: {', '.join(METHODS)}"
        raise ValueError(msg) from None


def law_params(
    mass: float,
    kp: NDArray[np.float64] | list[float],
    kd: NDArray[np.float64] | list[float],
    d: NDArray[np.float64] | list[float],
    gamma: NDArray[np.float64] | list[float] = (0.0, 0.0, 0.0),  # type: ignore[assignment]
    l_do: NDArray[np.float64] | list[float] = (0.0, 0.0, 0.0),  # type: ignore[assignment]
    l_wso: NDArray[np.float64] | list[float] = (0.0, 0.0, 0.0),  # type: ignore[assignment]
) -> NDArray[np.float64]:
    """Pack the parameters of the translational laws into the vector the kernels read.

    Parameters
    ----------
    mass : kg.
    kp : diagonal of ``K_P``, 1/s.
    kd : diagonal of ``K_D``, N s/m.
    d : diagonal of ``D`` (mass-normalised), 1/s. For ``adaptive`` it is unused (``d_hat`` is
        the observer state).
    gamma : diagonal of the adaptive gain ``Gamma``.
    l_do : diagonal of the disturbance-observer gain ``L_DO``, 1/s.
    l_wso : diagonal of the wind-speed-observer gain ``L`` (dimensionless).
    """
    if not mass > 0.0:
        msg = f"mass must be positive, got {mass}"
        raise ValueError(msg)
    parts = [np.asarray(a, dtype=np.float64).reshape(-1) for a in (kp, kd, d, gamma, l_do, l_wso)]
    for name, a in zip(("kp", "kd", "d", "gamma", "l_do", "l_wso"), parts, strict=True):
        if a.shape != (3,):
            msg = f"{name} must have 3 entries (a diagonal), got {a.shape[0]}"
            raise ValueError(msg)
        if not np.all(np.isfinite(a)):
            msg = f"{name} must be finite, got {a.tolist()}"
            raise ValueError(msg)
    values = {"mass": float(mass)}
    for gain, a in zip(("kp", "kd", "d", "gamma", "l_do", "l_wso"), parts, strict=True):
        values.update(entries([f"{gain}_{axis}" for axis in "xyz"], a))
    return pack(PARAM_LAYOUT, values)


@jit_inline
def _v(prm: NDArray[np.float64], i: int) -> Vec3:
    return (prm[i], prm[i + 1], prm[i + 2])


@jit
def lambda_times(m: float, r: Mat9, d: Vec3, x: Vec3) -> Vec3:
    """``Lambda x = m R D R^T x``."""
    return scale3(m, matvec(r, mul3(d, mattvec(r, x))))


@jit
def reference_attitude(d: Vec3, v_d: Vec3, a_d: Vec3, r: Mat9) -> Mat9:
    """``R_ref`` of the reference ``(v_d, a_d)`` under rotor drag ``D`` (Faessler et al. 2018).

    The heading axis ``y_c`` is that of the attitude ``r``. Where the construction degenerates
    (``alpha`` along ``y_c``, or ``beta`` along ``b1``: a reference in free fall) ``r`` itself
    is returned.
    """
    xh = norm3((r[0], r[3], 0.0))
    if xh < 1e-9:
        return r
    yc = (-r[3] / xh, r[0] / xh, 0.0)
    g3 = (0.0, 0.0, G)
    alpha = add3(sub3(a_d, g3), scale3(d[0], v_d))
    beta = add3(sub3(a_d, g3), scale3(d[1], v_d))
    b1 = cross3(alpha, yc)
    n1 = norm3(b1)
    if n1 < 1e-9:
        return r
    b1 = scale3(1.0 / n1, b1)
    b2 = cross3(b1, beta)
    n2 = norm3(b2)
    if n2 < 1e-9:
        return r
    b2 = scale3(1.0 / n2, b2)
    b3 = cross3(b1, b2)
    return (b1[0], b2[0], b3[0], b1[1], b2[1], b3[1], b1[2], b2[2], b3[2])


@jit_inline
def desired_force(
    method: int,
    prm: NDArray[np.float64],
    p: Vec3,
    v: Vec3,
    r: Mat9,
    p_d: Vec3,
    v_d: Vec3,
    a_d: Vec3,
    x: Vec3,
) -> tuple[Vec3, Vec3]:
    """Desired force of ``method`` and its estimate output.

    Returns ``(F, est)``: ``F`` in N (world); ``est`` is ``d_hat`` (adaptive, 1/s), the
    disturbance estimate ``dhat`` (do, du_do; N), ``v_w_hat`` (wso; m/s) and zeros otherwise.
    """
    m = prm[P_MASS]
    kp = _v(prm, P_KP)
    kd = _v(prm, P_KD)
    d = _v(prm, P_D)
    e_p = sub3(p_d, p)
    v_r = add3(v_d, mul3(kp, e_p))
    a_r = add3(a_d, mul3(kp, sub3(v_d, v)))
    s = sub3(v_r, v)
    f0 = add3(add3((0.0, 0.0, -m * G), scale3(m, a_r)), mul3(kd, s))
    zero = (0.0, 0.0, 0.0)
    if method == BASELINE:
        return f0, zero
    if method == COMPENSATION:
        return add3(f0, lambda_times(m, r, d, v)), zero
    f1 = add3(f0, lambda_times(m, r, d, v_r))
    if method == DRAG_UTILIZATION:
        return f1, zero
    if method == ADAPTIVE:
        qd = mul3(mattvec(r, v_r), x)
        return add3(f0, scale3(m, matvec(r, qd))), x
    if method == DO or method == DU_DO:
        l_do = _v(prm, P_L_DO)
        dhat = add3(x, scale3(m, mul3(l_do, v)))
        if method == DO:
            return sub3(f0, dhat), dhat
        return sub3(f1, dhat), dhat
    if method == WSO:
        l_w = _v(prm, P_L_WSO)
        vw_hat = add3(x, mul3(l_w, v))
        # F1 - Lambda v_w_hat = F0 + Lambda (v_r - v_w_hat): one rotation pair instead of two
        return add3(f0, lambda_times(m, r, d, sub3(v_r, vw_hat))), vw_hat
    if method == FAESSLER:
        r_ref = reference_attitude(d, v_d, a_d, r)
        return add3(f0, lambda_times(m, r_ref, d, v_d)), zero
    return (np.nan, np.nan, np.nan), zero


@jit_inline
def observer_update(
    method: int,
    prm: NDArray[np.float64],
    p: Vec3,
    v: Vec3,
    r: Mat9,
    p_d: Vec3,
    v_d: Vec3,
    f_app: Vec3,
    x: Vec3,
    dt: float,
) -> Vec3:
    """Observer state after one forward-Euler step of length ``dt`` (s).

    ``f_app`` is the applied force ``-f b3`` (N, world) held over the step. Methods without an
    observer return ``x`` unchanged.
    """
    m = prm[P_MASS]
    if method == ADAPTIVE:
        kp = _v(prm, P_KP)
        gamma = _v(prm, P_GAMMA)
        v_r = add3(v_d, mul3(kp, sub3(p_d, p)))
        s = sub3(v_r, v)
        rate = mul3(gamma, mul3(mattvec(r, v_r), mattvec(r, s)))
        nx = add3(x, scale3(dt, rate))
        return (max(nx[0], 0.0), max(nx[1], 0.0), max(nx[2], 0.0))
    if method == DO or method == DU_DO:
        l_do = _v(prm, P_L_DO)
        pred = add3(add3(scale3(m, mul3(l_do, v)), f_app), (0.0, 0.0, m * G))
        if method == DU_DO:
            pred = sub3(pred, lambda_times(m, r, _v(prm, P_D), v))
        z_dot = sub3(scale3(-1.0, mul3(l_do, x)), mul3(l_do, pred))
        return add3(x, scale3(dt, z_dot))
    if method == WSO:
        d = _v(prm, P_D)
        l_w = _v(prm, P_L_WSO)
        # (1/m) L Lambda y = L R D R^T y, so
        # mu_dot = -L R D R^T (mu + L v - v) - (1/m) L (F_app + m g e3)
        y = add3(x, sub3(mul3(l_w, v), v))
        a = mul3(l_w, matvec(r, mul3(d, mattvec(r, y))))
        g = add3(f_app, (0.0, 0.0, m * G))
        mu_dot = sub3(scale3(-1.0, a), scale3(1.0 / m, mul3(l_w, g)))
        return add3(x, scale3(dt, mu_dot))
    return x


@jit_inline
def wso_model_update(
    prm: NDArray[np.float64],
    c: Vec3,
    s: float,
    v: Vec3,
    r: Mat9,
    f_app: Vec3,
    x: Vec3,
    dt: float,
    ku: float = 0.0,
    kl: float = 0.0,
) -> Vec3:
    """One forward-Euler step of the WSO on the force model ``h_i(u) = d_i s u_i + c_i |u| u_i``
    (``+ k_L (u_x^2 + u_y^2)`` on z: the aero form's translational lift, ``kl`` 1/m).

    ``c`` (1/m) the quadratic coefficients on the airspeed norm, ``s`` the rotor-speed scale
    of the linear term (1 without it); ``d`` and ``L`` come from ``prm``. ``ku`` (1/(m/s)) the
    airspeed thrust map's ``k_u``: the applied thrust is ``f_app (1 + k_u |u|)`` at the
    estimated airspeed. Reduces to the ``wso`` branch of :func:`observer_update` when ``c =
    0``, ``s = 1``, ``ku = 0`` and ``kl = 0``.
    """
    m = prm[P_MASS]
    d = _v(prm, P_D)
    l_w = _v(prm, P_L_WSO)
    # y = v_w_hat - v = -(v - v_w_hat), so R^T y = -u and h(-u) = -h(u) (h is odd)
    y = add3(x, sub3(mul3(l_w, v), v))
    uy = mattvec(r, y)
    n = math.sqrt(uy[0] * uy[0] + uy[1] * uy[1] + uy[2] * uy[2])
    h = add3(scale3(s, mul3(d, uy)), scale3(n, mul3(c, uy)))
    if kl != 0.0:  # the lift is even in u: h_z(u) = -(h_z(-u)) needs its sign turned
        h = (h[0], h[1], h[2] - kl * (uy[0] * uy[0] + uy[1] * uy[1]))
    a = mul3(l_w, matvec(r, h))
    if ku != 0.0:
        f_app = scale3(1.0 + ku * n, f_app)
    g = add3(f_app, (0.0, 0.0, m * G))
    mu_dot = sub3(scale3(-1.0, a), scale3(1.0 / m, mul3(l_w, g)))
    return add3(x, scale3(dt, mu_dot))


@jit
def run_wso_model(
    prm: NDArray[np.float64],
    c: NDArray[np.float64],
    t: NDArray[np.float64],
    v: NDArray[np.float64],
    q: NDArray[np.float64],
    thrust: NDArray[np.float64],
    scale: NDArray[np.float64],
    x0: NDArray[np.float64],
    ku: float = 0.0,
    offset: NDArray[np.float64] | None = None,
    kl: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Run :func:`wso_model_update` over recorded arrays: ``(N,)`` times (s), ``(N, 3)``
    velocities, ``(N, 4)`` attitudes, ``(N,)`` collective thrust (N, along ``-b3``; times ``1
    + ku |u|`` with the airspeed thrust map) and rotor-speed scale ``s``. ``offset`` (m/s^2,
    body frame): the calibrated model's specific-force offset ``b`` (``acc = ... + b``), a
    force the model holds, applied as ``m R b`` beside the thrust (the model used whole, as
    identify's wind fit uses it); ``kl`` (1/m) the aero form's translational lift. Returns
    ``(v_w_hat, x)``, each ``(N, 3)``, at each sample before that sample's update."""
    n = t.shape[0]
    est = np.empty((n, 3))
    xs = np.empty((n, 3))
    cc = (c[0], c[1], c[2])
    l_w = _v(prm, P_L_WSO)
    x = (x0[0], x0[1], x0[2])
    m = prm[P_MASS]
    b = (0.0, 0.0, 0.0) if offset is None else (offset[0], offset[1], offset[2])
    for k in range(n):
        r = quat_to_rot9(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        vk = (v[k, 0], v[k, 1], v[k, 2])
        w_hat = add3(x, mul3(l_w, vk))
        xs[k, 0], xs[k, 1], xs[k, 2] = x
        est[k, 0], est[k, 1], est[k, 2] = w_hat
        if k + 1 < n:
            fk = thrust[k]
            f_app = (
                -fk * r[2] + m * (r[0] * b[0] + r[1] * b[1] + r[2] * b[2]),
                -fk * r[5] + m * (r[3] * b[0] + r[4] * b[1] + r[5] * b[2]),
                -fk * r[8] + m * (r[6] * b[0] + r[7] * b[1] + r[8] * b[2]),
            )
            x = wso_model_update(prm, cc, scale[k], vk, r, f_app, x, t[k + 1] - t[k], ku, kl)
    return est, xs


@jit
def observer_init(method: int, prm: NDArray[np.float64], v: Vec3, est0: Vec3) -> Vec3:
    """Observer state whose estimate output equals ``est0`` at velocity ``v``."""
    m = prm[P_MASS]
    if method == DO or method == DU_DO:
        return sub3(est0, scale3(m, mul3(_v(prm, P_L_DO), v)))
    if method == WSO:
        return sub3(est0, mul3(_v(prm, P_L_WSO), v))
    return est0


@jit
def run_law_into(
    method: int,
    prm: NDArray[np.float64],
    t: NDArray[np.float64],
    p: NDArray[np.float64],
    v: NDArray[np.float64],
    q: NDArray[np.float64],
    p_d: NDArray[np.float64],
    v_d: NDArray[np.float64],
    a_d: NDArray[np.float64],
    thrust: NDArray[np.float64],
    x0: NDArray[np.float64],
    f_out: NDArray[np.float64],
    est_out: NDArray[np.float64],
    x_out: NDArray[np.float64],
) -> None:
    """:func:`run_law` writing into caller-provided ``(N, 3)`` outputs (reusable buffers)."""
    n = t.shape[0]
    x = (x0[0], x0[1], x0[2])
    for k in range(n):
        r = quat_to_rot9(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        pk = (p[k, 0], p[k, 1], p[k, 2])
        vk = (v[k, 0], v[k, 1], v[k, 2])
        pdk = (p_d[k, 0], p_d[k, 1], p_d[k, 2])
        vdk = (v_d[k, 0], v_d[k, 1], v_d[k, 2])
        adk = (a_d[k, 0], a_d[k, 1], a_d[k, 2])
        f, est = desired_force(method, prm, pk, vk, r, pdk, vdk, adk, x)
        x_out[k, 0], x_out[k, 1], x_out[k, 2] = x
        f_out[k, 0], f_out[k, 1], f_out[k, 2] = f
        est_out[k, 0], est_out[k, 1], est_out[k, 2] = est
        if k + 1 < n:
            b3 = (r[2], r[5], r[8])
            fk = thrust[k]
            if np.isnan(fk):
                fk = max(-(f[0] * b3[0] + f[1] * b3[1] + f[2] * b3[2]), 0.0)
            f_app = (-fk * b3[0], -fk * b3[1], -fk * b3[2])
            x = observer_update(method, prm, pk, vk, r, pdk, vdk, f_app, x, t[k + 1] - t[k])


@jit
def run_law(
    method: int,
    prm: NDArray[np.float64],
    t: NDArray[np.float64],
    p: NDArray[np.float64],
    v: NDArray[np.float64],
    q: NDArray[np.float64],
    p_d: NDArray[np.float64],
    v_d: NDArray[np.float64],
    a_d: NDArray[np.float64],
    thrust: NDArray[np.float64],
    x0: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Run one law and its observer over recorded arrays (the offline-replay kernel).

    Inputs are ``(N,)`` times (s), ``(N, 3)`` positions, velocities and setpoints, ``(N, 4)``
    attitudes and ``(N,)`` applied collective thrust (N, along ``-b3``). If ``thrust[k]`` is
    NaN, the thrust the law itself commands, ``f = -F . b3``, is used (closed-loop ideal).
    Returns ``(F, est, x)``, each ``(N, 3)``: the desired force, the estimate output and the
    observer state at each sample (before that sample's update). ``x0`` is the initial state.
    See :func:`run_law_into` to reuse output buffers.
    """
    n = t.shape[0]
    f_out = np.empty((n, 3))
    est_out = np.empty((n, 3))
    x_out = np.empty((n, 3))
    run_law_into(method, prm, t, p, v, q, p_d, v_d, a_d, thrust, x0, f_out, est_out, x_out)
    return f_out, est_out, x_out


# --- the autopilots' drag-fusion wind filters (quadlog.identify.autopilot cites the sources) ---

DRAG_EKF2 = 0  # PX4 EKF2 (v1.13+): momentum + elliptic-blend bluff body, |u| the 3-D norm
DRAG_PER_AXIS = 1  # ArduPilot EKF3, and PX4's ECL EKF before MCOEF: per-axis u_a |u_a|
RHO_SL = 1.225  # kg/m^3, both estimators' sea-level density
DRAG_MODEL_LAYOUT: tuple[str, ...] = (
    "kind",
    "mcoef",
    "k_x",
    "k_y",
    "use_m",
    "use_bx",
    "use_by",
    "density",
)
"""The ``model`` vector (:func:`drag_model`): the kind (``DRAG_EKF2`` or ``DRAG_PER_AXIS``),
MCOEF (1/s), ``k = 1/BCOEF`` on x and y (m^2/kg), the switches of the momentum and the two
bluff-body terms (0/1), and ``density``: EKF2's rho (kg/m^3) or the per-axis kernel's figure
(:func:`quadlog.identify.autopilot.estimator_density`). The kernels read it through the
indices below; an axis ``a`` (0 x, 1 y) adds to the x entry."""
DM_KIND = DRAG_MODEL_LAYOUT.index("kind")
DM_MCOEF = DRAG_MODEL_LAYOUT.index("mcoef")
DM_K_X = DRAG_MODEL_LAYOUT.index("k_x")
DM_K_Y = DRAG_MODEL_LAYOUT.index("k_y")
DM_USE_M = DRAG_MODEL_LAYOUT.index("use_m")
DM_USE_BX = DRAG_MODEL_LAYOUT.index("use_bx")
DM_USE_BY = DRAG_MODEL_LAYOUT.index("use_by")
DM_DENSITY = DRAG_MODEL_LAYOUT.index("density")
DRAG_MODEL_LEN = len(DRAG_MODEL_LAYOUT)
assert DM_K_Y == DM_K_X + 1 and DM_USE_BY == DM_USE_BX + 1  # indexed by axis in the kernels

DRAG_FILTER_LAYOUT: tuple[str, ...] = ("r_acc", "q_rate", "gate", "stop_on_reject")
"""The ``filt`` vector (:func:`drag_filter`) of :func:`run_drag_fusion`."""
DF_R_ACC = DRAG_FILTER_LAYOUT.index("r_acc")
DF_Q_RATE = DRAG_FILTER_LAYOUT.index("q_rate")
DF_GATE = DRAG_FILTER_LAYOUT.index("gate")
DF_STOP = DRAG_FILTER_LAYOUT.index("stop_on_reject")


def drag_model(
    kind: int, mcoef: float, k_x: float, k_y: float, use: Sequence[bool], density: float
) -> NDArray[np.float64]:
    """The ``model`` vector of :func:`drag_specific_force` and :func:`run_drag_fusion`;
    ``use`` switches the (momentum, bluff-body x, bluff-body y) terms."""
    use_m, use_bx, use_by = (1.0 if on else 0.0 for on in use)
    values = {"kind": float(kind), "mcoef": mcoef, "k_x": k_x, "k_y": k_y}
    values.update(use_m=use_m, use_bx=use_bx, use_by=use_by, density=density)
    return pack(DRAG_MODEL_LAYOUT, values)


def drag_filter(
    r_acc: float, q_rate: float, gate: float, stop_on_reject: bool
) -> NDArray[np.float64]:
    """The ``filt`` vector of :func:`run_drag_fusion` (see there)."""
    values = {"r_acc": r_acc, "q_rate": q_rate, "gate": gate}
    values["stop_on_reject"] = 1.0 if stop_on_reject else 0.0
    return pack(DRAG_FILTER_LAYOUT, values)


@jit_inline
def _drag_one(model: NDArray[np.float64], u0: float, u1: float, u2: float) -> Vec3:
    """Predicted x, y specific force (m/s^2) and the momentum factor for body airspeed u."""
    kind = model[DM_KIND]
    m = model[DM_MCOEF] if model[DM_USE_M] > 0.5 else 0.0
    kx = model[DM_K_X] if model[DM_USE_BX] > 0.5 else 0.0
    ky = model[DM_K_Y] if model[DM_USE_BY] > 0.5 else 0.0
    if kind == DRAG_EKF2:
        rho = max(model[DM_DENSITY], 0.1)
        m_eff = m * np.sqrt(rho / RHO_SL)
        if model[DM_USE_BX] > 0.5 and model[DM_USE_BY] > 0.5:
            nxy = np.sqrt(u0 * u0 + u1 * u1)
            blend = np.sqrt((kx * u0) ** 2 + (ky * u1) ** 2) / nxy if nxy > 0 else 0.0
            kx = blend
            ky = blend
        speed = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
        return (
            -0.5 * kx * rho * u0 * speed - m_eff * u0,
            -0.5 * ky * rho * u1 * speed - m_eff * u1,
            m_eff,
        )
    dr = np.sqrt(model[DM_DENSITY])
    rho = max(RHO_SL * dr, 0.1)
    return (
        -0.5 * kx * rho * u0 * abs(u0) - m * dr * u0,
        -0.5 * ky * rho * u1 * abs(u1) - m * dr * u1,
        m * dr,
    )


@jit
def drag_specific_force(model: NDArray[np.float64], u: NDArray[np.float64]) -> NDArray[np.float64]:
    """The autopilot's predicted body specific force on x and y, ``(N, 2)`` (m/s^2), for body
    airspeeds ``u`` ``(N, 3)`` (m/s, FRD) and a ``model`` vector (:func:`drag_model`)."""
    n = u.shape[0]
    out = np.empty((n, 2))
    for k in range(n):
        p = _drag_one(model, u[k, 0], u[k, 1], u[k, 2])
        out[k, 0] = p[0]
        out[k, 1] = p[1]
    return out


@jit
def run_drag_fusion(
    model: NDArray[np.float64],
    filt: NDArray[np.float64],
    t: NDArray[np.float64],
    v: NDArray[np.float64],
    q: NDArray[np.float64],
    meas: NDArray[np.float64],
    count: NDArray[np.float64],
    w0: NDArray[np.float64],
    p0: NDArray[np.float64],
    w_out: NDArray[np.float64],
    var_out: NDArray[np.float64],
    innov_out: NDArray[np.float64],
    fused_out: NDArray[np.float64],
    q_scale: NDArray[np.float64] | None = None,
) -> None:
    """A Kalman filter on the north and east wind with an autopilot's drag measurement model, as
    the onboard filters fuse it: Kalman gains on the wind states only (PX4-ECL
    ``EKF/drag_fusion.cpp`` and ArduPilot EKF3 ``FuseDragForces``: "Don't allow modification of
    any states other than wind velocity"), the measurement already corrected for the
    accelerometer bias the EKF estimated from its other aiding (no bias state is learned here).

    Fed by recorded velocity ``v`` (N, 3), attitude ``q`` (N, 4) and ``meas`` (N, 2), the body x
    and y drag measurement ``accel - bias`` (m/s^2): at each sample the mean of ``count`` of the
    firmware's drag samples (0: none, the sample is predicted across and not fused). The mean of
    ``n`` samples of variance ``r_acc`` is fused with variance ``r_acc / n``: for a wind that
    changes little over a sample interval this is the information of the ``n`` samples fused
    one by one. ``filt`` (:func:`drag_filter`: r_acc, q_rate, gate, stop_on_reject): the
    measurement variance
    ((m/s^2)^2, as the estimator computes it from its parameter), the wind process variance per
    second (m^2/s^3), the innovation gate (sigmas) and 1 when a rejected x sample skips y as well
    (EKF3). ``w0``, ``p0``: the wind (m/s) and its variance (m^2/s^2) at the first sample. Each
    sample: predict (``P += q dt`` on the diagonal), then fuse x then y sequentially, each gated
    by ``innov^2 < gate^2 S``. The observation Jacobian is EKF2's (the derivative of its predicted
    force with the blended coefficient held fixed) or, for the per-axis model, the EKF3/ECL one:
    ``-Kacc du_a/dw`` with ``Kacc`` the slope at the airspeed the measured force implies. Writes
    the wind before each sample's update, the wind variance, the innovations (NaN where an axis
    is not fused) and 1 where the sample was fused (0 where the gate rejected it or there was
    none). ``q_scale`` (N,), optional: a factor on the process variance of the step into each
    sample (EKF3 raises it with the height rate, ``EK3_WIND_PSCALE``)."""
    n = t.shape[0]
    x = np.zeros(2)
    x[0] = w0[0]
    x[1] = w0[1]
    pm = np.zeros((2, 2))
    pm[0, 0] = p0[0]
    pm[1, 1] = p0[1]
    r_acc = filt[DF_R_ACC]
    gate2 = filt[DF_GATE] * filt[DF_GATE]
    for k in range(n):
        if k > 0:
            dt = t[k] - t[k - 1]
            qk = filt[DF_Q_RATE] * dt * (1.0 if q_scale is None else q_scale[k])
            pm[0, 0] += qk
            pm[1, 1] += qk
        w_out[k, 0] = x[0]
        w_out[k, 1] = x[1]
        var_out[k, 0] = pm[0, 0]
        var_out[k, 1] = pm[1, 1]
        innov_out[k, 0] = np.nan
        innov_out[k, 1] = np.nan
        fused_out[k, 0] = 0.0
        fused_out[k, 1] = 0.0
        if not count[k] > 0:
            continue
        r_k = r_acc / count[k]
        r = quat_to_rot9(q[k, 0], q[k, 1], q[k, 2], q[k, 3])
        for a in range(2):
            if model[DM_USE_M] < 0.5 and model[DM_USE_BX + a] < 0.5:
                continue  # the estimator does not fuse this axis
            rel = (v[k, 0] - x[0], v[k, 1] - x[1], v[k, 2])
            u = mattvec(r, rel)
            pred = _drag_one(model, u[0], u[1], u[2])
            m_a = meas[k, a]
            # d u_b / d w_j = -R[j, b]
            h0 = 0.0
            h1 = 0.0
            if model[DM_KIND] == DRAG_EKF2:
                rho = max(model[DM_DENSITY], 0.1)
                k_a = model[DM_K_X + a] if model[DM_USE_BX + a] > 0.5 else 0.0
                if model[DM_USE_BX] > 0.5 and model[DM_USE_BY] > 0.5:
                    nxy = np.sqrt(u[0] * u[0] + u[1] * u[1])
                    k_a = (
                        np.sqrt((model[DM_K_X] * u[0]) ** 2 + (model[DM_K_Y] * u[1]) ** 2) / nxy
                        if nxy > 0
                        else 0.0
                    )
                speed = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
                for b in range(3):
                    dpdu = -pred[2] * (1.0 if b == a else 0.0)
                    if speed > 0:
                        dpdu -= 0.5 * k_a * rho * ((speed if b == a else 0.0) + u[a] * u[b] / speed)
                    h0 -= dpdu * r[0 * 3 + b]
                    h1 -= dpdu * r[1 * 3 + b]
            else:
                dr = np.sqrt(model[DM_DENSITY])
                rho = max(RHO_SL * dr, 0.1)
                mabs = abs(m_a)
                mcoef = model[DM_MCOEF]
                m = mcoef * dr if model[DM_USE_M] > 0.5 else 0.0
                if model[DM_USE_BX + a] > 0.5:
                    bc = 1.0 / model[DM_K_X + a]
                    if m > 0:
                        spd = (bc / rho) * (-mcoef + np.sqrt(mcoef**2 + 2 * (rho / bc) * mabs))
                    else:
                        spd = np.sqrt(2.0 * bc * mabs / rho)
                    kacc = max(0.1, (rho / bc) * spd + m)
                else:
                    kacc = max(0.1, m)
                h0 = kacc * r[0 * 3 + a]
                h1 = kacc * r[1 * 3 + a]
            innov = pred[a] - m_a
            ph0 = pm[0, 0] * h0 + pm[0, 1] * h1
            ph1 = pm[1, 0] * h0 + pm[1, 1] * h1
            s = r_k + h0 * ph0 + h1 * ph1
            innov_out[k, a] = innov
            if not s >= r_k or innov * innov >= gate2 * s:
                if filt[DF_STOP] > 0.5:
                    break
                continue
            fused_out[k, a] = 1.0
            x[0] -= ph0 / s * innov
            x[1] -= ph1 / s * innov
            pm[0, 0] -= ph0 * ph0 / s
            pm[0, 1] -= ph0 * ph1 / s
            pm[1, 0] -= ph1 * ph0 / s
            pm[1, 1] -= ph1 * ph1 / s
