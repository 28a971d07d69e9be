"""Presentation: figures, tables, HTML reports and rerun recordings.

The names below are imported on first use (:mod:`quadlog._lazy`): a module of the package
(``quadlog.report.rmse``) is imported without matplotlib.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from quadlog._lazy import lazy_names

if TYPE_CHECKING:
    from quadlog.report.plots import plot_replay
    from quadlog.report.rmse import (
        RmseError,
        RmseTable,
        log_rmse,
        rmse_table,
    )

__all__ = [
    "RmseError",
    "RmseTable",
    "log_rmse",
    "plot_replay",
    "rmse_table",
]

__getattr__ = lazy_names(
    __name__,
    {
        "plot_replay": "quadlog.report.plots",
        "RmseError": "quadlog.report.rmse",
        "RmseTable": "quadlog.report.rmse",
        "log_rmse": "quadlog.report.rmse",
        "rmse_table": "quadlog.report.rmse",
    },
)
