"""The drag models of the autopilots' wind estimators, fitted jointly, and the parameters a user
can paste.

Numerics only (arrays and FlightLogs in, results out; no I/O). Sources read, and restated here
in this toolkit's conventions (body FRD, NED world, ``u = R^T (v - w)`` with the horizontal wind
``w = (w_n, w_e, 0)``; the autopilots use the full vertical velocity and no vertical wind):

- PX4 EKF2, ``PX4/PX4-Autopilot`` ``src/modules/ekf2/EKF/aid_sources/drag/drag_fusion.cpp``
  (commit dd0e187eecd6849ef1a2db829be6e9aae949602c; the same equations at
  ``src/modules/ekf2/EKF/drag_fusion.cpp``, commit ce5991dca3178deb6998dfbb614b0b94b07a2688),
  parameters ``src/modules/ekf2/params_drag.yaml`` (commit
  15c4f0887da95b50c9b17e2a64dabe42dbd7a683)::

      rho   = max(rho_air, 0.1)                        (kg/m^3, EKF2's air density)
      m_eff = max(MCOEF sqrt(rho / 1.225), 0)          momentum term, used when MCOEF > 0.001
      k_a   = 1 / BCOEF_a                              bluff-body term, used when BCOEF_a > 1
      both bluff terms used:  k_x = k_y = |(k_x u_x, k_y u_y)| / |(u_x, u_y)|   (elliptic blend)
      acc_a = -0.5 k_a rho u_a |u| - m_eff u_a         a = x, y;  |u| the 3-D norm
      R_ACC = max(DRAG_NOISE, 0.5)                     DRAG_NOISE a VARIANCE, (m/s^2)^2

  The density correction read again at commit 1b9f1b78e5287da9b5537f0e8cebff181a99e911 of the
  same file: ``mcoef_corrrected = fmaxf(mcoef * sqrtf(rho / kAirDensitySeaLevelStandardAtmos),
  0)`` with ``rho = fmaxf(_air_density, 0.1)``, as above (``tune --air-density``).
  An axis with neither term is not fused. Units from the yaml: BCOEF kg/m^2 (range 0..200),
  MCOEF 1/s (0..1), DRAG_NOISE (m/s^2)^2 (0.5..10).

- PX4's older ECL EKF (v1.9 to v1.12, no ``EKF2_MCOEF``), ``PX4/PX4-ECL`` ``EKF/drag_fusion.cpp``
  (commit 005df7a88196cae6f95e29f83a486b5e832c8da8), parameters in ``PX4/PX4-Autopilot``
  ``src/modules/ekf2/ekf2_params.c`` (commit 014b89c74117e57138c8a77c573496e9e2337692)::

      rho   = max(rho_air, 0.1)
      fused only when BCOEF_X >= 1 and BCOEF_Y >= 1 (both, or neither axis)
      acc_a = -0.5 (1 / BCOEF_a) rho u_a |u_a|          a = x, y; bluff body only, per axis
      R_ACC = DRAG_NOISE                               a VARIANCE, (m/s^2)^2, not floored

  Units from ekf2_params.c: BCOEF kg/m^2 (1..100, default 25), DRAG_NOISE (m/s^2)^2 (0.5..10,
  default 2.5). A log whose parameters have no ``EKF2_MCOEF`` runs this model
  (:func:`px4_estimator`); ``tune`` fits it for such a log.

- ArduPilot EKF3, ``ArduPilot/ardupilot`` ``libraries/AP_NavEKF3/AP_NavEKF3_AirDataFusion.cpp``
  ``FuseDragForces`` (commit 031de060998969664a78390930c70f5c2b1b6b7e), parameter docs in
  ``libraries/AP_NavEKF3/AP_NavEKF3.cpp``::

      dr    = sqrt(EAS2TAS);  rho = max(1.225 dr, 0.1)
      acc_a = -(0.5 / BCOEF_a) rho u_a |u_a| - MCOEF dr u_a      per axis, no blend
      terms used when BCOEF_a > 1 and MCOEF > 0.001; an axis with neither is not fused
      R_ACC = max(DRAG_M_NSE, 0.5)^2                   DRAG_M_NSE a STANDARD DEVIATION, m/s/s

  Units from the docs: BCOEF kg/m/m, MCOEF 1/s, DRAG_M_NSE m/s/s (range 0.1..2.0). (Other
  versions of that file write ``density_ratio = 1/EAS2TAS^2``; at sea level, EAS2TAS = 1, both
  give ``dr = 1``, which is what the fit assumes unless told otherwise.)

Fit: one MCOEF shared by x and y (as the estimators use it), ``k_a = 1/BCOEF_a``, and per log a
bias per axis (the estimators subtract their accelerometer-bias state) and optionally a constant
horizontal wind, by nonlinear least squares (the blend and the wind make it nonlinear), with a
HAC sandwich covariance (the residuals of a flight are autocorrelated; per parameter the larger
of Newey-West and AR(1)-prewhitened Newey-West, see :func:`_prewhitened_hac`). When a term's
interval does not exclude zero, every structure with fewer terms is fitted exactly as the
estimator would run it (with one bluff term off, EKF2 does not blend) and the best one whose
terms are all significant is kept.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from quadlog.core.laws import DRAG_EKF2, DRAG_PER_AXIS, drag_model, drag_specific_force
from quadlog.identify.excitation import (
    Excitation,
    Flight,
    Predict,
    Target,
    analyse,
    reference,
    too_little,
)
from quadlog.identify.fit import Z95, DragData, andrews_bandwidth, hac_covariance, hac_from_scores
from quadlog.identify.gradient import height_bands
from quadlog.identify.run import MIN_SAMPLES, IdentifyError, data_of, heading_span
from quadlog.identify.select import select_samples
from quadlog.model.flightlog import FlightLog, implausible

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "AUTOPILOTS",
    "EKF3_RHO_FIX",
    "ESTIMATORS",
    "ESTIMATOR_LABELS",
    "PARAMETERS",
    "RHO_SL",
    "AutopilotFit",
    "DragInput",
    "ParamRow",
    "TuneResult",
    "ardupilot_predicted_specific_force",
    "drag_input",
    "ekf3_density_form",
    "estimator_density",
    "fit_autopilot_model",
    "log_air_density",
    "predicted_specific_force",
    "px4_estimator",
    "px4_firmware_specific_force",
    "px4_predicted_specific_force",
    "recommend",
    "specs_of",
    "tune",
]

RHO_SL = 1.225  # kg/m^3: both estimators' sea-level density
AUTOPILOTS = ("px4", "ardupilot")
ESTIMATORS = ("ekf2", "ecl", "ekf3")
ESTIMATOR_LABELS = {
    "ekf2": "PX4 EKF2 (v1.13+: momentum + elliptic-blend bluff body)",
    "ecl": "PX4 ECL EKF (no EKF2_MCOEF: per-axis bluff body only)",
    "ekf3": "ArduPilot EKF3 (per-axis momentum + bluff body)",
}
R2_MIN = 0.3  # below this on an axis the model is said not to fit that axis


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    name: str
    unit: str
    lo: float  # documented range
    hi: float
    kind: str  # "mcoef", "bcoef_x", "bcoef_y", "noise"


PARAMETERS: dict[str, tuple[ParamSpec, ...]] = {
    "px4": (
        ParamSpec("EKF2_MCOEF", "1/s", 0.0, 1.0, "mcoef"),
        ParamSpec("EKF2_BCOEF_X", "kg/m^2", 0.0, 200.0, "bcoef_x"),
        ParamSpec("EKF2_BCOEF_Y", "kg/m^2", 0.0, 200.0, "bcoef_y"),
        ParamSpec("EKF2_DRAG_NOISE", "(m/s^2)^2", 0.5, 10.0, "noise"),
    ),
    "ardupilot": (
        ParamSpec("EK3_DRAG_MCOEF", "1/s", 0.0, 1.0, "mcoef"),
        ParamSpec("EK3_DRAG_BCOEF_X", "kg/m^2", 0.0, 1000.0, "bcoef_x"),
        ParamSpec("EK3_DRAG_BCOEF_Y", "kg/m^2", 0.0, 1000.0, "bcoef_y"),
        ParamSpec("EK3_DRAG_M_NSE", "m/s^2 (standard deviation)", 0.1, 2.0, "noise"),
    ),
}
ECL_PARAMETERS = (
    ParamSpec("EKF2_BCOEF_X", "kg/m^2", 1.0, 100.0, "bcoef_x"),
    ParamSpec("EKF2_BCOEF_Y", "kg/m^2", 1.0, 100.0, "bcoef_y"),
    ParamSpec("EKF2_DRAG_NOISE", "(m/s^2)^2", 0.5, 10.0, "noise"),
)
NOISE_FLOOR = 0.5  # EKF2, EKF3: R_ACC uses max(noise, 0.5) (PX4 a variance, ArduPilot a std)


def specs_of(estimator: str) -> tuple[ParamSpec, ...]:
    """The drag parameters ``estimator`` (``ekf2``, ``ecl``, ``ekf3``) has, as documented."""
    return {"ekf2": PARAMETERS["px4"], "ecl": ECL_PARAMETERS, "ekf3": PARAMETERS["ardupilot"]}[
        estimator
    ]


def px4_estimator(params: Mapping[str, float] | None) -> str:
    """Which PX4 estimator a vehicle with ``params`` runs: ``ecl`` (the older ECL EKF, bluff
    body only) when its parameters are known and have no ``EKF2_MCOEF``, else ``ekf2``."""
    return "ecl" if params and "EKF2_MCOEF" not in params else "ekf2"


EKF3_RHO_FIX = (4, 6)
"""The first ArduPilot release whose EKF3 computes the air density as the barometer does:
``density_ratio = 1 / EAS2TAS^2``, ``rho = 1.225 density_ratio`` (ArduPilot/ardupilot pull
request 28495, "AP_NavEKF3: fix computation of rho", merged 2024-11-26, after the 4.5 branch).
Before it (``libraries/AP_NavEKF3/AP_NavEKF3_AirDataFusion.cpp`` ``FuseDragForces`` at commit
031de060998969664a78390930c70f5c2b1b6b7e): ``density_ratio = sqrt(EAS2TAS)``,
``rho = 1.225 density_ratio``, i.e. ``1.225 (1.225 / rho)^(1/4)``, 21 % above the true density
at 1.05 kg/m^3. The momentum term is ``MCOEF density_ratio`` in both."""


def ekf3_density_form(firmware: str | None) -> tuple[str, str]:
    """Which density mapping an ArduPilot ``firmware`` string (``"ArduCopter V4.5.7
    (...)"``) runs: ``"rho"`` (4.6 and later, see :data:`EKF3_RHO_FIX`) or
    ``"sqrt_eas2tas"`` (before), and why; an unknown version is taken as the newest, and the
    reason says so."""
    import re

    m = re.search(r"V(\d+)\.(\d+)", firmware or "")
    if m is None:
        return "rho", (
            f"firmware version not known ({firmware!r}): EKF3's current density mapping "
            "(rho = 1.225 / EAS2TAS^2, 4.6 and later) assumed"
        )
    ver = (int(m.group(1)), int(m.group(2)))
    if ver >= EKF3_RHO_FIX:
        return "rho", f"{firmware}: rho = 1.225 / EAS2TAS^2 (4.6 and later)"
    return "sqrt_eas2tas", (
        f"{firmware}: rho = 1.225 sqrt(EAS2TAS) (before 4.6; ArduPilot pull request 28495)"
    )


def estimator_density(estimator: str, air_density: float, ekf3_form: str = "rho") -> float:
    """The density figure of :func:`quadlog.core.laws.drag_specific_force`'s model vector for
    an air density ``air_density`` (kg/m^3): EKF2's rho itself; for the per-axis kernel, whose
    ``rho = 1.225 sqrt(figure)`` and momentum factor ``sqrt(figure)``: the ECL's rho (it uses
    the density directly, so the figure is ``(rho / 1.225)^2``) and EKF3's by ``ekf3_form``
    (:func:`ekf3_density_form`): ``"rho"`` as the ECL, ``"sqrt_eas2tas"`` the figure
    ``EAS2TAS = sqrt(1.225 / rho)`` (its ``density_ratio = sqrt(EAS2TAS)``)."""
    if not (math.isfinite(air_density) and air_density > 0):
        msg = f"must be a positive number of kg/m^3, got {air_density}"
        raise IdentifyError("--air-density", msg)
    if estimator == "ekf2":
        return air_density
    if estimator == "ekf3" and ekf3_form == "sqrt_eas2tas":
        return math.sqrt(RHO_SL / air_density)
    return (air_density / RHO_SL) ** 2


def _check_autopilot(autopilot: str) -> None:
    if autopilot not in AUTOPILOTS:
        raise IdentifyError("--autopilot", f"must be px4 or ardupilot, got {autopilot!r}")


def _model(
    autopilot: str, m: float, kx: float, ky: float, use: tuple[bool, bool, bool], dens: float
) -> NDArray[np.float64]:
    """The model vector of :func:`quadlog.core.laws.drag_specific_force` (``k = 1/BCOEF``;
    ``dens`` EKF2's rho or EKF3's EAS2TAS)."""
    kind = DRAG_EKF2 if autopilot == "px4" else DRAG_PER_AXIS
    return drag_model(kind, m, kx, ky, use, dens)


def _terms(
    autopilot: str,
    u: NDArray[np.float64],
    m: float,
    kx: float,
    ky: float,
    use: tuple[bool, bool, bool],
    dens: float,
) -> NDArray[np.float64]:
    """The predicted specific force (N, 2) with the terms ``use = (mcoef, bx, by)`` on; ``m``
    is MCOEF before EKF2's density correction (EKF2 clamps the corrected value at 0; a used
    term has MCOEF > 0.001, so a fit sees the unclamped value and can show a negative one)."""
    out: NDArray[np.float64] = drag_specific_force(
        _model(autopilot, m, kx, ky, use, dens), np.ascontiguousarray(u, dtype=np.float64)
    )
    return out


def _uses(mcoef: float, bcoef_x: float, bcoef_y: float) -> tuple[bool, bool, bool]:
    """The switches both estimators apply: MCOEF > 0.001, BCOEF > 1."""
    return (mcoef > 0.001, bcoef_x > 1.0, bcoef_y > 1.0)


def _fused_mask(out: NDArray[np.float64], use: tuple[bool, bool, bool]) -> NDArray[np.float64]:
    for a in (0, 1):
        if not (use[0] or use[1 + a]):
            out[:, a] = np.nan  # the estimator does not fuse this axis
    return out


def px4_predicted_specific_force(
    u: NDArray[np.float64], mcoef: float, bcoef_x: float, bcoef_y: float, rho: float = RHO_SL
) -> NDArray[np.float64]:
    """EKF2's predicted body specific force on x and y (N, 2; m/s^2) for the body airspeed ``u``
    (N, 3; m/s, FRD) with its parameters as set (thresholds applied); NaN on an axis EKF2 does
    not fuse with these parameters. ``rho`` is EKF2's air density (kg/m^3)."""
    use = _uses(mcoef, bcoef_x, bcoef_y)
    kx = 1.0 / bcoef_x if use[1] else 0.0
    ky = 1.0 / bcoef_y if use[2] else 0.0
    return _fused_mask(_terms("px4", u, mcoef, kx, ky, use, rho), use)


