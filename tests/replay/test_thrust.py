"""Replay's applied thrust: measured rotor speeds first, then ``-acc_z`` where ``d3 = 0``,
then the command, and the summary says which."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.typing import NDArray

from quadlog.model.flightlog import FlightLog
from quadlog.replay import ReplayError, ReplayResult, gains_from_vehicle, replay
from quadlog.sim import load_scenario, simulate


@pytest.fixture(scope="module")
def hover() -> FlightLog:
    return simulate(load_scenario("hover"), "drag_utilization", seed=2, duration=12.0).log


def _without(lg: FlightLog, prefix: str) -> FlightLog:
    return FlightLog({k: lg[k] for k in lg.columns if not k.startswith(prefix)}, lg.meta)


def _f_per_m(r: ReplayResult, lg: FlightLog, m: float) -> NDArray[np.float64]:
    """The thrust per mass the replay applied, back from its ``f_applied = -f b3``."""
    from quadlog.core.rotations import quat_to_rot

    b3 = quat_to_rot(lg.q)[:, :, 2]
    f = np.stack([r.columns[f"f_applied_{c}"] for c in "xyz"], axis=1)
    out: NDArray[np.float64] = -np.einsum("ni,ni->n", f, b3) / m
    return out


def test_preference_rotor_speeds_then_acc_z_then_command(hover: FlightLog) -> None:
    g = gains_from_vehicle("5inch")
    d0 = [0.28, 0.26, 0.0]
    m = float(hover.meta.mass or 1.0)
    r = replay(hover, d0, g, estimators=["wso"], methods=[])
    assert r.summary.thrust_source == "rotor_speeds"
    assert r.to_dict()["thrust_source"] == "rotor_speeds"
    assert "measured rotor speeds" in str(r.summary.thrust)
    no_rotors = _without(hover, "rotor_speed_")
    r = replay(no_rotors, d0, g, estimators=["wso"], methods=[])
    assert r.summary.thrust_source == "acc_z"
    # d3 = 0: the body-z specific force is the thrust per mass, exactly
    np.testing.assert_allclose(_f_per_m(r, hover, m), -hover["acc_z"], rtol=1e-12, atol=1e-12)
    r = replay(no_rotors, [0.28, 0.26, 0.1], g, estimators=["wso"], methods=[])
    assert r.summary.thrust_source == "command"
    assert "commanded thrust" in str(r.summary.thrust)
    np.testing.assert_allclose(_f_per_m(r, hover, m), hover["thrust"] / m, rtol=1e-12)


def test_a_forced_source_the_log_cannot_give_is_refused(hover: FlightLog) -> None:
    g = gains_from_vehicle("5inch")
    with pytest.raises(ReplayError, match="rotor_speeds: no rotor_speed_"):
        replay(_without(hover, "rotor_speed_"), [0.28, 0.26, 0.0], g, thrust_source="rotor_speeds")
    with pytest.raises(ReplayError, match=r"acc_z needs d3 = 0 .*d3 = 0\.1"):
        replay(hover, [0.28, 0.26, 0.1], g, thrust_source="acc_z")
    with pytest.raises(ReplayError, match="--thrust-source"):
        replay(hover, [0.28, 0.26, 0.0], g, thrust_source="guess")
