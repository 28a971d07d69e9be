"""``analyse``: one recorded flight's every estimate, and the report sections they make
(``quadlog report LOG...``, ``quadlog view``): what the log's data allow, each section built or
named as missing with the reason.

Per log: the data (signals, rate, gaps, the selection timeline), the drag identification (D
with a constant wind, intervals, held-out fit, residuals), the wind (fitted, the WSO replayed
with a known D, the autopilot's own estimate), the observers (adaptive d_hat with setpoints,
the DO), the autopilot tuning (``quadlog tune``'s recommendation for the log's drag fusion,
and its replica run with the current and the recommended parameters) and the tracking error
(with setpoints). The science is identify's and replay's, asked through the same workflows as
the commands (:mod:`quadlog.workflows.identify` with the same :class:`IdentifyRequest`, the
gains rule of :func:`quadlog.workflows.replay.choose_gains`, the parameters of
:func:`quadlog.workflows.tune.log_parameters`), so a report and a command given the same
options give the same numbers; this module hands their results to
:mod:`quadlog.report.sections`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from quadlog.core.rotations import quat_to_rot
from quadlog.errors import QuadlogError
from quadlog.identify import IdentifyOptions
from quadlog.identify.fit import quadratic_term
from quadlog.identify.select import select_samples
from quadlog.model.flightlog import FlightLog
from quadlog.replay import ReplayResult, drag_fusion_replays, replay
from quadlog.replay.dragfusion import DragFusionRun
from quadlog.report.sections import (
    cross_check_section,
    data_section,
    identification_section,
    observers_section,
    tracking_section,
    tuning_section,
    wind_estimates_section,
)
from quadlog.workflows.crosscheck import CrossCheck, WindSource, cross_checks
from quadlog.workflows.identify import run_identify
from quadlog.workflows.replay import choose_gains
from quadlog.workflows.requests import IdentifyRequest
from quadlog.workflows.tune import choose_autopilot, log_parameters

if TYPE_CHECKING:
    from quadlog.report.sections.identification import Residuals
    from quadlog.report.sections.section import LogBlock, Section

__all__ = [
    "LogAnalysis",
    "analyse_log",
    "log_sections",
    "model_residuals",
    "report_blocks",
    "selection_timeline",
]


def selection_timeline(
    log: FlightLog, opt: IdentifyOptions | None = None
) -> dict[str, NDArray[np.bool_]]:
    """Per-sample masks of the selection stages identify applies: airborne (thrust or
    height alone), valid (airborne and not flagged invalid or dead-reckoned), used for the
    fit (the first part of the valid samples, the rest held out: ``opt.holdout``)."""
    opt = opt if opt is not None else IdentifyRequest().options()
    cols = log.to_dict()
    mass = opt.mass if opt.mass is not None else log.meta.mass
    keys: tuple[str, ...] = ("t", "p_z", "thrust", "thrust_normalized")
    basic = {k: cols[k] for k in keys if k in cols}
    air = select_samples(basic, mass).mask
    valid = select_samples(cols, mass, min_speed=opt.min_speed, windows=opt.windows).mask
    idx = np.flatnonzero(valid)
    used = np.zeros_like(valid)
    cut = int(idx.size * (1 - opt.holdout)) if opt.holdout > 0 else idx.size
    used[idx[:cut]] = True
    out = {"airborne": air, "valid": valid, "used for the fit": used}
    if cut < idx.size:
        out["held out"] = valid & ~used
    return out


def model_residuals(
    log: FlightLog, result: dict[str, Any]
) -> tuple[NDArray[np.float64], NDArray[np.float64], list[str]]:
    """``(airspeed, residual, axes)`` of identify's model on the horizontal body axes at every
    sample: ``u = R^T (v - w)``, ``r_a = acc_a - (-d_a u_a + b_a - c_a |u| u_a)`` (the
    equation of ``result['model']``, with the fitted wind, bias and quadratic term)."""
    axes = [a for a in (0, 1) if result["d"][a] is not None]
    w = result.get("wind")
    wind = np.zeros(3) if w is None or isinstance(w[0], list) else np.nan_to_num(np.array(w, float))
    b = result.get("bias")
    bias = np.zeros(3) if b is None or isinstance(b[0], list) else np.array(b, dtype=float)
    quad = result.get("quadratic") or {}
    u = np.einsum("nji,nj->ni", quat_to_rot(log.q), log.v - wind)
    acc = log.vec("acc")
    res = np.empty((log.t.shape[0], len(axes)))
    for k, a in enumerate(axes):
        model = -float(result["d"][a]) * u[:, a] + float(bias[a])
        c = quad.get(f"c{a + 1}")
        if c is not None:
            model -= float(c) * quadratic_term(u, a)
        res[:, k] = acc[:, a] - model
    return u[:, axes], res, ["xyz"[a] for a in axes]


def _replay_drag(
    log: FlightLog, drag: NDArray[np.float64] | None, result: dict[str, Any] | None
) -> tuple[NDArray[np.float64] | None, str]:
    """The D the WSO and DU + DO run with, and where it came from (or why there is none)."""
    if drag is not None:
        return drag, "D from --drag"
    if log.meta.true_d is not None:
        return np.asarray(log.meta.true_d, dtype=float), "D: the simulator's true D"
    if result is None:
        return None, "no D: it could not be identified from this log and no --drag was given"
    d = []
    for i in range(3):
        ci = result["d_ci95"][i]
        if result["d"][i] is not None and ci is not None and ci[0] > 0:
            d.append(float(result["d"][i]))
        elif i == 2:
            d.append(0.0)  # the paper's d3 = 0: vertical wind unobservable, said by the WSO
        else:
            return None, (
                f"no D for the WSO: d{i + 1} is not determined by this log (its 95 % interval "
                "is not above zero); give --drag vehicle.toml"
            )
    return np.array(d), "D identified from this log (d3 = 0 where not above zero)"


@dataclasses.dataclass
class LogAnalysis:
    """What the report and the viewer show of one recorded flight: the selection timeline,
    identify's result (its JSON dict) or why there is none, the model's residuals, and the
    replay of the observers (with the D it used) or why there is none."""

    timeline: dict[str, NDArray[np.bool_]]
    timeline_note: str | None
    identified: dict[str, Any] | None
    identify_why: str | None
    residuals: Residuals | None
    residual_axes: list[str]
    replayed: ReplayResult | None
    replay_why: str | None
    drag_note: str
    gains_note: str | None
    tuning: DragFusionRun | None = None  # the px4_drag replica, current and recommended
    tuning_why: str | None = None
    tuning_from: str | None = None  # where the current parameters came from
    # every wind estimate side by side, and the verdict per pair (quadlog.workflows.crosscheck)
    wind_sources: list[WindSource] = dataclasses.field(default_factory=list)
    wind_checks: list[CrossCheck] = dataclasses.field(default_factory=list)
    wso_d: NDArray[np.float64] | None = None

    def to_dict(self) -> dict[str, object]:
        """The analysis as JSON (``quadlog analyse --json``): identify's answer, the replay's
        summary, the replica's, and the cross-checks of every wind."""
        rep = self.replayed.to_dict() if self.replayed is not None else None
        return {
            "identify": self.identified,
            "identify_why": self.identify_why,
            "replay": rep,
            "replay_why": self.replay_why,
            "wso_d": None if self.wso_d is None else [float(x) for x in self.wso_d],
            "drag_note": self.drag_note,
            "gains_note": self.gains_note,
            "replica": None if self.tuning is None else self.tuning.estimate.to_dict(),
            "replica_why": self.tuning_why,
            "replica_parameters_from": self.tuning_from,
            "winds": [w.to_dict() for w in self.wind_sources],
            "cross_checks": [c.to_dict() for c in self.wind_checks],
        }

    def extra_columns(self) -> dict[str, NDArray[np.float64]]:
        """Per-sample columns a recording adds to the log: the replay's (``v_w_hat_*``,
        ``d_hat_*``, ``dist_hat_*``), the fitted constant wind (``wind_fit_*``) and the
        residual specific force on the horizontal body axes (``residual_acc_*``, m/s^2)."""
        cols: dict[str, NDArray[np.float64]] = {}
        if self.replayed is not None:
            cols.update(self.replayed.columns)
        if self.tuning is not None:  # v_w_hat_px4_drag_{x,y}, ..._recommended_{x,y}, ...
            cols.update(self.tuning.columns)
        if self.residuals is None:
            return cols
        n = int(self.residuals["t"].shape[0])
        w = (self.identified or {}).get("wind")
        if w is not None and not isinstance(w[0], list):
            for c, v in zip("xyz", w, strict=True):
                if v is not None:
                    cols[f"wind_fit_{c}"] = np.full(n, float(v))
        for k, c in enumerate(self.residual_axes):
            cols[f"residual_acc_{c}"] = self.residuals["residual"][:, k]
        return cols


