"""``quadlog plan``: the reference through knots, the ideal states, the Fisher information
against a Monte-Carlo of identify's own fit, the design's limits, bad input, and every output
checked when read back (the ``.plan`` against a JSON schema of QGroundControl's documented
format, the WPL file through a reader written here, the CSV, the scenario in the simulator)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.core.knots import ACCEL_PEAK, sample_knots
from quadlog.identify.fit import DragData, drag_jacobian, fit_drag
from quadlog.plan import Limits, PlanError, PlanVehicle, Space
from quadlog.plan.design import design, pass_leg
from quadlog.plan.flight import ideal_states, knot
from quadlog.plan.mission import WGS84_A, WGS84_E2, ned_to_geodetic

runner = CliRunner()
FIVE = PlanVehicle("5inch", 0.65, 4.0, (0.28, 0.26, 0.0), noise=0.05, noise_time=0.005)
LIM = Limits(12.0, math.radians(35.0), 5.0, math.radians(90.0), (2.0, 1.0, 0.0))
HOME = (47.397742, 8.545594, 488.0)


def test_knots_fly_a_straight_leg_exactly_and_derivatives_are_consistent() -> None:
    p0 = np.array([0.0, 0.0, -5.0])
    v = np.array([3.0, 4.0, 0.0])
    kn = np.stack(
        [
            knot(0.0, p0, np.zeros(3), 0.0),
            knot(2.0, p0 + v, v, 0.3),
            knot(5.0, p0 + v + 3 * v, v, 0.3),
            knot(7.0, p0 + 5 * v, np.zeros(3), 0.0),
        ]
    )
    tab = sample_knots(kn, 200.0)
    cruise = (tab[:, 0] >= 2.0) & (tab[:, 0] <= 5.0)
    # constant velocity exactly on the straight part, zero acceleration there
    assert np.allclose(tab[cruise, 4:7], v, atol=1e-9)
    assert np.allclose(tab[cruise, 7:10], 0.0, atol=1e-9)
    # the minimum-jerk change of velocity: peak |a| = 1.875 |dv| / T
    acc = np.linalg.norm(tab[tab[:, 0] < 2.0, 7:10], axis=1)
    assert acc.max() == pytest.approx(ACCEL_PEAK * 5.0 / 2.0, rel=1e-3)
    # each column the derivative of the one before (central differences)
    h = 1.0 / 200.0
    inner = np.min(np.abs(tab[1:-1, 0, None] - kn[None, :, 0]), axis=1) > 2 * h
    for col in (1, 4, 7):  # p -> v -> a -> jerk (the jerk steps at a knot: not across one)
        d = (tab[2:, col : col + 3] - tab[:-2, col : col + 3]) / (2 * h)
        want = tab[1:-1, col + 3 : col + 6]
        assert np.allclose(d[inner], want[inner], atol=1e-3 * max(1.0, np.abs(want).max()))
    assert tab[-1, 0] == pytest.approx(7.0) and np.allclose(tab[-1, 1:4], p0 + 5 * v)


def test_ideal_states_satisfy_identify_model_exactly() -> None:
    leg = pass_leg(Space(30, 30, 10), FIVE, LIM, 0.7, 4.0, 0.4, spin=True)
    assert leg is not None
    tab = sample_knots(leg.knots, 50.0)
    acc, vel, r, thrust = ideal_states(tab, FIVE, LIM.wind)
    u = np.einsum("nji,nj->ni", r, vel - np.asarray(LIM.wind))
    assert np.allclose(acc[:, :2], -np.asarray(FIVE.d[:2]) * u[:, :2], atol=1e-9)
    assert np.allclose(acc[:, 2] + thrust, 0.0, atol=1e-9)  # d3 = 0
    fit = fit_drag([DragData(tab[:, 0], acc, vel, r)], (0, 1), wind=True)
    assert fit.value("d1") == pytest.approx(0.28, abs=1e-8)
    assert fit.value("wind_x[0]") == pytest.approx(2.0, abs=1e-7)
    assert fit.value("wind_y[0]") == pytest.approx(1.0, abs=1e-7)


def test_predicted_spread_matches_identify_fit_on_noisy_flights() -> None:
    """The information J'J / s^2 of drag_jacobian against the scatter of fit_drag's answers
    over 40 noisy copies of the same ideal flight (white noise s at the sample rate)."""
    legs = [
        pass_leg(Space(30, 30, 10), FIVE, LIM, c, 3.0, off)
        for c, off in ((0.0, 0.0), (1.6, 1.57), (2.4, 0.0), (4.0, 1.57))
    ]
    kn = np.concatenate(
        [lg.knots + np.r_[i * 40.0, np.zeros(11)] for i, lg in enumerate(legs) if lg is not None]
    )
    kn = kn[np.r_[True, np.diff(kn[:, 0]) > 0]]
    tab = sample_knots(kn, 50.0)
    acc, vel, r, _ = ideal_states(tab, FIVE, LIM.wind)
    d = DragData(tab[:, 0], acc, vel, r)
    names, _, jac = drag_jacobian([d], (0, 1), np.asarray([LIM.wind]), wind=True, d=FIVE.d)
    s = 0.1
    sd = np.sqrt(np.diag(np.linalg.inv(jac.T @ jac))) * s
    rng = np.random.default_rng(1)
    got = []
    for _ in range(40):
        noisy = DragData(d.t, acc + rng.normal(0.0, s, acc.shape), vel, r)
        f = fit_drag([noisy], (0, 1), wind=True)
        got.append([f.value(n) for n in names])
    spread = np.std(np.asarray(got), axis=0, ddof=1)
    for n, a, b in zip(names, spread, sd, strict=True):
        assert a == pytest.approx(b, rel=0.35), n  # 40 draws: the sd's own error is ~11 %


def test_design_stays_inside_the_room_and_the_limits() -> None:
    sp = Space(30, 30, 10)
    p = design(FIVE, sp, LIM, "all")
    tab = p.table(100.0)
    assert p.outside == 0.0 and sp.outside(tab[:, 1:4]) == 0.0
    assert p.tilt_max <= 35.0 + 1e-6
    assert np.linalg.norm(tab[:, 4:7], axis=1).max() <= LIM.max_speed + 1e-9
    assert p.heading_span > 90.0
    assert all(q.met for q in p.predictions if math.isfinite(q.target))
    assert p.duration == pytest.approx(float(p.knots[-1, 0]))


def test_design_refuses_limits_that_cannot_hold_a_leg() -> None:
    small = Limits(8.0, math.radians(35.0), 5.0, 1.5, (0.0, 0.0, 0.0))
    with pytest.raises(PlanError, match=r"holds a straight line of 11.3 m.*8 m/s leg needs"):
        design(FIVE, Space(10, 10, 10), small, "drag", speed_given=True)
    steep = Limits(10.0, math.radians(10.0), 5.0, 1.5, (0.0, 0.0, 0.0))
    with pytest.raises(PlanError, match=r"10.0 deg is below the 1[0-9].[0-9] deg a 10 m/s leg"):
        design(FIVE, Space(30, 30, 10), steep, "drag", speed_given=True)
    windy = Limits(5.0, math.radians(5.0), 5.0, 1.5, (5.0, 0.0, 0.0))
    with pytest.raises(PlanError, match=r"5.0 deg is below the 8.1 deg that hovering"):
        design(FIVE, Space(30, 30, 10), windy, "wind")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--vehicle", "nope"], "--vehicle: unknown vehicle 'nope'"),
        (
            ["--vehicle", "5inch", "--box", "10,10,10", "--max-speed", "8"],
            "--box: a 10 x 10 x 10 m box",
        ),
        (["--vehicle", "5inch", "--max-tilt", "10", "--max-speed", "10"], "--max-tilt: 10.0 deg"),
        (["--vehicle", "5inch", "--home", "95,0,0", "-o", "x.plan"], "--home: latitude 95"),
        (["--vehicle", "5inch", "--home", "47,190,0", "-o", "x.plan"], "--home: longitude 190"),
        (["--vehicle", "5inch", "-o", "x.plan"], "--home: a mission (x.plan) needs"),
        (["--vehicle", "5inch", "--for", "speed"], "--for: must be one of"),
    ],
)
def test_bad_input_is_one_line_exit_2(args: list[str], needle: str, tmp_path: Path) -> None:
    res = runner.invoke(app, ["plan", *args])
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0]


# QGroundControl's "Plan File Format" (developer guide), as a JSON schema: the keys, types and
# the values this vehicle and these commands must have
ITEM = {
    "type": "object",
    "required": ["autoContinue", "command", "doJumpId", "frame", "params", "type"],
    "properties": {
        "autoContinue": {"type": "boolean"},
        "command": {"enum": [16, 20, 22, 115, 178]},
        "doJumpId": {"type": "integer", "minimum": 1},
        "frame": {"enum": [2, 3]},
        "params": {
            "type": "array",
            "minItems": 7,
            "maxItems": 7,
            "items": {"type": ["number", "null"]},
        },
        "type": {"const": "SimpleItem"},
        "Altitude": {"type": "number"},
        "AltitudeMode": {"type": "integer"},
        "AMSLAltAboveTerrain": {"type": ["number", "null"]},
    },
    "additionalProperties": False,
}
PLAN_SCHEMA = {
    "type": "object",
    "required": ["fileType", "version", "mission", "geoFence", "rallyPoints", "groundStation"],
    "properties": {
        "fileType": {"const": "Plan"},
        "version": {"const": 1},
        "groundStation": {"type": "string"},
        "geoFence": {
            "type": "object",
            "required": ["circles", "polygons", "version"],
            "properties": {
                "version": {"const": 2},
                "polygons": {
                    "type": "array",
                    "items": {
                        "type": "object",
                        "required": ["inclusion", "polygon", "version"],
                        "properties": {
                            "inclusion": {"type": "boolean"},
                            "version": {"const": 1},
                            "polygon": {
                                "type": "array",
                                "minItems": 3,
                                "items": {
                                    "type": "array",
                                    "minItems": 2,
                                    "maxItems": 2,
                                    "items": {"type": "number"},
                                },
                            },
                        },
                    },
                },
            },
        },
        "rallyPoints": {
            "type": "object",
            "required": ["points", "version"],
            "properties": {"version": {"const": 2}},
        },
        "mission": {
            "type": "object",
            "required": [
                "version",
                "firmwareType",
                "vehicleType",
                "cruiseSpeed",
                "hoverSpeed",
                "plannedHomePosition",
                "items",
            ],
            "properties": {
                "version": {"const": 2},
                "firmwareType": {"enum": [3, 12]},
                "vehicleType": {"const": 2},
                "cruiseSpeed": {"type": "number", "exclusiveMinimum": 0},
                "hoverSpeed": {"type": "number", "exclusiveMinimum": 0},
                "plannedHomePosition": {
                    "type": "array",
                    "minItems": 3,
                    "maxItems": 3,
                    "items": {"type": "number"},
                },
                "items": {"type": "array", "minItems": 3, "items": ITEM},
            },
        },
    },
}
NAV = {16: 3, 20: 2, 22: 3, 115: 2, 178: 2}  # each command's frame


def _local(home: tuple[float, float, float], lat: float, lon: float) -> tuple[float, float]:
    """North and east (m) of ``lat, lon`` from home on the tangent plane (the inverse)."""
    s2 = math.sin(math.radians(home[0])) ** 2
    m = WGS84_A * (1 - WGS84_E2) / (1 - WGS84_E2 * s2) ** 1.5
    n = WGS84_A / math.sqrt(1 - WGS84_E2 * s2)
    return (
        math.radians(lat - home[0]) * m,
        math.radians(lon - home[1]) * n * math.cos(math.radians(home[0])),
    )


@pytest.fixture(scope="module")
def outputs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, object]]:
    d = tmp_path_factory.mktemp("plan")
    res = runner.invoke(
        app,
        [
            "plan",
            "--vehicle",
            "5inch",
            "--for",
            "all",
            "--box",
            "30,30,10",
            "--expected-wind",
            "2,1,0",
            "--home",
            ",".join(str(x) for x in HOME),
            "--noise",
            "0.05",
            "-o",
            str(d / "f.plan"),
            "-o",
            str(d / "f.waypoints"),
            "-o",
            str(d / "f.csv"),
            "-o",
            str(d / "f.toml"),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    return d, json.loads(res.stdout)


def test_qgc_plan_matches_the_documented_format(outputs: tuple[Path, dict[str, object]]) -> None:
    import jsonschema

    d, _ = outputs
    doc = json.loads((d / "f.plan").read_text())
    jsonschema.validate(doc, PLAN_SCHEMA)
    items = doc["mission"]["items"]
    assert doc["mission"]["firmwareType"] == 12
    assert doc["mission"]["plannedHomePosition"] == list(HOME)
    assert items[0]["command"] == 22 and items[-1]["command"] == 20
    assert [it["doJumpId"] for it in items] == list(range(1, len(items) + 1))
    for it in items:
        assert it["frame"] == NAV[it["command"]], it
        if it["command"] in (16, 22):
            n, e = _local(HOME, it["params"][4], it["params"][5])
            assert abs(n) <= 15.0 and abs(e) <= 15.0  # inside the box
            assert 0.0 < it["params"][6] <= 10.0 and it["Altitude"] == it["params"][6]
        if it["command"] == 178:
            assert it["params"][0] == 1 and 0 < it["params"][1] <= 12.0
        if it["command"] == 115:
            assert 0.0 <= it["params"][0] < 360.0
    fence = doc["geoFence"]["polygons"][0]["polygon"]
    corners = sorted((round(a), round(b)) for a, b in (_local(HOME, *p) for p in fence))
    assert corners == [(-15, -15), (-15, 15), (15, -15), (15, 15)]


def _read_wpl(text: str) -> list[list[float]]:
    """A ``QGC WPL 110`` reader: the header, then 12 tab-separated fields per line."""
    lines = text.splitlines()
    assert lines[0] == "QGC WPL 110"
    rows = []
    for i, ln in enumerate(lines[1:]):
        f = ln.split("\t")
        assert len(f) == 12 and int(f[0]) == i
        rows.append([float(x) for x in f])
    return rows


def test_wpl_round_trips_the_mission(outputs: tuple[Path, dict[str, object]]) -> None:
    d, _ = outputs
    rows = _read_wpl((d / "f.waypoints").read_text())
    items = json.loads((d / "f.plan").read_text())["mission"]["items"]
    assert rows[0][1] == 1 and rows[0][2] == 0 and rows[0][8:11] == list(HOME)
    assert len(rows) == len(items) + 1
    for row, it in zip(rows[1:], items, strict=True):
        assert row[1] == 0 and int(row[2]) == it["frame"] and int(row[3]) == it["command"]
        want = [0.0 if p is None else p for p in it["params"]]
        assert row[4:11] == want
        assert row[11] == 1


def test_trajectory_csv_round_trips(outputs: tuple[Path, dict[str, object]]) -> None:
    d, ans = outputs
    text = (d / "f.csv").read_text()
    head = [ln for ln in text.splitlines() if ln.startswith("#")]
    assert any("NED" in h and "north" in h for h in head) and any("units" in h for h in head)
    cols = text.splitlines()[len(head)].split(",")
    assert cols == [
        "t",
        "p_d_x",
        "p_d_y",
        "p_d_z",
        "v_d_x",
        "v_d_y",
        "v_d_z",
        "a_d_x",
        "a_d_y",
        "a_d_z",
        "yaw_d",
    ]
    arr = np.loadtxt(d / "f.csv", delimiter=",", comments="#", skiprows=len(head) + 1)
    from quadlog.sim import load_scenario

    sc = load_scenario(str(d / "f.toml"))
    tab = sample_knots(np.asarray(sc.trajectory["knots"], dtype=float), 50.0)
    assert arr.shape == (tab.shape[0], 11)
    assert np.array_equal(arr[:, :10], tab[:, :10]) and np.array_equal(arr[:, 10], tab[:, 16])
    dur = ans["duration_s"]
    assert isinstance(dur, float) and dur - 0.02 < arr[-1, 0] <= dur
    assert np.all(np.abs(arr[:, 1:3]) <= 15.0) and np.all((-arr[:, 3] > 0) & (-arr[:, 3] <= 10))


def test_geodetic_conversion_uses_the_wgs84_radii() -> None:
    # at the equator one metre north is 1 / M rad with M = a (1 - e^2), east 1 / a rad
    g = ned_to_geodetic((0.0, 0.0, 0.0), np.array([[100.0, 200.0, -5.0]]))[0]
    assert g[0] == pytest.approx(math.degrees(100.0 / (WGS84_A * (1 - WGS84_E2))), rel=1e-12)
    assert g[1] == pytest.approx(math.degrees(200.0 / WGS84_A), rel=1e-12)
    assert g[2] == 5.0


def test_the_scenario_flies_and_identify_recovers_d_and_the_wind(
    outputs: tuple[Path, dict[str, object]],
) -> None:
    """The must-show chain on the 5-inch: plan -> sim of its scenario -> identify --wind."""
    from quadlog.sim import load_scenario, simulate
    from quadlog.workflows.identify import identify

    d, ans = outputs
    sc = load_scenario(str(d / "f.toml"))
    assert sc.duration == pytest.approx(ans["duration_s"])
    run = simulate(sc, "drag_utilization", seed=0)
    assert not run.diverged
    res = identify([run.log], wind=True).to_dict()
    assert res["d"][0] == pytest.approx(0.28, rel=0.03)
    assert res["d"][1] == pytest.approx(0.26, rel=0.03)
    assert abs(res["wind"][0] - 2.0) < 0.3 and abs(res["wind"][1] - 1.0) < 0.3


def _ecef(lat: float, lon: float, h: float) -> np.ndarray:
    la, lo = math.radians(lat), math.radians(lon)
    n = WGS84_A / math.sqrt(1 - WGS84_E2 * math.sin(la) ** 2)
    return np.array(
        [
            (n + h) * math.cos(la) * math.cos(lo),
            (n + h) * math.cos(la) * math.sin(lo),
            (n * (1 - WGS84_E2) + h) * math.sin(la),
        ]
    )


def _geodetic(x: np.ndarray) -> tuple[float, float]:
    """Latitude and longitude (deg) of an ECEF point, by Bowring's fixed-point iteration."""
    p = math.hypot(x[0], x[1])
    lat = math.atan2(x[2], p * (1 - WGS84_E2))
    for _ in range(10):
        n = WGS84_A / math.sqrt(1 - WGS84_E2 * math.sin(lat) ** 2)
        h = p / math.cos(lat) - n
        lat = math.atan2(x[2], p * (1 - WGS84_E2 * n / (n + h)))
    return math.degrees(lat), math.degrees(math.atan2(x[1], x[0]))


