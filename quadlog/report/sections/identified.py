"""The identified-D table: D per vehicle from the excitation flights, with 95 % intervals."""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, TypedDict

if TYPE_CHECKING:
    from quadlog.report.sections.section import Section

__all__ = ["IdentifiedDrag", "identified_d_section"]


class IdentifiedDrag(TypedDict):
    """One vehicle's D as a pipeline's identify stage records it (``tables/identify.json``)."""

    d: list[float]
    d_ci95: list[list[float] | None]
    true_d: list[float]
    scenario: str
    warnings: list[str]


def identified_d_section(results: Mapping[str, IdentifiedDrag]) -> Section:
    """A section from identification results by vehicle (each with ``d``, ``d_ci95``,
    ``true_d`` and ``warnings``, as a pipeline's ``tables/identify.json`` holds them)."""
    rows = []
    notes = []
    for veh, r in results.items():
        for i in (0, 1, 2):
            ci = r["d_ci95"][i]
            rows.append(
                [
                    veh,
                    f"d{i + 1}",
                    f"{r['d'][i]:.4f}",
                    "-" if ci is None else f"{ci[0]:.4f} .. {ci[1]:.4f}",
                    f"{r['true_d'][i]:.4f}",
                ]
            )
        notes += [f"{veh}: {w}" for w in r.get("warnings", [])]
    return {
        "heading": "Drag identified from the excitation flights (used by the controllers)",
        "table": {
            "header": [
                "vehicle",
                "coefficient",
                "identified (1/s)",
                "95 % interval",
                "true (1/s)",
            ],
            "rows": rows,
        },
        "notes": notes,
        "caption": "",
    }
