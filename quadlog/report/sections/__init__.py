"""Report sections built from results given as plain data (rows, dicts, SVG text): each is a
``{"heading", "table", "notes", "svg", "caption"}`` dict for
:func:`quadlog.report.html.build_report_from_rows`'s ``extra_sections``. Nothing here reads a
pipeline's files or computes its science: the caller passes the results in."""

from quadlog.report.sections.crosscheck import cross_check_section
from quadlog.report.sections.data import data_section
from quadlog.report.sections.fleet import fleet_section
from quadlog.report.sections.identification import identification_section
from quadlog.report.sections.identified import identified_d_section
from quadlog.report.sections.observers import observers_section
from quadlog.report.sections.tracking import tracking_section
from quadlog.report.sections.tuning import tuning_section
from quadlog.report.sections.wind import wind_band_section, wind_estimates_section

__all__ = [
    "cross_check_section",
    "data_section",
    "fleet_section",
    "identification_section",
    "identified_d_section",
    "observers_section",
    "tracking_section",
    "tuning_section",
    "wind_band_section",
    "wind_estimates_section",
]
