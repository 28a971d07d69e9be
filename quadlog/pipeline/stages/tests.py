"""Stage ``tests``: every run of ``[[tests]]`` (scenario, method, seed) flown and written, one
Dask job per run, the identified D in the controllers.

Key: the entries, the identify stage's key, and the contents of the scenario and vehicle
files. Inputs: the plan and the identified D. Outputs: ``logs/SCENARIO/METHOD_sSEED.parquet``,
each checked to lie inside the output directory.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from quadlog.errors import QuadlogError
from quadlog.pipeline.executor import JobError, map_jobs
from quadlog.pipeline.spec import PipelineError, TestsPlan, check_inside, file_contents
from quadlog.pipeline.state import Outcome, StageRun, stage_key

__all__ = ["TestsOutcome", "fly_and_write", "log_paths", "run_tests", "tests_key"]


@dataclasses.dataclass(frozen=True)
class TestsOutcome(Outcome):
    """With the runs' log files, in plan order (written now or before)."""

    logs: list[Path]


def tests_key(plan: TestsPlan, k_ident: str) -> str:
    return stage_key("tests", plan.items, k_ident, file_contents(plan.files))


def log_paths(plan: TestsPlan, out: Path) -> list[Path]:
    """Where each run of the plan is written, in plan order."""
    return [out / "logs" / sc_id / f"{m}_s{s}.parquet" for sc_id, m, s in plan.runs]


def run_tests(
    plan: TestsPlan, ident: dict[str, list[float]], k_ident: str, run: StageRun
) -> TestsOutcome:
    k_tests = tests_key(plan, k_ident)
    paths = log_paths(plan, run.out)
    for lp in paths:
        check_inside(run.out, lp)
    if not plan.runs:
        return TestsOutcome(k_tests, None, paths)
    if run.state.done("tests", k_tests) and all(p.is_file() for p in paths):
        return TestsOutcome(k_tests, "skipped", paths)
    run.state.begin("tests")
    jobs = [
        (
            plan.specs[sc_id],
            m,
            s,
            ident.get(plan.scenarios[sc_id].vehicle.name),
            str(lp),
            plan.variants.get(sc_id, {}),
        )
        for (sc_id, m, s), lp in zip(plan.runs, paths, strict=True)
    ]
    try:
        map_jobs(run.client, fly_and_write, jobs, run.tick, "tests", failure=lambda r: r)
    except JobError as f:
        job = f.job
        raise PipelineError("tests", f"{job[0]} {job[1]} seed {job[2]}", f.reason) from None
    run.state.mark("tests", k_tests)
    return TestsOutcome(k_tests, "ran", paths)


def fly_and_write(
    scenario: str,
    method: str,
    seed: int,
    controller_d: list[float] | None,
    path: str,
    variant: Mapping[str, object] | None = None,
) -> str | None:
    """One simulated run written to ``path`` (a Dask task): the scenario with a sweep's
    ``variant`` settings applied (:mod:`quadlog.sim.variants`; the controllers keep
    ``controller_d``); the error message, or None."""
    from quadlog.io import write_parquet
    from quadlog.sim import load_scenario, simulate
    from quadlog.sim.variants import apply_variation

    try:
        base = load_scenario(scenario)
        if controller_d is None and variant and "drag_scale" in variant:
            controller_d = base.vehicle.drag_d.tolist()  # the mismatch: controllers nominal
        run = simulate(
            apply_variation(base, variant or {}),
            method,
            seed=seed,
            controller_d=None if controller_d is None else np.asarray(controller_d),
        )
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        write_parquet(run.log, path)
    except QuadlogError as err:
        return str(err)
    return None
