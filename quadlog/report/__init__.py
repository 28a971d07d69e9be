"""Presentation: figures (tables, HTML reports and rerun recordings are still to come)."""

from quadlog.report.plots import plot_replay

__all__ = ["plot_replay"]
