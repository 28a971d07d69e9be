"""`quadlog run`: a study as data, stages skipped when unchanged, failures that name the stage."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.pipeline import PipelineError, run_pipeline

MINI = """
title = "mini study"
[[identify]]
vehicle = "5inch"
scenario = "excitation"
seed = 100
[[tests]]
scenario = "test3"
methods = {methods}
seeds = [0, 1]
[wind]
scenario = "test5"
runs = 2
"""


@pytest.fixture
def mini(tmp_path):
    p = tmp_path / "mini.toml"
    p.write_text(MINI.format(methods='["drag_utilization", "wso"]'))
    return p


def test_study_outputs_and_numbers_agree(mini, tmp_path):
    out = tmp_path / "study"
    s = run_pipeline(mini, out)
    assert s["ran"] == ["identify", "tests", "wind", "outputs"]
    d_id = s["identified_d"]["5inch"]
    assert abs(d_id[0] / 0.28 - 1) < 0.02
    logs = sorted(out.glob("logs/test3/*.parquet"))
    assert len(logs) == 4
    from quadlog.io import read_log

    assert read_log(logs[0]).meta.extra["controller_d"] == d_id  # the identified D flew
    res = CliRunner().invoke(app, ["rmse", *map(str, logs), "--json"])
    table = json.loads((out / "tables" / "rmse.json").read_text())
    assert (
        json.loads(res.stdout)["groups"][0]["median_rmse_m"] == table["groups"][0]["median_rmse_m"]
    )
    html = (out / "report.html").read_text()
    for m, v in table["groups"][0]["median_rmse_m"].items():
        assert f"<td>{m}</td><td>{v:.4f}</td>" in html
    assert (out / "figures" / "wind_estimate.svg").is_file() and (
        out / "tables" / "rmse.csv"
    ).is_file()
    assert "Fig. 6b" in html


def test_rerun_skips_unchanged_stages_and_redoes_dependents(mini, tmp_path):
    out = tmp_path / "study"
    run_pipeline(mini, out)
    again = run_pipeline(mini, out)
    assert again["ran"] == [] and again["skipped"] == ["identify", "tests", "wind", "outputs"]
    mini.write_text(MINI.format(methods='["drag_utilization", "du_do", "wso"]'))
    third = run_pipeline(mini, out)
    assert third["skipped"] == ["identify", "wind"] and third["ran"] == ["tests", "outputs"]


def test_failing_input_names_the_stage_and_keeps_finished_outputs(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text(
        MINI.format(methods='["drag_utilization"]').replace(
            'scenario = "test3"', 'scenario = "test33"'
        )
    )
    out = tmp_path / "study"
    with pytest.raises(PipelineError, match=r"stage tests: tests\[0\]: .*unknown scenario"):
        run_pipeline(p, out)
    assert (out / "tables" / "identify.json").is_file()  # the finished stage's output stays
    res = CliRunner().invoke(app, ["run", str(p), "-o", str(out)])
    assert res.exit_code == 2 and "stage tests" in res.stderr


def test_report_shows_the_identification_with_intervals(mini, tmp_path):
    out = tmp_path / "study"
    run_pipeline(mini, out)
    html = (out / "report.html").read_text()
    ident = json.loads((out / "tables" / "identify.json").read_text())["5inch"]
    assert "Drag identified from the excitation flights" in html
    lo, hi = ident["d_ci95"][0]
    assert f"{ident['d'][0]:.4f}" in html and f"{lo:.4f} .. {hi:.4f}" in html
