"""Stage ``outputs``: per-run metrics (one Dask job per log), the RMSE tables (JSON, CSV), the
figures (SVG, PNG) and the rerun recording (one Dask task each), and ``report.html``.

Key: the keys of ``tests``, ``wind`` and ``logs``, and the title. Inputs: the tests' log
files, their scenarios (the paper's values and titles), the identify, wind and fleet results.
Outputs: ``tables/rmse.json``, ``tables/rmse.csv``, ``figures/*``, ``study.rrd``,
``report.html``. The report's sections get the results as data
(:mod:`quadlog.report.sections`).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np

from quadlog.errors import QuadlogError
from quadlog.pipeline.executor import JobError, map_jobs
from quadlog.pipeline.spec import PipelineError, PipelineSpec
from quadlog.pipeline.stages.identify import OUTPUT as IDENTIFY_JSON
from quadlog.pipeline.stages.logs import LogsOutcome
from quadlog.pipeline.stages.tests import TestsOutcome
from quadlog.pipeline.stages.wind import WindOutcome
from quadlog.pipeline.state import (
    Outcome,
    StageRun,
    error_of,
    stage_key,
    write_json,
    write_text,
)
from quadlog.report.rmse import RmseRow

if TYPE_CHECKING:
    from quadlog.report.html import LogFacts
    from quadlog.report.sections.section import Section

__all__ = ["OUTPUT", "log_metrics", "output_task", "outputs_key", "run_outputs"]

OUTPUT = Path("report.html")


def outputs_key(spec: PipelineSpec, tests: Outcome, wind: Outcome, logs: Outcome) -> str:
    return stage_key("outputs", tests.key, wind.key, logs.key, spec.title)


def run_outputs(
    spec: PipelineSpec,
    ident: dict[str, list[float]],
    tests: TestsOutcome,
    wind_out: WindOutcome,
    logs: LogsOutcome,
    run: StageRun,
) -> Outcome:
    from quadlog.io import read_log
    from quadlog.report import sections
    from quadlog.report.html import build_report_from_rows, figure_jobs
    from quadlog.report.rmse import table_from_rows

    out, client, tick = run.out, run.client, run.tick
    k_out = outputs_key(spec, tests, wind_out, logs)
    report = out / OUTPUT
    if run.state.done("outputs", k_out) and report.is_file():
        return Outcome(k_out, "skipped")
    run.state.begin("outputs")
    wind = wind_out.wind
    scenarios = spec.tests.scenarios
    try:
        metrics = map_jobs(
            client,
            log_metrics,
            [(str(p),) for p in tests.logs],
            tick,
            "metrics",
            failure=error_of,
        )
    except JobError as f:
        raise PipelineError("outputs", str(f.job[0]), f.reason) from None
    log_rows = [m["row"] for m in metrics]
    facts = [m["facts"] for m in metrics]
    table = table_from_rows(log_rows)
    run.lap("metrics")  # the per-run part of the outputs stage, timed apart
    tick("outputs", 0, 1)
    tdict = table.to_dict()
    write_json(out / "tables" / "rmse.json", tdict)
    buf = io.StringIO()
    # every column of a row, a diverged run's too (empty where a run has none)
    names = [f.name for f in dataclasses.fields(RmseRow)]
    w = csv.DictWriter(buf, fieldnames=names)
    w.writeheader()
    for r in table.rows:
        w.writerow({k: getattr(r, k) for k in names})
    write_text(out / "tables" / "rmse.csv", buf.getvalue())
    figdir = out / "figures"
    figdir.mkdir(parents=True, exist_ok=True)
    papers = {
        sc_id: dict(sc.paper["rmse"])
        for sc_id, sc in scenarios.items()
        if isinstance(sc.paper.get("rmse"), dict)
    }
    titles = {sc_id: sc.title for sc_id, sc in scenarios.items()}
    fig_jobs = figure_jobs(table, papers=papers, titles=titles)
    # every figure, and the recording, is drawn as a task of its own (saved beside the
    # report as SVG and PNG); the slowest (recording, top views) first
    out_jobs: list[tuple[str, dict[str, Any], str]] = [
        ("rrd", {"logs": _first_runs(log_rows)}, str(out / "study.rrd"))
    ]
    out_jobs += sorted(
        ((kind, spec_, str(figdir / key)) for key, kind, spec_ in fig_jobs),
        key=lambda j: j[0] not in ("topview", "tracking_error"),
    )
    extra: list[Section] = []
    if any(spec.tests.variants.values()):  # a sweep: how close each combination comes
        from quadlog.report.gap import gap_section, paper_gap

        info = {}
        for sid, sc in scenarios.items():
            base = spec.tests.bases.get(sid, sid)
            test = str(sc.paper.get("test", base))  # a wind variant names the row it stands for
            lead = {"scenario": base} if base != test else {}
            info[sid] = {
                "test": test,
                "settings": lead | spec.tests.variants.get(sid, {}),
                "paper": papers.get(sid, {}),
            }
        gap = paper_gap(table.rows, table.groups, info)
        write_json(out / "tables" / "paper_gap.json", gap)
        extra.append(gap_section(gap))
    ident_file = out / IDENTIFY_JSON
    if spec.identify.items and ident_file.is_file():
        extra.append(sections.identified_d_section(json.loads(ident_file.read_text())))
    if logs.fleet is not None and logs.fleet.is_file():
        from quadlog.io.fleet import read_fleet
        from quadlog.model.fleet import drift_check

        rows = read_fleet(logs.fleet)
        drift = drift_check(rows, float(spec.logs.options["drift_z"]))
        extra.append(sections.fleet_section(rows, drift))
    if wind is not None and wind.get("v_w_hat_x_runs"):
        band = {
            "t": wind["t"],
            "runs": wind["v_w_hat_x_runs"],
            "truth": float(np.asarray(wind["truth"])[:, 0].mean()),
        }
        out_jobs.append(("wind_band", band, str(figdir / "wind_estimate")))
    try:
        drawn = map_jobs(client, output_task, out_jobs, tick, "figures", per_task=1)
    except QuadlogError as err:
        raise PipelineError("outputs", "figures", str(err)) from None
    svgs = {Path(j[2]).name: svg for j, svg in zip(out_jobs, drawn, strict=True)}
    if wind is not None and "wind_estimate" in svgs:
        extra.append(sections.wind_band_section(wind, svgs["wind_estimate"]))
    html = build_report_from_rows(
        log_rows,
        facts,
        read_log,
        spec.title if spec.title is not None else "quadlog study",
        settings={"pipeline": str(spec.path), "identified_d": ident, "test5": wind},
        extra_sections=extra,
        papers=papers,
        titles=titles,
        svgs=svgs,
    )
    write_text(report, html)
    run.state.mark("outputs", k_out)
    return Outcome(k_out, "ran")


class LogMetrics(TypedDict, total=False):
    """What :func:`log_metrics` gives: the run's RMSE row and report facts, or its error."""

    row: RmseRow
    facts: LogFacts
    error: str


