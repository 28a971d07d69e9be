"""``drag.toml``: the file ``quadlog identify -o`` writes and the simulator and replay read;
``vehicle.toml``: its extension with a calibrated drag model (``identify --known-wind -o``).

The readers, beside their writers (:meth:`quadlog.identify.run.IdentifyResult.to_toml` and
:func:`quadlog.identify.calibrate.model_to_toml`). Errors are :class:`DragFileError`, one
line naming the file and what is wrong.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from pathlib import Path
from typing import TypedDict

import numpy as np
from numpy.typing import NDArray

from quadlog.conventions import MAX_DRAG_D
from quadlog.errors import InvalidValueError
from quadlog.identify.models import FORMS, ROTOR_FORMS, THRUST_MAPS, DragModel

__all__ = ["DragFileError", "read_drag_model", "read_drag_toml"]


class DragFileError(InvalidValueError):
    """A drag or vehicle file that cannot be read: ``str()`` names the file and the reason."""


def read_drag_toml(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """The diagonal of D (mass-normalised, 1/s) from a drag file; errors name the file."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise DragFileError(str(p), "drag file does not exist") from None
    except OSError as err:
        raise DragFileError(str(p), f"cannot read drag file: {err.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:  # TOML is UTF-8
        raise DragFileError(str(p), f"drag file is not valid TOML: {err}") from None
    d = data.get("drag", {}).get("d") if isinstance(data.get("drag"), dict) else None
    ok = (
        isinstance(d, list)
        and len(d) == 3
        and all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in d
        )
    )
    if not ok:
        raise DragFileError(str(p), f"[drag] d must be 3 finite numbers (1/s), got {d!r}")
    arr = np.asarray(d, dtype=np.float64)
    if np.any(arr < 0) or np.any(arr > MAX_DRAG_D):
        raise DragFileError(
            str(p), f"[drag] d must be from 0 to {MAX_DRAG_D:g} (mass-normalised, 1/s), got {d!r}"
        )
    return arr


def _num_list(p: Path, tab: dict[str, object], key: str, n: int | None = 3) -> list[float]:
    x = tab.get(key)
    ok = (
        isinstance(x, list)
        and (n is None or len(x) == n)
        and all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in x
        )
    )
    if not ok:
        want = f"{n} finite numbers" if n is not None else "a list of finite numbers"
        raise DragFileError(str(p), f"[model] {key} must be {want}, got {x!r}")
    assert isinstance(x, list)
    return [float(v) for v in x]


def read_drag_model(
    path: str | os.PathLike[str], form: str | None = None
) -> tuple[DragModel, str | None, float | None, str | None]:
    """A calibrated model from ``vehicle.toml`` (``identify --known-wind -o``): the model, its
    thrust input column, the mass and the vehicle name. An old ``drag.toml`` (no ``[model]``
    table) reads as a linear model without offsets or covariance. ``form``, when given, must
    match the file's. Errors name the file and what is wrong."""
    p = Path(path)
    d_lin = read_drag_toml(p)
    with p.open("rb") as fh:
        data = tomllib.load(fh)
    tab = data.get("model")
    veh = data.get("vehicle") if isinstance(data.get("vehicle"), dict) else {}
    assert isinstance(veh, dict)
    mass = veh.get("mass")
    mass_f = float(mass) if isinstance(mass, int | float) and not isinstance(mass, bool) else None
    name = veh.get("name") if isinstance(veh.get("name"), str) else None
    if tab is None:
        if form is not None and form != "linear":
            raise DragFileError(
                str(p), f"an old drag file (linear D, no [model] table), not a {form} model"
            )
        z3 = np.zeros(3)
        m = DragModel(
            "linear",
            (0, 1, 2),
            d_lin,
            z3,
            None,
            False,
            None,
            z3,
            z3[None, :],
            [],
            np.zeros((0, 0)),
            (0.0, math.inf),
            0,
        )
        return m, None, mass_f, name
    if not isinstance(tab, dict):
        raise DragFileError(str(p), "[model] must be a table")
    m, thr_in = _parse_model(p, tab, form)
    tied_tab = tab.get("tied", {})
    if not isinstance(tied_tab, dict):
        raise DragFileError(str(p), "[model] tied must be a table of [model.tied.FORM] tables")
    tied = []
    for key, sub in tied_tab.items():
        where = f"[model.tied.{key}]"
        if not isinstance(sub, dict):
            raise DragFileError(str(p), f"{where} must be a table")
        try:
            t, _ = _parse_model(p, sub, key)
        except DragFileError as err:  # the same checks, named for the tied form's table
            raise DragFileError(str(p), err.reason.replace("[model]", where)) from None
        if t.axes != m.axes or t.offset_groups != m.offset_groups:
            raise DragFileError(str(p), f"{where} must have the axes and offset groups of [model]")
        tied.append(t)
    return dataclasses.replace(m, tied=tuple(tied)), thr_in, mass_f, name


