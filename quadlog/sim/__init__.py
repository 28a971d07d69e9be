"""The closed-loop simulator: scenarios, fields, the compiled engine and the run driver.

The names below are imported on first use (:mod:`quadlog._lazy`): reading a scenario does not
load the compiled engine.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from quadlog._lazy import lazy_names

if TYPE_CHECKING:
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

__getattr__ = lazy_names(
    __name__,
    {
        "Plant": "quadlog.sim.scenario",
        "Scenario": "quadlog.sim.scenario",
        "Vehicle": "quadlog.sim.scenario",
        "find_scenario": "quadlog.sim.scenario",
        "list_scenarios": "quadlog.sim.scenario",
        "load_scenario": "quadlog.sim.scenario",
        "load_vehicle": "quadlog.sim.scenario",
        "SimRun": "quadlog.sim.simulate",
        "rmse": "quadlog.sim.simulate",
        "simulate": "quadlog.sim.simulate",
    },
)
