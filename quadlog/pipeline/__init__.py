"""``quadlog run PIPELINE.toml -o DIR``: a study as data, with stages that are skipped when
their inputs did not change.

Stages (:mod:`quadlog.pipeline.stages`): ``identify`` (D per vehicle from an excitation
flight), ``tests`` (every method of each scenario, its runs, the identified D in the
controllers), ``wind`` (the WSO's estimate over repeated hover runs), ``logs`` (recorded
flights: each ingested, its D identified and the flight replayed through the WSO, a row per log
in ``tables/fleet.parquet`` with a drift check per vehicle, :mod:`quadlog.pipeline.fleet`),
``outputs`` (per-run metrics, tables CSV/JSON, figures SVG/PNG, ``report.html``). The file is
loaded and checked, every scenario and vehicle with it, before any stage runs
(:mod:`quadlog.pipeline.spec`). Everything independent per run or per log is a Dask task when
a client is given (:func:`quadlog.pipeline.executor.map_jobs`); the results are the same
wherever the tasks ran. Each stage's key is a hash of its configuration, the software version
and the keys of the stages it depends on; ``DIR/.quadlog-state.json`` records the keys of
finished stages (:mod:`quadlog.pipeline.state`). Every file is written atomically, so a
failure leaves the outputs of finished stages intact, and the error names the stage, the input
and the reason.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, NotRequired, TypedDict

from quadlog.pipeline.spec import (
    PipelineError,
    check_output_folder,
    check_outputs_apart,
    find_pipeline,
    load_spec,
)

if TYPE_CHECKING:
    from quadlog.pipeline.executor import DaskClient
    from quadlog.report.gap import GapClosest

__all__ = ["PipelineError", "PipelineSummary", "find_pipeline", "run_pipeline"]


def run_pipeline(
    pipeline: str | Path,
    out: Path,
    progress: Callable[[str, int, int], None] | None = None,
    client: DaskClient | None = None,
) -> PipelineSummary:
    """Run a pipeline into ``out``; returns a summary (what ran, what was skipped, where).

    With a Dask ``client`` every run and every log is a Dask task; the results (files) are
    identical to an in-process run. Paths are made absolute first (the pipeline file, the
    output directory, the ``[logs]`` files), since workers run in their own directories.
    """
    from quadlog.pipeline.stages.identify import run_identify
    from quadlog.pipeline.stages.logs import run_logs
    from quadlog.pipeline.stages.outputs import run_outputs
    from quadlog.pipeline.stages.tests import run_tests
    from quadlog.pipeline.stages.wind import run_wind
    from quadlog.pipeline.state import Outcome, StageRun, State

    spec = load_spec(pipeline)
    out = Path(out).resolve()
    check_outputs_apart(out, spec.inputs())
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise PipelineError(
            "load", str(out), f"cannot create the output directory: {err.strerror}"
        ) from None
    check_output_folder(out)
    summary: PipelineSummary = {
        "pipeline": str(spec.path),
        "output": str(out),
        "ran": [],
        "skipped": [],
        "seconds": {},
    }
    clock = [time.perf_counter()]

    def lap(stage: str) -> None:
        now = time.perf_counter()
        summary["seconds"][stage] = now - clock[0]
        clock[0] = now

    run = StageRun(out, State.load(out), client, progress or (lambda _s, _i, _n: None), lap)

    def done(stage: str, outcome: Outcome) -> None:
        if outcome.status is not None:
            summary[outcome.status].append(stage)
        lap(stage)

    ident = run_identify(spec.identify, run)
    done("identify", ident)
    tests = run_tests(spec.tests, ident.d, ident.key, run)
    done("tests", tests)
    wind = run_wind(spec.wind, ident.d, ident.key, run)
    done("wind", wind)
    logs = run_logs(spec.logs, run)
    if logs.fleet is not None:
        summary["fleet"] = str(logs.fleet)
    done("logs", logs)
    done("outputs", run_outputs(spec, ident.d, tests, wind, logs, run))
    summary["report"] = str(out / "report.html")
    summary["identified_d"] = ident.d
    summary["diverged"] = _diverged_runs(out)
    gap = out / "tables" / "paper_gap.json"
    if any(spec.tests.variants.values()) and gap.is_file():  # a sweep: its verdict in short
        import json

        summary["paper_gap"] = {
            "table": str(gap),
            "closest": json.loads(gap.read_text())["closest"],
        }
    return summary


class PaperGapBrief(TypedDict):
    """A sweep's verdict in short: the paper-gap table's path and its closest combinations."""

    table: str
    closest: list[GapClosest]


class PipelineSummary(TypedDict):
    """What :func:`run_pipeline` returns: the pipeline and output, the stages that ran and
    were skipped, seconds per stage; after the run the report, the fleet table, the D
    identified per vehicle, the runs that diverged and (a sweep) the paper's gap."""

    pipeline: str
    output: str
    ran: list[str]
    skipped: list[str]
    seconds: dict[str, float]
    fleet: NotRequired[str]
    report: NotRequired[str]
    identified_d: NotRequired[dict[str, list[float]]]
    diverged: NotRequired[list[DivergedRun]]
    paper_gap: NotRequired[PaperGapBrief]


class DivergedRun(TypedDict):
    """One simulated run of the study that diverged: which, when (s) and why."""

    log: str
    scenario: str
    method: str
    seed: int
    diverged_at_s: float | None
    divergence_cause: str | None


def _diverged_runs(out: Path) -> list[DivergedRun]:
    """The simulated runs of the study that diverged (from its RMSE table), when and why."""
    import json

    table = out / "tables" / "rmse.json"
    if not table.is_file():
        return []
    rows = json.loads(table.read_text(encoding="utf-8")).get("logs", [])
    return [
        {
            "log": r["log"],
            "scenario": r["scenario"],
            "method": r["method"],
            "seed": r["seed"],
            "diverged_at_s": r.get("diverged_at_s"),
            "divergence_cause": r.get("divergence_cause"),
        }
        for r in rows
        if r.get("diverged")
    ]