def _parse_model(p: Path, tab: dict[str, object], form: str | None) -> tuple[DragModel, str | None]:
    """One model table of ``vehicle.toml`` (``[model]`` or a tied form's) and its thrust
    input column."""
    f = tab.get("form")
    if f not in FORMS:
        raise DragFileError(str(p), f"[model] form must be one of {', '.join(FORMS)}, got {f!r}")
    assert isinstance(f, str)
    if form is not None and form != f:
        raise DragFileError(str(p), f"holds a {f} model, not the {form} model asked for")
    axes_raw = tab.get("axes")
    if not (
        isinstance(axes_raw, list) and axes_raw and all(a in ("x", "y", "z") for a in axes_raw)
    ):
        raise DragFileError(str(p), f"[model] axes must be a list of x, y, z, got {axes_raw!r}")
    axes = tuple(sorted("xyz".index(a) for a in axes_raw))
    need = ["d", "offset", "airspeed_range", "covariance_names", "covariance"]
    if f in ("quadratic", "aero"):
        need.append("c")
    if f in ROTOR_FORMS:
        need.append("rotor_ref")
    if f == "aero" and 2 in axes:
        need.append("lift")
    if 2 in axes:
        need.append("thrust_scale")
    # old files have no thrust_map: they read as the scale-only map
    tmap = tab.get("thrust_map", "scale")
    if tmap not in THRUST_MAPS:
        raise DragFileError(
            str(p), f"[model] thrust_map must be one of {', '.join(THRUST_MAPS)}, got {tmap!r}"
        )
    assert isinstance(tmap, str)
    if tmap == "airspeed":
        need.append("thrust_airspeed")
    missing = [k for k in need if k not in tab]
    if missing:
        raise DragFileError(str(p), f"[model] ({f}) is missing {', '.join(missing)}")
    d = np.asarray(_num_list(p, tab, "d"))
    c = np.asarray(_num_list(p, tab, "c")) if f in ("quadratic", "aero") else np.zeros(3)
    lift = 0.0
    if "lift" in need:
        x = tab["lift"]
        if not (isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)):
            raise DragFileError(str(p), f"[model] lift must be a number (1/m), got {x!r}")
        lift = float(x)
    off = np.asarray(_num_list(p, tab, "offset"))
    rng = _num_list(p, tab, "airspeed_range", 2)
    names = tab.get("covariance_names")
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise DragFileError(str(p), "[model] covariance_names must be a list of names")
    cov_raw = tab.get("covariance")
    try:
        cov = np.asarray(cov_raw, dtype=np.float64)
    except (TypeError, ValueError):
        raise DragFileError(
            str(p), "[model] covariance must be a square table of numbers"
        ) from None
    if cov.shape != (len(names), len(names)) or not np.all(np.isfinite(cov)):
        raise DragFileError(
            str(p), f"[model] covariance must be {len(names)} x {len(names)} finite numbers"
        )

    def scalar(key: str) -> float | None:
        x = tab.get(key)
        if x is None:
            return None
        if not (
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) and x > 0
        ):
            raise DragFileError(str(p), f"[model] {key} must be a positive number, got {x!r}")
        return float(x)

    offs_raw = tab.get("offsets", [list(off)])
    try:
        offs = np.asarray(offs_raw, dtype=np.float64).reshape(-1, 3)
    except (TypeError, ValueError):
        raise DragFileError(str(p), "[model] offsets must be rows of 3 numbers") from None
    thr_in = tab.get("thrust_input")
    k_tu = 0.0
    if tmap == "airspeed":
        x = tab["thrust_airspeed"]
        if not (isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)):
            raise DragFileError(str(p), f"[model] thrust_airspeed must be a number, got {x!r}")
        k_tu = float(x)
    rot_in = tab.get("rotor_input", "rotor_speeds" if f in ROTOR_FORMS else None)
    if rot_in not in (None, "rotor_speeds", "motor_commands", "thrust"):
        raise DragFileError(
            str(p),
            f"[model] rotor_input must be rotor_speeds, motor_commands or thrust, got {rot_in!r}",
        )
    rot_thr = tab.get("rotor_thrust")
    if rot_in == "thrust" and rot_thr not in ("thrust", "thrust_normalized"):
        raise DragFileError(
            str(p),
            "[model] rotor_thrust (the rotor form's thrust column) must be thrust or "
            f"thrust_normalized, got {rot_thr!r}",
        )
    groups = _groups(p, tab, offs.shape[0], list(names))
    ho = tab.get("heldout_wind_rms")
    if ho is not None and not (
        isinstance(ho, list)
        and len(ho) == 3
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in ho)
        and all(not x < 0 for x in ho)
    ):
        raise DragFileError(
            str(p), f"[model] heldout_wind_rms must be 3 numbers >= 0 (or nan), got {ho!r}"
        )
    odof = tab.get("offset_dof")
    if odof is not None and not (
        isinstance(odof, list)
        and len(odof) == 3
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in odof)
        and all(not x <= 0 for x in odof)
    ):
        raise DragFileError(
            str(p), f"[model] offset_dof must be 3 numbers > 0 (or nan), got {odof!r}"
        )
    folds = tab.get("heldout_folds", 0)
    if not (isinstance(folds, int) and not isinstance(folds, bool) and folds >= 0):
        raise DragFileError(str(p), f"[model] heldout_folds must be a count, got {folds!r}")
    rmse = tab.get("rmse", [])  # optional: files before it read without a residual RMS
    if not (
        isinstance(rmse, list)
        and len(rmse) in (0, len(axes))
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in rmse)
        and all(math.isfinite(x) and x >= 0 for x in rmse)
    ):
        raise DragFileError(
            str(p), f"[model] rmse must be {len(axes)} numbers >= 0 (m/s^2, per axis), got {rmse!r}"
        )
    fac = tab.get("thrust_model_factor", 0.0)
    if not (isinstance(fac, int | float) and not isinstance(fac, bool) and 0.0 <= fac <= 1.0):
        raise DragFileError(str(p), f"[model] thrust_model_factor must be 0..1, got {fac!r}")
    m = DragModel(
        form=f,
        axes=axes,
        d=d,
        c=c,
        thrust_scale=scalar("thrust_scale"),
        thrust_scale_fitted=bool(tab.get("thrust_scale_fitted", False)),
        rotor_ref=scalar("rotor_ref"),
        offset=off,
        offsets=offs,
        theta_names=list(names),
        cov=cov,
        airspeed_range=(rng[0], rng[1]),
        n_samples=int(ns) if isinstance(ns := tab.get("n_samples", 0), (int, float)) else 0,
        thrust_map=tmap,
        thrust_airspeed=k_tu,
        lift=lift,
        rotor_input=rot_in if isinstance(rot_in, str) else None,
        command_factor=float(fac),
        rotor_thrust=rot_thr if rot_in == "thrust" and isinstance(rot_thr, str) else None,
        heldout_wind_rms=None if ho is None else np.asarray(ho, dtype=np.float64),
        heldout_folds=folds,
        offset_dof=None if odof is None else np.asarray(odof, dtype=np.float64),
        rmse=tuple(float(x) for x in rmse),
        heldout_rms=scalar("heldout_rms"),
        **groups,
    )
    return m, thr_in if isinstance(thr_in, str) else None


