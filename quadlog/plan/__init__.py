"""``quadlog plan``'s numerics: a flight designed so that the quantities asked for (D, the
wind, an autopilot's drag-fusion parameters) are determined, chosen by the expected Fisher
information of the models identify and tune fit (:mod:`quadlog.plan.design`) along legs that
fit the room and the vehicle's limits (:mod:`quadlog.plan.flight`); ``design_flight`` is
:func:`quadlog.plan.design.design` (the package's ``design`` stays the module). No I/O: the
workflow (:mod:`quadlog.workflows.plan`) reads the vehicle and writes the missions."""

from quadlog.plan.design import PURPOSES, Plan, PlanError, Prediction, evaluate
from quadlog.plan.design import design as design_flight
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
    "design_flight",
    "evaluate",
]
