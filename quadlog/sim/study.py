"""Small studies over scenarios: every method, several seeds, the median run kept (as the paper).

The full pipeline with figures and reports comes with ``quadlog run``; this module gives the
numbers that the demo and the tests compare with the paper's Table II.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np

from quadlog.sim.scenario import load_scenario
from quadlog.sim.simulate import SimRun, simulate
from quadlog.sim.wind_stats import horizontal_relative_error

__all__ = ["MethodResult", "WindEstimateResult", "paper_tests", "wind_estimate_study"]


@dataclasses.dataclass(frozen=True)
class MethodResult:
    """RMSE of one method in one scenario over seeds; the median run is the one reported."""

    scenario: str
    title: str
    method: str
    rmse_runs: tuple[float, ...]
    paper_rmse: float | None

    @property
    def rmse(self) -> float:
        """Median over the runs (m)."""
        return float(np.median(self.rmse_runs))

    def to_dict(self) -> dict[str, object]:
        return {
            "scenario": self.scenario,
            "method": self.method,
            "rmse_m": self.rmse,
            "rmse_runs_m": list(self.rmse_runs),
            "paper_rmse_m": self.paper_rmse,
        }


def paper_tests(
    scenarios: Sequence[str] = ("test1", "test2", "test3", "test4"),
    seeds: Sequence[int] | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[MethodResult]:
    """Fly every method of each scenario with each seed (default: the scenario's ``runs``)."""
    out: list[MethodResult] = []
    for name in scenarios:
        sc = load_scenario(name)
        use = list(seeds) if seeds is not None else list(range(sc.runs))
        paper = sc.paper.get("rmse", {}) if isinstance(sc.paper.get("rmse"), dict) else {}
        for m in sc.methods:
            if progress:
                progress(f"{sc.id} {m}")
            runs = tuple(simulate(sc, m, s).rmse for s in use)
            out.append(MethodResult(sc.id, sc.title, m, runs, paper.get(m)))
    return out


@dataclasses.dataclass(frozen=True)
class WindEstimateResult:
    """Test #5: the WSO's wind estimate while hovering, over independent runs."""

    scenario: str
    estimates: np.ndarray  # (runs, 3) mean v_w_hat over the last 5 s, m/s
    truth: np.ndarray  # (runs, 3) mean true wind over the same window

    def to_dict(self) -> dict[str, object]:
        est = self.estimates
        tru = self.truth
        err = horizontal_relative_error(est, tru)
        return {
            "scenario": self.scenario,
            "runs": int(est.shape[0]),
            "estimate_mean_m_s": est.mean(axis=0).tolist(),
            "estimate_std_m_s": est.std(axis=0, ddof=1).tolist() if est.shape[0] > 1 else None,
            "truth_mean_m_s": tru.mean(axis=0).tolist(),
            "horizontal_relative_error_mean": float(err.mean()),
            "note": "the vertical component is unobservable with d3 = 0 and is not scored",
        }


def wind_estimate_study(scenario: str = "test5", runs: int | None = None) -> WindEstimateResult:
    sc = load_scenario(scenario)
    n = runs if runs is not None else sc.runs
    est = []
    tru = []
    for s in range(n):
        r: SimRun = simulate(sc, "wso", s)
        est.append(r.wind_estimate_last5s)
        tru.append(r.wind_true_last5s)
    return WindEstimateResult(sc.id, np.asarray(est), np.asarray(tru))
