"""``replay``: a recorded flight through the paper's observers and controllers, the
autopilots' drag-fusion replicas and (``closed_loop``) the checked what-if.

The choices a replay makes are made here, once: which D (:func:`choose_d`), which gains
(:func:`choose_gains`, also the report's rule) and which drag-fusion parameters (the tune
workflow's :func:`quadlog.workflows.tune.current_parameters`)."""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from quadlog.errors import InvalidValueError
from quadlog.model.flightlog import FlightLog
from quadlog.replay import ReplayGains, ReplayResult
from quadlog.workflows.logs import LogInput, open_logs
from quadlog.workflows.requests import ReplayRequest

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.figure import Figure

    from quadlog.identify.models import DragModel
    from quadlog.replay.whatif import WhatIf

__all__ = [
    "PAPER_VEHICLES",
    "DragChoice",
    "ReplayAnswer",
    "choose_d",
    "choose_gains",
    "replay",
    "replay_log",
]

PAPER_VEHICLES = ("5inch", "6inch")
"""The bundled vehicles whose gains a log named after them is replayed with."""

ASSUMED_GAINS = (
    "observer gains: the paper's 5-inch Table I values, assumed (no gains were given and the "
    "log's vehicle is not one of the paper's; replay --gains FILE or --preset NAME sets them)"
)


def choose_gains(
    log: FlightLog, gains: str | None = None, preset: str | None = None
) -> tuple[ReplayGains, str | None]:
    """The observer and controller gains: a ``gains`` TOML, a ``preset`` vehicle, the log's
    own vehicle when it is one of the paper's, else the paper's 5-inch Table I values (the
    note then says they are assumed)."""
    from quadlog.replay import gains_from_file, gains_from_vehicle

    if gains is not None:
        return gains_from_file(gains), None
    if preset is not None:
        return gains_from_vehicle(preset), None
    if log.meta.vehicle in PAPER_VEHICLES:
        return gains_from_vehicle(str(log.meta.vehicle)), None
    return gains_from_vehicle("5inch"), ASSUMED_GAINS


@dataclasses.dataclass(frozen=True)
class DragChoice:
    """The D a replay runs with (1/s) and where it came from; ``model`` a calibrated force
    model (vehicle.toml) with its thrust input and mass; ``replicas_only`` when no D is known
    and only drag-fusion replicas were asked for (they need none)."""

    d: NDArray[np.float64]
    source: str
    model: DragModel | None = None
    thrust_input: str | None = None
    model_mass: float | None = None
    replicas_only: bool = False


def choose_d(log: FlightLog, request: ReplayRequest) -> DragChoice:
    """``--drag`` (its linear D, negative entries at 0; its force model when calibrated),
    ``--d``, the simulator's true D of a simulated log, or none (drag-fusion replicas only)."""
    from quadlog.replay import DRAG_ESTIMATORS

    if request.drag is not None:
        from quadlog.identify.dragfile import read_drag_model

        model, thr_in, model_mass, _ = read_drag_model(request.drag)
        dd = np.clip(model.d, 0.0, None)
        if not model.theta_names:  # an old drag.toml: the paper's linear D only
            if request.offset_group is not None:
                raise InvalidValueError(
                    "--offset-group", f"{request.drag} is an old drag file: it has no offsets"
                )
            return DragChoice(dd, f"D from {request.drag}", None, thr_in, model_mass)
        try:  # the flight's configuration's offset, as identify --drag --wind holds it
            model = model.for_group(request.offset_group)
        except ValueError as err:
            name = request.offset_group
            raise InvalidValueError(
                f"--offset-group {name}" if name is not None else "--offset-group",
                f"{request.drag} {err}",
            ) from None
        return DragChoice(dd, f"model from {request.drag}", model, thr_in, model_mass)
    if request.d is not None:
        return DragChoice(np.asarray(request.d, dtype=float), "D from --d")
    if log.meta.true_d is not None:
        return DragChoice(np.asarray(log.meta.true_d, dtype=float), "the simulator's true D")
    est = request.estimators
    if est and all(e in DRAG_ESTIMATORS for e in est):
        return DragChoice(
            np.zeros(3), "none (the drag-fusion replicas need no D)", None, None, None, True
        )
    raise InvalidValueError(log.source or "log", "no D: give --drag drag.toml or --d d1,d2,d3")


