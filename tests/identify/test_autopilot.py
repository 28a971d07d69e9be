"""The autopilots' drag models: exact identities, recovery of known coefficients, interval
coverage, the parameter files, ``quadlog tune`` and the real logs."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.conventions import G
from quadlog.core.rotations import euler_to_quat, quat_to_rot
from quadlog.errors import InvalidValueError
from quadlog.identify.autopilot import (
    RHO_SL,
    ardupilot_predicted_specific_force,
    fit_autopilot_model,
    px4_predicted_specific_force,
    recommend,
)
from quadlog.identify.fit import DragData
from quadlog.io import write_parquet
from quadlog.io.params import (
    format_ardupilot_params,
    format_qgc_params,
    read_ardupilot_params,
    read_params_file,
    read_qgc_params,
)
from quadlog.model.flightlog import FlightLog, LogMeta
from tests.paths import SHARED_DATA

DATA = SHARED_DATA
TRUTH = {"mcoef": 0.18, "bx": 40.0, "by": 60.0}
WIND = (1.0, -0.8)
PREDICT = {"px4": px4_predicted_specific_force, "ardupilot": ardupilot_predicted_specific_force}


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))


def _flight(
    autopilot: str,
    seed: int,
    *,
    n: int = 4000,
    noise: float = 0.1,
    ar: float = 0.8,
    coefs: tuple[float, float, float] = (TRUTH["mcoef"], TRUTH["bx"], TRUTH["by"]),
    wind: tuple[float, float] = WIND,
) -> dict[str, NDArray[np.float64]]:
    """A flight whose x/y specific force follows ``autopilot``'s model exactly (its own
    thresholds and blend), plus a bias and AR(1) noise of standard deviation ``noise``."""
    rng = np.random.default_rng(seed)
    dt = 0.02
    t = np.arange(n) * dt
    v = np.zeros((n, 3))
    for a in range(2):
        for f, amp in ((0.05, 5.0), (0.13, 2.5), (0.31, 1.0)):
            v[:, a] += amp * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    v[:, 2] = 0.5 * np.sin(2 * np.pi * 0.07 * t)
    yaw = 3 * np.pi * t / t[-1] + 0.3 * np.sin(0.2 * t)
    q: Any = euler_to_quat(0.1 * np.sin(0.5 * t + 1), 0.1 * np.sin(0.4 * t), yaw)
    r = quat_to_rot(q)
    u = np.einsum("nji,nj->ni", r, v - np.array([wind[0], wind[1], 0.0]))
    pred = PREDICT[autopilot](u, *coefs)
    e = np.zeros((n, 2))
    white = rng.normal(0.0, noise * math.sqrt(1 - ar**2), (n, 2))
    e[0] = rng.normal(0.0, noise, 2)
    for i in range(1, n):
        e[i] = ar * e[i - 1] + white[i]
    acc = np.zeros((n, 3))
    acc[:, :2] = np.nan_to_num(pred) + e + np.array([0.05, -0.03])
    acc[:, 2] = -G
    return {"t": t, "v": v, "q": q, "r": r, "acc": acc}


def _data(f: dict[str, NDArray[np.float64]]) -> DragData:
    return DragData(f["t"], f["acc"], f["v"], f["r"])


def _log(f: dict[str, NDArray[np.float64]], acc: bool = True) -> FlightLog:
    dt = f["t"][1] - f["t"][0]
    p = np.cumsum(f["v"], axis=0) * dt
    p[:, 2] = -10.0
    p[:20, 2] = 0.0  # on the ground before take-off
    cols = {"t": f["t"]}
    for i, c in enumerate("xyz"):
        cols[f"p_{c}"] = p[:, i]
        cols[f"v_{c}"] = f["v"][:, i]
        if acc:
            cols[f"acc_{c}"] = f["acc"][:, i]
    for i, c in enumerate("wxyz"):
        cols[f"q_{c}"] = f["q"][:, i]
    return FlightLog(cols, LogMeta(vehicle="synthetic"))


# --- exact identities of the two measurement models ------------------------------------------


def test_px4_model_terms_thresholds_blend_and_density() -> None:
    u = np.array([[3.0, 0.0, 0.0], [0.0, -4.0, 1.0], [2.0, 2.0, -1.0]])
    speed = np.linalg.norm(u, axis=1)
    # one bluff term alone: no blend, the other axis momentum only
    got = px4_predicted_specific_force(u, 0.2, 50.0, 0.0)
    np.testing.assert_allclose(got[:, 0], -0.5 / 50 * RHO_SL * u[:, 0] * speed - 0.2 * u[:, 0])
    np.testing.assert_allclose(got[:, 1], -0.2 * u[:, 1])
    # both: elliptic blend of 1/BCOEF, along x it is 1/BCOEF_X, along y 1/BCOEF_Y
    got = px4_predicted_specific_force(u, 0.0, 50.0, 80.0)
    k = np.hypot(u[:, 0] / 50, u[:, 1] / 80) / np.hypot(u[:, 0], u[:, 1])
    assert k[0] == pytest.approx(1 / 50) and k[1] == pytest.approx(1 / 80)
    np.testing.assert_allclose(got[:, 0], -0.5 * k * RHO_SL * u[:, 0] * speed)
    np.testing.assert_allclose(got[:, 1], -0.5 * k * RHO_SL * u[:, 1] * speed)
    # MCOEF at or below 0.001 and BCOEF at or below 1 are off: that axis is not fused
    off = px4_predicted_specific_force(u, 0.001, 1.0, 1.0)
    assert np.all(np.isnan(off))
    # momentum drag scales with sqrt(rho / rho_SL), bluff-body drag with rho
    rho = 0.9
    np.testing.assert_allclose(
        px4_predicted_specific_force(u, 0.2, 0.0, 0.0, rho),
        -0.2 * math.sqrt(rho / RHO_SL) * u[:, :2],
    )
    np.testing.assert_allclose(
        px4_predicted_specific_force(u, 0.0, 50.0, 0.0, rho)[:, 0],
        -0.5 / 50 * rho * u[:, 0] * speed,
    )


def test_ardupilot_model_is_per_axis_without_blend() -> None:
    u = np.array([[3.0, -1.0, 0.5], [-2.0, 4.0, 0.0]])
    got = ardupilot_predicted_specific_force(u, 0.2, 50.0, 80.0)
    for a, b in ((0, 50.0), (1, 80.0)):
        np.testing.assert_allclose(
            got[:, a], -0.5 / b * RHO_SL * u[:, a] * np.abs(u[:, a]) - 0.2 * u[:, a]
        )
    dr = math.sqrt(1.1)  # EAS2TAS 1.1: momentum term times sqrt(EAS2TAS), rho = 1.225 sqrt(..)
    got = ardupilot_predicted_specific_force(u, 0.2, 50.0, 0.0, eas2tas=1.1)
    np.testing.assert_allclose(
        got[:, 0], -0.5 / 50 * RHO_SL * dr * u[:, 0] * np.abs(u[:, 0]) - 0.2 * dr * u[:, 0]
    )
    np.testing.assert_allclose(got[:, 1], -0.2 * dr * u[:, 1])
    assert np.all(np.isnan(ardupilot_predicted_specific_force(u, 0.0, 0.5, 0.0)))


# --- recovery and coverage on flights that follow each model exactly -------------------------


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_known_coefficients_recovered_within_3_percent(autopilot: str) -> None:
    fit = fit_autopilot_model([_data(_flight(autopilot, 0, noise=0.03))], autopilot)
    assert fit.use == (True, True, True) and not fit.dropped
    assert fit.value("mcoef") == pytest.approx(TRUTH["mcoef"], rel=0.03)
    assert 1 / fit.value("k_x") == pytest.approx(TRUTH["bx"], rel=0.03)
    assert 1 / fit.value("k_y") == pytest.approx(TRUTH["by"], rel=0.03)
    w = fit.wind(0)
    assert w is not None and np.allclose(w, WIND, atol=0.05)
    rows = {r.name: r for r in recommend(fit, {})}
    names = {"px4": "EKF2_BCOEF_X", "ardupilot": "EK3_DRAG_BCOEF_X"}
    bx = rows[names[autopilot]]
    assert bx.action == "set" and bx.ci95 is not None and bx.ci95[0] <= 40.0 <= bx.ci95[1]


def test_two_logs_share_one_mcoef_with_their_own_wind() -> None:
    a = _flight("px4", 1, n=2500, noise=0.05)
    b = _flight("px4", 2, n=2500, noise=0.05, wind=(-1.5, 0.5))
    fit = fit_autopilot_model([_data(a), _data(b)], "px4")
    assert fit.value("mcoef") == pytest.approx(TRUTH["mcoef"], rel=0.03)
    w0, w1 = fit.wind(0), fit.wind(1)
    assert w0 is not None and w1 is not None
    np.testing.assert_allclose(w0, WIND, atol=0.05)
    np.testing.assert_allclose(w1, (-1.5, 0.5), atol=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_intervals_cover_the_truth_at_about_the_nominal_rate(autopilot: str) -> None:
    hits = 0
    n = 0
    for seed in range(20):
        f = _flight(autopilot, 100 + seed, n=6000, noise=0.3)
        fit = fit_autopilot_model([_data(f)], autopilot, select_terms=False)
        for name, true in (("mcoef", 0.18), ("k_x", 1 / 40), ("k_y", 1 / 60)):
            lo, hi = fit.ci95(name)
            hits += lo <= true <= hi
            n += 1
    # nominal 95 %: 57 of 60 expected; 52 or fewer has probability below 1 %
    assert hits >= 53, (hits, n)


def test_no_bluff_body_drag_gives_disable_not_a_huge_bcoef() -> None:
    """The issue's case: on a flight without quadratic drag BCOEF must not be 1723."""
    f = _flight("px4", 3, noise=0.1, coefs=(0.25, 0.0, 0.0))
    fit = fit_autopilot_model([_data(f)], "px4")
    assert fit.use == (True, False, False)
    rows = {r.name: r for r in recommend(fit, {"EKF2_BCOEF_X": 100.0})}
    assert rows["EKF2_MCOEF"].action == "set"
    assert rows["EKF2_MCOEF"].recommended == pytest.approx(0.25, rel=0.03)
    for name in ("EKF2_BCOEF_X", "EKF2_BCOEF_Y"):
        assert rows[name].action == "disable (0)" and rows[name].recommended == 0.0
    assert rows["EKF2_BCOEF_X"].current == 100.0
    # the noise: a variance in (m/s^2)^2; this one is below EKF2's floor of 0.5
    assert rows["EKF2_DRAG_NOISE"].recommended == 0.5
    raw = rows["EKF2_DRAG_NOISE"].raw
    assert raw is not None and raw == pytest.approx(0.1**2, rel=0.2)