@pytest.mark.parametrize("r", [30.0, 200.0, 1000.0])
def test_tangent_plane_error_is_within_its_stated_bound(r: float) -> None:
    """Points on the tangent plane at home (exact, through ECEF) against the linear mapping: the
    horizontal difference stays within :func:`tangent_error` (a millimetre near 60 m)."""
    from quadlog.plan.mission import tangent_error

    home = (47.397742, 8.545594, 0.0)
    la, lo = math.radians(home[0]), math.radians(home[1])
    east = np.array([-math.sin(lo), math.cos(lo), 0.0])
    north = np.array([-math.sin(la) * math.cos(lo), -math.sin(la) * math.sin(lo), math.cos(la)])
    o = _ecef(*home)
    worst = 0.0
    for ang in np.linspace(0, 2 * np.pi, 16, endpoint=False):
        n_, e_ = r * math.cos(ang), r * math.sin(ang)
        exact = _geodetic(o + n_ * north + e_ * east)
        lin = ned_to_geodetic(home, np.array([[n_, e_, 0.0]]))[0]
        dn = math.radians(lin[0] - exact[0]) * 6.37e6
        de = math.radians(lin[1] - exact[1]) * 6.37e6 * math.cos(la)
        worst = max(worst, math.hypot(dn, de))
    assert worst <= tangent_error(home[0], r)
    assert worst > 0.05 * tangent_error(home[0], r)  # the bound is the error's order, not loose


