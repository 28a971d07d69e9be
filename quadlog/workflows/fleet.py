"""One row of a fleet table per recorded flight (``quadlog batch identify``, a pipeline's
``[logs]`` stage): the identify workflow on one log, with the same request and so the same
numbers as ``quadlog identify``, and with ``replay_gains`` the WSO's wind beside it; an error
is a row, not a crash (:mod:`quadlog.pipeline.fleet` maps it over the logs on Dask)."""

from __future__ import annotations

from typing import Any

from quadlog.errors import QuadlogError
from quadlog.identify import Plausibility
from quadlog.model.fleet import FleetRow
from quadlog.model.flightlog import FlightLog
from quadlog.workflows.identify import run_identify
from quadlog.workflows.logs import check_map_applies
from quadlog.workflows.requests import IdentifyRequest

__all__ = ["error_text", "identify_row"]


def identify_row(
    path: str,
    request: IdentifyRequest,
    topic_map: str | None = None,
    replay_gains: str | None = None,
    vehicle: str | None = None,
) -> FleetRow:
    """One row: D with intervals, wind, fit quality and warnings, or the error of this log.

    ``vehicle`` and ``start_time_ns`` say which vehicle flew and when, from the log itself
    (a ULog's flight controller and airframe and its GPS time, a topic map's ``[vehicle]
    name``, quadlog's own metadata, a ROS log's clock), or ``vehicle`` from the caller (the
    ``--vehicle`` option wins); None where the log does not say (such a row joins no drift
    check). ``vehicle_source`` and ``start_time_source`` say where each came from.

    With ``replay_gains`` (a bundled vehicle's name, or a gains TOML file) the flight is also
    replayed through the wind speed observer with the D just identified, and the WSO's mean
    wind over the last 5 s is added (``wso_wind_*``; None on an axis the flight cannot
    observe), with ``wso_unsettled_fraction``, the part of a constant wind the observer's
    start-up transient still hides from that mean, and the replay's warnings. A replay that
    fails leaves the identification and says why in ``replay_error``.
    """
    from quadlog.io.ingest import open_log
    from quadlog.io.profiles import load_map

    row = FleetRow(
        log=path,
        vehicle=vehicle,
        start_time_ns=None,
        error=None,
        vehicle_source="--vehicle" if vehicle is not None else None,
        start_time_source=None,
    )
    reader: list[str] = []
    try:
        tmap = load_map(topic_map) if topic_map is not None else None
        check_map_applies(path, topic_map)
        lg = open_log(path, tmap, request.mass, cache=False)
        reader = [str(w) for w in lg.meta.extra.get("reader_warnings") or []]
        if vehicle is None and lg.meta.vehicle:
            row["vehicle"] = lg.meta.vehicle
            fmt = lg.meta.extra.get("format")
            row["vehicle_source"] = (
                "ULog sys_uuid and SYS_AUTOSTART"
                if fmt == "ulog"
                else "topic map [vehicle] name"
                if tmap is not None and tmap.vehicle_name
                else "log metadata"
            )
        clock = lg.meta.extra.get("start_time_source")
        if lg.meta.start_time_ns > 0:
            row["start_time_ns"] = int(lg.meta.start_time_ns)
            row["start_time_source"] = str(clock or "the log's clock")
        else:
            row["start_time_source"] = str(clock or "none: the log has no clock time")
        r = run_identify([lg], request)
        row.update(_row_of(request.kind, r.to_dict()))
    except Exception as err:
        row["error"] = error_text(err)
        if reader:  # what the reader saw may be why (a truncated file: too few samples)
            row["warnings"] = " | ".join(reader)
        return row
    if replay_gains is not None:
        d = [row.get("d1"), row.get("d2"), row.get("d3")]
        row.update(_replay_wso(lg, d, replay_gains, request.mass, request.plausibility))
    return row


