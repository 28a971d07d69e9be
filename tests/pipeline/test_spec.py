"""quadlog.pipeline.spec: every table and key of a pipeline file typed, unknown keys refused
with one line naming the key, before any stage runs (nothing is written)."""

from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.pipeline import PipelineError
from quadlog.pipeline.spec import load_spec

IDENT = '[[identify]]\nvehicle = "5inch"\nscenario = "excitation"\n'
TESTS = '[[tests]]\nscenario = "test3"\n'
WIND = '[wind]\nscenario = "test5"\n'
LOGS = '[logs]\npaths = ["f.parquet"]\n'


@pytest.mark.parametrize(
    ("text", "message"),
    [
        # an unknown key in each table
        (
            'title = "t"\nunknown = 1\n',
            "stage load: unknown: unknown key; known: identify, logs, runs, tests, title, wind",
        ),
        (
            '[[unused]]\nscenario = "test3"\n',
            "stage load: unused: unknown key; known: identify, logs, runs, tests, title, wind",
        ),
        (
            IDENT + "sed = 1\n",
            "stage identify: identify[0] sed: unknown key; known: axes, scenario, seed, vehicle",
        ),
        (
            TESTS + "seed = [0]\n",
            "stage tests: tests[0] seed: unknown key; known: methods, scenario, seeds, vary",
        ),
        (
            TESTS + TESTS + "method = ['wso']\n",
            "stage tests: tests[1] method: unknown key; known: methods, scenario, seeds, vary",
        ),
        (WIND + "run = 2\n", "stage wind: [wind] run: unknown key; known: runs, scenario"),
        (
            LOGS + "mas = 1.0\n",
            "stage logs: [logs] mas: unknown key; known: axes, drag, drift_z, known_wind, map, "
            "mass, max_offset, max_wind_ci, max_wind_horizontal, max_wind_vertical, model, "
            "offset_group, offsets, paths, replay, vehicle, wind, wind_window",
        ),
        (
            LOGS + 'model = "cubic"\n',
            "stage logs: [logs] model: must be linear, quadratic, rotor, aero or auto, got 'cubic'",
        ),
        (
            LOGS + "known_wind = [1, 2]\n",
            "stage logs: [logs] known_wind: must be [x, y, z] in m/s (NED), got [1, 2]",
        ),
        (
            LOGS + 'model = "auto"\n',
            "stage logs: [logs]: --model auto: needs --known-wind X,Y,Z (0,0,0 for calm or "
            "indoor flights)",
        ),
        # wrong types
        ("title = 3\n", "stage load: title: must be a string, got 3"),
        (
            'identify = {vehicle = "5inch"}\n',
            "stage load: [[identify]]: must be an array of tables ([[identify]])",
        ),
        (
            '[[identify]]\nvehicle = 5\nscenario = "excitation"\n',
            "stage identify: identify[0] vehicle: must be a scenario or vehicle name or file",
        ),
        (
            IDENT + "seed = 1.5\n",
            "stage identify: identify[0] seed: must be a whole number >= 0, got 1.5",
        ),
        (
            IDENT + "seed = true\n",
            "stage identify: identify[0] seed: must be a whole number >= 0, got True",
        ),
        (
            IDENT + 'axes = "z"\n',
            "stage identify: identify[0] axes: must be auto, xy or xyz, got 'z'",
        ),
        (
            "[[tests]]\nscenario = 3\n",
            "stage tests: tests[0] scenario: must be a scenario name or file",
        ),
        (
            TESTS + 'methods = "wso"\n',
            "stage tests: tests[0] methods: must be a list of method ids, got 'wso'",
        ),
        (
            TESTS + "seeds = [true]\n",
            "stage tests: tests[0] seeds: must be a list of whole numbers >= 0, got [True]",
        ),
        (
            TESTS + "[tests.vary]\nwind_speed = [1.0]\n",
            "stage tests: tests[0]: vary.wind_speed: unknown sweep axis 'wind_speed'; "
            "known: drag_scale, estimator, latency, thrust_map_error, jet_radius, rotor_drag",
        ),
        (
            TESTS + "[tests.vary]\nlatency = [0.02, -1]\n",
            "stage tests: tests[0]: vary.latency: latency must be a latency from 0 to 1 s, got -1",
        ),
        (TESTS + "vary = 3\n", "stage tests: tests[0] vary: must be a table of axis = [values]"),
        ('wind = "test5"\n', "stage wind: [wind] scenario: must be a scenario name or file"),
        (
            WIND + 'runs = "2"\n',
            "stage wind: [wind] runs: must be a whole number from 1 to 1000, got '2'",
        ),
        (
            LOGS + 'mass = "1"\n',
            "stage logs: [logs] mass: must be a positive number (kg), got '1'",
        ),
        (LOGS + "map = 3\n", "stage logs: [logs] map: must be a string, got 3"),
        (LOGS + 'axes = "z"\n', "stage logs: [logs] axes: must be auto, xy or xyz, got 'z'"),
        (LOGS + "drift_z = 0\n", "stage logs: [logs] drift_z: must be a positive number, got 0"),
        ("[logs]\npaths = 3\n", "stage logs: [logs] paths: give a list of files or glob patterns"),
    ],
)
def test_a_bad_key_or_value_is_refused_in_one_line_naming_it(
    tmp_path: Path, text: str, message: str
) -> None:
    (tmp_path / "f.parquet").write_bytes(b"")  # what [logs] paths names: the file exists
    p = tmp_path / "p.toml"
    p.write_text(text)
    with pytest.raises(PipelineError) as info:
        load_spec(p)
    message = f"{p.resolve()}: {message}"  # the line names the pipeline file first
    assert str(info.value) == message
    # the command: that line, exit code 2, nothing written
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["run", str(p), "-o", str(out)])
    assert res.exit_code == 2, res.output
    assert res.stderr.splitlines() == [f"quadlog: error: {message}"]  # no blank line first
    assert not out.exists()


