"""On every flight log in ``../shared/data``: ``identify``, ``batch identify`` and a pipeline's
``[logs]`` stage give the same numbers (same model, same options); no wind beyond the
plausibility bounds is printed; fleet rows know their vehicle and its clock."""

from __future__ import annotations

import functools
import json
import math
import re
from pathlib import Path
from typing import Any

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.model.fleet import FleetRow, drift_check
from quadlog.pipeline.fleet import run_batch_identify
from tests.paths import REPO

ROOT = REPO
DATA = ROOT.parent / "shared" / "data"
BB_MAP = ROOT / "datasets" / "maps" / "blackbird.toml"
BB = DATA / "flights" / "blackbird" / "mcap"

# a sweep of identify, batch identify and the [logs] stage over every shared flight log
pytestmark = [pytest.mark.data, pytest.mark.slow]

# (log, topic map): the flights, and a simulator bag without an IMU (an error on every path)
LOGS: list[tuple[Path, Path | None]] = [
    *(
        (DATA / "ulog" / n, None)
        for n in (
            "auterion_quad_dragfusion.ulg",
            "auterion_quad_nogps.ulg",
            "fsyrh_octo_log61.ulg",
            "fsyrh_octo_log123.ulg",
        )
    ),
    *((BB / f"clover_yawForward_5p0_{s}_zstd", BB_MAP) for s in ("train", "val", "test")),
    (DATA / "bags" / "ros1_rotors" / "waypoint_example.bag", None),
]
KEYS = [f"d{i}" for i in (1, 2, 3)] + [f"d{i}_{e}" for i in (1, 2, 3) for e in ("lo", "hi")]
WIND_KEYS = [f"wind_{c}" for c in "xyz"]


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))


def _cli(log: Path, tmap: Path | None, *extra: str) -> tuple[int, dict[str, Any] | None, str]:
    args = ["identify", str(log), *(["--map", str(tmap)] if tmap else []), *extra]
    res = CliRunner().invoke(app, args)
    doc = json.loads(res.stdout) if res.exit_code == 0 and "--json" in extra else None
    return res.exit_code, doc, res.output  # the console: answers (stdout) and warnings


def _as_row(d: dict[str, Any]) -> dict[str, Any]:
    row: dict[str, Any] = {}
    for i in range(3):
        ci = d["d_ci95"][i]
        row[f"d{i + 1}"] = d["d"][i]
        row[f"d{i + 1}_lo"] = None if ci is None else ci[0]
        row[f"d{i + 1}_hi"] = None if ci is None else ci[1]
    for j, c in enumerate("xyz"):
        row[f"wind_{c}"] = None if d["wind"] is None else d["wind"][j]
    return row


@functools.cache
def _batch(wind: bool) -> dict[str, FleetRow]:
    spec = {"wind": wind}  # every other option at identify's defaults
    rows: dict[str, FleetRow] = {}
    for tmap in {m for _, m in LOGS}:
        paths = [str(p) for p, m in LOGS if m == tmap]
        got = run_batch_identify(paths, spec, None, topic_map=None if tmap is None else str(tmap))
        rows.update({r["log"]: r for r in got})
    return rows


@pytest.mark.parametrize("wind", [False, True])
def test_identify_and_batch_identify_give_the_same_numbers(wind: bool) -> None:
    rows = _batch(wind)
    for log, tmap in LOGS:
        code, d, _ = _cli(log, tmap, "--json", *(["--wind"] if wind else []))
        row = rows[str(log)]
        if d is None:  # refused by identify: an error row in the batch, for the same reason
            assert code == 2 and row["error"] is not None, (log.name, row)
            continue
        assert row["error"] is None, (log.name, row["error"])
        want = _as_row(d)
        got: dict[str, Any] = dict(row)
        for k in KEYS + WIND_KEYS:
            assert got[k] == want[k], (log.name, k, got[k], want[k])  # bitwise equal
        assert row["not_determined"] == " | ".join(
            f"{k}: {v}" for k, v in d["not_determined"].items()
        )