def log_metrics(path: str) -> LogMetrics:
    """Per-run metrics of one written log (a Dask task): its RMSE row and the facts the report
    lists (checksum, size, reader warnings); or ``{"error"}``."""
    from quadlog.io import read_log
    from quadlog.report.html import log_facts
    from quadlog.report.rmse import log_row

    try:
        lg = read_log(path)
        return {"row": log_row(lg), "facts": log_facts(lg)}
    except QuadlogError as err:
        return {"error": str(err)}


def output_task(kind: str, spec: dict[str, Any], path: str) -> str | None:
    """One output of a pipeline's outputs stage (a Dask task): a report figure drawn and saved
    as ``path``.svg and .png (its SVG text returned, see
    :func:`quadlog.report.html.draw_figure`), or with ``kind`` ``rrd`` the rerun recording."""
    if kind == "rrd":
        _write_rrd(Path(path), spec["logs"])
        return None
    from quadlog.report.html import draw_figure

    return draw_figure(kind, spec, path)


def _first_runs(rows: list[RmseRow]) -> dict[str, str]:
    """The first run of every method of every scenario, by ``SCENARIO_METHOD``."""
    first: dict[str, str] = {}
    for r in rows:
        first.setdefault(f"{r.scenario}_{r.method}", str(r.log))
    return first


def _write_rrd(path: Path, logs: dict[str, str]) -> None:
    """One rerun recording of ``logs`` (name: path), side by side."""
    from quadlog.io import read_log
    from quadlog.io.atomic import atomic_output
    from quadlog.report.view import save_recording

    chosen = {k: read_log(src) for k, src in logs.items()}
    with atomic_output(path) as tmp:
        save_recording(chosen, tmp, target=path)
