"""`quadlog rmse`: eq. (28) per log, medians over repeats, Fig. 7 improvements."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import write_parquet
from quadlog.report import RmseError, log_rmse, rmse_table
from quadlog.sim import load_scenario, simulate
from quadlog.sim.study import paper_tests


def test_rmse_is_eq_28_and_matches_the_simulators_own() -> None:
    run = simulate(load_scenario("test1"), "baseline", seed=0)
    mu, src, start = log_rmse(run.log)
    assert src == "true" and start == 10.0
    assert mu == run.rmse
    e = run.log.vec("p_true") - run.log.vec("p_d")
    sel = run.log.t >= 10.0
    assert mu == pytest.approx(float(np.sqrt(np.mean(np.sum(e[sel] ** 2, axis=1)))), rel=1e-15)


def test_medians_and_improvements_agree_with_the_study(tmp_path: Path) -> None:
    sc = load_scenario("test3")
    paths = []
    for m in sc.methods:
        for s in range(3):
            p = tmp_path / f"{m}_{s}.parquet"
            write_parquet(simulate(sc, m, seed=s).log, p)
            paths.append(str(p))
    res = CliRunner().invoke(app, ["rmse", *paths, "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    (g,) = d["groups"]
    study = {r.method: r.rmse for r in paper_tests(("test3",), seeds=range(3))}
    for m, v in study.items():
        assert g["median_rmse_m"][m] == v  # exactly the same numbers
    assert g["proposed"] == "wso"
    imp = g["improvement_percent"]
    expect = 100 * (study["wso"] - study["drag_utilization"]) / study["drag_utilization"]
    assert imp["drag_utilization"] == pytest.approx(expect, rel=1e-12)
    assert imp["drag_utilization"] < 0  # the WSO is better in this scenario


def test_bad_input(tmp_path: Path) -> None:
    lg = simulate(load_scenario("hover"), "baseline", seed=0, duration=2.0).log
    cols = {k: lg[k] for k in lg.columns if not k.startswith("p_d")}
    from quadlog.model.flightlog import FlightLog

    with pytest.raises(RmseError, match="no setpoints"):
        rmse_table([FlightLog(cols, lg.meta, source="x")])
    p = tmp_path / "short.parquet"
    write_parquet(lg, p)
    res = CliRunner().invoke(app, ["rmse", str(p)])
    assert res.exit_code == 2 and "no samples at or after t = 20.0 s" in res.stderr
