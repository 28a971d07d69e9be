"""The workflows floor and the API users call: one decision in one place, the same numbers
through the command, the report and Python, answers on stdout, typed choices, a public API
that works after any import order."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import write_parquet
from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate
from quadlog.workflows.requests import IdentifyRequest, ReplayRequest, TuneRequest
from tests.children import QuadlogServer
from tests.paths import REPO, SHARED_DATA

runner = CliRunner()

PUBLIC = ["open_log", "identify", "replay", "tune", "simulate", "report", "IdentifyRequest"]
# the subpackages that share a public function's name, and other modules touched first
TOUCH = [
    "import quadlog.identify.run",
    "import quadlog.replay.run",
    "import quadlog.report.html",
    "from quadlog.identify import IdentifyOptions",
    "quadlog.IdentifyOptions",
    "quadlog.gains_from_vehicle",
    "import quadlog.cli",
    "import quadlog.workflows.identify",
]


def _run_python(code: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120
    )


@pytest.mark.slow  # a fresh interpreter per order: about 20 imports of the package
def test_every_public_name_works_after_any_import_order() -> None:
    # touching a subpackage that shares a public function's name (or a lazy name that
    # imports it) must not replace the function: each order in a fresh interpreter
    checks = "\n".join(f"assert callable(quadlog.{n}), ({n!r}, quadlog.{n})" for n in PUBLIC)
    orders: list[tuple[str, ...]] = [(t,) for t in TOUCH]
    orders += [tuple(TOUCH), tuple(reversed(TOUCH))]
    bodies = ["\n".join(["import quadlog", *order, checks]) for order in orders]
    bodies.append(
        "from quadlog import identify, replay, report, tune\n"
        "import quadlog.identify, quadlog.replay, quadlog.report\n"
        + "\n".join(f"assert callable({n})" for n in ("identify", "replay", "report", "tune"))
    )
    failures = []
    for b in bodies:
        r = _run_python(b)
        if r.returncode != 0:
            failures.append((b, r.stderr[-400:]))
    assert failures == []


def test_the_checker_of_import_orders_can_fail() -> None:
    # without the package's guard a subpackage import does replace the function
    r = _run_python(
        "import sys, types, quadlog\n"
        "import quadlog.identify.run\n"
        "types.ModuleType.__setattr__(quadlog, 'identify', sys.modules['quadlog.identify'])\n"
        "assert callable(quadlog.identify)"
    )
    assert r.returncode != 0 and "AssertionError" in r.stderr


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A simulated Test #1 flight as a recorded one (no method, no true D) in Parquet."""
    lg = simulate(load_scenario("test1"), "baseline", seed=0, duration=14.0).log
    meta = dataclasses.replace(lg.meta, method=None, true_d=None, extra={})
    p = tmp_path_factory.mktemp("rec") / "rec.parquet"
    write_parquet(FlightLog(lg.to_dict(), meta, source=str(p)), p)
    return p


def test_identify_keywords_request_and_command_give_the_same_numbers(recorded: Path) -> None:
    import quadlog

    by_kw = quadlog.identify([recorded], wind=True, axes="xy").to_dict()
    by_req = quadlog.identify([recorded], IdentifyRequest(wind=True, axes="xy")).to_dict()
    res = runner.invoke(app, ["identify", str(recorded), "--wind", "--axes", "xy", "--json"])
    assert res.exit_code == 0, res.output
    by_cli = json.loads(res.stdout)
    for k in ("d", "d_ci95", "wind", "wind_ci95", "not_determined", "n_samples"):
        assert by_kw[k] == by_req[k] == by_cli[k], k
    assert by_kw["wind"] is not None and by_kw["d"][0] is not None
    # without wind the answer differs: the options really reach the fit
    calm = quadlog.identify([recorded], axes="xy").to_dict()
    assert calm["wind"] is None and calm["d"] != by_kw["d"]


def test_a_bad_keyword_is_one_error_naming_it(recorded: Path) -> None:
    import quadlog
    from quadlog.errors import InvalidValueError

    with pytest.raises(InvalidValueError, match="unknown windd"):
        quadlog.identify([recorded], windd=True)
    with pytest.raises(InvalidValueError, match=r"--model.*linear, quadratic, rotor, aero, auto"):
        quadlog.identify([recorded], model="lienar")