def test_drag_file_and_radius_are_used(tmp_path: Path) -> None:
    drag = tmp_path / "drag.toml"
    drag.write_text("[drag]\nd = [0.35, 0.31, 0.0]\n")
    res = runner.invoke(
        app,
        [
            "plan",
            "--vehicle",
            "5inch",
            "--drag",
            str(drag),
            "--for",
            "drag",
            "--radius",
            "12",
            "--expected-wind",
            "1.5",
            "--noise",
            "0.1,0.01",
            "-o",
            str(tmp_path / "r.csv"),
            "--json",
        ],
    )
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    exp = {q["quantity"]: q["expected"] for q in d["predicted"]}
    assert exp["d1"] == 0.35 and exp["d2"] == 0.31
    assert d["noise"]["sd_m_s2"] == 0.1 and d["noise"]["correlation_time_s"] == 0.01
    assert d["expected_wind_m_s"] == [1.5, 0.0, 0.0] and d["inside_room"] is True
    n_head = sum(ln.startswith("#") for ln in (tmp_path / "r.csv").read_text().splitlines())
    arr = np.loadtxt(tmp_path / "r.csv", delimiter=",", skiprows=n_head + 1)
    assert np.hypot(arr[:, 1], arr[:, 2]).max() <= 12.0 - 1.0 + 1e-9  # the 1 m margin


