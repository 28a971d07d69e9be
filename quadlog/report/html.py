"""The self-contained HTML report: styles inline, figures as inline SVG, no network requests.

Every string that comes from a log (sources, scenario and method names, metadata) goes through
Jinja2's autoescaping; only the SVG the project renders itself is inserted as markup.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import hashlib
import json
import os
import threading
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from quadlog._version import software_version
from quadlog.model.flightlog import FlightLog
from quadlog.report import figures
from quadlog.report.claims import bootstrap_text, improvement_text, summary_line
from quadlog.report.rmse import RmseRow, RmseTable, log_row, table_from_rows

if TYPE_CHECKING:
    from quadlog.report.sections.section import LogBlock, Section

__all__ = [
    "FigureJob",
    "build_report",
    "build_report_from_rows",
    "draw_figure",
    "figure_jobs",
    "log_facts",
    "prefetch",
    "template_dir",
]


def template_dir() -> Path:
    here = Path(__file__).resolve().parent.parent
    for cand in (here.parent / "reports" / "templates", here / "_data" / "templates"):
        if (cand / "report.html.j2").is_file():
            return cand
    msg = "report template report.html.j2 not found (package installed without its data?)"
    raise FileNotFoundError(msg)


def magnitudes_note() -> str | None:
    """Why simulated RMSEs differ from the paper's measured ones: the "Magnitudes" finding of
    ``datasets/scenarios/README.md`` (None where the scenarios' README is not installed)."""
    import re

    readme = template_dir().parent.parent / "datasets" / "scenarios" / "README.md"
    if not readme.is_file():
        return None
    m = re.search(
        r"\*\*Magnitudes\.\*\*(.*?)(?=\n\d+\. \*\*|\n\n|\Z)", readme.read_text("utf-8"), re.S
    )
    return None if m is None else "Beside the paper: " + " ".join(m.group(1).split())


def _hash_file(p: Path) -> str:
    h = hashlib.sha256()
    with p.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_DIGESTS: dict[tuple[str, int, int], Future[str]] = {}
_DIGESTS_LOCK = threading.Lock()


def _digest(p: Path) -> Future[str]:
    """The SHA-256 of ``p`` as a future: begun by :func:`prefetch` (beside reading the logs),
    else now; keyed by the file's path, size and modification time."""
    st = p.stat()
    key = (str(p.resolve()), st.st_size, st.st_mtime_ns)
    with _DIGESTS_LOCK:
        fut = _DIGESTS.get(key)
        if fut is not None:
            return fut
        fut = Future()
        _DIGESTS[key] = fut
    try:
        fut.set_result(_hash_file(p))
    except OSError as err:
        fut.set_exception(err)
    return fut


def _sha256(path: str) -> tuple[str | None, int | None]:
    p = Path(path)
    if not p.is_file():
        return None, None
    try:
        return _digest(p).result(), p.stat().st_size
    finally:
        with _DIGESTS_LOCK:  # kept only until used: a later report hashes the file again
            for k in [k for k, f in _DIGESTS.items() if k[0] == str(p.resolve()) and f.done()]:
                del _DIGESTS[k]


def _prefetch_work(paths: Sequence[str]) -> None:
    import matplotlib.backends.backend_svg
    import matplotlib.figure  # noqa: F401

    for path in paths:
        p = Path(path)
        with contextlib.suppress(OSError):
            if p.is_file():
                _digest(p)


def prefetch(paths: Sequence[str | os.PathLike[str]]) -> None:
    """Begin, in a background thread, what a report of ``paths`` needs that does not depend
    on reading them: importing matplotlib and the SHA-256 of each input file (the provenance
    table). Reading a log spends its time in Arrow, numpy and hashlib code that releases the
    GIL, so on two cores this runs beside it (about 1 s of a one-hour log's report)."""
    threading.Thread(
        target=_prefetch_work, args=([os.fspath(p) for p in paths],), name="quadlog-prefetch"
    ).start()


class LogFacts(TypedDict):
    """What the report lists about one input (:func:`log_facts`)."""

    path: str
    sha256: str
    size: int | str
    warnings: list[str]


def log_facts(log: FlightLog) -> LogFacts:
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
    settings: Mapping[str, object] | None = None,
    extra_sections: Sequence[Section] = (),
    log_blocks: Sequence[LogBlock] = (),
    papers: Mapping[str, Mapping[str, float]] | None = None,
) -> str:
    """The report as one HTML string; ``papers``: the paper's RMSE per group, shown beside the
    simulated ones; ``extra_sections`` add figures (heading, svg, caption);
    ``log_blocks`` are per-log sections (``{"log", "sections"}``, see
    :mod:`quadlog.report.sections`). The RMSE comparison is over the simulated runs (logs with
    a method and setpoints); a recorded flight's tracking error is in its own block."""
    by_source = {lg.source: lg for lg in logs}
    return build_report_from_rows(
        [log_row(lg) for lg in logs if lg.has("p_d") and lg.meta.method is not None],
        [log_facts(lg) for lg in logs],
        by_source.get,
        title,
        group_by,
        settings,
        extra_sections,
        log_blocks=log_blocks,
        papers=papers,
    )


