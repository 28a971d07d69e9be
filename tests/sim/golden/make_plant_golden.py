#!/usr/bin/env python
"""Regenerate ``plant_default_2s.npz``: 2 s flights of four scenarios with today's plant.

It was written from commit dd92f0b (before the ``[plant]`` options existed); the test
``tests/sim/test_plant.py::test_default_plant_is_bitwise_the_model_before_the_options`` holds
every later plant with its options off to it, bit for bit. Regenerate only on a deliberate
change of the default model, and say so in the commit::

    PYTHONPATH=. .venv/bin/python tests/sim/golden/make_plant_golden.py
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate

CASES = (
    ("test1", "baseline"),
    ("test4", "wso"),
    ("excitation-rotordrag", "drag_utilization"),  # rotor-speed-dependent drag
    ("wind-study", "adaptive"),  # quadratic drag on the airspeed norm, normalised thrust
)
OUT = Path(__file__).with_name("plant_default_2s.npz")


def columns(lg: FlightLog) -> np.ndarray:
    """What is compared: true state, thrust and two accelerometer axes, every 5th row."""
    thrust = lg["thrust"] if "thrust" in lg else lg["thrust_normalized"]
    out = np.column_stack(
        [
            lg.vec("p_true"),
            lg.vec("v_true"),
            lg.vec("q_true", ("w", "x", "y", "z")),
            thrust,
            lg["acc_x"],
            lg["acc_z"],
        ]
    )
    return out[::5]


def flights() -> dict[str, np.ndarray]:
    return {
        f"{scen}__{method}": columns(
            simulate(load_scenario(scen), method, seed=3, duration=2.0).log
        )
        for scen, method in CASES
    }


if __name__ == "__main__":
    arrays: dict[str, Any] = flights()
    np.savez_compressed(OUT, **arrays)
    sys.stdout.write(f"wrote {OUT}\n")