def _yaw_rate_and_steps(tab: np.ndarray) -> tuple[float, float]:
    """The largest |yaw rate| of a sampled reference (rad/s, the table's own column and the
    differences of its yaw) and the largest step of yaw between samples (rad)."""
    dy = np.diff(tab[:, 16])
    fd = np.abs(dy) / np.diff(tab[:, 0])
    return max(float(np.max(np.abs(tab[:, 17]))), float(np.max(fd))), float(np.max(np.abs(dy)))


@pytest.mark.parametrize(
    ("purpose", "space", "wind"),
    [
        ("all", Space(30, 20, 10), (2.0, 1.0, 0.0)),
        ("wind", Space(30, 30, 10), (3.0, -1.0, 0.0)),
        ("drag", Space(24, 24, 10, radius=12.0), (1.5, 0.0, 0.0)),
        ("tune", Space(40, 30, 12), (0.0, 0.0, 0.0)),
    ],
)
def test_yaw_is_continuous_and_within_the_yaw_rate_limit(
    purpose: str, space: Space, wind: tuple[float, float, float]
) -> None:
    """Every leg and every transit turns at most at the planner's yaw-rate limit: a pass that
    turned a full turn is not unwound by the next transit (which was sized for the short way
    round), and where legs meet yaw does not jump by a whole turn."""
    lim = dataclasses.replace(LIM, wind=wind)
    p = design(FIVE, space, lim, purpose)
    rate, step = _yaw_rate_and_steps(p.table(200.0))
    assert rate <= lim.yaw_rate * (1 + 1e-9)
    assert step <= lim.yaw_rate / 200.0 * (1 + 1e-9)
    # the knots themselves: consecutive yaws no farther apart than the limit allows in between
    kn = p.knots
    assert np.all(np.abs(kn[:, 11]) <= lim.yaw_rate * (1 + 1e-9))
    assert np.all(np.abs(np.diff(kn[:, 10])) <= lim.yaw_rate * np.diff(kn[:, 0]) + 1e-9)
    # the legs flown line up: each starts where the one before ended, yaw included
    for (a, _), (b, _) in itertools.pairwise(p.legs):
        assert float(b.knots[0, 10]) == pytest.approx(a.end_yaw, abs=1e-9)