def ardupilot_predicted_specific_force(
    u: NDArray[np.float64], mcoef: float, bcoef_x: float, bcoef_y: float, eas2tas: float = 1.0
) -> NDArray[np.float64]:
    """EKF3's predicted body specific force on x and y (N, 2; m/s^2), as
    :func:`px4_predicted_specific_force`; ``eas2tas`` is the EAS-to-TAS ratio EKF3 uses."""
    use = _uses(mcoef, bcoef_x, bcoef_y)
    kx = 1.0 / bcoef_x if use[1] else 0.0
    ky = 1.0 / bcoef_y if use[2] else 0.0
    return _fused_mask(_terms("ardupilot", u, mcoef, kx, ky, use, eas2tas), use)


def px4_firmware_specific_force(
    u: NDArray[np.float64], params: Mapping[str, float], rho: float = RHO_SL
) -> NDArray[np.float64]:
    """The body x, y specific force (N, 2; m/s^2) PX4's estimator predicts for the body
    airspeed ``u`` (N, 3) with a vehicle's own ``params`` (which estimator: :func:`px4_estimator`)
    at the air density ``rho`` (kg/m^3): EKF2's model, or the ECL's per-axis bluff body, fused
    only when both BCOEF are at least 1; NaN on an axis the estimator does not fuse. Raises
    :class:`IdentifyError` when ``params`` lack the coefficients the model needs."""
    need = ("EKF2_BCOEF_X", "EKF2_BCOEF_Y") + (
        () if px4_estimator(params) == "ecl" else ("EKF2_MCOEF",)
    )
    missing = [k for k in need if k not in params]
    if missing:
        raise IdentifyError("parameters", f"the log's parameters lack {', '.join(missing)}")
    bx, by = float(params["EKF2_BCOEF_X"]), float(params["EKF2_BCOEF_Y"])
    if px4_estimator(params) == "ekf2":
        return px4_predicted_specific_force(u, float(params["EKF2_MCOEF"]), bx, by, rho)
    on = bx >= 1.0 and by >= 1.0
    use = (False, on, on)
    kx, ky = (1.0 / bx, 1.0 / by) if on else (0.0, 0.0)
    return _fused_mask(_terms("ecl", u, 0.0, kx, ky, use, estimator_density("ecl", rho)), use)


