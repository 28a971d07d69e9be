"""Scenario variants: one scenario with some of its plant and sensing assumptions changed.

A sweep (``vary`` in a pipeline's ``[[tests]]``) flies every combination of these axes; each
combination is a scenario of its own, with an id that names the settings, so that its runs,
tables and figures stay apart. The axes:

* ``drag_scale``: the plant's D is this many times the vehicle file's, while the controllers
  keep the D they are given (identified on the nominal vehicle, as the paper fitted D on prior
  flights): plant-versus-controller D mismatch. The paper's adaptive ``d_hat`` ended at
  0.43-0.55 1/s against a fitted 0.28-0.32, so 1.5 is within what its own data suggest.
* ``estimator``: the onboard position/velocity estimate, ``complementary`` (IMU-propagated,
  corrected by the delayed mocap) or ``differentiate`` (mocap held, velocity a low-passed
  finite difference).
* ``latency``: mocap capture-to-controller latency, s.
* ``thrust_map_error``: the rotors deliver ``1 - e`` times the thrust the controller's map
  asks for (an optimistic thrust map, or a sagging battery at a fixed map): the plant's
  ``[plant] thrust_map_error`` (its thrust coefficient over the allocation's) set to ``-e``.
* ``jet_radius``: every fan jet's 1/e radius at the fan, m (the fan scenarios' narrow 0.2 m
  jets are an assumption; the paper's Fig. 5 field is not available numerically).
* ``rotor_drag``: ``"none"`` (the plant's drag as the vehicle file says) or ``"from_d"``: the
  per-rotor H-force on each rotor's own airspeed (RotorPy's model, ``[plant] rotor_drag =
  "from_d"``) that equals the plant's D in hover, in place of the centre-of-mass drag; it grows
  with rotor speed, so on a fast circle it acts as a larger D than the controllers assume.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

from quadlog.errors import ScenarioError
from quadlog.sim.scenario import Scenario

__all__ = [
    "VARY_AXES",
    "apply_variation",
    "describe",
    "expand_vary",
    "variant_id",
    "variant_suffix",
]

# axis -> (short label for the id, kind)
VARY_AXES: dict[str, tuple[str, str]] = {
    "drag_scale": ("D", "positive"),
    "estimator": ("", "estimator"),
    "latency": ("L", "nonneg"),
    "thrust_map_error": ("T", "fraction"),
    "jet_radius": ("R", "positive"),
    "rotor_drag": ("H", "rotor_drag"),
}
_ROTOR_DRAG = {"none": "0", "from_d": "1"}
_ESTIMATORS = {"complementary": "comp", "differentiate": "diff"}


def _check(axis: str, value: Any, where: str) -> Any:
    if axis not in VARY_AXES:
        raise ScenarioError(where, f"unknown sweep axis {axis!r}; known: {', '.join(VARY_AXES)}")
    kind = VARY_AXES[axis][1]
    if kind == "rotor_drag":
        if value not in _ROTOR_DRAG:
            raise ScenarioError(
                where, f"{axis} must be one of {', '.join(_ROTOR_DRAG)}, got {value!r}"
            )
        return value
    if kind == "estimator":
        if value not in _ESTIMATORS:
            raise ScenarioError(
                where, f"{axis} must be one of {', '.join(_ESTIMATORS)}, got {value!r}"
            )
        return value
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
    if ok and kind == "positive":
        ok = value > 0
    elif ok and kind == "nonneg":
        ok = 0 <= value <= 1.0
    elif ok and kind == "fraction":
        ok = -0.5 < value < 0.5
    if not ok:
        want = {
            "positive": "a positive number",
            "nonneg": "a latency from 0 to 1 s",
            "fraction": "a fraction between -0.5 and 0.5 (0.03 = 3 %)",
        }[kind]
        raise ScenarioError(where, f"{axis} must be {want}, got {value!r}")
    return float(value)


def expand_vary(vary: Mapping[str, object], where: str) -> list[dict[str, Any]]:
    """Every combination of a ``vary`` table (axis -> list of values), in the table's order
    with the last axis fastest; each value checked."""
    if not vary:
        return [{}]
    axes: list[str] = []
    values: list[list[Any]] = []
    for axis, vals in vary.items():
        name = f"{where} vary.{axis}" if where else f"vary.{axis}"
        if not isinstance(vals, list) or not vals:
            raise ScenarioError(name, f"must be a non-empty list, got {vals!r}")
        checked = [_check(axis, v, name) for v in vals]
        if len(set(map(str, checked))) != len(checked):
            raise ScenarioError(name, f"repeats a value: {vals!r}")
        axes.append(axis)
        values.append(checked)
    return [dict(zip(axes, combo, strict=True)) for combo in itertools.product(*values)]


def variant_id(base: str, settings: Mapping[str, object]) -> str:
    """The id of a variant: the base id and each setting, short (``test2-D1.5-diff-L60-T3``:
    latency in ms, thrust-map error in %)."""
    return base + variant_suffix(settings)


def variant_suffix(settings: Mapping[str, Any]) -> str:
    """What :func:`variant_id` appends to the base id (empty without settings)."""
    parts = [""] if settings else []
    for axis, v in settings.items():
        label = VARY_AXES[axis][0]
        if axis == "estimator":
            parts.append(_ESTIMATORS[v])
        elif axis == "latency":
            parts.append(f"{label}{1000 * v:g}")
        elif axis == "thrust_map_error":
            parts.append(f"{label}{100 * v:g}")
        elif axis == "rotor_drag":
            parts.append(f"{label}{_ROTOR_DRAG[v]}")
        else:
            parts.append(f"{label}{v:g}")
    return "-".join(parts)


def apply_variation(sc: Scenario, settings: Mapping[str, object], where: str = "") -> Scenario:
    """``sc`` with ``settings`` applied (see the module docstring) and the variant's id."""
    if not settings:
        return sc
    veh = sc.vehicle
    sens = sc.sensors
    fans = sc.wind_fans
    for axis, raw in settings.items():
        v = _check(axis, raw, where or sc.source)
        if axis == "drag_scale":
            veh = dataclasses.replace(
                veh, drag_d=veh.drag_d * v, drag_quadratic=veh.drag_quadratic * v
            )
        elif axis == "estimator":
            sens = dataclasses.replace(sens, estimator=v)
        elif axis == "latency":
            sens = dataclasses.replace(sens, mocap_latency=v)
        elif axis == "thrust_map_error":
            veh = dataclasses.replace(
                veh, plant=dataclasses.replace(veh.plant, thrust_map_error=-v)
            )
        elif axis == "rotor_drag":
            veh = dataclasses.replace(
                veh,
                plant=dataclasses.replace(
                    veh.plant,
                    rotor_drag_from_d=v == "from_d",
                    rotor_drag=veh.plant.rotor_drag * 0.0
                    if v == "from_d"
                    else veh.plant.rotor_drag,
                ),
            )
        elif axis == "jet_radius":
            if fans.shape[0] == 0:
                raise ScenarioError(where or sc.source, "jet_radius: the scenario has no fans")
            fans = fans.copy()
            fans[:, 8] = v
    return dataclasses.replace(
        sc,
        id=variant_id(sc.id, settings),
        vehicle=veh,
        sensors=sens,
        wind_fans=fans,
        variant=dict(settings),
        title=f"{sc.title} [{', '.join(f'{k} {v}' for k, v in settings.items())}]",
    )


def describe(settings: Mapping[str, object]) -> Sequence[str]:
    """The settings in words, one per axis."""
    return [f"{k} = {v}" for k, v in settings.items()]