def test_the_pipeline_logs_stage_gives_the_same_numbers(tmp_path: Path) -> None:
    from quadlog.pipeline import run_pipeline

    rows = _batch(True)
    for tmap in {m for _, m in LOGS}:
        paths = [str(p) for p, m in LOGS if m == tmap]
        pl = tmp_path / f"p{len(paths)}.toml"
        text = f"[logs]\npaths = {json.dumps(paths)}\nwind = true\n"
        if tmap is not None:
            text += f"map = {json.dumps(str(tmap))}\n"
        pl.write_text(text)
        out = tmp_path / f"out{len(paths)}"
        run_pipeline(pl, out)
        fleet = json.loads((out / "tables" / "fleet.json").read_text())["rows"]
        for r in fleet:
            b = rows[r["log"]]
            assert r["error"] == b["error"], r["log"]
            for k in KEYS + WIND_KEYS:
                assert r.get(k) == b.get(k), (r["log"], k)


def test_no_wind_beyond_the_bounds_is_printed_on_any_log() -> None:
    number = re.compile(r"-?\d+\.\d+")
    for log, tmap in LOGS:
        code, d, _ = _cli(log, tmap, "--json", "--wind")
        if d is None:
            continue
        w = d["wind"]
        ci = d["wind_ci95"]
        for j in range(3):
            if w[j] is not None:  # a reported wind is inside every bound
                assert 0.5 * (ci[j][1] - ci[j][0]) <= 5.0, (log.name, j, ci[j])
            else:
                assert f"wind_{'xyz'[j]}" in d["not_determined"], (log.name, j)
        if w[0] is not None and w[1] is not None:
            assert math.hypot(w[0], w[1]) <= 25.0
        if w[2] is not None:
            assert abs(w[2]) <= 5.0
        code, _, console = _cli(log, tmap, "--wind")
        assert code == 0
        lines = [ln for ln in console.splitlines() if ln.startswith("wind (NED")]
        assert len(lines) == 1, console
        printed = [float(x) for x in number.findall(lines[0])]
        assert printed == [round(x, 2) for x in w if x is not None], (log.name, lines[0])
        # and no raw figure of an undetermined component anywhere on the console
        for j in range(3):
            raw = d["raw"]["wind"][j]
            if w[j] is None and raw is not None and abs(raw) >= 0.05:
                assert f"{raw:.2f}" not in console, (log.name, j, raw)


def test_the_octocopter_and_auterion_cases_are_not_determined_with_reasons() -> None:
    for name, key in (
        ("fsyrh_octo_log61.ulg", "wind_y"),
        ("auterion_quad_dragfusion.ulg", "wind_x"),
    ):
        _, d, _ = _cli(DATA / "ulog" / name, None, "--json", "--wind")
        assert d is not None
        assert d["wind"][1] is None and d["not_determined"][key], (name, d["not_determined"])
        assert d["raw"]["wind"][1] is not None  # the figure is kept, apart