def predicted_specific_force(
    autopilot: str,
    u: NDArray[np.float64],
    mcoef: float,
    bcoef_x: float,
    bcoef_y: float,
    density: float | None = None,
) -> NDArray[np.float64]:
    """Either autopilot's prediction; ``density`` is rho (PX4) or EAS2TAS (ArduPilot)."""
    _check_autopilot(autopilot)
    if autopilot == "px4":
        return px4_predicted_specific_force(u, mcoef, bcoef_x, bcoef_y, density or RHO_SL)
    return ardupilot_predicted_specific_force(u, mcoef, bcoef_x, bcoef_y, density or 1.0)


@dataclasses.dataclass
class AutopilotFit:
    """A joint fit of one autopilot's drag model. Parameters named in ``names``: ``mcoef``,
    ``k_x``, ``k_y`` (1/BCOEF, m^2/kg) when their term is on, then per log ``bias_x[k]``,
    ``bias_y[k]`` and ``wind_n[k]``, ``wind_e[k]``; ``cov`` is HAC."""

    autopilot: str
    estimator: str  # "ekf2", "ecl" or "ekf3"
    use: tuple[bool, bool, bool]
    names: list[str]
    params: NDArray[np.float64]
    cov: NDArray[np.float64]
    residuals: NDArray[np.float64]  # (N, 2)
    r2: list[float]
    n_samples: int
    bandwidth: int
    density: float  # the kernel's figure: EKF2 rho, ECL/EKF3 EAS2TAS (see estimator_density)
    dropped: list[str]  # why terms were switched off
    log_names: list[str]
    full: dict[str, tuple[float, float, float]]  # term -> (value, lo, hi) of the first fit
    # the fit of every term allowed (names, values, HAC covariance), before any was dropped
    first: tuple[list[str], NDArray[np.float64], NDArray[np.float64]] | None = None

    def value(self, name: str) -> float:
        return float(self.params[self.names.index(name)])

    def ci95(self, name: str) -> tuple[float, float]:
        i = self.names.index(name)
        s = math.sqrt(max(float(self.cov[i, i]), 0.0))
        v = float(self.params[i])
        return (v - Z95 * s, v + Z95 * s)

    def wind(self, k: int = 0) -> tuple[float, float] | None:
        if f"wind_n[{k}]" not in self.names:
            return None
        return (self.value(f"wind_n[{k}]"), self.value(f"wind_e[{k}]"))

    def noise_variance(self) -> tuple[float, float, float]:
        """Mean squared residual over x and y (m/s^2)^2 with its HAC 95 % interval. With
        weights (a sample the mean of ``n`` firmware samples) the residuals are weighted by
        ``sqrt(n)``: this is then the variance of one firmware sample, the figure the
        estimator's noise parameter is."""
        e2 = np.mean(self.residuals**2, axis=1)
        mean = float(e2.mean())
        sc = (e2 - mean)[:, None]
        bw = andrews_bandwidth(sc)
        var = float(hac_covariance(np.ones((len(e2), 1)), sc[:, 0], bw)[0, 0])
        s = math.sqrt(max(var, 0.0))
        return mean, mean - Z95 * s, mean + Z95 * s


_TERM_NAMES = ("mcoef", "k_x", "k_y")


def _solve(
    data: Sequence[DragData],
    autopilot: str,
    use: tuple[bool, bool, bool],
    density: float,
    wind: bool,
    bias: bool,
    x0: dict[str, float],
    known: Sequence[tuple[float, float] | None] | None = None,
    bands: Sequence[NDArray[np.int64] | None] | None = None,
) -> tuple[list[str], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int]:
    nk = len(data)
    held = list(known) if known is not None else [None] * nk
    band = list(bands) if bands is not None else [None] * nk
    names = [n for n, on in zip(_TERM_NAMES, use, strict=True) if on]
    if bias:
        names += [f"bias_{c}[{k}]" for k in range(nk) for c in "xy"]
    if wind:
        for k in range(nk):
            lab = band[k]
            if held[k] is not None:
                continue
            if lab is None:
                names += [f"wind_{c}[{k}]" for c in "ne"]
            else:
                names += [f"wind_{c}[{k}.{g}]" for g in range(int(lab.max()) + 1) for c in "ne"]
    idx = {n: i for i, n in enumerate(names)}

    def resid(p: NDArray[np.float64]) -> NDArray[np.float64]:
        m = p[idx["mcoef"]] if use[0] else 0.0
        kx = p[idx["k_x"]] if use[1] else 0.0
        ky = p[idx["k_y"]] if use[2] else 0.0
        out = []
        for k, d in enumerate(data):
            w: NDArray[np.float64] = np.zeros(3)
            hk = held[k]
            lab = band[k]
            if hk is not None:
                w[0], w[1] = hk
            elif wind and lab is not None:  # a wind per height band: (n, 3)
                ng = int(lab.max()) + 1
                wg = np.zeros((ng, 3))
                for g in range(ng):
                    wg[g, 0] = p[idx[f"wind_n[{k}.{g}]"]]
                    wg[g, 1] = p[idx[f"wind_e[{k}.{g}]"]]
                w = wg[lab]
            elif wind:
                w[0], w[1] = p[idx[f"wind_n[{k}]"]], p[idx[f"wind_e[{k}]"]]
            u = np.einsum("nji,nj->ni", d.r, d.v - w)
            e = d.acc[:, :2] - _terms(autopilot, u, float(m), float(kx), float(ky), use, density)
            if bias:
                e = e - np.array([p[idx[f"bias_x[{k}]"]], p[idx[f"bias_y[{k}]"]]])
            if d.weight is not None:  # a mean of n samples has 1/n of their variance
                e = e * np.sqrt(d.weight)[:, None]
            out.append(e)
        return np.concatenate(out).ravel()  # x, y interleaved per sample

    p0 = np.array([x0.get(n, 0.0) for n in names])
    from scipy.optimize import least_squares  # scipy only when a fit runs

    sol = least_squares(resid, p0, method="lm", x_scale="jac")
    e = sol.fun
    j = sol.jac
    res2 = e.reshape(-1, 2)
    groups = np.concatenate([np.full(len(d), k) for k, d in enumerate(data)]).astype(np.int64)
    cov, bw = _prewhitened_hac(j, e, groups)
    return names, sol.x, cov, res2, bw


