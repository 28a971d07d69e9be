"""Fleet science on recorded flights: one row per log (errors as rows), the drift check per
vehicle, the fleet table (``fleet.parquet``) and the globbing that finds the logs.

:func:`run_batch_identify` maps :func:`identify_one` over the logs with
:func:`quadlog.pipeline.executor.map_jobs`, one Dask task per log when a client is given.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadlog.errors import QuadlogError
from quadlog.model.fleet import DriftFlag, FleetRow, d_of
from quadlog.pipeline.executor import BatchError, map_jobs

__all__ = [
    "FAMILY_KEYS",
    "check_identify_spec",
    "drift_check",
    "find_logs",
    "identify_one",
    "read_fleet",
    "run_batch_identify",
    "run_identify",
    "write_fleet",
]

FAMILY_KEYS = ("known_wind", "drag", "wind_window")
"""The keys of an identify spec that choose the drag-model family's path (calibration with
known winds, or the wind with a calibrated model) beside :class:`IdentifyOptions`' fields."""


def _plan(spec: dict[str, Any], n_validate: int = 0) -> tuple[str, Any, Any, Any]:
    """``(kind, options, known winds or the held model, wind window)`` of a spec, every
    combination and the calibrated file checked (:func:`run_identify`)."""
    import dataclasses

    from quadlog.errors import InvalidValueError
    from quadlog.identify import options_from_dict

    spec = dict(spec)
    known = [tuple(float(x) for x in w) for w in spec.pop("known_wind", None) or []]
    drag = spec.pop("drag", None)
    wind_window = spec.pop("wind_window", None)
    if wind_window is not None and (
        isinstance(wind_window, bool)
        or not isinstance(wind_window, int | float)
        or not wind_window > 0
    ):
        raise InvalidValueError(
            "--wind-window", f"must be a positive number of seconds, got {wind_window!r}"
        )
    if any(len(w) != 3 for w in known):
        raise InvalidValueError("--known-wind", "each known wind is X,Y,Z in m/s (NED)")
    model = spec.get("model")
    if drag is None and not known and model not in ("rotor", "auto"):
        if wind_window is not None:
            raise InvalidValueError("--wind-window", "needs --drag vehicle.toml and --wind")
        if spec.get("thrust_map", "scale") != "scale":
            raise InvalidValueError(
                "--thrust-map", "a calibration option: needs --known-wind X,Y,Z"
            )
        return "drag", options_from_dict({**spec, "model": model or "linear"}), None, None
    opts = options_from_dict({**spec, "model": model or ("linear" if drag is None else "auto")})
    if n_validate or not opts.bias or opts.loss != "l2" or opts.nonneg:
        raise InvalidValueError(
            "--known-wind/--drag",
            "not combined with --validate, --export, --no-bias, --loss or --nonneg",
        )
    if drag is not None and known:
        raise InvalidValueError("--drag/--known-wind", "give one of them, not both")
    if drag is None and not known:
        raise InvalidValueError(
            f"--model {opts.model}", "needs --known-wind X,Y,Z (0,0,0 for calm or indoor flights)"
        )
    if drag is None:
        if wind_window is not None:
            raise InvalidValueError("--wind-window", "needs --drag vehicle.toml and --wind")
        if opts.wind:
            raise InvalidValueError("--wind", "with --known-wind the wind is held, not fitted")
        return "calibration", opts, known, None
    from quadlog.identify.dragfile import read_drag_model

    if not opts.wind:
        raise InvalidValueError("--drag", "with identify it fits the wind: add --wind")
    form = opts.model if opts.model != "auto" else None
    mdl, thr_in, m_file, _ = read_drag_model(drag, form)
    if not mdl.theta_names:
        raise InvalidValueError(
            str(drag),
            "an old drag file (no offsets, no covariance): calibrate with --known-wind "
            "-o vehicle.toml first",
        )
    if opts.mass is None and m_file is not None:
        opts = dataclasses.replace(opts, mass=m_file)
    return "model_wind", opts, (mdl, str(drag), thr_in), wind_window


def check_identify_spec(spec: dict[str, Any]) -> None:
    """Raise what :func:`run_identify` would raise for ``spec`` before any log is read (bad
    bounds, a bad combination, a vehicle.toml that is not one): one error for a batch, not
    one per log."""
    _plan(spec)


