"""`quadlog run`: a study as data, stages skipped when unchanged, failures that name the stage."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.pipeline import PipelineError, PipelineSummary, run_pipeline
from quadlog.report.figures import method_label
from quadlog.sim.scenario import Scenario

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
def mini(tmp_path: Path) -> Path:
    p = tmp_path / "mini.toml"
    p.write_text(MINI.format(methods='["drag_utilization", "wso"]'))
    return p


@pytest.fixture(scope="module")
def mini_study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, PipelineSummary]:
    """The mini study run once for the module: its folder (``mini.toml`` and the output
    ``study/``, not to be changed) and the run's summary."""
    d = tmp_path_factory.mktemp("mini")
    p = d / "mini.toml"
    p.write_text(MINI.format(methods='["drag_utilization", "wso"]'))
    return d, run_pipeline(p, d / "study")


@pytest.fixture
def mini_done(mini_study: tuple[Path, PipelineSummary], tmp_path: Path) -> Path:
    """``mini.toml`` beside ``study/``, the output of a finished run of it (a copy of the
    module's run, as a run in this folder leaves it: its state holds no path)."""
    import shutil

    shutil.copytree(mini_study[0], tmp_path, dirs_exist_ok=True)
    return tmp_path / "mini.toml"


def test_study_outputs_and_numbers_agree(mini_study: tuple[Path, PipelineSummary]) -> None:
    out = mini_study[0] / "study"
    s = mini_study[1]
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
        assert f"<td>{method_label(m)}</td><td>{v:.4f}</td>" in html
    assert (out / "figures" / "wind_estimate.svg").is_file() and (
        out / "tables" / "rmse.csv"
    ).is_file()
    assert "Fig. 6b" in html
    # every figure is drawn once, saved beside the report as SVG and PNG (the top view as
    # SVG only, the one to zoom into), and the report shows those same SVGs: the tracking
    # error, the magnified top view and RMSE bars of test3, its Fig. 7 and Fig. 6b
    saved = sorted(p.stem for p in (out / "figures").glob("*.svg"))
    assert saved == [
        "error_test3",
        "improvement_test3",
        "rmse_test3",
        "topview_test3",
        "wind_estimate",
    ]
    for stem in saved:
        svg = (out / "figures" / f"{stem}.svg").read_text()
        assert svg in html and html.count(svg) == 1
        png = out / "figures" / f"{stem}.png"
        assert png.is_file() == (stem != "topview_test3")
        if png.is_file():
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert html.count("<svg") == 5
    assert "with the error magnified" in html
    wind = json.loads((out / "tables" / "test5.json").read_text())
    tau = 1 / (0.4 * wind["controller_d"][0])  # l_wso = 0.4 (Table I), the identified d1
    assert wind["time_constant_s"][0] == pytest.approx(tau)
    assert f"time constant 1 / (l_wso d) is {max(wind['time_constant_s']):.1f} s" in html


def test_rerun_skips_unchanged_stages_and_redoes_dependents(
    mini_done: Path, tmp_path: Path
) -> None:
    mini, out = mini_done, tmp_path / "study"
    again = run_pipeline(mini, out)
    assert again["ran"] == [] and again["skipped"] == ["identify", "tests", "wind", "outputs"]
    mini.write_text(MINI.format(methods='["drag_utilization", "du_do", "wso"]'))
    third = run_pipeline(mini, out)
    assert third["skipped"] == ["identify", "wind"] and third["ran"] == ["tests", "outputs"]


def test_failing_input_names_the_stage_and_keeps_finished_outputs(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text(
        MINI.format(methods='["drag_utilization"]').replace(
            'scenario = "test3"', 'scenario = "test33"'
        )
    )
    out = tmp_path / "study"
    # the identification alone first: a stage that finished before
    good = tmp_path / "good.toml"
    good.write_text(MINI.split("[[tests]]")[0])
    assert run_pipeline(good, out)["ran"] == ["identify", "outputs"]
    with pytest.raises(PipelineError, match=r"stage tests: tests\[0\]: .*unknown scenario"):
        run_pipeline(p, out)
    assert (out / "tables" / "identify.json").is_file()  # the finished stage's output stays
    assert not (out / "logs").exists()  # the scenarios are checked before any stage runs
    res = CliRunner().invoke(app, ["run", str(p), "-o", str(out)])
    assert res.exit_code == 2 and "stage tests" in res.stderr


def test_report_shows_the_identification_with_intervals(
    mini_study: tuple[Path, PipelineSummary],
) -> None:
    out = mini_study[0] / "study"
    html = (out / "report.html").read_text()
    ident = json.loads((out / "tables" / "identify.json").read_text())["5inch"]
    assert "Drag identified from the excitation flights" in html
    lo, hi = ident["d_ci95"][0]
    assert f"{ident['d'][0]:.4f}" in html and f"{lo:.4f} .. {hi:.4f}" in html


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Scenario]:
    """Recorded flights for a ``[logs]`` stage: two in constant wind, and a corrupted file."""
    import os

    from quadlog.io import write_parquet
    from quadlog.sim import load_scenario, simulate

    base = tmp_path_factory.mktemp("recorded")
    d = base / "flights"
    d.mkdir()
    sc = load_scenario("excitation-wind")
    for s in (0, 1):
        write_parquet(
            simulate(sc, "drag_utilization", seed=s, duration=30.0).log, d / f"f{s}.parquet"
        )
    (d / "f9_broken.mcap").write_bytes(b"\x89MCAP0\r\n" + os.urandom(300))
    (d / "old").mkdir()  # a directory that is not a log
    (d / "old" / "notes.txt").write_text("not a log")
    return base, sc


