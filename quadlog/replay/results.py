"""What a replay gives, as typed results: one dataclass per estimator and for the whole run.

Every result has ``to_dict()`` (plain JSON types; the ``--json`` contract of ``quadlog replay``,
keys as documented there) and is read by attribute everywhere else, so that renaming a field is
an error the type checker finds, not a key that silently goes missing.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Any, overload

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

__all__ = [
    "AdaptiveEstimate",
    "AutopilotWind",
    "DisturbanceEstimate",
    "DragFusionEstimate",
    "GainCondition",
    "MethodForce",
    "Observability",
    "RecommendedReplica",
    "ReplayGainsInfo",
    "ReplaySummary",
    "ReplicaComparison",
    "ReplicaVsWso",
    "WindEstimate",
]


def _plain(obj: DataclassInstance) -> dict[str, object]:
    """``dataclasses.asdict`` without the fields left at None that the JSON never had."""
    out: dict[str, Any] = dataclasses.asdict(obj)
    for f in dataclasses.fields(obj):
        if f.metadata.get("omit_none") and out[f.name] is None:
            del out[f.name]
    return out


_OMIT = {"omit_none": True}


@overload
def _finite(o: dict[str, object]) -> dict[str, object]: ...
@overload
def _finite(o: object) -> object: ...
def _finite(o: object) -> object:
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    return o


@dataclasses.dataclass(frozen=True)
class Observability:
    """Which axes carry wind information: body axes with drag, world axes the attitude turned
    a drag axis towards; ``notes`` says why an axis is not reported."""

    body: list[bool]
    world: list[bool]
    notes: list[str]

    def to_dict(self) -> dict[str, object]:
        return _plain(self)


@dataclasses.dataclass(frozen=True)
class GainCondition:
    """The paper's Theorem 1 condition ``min(L) > (max D / min D)^2 / 4``."""

    holds: bool
    min_L: float  # noqa: N815 (the paper's L; a JSON key)
    required_min_L: float | None = dataclasses.field(default=None, metadata=_OMIT)  # noqa: N815
    reason: str | None = dataclasses.field(default=None, metadata=_OMIT)
    # with some d_i = 0: the condition restricted to the axes that have drag
    on_axes_with_drag: dict[str, Any] | None = dataclasses.field(default=None, metadata=_OMIT)

    def to_dict(self) -> dict[str, object]:
        out = _plain(self)
        if self.reason is not None:  # the JSON always had this key beside the reason
            out.setdefault("on_axes_with_drag", None)
        return out


@dataclasses.dataclass(frozen=True)
class AutopilotWind:
    """The autopilot's own wind estimate beside the WSO's (second half of the flight)."""

    columns: list[str]
    autopilot_mean: list[float]
    wso_mean: list[float]
    mean_difference: list[float]
    rms_difference: list[float]
    window: str
    observable: list[bool]

    def to_dict(self) -> dict[str, object]:
        return _plain(self)


@dataclasses.dataclass(frozen=True)
class AdaptiveEstimate:
    """The adaptive law's ``d_hat`` (1/s); None on an axis where it left the range of rotor
    drag (``d_hat_final_raw`` keeps what it reached). ``diverged``: some axis went beyond
    the plausible range ``plausible_max`` (a factor times the prior D), named in
    ``diverged_axes``."""

    d_hat_final: list[float | None]
    convergence_time_s: list[float | None]
    d_hat_final_raw: list[float] = dataclasses.field(default_factory=list)
    diverged: bool = False
    diverged_axes: list[str] = dataclasses.field(default_factory=list)
    plausible_max: list[float] = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict[str, object]:
        return _plain(self)


@dataclasses.dataclass(frozen=True)
class DisturbanceEstimate:
    """A disturbance observer's (``do``, ``du_do``) lumped disturbance."""

    disturbance_mean_last5s: list[float]
    unit: str  # "N", or "N per kg" without a mass
    convergence_time_s: list[float | None]

    def to_dict(self) -> dict[str, object]:
        return _plain(self)