def test_the_repro_trajectory_csv_keeps_the_yaw_rate_limit(tmp_path: Path) -> None:
    """The reviewer's command: its CSV spun back 2 pi at 4.19 rad/s (t = 44.8-46.8 s)."""
    out = tmp_path / "f.csv"
    args = ["plan", "--vehicle", "5inch", "--for", "all", "--box", "30,20,10"]
    args += ["--expected-wind", "2,1,0", "-o", str(out)]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    n_head = sum(ln.startswith("#") for ln in out.read_text().splitlines())
    arr = np.loadtxt(out, delimiter=",", skiprows=n_head + 1)
    dy = np.diff(arr[:, 10])
    assert float(np.max(np.abs(dy) / np.diff(arr[:, 0]))) <= math.radians(90.0) * (1 + 1e-9)
    assert float(np.ptp(arr[:, 10])) > 2 * math.pi  # a full turn kept, not unwound


def _plan_json(tmp_path: Path, drag: Path, *extra: str) -> dict[str, object]:
    res = runner.invoke(
        app, ["plan", "--vehicle", "5inch", "--drag", str(drag), "--for", "wind", *extra, "--json"]
    )
    assert res.exit_code == 0, res.output
    out: dict[str, object] = json.loads(res.stdout)
    return out


def _noise(d: dict[str, object]) -> tuple[float, str]:
    n = d["noise"]
    assert isinstance(n, dict)
    return float(n["sd_m_s2"]), str(n["source"])