def _block(sec: Section) -> dict[str, object]:
    """A section dict as the template shows it (one ``figures`` list, ``missing`` or not)."""
    figs: list[dict[str, object]] = [
        {**f, **figures.captioned(f["svg"], f.get("caption", ""))} for f in sec.get("figures") or []
    ]
    if sec.get("svg"):
        figs.append(figures.captioned(sec["svg"], sec.get("caption", "")))
    return {
        "heading": sec["heading"],
        "missing": sec.get("missing"),
        "table": sec.get("table"),
        "notes": list(sec.get("notes") or []),
        "figures": figs,
    }


FigureJob = tuple[str, str, dict[str, Any]]
"""A report figure to draw: its key (``error_G``, ``rmse_G``, ``improvement_G``), its kind
and its inputs as plain data (numbers, names, log paths), so it can be drawn anywhere."""


def _paper_of(
    group: str, group_by: str, papers: Mapping[str, Mapping[str, float]] | None
) -> dict[str, float]:
    if papers is not None and group in papers:
        return dict(papers[group])
    return {}


def figure_jobs(
    table: RmseTable,
    group_by: str = "scenario",
    *,
    papers: Mapping[str, Mapping[str, float]] | None = None,
    titles: Mapping[str, str] | None = None,
) -> list[FigureJob]:
    """The figures of the report on ``table`` (grouped by ``group_by``), in the order it
    shows them: per group the tracking error over time of each method's median run, the RMSE
    bars (beside ``papers[group]``, the paper's Table II values the caller gives) and the
    improvement chart (Fig. 7) of its proposed method. Each is
    drawn by :func:`draw_figure`, in this process or as a Dask task."""
    jobs: list[FigureJob] = []
    for g in table.groups:
        name = g.group
        members = [r for r in table.rows if r.group_key(group_by) == name]
        median_logs = {}
        for m in g.median_rmse_m:  # the median run of each method, as the paper shows it
            cands = sorted(
                (r for r in members if r.method == m and r.rmse_m is not None),
                key=lambda r: float(r.rmse_m or 0.0),
            )
            if cands:
                median_logs[m] = str(cands[len(cands) // 2].log)
        if median_logs:
            jobs.append((f"error_{name}", "tracking_error", {"logs": median_logs}))
            k = figures.error_magnification(g.median_rmse_m)
            jobs.append((f"topview_{name}", "topview", {"logs": median_logs, "magnify": k}))
        paper = _paper_of(name, group_by, papers)
        jobs.append(
            (
                f"rmse_{name}",
                "rmse_bars",
                {
                    "median": dict(g.median_rmse_m),
                    "paper": paper or None,
                    "title": (titles or {}).get(name, ""),
                    "ci95": dict(g.intervals.median_rmse_ci95),
                },
            )
        )
        if g.improvement_percent:
            jobs.append(
                (
                    f"improvement_{name}",
                    "improvement",
                    {
                        "improvement": {name: dict(g.improvement_percent)},
                        "proposed": g.proposed,
                        "ci95": {name: dict(g.intervals.improvement_ci95 or {})},
                        "title": (titles or {}).get(name, ""),
                    },
                )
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
    if kind in ("topview", "tracking_error"):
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
        if kind == "topview":
            fig = figures.trajectory_topview(chosen, magnify=float(spec.get("magnify", 1.0)))
        else:
            fig = figures.tracking_error_by_method(chosen)
    elif kind == "rmse_bars":
        fig = figures.rmse_bars(
            spec["median"], spec["paper"], title=spec["title"], ci95=spec.get("ci95")
        )
    elif kind == "improvement":
        fig = figures.improvement_chart(
            spec["improvement"],
            spec["proposed"],
            ci95=spec.get("ci95"),
            title=spec.get("title", ""),
        )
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


def _improvement_class(imp: float | None, distinguishable: bool | None) -> str:
    if imp is None or not distinguishable:
        return ""
    return "better" if imp < 0 else "worse"


def build_report_from_rows(
    rows: Sequence[RmseRow],
    facts: Sequence[LogFacts],
    load: Callable[[str], FlightLog | None],
    title: str = "quadlog report",
    group_by: str = "scenario",
    settings: Mapping[str, object] | None = None,
    extra_sections: Sequence[Section] = (),
    *,
    papers: Mapping[str, Mapping[str, float]] | None = None,
    titles: Mapping[str, str] | None = None,
    svgs: Mapping[str, str | None] | None = None,
    log_blocks: Sequence[LogBlock] = (),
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
    groups: list[dict[str, Any]] = []
    warnings: list[str] = []
    for g in table.groups:
        paper = _paper_of(g.group, group_by, papers)
        group_rows = []
        med_ci = g.intervals.median_rmse_ci95
        imp_ci = g.intervals.improvement_ci95 or {}
        dist = g.intervals.improvement_distinguishable or {}
        for m, v in sorted(g.median_rmse_m.items(), key=lambda kv: kv[1]):
            imp = (g.improvement_percent or {}).get(m)
            ci = med_ci.get(m)
            ici = imp_ci.get(m)
            group_rows.append(
                {
                    "method": figures.method_label(m),
                    "rmse": v,
                    "ci": "-" if ci is None else f"{ci[0]:.4f} .. {ci[1]:.4f}",
                    "runs": g.runs[m],
                    "paper": f"{paper[m]:.4f}" if m in paper else "-",
                    "improvement": improvement_text(imp, ici, dist.get(m)),
                    "cls": _improvement_class(imp, dist.get(m)),
                }
            )
        figs = []
        top = svgs.get(f"error_{g.group}")
        if top:
            figs.append(
                figures.captioned(
                    top,
                    "Tracking error over time of the median run of each method: "
                    "the 3-D error norm and the radial error (outside the circle positive).",
                )
            )
        view = svgs.get(f"topview_{g.group}")
        if view:
            k = figures.error_magnification(g.median_rmse_m)
            figs.append(
                figures.captioned(
                    view,
                    "Top view (east right, north up) of the median run of each "
                    f"method with the error magnified {k:g} times: the dashed line is the "
                    f"desired path p_d, the solid one p_d + {k:g} (p - p_d), so an error of "
                    f"1 cm is drawn as {k:g} cm (k = {k:g} shows the largest median RMSE "
                    "as at most 0.25 m).",
                )
            )
        bars = svgs.get(f"rmse_{g.group}")
        if bars:
            figs.append(
                {
                    "svg": bars,
                    "caption": "Median RMSE per method with its 95 % bootstrap interval"
                    + (" beside the paper's Table II." if paper else "."),
                }
            )
        chart = svgs.get(f"improvement_{g.group}")
        if chart and g.improvement_percent and g.proposed:
            figs.append(
                {
                    "svg": chart,
                    "caption": f"Change of {figures.method_label(g.proposed)}'s median "
                    "RMSE relative to each compared method, with 95 % bootstrap intervals "
                    "(paper Fig. 7; negative is better; a bar whose interval covers zero is "
                    "not distinguishable).",
                }
            )
        notes = []
        if paper and not any(x.get("paper") for x in groups):
            note = magnitudes_note()
            notes += [note] if note else []
        groups.append(
            {
                "group": g.group,
                "notes": notes,
                "proposed": figures.method_label(g.proposed) if g.proposed else None,
                "paper": bool(paper),
                "rows": group_rows,
                "figures": figs,
                "bootstrap": bootstrap_text(g.intervals.bootstrap),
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
                "figures": [figures.captioned(sec["svg"], sec["caption"])]
                if sec.get("svg")
                else [],
            }
        )
    summary = [summary_line(g, group_by) for g in table.groups]
    for g in table.groups:
        n_div = sum(g.diverged.values())
        if n_div:
            summary.append(f"{group_by} {g.group}: {n_div} diverged run(s) left out of the medians")
    for b in log_blocks:
        built = [sec["heading"] for sec in b["sections"] if not sec.get("missing")]
        missing = [sec["heading"] for sec in b["sections"] if sec.get("missing")]
        summary.append(
            f"{b['log']}: sections "
            + ", ".join(built)
            + (f"; not possible on this log: {', '.join(missing)}" if missing else "")
        )
    for r in table.rows:
        if r.diverged:
            warnings.append(f"{r.log}: {r.rmse_reason}; left out of the medians")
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
        n_logs=len(facts),
        labels=figures.METHOD_LABELS,
        blocks=[
            {"log": b["log"], "sections": [_block(sec) for sec in b["sections"]]}
            for b in log_blocks
        ],
        generated=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        summary=summary,
        warnings=warnings,
        groups=groups,
        group_by=group_by,
        rows=[r.to_dict() for r in table.rows],
        inputs=inputs,
        settings=json.dumps(settings or {}, indent=2, default=str),
    )
