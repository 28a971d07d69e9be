"""The wind cross-checks of one recorded flight: every estimate with its interval, and the
verdict per pair and component (:mod:`quadlog.workflows.crosscheck` computes them)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Protocol

if TYPE_CHECKING:
    from quadlog.report.sections.section import Section

__all__ = ["CheckLike", "SourceLike", "cross_check_section"]


class SourceLike(Protocol):
    """What is read of one wind estimate (:class:`~quadlog.workflows.crosscheck.WindSource`):
    per component the value and 95 % half-width (NED, m/s), how it was found, or why not."""

    @property
    def name(self) -> str: ...
    @property
    def value(self) -> Sequence[float | None]: ...
    @property
    def half_width(self) -> Sequence[float | None]: ...
    @property
    def how(self) -> str: ...
    @property
    def missing(self) -> str | None: ...


class CheckLike(Protocol):
    """What is read of one verdict (:class:`~quadlog.workflows.crosscheck.CrossCheck`)."""

    @property
    def a(self) -> str: ...
    @property
    def b(self) -> str: ...
    @property
    def component(self) -> str: ...
    @property
    def agree(self) -> bool: ...
    @property
    def verdict(self) -> str: ...
    @property
    def causes(self) -> Sequence[str]: ...


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:+.2f}"


def cross_check_section(sources: Sequence[SourceLike], checks: Sequence[CheckLike]) -> Section:
    """``sources``: :class:`~quadlog.workflows.crosscheck.WindSource`-like objects (``name``,
    ``value``, ``half_width``, ``how``, ``missing``); ``checks``: the verdicts (``a``, ``b``,
    ``component``, ``verdict``, ``causes``)."""
    heading = "Wind cross-checks"
    given = [s for s in sources if s.missing is None]
    if len(given) < 2:
        why = "; ".join(f"{s.name}: {s.missing}" for s in sources if s.missing) or "one estimate"
        return {"heading": heading, "missing": f"fewer than two wind estimates ({why})"}
    notes = []
    for s in sources:
        if s.missing is not None:
            notes.append(f"{s.name}: none ({s.missing})")
            continue
        cells = []
        for c, v, h in zip("xyz", s.value, s.half_width, strict=True):
            if v is not None:
                cells.append(f"{c} {_num(v)}" + ("" if h is None else f" +- {h:.2f}"))
        notes.append(f"{s.name} (NED, m/s, 95 %): {', '.join(cells)}; {s.how}")
    rows = [[f"{c.a} / {c.b}", c.component, c.verdict, "; ".join(c.causes)] for c in checks]
    bad = [c for c in checks if not c.agree]
    notes.append(
        f"{len(bad)} of {len(checks)} comparisons disagree beyond both intervals"
        if bad
        else f"all {len(checks)} comparisons agree within their intervals"
    )
    return {
        "heading": heading,
        "table": {"header": ["pair", "component", "verdict", "likely cause"], "rows": rows},
        "notes": notes,
    }