def _prewhitened_hac(
    j: NDArray[np.float64], e: NDArray[np.float64], groups: NDArray[np.int64]
) -> tuple[NDArray[np.float64], int]:
    """The larger of two HAC sandwiches, per parameter: Newey-West (Bartlett, Andrews
    bandwidth) and the same after AR(1) prewhitening of each score (Andrews & Monahan 1992).
    Measured: on simulated AR(1) 0.8 residuals Bartlett alone covers 88-92 % for a nominal
    95 % (prewhitened: 92-98 %); on the Blackbird flights prewhitening gave intervals a third
    narrower than Bartlett's, too narrow for the train and test flights of one vehicle to agree.
    The result keeps the prewhitened correlations with each standard error the larger of the
    two (a valid covariance, never the narrower answer). Scores of a sample's x and y rows are
    summed; lags never cross a boundary between logs. Returns the covariance and the
    Bartlett bandwidth (samples)."""
    sc = (j * e[:, None]).reshape(-1, 2, j.shape[1]).sum(axis=1)
    bread = np.linalg.pinv(j.T @ j)
    bw = andrews_bandwidth(e.reshape(-1, 2))
    cov_nw = bread @ hac_from_scores(sc, bw, groups, np.eye(sc.shape[1])) @ bread
    a = np.zeros(sc.shape[1])
    first = np.r_[True, np.diff(groups) != 0]
    for c in range(sc.shape[1]):
        x, y = sc[:-1, c][~first[1:]], sc[1:, c][~first[1:]]
        den = float(x @ x)
        a[c] = min(max(float(x @ y) / den, -0.97), 0.97) if den > 0 else 0.0
    eta = sc.copy()
    eta[1:] -= a * sc[:-1]
    eta[first] = sc[first]
    s_eta = hac_from_scores(eta, andrews_bandwidth(eta), groups, np.eye(sc.shape[1]))
    recolor = np.diag(1.0 / (1.0 - a))
    cov_pw = bread @ (recolor @ s_eta @ recolor) @ bread
    sd_pw = np.sqrt(np.maximum(np.diag(cov_pw), 0.0))
    sd = np.maximum(sd_pw, np.sqrt(np.maximum(np.diag(cov_nw), 0.0)))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.where(np.outer(sd_pw, sd_pw) > 0, cov_pw / np.outer(sd_pw, sd_pw), 0.0)
    np.fill_diagonal(corr, 1.0)
    cov: NDArray[np.float64] = corr * np.outer(sd, sd)
    return cov, bw


def _start(data: Sequence[DragData], density: float, autopilot: str) -> dict[str, float]:
    """Linear least squares of the per-axis model without wind: a starting point."""
    rows_x: list[NDArray[np.float64]] = []
    rows_y: list[NDArray[np.float64]] = []
    ys: list[NDArray[np.float64]] = []
    rho = max(density, 0.1) if autopilot == "px4" else RHO_SL * math.sqrt(density)
    for d in data:
        u = np.einsum("nji,nj->ni", d.r, d.v)
        mag = np.linalg.norm(u, axis=1) if autopilot == "px4" else None
        for a, rows in ((0, rows_x), (1, rows_y)):
            q = u[:, a] * (mag if mag is not None else np.abs(u[:, a]))
            rows.append(np.stack([-u[:, a], -0.5 * rho * q, np.ones(len(u))], axis=1))
        ys.append(d.acc[:, :2])
    xx, xy = np.concatenate(rows_x), np.concatenate(rows_y)
    n = xx.shape[0]
    x = np.zeros((2 * n, 5))
    x[:n, 0], x[n:, 0] = xx[:, 0], xy[:, 0]
    x[:n, 1], x[n:, 2] = xx[:, 1], xy[:, 1]
    x[:n, 3], x[n:, 4] = 1.0, 1.0
    y = np.concatenate([np.concatenate(ys)[:, 0], np.concatenate(ys)[:, 1]])
    b = np.linalg.lstsq(x, y, rcond=None)[0]
    out = {"mcoef": float(b[0]), "k_x": abs(float(b[1])), "k_y": abs(float(b[2]))}
    for k in range(len(data)):
        out[f"bias_x[{k}]"], out[f"bias_y[{k}]"] = float(b[3]), float(b[4])
    return out


_SUBSETS: tuple[tuple[bool, bool, bool], ...] = (
    (True, True, True),
    (True, True, False),
    (True, False, True),
    (False, True, True),
    (True, False, False),
    (False, True, False),
    (False, False, True),
)

_Solved = tuple[list[str], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int]


def _term_intervals(
    fit: _Solved, autopilot: str, use: tuple[bool, bool, bool]
) -> dict[str, tuple[float, float, float]]:
    """``term -> (value, lo, hi)`` (95 %) of the drag terms of one solve."""
    names, p, cov = fit[0], fit[1], fit[2]
    out = {}
    for t in _TERM_NAMES:
        if t not in names:
            continue
        i = names.index(t)
        v = float(p[i])
        if t != "mcoef" and autopilot == "px4" and use[1] and use[2]:
            v = abs(v)  # the elliptic blend sees only |k|
        s = math.sqrt(max(float(cov[i, i]), 0.0))
        out[t] = (v, v - Z95 * s, v + Z95 * s)
    return out


def _significant(iv: tuple[float, float, float]) -> bool:
    """Positive with an interval that excludes zero (a zero-width interval determines nothing)."""
    return iv[1] > 0 and iv[2] > iv[1]


def _why(iv: tuple[float, float, float]) -> str:
    if iv[2] < 0:
        return "negative"
    if iv[1] > 0:
        return "significant alone, not with the other terms"
    return "not distinguishable from zero"


