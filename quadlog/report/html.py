"""The self-contained HTML report: styles inline, figures as inline SVG, no network requests.

Every string that comes from a log (sources, scenario and method names, metadata) goes through
Jinja2's autoescaping; only the SVG the project renders itself is inserted as markup.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadlog._version import software_version
from quadlog.model.flightlog import FlightLog
from quadlog.report import figures
from quadlog.report.rmse import RmseTable, log_row, table_from_rows

__all__ = [
    "FigureJob",
    "build_report",
    "build_report_from_rows",
    "draw_figure",
    "figure_jobs",
    "log_facts",
    "template_dir",
]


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


FigureJob = tuple[str, str, dict[str, Any]]
"""A report figure to draw: its key (``topview_G``, ``rmse_G``, ``improvement``), its kind
and its inputs as plain data (numbers, names, log paths), so it can be drawn anywhere."""


def _paper_of(
    group: str, group_by: str, papers: Mapping[str, Mapping[str, float]] | None
) -> dict[str, float]:
    if papers is not None and group in papers:
        return dict(papers[group])
    return _paper_rmse(group) if group_by == "scenario" else {}


def figure_jobs(
    table: RmseTable,
    group_by: str = "scenario",
    *,
    papers: Mapping[str, Mapping[str, float]] | None = None,
    titles: Mapping[str, str] | None = None,
) -> list[FigureJob]:
    """The figures of the report on ``table`` (grouped by ``group_by``), in the order it
    shows them: per group
    the top view of each method's median run and the RMSE bars (beside ``papers[group]``, or
    the bundled scenario's Table II values), then the improvement chart (Fig. 7). Each is
    drawn by :func:`draw_figure`, in this process or as a Dask task."""
    jobs: list[FigureJob] = []
    improvements: dict[str, dict[str, float]] = {}
    proposed_all: str | None = None
    for g in table.groups:
        name = g["group"]
        members = [
            r for r in table.rows if (name == "all" or str(r[group_by] or "unknown") == name)
        ]
        median_logs = {}
        for m in g["median_rmse_m"]:  # the median run of each method, as the paper shows it
            cands = sorted(
                (r for r in members if r["method"] == m and not r.get("diverged")),
                key=lambda r: r["rmse_m"],
            )
            if cands:
                median_logs[m] = str(cands[len(cands) // 2]["log"])
        if median_logs:
            jobs.append((f"topview_{name}", "topview", {"logs": median_logs}))
        paper = _paper_of(name, group_by, papers)
        jobs.append(
            (
                f"rmse_{name}",
                "rmse_bars",
                {
                    "median": dict(g["median_rmse_m"]),
                    "paper": paper or None,
                    "title": (titles or {}).get(name, ""),
                },
            )
        )
        if g["improvement_percent"]:
            improvements[name] = dict(g["improvement_percent"])
            proposed_all = proposed_all or g["proposed"]
    if improvements and proposed_all:
        jobs.append(
            ("improvement", "improvement", {"improvement": improvements, "proposed": proposed_all})
        )
    return jobs


def draw_figure(
    kind: str,
    spec: dict[str, Any],
    stem: str | Path | None = None,
    load: Callable[[str], FlightLog | None] | None = None,
) -> str | None:
    """One figure (a :data:`FigureJob`'s kind and inputs, or ``wind_band`` with ``t``, ``runs`` and
    ``truth``) as SVG text, and with ``stem`` also written to ``stem.svg`` and (but for the
    top views, whose SVG is the one to zoom into) ``stem.png``, atomically. ``load`` reads a
    log (default: from its file). None: nothing to draw (no median run has a desired path)."""
    if kind == "topview":
        if load is None:
            from quadlog.io import read_log

            load = read_log
        chosen = {}
        for method, src in spec["logs"].items():
            lg = load(src)
            if lg is not None and lg.has("p_d"):
                chosen[method] = lg
        if not chosen:
            return None
        fig = figures.trajectory_topview(chosen)
    elif kind == "rmse_bars":
        fig = figures.rmse_bars(spec["median"], spec["paper"], title=spec["title"])
    elif kind == "improvement":
        fig = figures.improvement_chart(spec["improvement"], spec["proposed"])
    elif kind == "wind_band":
        fig = figures.wind_band(
            np.asarray(spec["t"], dtype=np.float64),
            np.asarray(spec["runs"], dtype=np.float64),
            truth=spec["truth"],
        )
    else:
        raise ValueError(f"draw_figure: unknown kind {kind!r}")
    svg = figures.to_svg(fig)
    if stem is not None:
        from quadlog.io.atomic import atomic_output

        stem = Path(stem)
        with atomic_output(stem.with_suffix(".svg")) as tmp:
            tmp.write_text(svg, encoding="utf-8")
        if kind != "topview":  # the PNG of the five path panels took 0.3 s of their 0.9 s
            # the layout the SVG was drawn with, kept: constrained layout is not worked out
            # again for the PNG
            fig.set_layout_engine("none")
            with atomic_output(stem.with_suffix(".png")) as tmp:
                fig.savefig(tmp, format="png", dpi=120)
    return svg


def build_report_from_rows(
    rows: Sequence[dict[str, Any]],
    facts: Sequence[dict[str, Any]],
    load: Callable[[str], FlightLog | None],
    title: str = "quadlog report",
    group_by: str = "scenario",
    settings: dict[str, Any] | None = None,
    extra_sections: Sequence[dict[str, Any]] = (),
    *,
    papers: Mapping[str, Mapping[str, float]] | None = None,
    titles: Mapping[str, str] | None = None,
    svgs: Mapping[str, str | None] | None = None,
) -> str:
    """The report from per-log rows (``log_row``) and facts (``log_facts``), computed wherever
    the logs are (Dask workers in a pipeline). ``svgs`` are the :func:`figure_jobs` figures
    already drawn, by key (a pipeline draws them as Dask tasks); without them they are drawn
    here, ``load(source)`` giving the few logs they show (the median run of each method)."""
    from jinja2 import Environment, FileSystemLoader, select_autoescape

    table = table_from_rows(rows, group_by)
    if svgs is None:
        svgs = {
            key: draw_figure(kind, spec, load=load)
            for key, kind, spec in figure_jobs(table, group_by, papers=papers, titles=titles)
        }
    groups = []
    warnings: list[str] = []
    improved = False
    for g in table.groups:
        paper = _paper_of(g["group"], group_by, papers)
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
        top = svgs.get(f"topview_{g['group']}")
        if top:
            figs.append(
                {
                    "svg": top,
                    "caption": "Top view, desired (dashed) and actual path; the median run of "
                    "each method.",
                }
            )
        bars = svgs.get(f"rmse_{g['group']}")
        if bars:
            figs.append(
                {
                    "svg": bars,
                    "caption": "Median RMSE per method"
                    + (" beside the paper's Table II." if paper else "."),
                }
            )
        improved = improved or bool(g["improvement_percent"])
        groups.append(
            {
                "group": g["group"],
                "proposed": g["proposed"],
                "paper": bool(paper),
                "rows": rows,
                "figures": figs,
            }
        )
    chart = svgs.get("improvement")
    if improved and chart:
        groups.append(
            {
                "group": "improvement",
                "proposed": next(g["proposed"] for g in table.groups if g["improvement_percent"]),
                "paper": False,
                "rows": [],
                "figures": [
                    {
                        "svg": chart,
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
        n_div = sum((g.get("diverged") or {}).values())
        div = f", {n_div} diverged run(s) left out" if n_div else ""
        if not g["median_rmse_m"]:
            summary.append(f"{group_by} {g['group']}: every run diverged{div}")
            continue
        best = min(g["median_rmse_m"].items(), key=lambda kv: kv[1])
        summary.append(
            f"{group_by} {g['group']}: lowest median RMSE {best[1]:.4f} m with {best[0]} "
            f"({sum(g['runs'].values())} runs{div})"
        )
    for r in table.rows:
        if r.get("diverged"):
            warnings.append(f"{r['log']}: {r['rmse_reason']}; left out of the medians")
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
