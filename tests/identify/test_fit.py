"""The fit's statistics against their definitions: Newey-West lag pairs within one log (a
brute-force sum), Andrews' bandwidth from the scores, and ``--validate`` with D held fixed."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from quadlog.core.rotations import quat_to_rot
from quadlog.identify.fit import DragData, andrews_bandwidth, fit_drag, hac_from_scores
from quadlog.identify.run import _predict, _refit_offsets


def _brute_force_s(
    sc: NDArray[np.float64], groups: NDArray[np.int64], bw: int
) -> NDArray[np.float64]:
    """``S`` of the Newey-West estimator by its definition: every pair of samples of the same
    log at a lag up to ``bw``, Bartlett-weighted, one pair at a time."""
    n, p = sc.shape
    s = np.zeros((p, p))
    for t in range(n):
        s += np.outer(sc[t], sc[t])
        for lag in range(1, bw + 1):
            if t - lag >= 0 and groups[t] == groups[t - lag]:
                w = 1.0 - lag / (bw + 1.0)
                s += w * (np.outer(sc[t], sc[t - lag]) + np.outer(sc[t - lag], sc[t]))
    return s


@pytest.mark.parametrize("sizes", [(40, 3, 37), (5, 2, 1, 4, 30), (60,)])
def test_hac_lag_pairs_stay_within_one_log(sizes: tuple[int, ...]) -> None:
    """Logs shorter than the lag window (3, 2, 1 samples against a window of 6) used to lose
    the pairs that straddle two boundaries twice; now every pair is counted once or not."""
    rng = np.random.default_rng(4)
    n = sum(sizes)
    sc = rng.normal(size=(n, 3)) + 0.5
    groups = np.concatenate([np.full(k, i) for i, k in enumerate(sizes)]).astype(np.int64)
    bw = 6
    bread = np.eye(3)  # the sandwich is then S itself
    np.testing.assert_allclose(
        hac_from_scores(sc, bw, groups, bread), _brute_force_s(sc, groups, bw), rtol=1e-12
    )


def test_bandwidth_comes_from_the_scores_not_the_residuals() -> None:
    """Residuals that are AR(1) with rho = 0.9 times a regressor that flips sign at random give
    white scores x_t e_t: their long-run variance needs no lags, and the bandwidth says so.
    The residuals alone would ask for about 1.1447 (4 rho^2 / (1 - rho^2)^2 n)^(1/3) = 88."""
    rng = np.random.default_rng(0)
    n = 5000
    e = np.zeros(n)
    for t in range(1, n):
        e[t] = 0.9 * e[t - 1] + rng.normal()
    x = rng.choice([-1.0, 1.0], size=n)
    assert andrews_bandwidth(e[:, None]) > 60  # what the residuals would give
    assert andrews_bandwidth((x * e)[:, None]) <= 3
    # the same through fit_drag: body x airspeed flips sign, the noise is AR(1)
    speed = 2.0 * x
    zero = np.zeros(n)
    acc = np.stack([-0.3 * speed + 0.05 * e, -0.2 * speed[::-1] + 0.05 * e[::-1], zero], axis=1)
    v = np.stack([speed, speed[::-1], zero], axis=1)
    d = DragData(
        np.arange(n, dtype=np.float64) * 0.01, acc, v, np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    )
    fit = fit_drag([d], (0, 1), bias=False)
    assert fit.bandwidth <= 3
    assert fit.value("d1") == pytest.approx(0.3, abs=0.01)


def _flight(
    d: NDArray[np.float64], bias: NDArray[np.float64], wind: NDArray[np.float64], seed: int
) -> DragData:
    """Noise-free specific force of a vehicle turning through every heading."""
    rng = np.random.default_rng(seed)
    n = 3000
    t = np.arange(n, dtype=np.float64) * 0.02
    yaw = 0.7 * t + 0.3 * np.sin(0.9 * t)
    half = 0.5 * yaw
    q = np.stack([np.cos(half), 0 * half, 0 * half, np.sin(half)], axis=1)
    r = quat_to_rot(q)
    v = np.stack([3 * np.sin(0.4 * t), 2.5 * np.cos(0.55 * t), 0.3 * np.sin(1.3 * t)], axis=1)
    v += 0.01 * rng.normal(size=v.shape)
    u = np.einsum("nji,nj->ni", r, v - wind)
    acc = -d * u + bias
    return DragData(t, acc, v, r, name=f"flight{seed}")


@pytest.mark.parametrize("wind", [False, True])
def test_validate_holds_d_fixed_and_refits_only_the_offsets(wind: bool) -> None:
    d_fit = np.array([0.3, 0.25, 0.0])
    b_true = np.array([0.12, -0.08, 0.0])
    w_true = np.array([1.5, -1.0, 0.0]) if wind else np.zeros(3)
    fit = fit_drag([_flight(d_fit, b_true, w_true, 1)], (0, 1), bias=True, wind=wind)
    np.testing.assert_allclose([fit.value("d1"), fit.value("d2")], d_fit[:2], rtol=1e-6)
    # the validation log's vehicle has 40 % more drag: with D held at the fit's values the
    # offsets take what they can of the misfit (and refitting D would have hidden it)
    val = _flight(1.4 * d_fit, b_true, w_true, 2)
    bias, w = _refit_offsets(fit, val)
    assert bias is not None
    if not wind:
        assert w is None
        u = np.einsum("nji,nj->ni", val.r, val.v)
        expect = (val.acc + d_fit * u).mean(axis=0)  # the mean residual with D fixed
        np.testing.assert_allclose(bias[:2], expect[:2], rtol=1e-10, atol=1e-12)
    else:
        assert w is not None

        def rss(wv: NDArray[np.float64]) -> float:
            y, p = _predict(fit, val, 0, np.r_[wv, 0.0], None)
            r = y - p
            return float(np.sum((r - r.mean(axis=0)) ** 2))

        best = rss(w[:2])
        for dw in ([1e-3, 0], [-1e-3, 0], [0, 1e-3], [0, -1e-3]):
            assert rss(w[:2] + np.array(dw)) >= best  # the wind minimises with D fixed
    y, p = _predict(fit, val, 0, w, bias)
    assert np.sqrt(np.mean((y - p) ** 2)) > 0.05  # the misfit shows
    # and on the training vehicle itself, the same offsets come back exactly
    same = _flight(d_fit, b_true, w_true, 3)
    bias2, w2 = _refit_offsets(fit, same)
    assert bias2 is not None
    np.testing.assert_allclose(bias2[:2], b_true[:2], atol=1e-6)
    if wind:
        assert w2 is not None
        np.testing.assert_allclose(w2[:2], w_true[:2], atol=1e-5)


def _quadratic_flights(wind: NDArray[np.float64], seed: int, n: int = 4000) -> DragData:
    """Specific force of the norm-form quadratic model (d 0.25, c 0.03 on x and y) with
    noise, figure-eight velocities and tilts, in ``wind``."""
    rng = np.random.default_rng(seed)
    t: NDArray[np.float64] = np.arange(n, dtype=np.float64) * 0.01
    roll, pitch, yaw = 0.2 * np.sin(0.9 * t), 0.25 * np.sin(0.7 * t), 0.8 * np.sin(0.2 * t)
    cr, sr, cp, sp, cy, sy = (f(x / 2) for x in (roll, pitch, yaw) for f in (np.cos, np.sin))
    q = np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )
    r = quat_to_rot(q)
    v = np.stack([3.0 * np.cos(0.8 * t), 2.0 * np.cos(1.6 * t), 0.4 * np.sin(0.8 * t)], axis=1)
    u = np.einsum("nji,nj->ni", r, v - wind)
    un = np.linalg.norm(u, axis=1)
    acc = np.zeros((n, 3))
    for a, (d, c) in enumerate(((0.25, 0.03), (0.25, 0.03))):
        acc[:, a] = -(d * u[:, a] + c * un * u[:, a]) + 0.05 + rng.normal(0, 0.05, n)
    acc[:, 2] = -9.80665
    return DragData(t, acc, v, r, name=f"quadratic {seed}")


def test_one_quadratic_term_identify_and_the_family_fit_the_same_model() -> None:
    """identify's ``--model quadratic`` (fit.py) and the calibrated family's quadratic form
    (models.py) have one regressor, ``|u| u_a`` on the airspeed norm: on the same samples with
    the same (zero) wind they give the same coefficients, and both recover the truth."""
    from quadlog.identify.models import ModelData, fit_model

    data = [_quadratic_flights(np.zeros(3), 1), _quadratic_flights(np.zeros(3), 2)]
    fit = fit_drag(data, (0, 1), bias=True, quadratic=True)
    fam = fit_model(
        [ModelData(d.t, d.acc, d.v, d.r) for d in data], "quadratic", [[0, 0, 0]] * 2, (0, 1)
    )
    for a in (0, 1):
        assert fit.value(f"d{a + 1}") == pytest.approx(float(fam.d[a]), rel=1e-10)
        assert fit.value(f"c{a + 1}") == pytest.approx(float(fam.c[a]), rel=1e-10)
        assert fit.value(f"d{a + 1}") == pytest.approx(0.25, abs=0.01)
        assert fit.value(f"c{a + 1}") == pytest.approx(0.03, abs=0.003)


def test_the_quadratic_term_wind_gradient_is_its_derivative() -> None:
    """``quadratic_term_wind_gradient`` against central differences of ``|u| u_a`` in the
    wind, and the wind fit with the quadratic term recovers the wind."""
    from quadlog.identify.fit import quadratic_term, quadratic_term_wind_gradient

    d = _quadratic_flights(np.array([4.0, -2.0, 0.0]), 3, n=50)
    w = np.array([4.0, -2.0, 0.3])
    h = 1e-6
    for a in (0, 1):
        vrel = d.v - w
        u = np.einsum("nji,nj->ni", d.r, vrel)
        g = quadratic_term_wind_gradient(u, vrel, d.r, a, 3)
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            up = np.einsum("nji,nj->ni", d.r, d.v - (w + e))
            um = np.einsum("nji,nj->ni", d.r, d.v - (w - e))
            fd = -(quadratic_term(up, a) - quadratic_term(um, a)) / (2 * h)
            np.testing.assert_allclose(g[:, j], fd, rtol=1e-6, atol=1e-8)
    windy = fit_drag(
        [_quadratic_flights(np.array([4.0, -2.0, 0.0]), 4)], (0, 1), wind=True, quadratic=True
    )
    assert windy.value("wind_x[0]") == pytest.approx(4.0, abs=0.1)
    assert windy.value("wind_y[0]") == pytest.approx(-2.0, abs=0.1)