TUNED = "px4_drag"  # the replica the report tunes by default: PX4's


def tuned_replica(log: FlightLog) -> tuple[str, str]:
    """The drag-fusion replica the report runs on ``log`` and its autopilot, as ``quadlog tune``
    chooses it (:func:`quadlog.workflows.tune.choose_autopilot`): the log's own autopilot,
    PX4's for a log no autopilot wrote."""
    if choose_autopilot([log], None) == "ardupilot":
        return "ardupilot_drag", "ardupilot"
    return TUNED, "px4"


def _tuning(
    log: FlightLog,
    params: Mapping[str, float] | None,
    rep: ReplayResult | None,
    air_density: float | None,
) -> tuple[DragFusionRun | None, str | None, str | None]:
    where = "given"
    name, autopilot = tuned_replica(log)
    if params is None:
        found, where = log_parameters(log, autopilot)
        if found is None:
            return None, where, None
        if not found:
            dflt = (
                "PX4 EKF2's defaults (params_drag.yaml)"
                if autopilot == "px4"
                else "ArduPilot EKF3's defaults (AP_NavEKF3.cpp)"
            )
            where = (
                f"{where}: the current run uses {dflt}; "
                "quadlog tune LOG --params FILE reads a vehicle's own"
            )
        params = found
    if not log.has("acc"):
        return None, "the drag-fusion replica needs the accelerometer (acc_x, acc_y)", where
    wso = None
    if rep is not None and "v_w_hat_x" in rep.columns:
        wso = np.stack([rep.columns["v_w_hat_x"], rep.columns["v_w_hat_y"]], axis=1)
    try:
        run = drag_fusion_replays(log, name, params, air_density=air_density, wso=wso)
    except QuadlogError as err:
        return None, f"no drag-fusion replica: {err}", where
    return run, None, where