def run_identify(
    flights: Sequence[Any], spec: dict[str, Any], validate: Sequence[Any] = ()
) -> tuple[str, Any]:
    """The computation of ``quadlog identify``, ``batch identify`` (one log at a time) and a
    pipeline's ``[logs]`` stage alike, from one spec of plain values (``identify_spec``'s:
    :class:`quadlog.identify.IdentifyOptions`' fields, plus ``known_wind``, a list of
    ``[x, y, z]`` m/s NED held during a calibration, once for all logs or once per log;
    ``drag``, a calibrated ``vehicle.toml`` whose model is held while the wind is fitted; and
    ``wind_window``, s, one wind per window with ``drag``).

    Returns ``(kind, result)``: ``("drag", IdentifyResult)`` for the paper's D (linear or
    quadratic, optional wind), ``("calibration", Calibration)`` with known winds (or ``--model
    rotor|auto``, which need them), ``("model_wind", ModelWind)`` with ``drag``. Bad
    combinations are an :class:`~quadlog.errors.InvalidValueError` naming the options."""
    from quadlog.identify import identify
    from quadlog.identify.calibrate import calibrate, wind_with_model

    kind, opts, what, window = _plan(spec, len(validate))
    if kind == "drag":
        return kind, identify(flights, opts, validate)
    if kind == "calibration":
        return kind, calibrate(flights, opts, what)
    mdl, name, thr_in = what
    return kind, wind_with_model(flights, opts, mdl, name, thr_in, window)