@dataclasses.dataclass(frozen=True)
class WindEstimate:
    """The wind speed observer's wind (NED, m/s); None on axes the flight cannot tell."""

    v_w_hat_mean_last5s: list[float | None]
    v_w_hat_mean_last5s_raw: list[float]
    observable: Observability
    convergence_time_s: list[float | None]
    gain_condition: GainCondition
    time_constant_s: list[float | None]
    unsettled_fraction: float | None = dataclasses.field(default=None, metadata=_OMIT)
    autopilot_wind: AutopilotWind | None = dataclasses.field(default=None, metadata=_OMIT)
    # why a component is None though observable (the gates identify's winds pass too)
    not_determined: dict[str, str] | None = dataclasses.field(default=None, metadata=_OMIT)

    def to_dict(self) -> dict[str, object]:
        out = _plain(self)
        out["gain_condition"] = self.gain_condition.to_dict()
        out["observable"] = self.observable.to_dict()
        if self.autopilot_wind is not None:
            out["autopilot_wind"] = self.autopilot_wind.to_dict()
        return out


@dataclasses.dataclass(frozen=True)
class ReplicaComparison:
    """A drag-fusion replica's wind beside the wind the autopilot logged (NED, m/s)."""

    columns: list[str]
    autopilot_mean: list[float]
    replica_mean: list[float]
    mean_difference: list[float]
    rms_difference: list[float]
    window: str

    def to_dict(self) -> dict[str, object]:
        return _plain(self)


@dataclasses.dataclass(frozen=True)
class ReplicaVsWso:
    """A drag-fusion replica's wind beside the WSO's (north, east; NED, m/s)."""

    wso_mean: list[float]
    replica_mean: list[float]
    mean_difference: list[float]
    rms_difference: list[float]
    window: str

    def to_dict(self) -> dict[str, object]:
        return _plain(self)


@dataclasses.dataclass(frozen=True)
class DragFusionEstimate:
    """An offline replica of an autopilot's drag-fusion wind estimate (north, east; m/s).

    The run with the vehicle's parameters; ``recommended`` the same replica run with what
    ``quadlog tune`` recommends for this log (``recommended_why``: why there is no such run)."""

    model: str
    parameters: dict[str, float | None]
    settings: dict[str, float]  # r_acc, q_rate, p0, gate as the replica used them
    v_w_hat_mean_last5s: list[float | None]  # None: no replica (refused, see ``refused``)
    fused_fraction: list[float]  # share of drag samples whose x / y innovation passed the gate
    autopilot_wind: ReplicaComparison | None = dataclasses.field(default=None, metadata=_OMIT)
    # no firmware learns its accelerometer bias from drag, nor does the replica: always None
    # (kept for readers of older JSON); the EKF's logged bias it used is ``accel_bias_used_last5s``
    accel_bias_last5s: list[float] | None = dataclasses.field(default=None, metadata=_OMIT)
    wso_wind: ReplicaVsWso | None = dataclasses.field(default=None, metadata=_OMIT)
    air_density_kg_m3: float = 1.225
    recommended: RecommendedReplica | None = dataclasses.field(default=None, metadata=_OMIT)
    recommended_why: str | None = dataclasses.field(default=None, metadata=_OMIT)
    # what the replica was fed and from where: the drag samples, the bias, the density, the
    # in-air samples and the start (``inputs``); ``trusted`` False with ``untrusted_why`` (one
    # sentence) when the log does not hold what the firmware fuses; ``refused``: why no sample
    # was fused at all (then every wind is None)
    inputs: dict[str, Any] = dataclasses.field(default_factory=dict)
    trusted: bool = True
    untrusted_why: str | None = dataclasses.field(default=None, metadata=_OMIT)
    refused: str | None = dataclasses.field(default=None, metadata=_OMIT)
    accel_bias_used_last5s: list[float] | None = dataclasses.field(default=None, metadata=_OMIT)
    # the replica's figure where ``v_w_hat_mean_last5s`` is None because it was refused
    v_w_hat_mean_last5s_raw: list[float] | None = dataclasses.field(default=None, metadata=_OMIT)

    def to_dict(self) -> dict[str, object]:
        out = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if not (f.metadata.get("omit_none") and getattr(self, f.name) is None)
        }
        out["parameters"] = dict(self.parameters)
        out["settings"] = dict(self.settings)
        out["v_w_hat_mean_last5s"] = list(self.v_w_hat_mean_last5s)
        out["fused_fraction"] = list(self.fused_fraction)
        if self.accel_bias_last5s is not None:
            out["accel_bias_last5s"] = list(self.accel_bias_last5s)
        if self.accel_bias_used_last5s is not None:
            out["accel_bias_used_last5s"] = list(self.accel_bias_used_last5s)
        out["inputs"] = dict(self.inputs)
        if self.v_w_hat_mean_last5s_raw is not None:
            out["v_w_hat_mean_last5s_raw"] = list(self.v_w_hat_mean_last5s_raw)
        for k in ("autopilot_wind", "wso_wind", "recommended"):
            v = getattr(self, k)
            if v is not None:
                out[k] = v.to_dict()
        return out