def fit_autopilot_model(
    data: Sequence[DragData],
    autopilot: str,
    *,
    density: float | None = None,
    wind: bool = True,
    bias: bool = True,
    use: tuple[bool, bool, bool] = (True, True, True),
    select_terms: bool = True,
    estimator: str | None = None,
    known_wind: Sequence[tuple[float, float] | None] | None = None,
    wind_bands: Sequence[NDArray[np.int64] | None] | None = None,
) -> AutopilotFit:
    """Fit ``autopilot``'s drag model jointly over the logs ``data`` (one vehicle).

    ``known_wind``: per log the horizontal wind (north, east; m/s) held during the fit (a
    calibration flight of known wind), or None to fit that log's wind (with ``wind``).
    ``wind_bands``: per log, a band label per sample (0, 1, ...) to fit one wind per band
    (``wind_n[k.g]``: a wind that changes with height), or None for one wind.

    ``estimator``: ``ekf2`` (PX4's default), ``ecl`` (PX4's older ECL EKF: bluff body only,
    both BCOEF or neither) or ``ekf3`` (ArduPilot's). ``density``: PX4's air density rho
    (kg/m^3, default 1.225) or EKF3's EAS2TAS (default 1). ``use``: the terms (MCOEF,
    BCOEF_X, BCOEF_Y) allowed. With ``select_terms``, when a term of the full fit is negative
    or its 95 % interval does not exclude zero, every structure of fewer terms is fitted as the
    estimator would run it, and the one with the smallest residual whose terms are all
    significant is kept (``use`` of the result; all False when none is).
    """
    _check_autopilot(autopilot)
    est = estimator or ("ekf2" if autopilot == "px4" else "ekf3")
    if est not in ESTIMATORS or (est == "ekf3") != (autopilot == "ardupilot"):
        raise IdentifyError("tune", f"estimator {est!r} is not one of {autopilot}'s")
    if not data:
        raise IdentifyError("tune", "no logs given")
    dens = density if density is not None else (RHO_SL if autopilot == "px4" else 1.0)
    if not (math.isfinite(dens) and dens > 0):
        raise IdentifyError("--air-density", f"must be a positive number, got {dens}")
    kernel = autopilot
    subsets = _SUBSETS
    if est == "ecl":  # per-axis kernel at rho; both bluff terms or none (no momentum term)
        kernel, dens = "ecl", estimator_density("ecl", dens)
        use = (False, use[1] and use[2], use[1] and use[2])
        subsets = ((False, True, True),)
    if not any(use):
        raise IdentifyError("tune", "no drag term to fit (all three switched off)")
    x0 = _start(data, dens, kernel)
    if known_wind is not None and len(known_wind) != len(data):
        msg = f"{len(known_wind)} known winds for {len(data)} logs"
        raise IdentifyError("--known-wind", msg)
    first = _solve(data, kernel, use, dens, wind, bias, x0, known_wind, wind_bands)
    x0 = dict(zip(first[0], (float(v) for v in first[1]), strict=True))
    full = _term_intervals(first, kernel, use)
    best, cur = first, use
    if select_terms and not all(_significant(iv) for iv in full.values()):
        # every sub-structure the estimator can run (with one bluff term off EKF2 does not
        # blend, so each is fitted as it would run; the ECL runs both bluff terms or none);
        # of those whose terms are all significant the one with the smallest residual; none:
        # the full fit stays, every term off
        best_rss = math.inf
        cur = (False, False, False)
        for sub in subsets:
            if any(on and not allowed for on, allowed in zip(sub, use, strict=True)):
                continue
            fit_s = (
                first
                if sub == use
                else _solve(data, kernel, sub, dens, wind, bias, x0, known_wind, wind_bands)
            )
            ivs = _term_intervals(fit_s, kernel, sub)
            rss = float(np.sum(fit_s[3] ** 2))
            if all(_significant(iv) for iv in ivs.values()) and rss < best_rss:
                best, cur, best_rss = fit_s, sub, rss
    names, p, cov, res, bw = best
    dropped = [
        f"{_label(t)} {_why(full[t])} ({full[t][0]:.4g}, 95 % {full[t][1]:.4g} .. {full[t][2]:.4g})"
        for t, on in zip(_TERM_NAMES, cur, strict=True)
        if not on and t in full
    ]
    if autopilot == "px4" and cur[1] and cur[2]:
        for t in ("k_x", "k_y"):
            p[names.index(t)] = abs(p[names.index(t)])  # the elliptic blend sees only |k|
    r2 = []
    wt = np.concatenate([d.weight if d.weight is not None else np.ones(len(d)) for d in data])
    for a in (0, 1):
        y = np.concatenate([d.acc[:, a] for d in data])
        ybar = float(np.sum(wt * y) / np.sum(wt))
        ss = float(np.sum(wt * (y - ybar) ** 2))  # res is weighted: weigh the total alike
        r2.append(1.0 - float(np.sum(res[:, a] ** 2)) / ss if ss > 0 else float("nan"))
    return AutopilotFit(
        autopilot=autopilot,
        estimator=est,
        use=cur,
        names=names,
        params=p,
        cov=cov,
        residuals=res,
        r2=r2,
        n_samples=int(res.shape[0]),
        bandwidth=bw,
        density=dens,
        dropped=dropped,
        log_names=[d.name for d in data],
        full=full,
        first=(list(first[0]), first[1].copy(), first[2]),
    )


@dataclasses.dataclass(frozen=True)
class ParamRow:
    """One parameter: its current value (None: unknown), the recommendation (None: keep the
    current value), its 95 % interval, what to do and why."""

    name: str
    unit: str
    current: float | None
    recommended: float | None
    ci95: tuple[float, float] | None
    action: str  # "set", "keep current" or "disable (0)"
    reason: str
    raw: float | None = None  # the fitted figure when it is not recommended
    what_to_fly: str | None = None  # the quadlog plan command that would determine it

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "unit": self.unit,
            "current": self.current,
            "recommended": self.recommended,
            "ci95": list(self.ci95) if self.ci95 is not None else None,
            "action": self.action,
            "reason": self.reason,
            "raw": self.raw,
            "what_to_fly": self.what_to_fly,
        }


def recommend(fit: AutopilotFit, current: Mapping[str, float]) -> list[ParamRow]:
    """Rows for the four drag parameters of ``fit.autopilot``. A value is recommended only when
    its term is in the final model (interval excludes zero, positive), the model fits both axes
    (R^2 >= 0.3) and the value lies in the parameter's documented range; a term the data put at
    zero is "disable (0)" (the other values were fitted without it); anything else "keep
    current"."""
    specs = specs_of(fit.estimator)
    bad_axes = [f"{'xy'[a]} (R^2 = {fit.r2[a]:.2f})" for a in (0, 1) if not fit.r2[a] >= R2_MIN]
    rows: list[ParamRow] = []
    any_set = False
    term_of = {"mcoef": "mcoef", "bcoef_x": "k_x", "bcoef_y": "k_y"}
    for sp in specs:
        cur = current.get(sp.name)
        if sp.kind == "noise":
            continue
        t = term_of[sp.kind]
        if bad_axes:
            rows.append(
                ParamRow(
                    sp.name,
                    sp.unit,
                    cur,
                    None,
                    None,
                    "keep current",
                    f"the model does not fit axis {', '.join(bad_axes)} (need >= {R2_MIN})",
                    _raw(fit, t),
                )
            )
            continue
        if not fit.use[_TERM_NAMES.index(t)]:
            why = next((d for d in fit.dropped if d.startswith(_label(t))), "term off")
            rows.append(
                ParamRow(sp.name, sp.unit, cur, 0.0, None, "disable (0)", why, _raw(fit, t))
            )
            continue
        v = fit.value(t)
        lo, hi = fit.ci95(t)
        if t == "mcoef":
            val, ci = v, (lo, hi)
        else:
            val = 1.0 / v
            ci = (1.0 / hi, 1.0 / lo if lo > 0 else math.inf)
        if not sp.lo <= val <= sp.hi or (t != "mcoef" and val <= 1.0):
            rows.append(
                ParamRow(
                    sp.name,
                    sp.unit,
                    cur,
                    None,
                    None,
                    "keep current",
                    f"fitted {val:.4g} {sp.unit} is outside the documented range "
                    f"{sp.lo:g} .. {sp.hi:g}",
                    val,
                )
            )
            continue
        any_set = True
        rows.append(ParamRow(sp.name, sp.unit, cur, val, ci, "set", "interval excludes zero", None))
    if not any_set:  # a "disable" alone would switch drag fusion off: say keep instead
        rows = [
            dataclasses.replace(r, recommended=None, action="keep current")
            if r.action == "disable (0)"
            else r
            for r in rows
        ]
    rows.append(_noise_row(fit, specs[-1], current.get(specs[-1].name), any_set))
    return rows


