"""rerun recordings of flights: 3-D paths, the vehicle with its body axes, drag and wind arrows,
error and estimator time series, several methods side by side on one timeline, a blueprint.

Entity layout (one subtree per log, named by its method or file):
``world/<name>/desired`` and ``world/<name>/actual`` (line strips), ``world/<name>/vehicle``
(transform with body axes), ``world/<name>/vehicle/drag`` and ``.../wind`` (arrows, world
frame), ``plots/error/<name>/{x,y,z}``, ``plots/d_hat/<name>/{1,2,3}``,
``plots/wind/<name>/{x,y,z}`` (a replay's WSO), ``plots/wind/<name>/autopilot_{x,y}`` (the
autopilot's own estimate, with the arrows ``world/<name>/autopilot_wind`` and
``world/<name>/wso_wind``), ``plots/wind/<name>/px4_drag_{x,y}`` and
``.../px4_drag_recommended_{x,y}`` (the replica of the autopilot's drag fusion with the log's
and with the recommended parameters; ``ardupilot_drag`` likewise),
``plots/wind/<name>/fitted_{x,y,z}`` (the constant wind fitted with D) and
``plots/wind/<name>/true_{x,y,z}``, ``plots/residual/<name>/{x,y}`` (the drag model's residual
specific force, body axes). Timeline ``time`` (seconds of flight). Positions are NED as
everywhere in quadlog (the 3-D view's up is -z).
"""

from __future__ import annotations

import os
import shutil
import sys
import sysconfig
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from quadlog.errors import InvalidValueError
from quadlog.model.flightlog import FlightLog

if TYPE_CHECKING:
    import rerun as rr

__all__ = ["find_viewer", "has_display", "record_flights", "viewer_or_error"]

_MAX_POSES = 2000  # vehicle poses and arrows per flight (the series keep every sample)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name) or "log"


def find_viewer() -> Path | None:
    """The rerun viewer executable: the one installed beside this interpreter (the venv's own
    ``bin/``, found without an activated venv), then the interpreter's scripts directory, then
    ``PATH``. None: no viewer installed."""
    exe = "rerun.exe" if sys.platform == "win32" else "rerun"
    dirs = [Path(sys.executable).parent]
    scripts = sysconfig.get_path("scripts")
    if scripts:
        dirs.append(Path(scripts))
    for d in dirs:
        cand = d / exe
        if cand.is_file() and os.access(cand, os.X_OK):
            return cand
    found = shutil.which("rerun")
    return Path(found) if found else None


