"""'Not determined' says what to fly (quadlog.identify.excitation): the figures a reason quotes
are the flight's own, the figures it asks for follow the estimator's noise, and a flight that
determines everything gets no hint."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from quadlog.conventions import G
from quadlog.core.rotations import euler_to_quat, quat_to_rot
from quadlog.identify import IdentifyError, IdentifyOptions, identify
from quadlog.identify.autopilot import px4_predicted_specific_force, tune
from quadlog.model.flightlog import FlightLog, LogMeta

MASS = 1.2
D = (0.3, 0.28)


def _log(
    *,
    seed: int = 0,
    n: int = 3000,
    speed: float = 5.0,
    yaw_span: float = 6.0,
    wind: tuple[float, float] = (2.0, -1.0),
    noise: float = 0.2,
    model: str = "linear",
    ramp: bool = False,
) -> FlightLog:
    """A flight at 50 Hz whose x/y specific force follows identify's linear model (or PX4's
    EKF2 model) exactly plus an offset and AR(1) noise; thrust m g throughout (every sample
    airborne). ``yaw_span`` (rad) is the peak-to-peak heading (``ramp``: turned through it at
    a constant rate, the headings evenly spread)."""
    rng = np.random.default_rng(seed)
    dt = 0.02
    t = np.arange(n) * dt
    v = np.zeros((n, 3))
    for a in range(2):
        for f, amp in ((0.05, 1.0), (0.13, 0.5), (0.31, 0.2)):
            v[:, a] += speed * amp * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    yaw = 0.5 * yaw_span * np.sin(2 * np.pi * t / t[-1] * 1.5) + 0.4
    if ramp:
        yaw = yaw_span * (t / t[-1] - 0.5) + 0.4
    q: Any = euler_to_quat(0.05 * np.sin(0.5 * t + 1), 0.05 * np.sin(0.4 * t), yaw)
    r = quat_to_rot(q)
    u = np.einsum("nji,nj->ni", r, v - np.array([wind[0], wind[1], 0.0]))
    if model == "px4":
        pred = np.nan_to_num(px4_predicted_specific_force(u, 0.18, 40.0, 60.0))
    else:
        pred = -np.asarray(D) * u[:, :2]
    e = np.zeros((n, 2))
    ar = 0.8
    white = rng.normal(0.0, noise * math.sqrt(1 - ar**2), (n, 2))
    e[0] = rng.normal(0.0, noise, 2)
    for i in range(1, n):
        e[i] = ar * e[i - 1] + white[i]
    acc = np.zeros((n, 3))
    acc[:, :2] = pred + e + np.array([0.1, -0.05])
    acc[:, 2] = -G
    p = np.cumsum(v, axis=0) * dt
    p[:, 2] = -10.0
    cols = {"t": t, "thrust": np.full(n, MASS * G)}
    for i, c in enumerate("xyz"):
        cols[f"p_{c}"] = p[:, i]
        cols[f"v_{c}"] = v[:, i]
        cols[f"acc_{c}"] = acc[:, i]
    for i, c in enumerate("wxyz"):
        cols[f"q_{c}"] = q[:, i]
    return FlightLog(cols, LogMeta(vehicle="synthetic", mass=MASS))


def _yaw(lg: FlightLog) -> NDArray[np.float64]:
    r = quat_to_rot(lg.q)
    return np.unwrap(np.arctan2(r[:, 1, 0], r[:, 0, 0]))


def _span_deg(lg: FlightLog) -> float:
    y = _yaw(lg)
    return float(np.degrees(y.max() - y.min()))


def _body_speed(lg: FlightLog, wind: NDArray[np.float64] | None = None) -> tuple[float, float]:
    r = quat_to_rot(lg.q)
    w = np.zeros(3) if wind is None else wind
    u = np.einsum("nji,nj->ni", r, lg.v - w)
    h = np.hypot(u[:, 0], u[:, 1])
    return float(np.percentile(h, 5)), float(np.percentile(h, 95))


OPT = IdentifyOptions(axes="xy", wind=True, holdout=0.0)


def _needs(d: dict[str, Any]) -> dict[str, dict[str, Any]]:
    w = d["what_to_fly"]
    return {n["quantity"]: n for n in w["needs"]} if w else {}


def test_wind_reason_quotes_the_flights_heading_span_and_asks_for_more() -> None:
    lg = _log(yaw_span=0.06, noise=0.3)
    d = identify([lg], OPT).to_dict()
    span = _span_deg(lg)
    lo, hi = _body_speed(lg)  # the wind is not determined: the figures are the ground speed's
    for c in "xy":
        why = d["not_determined"][f"wind_{c}"]
        assert f"heading span {span:.0f} deg, ground speed {lo:.1f}-{hi:.1f} m/s" in why, why
        m = re.search(r"at least (\d+) deg needed for the wind", why)
        assert m is not None, why
        need = _needs(d)[f"wind_{c}"]
        assert need["missing"] == "heading" and float(m.group(1)) == need["needed"] > span
        assert need["half_width_now"] > 5.0 >= need["half_width_predicted"]
        assert abs(need["heading_span_deg"] - span) < 1e-6
    cmd = d["what_to_fly"]["command"]
    assert cmd.startswith("quadlog plan --vehicle synthetic --for wind ")
    assert "-o plan.csv" in cmd and "--autopilot" not in cmd  # no autopilot wrote this log


def test_the_span_asked_for_grows_with_the_noise() -> None:
    quiet = _needs(identify([_log(yaw_span=0.06, noise=0.3)], OPT).to_dict())
    loud = _needs(identify([_log(yaw_span=0.06, noise=0.9)], OPT).to_dict())
    for c in "xy":
        q, lo = quiet[f"wind_{c}"], loud[f"wind_{c}"]
        assert q["missing"] == lo["missing"] == "heading"
        # the same gate (+-5 m/s), three times the noise: a wider span
        assert q["half_width_needed"] == lo["half_width_needed"] == 5.0
        assert lo["half_width_now"] > 2.0 * q["half_width_now"]
        assert lo["needed"] > q["needed"]


def test_d_reason_quotes_the_flights_airspeed_range() -> None:
    lg = _log(speed=0.6, noise=1.0, yaw_span=6.0, wind=(0.0, 0.0))
    r = identify([lg], IdentifyOptions(axes="xy", holdout=0.0))
    d = r.to_dict()
    lo, hi = _body_speed(lg)
    hinted = [w for w in d["warnings"] if "is not distinguishable from zero" in w]
    assert hinted, d["warnings"]
    for w in hinted:
        assert f"airspeed {lo:.1f}-{hi:.1f} m/s" in w, w
        assert f"heading span {_span_deg(lg):.0f} deg" in w
        m = re.search(r"d(\d) needs airspeeds up to ([\d.]+) m/s", w)
        assert m is not None, w
        need = _needs(d)[f"d{m.group(1)}"]
        assert float(m.group(2)) == need["needed"] > hi
        assert need["airspeed_p5_p95_m_s"] == pytest.approx([lo, hi])
    assert (
        f"--max-speed {max(n['needed'] for n in _needs(d).values()):g}"
        in (d["what_to_fly"]["command"])
    )


def test_a_flight_that_determines_everything_gets_no_hint() -> None:
    d = identify([_log(yaw_span=6.0, noise=0.2)], OPT).to_dict()
    assert d["wind"][:2] == pytest.approx([2.0, -1.0], abs=0.2)
    assert d["what_to_fly"] is None
    assert set(d["not_determined"]) == {"wind_z"}  # no z axis fitted: not excitation
    hint = re.compile(r"deg needed for|needs airspeeds up to|this airborne time|every direction")
    assert not any(hint.search(w) for w in d["warnings"]), d["warnings"]
    t = tune([_log(yaw_span=6.0, noise=0.2, model="px4")], "px4", {})
    td = t.to_dict()
    assert all(p["action"] == "set" for p in td["parameters"]), td["parameters"]
    assert td["what_to_fly"] is None and all(p["what_to_fly"] is None for p in td["parameters"])


def test_tune_keep_current_names_what_to_fly() -> None:
    lg = _log(speed=1.0, yaw_span=0.1, noise=0.6, model="px4")
    res = tune([lg], "px4", {"EKF2_MCOEF": 0.15, "EKF2_BCOEF_X": 100.0, "EKF2_BCOEF_Y": 100.0})
    d = res.to_dict()
    kept = [p for p in d["parameters"] if p["action"] != "set" and p["what_to_fly"]]
    assert kept, d["parameters"]
    noise = kept.pop()  # kept for want of a drag term: the same command, no need of its own
    assert noise["name"] == "EKF2_DRAG_NOISE" and noise["reason"] == "no drag term recommended"
    assert noise["what_to_fly"] == d["what_to_fly"]["command"]
    assert kept
    w = d["model"]["wind"][0]
    for p in kept:
        assert f"heading span {_span_deg(lg):.0f} deg" in p["reason"], p["reason"]
        assert p["what_to_fly"].startswith("quadlog plan --vehicle synthetic --for tune ")
        assert "--autopilot px4 --home LAT,LON,ALT -o plan.plan" in p["what_to_fly"]
    assert "LAT,LON,ALT" in d["what_to_fly"]["replace"]
    need = d["what_to_fly"]["needs"][0]
    if need["airspeed_is"] == "airspeed":  # a determined wind: the figures are airspeeds
        lo, hi = _body_speed(lg, np.array([w[0], w[1], 0.0]))
        assert need["airspeed_p5_p95_m_s"] == pytest.approx([lo, hi])


def test_too_short_a_log_says_how_long_to_fly() -> None:
    with pytest.raises(
        IdentifyError, match=r"about 4 s airborne .* quadlog plan --vehicle synthetic"
    ):
        identify([_log(n=150)], IdentifyOptions(axes="xy"))


def test_the_fitted_flight_gives_back_its_own_intervals() -> None:
    """The calibration of the information on the estimator's covariance: the flight itself as
    the hypothetical flight predicts exactly the half-widths the fit reports."""
    from quadlog.identify.excitation import Flight, Information, identify_predict

    lg = _log(yaw_span=1.0, noise=0.4)
    r = identify([lg], OPT)
    f = r.fit
    names = [n for n in f.names if n[:2] in ("d1", "d2") or n[:6] in ("bias_x", "bias_y")]
    names += [n for n in f.names if n[:6] in ("wind_x", "wind_y")]
    idx = [f.names.index(n) for n in names]
    theta = {n: f.value(n) for n in names}
    w = np.array([theta["wind_x[0]"], theta["wind_y[0]"], 0.0])
    flight = Flight(quat_to_rot(lg.q), lg.v, w)
    sigma = np.sqrt(np.mean(f.residuals**2, axis=0))
    info = Information(
        identify_predict(False), names, theta, f.cov[np.ix_(idx, idx)], [flight], sigma
    )
    got = info.half_widths(flight)
    for n in names:
        lo, hi = f.ci95(n)
        assert got[n.split("[")[0]] == pytest.approx(0.5 * (hi - lo), rel=1e-6), n


def test_flying_the_span_it_asks_for_determines_the_wind() -> None:
    """Fly the heading span the hint asks for (evenly, a new noise realisation): the wind is
    then determined and no hint remains, at about the half-width the hint predicted."""
    d = identify([_log(yaw_span=0.06, noise=0.9)], OPT).to_dict()
    needs = _needs(d)
    span = max(n["needed"] for n in needs.values() if n["missing"] == "heading")
    again = identify([_log(yaw_span=math.radians(span), noise=0.9, seed=7, ramp=True)], OPT)
    a = again.to_dict()
    assert a["wind"][0] is not None and a["wind"][1] is not None
    assert a["what_to_fly"] is None
    for j, c in enumerate("xy"):
        lo, hi = a["wind_ci95"][j]
        half = 0.5 * (hi - lo)
        assert half <= 5.0
        if needs[f"wind_{c}"]["needed"] == span:  # flown at exactly its span
            assert half == pytest.approx(needs[f"wind_{c}"]["half_width_predicted"], rel=0.5)


def test_a_wind_beyond_the_calibrated_range_asks_for_a_calibration_that_covers_it() -> None:
    """identify --drag --wind: a flight faster than the calibration flights (the linear D of a
    calm flight, a 8 m/s wind) names the airspeed the calibration must reach (the flight's
    95th percentile at the far end of the wind's interval, less the tolerated extrapolation)
    and a calibration flight's plan command."""
    from quadlog.identify.calibrate import calibrate, wind_with_model
    from tests.identify.test_model_study import OPTS as STUDY
    from tests.identify.test_model_study import _fly

    cal = calibrate([_fly(0.0, 20)], dataclasses.replace(STUDY, model="linear"), [[0, 0, 0]])
    d = wind_with_model([_fly(8.0, 22)], STUDY, cal.model, "cal.toml", cal.thrust_input)
    w = d.to_dict()["windows"][0]
    assert d.to_dict()["wind"] is None
    need = w["airspeed_p95_far"] / (1.0 + STUDY.plausibility.extrapolation)
    lo, hi = cal.model.airspeed_range
    assert (
        f"the calibration needs airspeeds up to {need:.1f} m/s (it has {lo:.1f}-{hi:.1f})"
        in (w["not_determined"])
    )
    assert w["what_to_fly"].startswith("quadlog plan --vehicle ")
    assert f"--for drag --drag cal.toml --max-speed {math.ceil(need * 2) / 2:g}" in w["what_to_fly"]
    assert d.to_dict()["what_to_fly"]["command"] == w["what_to_fly"]
    calm = wind_with_model([_fly(0.0, 77)], STUDY, cal.model, "cal.toml", cal.thrust_input)
    assert calm.to_dict()["what_to_fly"] is None  # inside the range: determined, no hint


def test_flying_the_airspeed_tune_asks_for_sets_every_parameter() -> None:
    """A slow flight over every heading: the bluff-body terms are disabled for want of
    airspeed, and the hint names the airspeed; a flight that reaches it (95th percentile) sets
    every parameter, with no hint."""
    cur = {"EKF2_MCOEF": 0.15, "EKF2_BCOEF_X": 100.0, "EKF2_BCOEF_Y": 100.0}
    slow = tune([_log(speed=2.0, yaw_span=6.0, noise=0.6, model="px4")], "px4", cur).to_dict()
    rows = {p["name"]: p for p in slow["parameters"]}
    assert rows["EKF2_MCOEF"]["action"] == "set" and rows["EKF2_MCOEF"]["what_to_fly"] is None
    needs = _needs(slow)
    assert set(needs) == {"k_x", "k_y"}
    for name, t in (("EKF2_BCOEF_X", "k_x"), ("EKF2_BCOEF_Y", "k_y")):
        assert rows[name]["action"] == "disable (0)"
        assert needs[t]["missing"] == "airspeed"
        assert f"needs airspeeds up to {needs[t]['needed']:.1f} m/s" in rows[name]["reason"]
    asked = max(n["needed"] for n in needs.values())
    assert f"--max-speed {asked:g}" in slow["what_to_fly"]["command"]
    lg = _log(speed=8.0, yaw_span=2 * math.pi, ramp=True, noise=0.6, model="px4", seed=3)
    fast = tune([lg], "px4", cur).to_dict()
    w = fast["model"]["wind"][0]
    assert _body_speed(lg, np.array([w[0], w[1], 0.0]))[1] >= asked
    assert all(p["action"] == "set" for p in fast["parameters"]), fast["parameters"]
    assert fast["what_to_fly"] is None


def test_the_hint_is_a_command_plan_runs(tmp_path: Path) -> None:
    """The hinted command, its placeholders filled in and a room given, is one ``quadlog plan``
    accepts: every option it names exists and is spelled as plan spells it."""
    import shlex

    from typer.testing import CliRunner

    from quadlog.cli import app

    lg = _log(speed=1.0, yaw_span=0.1, noise=0.6, model="px4")
    res = tune([lg], "px4", {"EKF2_MCOEF": 0.15, "EKF2_BCOEF_X": 100.0, "EKF2_BCOEF_Y": 100.0})
    cmd = res.to_dict()["what_to_fly"]["command"]
    argv = shlex.split(cmd)[2:]  # past "quadlog plan"
    argv = ["5inch" if a == "synthetic" else a for a in argv]
    argv = ["47.397742,8.545594,488" if a == "LAT,LON,ALT" else a for a in argv]
    argv = [str(tmp_path / a) if a.startswith("plan.") else a for a in argv]
    argv += ["--radius", "3000", "--max-tilt", "45", "--json"]
    out = CliRunner().invoke(app, ["plan", *argv])
    assert out.exit_code == 0, (cmd, out.output)
    assert (tmp_path / "plan.plan").is_file()