def _label(t: str) -> str:
    return {"mcoef": "momentum term", "k_x": "bluff-body x", "k_y": "bluff-body y"}[t]


def _raw(fit: AutopilotFit, t: str) -> float | None:
    """The fitted figure of a term: from the final fit when the term is in it, else from the
    fit of every term."""
    if fit.use[_TERM_NAMES.index(t)]:
        v = fit.value(t)
    elif t in fit.full:
        v = fit.full[t][0]
    else:
        return None
    if t == "mcoef":
        return v
    return 1.0 / v if v != 0 else math.inf


def _noise_row(fit: AutopilotFit, sp: ParamSpec, cur: float | None, any_set: bool) -> ParamRow:
    var, lo, hi = fit.noise_variance()
    px4 = fit.autopilot == "px4"
    val, vlo, vhi = (var, lo, hi) if px4 else tuple(math.sqrt(max(x, 0.0)) for x in (var, lo, hi))
    what = "variance" if px4 else "standard deviation"
    if not any_set:
        return ParamRow(
            sp.name, sp.unit, cur, None, None, "keep current", "no drag term recommended", val
        )
    if fit.estimator == "ecl" and val < sp.lo:
        return ParamRow(
            sp.name,
            sp.unit,
            cur,
            sp.lo,
            None,
            "set",
            f"residual {what} {val:.3g} (95 % {vlo:.3g} .. {vhi:.3g}) is below the "
            f"parameter's documented minimum {sp.lo:g} (the ECL uses DRAG_NOISE unfloored)",
            val,
        )
    if fit.estimator != "ecl" and val < NOISE_FLOOR:
        return ParamRow(
            sp.name,
            sp.unit,
            cur,
            NOISE_FLOOR,
            None,
            "set",
            f"residual {what} {val:.3g} (95 % {vlo:.3g} .. {vhi:.3g}) is below the "
            f"estimator's floor {NOISE_FLOOR}: it uses max(noise, {NOISE_FLOOR})",
            val,
        )
    if val > sp.hi:
        return ParamRow(
            sp.name,
            sp.unit,
            cur,
            None,
            None,
            "keep current",
            f"residual {what} {val:.3g} is above the documented maximum {sp.hi:g}",
            val,
        )
    return ParamRow(
        sp.name, sp.unit, cur, val, (vlo, vhi), "set", f"residual {what} of the fit", None
    )


@dataclasses.dataclass
class TuneResult:
    fit: AutopilotFit
    rows: list[ParamRow]
    warnings: list[str]
    sources: list[str]
    air_density: float = RHO_SL  # kg/m^3, the density the fit assumed
    excitation: Excitation | None = None  # what the flight lacks (identify.excitation)

    def recommended(self) -> dict[str, float]:
        """The parameters to write (set or disabled), in the autopilot's names."""
        return {r.name: r.recommended for r in self.rows if r.recommended is not None}

    def what_to_fly(self) -> dict[str, object] | None:
        """The plan command and the needs of every parameter the flight leaves at its current
        value for want of excitation (None: none)."""
        if self.excitation is None:
            return None
        names = [t for r in self.rows if r.what_to_fly for t in _row_terms(r.name)]
        return self.excitation.what_to_fly(names)

    def __repr__(self) -> str:
        rows = "; ".join(
            f"{r.name} {r.action}" + ("" if r.recommended is None else f" {r.recommended:.4g}")
            for r in self.rows
        )
        return f"TuneResult({self.fit.autopilot} {self.fit.estimator})\n  {rows}"

    def to_frame(self) -> pd.DataFrame:
        """One row per parameter (``to_dict()["parameters"]``)."""
        import pandas as pd

        return pd.DataFrame([r.to_dict() for r in self.rows])

    def to_dict(self) -> dict[str, Any]:
        f = self.fit
        winds = [f.wind(k) for k in range(len(f.log_names))]
        return {
            "autopilot": f.autopilot,
            "estimator": f.estimator,
            "estimator_model": ESTIMATOR_LABELS[f.estimator],
            "air_density_kg_m3": self.air_density,
            "parameters": [r.to_dict() for r in self.rows],
            "what_to_fly": self.what_to_fly(),
            "model": {
                "terms_on": dict(zip(("mcoef", "bcoef_x", "bcoef_y"), f.use, strict=True)),
                "terms_dropped": f.dropped,
                "density": f.density,
                "density_kind": {
                    "ekf2": "rho kg/m^3",
                    "ecl": "(rho / 1.225)^2, the per-axis kernel's EAS2TAS",
                    "ekf3": "EAS2TAS",
                }[f.estimator],
                "r2": f.r2,
                "rmse": [float(x) for x in np.sqrt(np.mean(f.residuals**2, axis=0))],
                "n_samples": f.n_samples,
                "wind": winds if any(w is not None for w in winds) else None,
                "uncertainty": "HAC, per parameter the larger of Newey-West (Bartlett, Andrews "
                "bandwidth) and the same on AR(1)-prewhitened scores",
                "bandwidth_samples": f.bandwidth,
            },
            "warnings": self.warnings,
            "sources": self.sources,
        }


@dataclasses.dataclass(frozen=True)
class DragInput:
    """What a replica fuses (see the module docstring): ``meas`` (N, 2) the bias-corrected
    drag measurement, ``count`` (N,) how many firmware samples each is the mean of (0: none,
    or not fused: on the ground, invalid velocity), ``usable`` (N,) the samples the replica is
    defined on, the bias it subtracted, and what each came from."""

    meas: NDArray[np.float64]
    count: NDArray[np.float64]
    usable: NDArray[np.bool_]
    bias: NDArray[np.float64] | None
    facts: dict[str, str]
    trusted: bool
    untrusted_why: str | None


def log_air_density(log: FlightLog, air_density: float | None) -> tuple[float, str]:
    """The density a replica or fit uses: ``air_density`` when given (``--air-density``), else
    the median of the log's ``air_density`` column over its in-air samples, else 1.225."""
    if air_density is not None:
        return float(air_density), "given (--air-density)"
    if "air_density" in log:
        rho = log["air_density"]
        air = log["landed"] == 0 if "landed" in log else np.ones(len(log), dtype=bool)
        sel = rho[air] if air.any() else rho
        return float(np.median(sel)), "the log's air density (median in air)"
    return RHO_SL, "1.225 kg/m^3 (the log has no air density)"


def _untrusted_ulog(log: FlightLog) -> str | None:
    info = (log.meta.extra.get("ulog") or {}).get("drag_samples")
    if isinstance(info, dict) and not info.get("trusted", True):
        return str(info.get("why_not") or "the log does not hold the samples the EKF fuses")
    return None