def test_noise_units_variance_for_px4_standard_deviation_for_ardupilot() -> None:
    for autopilot, name, expect in (
        ("px4", "EKF2_DRAG_NOISE", 1.0**2),
        ("ardupilot", "EK3_DRAG_M_NSE", 1.0),
    ):
        fit = fit_autopilot_model(
            [_data(_flight(autopilot, 4, noise=1.0, ar=0.0, coefs=(0.4, 15.0, 15.0)))], autopilot
        )
        row = {r.name: r for r in recommend(fit, {})}[name]
        assert row.action == "set" and row.recommended == pytest.approx(expect, rel=0.1)


def test_drag_that_is_not_there_recommends_nothing() -> None:
    f = _flight("px4", 5, noise=0.3, coefs=(0.0, 0.0, 0.0))
    fit = fit_autopilot_model([_data(f)], "px4")
    rows = recommend(fit, {"EKF2_MCOEF": 0.15})
    assert all(r.action == "keep current" and r.recommended is None for r in rows), rows


# --- parameter files ---------------------------------------------------------------------------


def test_parameter_files_round_trip(tmp_path: Path) -> None:
    vals = {"EKF2_MCOEF": 0.34368, "EKF2_BCOEF_X": 0.0, "EKF2_DRAG_NOISE": 0.5}
    p = tmp_path / "v.params"
    p.write_text(format_qgc_params(vals))
    for line in p.read_text().splitlines():
        if not line.startswith("#"):
            vid, cid, name, value, typ = line.split("\t")
            assert (vid, cid, typ) == ("1", "1", "9") and float(value) == vals[name]
    assert read_qgc_params(p) == vals == read_params_file(p)
    a = tmp_path / "v.param"
    ap = {"EK3_DRAG_MCOEF": 0.2, "EK3_DRAG_M_NSE": 0.75}
    a.write_text(format_ardupilot_params(ap))
    assert a.read_text() == "EK3_DRAG_MCOEF,0.2\nEK3_DRAG_M_NSE,0.75\n"
    assert read_ardupilot_params(a) == ap == read_params_file(a)
    m = tmp_path / "v.parm"
    m.write_text("# MAVProxy\nEK3_DRAG_MCOEF   0.2\nEK3_DRAG_M_NSE 0.75  \n")
    assert read_params_file(m) == ap


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("EK3_DRAG_MCOEF,abc\n", "v.param:1: value of EK3_DRAG_MCOEF is not a number"),
        ("# only a comment\n", "no parameters"),
        ("EK3_DRAG_MCOEF,0.1,7\n", "expected NAME,VALUE"),
        ("1\t1\tEKF2_MCOEF\t0.1\n", "expected 5 tab-separated fields"),
        ("9bad,1\n", "not a parameter name"),
    ],
)
def test_a_params_file_that_does_not_parse_names_file_and_line(
    tmp_path: Path, text: str, match: str
) -> None:
    p = tmp_path / "v.param"
    p.write_text(text)
    with pytest.raises(InvalidValueError, match=match):
        read_params_file(p)


