"""Least-squares identification of the drag matrix D from body-frame specific force.

Numerics only: arrays in, a :class:`DragFit` out (no I/O, no pandas).

Model, per body axis ``a`` and log ``k`` (DESIGN.md section 1 conventions):

    acc_a = -d_a (R^T (v - w_k))_a + b_{k,a} [ - c_a |u| u_a ]           for a = x, y
    acc_z + s f = -d_3 (R^T (v - w_k))_z + b_{k,z}                        (needs thrust f)

``acc`` is the accelerometer's specific force (body FRD), ``v`` the world velocity, ``R`` the
attitude, ``w_k`` a constant wind per log (optional), ``b`` a per-axis bias per log (optional,
it absorbs accelerometer bias and misalignment), ``u = R^T (v - w)``, ``c_a`` the optional
quadratic (bluff-body) term on the airspeed norm ``|u|`` (:func:`quadratic_term`, the one
definition the drag-model family of :mod:`quadlog.identify.models` uses too; EKF2's runtime
form), ``s = 1/m`` for thrust in newtons (known) or an
estimated scale for normalised thrust. Without wind the model is linear and solved in closed
form; with wind it is bilinear and solved by variable projection (Gauss-Newton over the wind,
closed-form least squares for everything else at each step), started from the no-wind
solution.

Uncertainty: a heteroskedasticity-and-autocorrelation-consistent (Newey-West, Bartlett
kernel) sandwich covariance of all parameters, with the bandwidth chosen by Andrews' AR(1)
plug-in rule from the scores ``x_t e_t``, and lag pairs only within one log; residuals of a
flight log are strongly autocorrelated, and the i.i.d. formula would give intervals several
times too narrow.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "DragData",
    "DragFit",
    "andrews_bandwidth",
    "drag_jacobian",
    "fit_drag",
    "fit_drag_convex",
    "hac_covariance",
    "hac_from_scores",
    "quadratic_term",
    "quadratic_term_wind_gradient",
    "sample_scores",
    "scaled_pinv",
]

Z95 = 1.959963984540054


@dataclasses.dataclass(frozen=True)
class DragData:
    """Samples of one log: ``acc`` (N,3) body specific force, ``v`` (N,3) world velocity,
    ``r`` (N,3,3) attitude, optional ``thrust`` (N,) with ``thrust_scale`` (1/m, or None to
    estimate it), and ``t`` (N,) seconds (for the time split and diagnostics). ``weight``
    (N,), where given, weighs each sample's squared residual
    (:func:`quadlog.identify.autopilot.fit_autopilot_model`: the number of the firmware's drag
    samples a sample is the mean of)."""

    t: NDArray[np.float64]
    acc: NDArray[np.float64]
    v: NDArray[np.float64]
    r: NDArray[np.float64]
    thrust: NDArray[np.float64] | None = None
    thrust_scale: float | None = None
    name: str = ""
    weight: NDArray[np.float64] | None = None  # per sample (autopilot fits: firmware samples)

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclasses.dataclass
class DragFit:
    """Result of :func:`fit_drag`. Parameters are named in ``names``; ``cov`` is HAC."""

    names: list[str]
    params: NDArray[np.float64]
    cov: NDArray[np.float64]
    cov_iid: NDArray[np.float64]
    residuals: NDArray[np.float64]  # (N_total, n_axes)
    axes: tuple[int, ...]
    n_samples: int
    bandwidth: int
    rss: float
    r2: list[float]
    condition_number: float
    correlations: dict[str, float]
    wind: bool
    bias: bool
    quadratic: bool
    log_names: list[str]
    extra: dict[str, object] = dataclasses.field(default_factory=dict)

    def value(self, name: str) -> float:
        return float(self.params[self.names.index(name)])

    def std(self, name: str) -> float:
        i = self.names.index(name)
        return float(math.sqrt(max(self.cov[i, i], 0.0)))

    def ci95(self, name: str) -> tuple[float, float]:
        v = self.value(name)
        s = self.std(name)
        return (v - Z95 * s, v + Z95 * s)


def _segments(groups: NDArray[np.int64] | None, n: int) -> list[tuple[int, int]]:
    """``[start, end)`` of each run of equal ``groups`` (one run per log, in time order)."""
    if groups is None or n == 0:
        return [(0, n)]
    cuts = [0, *(np.flatnonzero(np.diff(groups)) + 1).tolist(), n]
    return [(int(a), int(b)) for a, b in itertools.pairwise(cuts)]


def andrews_bandwidth(sc: NDArray[np.float64], groups: NDArray[np.int64] | None = None) -> int:
    """Bartlett-kernel bandwidth by Andrews' (1991) AR(1) plug-in rule.

    ``sc`` are the per-sample scores ``x_t e_t`` (``(n, p)``), the series whose long-run
    variance the sandwich estimates (not the residuals: a regressor's own autocorrelation
    enters the scores). Each column gets an AR(1) coefficient from the lag-1 pairs within one
    log (``groups``), and the columns are weighted equally, as Andrews does.
    """
    n = int(sc.shape[0])
    segs = _segments(groups, n)
    num = 0.0
    den = 0.0
    for j in range(sc.shape[1]):
        x = sc[:, j] - sc[:, j].mean()
        if n < 3 or not np.any(x):
            continue
        pairs = [(a, b) for a, b in segs if b - a > 1]
        cross = sum(float(np.dot(x[a + 1 : b], x[a : b - 1])) for a, b in pairs)
        lagged = sum(float(np.dot(x[a : b - 1], x[a : b - 1])) for a, b in pairs)
        if not lagged > 0:
            continue
        rho = min(max(cross / lagged, -0.99), 0.99)
        # the innovations' mean square, sum (x_t - rho x_{t-1})^2 / count, from the sums above
        # (no temporary per sample: this runs on hour-long 1 kHz logs)
        lead = sum(float(np.dot(x[a + 1 : b], x[a + 1 : b])) for a, b in pairs)
        count = sum(b - a - 1 for a, b in pairs)
        s2 = max(lead - 2.0 * rho * cross + rho * rho * lagged, 0.0) / count
        num += 4 * rho**2 * s2**2 / ((1 - rho) ** 6 * (1 + rho) ** 2)
        den += s2**2 / (1 - rho) ** 4
    alpha = num / den if den > 0 else 0.0
    bw = int(math.ceil(1.1447 * (alpha * n) ** (1.0 / 3.0)))  # noqa: RUF046
    return max(1, min(bw, n // 4))


def hac_covariance(
    j: NDArray[np.float64],
    e: NDArray[np.float64],
    bandwidth: int,
    groups: NDArray[np.int64] | None = None,
    rows_per_sample: int = 1,
    jtj: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """Newey-West sandwich ``(J'J)^-1 S (J'J)^-1`` for residuals ``e`` in time order.

    ``j`` is ``(n * rows_per_sample, p)`` (one row per axis of each sample, interleaved); the
    scores of one sample are summed so that lags count samples. ``groups`` (one entry per
    sample) marks separate logs: lags never cross their boundaries.
    """
    sc = sample_scores(j, e, rows_per_sample)
    return hac_from_scores(sc, bandwidth, groups, j.T @ j if jtj is None else jtj)


def sample_scores(
    j: NDArray[np.float64], e: NDArray[np.float64], rows_per_sample: int = 1
) -> NDArray[np.float64]:
    """Per-sample scores ``x_t e_t`` (``(n, p)``): the rows of one sample summed."""
    sc = j * e[:, None]
    if rows_per_sample > 1:
        sc = sc.reshape(-1, rows_per_sample, sc.shape[1]).sum(axis=1)
    out: NDArray[np.float64] = sc
    return out


def hac_from_scores(
    sc: NDArray[np.float64],
    bandwidth: int,
    groups: NDArray[np.int64] | None,
    bread: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Newey-West sandwich from per-sample scores ``(n, p)`` and the bread ``J'J``.

    ``S = sum_t s_t s_t' + sum_{l=1}^{L} (1 - l/(L+1)) sum_t (s_t s_{t-l}' + s_{t-l} s_t')``
    where the inner sum runs only over pairs of samples of the same log (``groups``, one
    entry per sample, constant over each log's run of samples): a lag never crosses a
    boundary, however short a log is against the lag window.
    """
    jtj_inv = scaled_pinv(bread)
    s = sc.T @ sc
    segs = _segments(groups, int(sc.shape[0]))
    top = min(bandwidth, sc.shape[0] - 1)
    if top > FFT_LAGS:  # many lags: all of them at once, by FFT, per log
        g = np.zeros_like(s)
        for a, b in segs:
            g += _weighted_lag_sum(sc[a:b], bandwidth, min(top, b - a - 1))
        s += g + g.T
    else:
        for lag in range(1, top + 1):
            w = 1.0 - lag / (bandwidth + 1.0)
            g = np.zeros_like(s)
            for a, b in segs:
                if b - a > lag:
                    g += sc[a + lag : b].T @ sc[a : b - lag]
            s += w * (g + g.T)
    out: NDArray[np.float64] = jtj_inv @ s @ jtj_inv
    return out


