"""Wind that changes with height: the wind per height band of one log, beside its constant wind,
and whether the bands differ (a log that climbs through a gradient), with a fitted power-law
profile.

Numerics only. With the drag ``D``, the accelerometer offset and the thrust map of a fit held,
the linear model ``acc_a = -d_a (R^T (v - w))_a + b_a`` is linear in the wind: per band
``y_a = acc_a - b_a (+ k_T T on z) + d_a (R^T v)_a = d_a sum_j R[j, a] w_j``, solved by least
squares with the HAC sandwich of the rest of the toolkit (lags never cross a break in a band's
samples: a band is visited again on each climb), plus the held parameters' uncertainty by the
delta method (:func:`band_fit`: ``S Sigma S'``, ``S = dw/dtheta``, ``Sigma`` the fit's
covariance of D, offsets and thrust map). That part is one error common to every band of a log:
it widens each band's interval (a band cannot be known better than the D it is computed with)
but largely cancels in the bands' differences, so the test of equal winds and the power law use
the bands' full covariance, cross-band terms included. Each band is then gated as the constant
wind is (:func:`quadlog.identify.plausible.wind_undetermined`); a band not determined
horizontally leaves no verdict and no law. Heights are above the ground level
``max(0, p_z's 95th percentile)`` (NED): the log's origin (the EKF's origin where the vehicle
armed, the simulator's ground) unless the vehicle flew below it, then the lowest heights flown
(as the ArduPilot profile's airborne rule takes them). Bands hold equal numbers of the fit's
samples.

The profile: ``|w|(h) = s_ref (h / h_ref)^alpha`` fitted to the band speeds, each band the mean
of the law over its samples' heights (weighted by each band's speed variance): ``alpha`` 0.5 is
ArduPilot SITL's square law below ``SIM_WIND_T_ALT`` (``SITL_State``: ``wind_speed *=
sqrt(altitude / wind_type_alt)``), about 1/7 the neutral atmospheric surface layer's power law.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from quadlog.identify.fit import Z95, DragData, DragFit, andrews_bandwidth, hac_from_scores
from quadlog.identify.plausible import Plausibility, wind_undetermined

__all__ = [
    "MIN_BAND_SAMPLES",
    "MIN_HEIGHT_SPAN_M",
    "BandFit",
    "BandSolver",
    "HeightBand",
    "WindProfile",
    "band_fit",
    "height_bands",
    "profile_of",
    "wind_by_height",
]

MIN_HEIGHT_SPAN_M = 5.0
"""m: a log whose fitted samples span less height (5th to 95th percentile) has no bands."""
MIN_BAND_SAMPLES = 150
"""Samples per band at least (the bands are then fewer)."""
MAX_BANDS = 4
GRADIENT_P = 0.01  # the bands' winds differ when equal winds would be this unlikely or less


def _m(h: float) -> str:
    """A height in whole metres, never "-0" (a band starting a few mm below the ground)."""
    return f"{round(h) + 0:d}" if abs(h) >= 0.5 else "0"


@dataclasses.dataclass(frozen=True)
class HeightBand:
    """One band: the heights it holds for (``lo``..``hi``, median ``h``; m above ground level),
    its samples, and its wind (NED, m/s) with 95 % intervals that carry the held parameters'
    uncertainty; a component the band does not determine (the gates of the constant wind,
    :func:`quadlog.identify.plausible.wind_undetermined`) is None with its reason in
    ``not_determined`` and its figure under ``raw``."""

    lo: float
    hi: float
    h: float
    n: int
    wind: list[float | None]
    ci95: list[list[float] | None]
    speed: float | None
    speed_ci95: list[float] | None
    not_determined: list[str | None]
    raw: dict[str, object]

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class WindProfile:
    """The bands of one log, the test of equal winds, and the fitted power law (``p_value``
    None and no law where a band's horizontal wind is not determined)."""

    bands: list[HeightBand]
    changes_with_height: bool
    p_value: float | None
    verdict: str
    alpha: float | None
    alpha_ci95: list[float] | None
    speed_ref: float | None
    h_ref: float | None
    profile_why: str | None
    ground_z: float
    constant_wind: list[float | None] | None

    def to_dict(self) -> dict[str, object]:
        return {
            "bands": [b.to_dict() for b in self.bands],
            "changes_with_height": self.changes_with_height,
            "p_value": self.p_value,
            "verdict": self.verdict,
            "profile": {
                "law": "|w|(h) = speed_ref (h / h_ref)^alpha",
                "alpha": self.alpha,
                "alpha_ci95": self.alpha_ci95,
                "speed_ref": self.speed_ref,
                "h_ref": self.h_ref,
                "not_determined": self.profile_why,
            },
            "heights": "m above the ground level: NED z = ground_z, max(0, p_z's 95th percentile)",
            "ground_z": self.ground_z,
            "constant_wind": self.constant_wind,
        }


def _solve_band(
    d: DragData,
    idx: NDArray[np.intp],
    fit: DragFit,
    k: int,
    nw: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The wind ``w`` (nw,) of the samples ``idx`` of log ``k`` with ``fit``'s D, offsets and
    thrust map held; the HAC covariance of the band's own data ``cov``; ``xtx`` (the band's
    ``X'X``); and ``sens`` (nw, p): ``dw / dtheta`` over every parameter of ``fit`` (zero on
    the ones the band does not hold, the winds among them).

    ``w`` solves ``X(theta)' (y(theta) - X(theta) w) = 0`` with ``X_a = d_a R[:, :, a]`` and
    ``y_a = acc_a - b_a (+ k_T T on z) + d_a (R^T v)_a``, so (the Gauss-Newton form, the
    residual term ``(dX/dtheta)' e`` dropped as the fit's own covariance drops it)
    ``dw/dtheta = (X'X)^-1 X' de/dtheta`` with ``de_a/dd_a = (R^T (v - w))_a``,
    ``de_a/db_a = -1`` and ``de_z/dk_T = T``."""
    ax = fit.axes
    r = d.r[idx]
    v = d.v[idx]
    rows_x = []
    rows_y = []
    for a in ax:
        da = fit.value(f"d{a + 1}")
        y = d.acc[idx, a].copy()
        if f"bias_{'xyz'[a]}[{k}]" in fit.names:
            y -= fit.value(f"bias_{'xyz'[a]}[{k}]")
        if a == 2:
            assert d.thrust is not None
            ts = fit.value("thrust_scale") if "thrust_scale" in fit.names else d.thrust_scale
            y += float(ts or 0.0) * d.thrust[idx]
        y += da * np.einsum("nj,nj->n", r[:, :, a], v)
        rows_x.append(da * r[:, :nw, a])
        rows_y.append(y)
    x = np.stack(rows_x, axis=1)  # (n, na, nw)
    yy = np.stack(rows_y, axis=1)  # (n, na)
    xtx = np.einsum("nai,naj->ij", x, x)
    xty = np.einsum("nai,na->i", x, yy)
    w = np.linalg.solve(xtx, xty)
    e = yy - np.einsum("naj,j->na", x, w)
    sc = np.einsum("nai,na->ni", x, e)
    breaks = np.r_[0, np.cumsum(np.diff(idx) > 1)].astype(np.int64)  # runs of the band
    bw = andrews_bandwidth(sc, breaks)
    cov = hac_from_scores(sc, bw, breaks, xtx)
    # d e / d theta per held parameter, projected: X' de/dtheta (nw,) per column
    xtj = np.zeros((nw, len(fit.names)))
    w3 = np.zeros(3)
    w3[:nw] = w
    for i, a in enumerate(ax):
        u_a = np.einsum("nj,nj->n", r[:, :, a], v - w3)  # (R^T (v - w))_a
        xtj[:, fit.names.index(f"d{a + 1}")] = x[:, i, :].T @ u_a
        if (name := f"bias_{'xyz'[a]}[{k}]") in fit.names:
            xtj[:, fit.names.index(name)] = -x[:, i, :].sum(axis=0)
        if a == 2 and "thrust_scale" in fit.names:
            assert d.thrust is not None
            xtj[:, fit.names.index("thrust_scale")] = x[:, i, :].T @ d.thrust[idx]
    sens = np.linalg.solve(xtx, xtj)
    return w, cov, xtx, sens


def _held_factor(
    fit: DragFit, sens: NDArray[np.float64], cov: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``sens @ L`` with ``L L' = `` ``cov`` (the fit's) over every parameter but the winds
    (the held D, offsets and thrust map; a symmetric square root): a band's share of the held
    parameters' error, the same draw for every band of the log."""
    keep = np.array([not n.startswith("wind_") for n in fit.names])
    c = np.where(np.outer(keep, keep), cov, 0.0)
    val, vec = np.linalg.eigh(0.5 * (c + c.T))
    root = vec * np.sqrt(np.clip(val, 0.0, None))
    out: NDArray[np.float64] = sens @ root
    return out


def height_bands(h: NDArray[np.float64]) -> tuple[NDArray[np.int64], int] | str:
    """Equal-count band labels of the samples' heights ``h`` and their number, or why there
    are none (too little height, too few samples)."""
    lo, hi = np.percentile(h, [5.0, 95.0])
    if hi - lo < MIN_HEIGHT_SPAN_M:
        return (
            f"the log spans only {hi - lo:.1f} m of height (5th to 95th percentile; "
            f"need {MIN_HEIGHT_SPAN_M:g} m): no wind per height band"
        )
    nb = min(MAX_BANDS, h.shape[0] // MIN_BAND_SAMPLES)
    if nb < 2:
        return f"{h.shape[0]} samples: too few for two bands of {MIN_BAND_SAMPLES}"
    edges = np.quantile(h, np.linspace(0.0, 1.0, nb + 1))
    label = np.clip(np.searchsorted(edges, h, side="right") - 1, 0, nb - 1).astype(np.int64)
    return label, nb


@dataclasses.dataclass(frozen=True)
class BandFit:
    """A band's wind (3,) m/s NED and its covariance (3, 3) with every uncertainty counted,
    the number of components fitted (2: z not estimated), the data's own part of the
    covariance ``cov_data``, and ``shared`` (3, m) or None: the factor of the part of the error
    every band of the log shares (the held parameters'), so that the covariance of bands ``b``
    and ``c`` is ``shared_b shared_c'`` (None: the bands' errors taken as independent);
    ``quantile`` per component the interval's 97.5 % quantile (Student's t of a calibrated
    model's few flights; None: the normal's)."""

    wind: NDArray[np.float64]
    cov: NDArray[np.float64]
    components: int
    cov_data: NDArray[np.float64]
    shared: NDArray[np.float64] | None = None
    quantile: NDArray[np.float64] | None = None  # (3,) the 97.5 % quantile (None: normal)


BandSolver = Callable[[NDArray[np.intp]], BandFit]
"""The wind of the samples ``idx`` with the model held."""


def _band(
    h: NDArray[np.float64],
    idx: NDArray[np.intp],
    bf: BandFit,
    bounds: Plausibility,
    held: Sequence[str | None],
) -> HeightBand:
    """One band, gated as the constant wind is (``held``: per component a reason the
    constant wind's verdict already gives, e.g. the vertical wind's)."""
    w, cov, nw = bf.wind, bf.cov, bf.components
    s = np.sqrt(np.maximum(np.diag(cov), 0.0))
    speed = float(np.hypot(w[0], w[1]))
    g = np.array([w[0], w[1]]) / speed if speed > 0 else np.zeros(2)
    s_sd = float(math.sqrt(max(float(g @ cov[:2, :2] @ g), 0.0)))
    wind: list[float | None] = [float(w[0]), float(w[1]), float(w[2]) if nw == 3 else None]
    q = np.full(3, Z95) if bf.quantile is None else bf.quantile
    ci: list[list[float] | None] = [
        [float(w[j] - q[j] * s[j]), float(w[j] + q[j] * s[j])] if j < nw else None
        for j in range(3)
    ]
    why = wind_undetermined(wind, ci, [None, None, None], bounds)
    why = [hj or wj for hj, wj in zip(held, why, strict=True)]
    qs = float(max(q[0], q[1]))
    sp_ci = [speed - qs * s_sd, speed + qs * s_sd]
    ok = why[0] is None and why[1] is None
    sd_data = np.sqrt(np.maximum(np.diag(bf.cov_data), 0.0))
    return HeightBand(
        float(h[idx].min()),
        float(h[idx].max()),
        float(np.median(h[idx])),
        int(idx.size),
        [None if why[j] else wind[j] for j in range(3)],
        [None if why[j] else ci[j] for j in range(3)],
        speed if ok else None,
        sp_ci if ok else None,
        why,
        {
            "wind": wind,
            "ci95": ci,
            "speed": speed,
            "speed_ci95": sp_ci,
            "std_data_only": [float(sd_data[j]) if j < nw else None for j in range(3)],
        },
    )


def profile_of(
    h: NDArray[np.float64],
    solve: BandSolver,
    ground_z: float,
    constant_wind: list[float | None] | None,
    bounds: Plausibility,
    held: Sequence[str | None] = (None, None, None),
) -> WindProfile | str:
    """The bands of one log: ``solve`` each band's samples (heights ``h``, m above ground
    level), gate each band's wind as the constant wind is (``bounds``; ``held`` the constant
    wind's reasons carried to every band), test their horizontal winds for equality and fit
    the power law, both with the bands' full covariance (:func:`_equal_winds`)."""
    lab = height_bands(h)
    if isinstance(lab, str):
        return lab
    label, nb = lab
    bands: list[HeightBand] = []
    fits: list[BandFit] = []
    band_h: list[NDArray[np.float64]] = []
    for b in range(nb):
        idx = np.flatnonzero(label == b)
        bf = solve(idx)
        bands.append(_band(h, idx, bf, bounds, held))
        fits.append(bf)
        band_h.append(h[idx])
    lo_b, hi_b = bands[0], bands[-1]
    bad = [i for i, b in enumerate(bands) if b.speed is None]
    if bad:
        why = next(x for x in bands[bad[0]].not_determined if x is not None)
        verdict = (
            f"the wind of {len(bad)} of the {nb} height bands is not determined ({why}): "
            "no test of a change with height"
        )
        return WindProfile(
            bands, False, None, verdict, None, None, None, None,
            "a band's wind is not determined: no power law", float(ground_z), constant_wind,
        )  # fmt: skip
    ws = np.concatenate([f.wind[:2] for f in fits])
    v = _stacked_cov(fits)
    p, stat = _equal_winds(ws, v)
    changes = p < GRADIENT_P
    assert lo_b.speed is not None and hi_b.speed is not None
    verdict = (
        f"the wind changes with height: {lo_b.speed:.2f} m/s at {lo_b.h:.0f} m to "
        f"{hi_b.speed:.2f} m/s at {hi_b.h:.0f} m (equal winds in the {nb} bands: chi^2 "
        f"{stat:.1f}, p = {p:.2g} < {GRADIENT_P:g}); the constant wind is an average over the "
        "heights flown"
        if changes
        else f"no change of the wind with height shown over {_m(lo_b.lo)}..{_m(hi_b.hi)} m "
        f"(equal winds in the {nb} bands: p = {p:.2g}; a change is claimed below "
        f"p = {GRADIENT_P:g})"
    )
    alpha, alpha_ci, s_ref, h_ref, law_why = _power_law(fits, v, band_h)
    return WindProfile(
        bands,
        changes,
        p,
        verdict,
        alpha,
        alpha_ci,
        s_ref,
        h_ref,
        law_why,
        float(ground_z),
        constant_wind,
    )


def band_fit(
    d: DragData, idx: NDArray[np.intp], fit: DragFit, k: int, *, iid: bool = False
) -> BandFit:
    """The wind of the samples ``idx`` of log ``k`` (of ``fit``'s data ``d``) with ``fit``'s
    D, accelerometer offsets and thrust map held, the held parameters' uncertainty carried
    in by the delta method: ``cov = cov_data + S Sigma S'`` with ``S = dw/dtheta``
    (:func:`_solve_band`) and ``Sigma`` the fit's (HAC) covariance of those parameters.

    With one band of every sample and the iid covariances this is an identity: the band's
    wind is the fit's constant wind and ``sigma^2 (X'X)^-1 + S Sigma_iid S'`` the fit's own
    covariance of it (the partitioned inverse of ``J'J``: ``(H^-1)_ww = H_ww^-1 +
    H_ww^-1 H_wt (H^-1)_tt H_tw H_ww^-1`` and ``S = -H_ww^-1 H_wt``). A band of part of the
    samples adds the covariance of its own noise with the held parameters' error, which is
    left out (zero for the whole flight by Frisch-Waugh; the held parameters are fitted on
    every band's samples, so a band's share of them is a fraction).

    The held part is common to every band of the log (one draw of D and offsets):
    ``shared = S L`` (``L L' = Sigma``), the bands' cross-covariance ``shared_b shared_c'``.
    ``iid``: the fit's iid covariance and ``sigma^2 (X'X)^-1`` (``sigma^2`` the fit's residual
    variance) in place of the HAC ones."""
    nw = 3 if 2 in fit.axes else 2
    w, cov, xtx, sens = _solve_band(d, idx, fit, k, nw)
    if iid:
        dof = max(fit.residuals.size - len(fit.names), 1)
        cov = np.linalg.inv(xtx) * float(np.sum(fit.residuals**2)) / dof
    sh = _held_factor(fit, sens, fit.cov_iid if iid else fit.cov)
    w3 = np.zeros(3)
    c3 = np.zeros((3, 3))
    cd3 = np.zeros((3, 3))
    s3 = np.zeros((3, sh.shape[1]))
    w3[:nw] = w
    cd3[:nw, :nw] = cov
    s3[:nw] = sh
    c3[:nw, :nw] = cov + sh @ sh.T
    return BandFit(w3, c3, nw, cd3, s3)


def wind_by_height(
    data: Sequence[DragData],
    heights: Sequence[NDArray[np.float64]],
    fit: DragFit,
    ground_z: Sequence[float],
    bounds: Plausibility,
    held: Sequence[Sequence[str | None]] | None = None,
) -> list[WindProfile | str]:
    """Per log of ``data`` (the samples ``fit`` used, with their ``heights`` above ground
    level, m), the wind per height band with ``fit``'s D, offsets and thrust map held
    (:func:`band_fit`), gated by ``bounds`` and per log by ``held`` (the constant wind's
    reasons per component), or the reason there are no bands (the quadratic model, too
    little height, too few samples)."""
    out: list[WindProfile | str] = []
    for k, (d, h) in enumerate(zip(data, heights, strict=True)):
        if fit.quadratic:
            out.append("bands are fitted with the linear model only")
            continue
        if any(f"d{a + 1}" not in fit.names for a in fit.axes):
            out.append("the fit has no D on every axis")
            continue
        const = None
        if fit.wind and f"wind_x[{k}]" in fit.names:
            const = [fit.value(f"wind_{c}[{k}]") if f"wind_{c}[{k}]" in fit.names else None
                     for c in "xyz"]  # fmt: skip

        def solve(idx: NDArray[np.intp], d: DragData = d, k: int = k) -> BandFit:
            return band_fit(d, idx, fit, k)

        hk = held[k] if held is not None else (None, None, None)
        out.append(profile_of(h, solve, ground_z[k], const, bounds, hk))
    return out


def _stacked_cov(fits: Sequence[BandFit]) -> NDArray[np.float64]:
    """(2B, 2B) covariance of the bands' stacked horizontal winds: each band's own on the
    diagonal, ``shared_b shared_c'`` between bands (zero where a solver gives no shared part)."""
    nb = len(fits)
    v = np.zeros((2 * nb, 2 * nb))
    for b, fb in enumerate(fits):
        for c, fc in enumerate(fits):
            if b == c:
                v[2 * b : 2 * b + 2, 2 * c : 2 * c + 2] = fb.cov[:2, :2]
            elif fb.shared is not None and fc.shared is not None:
                v[2 * b : 2 * b + 2, 2 * c : 2 * c + 2] = fb.shared[:2] @ fc.shared[:2].T
    return v


def _equal_winds(ws: NDArray[np.float64], v: NDArray[np.float64]) -> tuple[float, float]:
    """p-value and chi^2 of "every band has the same horizontal wind": the Wald test of the
    differences ``w_b - w_0`` (b = 1..B-1) with their covariance ``C V C'`` from the stacked
    covariance ``V`` (:func:`_stacked_cov`). The held parameters' error is common to the
    bands: in a difference it enters as ``(S_b - S_0) Sigma (S_b - S_0)'``, which is small
    where the bands' sensitivities to D and the offsets are alike (a D error that moves every
    band's wind alike cancels) -- so the shared part widens each band's interval but barely
    the test, unlike counting it in every band independently."""
    from scipy.stats import chi2

    nb = ws.shape[0] // 2
    c = np.zeros((2 * (nb - 1), 2 * nb))
    for b in range(1, nb):
        c[2 * (b - 1) : 2 * b, 2 * b : 2 * b + 2] = np.eye(2)
        c[2 * (b - 1) : 2 * b, 0:2] = -np.eye(2)
    diff = c @ ws
    stat = float(diff @ np.linalg.pinv(c @ v @ c.T) @ diff)
    dof = 2 * (nb - 1)
    return float(chi2.sf(stat, dof)), stat


def _power_law(
    fits: Sequence[BandFit], v: NDArray[np.float64], band_h: Sequence[NDArray[np.float64]]
) -> tuple[float | None, list[float] | None, float | None, float | None, str | None]:
    """``speed_ref`` and ``alpha`` of ``|w|(h) = speed_ref (h / h_ref)^alpha`` fitted to the band
    speeds, each band predicted as the mean of the law over its own samples' heights (not at
    its median: a band 3 to 7 m high averages sqrt(h) below sqrt(median)), by generalised
    least squares with the speeds' full covariance ``G V G'`` (``G`` each band's unit
    horizontal direction, ``V`` the stacked covariance: the held parameters' error is shared by
    the bands); ``h_ref`` the median height of all the samples."""
    from scipy.optimize import least_squares

    nb = len(fits)
    sp = np.array([float(np.hypot(f.wind[0], f.wind[1])) for f in fits])
    g = np.zeros((nb, 2 * nb))
    for b, f in enumerate(fits):
        if sp[b] > 0:
            g[b, 2 * b : 2 * b + 2] = f.wind[:2] / sp[b]
    cov_s = g @ v @ g.T
    sd = np.sqrt(np.clip(np.diag(cov_s), 0.0, None))
    if np.any(sp <= 2 * sd) or np.any(sd <= 0):
        return None, None, None, None, "a band's speed is not clearly above zero: no power law"
    try:
        chol = np.linalg.cholesky(cov_s)
    except np.linalg.LinAlgError:
        return None, None, None, None, "the bands' speeds are degenerate: no power law"
    # samples at the ground level or below it (take-off, landing) count as 0.1 m high
    band_h = [np.maximum(h, 0.1) for h in band_h]
    h_ref = float(np.median(np.concatenate(list(band_h))))
    logs_h = [np.log(h / h_ref) for h in band_h]

    def resid(p: NDArray[np.float64]) -> NDArray[np.float64]:
        pred = np.array([p[0] * float(np.mean(np.exp(p[1] * lh))) for lh in logs_h])
        out: NDArray[np.float64] = np.linalg.solve(chol, pred - sp)
        return out

    sol = least_squares(resid, np.array([float(np.median(sp)), 0.3]), method="lm")
    j = sol.jac
    cov = np.linalg.pinv(j.T @ j)
    se = math.sqrt(max(float(cov[1, 1]), 0.0))
    alpha = float(sol.x[1])
    return alpha, [alpha - Z95 * se, alpha + Z95 * se], float(sol.x[0]), h_ref, None
