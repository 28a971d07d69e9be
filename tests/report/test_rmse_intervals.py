"""Comparisons with their uncertainty: the bootstrap pairs runs by seed, is reproducible, and
the tables, the summary and Fig. 7 say "not distinguishable" where an interval covers zero."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quadlog.pipeline.spec import PipelineError, load_spec
from quadlog.report.claims import improvement_text, summary_line
from quadlog.report.html import draw_figure, figure_jobs
from quadlog.report.rmse import RmseRow, table_from_rows
from tests.paths import REPO


def _rows(scenario: str, rmse: dict[str, list[float]]) -> list[RmseRow]:
    return [
        RmseRow(f"{scenario}_{m}_{s}", scenario, "5inch", m, s, v, "true", 0.0, 10.0)
        for m, vals in rmse.items()
        for s, v in enumerate(vals)
    ]


def _groups(rows: list[RmseRow]) -> list[Any]:
    """The groups as rmse.json has them (the JSON contract)."""
    return [g.to_dict() for g in table_from_rows(rows).groups]


def test_pairing_by_seed_removes_the_seed_noise() -> None:
    # seed noise is large, but drag_utilization is exactly 10 % better on every seed: paired,
    # every resample's improvement is the same number; unpaired it would spread widely
    base = [0.05, 0.09, 0.07, 0.12, 0.06, 0.10]
    rows = _rows("test1", {"baseline": base, "drag_utilization": [0.9 * b for b in base]})
    (g,) = _groups(rows)
    assert g["bootstrap"]["paired_by"] == "seed" and g["bootstrap"]["seeds"] == 6
    lo, hi = g["improvement_ci95"]["baseline"]
    assert lo == pytest.approx(-10.0, abs=1e-9) and hi == pytest.approx(-10.0, abs=1e-9)
    assert g["improvement_distinguishable"]["baseline"] is True
    assert g["lowest"]["method"] == "drag_utilization"
    assert g["lowest"]["not_distinguishable_from"] == []
    # the medians' own intervals are the spread over seeds, not zero
    mlo, mhi = g["median_rmse_ci95"]["baseline"]
    assert mlo < g["median_rmse_m"]["baseline"] < mhi
    # shuffle one method's seeds: no longer paired the same way, the interval widens
    shuffled = _rows("test1", {"baseline": base, "drag_utilization": [0.9 * b for b in base[::-1]]})
    (g2,) = _groups(shuffled)
    lo2, hi2 = g2["improvement_ci95"]["baseline"]
    assert hi2 - lo2 > 10.0


def test_intervals_are_reproducible_and_cover_zero_in_seed_noise() -> None:
    rng = np.random.default_rng(5)
    noise = rng.normal(0.10, 0.02, size=3)
    rmse = {
        "baseline": list(noise + rng.normal(0, 0.01, 3)),
        "compensation": list(noise + rng.normal(0, 0.01, 3)),
        "drag_utilization": list(noise + rng.normal(0, 0.01, 3)),
    }
    rows = _rows("test1", rmse)
    a, b = _groups(rows)[0], _groups(rows)[0]
    assert a == b  # fixed RNG seed: the same runs give the same intervals
    for m, ci in a["improvement_ci95"].items():
        assert ci[0] <= a["improvement_percent"][m] <= ci[1]
        # three seeds inside the seed noise: nothing is distinguishable
        assert a["improvement_distinguishable"][m] is False
        text = improvement_text(a["improvement_percent"][m], ci, False)
        assert "not distinguishable" in text
    assert a["bootstrap"]["too_few_seeds"] is True
    line = summary_line(table_from_rows(rows).groups[0], "scenario")
    assert "no winner" in line and "not distinguishable" in line


def test_three_seeds_of_one_sign_need_the_paired_t_check() -> None:
    # every seed says drag_utilization is better, so the bootstrap interval excludes zero;
    # with 3 seeds that happens by chance with probability 1/4: the claim needs the paired
    # t-interval too, which holds for consistent seeds and fails for scattered ones
    base = np.array([0.05, 0.09, 0.07, 0.12, 0.06, 0.08])
    consistent = base * np.array([0.90, 0.91, 0.89, 0.90, 0.91, 0.90])
    scattered = base * np.array([0.99, 0.60, 0.98, 0.95, 0.62, 0.97])
    for n, du, claim in ((3, consistent, True), (3, scattered, False), (6, scattered, True)):
        rows = _rows("t", {"baseline": list(base[:n]), "drag_utilization": list(du[:n])})
        (g,) = _groups(rows)
        assert g["improvement_ci95"]["baseline"][1] < 0  # the bootstrap excludes zero each time
        assert g["improvement_distinguishable"]["baseline"] is claim
        assert (g["lowest"]["not_distinguishable_from"] == []) is claim
        if n < 6:
            rel = 100 * (du[:n] - base[:n]) / base[:n]
            half = 4.303 * rel.std(ddof=1) / np.sqrt(n)  # Student t, 2 dof
            lo, hi = g["paired_t_ci95_percent"]["drag_utilization"]["baseline"]
            assert lo == pytest.approx(rel.mean() - half) and hi == pytest.approx(rel.mean() + half)


def test_one_run_per_method_gives_no_interval_and_no_winner() -> None:
    (grp,) = table_from_rows(_rows("t", {"baseline": [0.1], "drag_utilization": [0.08]})).groups
    g = grp.to_dict()
    assert g["median_rmse_ci95"] == {"baseline": None, "drag_utilization": None}
    assert g["improvement_ci95"] == {"baseline": None}
    assert "no winner is named" in summary_line(grp, "scenario")


def test_fig7_is_one_chart_per_test_named_by_its_proposed_method() -> None:
    rows = _rows("test1", {"baseline": [0.1, 0.12, 0.11], "drag_utilization": [0.08, 0.1, 0.09]})
    rows += _rows("test3", {"drag_utilization": [0.1, 0.12, 0.11], "wso": [0.08, 0.1, 0.09]})
    jobs = {k: (kind, spec) for k, kind, spec in figure_jobs(table_from_rows(rows))}
    assert "improvement" not in jobs
    for test, label in (("test1", "Drag-utilization"), ("test3", "WSO")):
        kind, spec = jobs[f"improvement_{test}"]
        assert list(spec["improvement"]) == [test]
        svg = draw_figure(kind, spec)
        assert svg is not None and f"{label} RMSE change (%)" in svg
        assert f"{label} against the others" in svg


def test_runs_is_a_pipeline_setting(tmp_path: Path) -> None:
    p = tmp_path / "p.toml"
    p.write_text('runs = 5\n[[tests]]\nscenario = "test1"\nmethods = ["baseline"]\n')
    spec = load_spec(p)
    assert [s for _, _, s in spec.tests.runs] == [0, 1, 2, 3, 4]
    p.write_text('runs = 0\n[[tests]]\nscenario = "test1"\n')
    with pytest.raises(PipelineError, match="runs"):
        load_spec(p)
    bundled = REPO / "pipelines"
    assert {s for _, _, s in load_spec(bundled / "paper.toml").tests.runs} == {0, 1, 2}
    assert len({s for _, _, s in load_spec(bundled / "paper-20seeds.toml").tests.runs}) == 20
