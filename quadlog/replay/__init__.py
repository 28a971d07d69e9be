"""Offline replay of recorded flights through the paper's observers and controllers."""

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
