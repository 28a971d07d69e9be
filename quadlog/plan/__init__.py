"""``quadlog plan``'s numerics: a flight designed so that the quantities asked for (D, the
wind, an autopilot's drag-fusion parameters) are determined, chosen by the expected Fisher
information of the models identify and tune fit (:mod:`quadlog.plan.design`) along legs that
fit the room and the vehicle's limits (:mod:`quadlog.plan.flight`). No I/O: the workflow
(:mod:`quadlog.workflows.plan`) reads the vehicle and writes the missions."""

from quadlog.plan.design import PURPOSES, Plan, PlanError, Prediction, design, evaluate
from quadlog.plan.flight import Leg, Limits, PlanVehicle, Space

__all__ = [
    "PURPOSES",
    "Leg",
    "Limits",
    "Plan",
    "PlanError",
    "PlanVehicle",
    "Prediction",
    "Space",
    "design",
    "evaluate",
]
