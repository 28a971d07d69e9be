"""Stage ``wind`` (Test #5): the WSO's wind estimate over repeated hover runs, one Dask job
per run, the identified D in the observer.

Key: the ``[wind]`` table, the identify stage's key, and the contents of the scenario and
vehicle files. Inputs: the plan and the identified D. Output: ``tables/test5.json`` (the
estimates and truths per run, their means and spread, the relative error, the estimate over
time per run, the observer's time constants and unsettled fraction:
:func:`quadlog.sim.wind_stats.wso_hover_summary`).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from quadlog.errors import QuadlogError
from quadlog.pipeline.executor import JobError, map_jobs
from quadlog.pipeline.spec import PipelineError, WindPlan, file_contents
from quadlog.pipeline.state import Outcome, StageRun, error_of, stage_key, write_json

__all__ = ["OUTPUT", "WindOutcome", "run_wind", "wind_key", "wind_run"]

OUTPUT = Path("tables") / "test5.json"


@dataclasses.dataclass(frozen=True)
class WindOutcome(Outcome):
    """With the stage's results (``tables/test5.json``), None without ``[wind]``."""

    wind: dict[str, Any] | None


def wind_key(plan: WindPlan, k_ident: str) -> str:
    return stage_key("wind", plan.table, k_ident, file_contents(plan.files))


def run_wind(
    plan: WindPlan, ident: dict[str, list[float]], k_ident: str, run: StageRun
) -> WindOutcome:
    from quadlog.sim.wind_stats import wso_hover_summary

    k_wind = wind_key(plan, k_ident)
    wind_file = run.out / OUTPUT
    if not plan.table:
        return WindOutcome(k_wind, None, None)
    if run.state.done("wind", k_wind) and wind_file.is_file():
        return WindOutcome(k_wind, "skipped", json.loads(wind_file.read_text()))
    run.state.begin("wind")
    sc5, n_runs = plan.scenario, plan.runs
    assert sc5 is not None
    d5 = ident.get(sc5.vehicle.name)
    try:
        runs = map_jobs(
            run.client,
            wind_run,
            [(str(plan.table["scenario"]), s, d5) for s in range(n_runs)],
            run.tick,
            "wind",
            failure=error_of,
        )
    except JobError as f:
        raise PipelineError("wind", f"{sc5.id} seed {f.index}", f.reason) from None
    est = np.asarray([r["final"] for r in runs])
    tru = np.asarray([r["truth"] for r in runs])
    # the estimate starts at zero and its error decays as exp(-t / tau), tau =
    # 1 / (l_wso d): the last-5 s mean of a short run still misses part of the wind
    d_obs = np.asarray(d5 if d5 is not None else sc5.vehicle.drag_d, dtype=float)
    stats = wso_hover_summary(est, tru, sc5.vehicle.gains.l_wso, d_obs, sc5.duration)
    wind = {
        "scenario": sc5.id,
        "runs": n_runs,
        "estimates": est.tolist(),
        "truth": tru.tolist(),
        "estimate_mean_m_s": stats["estimate_mean_m_s"],
        "estimate_std_m_s": stats["estimate_std_m_s"],
        "truth_mean_m_s": stats["truth_mean_m_s"],
        "horizontal_relative_error_mean": stats["horizontal_relative_error_mean"],
        "t": runs[0]["t"] if runs else [],
        "v_w_hat_x_runs": [r["v_w_hat_x"] for r in runs],
        "controller_d": d5,
        "time_constant_s": stats["time_constant_s"],
        "unsettled_fraction": stats["unsettled_fraction"],
    }
    write_json(wind_file, wind)
    run.state.mark("wind", k_wind)
    return WindOutcome(k_wind, "ran", wind)


def wind_run(scenario: str, seed: int, controller_d: list[float] | None) -> dict[str, object]:
    """One hover run of the wind stage (a Dask task): the WSO's estimate over time (every 10th
    sample), its mean over the last 5 s and the true wind's; or ``{"error"}``."""
    from quadlog.sim import load_scenario, simulate

    try:
        run = simulate(
            load_scenario(scenario),
            "wso",
            seed=seed,
            controller_d=None if controller_d is None else np.asarray(controller_d),
        )
    except QuadlogError as err:
        return {"error": str(err)}
    lg = run.log
    if run.wind_estimate_last5s is None or run.wind_true_last5s is None:
        return {"error": f"{scenario} seed {seed}: the WSO logged no wind estimate"}
    return {
        "t": lg.t[::10].tolist(),
        "v_w_hat_x": lg["v_w_hat_x"][::10].tolist(),
        "final": run.wind_estimate_last5s,
        "truth": run.wind_true_last5s,
    }