def test_identify_results_gate_d_in_python_as_in_json(recorded: Path) -> None:
    import quadlog
    from quadlog.identify import IdentifyResult

    res = quadlog.identify([recorded], axes="xy")
    assert isinstance(res, IdentifyResult)
    d = res.to_dict()
    assert res.d == d["d"]  # the attribute is the gated value, as JSON and console show it
    assert res.raw_d[:2] == d["raw"]["d"][:2]
    text = repr(res)
    assert len(text.splitlines()) <= 8 and len(text) < 800, text
    assert "d1" in text and f"{d['d'][0]:.4f}" in text
    frame = res.to_frame()
    assert list(frame["parameter"])[:3] == ["d1", "d2", "d3"]
    assert frame.loc[frame["parameter"] == "d1", "value"].item() == d["d"][0]


def test_the_report_and_identify_give_the_same_numbers_and_say_how(
    recorded: Path, tmp_path: Path
) -> None:
    for extra in ([], ["--wind"]):
        res = runner.invoke(app, ["identify", str(recorded), *extra, "--json"])
        assert res.exit_code == 0, res.output
        d = json.loads(res.stdout)
        out = tmp_path / f"r{len(extra)}.html"
        rep = runner.invoke(app, ["report", str(recorded), "-o", str(out), *extra])
        assert rep.exit_code == 0, rep.output
        html = out.read_text()
        for i in (0, 1):
            assert f"{d['d'][i]:.4f}" in html, (extra, i)
        cmd = "quadlog identify LOG" + (" --wind" if extra else "")
        assert cmd in html  # the settings block says which identify gives these numbers
        assert ("a constant wind fitted jointly" in html) == bool(extra)


def test_answers_go_to_stdout_and_warnings_to_stderr(
    recorded: Path, quadlog_child: QuadlogServer
) -> None:
    # a process of its own, so stdout and stderr are the real file descriptors
    r = quadlog_child.run("identify", str(recorded))
    assert r.code == 0
    text = r.stdout
    assert "drag (mass-normalised)" in text and "samples; uncertainty" in text
    assert "warning:" not in text  # warnings are on stderr only


def test_a_typo_in_a_choice_lists_the_choices(recorded: Path) -> None:
    for args, choices in (
        (["identify", str(recorded), "--model", "lienar"], ["linear", "quadratic", "rotor"]),
        (["identify", str(recorded), "--export", "px5"], ["px4", "ardupilot"]),
        (["tune", str(recorded), "--autopilot", "inav"], ["px4", "ardupilot"]),
        (["replay", str(recorded), "--thrust-source", "rpm"], ["acc_z", "command"]),
        (["rmse", str(recorded), "--group-by", "seeds"], ["scenario", "vehicle"]),
    ):
        res = runner.invoke(app, args)
        assert res.exit_code == 2, args
        for c in choices:
            assert c in res.output, (args, c)


def test_help_shows_markup_as_text_and_no_bool_placeholder() -> None:
    text = runner.invoke(app, ["replay", "--help"]).output
    assert "TOML with a [gains] table." in text
    for cmd in ("identify", "replay", "report", "tune", "batch", "run"):
        args = [cmd, "identify", "--help"] if cmd == "batch" else [cmd, "--help"]
        h = runner.invoke(app, args).output
        assert "<bool>" not in h and "<list[" not in h, cmd
        assert "Example: quadlog" in h, cmd
    top = runner.invoke(app, ["--help"]).output
    summaries = [ln.strip() for ln in top.split("Commands:")[1].splitlines() if ln.strip()]
    for ln in summaries:
        assert not ln.endswith("..."), ln  # one-line summaries, never cut mid-sentence


def test_tune_with_nothing_to_change_says_so_and_writes_no_bare_file(
    recorded: Path, tmp_path: Path
) -> None:
    out = tmp_path / "drag.params"
    res = runner.invoke(app, ["tune", str(recorded), "-o", str(out)])
    assert res.exit_code == 0, res.output
    import quadlog

    ans = quadlog.tune([recorded], TuneRequest())
    text = out.read_text()
    if ans.recommended:
        assert all(f"\t{k}\t" in text for k in ans.recommended)
    else:
        assert text.startswith("# keep current: ") and "\t" not in text
        assert "keep current: " in res.stdout and "no parameter to change" in res.stdout
    assert ans.summary in res.stdout