class OffsetGroups(TypedDict, total=False):
    """:class:`DragModel`'s offset-group fields as a ``vehicle.toml`` gives them."""

    offset_groups: tuple[str, ...]
    group_offsets: NDArray[np.float64]
    flight_groups: tuple[str, ...]
    offset_scatter: NDArray[np.float64]


def _groups(p: Path, tab: dict[str, object], n_flights: int, names: list[str]) -> OffsetGroups:
    """The offset groups of a ``vehicle.toml`` (``offset_mode = "group"``) as
    :class:`DragModel`'s fields; none for per-flight offsets (every older file)."""
    mode = tab.get("offset_mode", "per-flight")
    if mode not in ("group", "per-flight"):
        raise DragFileError(
            str(p), f"[model] offset_mode must be group or per-flight, got {mode!r}"
        )
    if mode == "per-flight":
        return {}
    gs = tab.get("offset_groups")
    if not (isinstance(gs, list) and gs and all(isinstance(g, str) and g for g in gs)):
        raise DragFileError(str(p), "[model] offset_groups must be a list of group names")
    if len(set(gs)) != len(gs):
        raise DragFileError(str(p), f"[model] offset_groups repeats a name: {gs!r}")
    try:
        offs = np.asarray(tab.get("group_offsets"), dtype=np.float64)
    except (TypeError, ValueError):
        offs = np.zeros((0, 0))
    if offs.shape != (len(gs), 3) or not np.all(np.isfinite(offs)):
        raise DragFileError(
            str(p), f"[model] group_offsets must be {len(gs)} rows of 3 finite numbers"
        )
    fg = tab.get("flight_groups", [])
    if not (isinstance(fg, list) and all(g in gs for g in fg) and len(fg) in (0, n_flights)):
        raise DragFileError(
            str(p), "[model] flight_groups must name one of offset_groups per calibration flight"
        )
    sc = tab.get("offset_scatter", [math.nan] * 3)
    ok = (
        isinstance(sc, list)
        and len(sc) == 3
        and all(isinstance(x, int | float) and not isinstance(x, bool) for x in sc)
    )
    if not ok:
        raise DragFileError(str(p), f"[model] offset_scatter must be 3 numbers, got {sc!r}")
    assert isinstance(sc, list)
    for n in names:
        if n.startswith("offset_") and (not n.endswith("]") or n[len("offset_x[") : -1] not in gs):
            raise DragFileError(
                str(p), f"[model] covariance_names has {n!r}: not an offset of offset_groups"
            )
    return {
        "offset_groups": tuple(gs),
        "group_offsets": offs,
        "flight_groups": tuple(str(g) for g in fg),
        "offset_scatter": np.asarray(sc, dtype=np.float64),
    }
