"""Drag identification: D (mass-normalised, 1/s) from logs, with honest uncertainty."""

from quadlog.identify.fit import DragData, DragFit, fit_drag, hac_covariance
from quadlog.identify.plausible import Plausibility
from quadlog.identify.run import (
    IdentifyError,
    IdentifyOptions,
    IdentifyResult,
    identify,
    options_from_dict,
)
from quadlog.identify.select import Selection, select_samples

__all__ = [
    "DragData",
    "DragFit",
    "IdentifyError",
    "IdentifyOptions",
    "IdentifyResult",
    "Plausibility",
    "Selection",
    "fit_drag",
    "hac_covariance",
    "identify",
    "options_from_dict",
    "select_samples",
]