def no_autopilot_wind(log: FlightLog) -> str:
    """Why ``log`` gives no autopilot wind to compare with: the profile's reason where it left
    the logged wind out (an ArduPilot EKF that does not estimate it keeps it at exactly 0)."""
    aw = (log.meta.extra.get("ardupilot") or {}).get("autopilot_wind")
    if isinstance(aw, Mapping) and aw.get("status") == "not estimated by the autopilot":
        return (
            f"the autopilot's logged wind is not estimated by the autopilot ({aw.get('reason')}):"
            " not a reference"
        )
    return "no autopilot wind estimate in this log"


def analyse_log(
    log: FlightLog,
    drag: NDArray[np.float64] | None = None,
    params: Mapping[str, float] | None = None,
    air_density: float | None = None,
    identify: IdentifyRequest | None = None,
) -> LogAnalysis:
    """Identify D (as ``quadlog identify`` does with ``identify``, its defaults by default),
    replay the observers and the autopilot's drag
    fusion (with ``params``, by default the ULog's own, and with the recommended ones) over one
    recorded flight; every step that the log's data do not allow gives its reason instead."""
    request = identify if identify is not None else IdentifyRequest()
    timeline: dict[str, NDArray[np.bool_]] = {}
    note = None
    try:
        timeline = selection_timeline(log, request.options())
    except (QuadlogError, KeyError) as err:
        note = f"no selection timeline: {err}"
    result: dict[str, Any] | None = None
    why = None
    residuals: Residuals | None = None
    axes_names: list[str] = []
    try:
        result = run_identify([log], request).to_dict()
    except QuadlogError as err:
        why = str(err)
    if result is not None and timeline:
        airspeed, res, axes_names = model_residuals(log, result)
        if axes_names:
            residuals = {
                "t": log.t,
                "airspeed": airspeed,
                "residual": res,
                "used": timeline["used for the fit"],
            }
    dd, d_note = _replay_drag(log, drag, result)
    estimators = ["adaptive", "do"] + (["du_do", "wso"] if dd is not None else [])
    gains, gains_note = choose_gains(log)
    rep = None
    rep_why = None
    try:
        rep = replay(
            log,
            dd if dd is not None else np.zeros(3),  # the adaptive law and the DO use no D
            gains,
            estimators=estimators,
            methods=[],
        )
    except QuadlogError as err:
        rep_why = f"no replay: {err}"
    tun, tun_why, tun_from = _tuning(log, params, rep, air_density)
    # the cross-checks compare a fitted wind: identify's with the request's options and --wind
    fitted, fitted_why = result, why
    if not request.wind:
        fitted, fitted_why = None, None
        try:
            fitted = run_identify([log], dataclasses.replace(request, wind=True)).to_dict()
        except QuadlogError as err:
            fitted_why = str(err)
    replicas: dict[str, Mapping[str, NDArray[np.float64]]] = {}
    refused: dict[str, str] = {}  # a replica replay refused gives no wind here either
    if tun is not None:
        tuned = tuned_replica(log)[0]
        replicas = {tuned: tun.columns, f"{tuned}_recommended": tun.columns}
        if tun.estimate.refused is not None:
            refused[tuned] = tun.estimate.refused
        rec = tun.estimate.recommended
        if rec is not None and rec.estimate.refused is not None:
            refused[f"{tuned}_recommended"] = rec.estimate.refused
    wso_summary = None
    if rep is not None:
        wso_summary = rep.to_dict().get("estimators", {}).get("wso")
    sources, checks = cross_checks(
        log,
        fitted,
        fitted_why,
        rep.columns if rep is not None else None,
        wso_summary,
        dd,
        replicas,
        refused,
    )
    return LogAnalysis(
        timeline,
        note,
        result,
        why,
        residuals,
        axes_names,
        rep,
        rep_why,
        d_note,
        gains_note,
        tun,
        tun_why,
        tun_from,
        sources,
        checks,
        dd,
    )