def test_logs_stage_identifies_and_replays_each_recorded_flight(
    flights: tuple[Path, Scenario],
) -> None:
    import pyarrow.parquet as pq

    base, sc = flights
    p = base / "fleet.toml"
    p.write_text('title = "fleet"\n[logs]\npaths = ["flights/*"]\nwind = true\nreplay = "5inch"\n')
    out = base / "out"
    s = run_pipeline(p, out)
    assert s["ran"] == ["logs", "outputs"]
    rows = {
        r["log"].rsplit("/", 1)[-1]: r
        for r in pq.read_table(out / "tables" / "fleet.parquet").to_pylist()
    }
    assert sorted(rows) == ["f0.parquet", "f1.parquet", "f9_broken.mcap"]
    true_d = sc.vehicle.drag_d
    wind = sc.wind_base
    for name in ("f0.parquet", "f1.parquet"):
        r = rows[name]
        assert r["error"] is None and r["replay_error"] is None
        assert r["d1_lo"] <= r["d1"] <= r["d1_hi"] and abs(r["d1"] / true_d[0] - 1) < 0.05
        # the WSO, fed the D this flight gave, recovers the wind it flew in, short of the part
        # its start-up transient still hides (it starts at zero)
        for i, c in enumerate("xy"):
            missing = 1 - r[f"wso_wind_{c}"] / wind[i]
            assert 0 < missing <= r["wso_unsettled_fraction"] + 0.01, (c, missing)
    assert (
        "f9_broken.mcap" in rows["f9_broken.mcap"]["error"] and rows["f9_broken.mcap"]["d1"] is None
    )
    html = (out / "report.html").read_text()
    assert "Fleet: 3 logs, 1 with errors" in html
    r0 = rows["f0.parquet"]
    # 30 s flights: about 3 of the WSO's time constants, so it has not settled (and says so)
    frac = r0["wso_unsettled_fraction"]
    assert 0.05 < frac < 0.1 and "WSO not settled" in r0["replay_warnings"]
    assert (
        f"{r0['wso_wind_x']:+.2f}, {r0['wso_wind_y']:+.2f} (WSO, {100 * frac:.0f} % unsettled)"
        in html
    )
    again = run_pipeline(p, out)
    assert again["skipped"] == ["logs", "outputs"]
    import os

    f0 = base / "flights" / "f0.parquet"
    os.utime(f0, ns=(f0.stat().st_atime_ns, f0.stat().st_mtime_ns + 10**9))  # a log changed
    assert run_pipeline(p, out)["ran"] == ["logs", "outputs"]


@pytest.mark.parametrize(
    ("logs", "match"),
    [
        (
            'paths = ["nowhere/*.ulg"]',
            r"stage logs: nowhere/\*\.ulg: the pattern matches no log file",
        ),
        ('paths = ["flights/*"]\nmas = 1.0', r"stage logs: \[logs\] mas: unknown key"),
        ('paths = ["flights/*"]\nmass = -1', r"stage logs: \[logs\] mass: must be a positive"),
        ('paths = ["flights/*"]\nreplay = "7inch"', r"stage logs: \[logs\] replay: .*7inch"),
        ("paths = []", r"stage logs: \[logs\] paths: give a list"),
        (
            'paths = ["flights/*"]\nwind = "yes"',
            r"stage logs: \[logs\] wind: must be true or false",
        ),
        ('paths = ["flights/old"]', r"stage logs: flights/old: is a directory, not a rosbag2"),
    ],
)
def test_logs_stage_bad_input_names_the_key_or_pattern(
    flights: tuple[Path, Scenario], logs: str, match: str
) -> None:
    base, _ = flights
    p = base / "bad.toml"
    p.write_text(f"[logs]\n{logs}\n")
    with pytest.raises(PipelineError, match=match):
        run_pipeline(p, base / "bad_out")
    # the command says the same in one line, brackets and all (not read as markup)
    res = CliRunner().invoke(app, ["run", str(p), "-o", str(base / "bad_out")])
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1, res.output
    # the pipeline file first, then the stage, the key and the reason
    assert re.search(f"^quadlog: error: {re.escape(str(p.resolve()))}: {match}", lines[0]), lines[0]
    assert not (base / "bad_out" / "report.html").exists()