def drag_input(log: FlightLog, name: str) -> DragInput:
    """The drag measurement a replica (or ``tune``) fuses from ``log``, with its counts, its
    bias and the in-air, valid-velocity samples (module docstring)."""
    n = len(log)
    bias = np.stack([log["acc_bias_x"], log["acc_bias_y"]], 1) if "acc_bias_x" in log else None
    facts: dict[str, str] = {}
    untrusted = None
    if name == "px4_drag" and "drag_acc_x" in log:
        raw = np.stack([log["drag_acc_x"], log["drag_acc_y"]], 1)
        count = np.asarray(log["drag_acc_n"], dtype=np.float64).copy()
        facts["drag_samples"] = (
            "the EKF's drag samples rebuilt from sensor_combined at rate (means of 5 IMU "
            "samples, none clipping), drag_acc_x/y"
        )
    elif name == "ardupilot_drag" and "drag_acc_x" in log and "ardupilot" in log.meta.extra:
        raw = np.stack([log["drag_acc_x"], log["drag_acc_y"]], 1)
        count = np.asarray(log["drag_acc_n"], dtype=np.float64).copy()
        facts["drag_samples"] = (
            "EKF3's drag samples rebuilt from the primary core's IMU (0.2 s means, "
            "AP_NavEKF3 SampleDragData), drag_acc_x/y"
        )
    elif name == "px4_drag" and "px4_drag_meas_x" in log:
        raw = np.stack([log["px4_drag_meas_x"], log["px4_drag_meas_y"]], 1)
        count = np.asarray(log["px4_drag_meas_n"], dtype=np.float64).copy()
        bias = None  # the EKF removed its own bias from this measurement
        facts["drag_samples"] = (
            "the EKF's own drag measurement rebuilt from its logged innovations and states "
            "(pred - innov, bias already removed), px4_drag_meas_x/y"
        )
        untrusted = _untrusted_ulog(log)
    else:
        if not log.has("acc"):
            raise IdentifyError(
                log.source or "log",
                f"no accelerometer columns (acc_x, acc_y, acc_z): {name} needs the IMU's "
                "specific force",
            )
        raw = np.ascontiguousarray(log.vec("acc")[:, :2])
        count = np.ones(n)
        facts["drag_samples"] = "the log's accelerometer at its time base (acc_x, acc_y)"
        if name == "px4_drag":
            untrusted = _untrusted_ulog(log)
        else:
            facts["drag_samples"] += (
                " (EKF3 fuses 0.2 s means of the IMU, AP_NavEKF3 SampleDragData)"
            )
    if bias is not None:
        meas = raw - bias
        facts["bias"] = "the EKF's logged accelerometer bias (acc_bias_x/y), subtracted"
    else:
        meas = raw
        facts["bias"] = (
            "removed by the EKF itself"
            if "px4_drag_meas_x" in facts["drag_samples"]
            else "none subtracted (the log has no EKF bias estimate)"
        )
    usable = np.ones(n, dtype=bool)
    if "landed" in log:
        usable &= log["landed"] == 0
        facts["in_air"] = "the log's land detector (landed == 0)"
    else:
        facts["in_air"] = "no land detector in the log: every sample"
    if "valid_v_xy" in log:
        usable &= log["valid_v_xy"] != 0
        facts["velocity"] = "only where the horizontal velocity is valid (valid_v_xy)"
    count[~usable] = 0.0
    return DragInput(meas, count, usable, bias, facts, untrusted is None, untrusted)


def tune(
    logs: Sequence[FlightLog],
    autopilot: str,
    current: Mapping[str, float] | None = None,
    *,
    air_density: float | None = None,
    wind: bool = True,
    bias: bool = True,
    estimator: str | None = None,
    known_wind: Sequence[tuple[float, float] | None] | None = None,
    wind_by_height: bool = False,
) -> TuneResult:
    """Fit ``autopilot``'s drag model on the samples the replica fuses (:func:`drag_input`:
    the firmware's drag samples where the log holds them, the EKF's bias removed, in air, with
    valid velocity; each weighted by the number of firmware samples it is the mean of) that
    are also airborne by :func:`quadlog.identify.select.select_samples`, in ``logs`` (one
    vehicle), and recommend its parameters against ``current`` (the vehicle's values, by
    name). The noise parameter is the residual variance of one firmware sample.

    ``air_density`` (kg/m^3): the density the estimator computes in flight (EKF2 scales MCOEF
    by ``sqrt(rho / 1.225)``; see :func:`estimator_density` for the per-axis models); None:
    the first log's (:func:`log_air_density`). EKF3's mapping follows the first log's
    firmware version (:func:`ekf3_density_form`).
    ``estimator``: for PX4 ``ekf2`` or ``ecl``; by default the one ``current`` implies
    (:func:`px4_estimator`: ECL when the parameters are known and have no ``EKF2_MCOEF``).
    ``known_wind``: per log the horizontal wind (north, east; m/s) held, or None to fit it
    (:func:`fit_autopilot_model`); ``wind_by_height``: a fitted wind is one per height band
    (:func:`quadlog.identify.gradient.height_bands`) where the log spans the height for it."""
    _check_autopilot(autopilot)
    if estimator is None:
        estimator = px4_estimator(current) if autopilot == "px4" else "ekf3"
    if not logs:
        raise IdentifyError("tune", "no logs given")
    rho, _ = log_air_density(logs[0], air_density)
    form = "rho"
    warnings: list[str] = []
    if estimator == "ekf3":
        fw = ((logs[0].meta.extra.get("ardupilot") or {}).get("vehicle") or {}).get("firmware")
        form, form_why = ekf3_density_form(None if fw is None else str(fw))
        warnings.append(f"EKF3 air density mapping: {form_why}")
    density = rho if estimator != "ekf3" else estimator_density("ekf3", rho, form)
    estimator_density(estimator, rho)  # refuses a non-positive or non-finite density
    replica = "px4_drag" if autopilot == "px4" else "ardupilot_drag"
    data = []
    bands: list[NDArray[np.int64] | None] = []
    for lg in logs:
        why = implausible(lg, lg.meta.mass)
        if why is not None:
            raise IdentifyError(lg.source or "log", f"refused before the fit: {why}")
        inp = drag_input(lg, replica)
        if not inp.trusted:
            warnings.append(f"{lg.source or 'log'}: the fit cannot be trusted: {inp.untrusted_why}")
        sel = select_samples(lg.to_dict(), lg.meta.mass)
        mask = sel.mask & (inp.count > 0)
        n = int(mask.sum())
        if n < MIN_SAMPLES:
            t_used = lg.t[mask]
            rate = (
                (n - 1) / float(t_used[-1] - t_used[0]) if n > 1 and t_used[-1] > t_used[0] else 0
            )
            air = MIN_SAMPLES / rate if rate > 0 else None
            head = f"about {air:.0f} s airborne at this log's rate; " if air else ""
            raise IdentifyError(
                lg.source or "log",
                f"only {n} usable samples of {len(lg)} (airborne, in air by the land detector, "
                f"valid velocity, with a drag sample); need {MIN_SAMPLES}: {head}"
                + too_little(lg.meta.vehicle, autopilot, "tune", air),
            )
        d = data_of(lg, mask, False, None)
        acc = d.acc.copy()
        acc[:, :2] = inp.meas[mask]
        d = dataclasses.replace(d, acc=acc, weight=inp.count[mask].copy())
        vb = np.einsum("nji,nj->ni", d.r, d.v)
        p90 = float(np.percentile(np.hypot(vb[:, 0], vb[:, 1]), 90))
        if p90 < 0.5:
            raise IdentifyError(
                lg.source or "log",
                f"no speed excitation: 90 % of the horizontal body speed is below {p90:.2f} m/s; "
                + too_little(lg.meta.vehicle, autopilot, "tune"),
            )
        data.append(d)
        lab: NDArray[np.int64] | None = None
        fitted = known_wind is None or known_wind[len(data) - 1] is None
        if wind_by_height and wind and fitted:
            ground = max(0.0, float(np.percentile(lg["p_z"], 95)))
            got = height_bands(ground - lg["p_z"][mask])
            if isinstance(got, str):
                warnings.append(f"{lg.source or 'log'}: one wind: {got}")
            else:
                lab = got[0]
                warnings.append(
                    f"{lg.source or 'log'}: a wind per height band ({got[1]} bands of equal "
                    "samples), for a wind that changes with height"
                )
        bands.append(lab)
    fit = fit_autopilot_model(
        data,
        autopilot,
        density=density,
        wind=wind,
        bias=bias,
        estimator=estimator,
        known_wind=known_wind,
        wind_bands=bands,
    )
    rows = recommend(fit, current or {})
    exc = tune_excitation(fit, data, current or {})
    if exc is not None:
        exc.vehicle = next((lg.meta.vehicle for lg in logs if lg.meta.vehicle), None)
        exc.autopilot = autopilot
        rows = _with_hints(rows, exc)
    for k, lg in enumerate(logs):
        span = heading_span(lg.q)
        if known_wind is not None and known_wind[k] is not None:
            continue  # its wind is held, not fitted
        if wind and bias and span < 90:
            warnings.append(
                f"{lg.source or 'log'}: heading spans only {span:.0f} deg: its wind and the "
                "accelerometer bias look alike and are poorly separated"
            )
    if fit.dropped:
        warnings.extend(f"switched off: {d}" for d in fit.dropped)
    if estimator == "ecl":
        warnings.append(
            "the parameters have no EKF2_MCOEF: the firmware runs the older ECL EKF (bluff body "
            "only, both BCOEF or neither), and the fit is for that model"
        )
    return TuneResult(fit, rows, warnings, [lg.source for lg in logs], rho, exc)


