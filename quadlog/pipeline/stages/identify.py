"""Stage ``identify``: D per vehicle from an excitation flight, one Dask task per
``[[identify]]`` entry.

Key: the entries, and the contents of their scenario and vehicle files. Inputs: the plan.
Output: ``tables/identify.json`` (per vehicle: ``d``, ``d_ci95``, ``true_d``, ``scenario``,
``warnings``). Gives the identified D per vehicle, which the controllers of ``tests`` and
``wind`` use.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

from quadlog.errors import QuadlogError
from quadlog.pipeline.executor import JobError, map_jobs
from quadlog.pipeline.spec import IdentifyPlan, PipelineError, file_contents
from quadlog.pipeline.state import Outcome, StageRun, error_of, stage_key, write_json

if TYPE_CHECKING:
    from quadlog.report.sections.identified import IdentifiedDrag

__all__ = ["OUTPUT", "IdentifyOutcome", "identify_item", "identify_key", "run_identify"]

OUTPUT = Path("tables") / "identify.json"


@dataclasses.dataclass(frozen=True)
class IdentifyOutcome(Outcome):
    """With the identified D per vehicle (empty without ``[[identify]]``: the controllers use
    the vehicles' own D)."""

    d: dict[str, list[float]]


def identify_key(plan: IdentifyPlan) -> str:
    return stage_key("identify", plan.items, file_contents(plan.files))


def run_identify(plan: IdentifyPlan, run: StageRun) -> IdentifyOutcome:
    ident: dict[str, list[float]] = {}
    k_ident = identify_key(plan)
    ident_file = run.out / OUTPUT
    if not plan.items:
        return IdentifyOutcome(k_ident, None, ident)
    if run.state.done("identify", k_ident) and ident_file.is_file():
        ident = {k: v["d"] for k, v in json.loads(ident_file.read_text()).items()}
        return IdentifyOutcome(k_ident, "skipped", ident)
    run.state.begin("identify")
    results = {}
    items = [(dict(item),) for item in plan.items]
    try:
        done_items = map_jobs(
            run.client, identify_item, items, run.tick, "identify", failure=error_of
        )
    except JobError as f:
        item = plan.items[f.index]
        what = f"identify[{f.index}] ({item.get('vehicle')}, {item.get('scenario')})"
        raise PipelineError("identify", what, f.reason) from None
    for res in done_items:
        results[res["vehicle"]] = res["result"]
        ident[res["vehicle"]] = res["result"]["d"]
    write_json(ident_file, results)
    run.state.mark("identify", k_ident)
    return IdentifyOutcome(k_ident, "ran", ident)


class IdentifyItem(TypedDict, total=False):
    """What :func:`identify_item` gives: the vehicle and its D, or the error."""

    vehicle: str
    result: IdentifiedDrag
    error: str


def identify_item(item: dict[str, Any]) -> IdentifyItem:
    """One ``[[identify]]`` entry (a Dask task): the excitation flight simulated and D fitted;
    ``{"vehicle", "result"}`` or ``{"error"}``."""
    from quadlog.sim import load_scenario, load_vehicle, simulate
    from quadlog.workflows.identify import run_identify
    from quadlog.workflows.requests import IdentifyRequest

    try:
        sc = load_scenario(str(item["scenario"]))
        veh = load_vehicle(str(item["vehicle"]))
        sc = dataclasses.replace(sc, vehicle=veh)
        lg = simulate(sc, sc.proposed, seed=int(item.get("seed", 0))).log
        r = run_identify([lg], IdentifyRequest(axes=str(item.get("axes", "xy")))).to_dict()
    except QuadlogError as err:
        return {"error": str(err)}
    except KeyError as err:
        return {"error": f"missing key {err}"}
    return {
        "vehicle": veh.name,
        "result": {
            "d": [x if x is not None else 0.0 for x in r["d"]],
            "d_ci95": r["d_ci95"],
            "true_d": veh.drag_d.tolist(),
            "scenario": sc.id,
            "warnings": r["warnings"],
        },
    }