# --- the command ---------------------------------------------------------------------------------


def test_cli_tune_px4_and_ardupilot_files_parse_back(tmp_path: Path) -> None:
    lg = tmp_path / "f.parquet"
    write_parquet(_log(_flight("px4", 6, noise=0.05)), lg)
    out = tmp_path / "rec.params"
    res = CliRunner().invoke(app, ["tune", str(lg), "--autopilot", "px4", "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    rows = {r["name"]: r for r in d["parameters"]}
    assert rows["EKF2_MCOEF"]["recommended"] == pytest.approx(0.18, rel=0.03)
    back = read_qgc_params(out)
    assert back == {k: pytest.approx(r["recommended"], rel=1e-5) for k, r in rows.items()}
    assert f"param set EKF2_MCOEF {back['EKF2_MCOEF']:.6g}" in d["param_set"]
    # ArduPilot: current values from a .param file, the recommendation as NAME,VALUE
    lg2 = tmp_path / "g.parquet"
    write_parquet(_log(_flight("ardupilot", 7, noise=0.05)), lg2)
    cur = tmp_path / "cur.param"
    cur.write_text("EK3_DRAG_MCOEF,0.1\nEK3_DRAG_BCOEF_X,20\nEK3_SRC1_VELXY,3\n")
    out2 = tmp_path / "rec.param"
    res = CliRunner().invoke(
        app,
        ["tune", str(lg2), "--autopilot", "ardupilot", "--params", str(cur), "-o", str(out2)],
    )
    assert res.exit_code == 0, res.output
    rec = read_ardupilot_params(out2)
    assert rec["EK3_DRAG_MCOEF"] == pytest.approx(0.18, rel=0.03)
    assert rec["EK3_DRAG_BCOEF_X"] == pytest.approx(40.0, rel=0.05)
    assert "param set EK3_DRAG_MCOEF" in res.stdout and "0.1" in res.stdout  # current shown
    # identify --export prints the same recommendation
    res = CliRunner().invoke(app, ["identify", str(lg), "--export", "px4", "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["export"] == d["param_set"]


def test_cli_bad_input_exits_2_with_one_line(tmp_path: Path) -> None:
    f = _flight("px4", 8, n=1500)
    no_acc = tmp_path / "noacc.parquet"
    write_parquet(_log(f, acc=False), no_acc)
    good = tmp_path / "good.parquet"
    write_parquet(_log(f), good)
    bad_params = tmp_path / "bad.param"
    bad_params.write_text("EK3_DRAG_MCOEF;0.1\n")
    no_vel = tmp_path / "novel.csv"
    no_vel.write_text(
        "t,q_w,q_x,q_y,q_z,acc_x,acc_y,acc_z\n0,1,0,0,0,0,0,-9.8\n0.1,1,0,0,0,0,0,-9.8\n"
    )
    cases = [
        (["tune", str(no_acc)], "no accelerometer"),
        (["tune", str(no_vel)], "novel.csv"),
        (["tune", str(good), "--autopilot", "inav"], "'inav' is not one of 'px4', 'ardupilot'"),
        (
            ["tune", str(good), "--autopilot", "ardupilot", "--params", str(bad_params)],
            "bad.param:1",
        ),
        (["identify", str(good), "--export", "inav"], "--export"),
    ]
    for args, match in cases:
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        lines = [x for x in res.stderr.splitlines() if x.strip()]
        assert len(lines) == 1 and match in lines[0], (args, res.stderr)
        assert "Traceback" not in res.output


# --- the old ECL model and the air density --------------------------------------------------------

ECL_CURRENT = {"EKF2_BCOEF_X": 25.0, "EKF2_BCOEF_Y": 25.0, "EKF2_DRAG_NOISE": 2.5}


def test_a_vehicle_without_mcoef_is_fitted_for_the_ecl_model() -> None:
    """PX4 parameters without EKF2_MCOEF: the firmware runs the ECL EKF (per-axis bluff body
    at rho, both BCOEF or neither), and tune fits that model, not EKF2's."""
    from quadlog.identify.autopilot import px4_estimator, tune

    assert px4_estimator(ECL_CURRENT) == "ecl" and px4_estimator({}) == "ekf2"
    assert px4_estimator({**ECL_CURRENT, "EKF2_MCOEF": 0.15}) == "ekf2"
    # the ECL's model is EKF3's per-axis bluff body without the momentum term
    f = _flight("ardupilot", 21, noise=0.03, coefs=(0.0, 40.0, 60.0))
    res = tune([_log(f)], "px4", ECL_CURRENT)
    assert res.fit.estimator == "ecl" and res.fit.use == (False, True, True)
    rows = {r.name: r for r in res.rows}
    assert list(rows) == ["EKF2_BCOEF_X", "EKF2_BCOEF_Y", "EKF2_DRAG_NOISE"]  # no MCOEF row
    assert rows["EKF2_BCOEF_X"].recommended == pytest.approx(40.0, rel=0.03)
    assert rows["EKF2_BCOEF_Y"].recommended == pytest.approx(60.0, rel=0.03)
    # the ECL uses DRAG_NOISE unfloored: the documented minimum 0.5 is what can be set
    assert (
        rows["EKF2_DRAG_NOISE"].recommended == 0.5 and "unfloored" in rows["EKF2_DRAG_NOISE"].reason
    )
    d = res.to_dict()
    assert d["estimator"] == "ecl" and "ECL" in d["estimator_model"]
    # the EKF2 model on the same flight is not the ECL's: its fit is a different structure
    ekf2 = tune([_log(f)], "px4", {**ECL_CURRENT, "EKF2_MCOEF": 0.15})
    assert ekf2.fit.estimator == "ekf2"


def test_ecl_needs_both_bluff_terms_or_recommends_nothing() -> None:
    from quadlog.identify.autopilot import tune

    f = _flight("ardupilot", 22, noise=0.05, coefs=(0.0, 40.0, 0.0))  # no drag on y
    res = tune([_log(f)], "px4", ECL_CURRENT)
    assert res.fit.use == (False, False, False)
    assert all(r.action == "keep current" and r.recommended is None for r in res.rows)


def test_air_density_scales_mcoef_by_sqrt_rho_and_bcoef_by_rho() -> None:
    """A flight flown at rho = 1.0 by EKF2's model: fitted at 1.0 the truth comes back;
    fitted at 1.225 the same forces need MCOEF sqrt(1/1.225) and BCOEF 1.225 times smaller
    drag per unit rho, i.e. exactly the momentum-theory correction of drag_fusion.cpp."""
    from quadlog.identify.autopilot import tune

    rho = 1.0
    f = _flight("px4", 23, noise=0.03)
    u = np.einsum("nji,nj->ni", f["r"], f["v"] - np.array([WIND[0], WIND[1], 0.0]))
    noise = f["acc"][:, :2] - px4_predicted_specific_force(u, 0.18, 40.0, 60.0)  # bias + AR(1)
    f["acc"][:, :2] = px4_predicted_specific_force(u, 0.18, 40.0, 60.0, rho) + noise
    at = {x: tune([_log(f)], "px4", {}, air_density=x).fit for x in (rho, RHO_SL)}
    assert at[rho].use == (True, True, True)
    assert at[rho].value("mcoef") == pytest.approx(0.18, rel=0.03)
    assert 1 / at[rho].value("k_x") == pytest.approx(40.0, rel=0.03)
    ratio = at[RHO_SL].value("mcoef") / at[rho].value("mcoef")
    assert ratio == pytest.approx(math.sqrt(rho / RHO_SL), rel=1e-4)
    assert at[RHO_SL].value("k_x") / at[rho].value("k_x") == pytest.approx(rho / RHO_SL, rel=1e-4)


@pytest.mark.parametrize("value", ["0", "-1.2", "nan", "inf"])
def test_cli_air_density_must_be_positive_and_finite(tmp_path: Path, value: str) -> None:
    good = tmp_path / "good.parquet"
    write_parquet(_log(_flight("px4", 24, n=1500)), good)
    for args in (
        ["tune", str(good)],
        ["identify", str(good), "--export", "px4"],
        ["replay", str(good), "--estimators", "px4_drag"],
    ):
        res = CliRunner().invoke(app, [*args, "--air-density", value])
        assert res.exit_code == 2, (args, res.output)
        lines = [x for x in res.stderr.splitlines() if x.strip()]
        assert len(lines) == 1 and "--air-density" in lines[0], (args, res.stderr)


def test_cli_tune_at_another_density_says_so(tmp_path: Path) -> None:
    good = tmp_path / "good.parquet"
    write_parquet(_log(_flight("px4", 25, n=3000, noise=0.05)), good)
    out = {}
    for rho in ("1.225", "1.0"):
        res = CliRunner().invoke(app, ["tune", str(good), "--air-density", rho, "--json"])
        assert res.exit_code == 0, res.output
        out[rho] = json.loads(res.stdout)
    assert out["1.0"]["air_density_kg_m3"] == 1.0
    m = {k: next(r for r in v["parameters"] if r["name"] == "EKF2_MCOEF") for k, v in out.items()}
    ratio = m["1.0"]["recommended"] / m["1.225"]["recommended"]
    assert ratio == pytest.approx(math.sqrt(1.225 / 1.0), rel=1e-3)


# --- real logs -----------------------------------------------------------------------------------


def _real_logs(autopilot: str = "px4") -> list[Path]:
    """The real logs an autopilot's fit may be asked of: its own autopilot's logs (a log is
    tuned for the autopilot that wrote it, ``workflows.tune.choose_autopilot``) and the
    motion-capture flight no autopilot wrote."""
    if not DATA.is_dir():
        return []
    bb = DATA / "flights" / "blackbird" / "mcap" / "clover_yawForward_5p0_train_zstd"
    own = (
        sorted((DATA / "ulog").glob("*.ulg"))
        if autopilot == "px4"
        else sorted((DATA / "ardupilot").glob("delorean_*.BIN"))
    )
    return own + ([bb] if bb.exists() else [])


@pytest.mark.data
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_real_logs_never_get_a_negative_insignificant_or_unit_wrong_parameter(
    autopilot: str,
) -> None:
    from quadlog.identify.autopilot import specs_of
    from quadlog.identify.run import IdentifyError
    from quadlog.io.ingest import open_log
    from quadlog.workflows.requests import TuneRequest
    from quadlog.workflows.tune import tune_logs

    logs = _real_logs(autopilot)
    if not logs:
        pytest.skip(f"{DATA} is absent (real third-party logs are not part of the repository)")
    refused: list[str] = []
    for path in logs:
        try:
            d = tune_logs([open_log(path)], TuneRequest(autopilot)).to_dict()
        except IdentifyError as err:  # refused (e.g. no valid velocity): no numbers at all
            refused.append(str(err))
            continue
        # the estimator the firmware runs: the v1.9 Auterion log has no EKF2_MCOEF (ECL)
        if autopilot == "px4" and "auterion_quad_dragfusion" in path.name:
            assert d["estimator"] == "ecl" and "EKF2_MCOEF" not in d["param_set"]
        specs = {s.name: s for s in specs_of(d["estimator"])}
        assert [r["name"] for r in d["parameters"]] == list(specs)
        for r in d["parameters"]:
            sp = specs[r["name"]]
            if r["action"] == "keep current":
                assert r["recommended"] is None
                continue
            v = r["recommended"]
            if r["action"] == "disable (0)":
                assert v == 0.0 and sp.kind != "noise"
                continue
            assert r["action"] == "set" and v is not None and sp.lo <= v <= sp.hi, (path, r)
            if sp.kind != "noise":
                lo, hi = r["ci95"]
                assert 0 < lo <= v <= hi, (path, r)  # the interval excludes zero
                if sp.kind != "mcoef":
                    assert v > 1.0  # a BCOEF at or below 1 is off in both estimators
            else:
                assert v >= 0.5  # both estimators floor the noise at 0.5
    # refused: the no-GPS log (its horizontal velocity is flagged invalid) and, for PX4, the
    # v1.9 Auterion log, whose 164 in-air drag samples (the EKF's own, rebuilt from its
    # innovations logged at 4.6 Hz) are fewer than a fit needs
    allowed = ("auterion_quad_nogps", "auterion_quad_dragfusion") if autopilot == "px4" else ()
    assert all(any(a in r for a in allowed) and "usable samples" in r for r in refused), refused


# --- the drag-fusion replicas (replay --estimators px4_drag,ardupilot_drag) ---------------------

REPLICA_PARAMS = {
    "px4": {
        "EKF2_MCOEF": 0.18,
        "EKF2_BCOEF_X": 40.0,
        "EKF2_BCOEF_Y": 60.0,
        "EKF2_DRAG_NOISE": 0.5,
        "EKF2_WIND_NSD": 0.05,
        "EKF2_ABIAS_INIT": 0.2,
        "EKF2_ACC_B_NOISE": 0.003,
        "EKF2_ABL_LIM": 0.4,
    },
    "ardupilot": {
        "EK3_DRAG_MCOEF": 0.18,
        "EK3_DRAG_BCOEF_X": 40.0,
        "EK3_DRAG_BCOEF_Y": 60.0,
        "EK3_DRAG_M_NSE": 0.5,
        "EK3_WIND_P_NSE": 0.2,
        "EK3_WIND_PSCALE": 0.5,
        "EK3_ABIAS_P_NSE": 0.003,
    },
}


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_replica_converges_to_the_wind_of_a_flight_that_follows_its_model(autopilot: str) -> None:
    from quadlog.replay import drag_fusion_replay

    f = _flight(autopilot, 11, n=6000, noise=0.3)  # with a bias (0.05, -0.03) m/s^2
    name = f"{autopilot}_drag"
    run = drag_fusion_replay(_log(f), name, REPLICA_PARAMS[autopilot])
    half = slice(3000, None)
    for c, true in zip("xy", WIND, strict=True):
        w = run.columns[f"v_w_hat_{name}_{c}"][half]
        assert abs(float(np.mean(w)) - true) < 0.2, (c, float(np.mean(w)))
    assert min(run.estimate.fused_fraction) > 0.95 and not run.warnings


def test_old_px4_without_mcoef_runs_the_ecl_per_axis_model() -> None:
    from quadlog.replay import drag_fusion_replay

    f = _flight("ardupilot", 12, n=6000, noise=0.3, coefs=(0.0, 40.0, 60.0))
    prm = {"EKF2_BCOEF_X": 40.0, "EKF2_BCOEF_Y": 60.0, "EKF2_DRAG_NOISE": 0.5}
    run = drag_fusion_replay(_log(f), "px4_drag", {**prm, "EKF2_WIND_NOISE": 0.1})
    assert "ECL" in run.estimate.model
    w = run.columns["v_w_hat_px4_drag_x"][3000:]
    assert abs(float(np.mean(w)) - WIND[0]) < 0.2
    # a parameter the log lacks is said, not silently assumed
    run = drag_fusion_replay(_log(f), "px4_drag", prm)
    assert any("EKF2_WIND_NOISE" in w_ for w_ in run.warnings)


def test_cli_replay_with_drag_replicas(tmp_path: Path) -> None:
    lg = tmp_path / "f.parquet"
    write_parquet(_log(_flight("px4", 13, n=3000, noise=0.1)), lg)
    prm = tmp_path / "v.params"
    prm.write_text(format_qgc_params(REPLICA_PARAMS["px4"]))
    out = tmp_path / "r.parquet"
    args = ["replay", str(lg), "--estimators", "px4_drag", "--params", str(prm), "-o", str(out)]
    res = CliRunner().invoke(app, [*args, "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)["estimators"]["px4_drag"]
    assert d["parameters"]["EKF2_MCOEF"] == 0.18 and "EKF2" in d["model"]
    np.testing.assert_allclose(d["v_w_hat_mean_last5s"], WIND, atol=0.3)
    res = CliRunner().invoke(app, ["replay", str(lg), "--d", "0.3,0.3,0", "--estimators", "inav"])
    assert res.exit_code == 2 and "px4_drag" in res.stderr


def test_a_wind_per_height_band_is_fitted_where_asked() -> None:
    """``wind_bands``: one wind per band label of a log (a wind that changes with height), the
    drag terms shared; the two halves of this log had different winds, and one wind for both
    fits worse."""
    lo = _flight("ardupilot", 21, n=3000, noise=0.05, wind=(3.0, 1.0))
    hi = _flight("ardupilot", 22, n=3000, noise=0.05, wind=(6.0, -1.0))
    cat = {k: np.concatenate([lo[k], hi[k]]) for k in ("acc", "v", "q")}
    r = quat_to_rot(cat["q"])
    d = DragData(
        np.arange(6000, dtype=np.float64) * 0.02, cat["acc"], cat["v"], r, name="two winds"
    )
    labels = np.r_[np.zeros(3000), np.ones(3000)].astype(np.int64)
    fit = fit_autopilot_model([d], "ardupilot", wind=True, wind_bands=[labels])
    assert fit.wind(0) is None  # no single wind
    for g, (wn, we) in enumerate(((3.0, 1.0), (6.0, -1.0))):
        assert abs(fit.value(f"wind_n[0.{g}]") - wn) < 0.15
        assert abs(fit.value(f"wind_e[0.{g}]") - we) < 0.15
    one = fit_autopilot_model([d], "ardupilot", wind=True)
    assert float(np.mean(one.residuals**2)) > 2 * float(np.mean(fit.residuals**2))
