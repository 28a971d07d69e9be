"""Presentation: figures (tables, HTML reports and rerun recordings are still to come)."""

from quadlog.report.plots import plot_replay
from quadlog.report.rmse import RmseError, RmseTable, log_rmse, rmse_table

__all__ = ["RmseError", "RmseTable", "log_rmse", "plot_replay", "rmse_table"]
