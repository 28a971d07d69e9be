"""The closed-loop simulator: scenarios, fields, the compiled engine and the run driver."""

from quadlog.sim.scenario import (
    Plant,
    Scenario,
    Vehicle,
    find_scenario,
    list_scenarios,
    load_scenario,
    load_vehicle,
)
from quadlog.sim.simulate import SimRun, rmse, simulate

__all__ = [
    "Plant",
    "Scenario",
    "SimRun",
    "Vehicle",
    "find_scenario",
    "list_scenarios",
    "load_scenario",
    "load_vehicle",
    "rmse",
    "simulate",
]