def test_logs_stage_inputs_paths_and_reruns(
    flights: tuple[Path, Scenario], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Relative paths from another directory, overlapping patterns, non-log directories, and
    reruns when the gains file (not only a log) changes."""
    import pyarrow.parquet as pq

    base, _ = flights
    gains = base / "gains.toml"
    gains.write_text(
        "[gains]\nkp = [1, 1, 1]\nkd = [1, 1, 1]\ngamma = [0, 0, 0]\nl_do = [0.3, 0.3, 0.3]\n"
        "l_wso = [0.4, 0.4, 0.4]\n"
    )
    p = base / "rel.toml"
    p.write_text(
        '[logs]\npaths = ["flights/*.parquet", "flights/f0.parquet", "flights/*"]\n'
        'wind = true\nreplay = "gains.toml"\n'
    )
    monkeypatch.chdir(tmp_path)  # somewhere else: the paths are the pipeline file's
    rel_pipeline = Path(p).relative_to(Path(p).anchor)
    monkeypatch.chdir(Path(p).anchor)
    s = run_pipeline(str(rel_pipeline), Path(tmp_path.relative_to(tmp_path.anchor)) / "o")
    rows = pq.read_table(Path(s["fleet"])).to_pylist()
    names = [Path(r["log"]).name for r in rows]
    assert names == ["f0.parquet", "f1.parquet", "f9_broken.mcap"]  # each log once, no 'old'
    assert all(Path(r["log"]).is_absolute() for r in rows)
    assert Path(s["output"]).is_absolute()
    x0 = rows[0]["wso_wind_x"]
    assert run_pipeline(str(rel_pipeline), Path(s["output"]))["ran"] == []
    gains.write_text(gains.read_text().replace("l_wso = [0.4, 0.4, 0.4]", "l_wso = [2, 2, 2]"))
    again = run_pipeline(str(rel_pipeline), Path(s["output"]))
    assert again["ran"] == ["logs", "outputs"]  # the gains changed: the WSO is replayed
    x1 = pq.read_table(Path(s["fleet"])).to_pylist()[0]["wso_wind_x"]
    assert abs(x1 - 1.5) < abs(x0 - 1.5)  # a faster observer settles closer to the wind


def test_bad_logs_table_stops_the_run_before_any_stage(tmp_path: Path) -> None:
    p = tmp_path / "p.toml"
    p.write_text(
        '[[tests]]\nscenario = "test3"\nmethods = ["wso"]\nseeds = [0]\n'
        '[logs]\npaths = ["none/*.ulg"]\n'
    )
    with pytest.raises(PipelineError, match="stage logs: none"):
        run_pipeline(p, tmp_path / "out")
    assert not (tmp_path / "out" / "logs").exists()  # no flight was simulated first


def test_stale_identification_is_not_reported_once_removed(mini_done: Path, tmp_path: Path) -> None:
    mini, out = mini_done, tmp_path / "study"
    text = mini.read_text()  # the [[identify]] table removed
    mini.write_text(text[: text.index("[[identify]]")] + text[text.index("[[tests]]") :])
    s = run_pipeline(mini, out)
    assert s["identified_d"] == {}
    assert "Drag identified from the excitation flights" not in (out / "report.html").read_text()


def test_wind_stage_with_one_run_and_with_none(tmp_path: Path) -> None:
    p = tmp_path / "w.toml"
    p.write_text('[wind]\nscenario = "test5"\nruns = 1\n')
    run_pipeline(p, tmp_path / "one")
    assert "(one run: no spread)" in (tmp_path / "one" / "report.html").read_text()
    p.write_text('[wind]\nscenario = "test5"\nruns = 0\n')
    with pytest.raises(PipelineError, match=r"stage wind: \[wind\] runs: must be a whole number"):
        run_pipeline(p, tmp_path / "none")


def _failing_run(
    monkeypatch: pytest.MonkeyPatch, method: str, calls: list[tuple[Any, ...]] | None = None
) -> None:
    """Runs of ``method`` fail as a run does (its error returned); every job is counted in
    ``calls``. Method ids are checked before any stage, so a bad run is made here."""
    import quadlog.pipeline.stages.tests as pl

    real = pl.fly_and_write

    def counted(*job: Any) -> str | None:  # the stage's positional job
        if calls is not None:
            calls.append(job)
        return f"{method}: injected failure" if job[1] == method else real(*job)

    monkeypatch.setattr(pl, "fly_and_write", counted)


def test_a_stage_that_failed_half_way_is_never_skipped_later(
    mini_done: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mini, out = mini_done, tmp_path / "study"
    good = mini.read_text()
    assert run_pipeline(mini, out)["ran"] == []  # the finished run
    mini.write_text(MINI.format(methods='["drag_utilization", "du_do"]'))
    with monkeypatch.context() as m:
        _failing_run(m, "du_do")
        with pytest.raises(PipelineError, match="stage tests: test3 du_do seed 0"):
            run_pipeline(mini, out)
    mini.write_text(good)  # back to the configuration that had finished before
    assert "tests" in run_pipeline(mini, out)["ran"]


def test_the_first_failing_run_stops_the_stage_at_once(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[object, ...]] = []
    _failing_run(monkeypatch, "du_do", calls)
    p = tmp_path / "p.toml"
    p.write_text('[[tests]]\nscenario = "test3"\nmethods = ["du_do", "wso"]\nseeds = [0, 1, 2]\n')
    with pytest.raises(PipelineError, match="stage tests: test3 du_do seed 0"):
        run_pipeline(p, tmp_path / "out")
    assert len(calls) == 1  # the five runs after the failing one were not flown


def test_an_unknown_method_is_refused_before_any_run(
    mini: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[object, ...]] = []
    _failing_run(monkeypatch, "", calls)
    mini.write_text(MINI.format(methods='["drag_utilization", "nosuch"]'))
    with pytest.raises(PipelineError, match=r"stage tests: tests\[0\] methods: unknown method"):
        run_pipeline(mini, tmp_path / "out")
    assert calls == [] and not (tmp_path / "out").exists()


@pytest.mark.slow
def test_a_sweep_flies_each_variant_and_scores_it_against_the_paper(tmp_path: Path) -> None:
    """``[tests.vary]``: every combination a scenario of its own; the plant's D scaled while the
    controllers keep the nominal one; runs that diverge (mocap differencing on Test #2) and
    runs that fly share one CSV; ``tables/paper_gap.json`` scores each variant."""
    p = tmp_path / "sweep.toml"
    p.write_text(
        '[[tests]]\nscenario = "test2"\nmethods = ["baseline", "drag_utilization"]\n'
        'seeds = [0, 1]\n[tests.vary]\nestimator = ["complementary", "differentiate"]\n'
        "drag_scale = [1.0, 1.5]\n"
    )
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["run", str(p), "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["paper_gap"]["table"] == str(out / "tables" / "paper_gap.json")
    rows = (out / "tables" / "rmse.csv").read_text().splitlines()
    assert len(rows) == 1 + 16 and "divergence_cause" in rows[0]
    from quadlog.io import read_log

    lg = read_log(out / "logs" / "test2-comp-D1.5" / "baseline_s0.parquet")
    assert lg.meta.extra["controller_d"] == [0.28, 0.26, 0.0]  # the controllers: nominal
    assert lg.meta.true_d == pytest.approx([0.42, 0.39, 0.0])  # the plant: 1.5x
    assert lg.meta.extra["variant"] == {"estimator": "complementary", "drag_scale": 1.5}
    gap = json.loads((out / "tables" / "paper_gap.json").read_text())
    g = {x["scenario"]: x for x in gap["groups"]}
    assert set(g) == {"test2-comp-D1", "test2-comp-D1.5", "test2-diff-D1", "test2-diff-D1.5"}
    assert (
        g["test2-comp-D1.5"]["median_rmse_m"]["baseline"]
        > (g["test2-comp-D1"]["median_rmse_m"]["baseline"])
    )
    paper = g["test2-comp-D1"]["paper_rmse_m"]
    assert g["test2-comp-D1"]["ratio"]["baseline"] == pytest.approx(
        g["test2-comp-D1"]["median_rmse_m"]["baseline"] / paper["baseline"]
    )
    for sid in ("test2-diff-D1", "test2-diff-D1.5"):  # every run diverged: nothing to score
        assert g[sid]["diverged"] == {"baseline": 2, "drag_utilization": 2}
        assert g[sid]["scale"] is None and g[sid]["complete"] is False
        assert [o["verdict"] for o in g[sid]["orderings"]] == ["no run"]
    # a combination that lost a test to divergence does not compete for "closest"
    (closest,) = gap["closest"]
    assert closest["left_out"] == [
        "estimator differentiate, drag_scale 1",
        "estimator differentiate, drag_scale 1.5",
    ]
    assert "differentiate" not in closest["by_magnitude"]
    assert "which assumptions come closest to Table II" in (out / "report.html").read_text()
    assert summary["paper_gap"]["closest"] == gap["closest"]
    res = CliRunner().invoke(app, ["run", str(p), "-o", str(out)])  # the console says it too
    assert res.exit_code == 0 and "paper's gap, test2: closest in magnitude" in res.stdout