def test_the_bundled_pipeline_is_valid_and_planned() -> None:
    spec = load_spec("paper")
    assert spec.title.startswith("Drag-utilization paper")
    assert [i["vehicle"] for i in spec.identify.items] == ["5inch", "6inch"]
    assert sorted(spec.tests.scenarios) == ["test1", "test2", "test3", "test4"]
    assert len(spec.tests.runs) == len(set(spec.tests.runs)) > 0
    assert spec.wind.scenario is not None and spec.wind.scenario.id == "test5"
    assert spec.wind.runs == spec.wind.scenario.runs
    assert spec.logs.table is None and spec.logs.paths == []
    # every scenario and vehicle file read is an input (the stage keys hash their contents)
    assert all(f in spec.inputs() for f in spec.tests.files + spec.identify.files)


def test_the_paper_gap_pipeline_plans_every_combination_once() -> None:
    spec = load_spec("paper-gap")
    runs = spec.tests.runs
    assert len(runs) == len(set(runs)) == 2 * 32 * 5 * 3 + 2 * 4 * 3 * 5 + 2 * 3 * 5
    ids = sorted(spec.tests.scenarios)
    assert "test2-D1.5-diff-L60-T3-H0" in ids and "test4-R0.6-D1.5" in ids
    assert "test4-uniform-D1" in ids and len(ids) == 32 * 2 + 4 * 2 + 2
    v = spec.tests.scenarios["test2-D1.5-diff-L60-T3-H0"]
    nominal = spec.tests.scenarios["test2-D1-comp-L20-T0-H0"]
    assert list(v.vehicle.drag_d) == [1.5 * x for x in nominal.vehicle.drag_d]
    assert v.sensors.estimator == "differentiate" and v.sensors.mocap_latency == 0.06
    assert v.vehicle.plant.thrust_map_error == -0.03
    assert nominal.vehicle.plant.thrust_map_error == 0.0
    h = spec.tests.scenarios["test2-D1.5-diff-L60-T3-H1"]
    assert h.vehicle.plant.rotor_drag_from_d and not v.vehicle.plant.rotor_drag_from_d
    assert spec.tests.bases["test2-D1.5-diff-L60-T3-H0"] == "test2"
    assert spec.tests.bases["test4-uniform-D1"] == "test4-uniform"
    assert spec.tests.variants["test4-R0.6-D1.5"] == {"jet_radius": 0.6, "drag_scale": 1.5}