def log_sections(
    log: FlightLog,
    drag: NDArray[np.float64] | None = None,
    identify: IdentifyRequest | None = None,
) -> list[Section]:
    """The sections of one log, each built or ``{"heading", "missing": reason}``."""
    an = analyse_log(log, drag, identify=identify)
    rep, result = an.replayed, an.identified
    sections = [
        data_section(log, an.timeline, [an.timeline_note] if an.timeline_note else []),
        identification_section(result, an.identify_why, an.residuals, an.residual_axes),
    ]
    summ = rep.to_dict() if rep is not None else None
    wso_summary = (summ or {}).get("estimators", {}).get("wso")
    wso_xyz = (
        np.stack([rep.columns[f"v_w_hat_{c}"] for c in "xyz"], axis=1)
        if rep is not None and "v_w_hat_x" in rep.columns
        else None
    )
    auto = log.vec("px4_wind", ("x", "y")) if "px4_wind_x" in log else None
    reasons = []
    if wso_xyz is None:
        reasons.append("WSO: " + (an.replay_why or an.drag_note))
    else:
        reasons.append(an.drag_note)
    if auto is None:
        reasons.append(no_autopilot_wind(log))
    sections.append(wind_estimates_section(log.t, result, wso_xyz, wso_summary, auto, reasons))
    sections.append(cross_check_section(an.wind_sources, an.wind_checks))
    obs_notes = [n for n in (an.gains_note, *(summ or {}).get("warnings", [])) if n]
    sections.append(
        observers_section(
            rep.t if rep is not None else None,
            rep.columns if rep is not None else None,
            obs_notes,
            an.replay_why,
        )
    )
    sections.append(_tuning_section(log, an, auto))
    sections.append(tracking_section(log))
    return sections


def _tuning_section(
    log: FlightLog, an: LogAnalysis, auto: NDArray[np.float64] | None
) -> Section:
    if an.tuning is None:
        return tuning_section(None, reason=an.tuning_why)
    cols = an.tuning.columns
    wso = None
    if an.replayed is not None and "v_w_hat_x" in an.replayed.columns:
        wso = np.stack([an.replayed.columns["v_w_hat_x"], an.replayed.columns["v_w_hat_y"]], 1)
    notes = [f"current parameters: {an.tuning_from}"]
    if auto is None and "ardupilot" in log.meta.extra:
        notes.append(no_autopilot_wind(log))
    notes += [w for w in an.tuning.warnings if "no recommended run" not in w]
    return tuning_section(
        an.tuning.estimate.to_dict(),
        log.t,
        cols,
        name=tuned_replica(log)[0],
        autopilot=auto,
        wso=wso,
        notes=notes,
    )


def report_blocks(
    logs: Sequence[FlightLog],
    drag: NDArray[np.float64] | None = None,
    identify: IdentifyRequest | None = None,
) -> list[LogBlock]:
    """One block per log: ``{"log": source, "sections": [...]}``."""
    return [{"log": lg.source, "sections": log_sections(lg, drag, identify)} for lg in logs]
