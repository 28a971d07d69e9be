"""Offline replay of recorded flights through the paper's observers and controllers."""

from quadlog.replay.dragfusion import (
    DRAG_ESTIMATORS,
    drag_fusion_replay,
    drag_fusion_replays,
    recommended_parameters,
)
from quadlog.replay.run import (
    ESTIMATORS,
    ReplayError,
    ReplayGains,
    ReplayResult,
    gains_from_file,
    gains_from_spec,
    gains_from_vehicle,
    reference_table_from_log,
    replay,
    what_if,
)

__all__ = [
    "DRAG_ESTIMATORS",
    "ESTIMATORS",
    "ReplayError",
    "ReplayGains",
    "ReplayResult",
    "drag_fusion_replay",
    "drag_fusion_replays",
    "gains_from_file",
    "gains_from_spec",
    "gains_from_vehicle",
    "recommended_parameters",
    "reference_table_from_log",
    "replay",
    "what_if",
]