_ROW_TERM = {"mcoef": "mcoef", "bcoef_x": "k_x", "bcoef_y": "k_y"}


def _row_terms(name: str) -> list[str]:
    """The fitted terms behind a parameter's name (the noise row: none)."""
    for sp in (*PARAMETERS["px4"], *PARAMETERS["ardupilot"]):
        if sp.name == name and sp.kind in _ROW_TERM:
            return [_ROW_TERM[sp.kind]]
    return []


def _with_hints(rows: list[ParamRow], exc: Excitation) -> list[ParamRow]:
    """Each row left at its current value (or disabled) whose term the flight does not
    determine, with what is missing in its reason and the plan command; the noise row, kept
    for want of a drag term, with the same command."""
    out = []
    for r in rows:
        terms = _row_terms(r.name)
        clause = exc.clause(terms) if r.action != "set" else None
        if clause is not None:
            r = dataclasses.replace(
                r, reason=f"{r.reason}; {clause}", what_to_fly=exc.command(terms)
            )
        out.append(r)
    hinted = [t for r in out if r.what_to_fly for t in _row_terms(r.name)]
    if hinted and not any(r.action == "set" for r in out if _row_terms(r.name)):
        out = [
            dataclasses.replace(r, what_to_fly=exc.command(hinted))
            if not _row_terms(r.name) and r.action == "keep current"
            else r
            for r in out
        ]
    return out


def tune_predict(kernel: str, use: tuple[bool, bool, bool], density: float) -> Predict:
    """The autopilot's model as :data:`quadlog.identify.excitation.Predict`: ``_terms`` on ``u =
    R^T (v - (wind_n, wind_e, 0))`` plus the offsets."""

    def predict(
        th: Mapping[str, float], r: NDArray[np.float64], v: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        w = np.array([th.get("wind_n", 0.0), th.get("wind_e", 0.0), 0.0])
        u = np.einsum("nji,nj->ni", r, v - w)
        m, kx, ky = (th.get(t, 0.0) for t in _TERM_NAMES)
        out: NDArray[np.float64] = _terms(kernel, u, m, kx, ky, use, density) + np.array(
            [th.get("bias_x", 0.0), th.get("bias_y", 0.0)]
        )
        return out

    return predict


def _prior_source(name: str) -> str:
    """What the hint's reference value is when the vehicle has none of its own."""
    if name.startswith("EK3_"):
        return "a typical value, PX4's default (EKF3's default 0 turns the term off)"
    return "PX4's default"


MCOEF_DEFAULT = 0.15  # 1/s: PX4's EKF2_MCOEF default
BCOEF_DEFAULT = 100.0  # kg/m^2: PX4's EKF2_BCOEF_X/Y default


def tune_excitation(
    fit: AutopilotFit, data: Sequence[DragData], current: Mapping[str, float]
) -> Excitation | None:
    """The needs of the drag terms of ``fit``'s first fit (every term allowed) on ``data``:
    each term's 95 % half-width at most half of its reference value (its fitted value, or the
    vehicle's current parameter when that is larger, or the default)."""

    if fit.first is None:
        return None
    names, p, cov = fit.first
    theta = {n: float(v) for n, v in zip(names, p, strict=True)}
    kernel = "ecl" if fit.estimator == "ecl" else fit.autopilot
    use = (_TERM_NAMES[0] in names, _TERM_NAMES[1] in names, _TERM_NAMES[2] in names)
    specs = {sp.kind: sp for sp in specs_of(fit.estimator)}
    flights = []
    for k, d in enumerate(data):
        w = np.zeros(3)
        known = f"wind_n[{k}]" in names
        if known:
            w[:2] = [theta[f"wind_n[{k}]"], theta[f"wind_e[{k}]"]]
            halves = [
                Z95 * math.sqrt(max(float(cov[names.index(n), names.index(n)]), 0.0))
                for n in (f"wind_n[{k}]", f"wind_e[{k}]")
            ]
            known = max(halves) <= 5.0 and math.hypot(w[0], w[1]) <= 25.0
            if not known:
                w = np.zeros(3)
        dt = float(np.median(np.diff(d.t))) if len(d) > 1 else 0.0
        flights.append(Flight(d.r, d.v, w, d.weight, dt * len(d), known))
    design = dict(theta)
    for n in names:
        if n.startswith("wind_"):
            design[n] = float(flights[0].wind["ne".index(n[5])])
    targets = []
    for kind, t in _ROW_TERM.items():
        if t not in names or kind not in specs:
            continue
        sp = specs[kind]
        cur = current.get(sp.name)
        if t == "mcoef":
            prior = cur if cur is not None and cur > 0.001 else MCOEF_DEFAULT
            src = "the current value" if prior == cur else _prior_source(sp.name)
            ref, why = reference(theta[t], prior, f"{sp.name} {prior:g}, {src}")
            what, unit = f"the momentum term ({sp.name})", "1/s"
        else:
            b = cur if cur is not None and cur > 1.0 else BCOEF_DEFAULT
            src = "the current value" if b == cur else _prior_source(sp.name)
            ref, why = reference(abs(theta[t]), 1.0 / b, f"1/{sp.name}, {sp.name} {b:g} {src}")
            what, unit = f"the bluff-body term 1/{sp.name}", "m^2/kg"
        design[t] = ref
        targets.append(
            Target(
                t,
                what,
                0.5 * ref,
                unit,
                f"half of {ref:.3g} {unit} ({why}), so that its interval excludes zero",
                "drag",
            )
        )
    res = fit.residuals
    sigma = [float(np.sqrt(np.mean(res[:, a] ** 2))) for a in (0, 1)]
    exc = analyse(
        tune_predict(kernel, use, fit.density), names, theta, cov, flights, sigma, targets, design
    )
    exc.purpose = "tune"
    return exc