def test_fleet_rows_know_their_vehicle_and_clock() -> None:
    paths = [
        str(DATA / "ulog" / n)
        for n in (
            "fsyrh_octo_log123.ulg",  # given out of time order on purpose
            "fsyrh_octo_log61.ulg",
            "auterion_quad_dragfusion.ulg",
            "auterion_quad_nogps.ulg",
        )
    ]
    rows = {Path(r["log"]).name: r for r in run_batch_identify(paths, {"axes": "xy"}, None)}
    octo = rows["fsyrh_octo_log61.ulg"]["vehicle"]
    assert octo == rows["fsyrh_octo_log123.ulg"]["vehicle"]
    assert octo == "PX4 00060000000031323432333251150032003d airframe 12001"
    assert rows["auterion_quad_dragfusion.ulg"]["vehicle"] not in (octo, None)
    assert rows["auterion_quad_nogps.ulg"]["vehicle"] not in (octo, None)
    for r in rows.values():
        assert r["vehicle_source"] == "ULog sys_uuid and SYS_AUTOSTART"
    # GPS time: log61 flew on 2024-02-06, log123 on 2024-03-01; no GPS time, no start time
    t61 = rows["fsyrh_octo_log61.ulg"]["start_time_ns"]
    t123 = rows["fsyrh_octo_log123.ulg"]["start_time_ns"]
    assert t61 is not None and t123 is not None
    assert 1_707_177_600e9 <= t61 < 1_707_264_000e9 and 1_709_251_200e9 <= t123 < 1_709_337_600e9
    assert rows["auterion_quad_nogps.ulg"]["start_time_ns"] is None
    assert "no GPS time" in str(rows["auterion_quad_nogps.ulg"]["start_time_source"])
    drift = drift_check(list(rows.values()))
    # one comparison: the octocopter's second flight against its first (never another vehicle)
    assert [(d.vehicle, Path(d.log).name) for d in drift] == [(octo, "fsyrh_octo_log123.ulg")]
    # --vehicle names every log's vehicle
    forced = run_batch_identify(paths[:2], {"axes": "xy"}, None, vehicle="octo-1")
    assert [r["vehicle"] for r in forced] == ["octo-1", "octo-1"]
    assert {r["vehicle_source"] for r in forced} == {"--vehicle"}


def _within_bounds(w: list[float | None] | None, where: str) -> None:
    """A wind given as a number is one a flying vehicle meets (identify's bounds)."""
    if w is None:
        return
    x, y = [*w, None, None][:2]
    z = w[2] if len(w) > 2 else None
    if x is not None and y is not None:
        assert math.hypot(x, y) <= 25.0, (where, w)
    for v in (x, y):
        assert v is None or abs(v) <= 25.0, (where, w)
    assert z is None or abs(z) <= 5.0, (where, w)


def test_no_wind_beyond_the_bounds_in_replay_analyse_or_batch_on_any_log(tmp_path: Path) -> None:
    """The WSO's, the replicas' and the autopilot's winds in ``replay --json`` and ``analyse
    --json``, and the WSO column of ``batch identify --replay``, on every shared flight: every
    number inside the bounds identify's winds keep (a D of 0.3 1/s that fits none of these
    vehicles makes the WSO explain the misfit as wind: the gates must say not determined)."""
    runner = CliRunner()
    checked = 0
    for log, tmap in LOGS:
        args = [*(["--map", str(tmap)] if tmap else [])]
        res = runner.invoke(app, ["replay", str(log), *args, "--d", "0.3,0.3,0", "--json"])
        if res.exit_code != 0:
            continue  # refused in one line (checked elsewhere): no numbers at all
        d = json.loads(res.stdout)
        wso = d["estimators"].get("wso")
        if wso is not None:
            _within_bounds(wso["v_w_hat_mean_last5s"], f"{log.name} replay wso")
            checked += 1
        res = runner.invoke(app, ["analyse", str(log), *args, "--json"])
        if res.exit_code == 0:
            for src in json.loads(res.stdout)["winds"]:
                _within_bounds(src["wind"], f"{log.name} analyse {src['name']}")
                checked += src["missing"] is None
    assert checked >= 8, checked  # the sweep saw numbers: the WSO on every flight, and more
    out = tmp_path / "fleet.parquet"
    paths = [str(p) for p, tm in LOGS if tm is None]
    res = runner.invoke(
        app, ["batch", "identify", *paths, "-o", str(out), "--wind", "--replay", "5inch", "--json"]
    )
    assert res.exit_code == 0, res.output
    for row in json.loads(res.stdout)["rows"]:
        for pre in ("wind", "wso_wind"):
            w = [row.get(f"{pre}_{c}") for c in "xyz"]
            _within_bounds(w, f"{row['log']} batch {pre}")
