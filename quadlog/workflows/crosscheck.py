"""Cross-checks of one flight's wind estimates: the fitted wind (``identify --wind``), the wind
speed observer (WSO), the autopilot's logged wind and each drag-fusion replica, side by side
with intervals, and a verdict per pair and component: they agree, or they "disagree by X m/s
(beyond both intervals)" with the likely cause the data show.

Each estimate's interval (95 %):

- fitted: identify's own (HAC, autocorrelated residuals);
- WSO: 1.96 times its spread over the last 5 s, plus the part of the wind its start-up
  transient still hides there (``unsettled_fraction`` times the wind);
- logged autopilot wind and replicas: 1.96 times their spread over the second half of the
  flight (the window the replicas are compared in).

Two estimates agree on a component when their difference is within the sum of the two
half-widths (their intervals overlap). Causes are named only where the log shows them: the
accelerometer offset identify fits and the linear WSO does not hold (``R D^-1 b``, computed
over the WSO's window), an unsettled observer, a replica fed log-rate accelerometer samples,
velocity the autopilot flagged invalid or dead-reckoned, a heading span too small to separate
wind and offset.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from quadlog.core.rotations import quat_to_rot
from quadlog.model.flightlog import FlightLog

__all__ = ["CrossCheck", "WindSource", "compare_winds", "cross_checks"]

Z95 = 1.959963984540054


@dataclasses.dataclass(frozen=True)
class WindSource:
    """One estimate of the flight's wind (NED, m/s): per component the value and the 95 %
    half-width (None where the source does not give that component, or gives no number: the
    reason in ``missing``)."""

    name: str
    value: tuple[float | None, float | None, float | None]
    half_width: tuple[float | None, float | None, float | None]
    how: str
    missing: str | None = None

    def to_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "wind": list(self.value),
            "half_width_95": list(self.half_width),
            "how": self.how,
            "missing": self.missing,
        }


@dataclasses.dataclass(frozen=True)
class CrossCheck:
    """Two sources on one component: their difference and the verdict."""

    a: str
    b: str
    component: str
    difference: float
    limit: float
    agree: bool
    verdict: str
    causes: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, object]:
        return {
            "a": self.a,
            "b": self.b,
            "component": self.component,
            "difference_m_s": self.difference,
            "limit_m_s": self.limit,
            "agree": self.agree,
            "verdict": self.verdict,
            "likely_causes": list(self.causes),
        }


def compare_winds(
    sources: Sequence[WindSource], causes: Mapping[tuple[str, str], Sequence[str]] | None = None
) -> list[CrossCheck]:
    """Every pair of sources on every component both give: agree when the difference is
    within the two 95 % half-widths together; otherwise the verdict names the difference and
    ``causes[(a, b)]`` (or ``(b, a)``), the reasons the data show for it."""
    out: list[CrossCheck] = []
    causes = causes or {}
    given = [s for s in sources if s.missing is None]
    for i, sa in enumerate(given):
        for sb in given[i + 1 :]:
            for j, c in enumerate("xyz"):
                va, vb = sa.value[j], sb.value[j]
                ha, hb = sa.half_width[j], sb.half_width[j]
                if va is None or vb is None or ha is None or hb is None:
                    continue
                if not all(math.isfinite(x) for x in (va, vb, ha, hb)):
                    continue  # no number on one side: nothing to compare
                diff = float(va - vb)
                lim = float(ha + hb)
                ok = abs(diff) <= lim
                why = tuple(causes.get((sa.name, sb.name)) or causes.get((sb.name, sa.name)) or ())
                if ok:
                    verdict = f"agree ({diff:+.2f} m/s, within +-{lim:.2f})"
                else:
                    verdict = (
                        f"disagree by {abs(diff):.2f} m/s (beyond both intervals, +-{lim:.2f})"
                    )
                    if not why:
                        why = ("no cause this log shows",)
                out.append(
                    CrossCheck(sa.name, sb.name, c, diff, lim, ok, verdict, why if not ok else ())
                )
    return out


def _spread(x: NDArray[np.float64]) -> float:
    return float(Z95 * np.std(x)) if x.size > 1 else math.inf


def _second_half(t: NDArray[np.float64]) -> NDArray[np.bool_]:
    out: NDArray[np.bool_] = t >= t[0] + 0.5 * (t[-1] - t[0])
    return out


def _triple(xs: Sequence[float | None]) -> tuple[float | None, float | None, float | None]:
    v = [*xs, None, None, None][:3]
    return (v[0], v[1], v[2])


def cross_checks(
    log: FlightLog,
    fitted: Mapping[str, Any] | None,
    fitted_why: str | None,
    replay_columns: Mapping[str, NDArray[np.float64]] | None,
    wso_summary: Mapping[str, Any] | None,
    wso_d: NDArray[np.float64] | None,
    replicas: Mapping[str, Mapping[str, NDArray[np.float64]]],
    refused: Mapping[str, str] | None = None,
) -> tuple[list[WindSource], list[CrossCheck]]:
    """The sources of one flight and their cross-checks.

    ``fitted``: identify's JSON with ``--wind`` (None and ``fitted_why`` when it could not);
    ``replay_columns``/``wso_summary``: the replay's per-sample columns and its WSO summary
    (``v_w_hat_*``), run with the linear D ``wso_d``; ``replicas``: per replica name its
    columns (``v_w_hat_<name>_x/y``); ``refused``: per replica name why replay gives it no
    wind (untrusted inputs, nothing fused), so that it gives none here either."""
    t = log.t
    sources: list[WindSource] = []
    causes: dict[tuple[str, str], list[str]] = {}
    # the fitted wind
    if fitted is None or fitted.get("wind") is None or isinstance(fitted["wind"][0], list):
        sources.append(
            WindSource(
                "fitted",
                (None,) * 3,
                (None,) * 3,
                "identify --wind",
                fitted_why or "no wind fitted",
            )
        )
    else:
        w = fitted["wind"]
        ci = fitted.get("wind_ci95") or [None] * 3
        hw = [
            None if c is None or x is None else 0.5 * (c[1] - c[0])
            for x, c in zip(w, ci, strict=True)
        ]
        miss = (
            None
            if any(x is not None for x in w)
            else "every component not determined: "
            + "; ".join(
                f"{k}: {v}"
                for k, v in (fitted.get("not_determined") or {}).items()
                if k.startswith("wind")
            )
        )
        sources.append(
            WindSource("fitted", _triple(w), _triple(hw), "identify --wind (95 % HAC)", miss)
        )
    # the WSO
    if replay_columns is None or wso_summary is None or "v_w_hat_x" not in replay_columns:
        sources.append(
            WindSource(
                "wso",
                (None,) * 3,
                (None,) * 3,
                "replay --estimators wso",
                "no WSO: no D for it (give --drag)",
            )
        )
    else:
        last = t >= t[-1] - 5.0
        est = np.stack([replay_columns[f"v_w_hat_{c}"] for c in "xyz"], axis=1)
        mean = wso_summary.get("v_w_hat_mean_last5s") or [None] * 3
        frac = float(wso_summary.get("unsettled_fraction") or 0.0)
        hw = [
            None if mean[j] is None else _spread(est[last, j]) + frac * abs(float(mean[j]))
            for j in range(3)
        ]
        miss = (
            None
            if any(x is not None for x in mean)
            else "; ".join(
                f"{k}: {v}" for k, v in (wso_summary.get("not_determined") or {}).items()
            )
            or "no component observable"
        )
        sources.append(
            WindSource("wso", _triple(mean), _triple(hw), "WSO, mean of the last 5 s", miss)
        )
        wso_causes: list[str] = []
        if frac > 0.02:
            wso_causes.append(
                f"unsettled observer: its last-5 s mean still misses up to {100 * frac:.0f} % of "
                "a constant wind"
            )
        if fitted is not None and fitted.get("bias") is not None and wso_d is not None:
            b = fitted["bias"]
            if not isinstance(b[0], list):
                bb = np.array([0.0 if x is None else float(x) for x in b])
                dinv = np.array([1.0 / x if x > 0 else 0.0 for x in wso_d])
                r = quat_to_rot(log.q[last])
                shift = np.einsum("nij,j->ni", r, dinv * bb).mean(axis=0)
                fw = fitted.get("wind") or [None] * 3
                # named only where it explains the difference: wso - fitted near R D^-1 b
                explains = [
                    abs((float(mean[j]) - float(fw[j])) - shift[j])
                    < 0.5 * abs(float(mean[j]) - float(fw[j]))
                    for j in range(3)
                    if mean[j] is not None and fw[j] is not None and abs(shift[j]) > 0.1
                ]
                if explains and any(explains):
                    wso_causes.append(
                        "offset: identify fits an accelerometer offset "
                        f"[{', '.join(f'{x:+.2f}' for x in bb)}] m/s^2 that the linear WSO does "
                        "not hold; it moves the WSO's wind by R D^-1 b = "
                        f"[{', '.join(f'{x:+.2f}' for x in shift)}] m/s over its window"
                    )
        causes[("fitted", "wso")] = wso_causes
    # the autopilot's logged wind and the replicas (north, east)
    half = _second_half(t)
    valid_bad = _invalid_velocity(log)
    if "px4_wind_x" in log and "px4_wind_y" in log:
        ap = np.stack([log["px4_wind_x"], log["px4_wind_y"]], axis=1)[half]
        sources.append(
            WindSource(
                "autopilot",
                _triple([float(ap[:, 0].mean()), float(ap[:, 1].mean())]),
                _triple([_spread(ap[:, 0]), _spread(ap[:, 1])]),
                "the autopilot's logged wind, mean of the second half",
            )
        )
    acc_rate = _rate(log)
    ok_v = ~_invalid_mask(log)
    shown: list[NDArray[np.float64]] = []
    for name, cols in replicas.items():
        kx, ky = f"v_w_hat_{name}_x", f"v_w_hat_{name}_y"
        if kx not in cols or ky not in cols:
            continue
        full = np.stack([cols[kx], cols[ky]], axis=1)
        if any(np.array_equal(full, other) for other in shown):
            continue  # the same run (the recommended parameters are the current ones)
        shown.append(full)
        if refused and name in refused:
            sources.append(
                WindSource(
                    name,
                    (None,) * 3,
                    (None,) * 3,
                    f"replica of the autopilot's drag fusion ({name})",
                    refused[name],
                )
            )
            continue
        use = half & ok_v
        if not use.any():
            sources.append(
                WindSource(
                    name,
                    (None,) * 3,
                    (None,) * 3,
                    f"replica of the autopilot's drag fusion ({name})",
                    "the velocity is invalid or dead-reckoned on every sample of the second "
                    "half: no replica wind from it",
                )
            )
            continue
        rw = full[use]
        rw = rw[np.all(np.isfinite(rw), axis=1)]
        if rw.shape[0] == 0:
            sources.append(
                WindSource(
                    name,
                    (None,) * 3,
                    (None,) * 3,
                    f"replica of the autopilot's drag fusion ({name})",
                    "the replica gives no wind on the second half (nothing fused: see replay's "
                    "warnings for why)",
                )
            )
            continue
        sources.append(
            WindSource(
                name,
                _triple([float(rw[:, 0].mean()), float(rw[:, 1].mean())]),
                _triple([_spread(rw[:, 0]), _spread(rw[:, 1])]),
                f"replica of the autopilot's drag fusion ({name}), mean of the second half",
            )
        )
        rc: list[str] = []
        fed_at_rate = any(c in log for c in ("drag_acc_x", "px4_drag_meas_x"))
        if acc_rate is not None and acc_rate < 50.0 and not fed_at_rate:
            # (a replica fed the firmware's own drag samples is not fed the log-rate values)
            rc.append(
                f"replica inputs: the accelerometer is logged at {acc_rate:.0f} Hz, not the "
                "filter-rate mean the firmware fuses"
            )
        if valid_bad:
            rc.append(valid_bad)
        for other in ("autopilot", "wso", "fitted"):
            causes[(name, other)] = list(rc)
    if valid_bad:
        for other in ("wso", "fitted"):
            causes.setdefault(("autopilot", other), []).append(valid_bad)
    span = _heading_span(log)
    if span is not None and span < 90.0:
        for other in ("wso", "autopilot", *replicas):
            causes.setdefault(("fitted", other), []).append(
                f"heading span {span:.0f} deg: the fitted wind and the accelerometer offset "
                "are poorly separated"
            )
    return sources, compare_winds(sources, causes)


def _rate(log: FlightLog) -> float | None:
    if len(log) < 2:
        return None
    dt = float(np.median(np.diff(log.t)))
    return 1.0 / dt if dt > 0 else None


def _invalid_mask(log: FlightLog) -> NDArray[np.bool_]:
    """Samples whose horizontal velocity the autopilot flags invalid or dead-reckoned."""
    cols = log.to_dict()
    bad = np.zeros(len(log), dtype=bool)
    for flag in ("valid_v_xy", "valid_xy"):
        if flag in cols:
            bad |= cols[flag] < 0.5
    if "dead_reckoning" in cols:
        bad |= cols["dead_reckoning"] > 0.5
    return bad


def _invalid_velocity(log: FlightLog) -> str | None:
    bad = _invalid_mask(log)
    n = int(bad.sum())
    if n == 0:
        return None
    return (
        f"invalid velocity: the autopilot flags {100 * n / len(log):.0f} % of the samples "
        "invalid or dead-reckoned"
    )


def _heading_span(log: FlightLog) -> float | None:
    if len(log) < 2:
        return None
    q = log.q
    yaw = np.unwrap(
        np.arctan2(
            2 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 2] ** 2 + q[:, 3] ** 2)
        )
    )
    return float(np.degrees(np.ptp(yaw)))
