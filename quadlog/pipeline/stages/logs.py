"""Stage ``logs``: recorded flights, each ingested, its D identified and (with ``replay``) the
flight replayed through the WSO, one Dask task per log (:mod:`quadlog.pipeline.fleet`).

Key: the ``[logs]`` options, every log by :func:`quadlog.io.cache.fingerprint` (its whole
content, size and time), and the contents of the topic map and gains files. Inputs: the plan.
Outputs: ``tables/fleet.parquet`` (a row per log, errors as rows) and ``tables/fleet.json``
(the rows and the drift check per vehicle).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from quadlog.pipeline.spec import LogsPlan, file_content
from quadlog.pipeline.state import Outcome, StageRun, stage_key, write_json

__all__ = ["OUTPUT", "LogsOutcome", "logs_key", "run_logs"]

OUTPUT = Path("tables") / "fleet.parquet"


@dataclasses.dataclass(frozen=True)
class LogsOutcome(Outcome):
    """With the fleet table, None without ``[logs]``."""

    fleet: Path | None


def logs_key(plan: LogsPlan) -> str:
    if plan.table is None:
        return stage_key("logs", None)
    # every log, the map and the gains by their whole content (and a log's size and time)
    from quadlog.io.cache import fingerprint

    spec = plan.options
    stats = [(p, fingerprint(p)) for p in plan.paths]
    option_files = {k: file_content(spec[k]) for k in ("map", "replay") if spec[k]}
    drag = spec["identify"].get("drag")
    if drag:  # the calibrated vehicle.toml whose model the wind fits hold
        option_files["drag"] = file_content(drag)
    return stage_key("logs", spec, stats, option_files)


def run_logs(plan: LogsPlan, run: StageRun) -> LogsOutcome:
    k_logs = logs_key(plan)
    fleet_file = run.out / OUTPUT
    if plan.table is None:
        return LogsOutcome(k_logs, None, None)
    if run.state.done("logs", k_logs) and fleet_file.is_file():
        return LogsOutcome(k_logs, "skipped", fleet_file)
    from quadlog.io.fleet import write_fleet
    from quadlog.model.fleet import drift_check
    from quadlog.pipeline.fleet import run_batch_identify
    from quadlog.workflows.requests import IdentifyRequest

    run.state.begin("logs")
    spec = plan.options
    request = IdentifyRequest.from_dict({**spec["identify"], "mass": spec["mass"]})
    fleet_rows = run_batch_identify(
        plan.paths,
        request,
        run.client,
        topic_map=spec["map"],
        replay_gains=spec["replay"],
        progress=run.tick,
        vehicle=spec.get("vehicle"),
    )
    fleet_file.parent.mkdir(parents=True, exist_ok=True)
    write_fleet(fleet_rows, fleet_file)
    write_json(
        run.out / "tables" / "fleet.json",
        {
            "rows": fleet_rows,
            "drift": [d.to_dict() for d in drift_check(fleet_rows, float(spec["drift_z"]))],
        },
    )
    run.state.mark("logs", k_logs)
    return LogsOutcome(k_logs, "ran", fleet_file)
