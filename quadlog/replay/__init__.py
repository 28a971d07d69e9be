"""Offline replay of recorded flights through the paper's observers and controllers.

The names below are imported on first use (:mod:`quadlog._lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from quadlog._lazy import lazy_names

if TYPE_CHECKING:
    from quadlog.replay.dragfusion import (
        DRAG_ESTIMATORS,
        drag_fusion_replay,
        drag_fusion_replays,
        recommended_parameters,
    )
    from quadlog.replay.run import (
        D_HAT_BOUND,
        ESTIMATORS,
        ReplayError,
        ReplayGains,
        ReplayResult,
        gains_from_file,
        gains_from_spec,
        gains_from_vehicle,
        replay,
    )
    from quadlog.replay.whatif import (
        TOLERANCE,
        flown_method,
        reference_table_from_log,
        what_if,
        wind_for_simulator,
    )

__all__ = [
    "DRAG_ESTIMATORS",
    "D_HAT_BOUND",
    "ESTIMATORS",
    "TOLERANCE",
    "ReplayError",
    "ReplayGains",
    "ReplayResult",
    "drag_fusion_replay",
    "drag_fusion_replays",
    "flown_method",
    "gains_from_file",
    "gains_from_spec",
    "gains_from_vehicle",
    "recommended_parameters",
    "reference_table_from_log",
    "replay",
    "what_if",
    "wind_for_simulator",
]

__getattr__ = lazy_names(
    __name__,
    {
        "DRAG_ESTIMATORS": "quadlog.replay.dragfusion",
        "drag_fusion_replay": "quadlog.replay.dragfusion",
        "drag_fusion_replays": "quadlog.replay.dragfusion",
        "recommended_parameters": "quadlog.replay.dragfusion",
        "D_HAT_BOUND": "quadlog.replay.run",
        "ESTIMATORS": "quadlog.replay.run",
        "ReplayError": "quadlog.replay.run",
        "ReplayGains": "quadlog.replay.run",
        "ReplayResult": "quadlog.replay.run",
        "gains_from_file": "quadlog.replay.run",
        "gains_from_spec": "quadlog.replay.run",
        "gains_from_vehicle": "quadlog.replay.run",
        "replay": "quadlog.replay.run",
        "TOLERANCE": "quadlog.replay.whatif",
        "flown_method": "quadlog.replay.whatif",
        "reference_table_from_log": "quadlog.replay.whatif",
        "what_if": "quadlog.replay.whatif",
        "wind_for_simulator": "quadlog.replay.whatif",
    },
)
