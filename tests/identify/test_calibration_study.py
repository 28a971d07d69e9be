"""Issue 23's calibration study, small (``benchmarks/study_calibration.py`` with 20 s flights):
RotorPy's hummingbird with the per-rotor H-force (``rotor_drag = "from_d"``) and translational
lift, only the collective thrust logged, three controllers each a configuration with its own
constant accelerometer offset (0.3-0.5 m/s^2 per axis), winds 0/4/8/12 m/s north, figure-eights
at 1-2 m/s and heading +-6 deg. Everything through the workflows the command line runs, each
calibration through a written ``vehicle.toml``.

Measured with these 20 s flights and the default axes (x, y, z), rotor form from the thrust,
calibrated on 0 + 8 m/s: one offset per configuration gives the 4 m/s winds -6.1, -2.0, -3.6 %
and the 12 m/s winds +11.4, +12.4, +12.2 % (raw: not printed, the calibrated-range gate refuses
them at the far end of their intervals, 14.4-16 m/s against 12.3); per-flight offsets give
+5.4, -29.7, +12.7 % and +5.1, -4.7, +6.9 %. The rotor form's 12 m/s shortfall is the plant's
terms it lacks: the parasitic drag c |u| u (22 % of the H-force at 12 m/s) and the translational
lift k_h |u_h|^2 on the rotor thrust (2.3 m/s^2 on z); the aero form carries both (its own
test below; tests/identify/test_aero_form.py compares it with the plant term by term).
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from quadlog.errors import InvalidValueError
from quadlog.io import write_log
from quadlog.model.flightlog import FlightLog
from quadlog.workflows.requests import IdentifyRequest
from tests.identify.cli import one_line_error, run
from tests.paths import REPO


def _study() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "study_calibration", REPO / "benchmarks" / "study_calibration.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses resolve their module
    spec.loader.exec_module(mod)
    return mod


S = _study()


@pytest.fixture(scope="module")
def logs() -> dict[tuple[str, float], FlightLog]:
    out: dict[tuple[str, float], FlightLog] = S.fly(20.0)
    return out


@pytest.mark.slow
def test_one_offset_per_configuration_against_per_flight_offsets(
    logs: dict[tuple[str, float], FlightLog], tmp_path: Path
) -> None:
    """Calibrated on 0 + 8: with one offset per configuration the three configurations' winds
    agree (one drag model, each configuration's offset removed: spreads of 0.16 m/s at 4 and
    12 m/s measured) and the 4 m/s ones are printed within 10 % with intervals covering the
    truth; with per-flight offsets a new flight gets the six flights' mean offset, and
    drag_utilization's (-0.3 m/s^2 on x against a mean of +0.2) puts its 4 m/s wind 30 % low
    (inside its wide interval). The 12 m/s wind is not printed by either: its airspeed at the
    far end of its interval is beyond the calibrated range."""
    est: dict[str, dict[float, list[Any]]] = {}
    for mode in ("group", "per-flight"):
        path, cal = S.calibrate(logs, (0.0, 8.0), "rotor", mode, tmp_path)
        assert cal.model.rotor_input == "thrust" and cal.model.offset_mode == mode
        est[mode] = {
            w: [S.estimate(path, logs[(m, w)], m, mode, w, wso=False) for m in S.CONFIGS]
            for w in (4.0, 12.0)
        }
    for w in (4.0, 12.0):
        grouped = [e.raw for e in est["group"][w]]
        per = [e.raw for e in est["per-flight"][w]]
        assert max(grouped) - min(grouped) < 0.3, grouped
        assert max(per) - min(per) > 1.0, per
        for e in est["group"][w] + est["per-flight"][w]:
            if w == 12.0:
                assert e.printed is None and "far end of its 95 % interval" in str(e.reason)
    for e in est["group"][4.0]:
        assert e.printed is not None and abs(e.error(e.printed)) < 10.0 and e.covered
    du = est["per-flight"][4.0][list(S.CONFIGS).index("drag_utilization")]
    assert du.error(du.raw) < -20.0 and du.covered


@pytest.mark.slow
def test_leave_one_wind_out_prints_only_what_the_calibration_spans(
    logs: dict[tuple[str, float], FlightLog], tmp_path: Path
) -> None:
    """Each wind held out in turn: the calm and the 12 m/s flights lie outside the other
    three's airspeeds and are not printed (the gate at either end of the range, judged at
    the far end of the interval); the 4 and 8 m/s winds are, within 10 % (measured 3.7-7.0 %)
    with one offset per configuration. Coverage of the printed intervals: 5 of 6 measured
    (du_do at 8 m/s, 7.0 % low, misses); of all 12 raw intervals 5 (the extrapolated ones
    are narrow: the form's misfit beyond the range is in no interval, hence the gate)."""
    table = S.lowo_table(logs, ["rotor"], tmp_path, "auto", wso=False)
    ests = table[("rotor", "group")]
    for e in ests:
        if e.truth in (0.0, 12.0):
            assert e.printed is None, (e.truth, e.raw)
        else:
            assert e.printed is not None and abs(e.error(e.printed)) < 10.0, e
    assert sum(e.covered for e in ests if e.printed is not None) >= 5


@pytest.mark.slow
def test_the_aero_form_carries_the_plants_terms_to_12_m_s(
    logs: dict[tuple[str, float], FlightLog], tmp_path: Path
) -> None:
    """The aero form (rotor-scaled H-force, parasitic drag, translational lift) calibrated on
    0 + 8 with one offset per configuration: the 4 m/s winds printed within 10 % by identify
    and by the WSO (which holds only the part of the offset that is a force: here none) with
    intervals covering the truth; the 12 m/s winds within 5 % raw (the rotor form's are 11-12 %
    off) and still not printed: their airspeed lies beyond the calibrated range (the gate is
    the user's choice, --extrapolation, not the form's)."""
    path, cal = S.calibrate(logs, (0.0, 8.0), "aero", "group", tmp_path)
    assert cal.model.form == "aero" and cal.model.lift > 0
    for m in S.CONFIGS:
        e4 = S.estimate(path, logs[(m, 4.0)], m, "group", 4.0)
        assert e4.printed is not None and abs(e4.error(e4.printed)) < 10.0 and e4.covered, e4
        assert e4.wso is not None and abs(e4.error(e4.wso)) < 10.0, e4
        e12 = S.estimate(path, logs[(m, 12.0)], m, "group", 12.0, wso=False)
        assert abs(e12.error(e12.raw)) < 5.0 and e12.printed is None, e12


def test_offset_options_through_the_request() -> None:
    req = IdentifyRequest(known_wind=((0.0, 0.0, 0.0),), offset_group=("A",), model="rotor")
    assert req.options().offsets == "group" and req.options().offset_group == ("A",)
    back = IdentifyRequest.from_dict(req.to_dict())
    assert back == req and "--offset-group A" in req.command_line()
    per = IdentifyRequest(known_wind=((0.0, 0.0, 0.0),), offsets="per-flight")
    assert "--offsets per-flight" in per.command_line()
    assert IdentifyRequest.from_dict({"offset_group": "B"}).offset_group == ("B",)
    with pytest.raises(InvalidValueError, match="--offset-group"):
        IdentifyRequest(offset_group=("bad]name",))
    with pytest.raises(InvalidValueError, match="--offsets: must be one of group, per-flight"):
        IdentifyRequest(offsets="shared")
    with pytest.raises(InvalidValueError, match="--offset-group/--offsets"):
        IdentifyRequest(offset_group=("A",)).check()
    with pytest.raises(InvalidValueError, match="with --drag the file's offsets are held"):
        IdentifyRequest(drag="v.toml", wind=True, offsets="per-flight").check()


@pytest.mark.slow
def test_cli_offset_groups_file_and_refusals(
    logs: dict[tuple[str, float], FlightLog], tmp_path: Path
) -> None:
    paths = {}
    for key in (("baseline", 0.0), ("baseline", 8.0), ("du_do", 0.0), ("du_do", 8.0)):
        p = tmp_path / f"{key[0]}_{key[1]:g}.parquet"
        write_log(logs[key], p)
        paths[key] = str(p)
    veh = tmp_path / "veh.toml"
    args = ["identify", *paths.values(), "--model", "rotor", "-o", str(veh), "--json"]
    for m, w in paths:
        args += ["--known-wind", f"{w:g},0,0", "--offset-group", m]
    res = run(*args)
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["offset_mode"] == "group" and set(out["offset_groups"]) == {"baseline", "du_do"}
    assert out["model"]["rotor_input"] == "thrust"
    new = tmp_path / "du_do_4.parquet"
    write_log(logs[("du_do", 4.0)], new)
    res = run(
        "identify", str(new), "--drag", str(veh), "--wind", "--offset-group", "du_do", "--json"
    )
    assert res.exit_code == 0, res.output
    wind = json.loads(res.stdout)
    assert wind["offset_group"] == "du_do" and wind["wind"][0] == pytest.approx(4.0, rel=0.1)
    # the same flight in the text form says which group's offset it held
    res = run("identify", str(new), "--drag", str(veh), "--wind", "--offset-group", "du_do")
    assert "offset held: group du_do's" in res.stdout
    one_line_error(
        run("identify", str(new), "--drag", str(veh), "--wind"),
        "--offset-group",
        "baseline, du_do",
        "name the new flight's",
    )
    one_line_error(
        run(*args[:5], "--known-wind", "0,0,0", "--offset-group", "A", "--offset-group", "B"),
        "--offset-group",
        "given 2 times for 4 logs",
    )
    one_line_error(
        run(*args[:5], "--known-wind", "0,0,0", "--offsets", "per-flight", "--offset-group", "A"),
        "--offset-group",
        "not with --offsets per-flight",
    )