def test_the_gains_rule_is_one_rule() -> None:
    from quadlog.workflows.replay import ASSUMED_GAINS, choose_gains

    sc = load_scenario("test1")
    lg = simulate(sc, "baseline", seed=0, duration=2.0).log
    six = FlightLog(lg.to_dict(), dataclasses.replace(lg.meta, vehicle="6inch"))
    other = FlightLog(lg.to_dict(), dataclasses.replace(lg.meta, vehicle="lab-quad"))
    g6, note6 = choose_gains(six)
    g, note = choose_gains(other)
    assert g6.vehicle == "6inch" and note6 is None
    assert g.vehicle == "5inch" and note == ASSUMED_GAINS
    assert choose_gains(other, preset="6inch")[0].vehicle == "6inch"
    assert not np.array_equal(g6.kp, g.kp) or not np.array_equal(g6.l_wso, g.l_wso)


def test_replay_request_refuses_contradictions_in_one_line() -> None:
    from quadlog.errors import InvalidValueError

    with pytest.raises(InvalidValueError, match="--drag/--d"):
        ReplayRequest(drag="x.toml", d=(0.3, 0.3, 0.0))
    with pytest.raises(InvalidValueError, match="--gains/--preset"):
        ReplayRequest(gains="g.toml", preset="5inch")
    with pytest.raises(InvalidValueError, match="--air-density"):
        TuneRequest(air_density=-1.0)


ULOG = SHARED_DATA / "ulog" / "fsyrh_octo_log123.ulg"


@pytest.mark.data
def test_a_map_that_cannot_apply_is_refused_in_one_line() -> None:
    if not ULOG.is_file():
        pytest.skip(f"{ULOG} is absent (real third-party logs are not part of the repository)")
    tmap = REPO / "datasets" / "maps" / "blackbird.toml"
    for cmd in ("identify", "info", "tune", "replay"):
        args = [cmd, str(ULOG), "--map", str(tmap)] + (
            ["--d", "0.3,0.3,0"] if cmd == "replay" else []
        )
        res = runner.invoke(app, args)
        assert res.exit_code == 2, (cmd, res.output)
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and "cannot apply" in lines[0] and "ulog" in lines[0], lines


def test_the_workflows_floor_is_the_only_way_commands_reach_the_numerics() -> None:
    # the commands import the numerics' entry points only through a workflow
    cli = REPO / "quadlog" / "cli"
    text = "\n".join(p.read_text() for p in cli.glob("*.py"))
    for banned in (
        "from quadlog.identify import identify",
        "from quadlog.replay import replay",
        "from quadlog.identify.autopilot import tune",
        "pipeline.fleet import run_identify",
    ):
        assert banned not in text, banned
    assert not re.search(r"gains_from_vehicle\(", text)


def test_max_expansion_is_a_global_option_checked_in_one_line(recorded: Path) -> None:
    bad = runner.invoke(app, ["--max-expansion", "0.5", "info", str(recorded)])
    assert bad.exit_code == 2
    assert bad.stderr.strip().splitlines() == [
        "quadlog: error: --max-expansion: must be a number of times >= 1, got 0.5"
    ]
    ok = runner.invoke(app, ["--max-expansion", "128", "info", str(recorded), "--json"])
    assert ok.exit_code == 0 and json.loads(ok.stdout)["format"] == "parquet"
    assert os.environ.get("QUADLOG_MAX_EXPANSION") == "128.0"
    os.environ.pop("QUADLOG_MAX_EXPANSION", None)


def test_drag_files_hold_any_name_and_read_back(tmp_path: Path) -> None:
    """A vehicle or file name with a newline, ESC, quotes and backslashes from a log is written
    escaped: quadlog reads its own drag.toml back, the name intact."""
    import tomllib

    from quadlog.identify.run import toml_string

    odd = 'quad "x"\n\x1b]0;title\x07\\path\ttab\x7f'
    assert tomllib.loads(f"name = {toml_string(odd)}\n")["name"] == odd
    lg = simulate(load_scenario("excitation"), "drag_utilization", seed=0, duration=20.0).log
    src = tmp_path / f"we{chr(10)}ird.parquet"
    write_parquet(FlightLog(lg.to_dict(), lg.meta, source=str(src)), src)
    import quadlog
    from quadlog.identify import IdentifyResult

    res = quadlog.identify([src], axes="xy")
    assert isinstance(res, IdentifyResult)
    text = res.to_toml()
    assert tomllib.loads(text)["drag"]["sources"] == [str(src)]


def test_the_default_methods_are_the_papers_seven() -> None:
    from quadlog.core.laws import METHODS
    from quadlog.workflows.requests import DEFAULT_METHODS

    assert tuple(m for m in METHODS if m != "faessler") == DEFAULT_METHODS
    assert len(DEFAULT_METHODS) == 7