def scaled_pinv(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """The pseudo-inverse of the symmetric ``a`` (a ``J'J``) computed on its unit-diagonal
    form, ``S pinv(S a S) S`` with ``S = diag(a)^-1/2``: a regressor in other units (a thrust
    of ``sum w^2`` ~ 1e7 beside offsets ~ 1) would otherwise put the small singular values of
    the plain matrix below ``pinv``'s cut-off, and the directions they carry (the wind's, when
    the thrust column is in the fit) would get a covariance of zero."""
    dg = np.diag(a).copy()
    sc = np.where(dg > 0, 1.0 / np.sqrt(np.where(dg > 0, dg, 1.0)), 0.0)
    out: NDArray[np.float64] = sc[:, None] * np.linalg.pinv(a * np.outer(sc, sc)) * sc[None, :]
    return out


FFT_LAGS = 64  # beyond this many lags the sandwich's lag sums are taken by FFT


def _weighted_lag_sum(x: NDArray[np.float64], bandwidth: int, top: int) -> NDArray[np.float64]:
    """``sum_{l=1}^{top} (1 - l / (bandwidth + 1)) sum_t x_{t+l} x_t'`` (``(p, p)``) for one
    log's scores ``x`` (``(m, p)``): every lag's cross-products from one cross-spectrum
    (zero-padded, so no lag wraps round), the same sums as the direct loop to rounding."""
    m, p = x.shape
    if top < 1 or m < 2:
        return np.zeros((p, p))
    nfft = 1 << (2 * m - 1).bit_length()  # a power of two, at least 2 m
    f = np.fft.rfft(x, n=nfft, axis=0)
    w = 1.0 - np.arange(1, top + 1) / (bandwidth + 1.0)
    out = np.zeros((p, p))
    for i in range(p):  # a column at a time: (nfft, p) in memory, not (nfft, p, p)
        r = np.fft.irfft(f[:, i : i + 1] * np.conj(f), n=nfft, axis=0)  # r[l, j]: x_i(t+l) x_j(t)
        out[i, :] = w @ r[1 : top + 1]
    return out


def _body_rel(d: DragData, w: NDArray[np.float64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = np.einsum("nji,nj->ni", d.r, d.v - w)
    return out


def quadratic_term(u: NDArray[np.float64], a: int) -> NDArray[np.float64]:
    """The bluff-body term's regressor on body axis ``a``: ``|u| u_a`` with ``|u|`` the norm of
    the whole body airspeed ``u`` (``(n, 3)``), so that the drag force ``-c |u| u`` is along
    the airspeed. The one definition of quadlog's quadratic drag (identify's ``--model
    quadratic`` and the calibrated family alike)."""
    out: NDArray[np.float64] = np.linalg.norm(u, axis=1) * u[:, a]
    return out


def quadratic_term_wind_gradient(
    u: NDArray[np.float64], vrel: NDArray[np.float64], r: NDArray[np.float64], a: int, nw: int
) -> NDArray[np.float64]:
    """``-d(|u| u_a)/dw`` on the first ``nw`` world components (``(n, nw)``), with ``u = R^T
    vrel`` and ``vrel = v - w``: ``|u| R[:, a] + u_a vrel / |u|`` (0 where ``|u| = 0``)."""
    un = np.linalg.norm(u, axis=1)
    inv = np.divide(1.0, un, out=np.zeros_like(un), where=un > 0)
    out: NDArray[np.float64] = un[:, None] * r[:, :nw, a] + (u[:, a] * inv)[:, None] * vrel[:, :nw]
    return out


def _body_airspeed(d: DragData, w: NDArray[np.float64]) -> NDArray[np.float64]:
    """``R^T (v - w)`` (``(n, 3)``)."""
    out: NDArray[np.float64] = np.einsum("nji,nj->ni", d.r, d.v - w)
    return out


def _axis_rel(d: DragData, w: NDArray[np.float64], a: int) -> NDArray[np.float64]:
    """``(R^T (v - w))_a``: one body component of the airspeed."""
    out: NDArray[np.float64] = np.einsum("nj,nj->n", d.r[:, :, a], d.v - w)
    return out


class _Problem:
    """Design matrices of the model for given winds; parameters per axis solved linearly."""

    def __init__(
        self, data: Sequence[DragData], axes: tuple[int, ...], bias: bool, quadratic: bool
    ) -> None:
        self.data = list(data)
        self.axes = axes
        self.bias = bias
        self.quadratic = quadratic
        self.nk = len(self.data)
        self.groups = np.concatenate([np.full(len(d), k) for k, d in enumerate(self.data)])
        self.estimate_scale = 2 in axes and any(d.thrust_scale is None for d in self.data)

    def axis_design(
        self, a: int, winds: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], list[str]]:
        rows_x = []
        rows_y = []
        names = [f"d{a + 1}"]
        if self.quadratic and a < 2:
            names.append(f"c{a + 1}")
        if self.bias:
            names += [f"bias_{'xyz'[a]}[{k}]" for k in range(self.nk)]
        if a == 2 and self.estimate_scale:
            names.append("thrust_scale")
        for k, d in enumerate(self.data):
            if self.quadratic and a < 2:
                uu = _body_airspeed(d, winds[k])
                cols = [-uu[:, a], -quadratic_term(uu, a)]
            else:
                cols = [-_axis_rel(d, winds[k], a)]
            if self.bias:
                for kk in range(self.nk):
                    cols.append(np.full(len(d), 1.0 if kk == k else 0.0))
            y = d.acc[:, a].copy()
            if a == 2:
                assert d.thrust is not None
                if self.estimate_scale:
                    cols.append(-d.thrust)
                else:
                    assert d.thrust_scale is not None
                    y = y + d.thrust_scale * d.thrust
            rows_x.append(np.stack(cols, axis=1))
            rows_y.append(y)
        return np.concatenate(rows_x), np.concatenate(rows_y), names

    def solve(
        self, winds: NDArray[np.float64]
    ) -> tuple[
        list[NDArray[np.float64]],
        NDArray[np.float64],
        list[tuple[NDArray[np.float64], NDArray[np.float64], list[str]]],
    ]:
        coefs = []
        res = []
        designs = []
        for a in self.axes:
            x, y, names = self.axis_design(a, winds)
            beta, *_ = np.linalg.lstsq(x, y, rcond=None)
            coefs.append(np.asarray(beta, dtype=np.float64))
            res.append(y - x @ beta)
            designs.append((x, y, names))
        return coefs, np.stack(res, axis=1), designs


def fit_drag(
    data: Sequence[DragData],
    axes: Sequence[int] = (0, 1),
    *,
    bias: bool = True,
    wind: bool = False,
    quadratic: bool = False,
) -> DragFit:
    """Fit ``d`` on ``axes`` (0, 1: x, y; 2: z, needs thrust), shared by all logs in ``data``."""
    ax = tuple(sorted({int(a) for a in axes}))
    if not ax or any(a not in (0, 1, 2) for a in ax):
        msg = f"axes must be a subset of 0, 1, 2, got {list(axes)}"
        raise ValueError(msg)
    if 2 in ax and any(d.thrust is None for d in data):
        msg = "the z axis needs thrust in every log"
        raise ValueError(msg)
    prob = _Problem(data, ax, bias, quadratic)
    nk = prob.nk
    # the vertical wind is only estimated with the z axis: without d3 it would enter through
    # tilt alone and be unconstrained; it is then held at zero (and said by the caller)
    nw = 3 if 2 in ax else 2
    winds = np.zeros((nk, 3))
    if wind:

        def full(wflat: NDArray[np.float64]) -> NDArray[np.float64]:
            w = np.zeros((nk, 3))
            w[:, :nw] = wflat.reshape(nk, nw)
            return w

        def resid(wflat: NDArray[np.float64]) -> NDArray[np.float64]:
            _, r, _ = prob.solve(full(wflat))
            return r.ravel()

        from scipy.optimize import least_squares  # scipy only when a fit runs

        sol = least_squares(resid, np.zeros(nk * nw), method="lm", xtol=1e-10, ftol=1e-12)
        winds = full(sol.x)
    coefs, res, designs = prob.solve(winds)

    # full Jacobian over all parameters (linear ones per axis + winds) for the covariance
    names: list[str] = []
    blocks: list[tuple[int, int]] = []
    for _, _, nm in designs:
        start = len(names)
        names += nm
        blocks.append((start, len(names)))
    if wind:
        names += [f"wind_{c}[{k}]" for k in range(nk) for c in "xyz"[:nw]]
    n = res.shape[0]
    p = len(names)
    params = np.concatenate([*coefs, winds[:, :nw].ravel()]) if wind else np.concatenate(coefs)
    e = res.ravel()
    if not wind:
        # block structure: per-sample scores and J'J straight from the axis designs
        sc = np.zeros((n, p))
        jtj = np.zeros((p, p))
        for i, ((x, _, _), (s0, s1)) in enumerate(zip(designs, blocks, strict=True)):
            sc[:, s0:s1] = x * res[:, i : i + 1]
            jtj[s0:s1, s0:s1] = x.T @ x
        bw = andrews_bandwidth(sc, prob.groups)
        cov = hac_from_scores(sc, bw, prob.groups, jtj)
    else:
        jac = _jacobian(prob, coefs, designs, blocks, winds, len(names), nw)
        jtj = jac.T @ jac
        sc = sample_scores(jac, e, len(ax))
        bw = andrews_bandwidth(sc, prob.groups)
        cov = hac_from_scores(sc, bw, prob.groups, jtj)
    dof = max(e.shape[0] - p, 1)
    cov_iid = scaled_pinv(jtj) * float(e @ e) / dof
    sd = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr_m = cov / np.outer(sd, sd)
    corrs: dict[str, float] = {}
    if wind and bias:
        for k in range(nk):
            for a in ax:
                bi = names.index(f"bias_{'xyz'[a]}[{k}]")
                for c in "xyz"[:nw]:
                    wi = names.index(f"wind_{c}[{k}]")
                    corrs[f"bias_{'xyz'[a]}[{k}]~wind_{c}[{k}]"] = float(corr_m[bi, wi])
    for a in ax:
        if bias:
            for k in range(nk):
                corrs[f"d{a + 1}~bias_{'xyz'[a]}[{k}]"] = float(
                    corr_m[names.index(f"d{a + 1}"), names.index(f"bias_{'xyz'[a]}[{k}]")]
                )
    r2 = []
    for i, (_x, y, _) in enumerate(designs):
        ss = float(np.sum((y - y.mean()) ** 2))
        r2.append(1.0 - float(np.sum(res[:, i] ** 2)) / ss if ss > 0 else float("nan"))
    scale = 1.0 / np.sqrt(np.maximum(np.diag(jtj), 1e-300))
    cn = float(np.sqrt(np.linalg.cond(jtj * np.outer(scale, scale))))
    return DragFit(
        names=names,
        params=params,
        cov=cov,
        cov_iid=cov_iid,
        residuals=res,
        axes=ax,
        n_samples=n,
        bandwidth=bw,
        rss=float(e @ e),
        r2=r2,
        condition_number=cn,
        correlations=corrs,
        wind=wind,
        bias=bias,
        quadratic=quadratic,
        log_names=[d.name for d in prob.data],
    )


def _jacobian(
    prob: _Problem,
    coefs: list[NDArray[np.float64]],
    designs: list[tuple[NDArray[np.float64], NDArray[np.float64], list[str]]],
    blocks: list[tuple[int, int]],
    winds: NDArray[np.float64],
    p: int,
    nw: int,
) -> NDArray[np.float64]:
    """The model's Jacobian (``(n * n_axes, p)``, the axes of a sample interleaved) over the
    linear parameters of every axis and then the winds (``nw`` components per log, last)."""
    ax = prob.axes
    n = sum(len(d) for d in prob.data)
    nk = prob.nk
    jac = np.zeros((n * len(ax), p))
    for i, (a, (x, _, _), (s0, s1)) in enumerate(zip(ax, designs, blocks, strict=True)):
        jac[i :: len(ax), s0:s1] = x
        d_a = coefs[i][0]
        w0 = p - nw * nk
        off = 0
        for k, d in enumerate(prob.data):
            # d model / d w_k = d_a (R^T)_{a,:} (+ the quadratic term's derivative)
            g = d_a * d.r[:, :nw, a]
            if prob.quadratic and a < 2:
                vrel = d.v - winds[k]
                uu = np.einsum("nji,nj->ni", d.r, vrel)
                g = g + coefs[i][1] * quadratic_term_wind_gradient(uu, vrel, d.r, a, nw)
            rows = np.arange(off, off + len(d)) * len(ax) + i
            jac[rows, w0 + nw * k : w0 + nw * (k + 1)] = g
            off += len(d)
    return jac


def drag_jacobian(
    data: Sequence[DragData],
    axes: Sequence[int],
    winds: NDArray[np.float64],
    *,
    bias: bool = True,
    wind: bool = False,
    quadratic: bool = False,
    d: Sequence[float] | None = None,
    c: Sequence[float] | None = None,
) -> tuple[list[str], NDArray[np.float64], NDArray[np.float64]]:
    """The parameters' names, their least-squares values and the Jacobian of :func:`fit_drag`'s
    model at the winds ``winds`` (``(n_logs, 3)``, m/s NED): the matrix whose ``J'J`` is the
    bread of :func:`fit_drag`'s covariance (rows: the fitted axes of each sample, interleaved;
    columns: ``names``, the winds last when ``wind``). The linear parameters are solved at
    ``winds`` (on noise-free samples of a known model, the model's own values): the expected
    Fisher information of a planned flight is ``J'J`` over the residual variance
    (:mod:`quadlog.plan`). ``d`` and ``c`` (per axis x, y, z), where given, replace the
    solved drag coefficients in the wind columns (the model's own values, for samples too few
    to solve them, such as one leg of a plan)."""
    ax = tuple(sorted({int(a) for a in axes}))
    prob = _Problem(data, ax, bias, quadratic)
    nw = 3 if 2 in ax else 2
    w = np.asarray(winds, dtype=np.float64).reshape(prob.nk, 3)
    coefs, _, designs = prob.solve(w)
    for i, a in enumerate(ax):
        if d is not None:
            coefs[i][0] = float(d[a])
        if c is not None and quadratic and a < 2:
            coefs[i][1] = float(c[a])
    names: list[str] = []
    blocks: list[tuple[int, int]] = []
    for _, _, nm in designs:
        start = len(names)
        names += nm
        blocks.append((start, len(names)))
    values = np.concatenate(coefs)
    if wind:
        names += [f"wind_{c}[{k}]" for k in range(prob.nk) for c in "xyz"[:nw]]
        values = np.concatenate([values, w[:, :nw].ravel()])
        jac = _jacobian(prob, coefs, designs, blocks, w, len(names), nw)
    else:
        jac = np.zeros((sum(len(d) for d in prob.data) * len(ax), len(names)))
        for i, ((x, _, _), (s0, s1)) in enumerate(zip(designs, blocks, strict=True)):
            jac[i :: len(ax), s0:s1] = x
    return names, values, jac


def fit_drag_convex(
    data: Sequence[DragData],
    axes: Sequence[int] = (0, 1),
    *,
    bias: bool = True,
    loss: str = "l2",
    huber_delta: float | None = None,
    nonneg: bool = False,
    winds: NDArray[np.float64] | None = None,
    max_samples: int = 100_000,
) -> DragFit:
    """The linear model with constraints and robust losses, solved with cvxpy.

    - ``nonneg``: ``d >= 0`` on every fitted axis.
    - ``loss="l2"``: squared error. The problem is reduced to its Gram matrix first, so its
      size does not depend on the number of samples (exact for any log length).
    - ``loss="huber"``: Huber loss with threshold ``huber_delta`` (m/s^2; default 1.345 times
      the robust (MAD) scale of the least-squares residuals). Huber has no such reduction: the
      solve uses at most ``max_samples`` samples, evenly spaced in time (said in the result's
      ``names``-independent field ``subsampled``), residuals and intervals use every sample.
    - ``winds`` (``(n_logs, 3)``, m/s) are held fixed (e.g. from :func:`fit_drag` with
      ``wind=True``).

    Intervals: HAC sandwich with the loss's score (``psi`` of the residual) and bread
    ``X' W X`` (``W`` = 1 inside the Huber threshold, else 0). With an active constraint the
    interval of that coefficient is not meaningful and is reported as its point.
    """
    import importlib
    from typing import Any

    cp: Any = importlib.import_module("cvxpy")

    ax = tuple(sorted({int(a) for a in axes}))
    if loss not in ("l2", "huber"):
        msg = f"loss must be l2 or huber, got {loss!r}"
        raise ValueError(msg)
    prob = _Problem(data, ax, bias, quadratic=False)
    nk = prob.nk
    w = np.zeros((nk, 3)) if winds is None else np.asarray(winds, dtype=np.float64)
    coefs0, res0, designs = prob.solve(w)
    coefs: list[NDArray[np.float64]] = []
    psi_cols = []
    weight_cols = []
    active: list[bool] = []
    deltas: list[float] = []
    for i, (x, y, _) in enumerate(designs):
        beta = cp.Variable(x.shape[1])
        cons = [beta[0] >= 0] if nonneg else []
        if loss == "l2":
            g = x.T @ x
            c = x.T @ y
            lch = np.linalg.cholesky(g + 1e-12 * np.trace(g) * np.eye(g.shape[0]))
            obj = cp.sum_squares(lch.T @ beta) - 2 * c @ beta
            delta = math.inf
        else:
            r0 = res0[:, i]
            mad = float(np.median(np.abs(r0 - np.median(r0)))) * 1.4826
            delta = huber_delta if huber_delta is not None else 1.345 * max(mad, 1e-12)
            step = max(1, x.shape[0] // max_samples)
            obj = cp.sum(cp.huber(y[::step] - x[::step] @ beta, delta))
        cp.Problem(cp.Minimize(obj), cons).solve(solver=cp.CLARABEL)
        b = np.asarray(beta.value, dtype=np.float64)
        if nonneg and b[0] <= 1e-8 * max(1.0, abs(float(coefs0[i][0]))):
            b[0] = 0.0  # at the bound (solvers stop a hair inside it)
        coefs.append(b)
        e = y - x @ b
        inside = np.abs(e) <= delta
        psi_cols.append(np.clip(e, -delta, delta))
        weight_cols.append(inside.astype(np.float64))
        active.append(bool(nonneg and b[0] == 0.0 and coefs0[i][0] < 0))
        deltas.append(delta)
    res = np.stack([d_[1] - d_[0] @ b for d_, b in zip(designs, coefs, strict=True)], axis=1)
    names: list[str] = []
    blocks = []
    for _, _, nm in designs:
        s0 = len(names)
        names += nm
        blocks.append((s0, len(names)))
    n = res.shape[0]
    jac = np.zeros((n * len(ax), len(names)))
    wts = np.zeros(n * len(ax))
    psi = np.zeros(n * len(ax))
    for i, ((x, _, _), (s0, s1)) in enumerate(zip(designs, blocks, strict=True)):
        jac[i :: len(ax), s0:s1] = x
        wts[i :: len(ax)] = weight_cols[i]
        psi[i :: len(ax)] = psi_cols[i]
    bread = (jac * wts[:, None]).T @ jac
    sc = sample_scores(jac, psi, len(ax))
    bw = andrews_bandwidth(sc, prob.groups)
    cov = hac_from_scores(sc, bw, prob.groups, bread)
    for i, (s0, _) in enumerate(blocks):
        if active[i]:
            cov[s0, :] = 0.0
            cov[:, s0] = 0.0
    dof = max(psi.shape[0] - len(names), 1)
    cov_iid = scaled_pinv(bread) * float(psi @ psi) / dof
    r2 = []
    for i, (_x, y, _) in enumerate(designs):
        ss = float(np.sum((y - y.mean()) ** 2))
        r2.append(1.0 - float(np.sum(res[:, i] ** 2)) / ss if ss > 0 else float("nan"))
    jtj = jac.T @ jac
    scale = 1.0 / np.sqrt(np.maximum(np.diag(jtj), 1e-300))
    fit = DragFit(
        names=names,
        params=np.concatenate(coefs),
        cov=cov,
        cov_iid=cov_iid,
        residuals=res,
        axes=ax,
        n_samples=n,
        bandwidth=bw,
        rss=float(np.sum(res**2)),
        r2=r2,
        condition_number=float(np.sqrt(np.linalg.cond(jtj * np.outer(scale, scale)))),
        correlations={},
        wind=False,
        bias=bias,
        quadratic=False,
        log_names=[d.name for d in prob.data],
    )
    fit.extra = {
        "loss": loss,
        "huber_delta": deltas if loss == "huber" else None,
        "nonneg": nonneg,
        "active_constraints": [f"d{a + 1}" for a, on in zip(ax, active, strict=True) if on],
        "solve_samples": min(n, max_samples) if loss == "huber" else n,
        "winds_fixed": None if winds is None else w.tolist(),
    }
    return fit
