"""Drag identification: D (mass-normalised, 1/s) from logs, with honest uncertainty.

The names below are imported on first use (:mod:`quadlog._lazy`): ``import
quadlog.identify.plausible`` does not load scipy or numba."""

from __future__ import annotations

from typing import TYPE_CHECKING

from quadlog._lazy import lazy_names

if TYPE_CHECKING:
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

__getattr__ = lazy_names(
    __name__,
    {
        "DragData": "quadlog.identify.fit",
        "DragFit": "quadlog.identify.fit",
        "fit_drag": "quadlog.identify.fit",
        "hac_covariance": "quadlog.identify.fit",
        "Plausibility": "quadlog.identify.plausible",
        "IdentifyError": "quadlog.identify.run",
        "IdentifyOptions": "quadlog.identify.run",
        "IdentifyResult": "quadlog.identify.run",
        "identify": "quadlog.identify.run",
        "options_from_dict": "quadlog.identify.run",
        "Selection": "quadlog.identify.select",
        "select_samples": "quadlog.identify.select",
    },
)