def test_calibrated_vehicle_file_gives_the_residual_rms(tmp_path: Path) -> None:
    """identify's fit on flights with a known 0.05 m/s^2 noise: its in-sample residual RMS
    per axis is written to vehicle.toml, read back and planned with (their RMS over the
    axes, near the truth); the held-out RMS, when the file has one, is preferred; a file
    without either (written before quadlog kept them) says exactly that and plans with the
    default."""
    from quadlog.identify.calibrate import model_to_toml
    from quadlog.identify.dragfile import read_drag_model
    from quadlog.identify.models import fit_model
    from tests.identify.test_models import _flight

    data = [_flight(1, (0.0, 0.0, 0.0), c=(0, 0, 0)), _flight(2, (6.0, 0.0, 0.0), c=(0, 0, 0))]
    m = fit_model(data, "linear", [[0, 0, 0], [6, 0, 0]], axes=(0, 1))
    assert m.rmse == pytest.approx((0.05, 0.05), rel=0.05)  # the noise the flights were made with
    veh = tmp_path / "vehicle.toml"
    veh.write_text(model_to_toml(m, None, 0.65, "5inch"))
    back, *_ = read_drag_model(veh)
    assert back.rmse == m.rmse and back.heldout_rms is None
    sd, src = _noise(_plan_json(tmp_path, veh))
    assert sd == float(np.sqrt(np.mean(np.square(m.rmse))))
    assert "in-sample residual RMS of" in src and "no held-out RMS" in src
    # the default noise (0.3) over-states this vehicle's: the planned flight is longer there
    assert sd < 0.3
    held = tmp_path / "held.toml"
    held.write_text(model_to_toml(dataclasses.replace(m, heldout_rms=0.0731), None, 0.65, None))
    sd, src = _noise(_plan_json(tmp_path, held))
    assert sd == 0.0731 and "held-out residual RMS of" in src
    # an older vehicle.toml: no rmse, no heldout_rms
    old = tmp_path / "old.toml"
    text = veh.read_text()
    lines = [ln for ln in text.splitlines() if not ln.startswith("rmse")]
    old.write_text("\n".join(lines) + "\n")
    assert len(lines) == len(text.splitlines()) - 1
    assert read_drag_model(old)[0].rmse == ()
    sd, src = _noise(_plan_json(tmp_path, old))
    assert sd == 0.3 and f"{old} has no residual RMS" in src and "no calibrated vehicle" not in src
    # --noise still overrides the file
    sd, src = _noise(_plan_json(tmp_path, veh, "--noise", "0.2"))
    assert sd == 0.2 and src.startswith("--noise")
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("rmse = [", "rmse = [-1.0, "))
    res = runner.invoke(app, ["plan", "--vehicle", "5inch", "--drag", str(bad)])
    assert res.exit_code == 2 and "[model] rmse must be 2 numbers >= 0" in res.output


