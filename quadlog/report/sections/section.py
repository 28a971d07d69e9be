"""The shape of a report section, as every section builder returns it and
:func:`quadlog.report.html.build_report_from_rows` shows it."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NotRequired, TypedDict

__all__ = ["LogBlock", "Section", "SectionFigure", "SectionTable"]


class SectionTable(TypedDict):
    """A section's table: the column headings and the rows, cell by cell."""

    header: Sequence[str]
    rows: Sequence[Sequence[object]]


class SectionFigure(TypedDict):
    """One figure of a section: its SVG text and caption."""

    svg: str | None
    caption: str


class Section(TypedDict):
    """One report section: a heading and any of a table, notes, figures (or one ``svg`` with
    its ``caption``); ``missing`` says why the section has nothing to show."""

    heading: str
    missing: NotRequired[str | None]
    table: NotRequired[SectionTable]
    notes: NotRequired[Sequence[str]]
    figures: NotRequired[Sequence[SectionFigure]]
    svg: NotRequired[str | None]
    caption: NotRequired[str]


class LogBlock(TypedDict):
    """The sections of one log in a report (``log_blocks`` of the report builders)."""

    log: str
    sections: Sequence[Section]