def identify_one(
    path: str,
    options: dict[str, Any],
    mass: float | None,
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
    from quadlog.identify import options_from_dict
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
        lg = open_log(path, tmap, mass, cache=False)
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
        kind, r = run_identify([lg], {**options, "mass": mass})
        row.update(_row_of(kind, r.to_dict()))
    except Exception as err:
        row["error"] = _error_text(err)
        if reader:  # what the reader saw may be why (a truncated file: too few samples)
            row["warnings"] = " | ".join(reader)
        return row
    if replay_gains is not None:
        bounds = options_from_dict(
            {k: v for k, v in options.items() if k not in FAMILY_KEYS}
        ).plausibility
        d = [row.get("d1"), row.get("d2"), row.get("d3")]
        row.update(_replay_wso(lg, d, replay_gains, mass, bounds))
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


def _error_text(err: Exception) -> str:
    """A row's error: quadlog's own message for bad input, else marked as an internal error
    (a row, not a crash: the other logs finish)."""
    if isinstance(err, QuadlogError):
        return str(err)
    return f"internal error: {type(err).__name__}: {err}"


def _replay_wso(
    lg: Any, d: list[float | None], gains: str, mass: float | None, bounds: Any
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
        out["replay_error"] = _error_text(err)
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


def find_logs(patterns: Sequence[str], base: Path) -> list[str]:
    """The logs that ``patterns`` name (files, or glob patterns relative to ``base``), as
    absolute paths (workers elsewhere read them), each once where patterns overlap. A glob
    keeps files and rosbag2 bag directories; a pattern that matches no log, a named file that
    does not exist, or a directory that is not a bag raises :class:`BatchError` naming it."""
    import glob
    import os

    from quadlog.io.detect import detect_format

    def is_bag(p: str) -> bool:
        try:
            return detect_format(p) == "rosbag2"
        except QuadlogError:
            return False

    out: list[str] = []
    seen: set[str] = set()
    for pat in patterns:
        rel = not Path(pat).is_absolute()
        if any(ch in pat for ch in "*?["):
            full = f"{glob.escape(str(base))}/{pat}" if rel else pat
            hits = [h for h in sorted(glob.glob(full)) if Path(h).is_file() or is_bag(h)]
            if not hits:
                raise BatchError(pat, "the pattern matches no log file")
        else:
            full = str(base / pat) if rel else pat
            if Path(full).is_dir() and not is_bag(full):
                raise BatchError(pat, "is a directory, not a rosbag2 bag")
            if not Path(full).exists():
                raise BatchError(pat, "no such file")
            hits = [full]
        for h in map(os.path.normpath, map(os.path.abspath, hits)):
            if h not in seen:
                seen.add(h)
                out.append(h)
    return out


def run_batch_identify(
    paths: Sequence[str],
    options: dict[str, Any] | None = None,
    mass: float | None = None,
    client: Any = None,
    *,
    topic_map: str | None = None,
    replay_gains: str | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    vehicle: str | None = None,
) -> list[FleetRow]:
    """Rows in the order of ``paths``; on Dask when a client is given, one task per log (a log
    that takes down every worker that reads it becomes a row with that error). ``vehicle``
    names the vehicle of every log (else each log says, see :func:`identify_one`)."""
    opts = dict(options or {})
    jobs = [(p, opts, mass, topic_map, replay_gains, vehicle) for p in paths]
    return map_jobs(
        client,
        identify_one,
        jobs,
        progress or (lambda _s, _i, _n: None),
        "logs",
        per_task=1,  # one task per log: a log that takes its worker down costs only its row
        lost=_lost_row,
    )


def _lost_row(job: tuple[Any, ...]) -> FleetRow:
    return FleetRow(
        log=str(job[0]),
        vehicle=job[5] if len(job) > 5 else None,
        start_time_ns=None,
        error="every worker that read this log died (4 in a row): it needs more memory "
        "than a worker has, or it crashes the reader",
    )


def drift_check(rows: Sequence[FleetRow], z: float = 3.0) -> list[DriftFlag]:
    """Per vehicle, in time order: a flight whose d1 or d2 leaves the interval of the vehicle's
    pooled estimate from the earlier flights by more than ``z`` combined standard errors.

    Only flights of one known vehicle are compared (a row without a vehicle joins none), and
    only flights with a start time (the log's own clock), in that order: "earlier" needs a
    clock. A vehicle's flights without one are listed, not checked."""
    out: list[DriftFlag] = []
    ok = [
        r
        for r in rows
        if r.get("error") is None
        and r.get("vehicle") is not None
        and (r.get("d1") is not None or r.get("d2") is not None)
    ]
    for veh in sorted({str(r.get("vehicle")) for r in ok}):
        mine = [r for r in ok if str(r.get("vehicle")) == veh]
        for r in mine:
            if not r.get("start_time_ns"):
                out.append(
                    DriftFlag(
                        veh, r["log"], False, "not checked: the log has no start time, so no order"
                    )
                )
        flights = sorted(
            (r for r in mine if r.get("start_time_ns")),
            key=lambda r: (int(r.get("start_time_ns") or 0), r["log"]),
        )
        for k in range(1, len(flights)):
            cur = flights[k]
            prev = flights[:k]
            flags = []
            for name in ("d1", "d2"):
                v, lo, hi = d_of(cur, name)
                prev_n = [d_of(p, name) for p in prev if d_of(p, name)[0] is not None]
                if v is None or lo is None or hi is None or not prev_n:
                    continue  # not determined on this flight or on every earlier one
                sd = [(float(ph or 0.0) - float(pl or 0.0)) / 3.92 for _, pl, ph in prev_n]
                w = np.array([1 / max(x, 1e-9) ** 2 for x in sd])
                pooled = float(np.sum(w * np.array([pv for pv, _, _ in prev_n])) / w.sum())
                se_pool = float(1 / np.sqrt(w.sum()))
                se_cur = (hi - lo) / 3.92
                score = (v - pooled) / float(np.hypot(se_pool, se_cur))
                if abs(score) > z:
                    flags.append(f"{name} {v:.3f} vs {pooled:.3f} before (z = {score:+.1f})")
            out.append(DriftFlag(veh, cur["log"], bool(flags), "; ".join(flags)))
    return out


def write_fleet(rows: Sequence[FleetRow], path: Path) -> None:
    """``fleet.parquet``: one row per log (errors included), written atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from quadlog.io.atomic import atomic_output

    cols = sorted({k for r in rows for k in r}, key=lambda k: (k != "log", k))
    table = pa.table({c: [r.get(c) for r in rows] for c in cols})
    with atomic_output(path) as tmp:
        pq.write_table(table, tmp)


def read_fleet(path: str | Path) -> list[FleetRow]:
    """The rows of a ``fleet.parquet`` (from :func:`write_fleet`); a file that is not one
    raises :class:`quadlog.io.errors.LogReadError` naming it."""
    import pyarrow.parquet as pq

    from quadlog.io.errors import LogReadError

    try:
        rows: list[FleetRow] = pq.read_table(str(path)).to_pylist()
    except (OSError, ValueError) as err:
        raise LogReadError(str(path), f"not a fleet table: {err}") from None
    return rows