@dataclasses.dataclass
class ReplayAnswer:
    """``quadlog replay``'s answer: the replay (:class:`quadlog.replay.ReplayResult`) and, with
    ``closed_loop``, the checked what-if (:class:`quadlog.replay.whatif.WhatIf`)."""

    result: ReplayResult
    what_if: WhatIf | None = None
    drag: DragChoice | None = None
    output: str | None = None

    def to_dict(self) -> dict[str, object]:
        out = self.result.to_dict()
        if self.what_if is not None:
            out["closed_loop"] = self.what_if.to_dict()
        if self.output is not None:
            out["output"] = self.output
        return out

    def to_frame(self) -> pd.DataFrame:
        return self.result.to_frame()

    def plot(self) -> Figure:
        return self.result.plot()

    def __repr__(self) -> str:
        s = self.result.summary
        est = ", ".join(s.estimators) or "none"
        wi = (
            ""
            if self.what_if is None
            else "; what-if: "
            + (
                "ranked"
                if self.what_if.table is not None
                else f"no ranking ({self.what_if.reason})"
            )
        )
        return f"ReplayAnswer({len(self.result.t)} samples; estimators: {est}{wi})"


def replay_log(flight: FlightLog, request: ReplayRequest) -> ReplayAnswer:
    """The replay of one opened log."""
    from quadlog.replay import DRAG_ESTIMATORS
    from quadlog.replay import replay as run_replay
    from quadlog.workflows.tune import current_parameters, log_parameters

    choice = choose_d(flight, request)
    methods = [] if choice.replicas_only else list(request.methods)
    est = list(request.estimators)
    drag_params = None
    drag_from = None
    if any(e in DRAG_ESTIMATORS for e in est):
        own = "ardupilot" if "ardupilot_drag" in est and "px4_drag" not in est else "px4"
        for ap in ("px4", "ardupilot"):  # the log's own autopilot, whichever wrote it
            found, _ = log_parameters(flight, ap)
            if found:
                own = ap
                break
        drag_params, drag_from = current_parameters([flight], own, request.params)
    g, note = choose_gains(flight, request.gains, request.preset)
    res = run_replay(
        flight,
        choice.d,
        g,
        mass=request.mass,
        estimators=est,
        methods=methods,
        model=choice.model,
        thrust_input=choice.thrust_input,
        drag_params=drag_params,
        thrust_source=str(request.thrust_source),
        air_density=request.air_density,
        d_hat_bound=request.d_hat_bound,
    )
    summ = res.summary
    if note and methods:
        summ.warnings.append(note)
    if drag_from is not None:
        summ.warnings.append(f"drag-fusion parameters from: {drag_from}")
    closed = None
    if request.closed_loop:
        from quadlog.replay import what_if

        if summ.wso is None:
            raise InvalidValueError(
                "--closed-loop", "needs the WSO's wind estimate: include wso in --estimators"
            )
        closed = what_if(
            flight,
            choice.d,
            g.vehicle or "5inch",
            mass=request.mass if request.mass is not None else choice.model_mass,
            wind=summ.wso,
            methods=list(request.methods),
            model=choice.model,
            tolerance=request.tolerance,
            d_hat_bound=request.d_hat_bound,
        )
    return ReplayAnswer(res, closed, choice)


def replay(
    log: LogInput,
    request: ReplayRequest | None = None,
    *,
    topic_map: str | None = None,
    **options: object,
) -> ReplayAnswer:
    """Replay one log (a FlightLog or a path) through the paper's observers and controllers:
    ``quadlog.replay("flight.ulg", d=(0.3, 0.3, 0.0))``, ``drag="vehicle.toml"``,
    ``estimators=("wso", "px4_drag")``, ``closed_loop=True``; or a :class:`ReplayRequest`."""
    req = request or ReplayRequest()
    if options:
        fields = {f.name: getattr(req, f.name) for f in dataclasses.fields(req)}
        req = ReplayRequest(**{**fields, **options})
    (flight,) = open_logs([log], topic_map, req.mass)
    return replay_log(flight, req)