def has_display() -> bool:
    """Whether a window can open: on Linux and the BSDs an X11 or Wayland display is set."""
    if sys.platform in ("win32", "darwin"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_or_error() -> Path:
    """The viewer to spawn, or a user error (one line) when there is no display or no viewer."""
    if not has_display():
        raise InvalidValueError(
            "quadlog view",
            "no display to open the viewer on (neither DISPLAY nor WAYLAND_DISPLAY is set): "
            "write a recording with --save FILE.rrd and open it where there is a screen",
        )
    viewer = find_viewer()
    if viewer is None:
        raise InvalidValueError(
            "quadlog view",
            f"no rerun viewer beside {sys.executable} nor on PATH: install rerun-sdk into this "
            "environment, or write a recording with --save FILE.rrd",
        )
    return viewer


def record_flights(
    flights: Mapping[str, FlightLog],
    save: str | Path | None = None,
    spawn: bool = False,
    extras: Mapping[str, Mapping[str, NDArray[np.float64]]] | None = None,
) -> rr.RecordingStream:
    """Log ``flights`` (name -> FlightLog) to a rerun recording; save to ``save`` (.rrd) or
    spawn the viewer (:func:`find_viewer`; a user error without a display or a viewer).
    ``extras`` (name -> columns on the log's time base): series that are undefined on some
    samples (NaN), such as a drag-fusion replica outside the flight, shown with their gaps.
    Returns the RecordingStream."""
    import rerun as rr
    import rerun.blueprint as rrb

    rec = rr.RecordingStream("quadlog")
    if save is not None:
        rec.save(str(save))
    elif spawn:
        rr.spawn(executable_path=str(viewer_or_error()), recording=rec)
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
    names = []
    for raw_name, lg in flights.items():
        name = _safe(raw_name)
        names.append(name)
        t = lg.t
        p = lg.vec("p_true") if "p_true_x" in lg else lg.p
        q = lg.vec("q_true", ("w", "x", "y", "z")) if "q_true_w" in lg else lg.q
        if lg.has("p_d"):
            rec.log(
                f"world/{name}/desired",
                rr.LineStrips3D([lg.vec("p_d")], colors=[[120, 120, 120]]),
                static=True,
            )
        rec.log(f"world/{name}/actual", rr.LineStrips3D([p]), static=True)
        step = max(1, t.shape[0] // _MAX_POSES)
        idx = np.arange(0, t.shape[0], step)
        times = rr.TimeColumn("time", duration=t[idx])
        rec.send_columns(
            f"world/{name}/vehicle",
            indexes=[times],
            columns=rr.Transform3D.columns(
                translation=p[idx],
                quaternion=q[idx][:, [1, 2, 3, 0]],  # rerun: x, y, z, w
            ),
        )
        rec.log(f"world/{name}/vehicle", rr.TransformAxes3D(0.3), static=True)
        if lg.has("wind"):
            w = lg.vec("wind")[idx]
            rec.send_columns(
                f"world/{name}/wind",
                indexes=[times],
                columns=rr.Arrows3D.columns(origins=p[idx], vectors=0.2 * w),
            )
        if lg.meta.true_d is not None and lg.meta.mass:
            from quadlog.core.rotations import quat_to_rot

            r = quat_to_rot(q[idx])
            v = lg.vec("v_true")[idx] if "v_true_x" in lg else lg.v[idx]
            va = v - (lg.vec("wind")[idx] if lg.has("wind") else 0.0)
            drag = -np.einsum("nij,j,nkj,nk->ni", r, np.asarray(lg.meta.true_d), r, va)
            rec.send_columns(
                f"world/{name}/drag",
                indexes=[times],
                columns=rr.Arrows3D.columns(origins=p[idx], vectors=drag),
            )
        full = [rr.TimeColumn("time", duration=t)]
        if lg.has("p_d"):
            e = lg.vec("p_d") - p
            for j, c in enumerate("xyz"):
                rec.send_columns(
                    f"plots/error/{name}/{c}",
                    indexes=full,
                    columns=rr.Scalars.columns(scalars=e[:, j]),
                )
        if "d_hat_1" in lg:
            for i in (1, 2, 3):
                rec.send_columns(
                    f"plots/d_hat/{name}/{i}",
                    indexes=full,
                    columns=rr.Scalars.columns(scalars=lg[f"d_hat_{i}"]),
                )
        if "v_w_hat_x" in lg:
            for c in "xyz":
                rec.send_columns(
                    f"plots/wind/{name}/{c}",
                    indexes=full,
                    columns=rr.Scalars.columns(scalars=lg[f"v_w_hat_{c}"]),
                )
        if "px4_wind_x" in lg:  # the autopilot's own estimate (horizontal, NED)
            for c in "xy":
                rec.send_columns(
                    f"plots/wind/{name}/autopilot_{c}",
                    indexes=full,
                    columns=rr.Scalars.columns(scalars=lg[f"px4_wind_{c}"]),
                )
            aw = np.stack([lg["px4_wind_x"][idx], lg["px4_wind_y"][idx], np.zeros(idx.size)], 1)
            rec.send_columns(
                f"world/{name}/autopilot_wind",
                indexes=[times],
                columns=rr.Arrows3D.columns(origins=p[idx], vectors=0.2 * aw),
            )
        if "v_w_hat_x" in lg:  # a replay's WSO estimate, as an arrow beside the series
            ww = np.nan_to_num(lg.vec("v_w_hat")[idx])
            rec.send_columns(
                f"world/{name}/wso_wind",
                indexes=[times],
                columns=rr.Arrows3D.columns(origins=p[idx], vectors=0.2 * ww),
            )
        more = (extras or {}).get(raw_name, {})
        for rep in ("px4_drag", "ardupilot_drag"):  # the drag-fusion replicas (N, E)
            for run in (rep, f"{rep}_recommended"):
                for c in "xy":
                    key = f"v_w_hat_{run}_{c}"
                    series = more.get(key)
                    if series is None and key in lg:
                        series = lg[key]
                    if series is not None:
                        rec.send_columns(
                            f"plots/wind/{name}/{run}_{c}",
                            indexes=full,
                            columns=rr.Scalars.columns(scalars=series),
                        )
        if "wind_fit_x" in lg:  # the constant wind fitted with D (a recorded flight)
            for c in "xyz":
                if f"wind_fit_{c}" in lg:
                    rec.send_columns(
                        f"plots/wind/{name}/fitted_{c}",
                        indexes=full,
                        columns=rr.Scalars.columns(scalars=lg[f"wind_fit_{c}"]),
                    )
        for c in "xyz":  # the drag model's residual specific force (a recorded flight)
            if f"residual_acc_{c}" in lg:
                rec.send_columns(
                    f"plots/residual/{name}/{c}",
                    indexes=full,
                    columns=rr.Scalars.columns(scalars=lg[f"residual_acc_{c}"]),
                )
        if lg.has("wind"):
            for c in "xyz":
                rec.send_columns(
                    f"plots/wind/{name}/true_{c}",
                    indexes=full,
                    columns=rr.Scalars.columns(scalars=lg[f"wind_{c}"]),
                )
    blueprint = rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="flights", origin="world"),
            rrb.Vertical(
                rrb.TimeSeriesView(name="position error (m)", origin="plots/error"),
                rrb.TimeSeriesView(name="wind estimate and truth (m/s)", origin="plots/wind"),
                rrb.TimeSeriesView(name="d_hat (1/s)", origin="plots/d_hat"),
                rrb.TimeSeriesView(
                    name="drag model residual (m/s^2, body)", origin="plots/residual"
                ),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )
    rec.send_blueprint(blueprint)
    if save is None:
        rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
    return rec


FLUSH_TIMEOUT_S = 60.0
"""How long a recording's flush may wait for its sink (a full disk must not hang a run)."""

_RRD_FOOTER = b"RRF2FOOT"  # rerun's .rrd ends with its footer (``save(..., write_footer=True)``)


def save_recording(
    flights: Mapping[str, FlightLog],
    path: str | Path,
    extras: Mapping[str, Mapping[str, NDArray[np.float64]]] | None = None,
    target: str | Path | None = None,
) -> None:
    """Write the recording of ``flights`` to ``path`` (a temporary the caller renames to
    ``target``, the name errors give) and
    check that it is whole: the flush waits at most :data:`FLUSH_TIMEOUT_S`, and a file the
    sink could not finish (a full disk, a size limit: rerun only logs the sink's error) is an
    :class:`~quadlog.errors.OutputError`, never a truncated recording put in place."""
    from quadlog.errors import OutputError

    name = str(target if target is not None else path)
    # rerun's own log lines (its file sink's errors) would follow the one-line refusal: its
    # logger is off for a recording written to a file. The logger reads RUST_LOG once, when
    # the SDK starts; the variable is put back afterwards, so a viewer spawned later in this
    # process (quadlog view without --save) still logs
    unset = "RUST_LOG" not in os.environ
    if unset:
        os.environ["RUST_LOG"] = "off"
    try:
        rec = record_flights(flights, save=path, extras=extras)
        try:
            rec.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except Exception as err:  # rerun raises its own error type on a timeout
            raise OutputError(name, f"the recording's sink did not finish: {err}") from None
        rec.disconnect()  # closes the file sink
    finally:
        if unset:
            os.environ.pop("RUST_LOG", None)
    p = Path(path)
    size = p.stat().st_size if p.is_file() else 0
    tail = b""
    if size:
        with p.open("rb") as fh:
            fh.seek(max(0, size - 32))
            tail = fh.read()
    if _RRD_FOOTER not in tail:
        raise OutputError(
            name,
            f"the recording is incomplete ({size} bytes written, no closing footer): the disk "
            "is full or a file-size limit cut it",
        )