@dataclasses.dataclass(frozen=True)
class RecommendedReplica:
    """The replica run with the recommended parameters: what the autopilot would have
    estimated. ``recommendation``: ``quadlog tune``'s rows for this log (name, unit, current,
    recommended, ci95, action, reason, raw); ``parameters``: what the run used (a "keep
    current" row keeps the current value, a "disable (0)" row uses 0); ``notes`` says which."""

    estimator: str  # ekf2, ecl or ekf3: the model the fit and the run used
    parameters: dict[str, float]
    recommendation: list[dict[str, Any]]
    notes: list[str]
    estimate: DragFusionEstimate

    def to_dict(self) -> dict[str, object]:
        return {
            "estimator": self.estimator,
            "parameters": dict(self.parameters),
            "recommendation": [dict(r) for r in self.recommendation],
            "notes": list(self.notes),
            "estimate": self.estimate.to_dict(),
        }


Estimate = AdaptiveEstimate | DisturbanceEstimate | WindEstimate | DragFusionEstimate


@dataclasses.dataclass(frozen=True)
class MethodForce:
    """A method's desired force replayed beside the applied one."""

    mean_force_difference_N: float | None  # noqa: N815 (unit N; a JSON key)

    def to_dict(self) -> dict[str, object]:
        return _plain(self)


@dataclasses.dataclass(frozen=True)
class ReplayGainsInfo:
    kp: list[float]
    kd: list[float]
    gamma: list[float]
    l_do: list[float]
    l_wso: list[float]
    source: str

    def to_dict(self) -> dict[str, object]:
        return _plain(self)


@dataclasses.dataclass
class ReplaySummary:
    """The whole replay: every estimator's result, every method's force, and the run's facts.

    ``warnings`` is a list the caller may extend (the command line adds its own notes)."""

    estimators: dict[str, Estimate]
    methods: dict[str, MethodForce]
    n_samples: int
    duration_s: float
    d: list[float]
    mass: float | None
    gains: ReplayGainsInfo
    thrust: str | None
    setpoints: bool
    warnings: list[str]
    integration: str
    thrust_source: str | None = None  # rotor_speeds, acc_z or command (None: not needed)

    @property
    def wso(self) -> WindEstimate | None:
        w = self.estimators.get("wso")
        return w if isinstance(w, WindEstimate) else None

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types; a non-finite number (an observer that overflowed) is None."""
        out: dict[str, Any] = _finite(self._dict())
        return out

    def _dict(self) -> dict[str, object]:
        return {
            "estimators": {k: v.to_dict() for k, v in self.estimators.items()},
            "methods": {k: v.to_dict() for k, v in self.methods.items()},
            "n_samples": self.n_samples,
            "duration_s": self.duration_s,
            "d": list(self.d),
            "mass": self.mass,
            "gains": self.gains.to_dict(),
            "thrust": self.thrust,
            "thrust_source": self.thrust_source,
            "setpoints": self.setpoints,
            "warnings": list(self.warnings),
            "integration": self.integration,
        }