def _row_of(kind: str, d: dict[str, Any]) -> FleetRow:
    """A fleet row's numbers from identify's JSON (the published contract) of either kind:
    the paper's D (with its ``raw`` figures and ``not_determined``), a calibration (d, c and
    the known wind) or the wind with a calibrated model (the held d and c, the fitted wind with
    its interval)."""
    model = d["model"]
    raw = d.get("raw") or {}
    dd = list(d["d"])
    cis = list(d.get("d_ci95") or [None] * 3)
    raw_d = list(raw["d"]) if "d" in raw else dd

    def lo(i: int) -> float | None:
        return None if cis[i] is None else cis[i][0]

    def hi(i: int) -> float | None:
        return None if cis[i] is None else cis[i][1]

    c = d.get("c") or (d.get("quadratic") and [d["quadratic"].get(f"c{i}") for i in (1, 2, 3)])
    w = d["wind"] if kind != "calibration" else None
    w_raw = raw.get("wind") if kind == "drag" else w
    why = d.get("not_determined") or {}
    if kind == "model_wind":
        win = d["windows"] if isinstance(d["windows"][0], dict) else d["windows"][0]
        w_raw = win[0]["raw"]["wind"] if len(win) == 1 else None
        if len(win) > 1:  # one wind per window: the row holds none (the JSON has them)
            w = None
        why = {f"wind t {x['t'][0]:.1f}-{x['t'][1]:.1f} s": x["not_determined"] for x in win}
        why = {k: v for k, v in why.items() if v}
    wv = [None, None, None] if w is None or isinstance(w[0], list) else list(w)
    wr = [None, None, None] if w_raw is None else list(w_raw)
    r2 = d.get("r2") or []
    return FleetRow(
        kind=kind,
        model_form=model.get("form", model.get("kind")),
        d1=dd[0],
        d2=dd[1],
        d3=dd[2],
        d1_lo=lo(0),
        d1_hi=hi(0),
        d2_lo=lo(1),
        d2_hi=hi(1),
        d3_lo=lo(2),
        d3_hi=hi(2),
        raw_d1=raw_d[0],
        raw_d2=raw_d[1],
        raw_d3=raw_d[2],
        c1=None if not c else c[0],
        c2=None if not c else c[1],
        wind_x=wv[0],
        wind_y=wv[1],
        wind_z=wv[2],
        raw_wind_x=wr[0],
        raw_wind_y=wr[1],
        raw_wind_z=wr[2],
        not_determined=" | ".join(f"{k}: {v}" for k, v in why.items()),
        known_wind=None
        if kind != "calibration" or d.get("known_wind") is None
        else str(d["known_wind"]),
        axes="".join(model["axes"]),
        r2_x=r2[0] if len(r2) > 0 and kind != "model_wind" else None,
        r2_y=r2[1] if len(r2) > 1 and kind != "model_wind" else None,
        n_samples=d["n_samples"],
        warnings=" | ".join(d["warnings"]),
    )


def error_text(err: Exception) -> str:
    """A row's error: quadlog's own message for bad input, else marked as an internal error
    (a row, not a crash: the other logs finish)."""
    if isinstance(err, QuadlogError):
        return str(err)
    return f"internal error: {type(err).__name__}: {err}"


def _replay_wso(
    lg: FlightLog, d: list[float | None], gains: str, mass: float | None, bounds: Plausibility
) -> FleetRow:
    """The WSO's wind with the flight's D; a component beyond the physical bounds of
    ``bounds`` (a :class:`quadlog.identify.Plausibility`) is None, its figure in
    ``raw_wso_wind_*`` and the reason in ``wso_not_determined``."""
    from quadlog.identify.plausible import wind_undetermined
    from quadlog.replay import gains_from_spec, replay

    out = FleetRow(
        wso_wind_x=None,
        wso_wind_y=None,
        wso_wind_z=None,
        raw_wso_wind_x=None,
        raw_wso_wind_y=None,
        raw_wso_wind_z=None,
        wso_not_determined="",
        replay_error=None,
        wso_unsettled_fraction=None,
        replay_thrust_source=None,
        replay_warnings="",
    )
    if d[0] is None or d[1] is None:
        out["replay_error"] = "no D identified in x and y: the WSO needs it"
        return out
    try:
        res = replay(
            lg,
            [d[0], d[1], d[2] or 0.0],
            gains_from_spec(gains),
            mass=mass,
            estimators=["wso"],
            methods=[],
        )
    except Exception as err:
        out["replay_error"] = error_text(err)
        return out
    wso = res.summary.wso
    if wso is None:
        out["replay_error"] = "; ".join(res.summary.warnings) or "the WSO could not run"
        return out
    # the observer's own figures (replay leaves out what its default bounds refuse): the
    # row applies this batch's bounds
    w = [
        float(x) if ok else None
        for x, ok in zip(wso.v_w_hat_mean_last5s_raw, wso.observable.world, strict=True)
    ]
    why = wind_undetermined(w, [None, None, None], [None, None, None], bounds)
    kept = [w[j] if why[j] is None else None for j in range(3)]
    out["raw_wso_wind_x"], out["raw_wso_wind_y"], out["raw_wso_wind_z"] = w
    out["wso_wind_x"], out["wso_wind_y"], out["wso_wind_z"] = kept
    out["wso_not_determined"] = " | ".join(
        f"wso_wind_{c}: {r}" for c, r, x in zip("xyz", why, w, strict=True) if r and x is not None
    )
    out["wso_unsettled_fraction"] = wso.unsettled_fraction
    out["replay_thrust_source"] = res.summary.thrust_source
    out["replay_warnings"] = " | ".join(res.summary.warnings)
    return out
