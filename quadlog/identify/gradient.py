"""Wind that changes with height: the wind per height band of one log, beside its constant wind,
and whether the bands differ (a log that climbs through a gradient), with a fitted power-law
profile.

Numerics only. With the drag ``D``, the accelerometer offset and the thrust map of a fit held,
the linear model ``acc_a = -d_a (R^T (v - w))_a + b_a`` is linear in the wind: per band
``y_a = acc_a - b_a (+ k_T T on z) + d_a (R^T v)_a = d_a sum_j R[j, a] w_j``, solved by least
squares with the HAC sandwich of the rest of the toolkit (lags never cross a break in a band's
samples: a band is visited again on each climb). Heights are above the ground level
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

__all__ = [
    "MIN_BAND_SAMPLES",
    "MIN_HEIGHT_SPAN_M",
    "BandSolver",
    "HeightBand",
    "WindProfile",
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


@dataclasses.dataclass(frozen=True)
class HeightBand:
    """One band: the heights it holds for (``lo``..``hi``, median ``h``; m above ground level),
    its samples, and its wind (NED, m/s; z None when the z axis was not fitted) with 95 %
    intervals."""

    lo: float
    hi: float
    h: float
    n: int
    wind: list[float | None]
    ci95: list[list[float] | None]
    speed: float
    speed_ci95: list[float]

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class WindProfile:
    """The bands of one log, the test of equal winds, and the fitted power law."""

    bands: list[HeightBand]
    changes_with_height: bool
    p_value: float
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
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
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
    return w, cov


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


BandSolver = Callable[[NDArray[np.intp]], tuple[NDArray[np.float64], NDArray[np.float64], int]]
"""The wind (3,) and covariance (3, 3) of the samples ``idx`` with the model held, and how many
components were fitted (2: z not estimated)."""


def profile_of(
    h: NDArray[np.float64],
    solve: BandSolver,
    ground_z: float,
    constant_wind: list[float | None] | None,
) -> WindProfile | str:
    """The bands of one log: ``solve`` each band's samples (heights ``h``, m above ground
    level), test their horizontal winds for equality and fit the power law."""
    lab = height_bands(h)
    if isinstance(lab, str):
        return lab
    label, nb = lab
    bands: list[HeightBand] = []
    ws: list[NDArray[np.float64]] = []
    band_h: list[NDArray[np.float64]] = []
    covs: list[NDArray[np.float64]] = []
    for b in range(nb):
        idx = np.flatnonzero(label == b)
        w, cov, nw = solve(idx)
        s = np.sqrt(np.maximum(np.diag(cov), 0.0))
        speed = float(np.hypot(w[0], w[1]))
        g = np.array([w[0], w[1]]) / speed if speed > 0 else np.zeros(2)
        s_sd = float(math.sqrt(max(float(g @ cov[:2, :2] @ g), 0.0)))
        wind: list[float | None] = [float(w[0]), float(w[1]), float(w[2]) if nw == 3 else None]
        ci: list[list[float] | None] = [
            [float(w[j] - Z95 * s[j]), float(w[j] + Z95 * s[j])] if j < nw else None
            for j in range(3)
        ]
        bands.append(
            HeightBand(
                float(h[idx].min()),
                float(h[idx].max()),
                float(np.median(h[idx])),
                int(idx.size),
                wind,
                ci,
                speed,
                [speed - Z95 * s_sd, speed + Z95 * s_sd],
            )
        )
        ws.append(w[:2])
        covs.append(cov[:2, :2])
        band_h.append(h[idx])
    p, stat = _equal_winds(ws, covs)
    changes = p < GRADIENT_P
    lo_b, hi_b = bands[0], bands[-1]
    verdict = (
        f"the wind changes with height: {lo_b.speed:.2f} m/s at {lo_b.h:.0f} m to "
        f"{hi_b.speed:.2f} m/s at {hi_b.h:.0f} m (equal winds in the {nb} bands: chi^2 "
        f"{stat:.1f}, p = {p:.2g}); the constant wind is an average over the heights flown"
        if changes
        else f"no change of the wind with height shown over {lo_b.lo:.0f}..{hi_b.hi:.0f} m "
        f"(equal winds in the {nb} bands: p = {p:.2g})"
    )
    alpha, alpha_ci, s_ref, h_ref, why = _power_law(bands, band_h)
    return WindProfile(
        bands,
        changes,
        p,
        verdict,
        alpha,
        alpha_ci,
        s_ref,
        h_ref,
        why,
        float(ground_z),
        constant_wind,
    )


def wind_by_height(
    data: Sequence[DragData],
    heights: Sequence[NDArray[np.float64]],
    fit: DragFit,
    ground_z: Sequence[float],
) -> list[WindProfile | str]:
    """Per log of ``data`` (the samples ``fit`` used, with their ``heights`` above ground
    level, m), the wind per height band with ``fit``'s D, offsets and thrust map held, or the
    reason there are no bands (the quadratic model, too little height, too few samples)."""
    out: list[WindProfile | str] = []
    nw = 3 if 2 in fit.axes else 2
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

        def solve(
            idx: NDArray[np.intp], d: DragData = d, k: int = k
        ) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
            w, cov = _solve_band(d, idx, fit, k, nw)
            w3 = np.zeros(3)
            c3 = np.zeros((3, 3))
            w3[:nw] = w
            c3[:nw, :nw] = cov
            return w3, c3, nw

        out.append(profile_of(h, solve, ground_z[k], const))
    return out


def _equal_winds(
    ws: Sequence[NDArray[np.float64]], covs: Sequence[NDArray[np.float64]]
) -> tuple[float, float]:
    """p-value and chi^2 of "every band has the same horizontal wind" (bands independent)."""
    from scipy.stats import chi2

    inv = [np.linalg.pinv(c) for c in covs]
    mean = np.linalg.solve(sum(inv), sum(i @ w for i, w in zip(inv, ws, strict=True)))
    stat = float(sum((w - mean) @ i @ (w - mean) for i, w in zip(inv, ws, strict=True)))
    dof = 2 * (len(ws) - 1)
    return float(chi2.sf(stat, dof)), stat


def _power_law(
    bands: Sequence[HeightBand], band_h: Sequence[NDArray[np.float64]]
) -> tuple[float | None, list[float] | None, float | None, float | None, str | None]:
    """``speed_ref`` and ``alpha`` of ``|w|(h) = speed_ref (h / h_ref)^alpha`` fitted to the band
    speeds, each band predicted as the mean of the law over its own samples' heights (not at
    its median: a band 3 to 7 m high averages sqrt(h) below sqrt(median)), weighted by the
    bands' speed variances; ``h_ref`` the median height of all the samples. The interval is
    from those variances alone (the bands' winds are independent fits)."""
    from scipy.optimize import least_squares

    sp = np.array([b.speed for b in bands])
    sd = np.array([(b.speed_ci95[1] - b.speed_ci95[0]) / (2 * Z95) for b in bands])
    if np.any(sp <= 2 * sd) or np.any(sd <= 0):
        return None, None, None, None, "a band's speed is not clearly above zero: no power law"
    # samples at the ground level or below it (take-off, landing) count as 0.1 m high
    band_h = [np.maximum(h, 0.1) for h in band_h]
    h_ref = float(np.median(np.concatenate(list(band_h))))
    logs_h = [np.log(h / h_ref) for h in band_h]

    def resid(p: NDArray[np.float64]) -> NDArray[np.float64]:
        pred = np.array([p[0] * float(np.mean(np.exp(p[1] * lh))) for lh in logs_h])
        out: NDArray[np.float64] = (pred - sp) / sd
        return out

    sol = least_squares(resid, np.array([float(np.median(sp)), 0.3]), method="lm")
    j = sol.jac
    cov = np.linalg.pinv(j.T @ j)
    se = math.sqrt(max(float(cov[1, 1]), 0.0))
    alpha = float(sol.x[1])
    return alpha, [alpha - Z95 * se, alpha + Z95 * se], float(sol.x[0]), h_ref, None
