"""The self-contained HTML report: styles inline, figures as inline SVG, no network requests.

Every string that comes from a log (sources, scenario and method names, metadata) goes through
Jinja2's autoescaping; only the SVG the project renders itself is inserted as markup.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from quadlog._version import software_version
from quadlog.model.flightlog import FlightLog
from quadlog.report import figures
from quadlog.report.rmse import log_row, table_from_rows

__all__ = ["build_report", "build_report_from_rows", "log_facts", "template_dir"]


def template_dir() -> Path:
    here = Path(__file__).resolve().parent.parent
    for cand in (here.parent / "reports" / "templates", here / "_data" / "templates"):
        if (cand / "report.html.j2").is_file():
            return cand
    msg = "report template report.html.j2 not found (package installed without its data?)"
    raise FileNotFoundError(msg)


def _sha256(path: str) -> tuple[str | None, int | None]:
    p = Path(path)
    if not p.is_file():
        return None, None
    h = hashlib.sha256()
    with p.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest(), p.stat().st_size


def _paper_rmse(scenario: str | None) -> dict[str, float]:
    if not scenario:
        return {}
    try:
        from quadlog.sim import load_scenario

        paper = load_scenario(scenario).paper.get("rmse", {})
    except Exception:
        return {}
    return dict(paper) if isinstance(paper, dict) else {}


def log_facts(log: FlightLog) -> dict[str, Any]:
    """What the report lists about one input: its path, SHA-256, size and reader warnings."""
    digest, size = _sha256(log.source)
    return {
        "path": log.source,
        "sha256": digest or "(not a file)",
        "size": size or "",
        "warnings": [str(w) for w in log.meta.extra.get("reader_warnings", []) or []],
    }


def build_report(
    logs: Sequence[FlightLog],
    title: str = "quadlog report",
    group_by: str = "scenario",
    settings: dict[str, Any] | None = None,
    extra_sections: Sequence[dict[str, Any]] = (),
) -> str:
    """The report as one HTML string; ``extra_sections`` add figures (heading, svg, caption)."""
    by_source = {lg.source: lg for lg in logs}
    return build_report_from_rows(
        [log_row(lg) for lg in logs],
        [log_facts(lg) for lg in logs],
        by_source.get,
        title,
        group_by,
        settings,
        extra_sections,
    )


def build_report_from_rows(
    rows: Sequence[dict[str, Any]],
    facts: Sequence[dict[str, Any]],
    load: Callable[[str], FlightLog | None],
    title: str = "quadlog report",
    group_by: str = "scenario",
    settings: dict[str, Any] | None = None,
    extra_sections: Sequence[dict[str, Any]] = (),
) -> str:
    """The report from per-log rows (``log_row``) and facts (``log_facts``), computed wherever
    the logs are (Dask workers in a pipeline); ``load(source)`` gives the few logs the figures
    draw (the median run of each method)."""
    from jinja2 import Environment, FileSystemLoader, select_autoescape

    table = table_from_rows(rows, group_by)
    groups = []
    warnings: list[str] = []
    improvements: dict[str, dict[str, float]] = {}
    proposed_all: str | None = None
    for g in table.groups:
        members = [
            r
            for r in table.rows
            if (g["group"] == "all" or str(r[group_by] or "unknown") == g["group"])
        ]
        paper = _paper_rmse(g["group"]) if group_by == "scenario" else {}
        rows = []
        for m, v in sorted(g["median_rmse_m"].items(), key=lambda kv: kv[1]):
            imp = (g["improvement_percent"] or {}).get(m)
            rows.append(
                {
                    "method": m,
                    "rmse": v,
                    "runs": g["runs"][m],
                    "paper": f"{paper[m]:.4f}" if m in paper else "-",
                    "improvement": "" if imp is None else f"{imp:+.1f} %",
                    "cls": "" if imp is None else ("better" if imp < 0 else "worse"),
                }
            )
        figs = []
        # median run of each method for the trajectory figure (as the paper shows it)
        chosen: dict[str, FlightLog] = {}
        for m in g["median_rmse_m"]:
            cands = sorted((r for r in members if r["method"] == m), key=lambda r: r["rmse_m"])
            if cands:
                lg = load(cands[len(cands) // 2]["log"])
                if lg is not None and lg.has("p_d"):
                    chosen[m] = lg
        if chosen:
            figs.append(
                {
                    "svg": figures.to_svg(figures.trajectory_topview(chosen)),
                    "caption": "Top view, desired (dashed) and actual path; the median run of "
                    "each method.",
                }
            )
        figs.append(
            {
                "svg": figures.to_svg(figures.rmse_bars(g["median_rmse_m"], paper or None)),
                "caption": "Median RMSE per method"
                + (" beside the paper's Table II." if paper else "."),
            }
        )
        if g["improvement_percent"]:
            improvements[g["group"]] = g["improvement_percent"]
            proposed_all = proposed_all or g["proposed"]
        groups.append(
            {
                "group": g["group"],
                "proposed": g["proposed"],
                "paper": bool(paper),
                "rows": rows,
                "figures": figs,
            }
        )
    if improvements and proposed_all:
        groups.append(
            {
                "group": "improvement",
                "proposed": proposed_all,
                "paper": False,
                "rows": [],
                "figures": [
                    {
                        "svg": figures.to_svg(
                            figures.improvement_chart(improvements, proposed_all)
                        ),
                        "caption": "Change of the proposed method's RMSE relative to "
                        "each compared method (paper Fig. 7; negative is "
                        "better).",
                    }
                ],
            }
        )
    for sec in extra_sections:
        groups.append(
            {
                "group": sec["heading"],
                "heading": sec["heading"],
                "proposed": None,
                "paper": False,
                "rows": [],
                "table": sec.get("table"),
                "notes": sec.get("notes", []),
                "figures": [{"svg": sec["svg"], "caption": sec["caption"]}]
                if sec.get("svg")
                else [],
            }
        )
    summary = []
    for g in table.groups:
        best = min(g["median_rmse_m"].items(), key=lambda kv: kv[1])
        summary.append(
            f"{group_by} {g['group']}: lowest median RMSE {best[1]:.4f} m with {best[0]} "
            f"({sum(g['runs'].values())} runs)"
        )
    for f in facts:
        warnings += [f"{f['path']}: {w}" for w in f["warnings"]]
    inputs = [{k: f[k] for k in ("path", "sha256", "size")} for f in facts]
    env = Environment(
        loader=FileSystemLoader(str(template_dir())), autoescape=select_autoescape(["html", "j2"])
    )
    tpl = env.get_template("report.html.j2")
    return tpl.render(
        title=title,
        version=software_version(),
        n_logs=len(rows),
        generated=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        summary=summary,
        warnings=warnings,
        groups=groups,
        group_by=group_by,
        rows=table.rows,
        inputs=inputs,
        settings=json.dumps(settings or {}, indent=2, default=str),
    )


def fleet_section(path: str | Path, z: float = 3.0) -> dict[str, Any]:
    """A report section from ``fleet.parquet``: one row per log, errors, drift flags, figure."""
    import pyarrow.parquet as pq

    from quadlog.batch import drift_check
    from quadlog.io.errors import LogReadError

    try:
        rows = pq.read_table(str(path)).to_pylist()
    except (OSError, ValueError) as err:
        raise LogReadError(str(path), f"not a fleet table: {err}") from None
    drift = {d["log"]: d for d in drift_check(rows, z)}

    def fmt(r: dict[str, Any], k: str) -> str:
        v = r.get(k)
        if v is None:
            return "-"
        lo, hi = r.get(f"{k}_lo"), r.get(f"{k}_hi")
        return f"{v:.4f}" + ("" if lo is None else f" [{lo:.4f}, {hi:.4f}]")

    def wind(r: dict[str, Any]) -> str:
        for pre, what in (("wso_wind", "WSO"), ("wind", "fit")):
            x, y = r.get(f"{pre}_x"), r.get(f"{pre}_y")
            if x is not None and y is not None:
                frac = r.get("wso_unsettled_fraction") if pre == "wso_wind" else None
                late = f", {100 * frac:.0f} % unsettled" if frac is not None and frac > 0.02 else ""
                return f"{x:+.2f}, {y:+.2f} ({what}{late})"
        return "-"

    table_rows = [
        [
            Path(str(r["log"])).name,
            str(r.get("vehicle") or "-"),
            fmt(r, "d1"),
            fmt(r, "d2"),
            wind(r),
            "drift: " + drift[r["log"]]["detail"]
            if drift.get(r["log"], {}).get("drift")
            else (r.get("error") or "ok"),
        ]
        for r in rows
    ]
    return {
        "heading": f"Fleet: {len(rows)} logs, {sum(r.get('error') is not None for r in rows)} "
        "with errors",
        "table": {
            "header": [
                "log",
                "vehicle",
                "d1 (1/s) [95 %]",
                "d2 (1/s) [95 %]",
                "wind x, y (m/s, NED)",
                "status",
            ],
            "rows": table_rows,
        },
        "svg": figures.to_svg(figures.fleet_drift(rows)),
        "caption": "D per flight with 95 % intervals, per vehicle in time order. Wind: the "
        "WSO replayed with the flight's own D (mean of the last 5 s; 'unsettled': the part of "
        "a constant wind its start-up transient still hides there), else the constant wind "
        "fitted with D.",
    }
