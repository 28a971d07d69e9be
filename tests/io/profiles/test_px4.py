"""The PX4 profile's motor commands (``motor_command_i`` from ``actuator_motors``) on the real
ULogs in ../shared/data: one column per channel the log drives, within the topic's own range,
and the other columns unchanged by their addition."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from quadlog.io.containers.ulog import read_ulog
from quadlog.io.profiles.px4 import PX4_PROFILE_TOPICS, ulog_to_flightlog_columns
from tests.paths import SHARED_DATA

ULOGS = SHARED_DATA / "ulog"
CASES = ["fsyrh_octo_log61", "fsyrh_octo_log123", "auterion_quad_nogps"]


def _path(name: str) -> Path:
    p = ULOGS / f"{name}.ulg"
    if not p.exists():
        pytest.skip(f"{p} not present (../shared/data is the project's test material)")
    return p


@pytest.mark.data
@pytest.mark.parametrize("name", CASES)
def test_motor_commands_from_actuator_motors(name: str) -> None:
    raw = read_ulog(_path(name), PX4_PROFILE_TOPICS)
    cols, info = ulog_to_flightlog_columns(raw)
    am = raw.series["actuator_motors"]
    driven = [
        i
        for i in range(16)
        if f"control[{i}]" in am.fields and np.any(np.isfinite(am.field(f"control[{i}]")))
    ]
    names = sorted(c for c in cols if c.startswith("motor_command_"))
    assert len(names) == len(driven) > 0  # 8 on the octocopter, 4 on the quad
    for k, i in enumerate(driven):
        x = cols[f"motor_command_{k + 1}"]
        src = np.nan_to_num(am.field(f"control[{i}]"), nan=0.0)
        # interpolation stays within the topic's own samples' range
        assert float(src.min()) - 1e-12 <= float(x.min()) <= float(x.max()) <= float(src.max())
        assert info["columns"][f"motor_command_{k + 1}"] == f"actuator_motors.control[{i}]"
    # without the topic the profile gives the same other columns, bitwise
    raw.series.pop("actuator_motors")
    cols0, _ = ulog_to_flightlog_columns(raw)
    assert set(cols) - set(cols0) == set(names)
    for c, v in cols0.items():
        assert np.array_equal(cols[c], v), c