@pytest.mark.parametrize(
    ("form", "planned"), [("linear", "linear"), ("rotor", "linear"), ("aero", "quadratic")]
)
def test_a_rotor_or_aero_model_says_how_it_is_planned(
    form: str, planned: str, tmp_path: Path
) -> None:
    """The rotor and aero forms are planned at the calibration's rotor-speed scale (1) as the
    linear and quadratic forms, and the answer says so (``model`` and a note); aero's c is
    planned."""
    from quadlog.identify.calibrate import model_to_toml
    from quadlog.identify.models import fit_model
    from tests.identify.test_models import _flight

    rotor = form != "linear"
    data = [_flight(1, (0.0, 0.0, 0.0), rotor=rotor), _flight(2, (8.0, 0.0, 0.0), rotor=rotor)]
    m = fit_model(data, form, [[0, 0, 0], [8, 0, 0]], axes=(0, 1, 2))
    veh = tmp_path / "vehicle.toml"
    veh.write_text(model_to_toml(m, "thrust_normalized", 0.65, None))
    d = _plan_json(tmp_path, veh)
    model = d["model"]
    assert isinstance(model, dict)
    assert (max(m.c[0], m.c[1]) > 0) == (form == "aero")
    assert model["planned"] == planned and model["calibrated"] == form
    notes = d["notes"]
    assert isinstance(notes, list)
    if form == "linear":
        assert model["note"] is None
        return
    note = str(model["note"])
    holds = f"holds {'an' if form == 'aero' else 'a'} {form} model"
    assert holds in note and f"planned as {planned}" in note
    assert note in notes
    res = runner.invoke(app, ["plan", "--vehicle", "5inch", "--drag", str(veh), "--for", "drag"])
    assert res.exit_code == 0 and holds in " ".join(res.output.split())
    # aero's c |u| u is planned (fitted beside D, identify --model quadratic), rotor's is not
    drag = _plan_json(tmp_path, veh, "--for", "drag")
    notes = drag["notes"]
    assert isinstance(notes, list)
    bluff = [n for n in notes if "quadratic (bluff-body) drag term" in n]
    assert len(bluff) == (form == "aero")
