"""Drag identification against known truth (simulator) and on real logs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.identify import IdentifyError, IdentifyOptions, IdentifyResult, identify
from quadlog.io import write_parquet
from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate
from tests.paths import REPO

ROOT = REPO
DATA = ROOT.parent / "shared" / "data"
needs_data = pytest.mark.data  # skipped without ../shared/data (conftest.py)
TRUE_D = np.array([0.28, 0.26])


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))


def _di(r: IdentifyResult, i: int) -> float:
    """The fitted coefficient ``d[i]`` before any verdict (``raw_d``; None is an axis that was
    not fitted)."""
    d = r.raw_d[i]
    assert d is not None, f"d{i + 1} was not fitted"
    return d


def _fly(name: str, seed: int = 0, duration: float | None = None) -> FlightLog:
    return simulate(load_scenario(name), "drag_utilization", seed=seed, duration=duration).log


@pytest.mark.parametrize("scenario", ["excitation", "excitation-rotordrag"])
def test_d_recovered_within_2_percent(scenario: str) -> None:
    r = identify([_fly(scenario)], IdentifyOptions(axes="xy"))
    d = np.array(r.d[:2])
    assert np.all(np.abs(d / TRUE_D - 1) < 0.02), d
    assert r.d[2] is None


def test_intervals_cover_truth_at_about_the_nominal_rate() -> None:
    hits = np.zeros(2)
    n = 10
    for seed in range(n):
        r = identify([_fly("excitation", seed)], IdentifyOptions(axes="xy", holdout=0.0))
        for i in range(2):
            lo, hi = r.fit.ci95(f"d{i + 1}")
            hits[i] += lo <= TRUE_D[i] <= hi
    # nominal 95 %: 10 of 10 expected, 8 or more with probability 0.99
    assert np.all(hits >= 8), hits


def test_constant_wind_recovered_when_heading_varies() -> None:
    lg = _fly("excitation-wind")
    r = identify([lg], IdentifyOptions(axes="xy", wind=True))
    w = r.to_dict()["wind"]
    assert abs(w[0] - 1.5) < 0.2 and abs(w[1] + 1.0) < 0.2
    assert w[2] is None  # vertical wind needs the z axis
    assert np.all(np.abs(np.array(r.d[:2]) / TRUE_D - 1) < 0.02)
    # without the wind term the same log gives biased coefficients
    r0 = identify([lg], IdentifyOptions(axes="xy"))
    assert abs(_di(r0, 0) / 0.28 - 1) > abs(_di(r, 0) / 0.28 - 1)


def test_wind_and_bias_inseparable_at_constant_heading_is_said(tmp_path: Path) -> None:
    text = (ROOT / "datasets" / "scenarios" / "excitation-wind.toml").read_text()
    text = text.replace("yaw_amplitude = 3.0", "yaw_amplitude = 0.0")
    p = tmp_path / "const_heading.toml"
    p.write_text(text)
    lg = simulate(load_scenario(str(p)), "drag_utilization", seed=0).log
    r = identify([lg], IdentifyOptions(axes="xy", wind=True))
    warn = " ".join(r.warnings)
    assert "cannot be separated" in warn
    assert r.diagnostics["heading_span_deg"][0] < 20  # yaw held at 0; tilt and noise only


def test_holdout_validation_reported() -> None:
    r = identify([_fly("excitation")], IdentifyOptions(axes="xy"))
    ho = r.to_dict()["validation"]["holdout"]
    assert ho["n_samples"] > 1000 and min(ho["r2"]) > 0.9


def test_bad_input_is_refused_with_one_reason(tmp_path: Path) -> None:
    with pytest.raises(IdentifyError, match="usable samples"):
        identify([_fly("excitation", duration=1.5)])
    hover = simulate(load_scenario("hover"), "baseline", seed=0, duration=10.0).log
    with pytest.raises(IdentifyError, match="no speed excitation"):
        identify([hover])
    lg = _fly("excitation", duration=10.0)
    cols = {k: lg[k] for k in lg.columns if not k.startswith("acc_")}
    with pytest.raises(IdentifyError, match="no accelerometer columns"):
        identify([FlightLog(cols, lg.meta)])
    p = tmp_path / "hover.parquet"
    write_parquet(hover, p)
    res = CliRunner().invoke(app, ["identify", str(p), "--json"])
    assert res.exit_code == 2
    assert "no speed excitation" in res.stderr and "Traceback" not in res.output


def test_cli_json_toml_and_export(tmp_path: Path) -> None:
    p = tmp_path / "ex.parquet"
    write_parquet(_fly("excitation"), p)
    out = tmp_path / "drag.toml"
    res = CliRunner().invoke(app, ["identify", str(p), "--json", "-o", str(out), "--export", "px4"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert set(d) >= {"d", "d_ci95", "bias", "wind", "r2", "rmse", "n_samples", "model"}
    import tomllib

    t = tomllib.loads(out.read_text())
    np.testing.assert_allclose(t["drag"]["d"][:2], d["d"][:2], rtol=1e-5)
    assert "param set EKF2_MCOEF" in d["export"] and "EKF2_DRAG_NOISE" in d["export"]


@needs_data
def test_blackbird_splits_agree_and_validate() -> None:
    from quadlog.io.ingest import open_log
    from quadlog.io.profiles import load_map

    tmap = load_map(ROOT / "datasets" / "maps" / "blackbird.toml")
    split = {
        s: open_log(
            DATA / "flights" / "blackbird" / "mcap" / f"clover_yawForward_5p0_{s}_zstd", tmap
        )
        for s in ("train", "val", "test")
    }
    res = {s: identify([lg], IdentifyOptions(axes="xy", holdout=0.0)) for s, lg in split.items()}
    for i in (1, 2):
        cis = [res[s].fit.ci95(f"d{i}") for s in res]
        assert max(lo for lo, _ in cis) <= min(hi for _, hi in cis), (i, cis)  # common overlap
    r = identify([split["train"]], IdentifyOptions(axes="xy"), validate=[split["test"]])
    v = r.to_dict()["validation"]["logs"][0]
    assert v["r2"][0] > 0.3 and v["r2"][1] > 0.3, v


@needs_data
def test_octocopter_logs_agree_or_say_why() -> None:
    from quadlog.io.ingest import open_log

    a, b = (
        identify([open_log(DATA / "ulog" / f"fsyrh_octo_log{n}.ulg")], IdentifyOptions(axes="xy"))
        for n in (61, 123)
    )
    lo_a, hi_a = a.fit.ci95("d1")
    lo_b, hi_b = b.fit.ci95("d1")
    assert (max(lo_a, lo_b) <= min(hi_a, hi_b)) or a.warnings or b.warnings


@needs_data
def test_no_gps_ulog_refused() -> None:
    from quadlog.io.ingest import open_log

    lg = open_log(DATA / "ulog" / "auterion_quad_nogps.ulg")
    with pytest.raises(IdentifyError, match="flagged invalid by the autopilot"):
        identify([lg])


def test_several_logs_share_d_with_their_own_bias_and_wind() -> None:
    a = _fly("excitation", seed=1)
    b = _fly("excitation-wind", seed=2)
    r = identify([a, b], IdentifyOptions(axes="xy", wind=True))
    d = r.to_dict()
    assert np.all(np.abs(np.array(r.d[:2]) / TRUE_D - 1) < 0.02)
    w0, w1 = d["wind"]
    assert np.hypot(w0[0], w0[1]) < 0.2  # the first flight had no wind
    assert abs(w1[0] - 1.5) < 0.2 and abs(w1[1] + 1.0) < 0.2
    assert len(d["bias"]) == 2 and len(r.sources) == 2


def test_simulator_reads_the_drag_file_identify_writes(tmp_path: Path) -> None:
    p = tmp_path / "ex.parquet"
    write_parquet(_fly("excitation", duration=30.0), p)
    drag = tmp_path / "drag.toml"
    runner = CliRunner()
    assert runner.invoke(app, ["identify", str(p), "-o", str(drag)]).exit_code == 0
    out = tmp_path / "again.parquet"
    res = runner.invoke(
        app, ["sim", "hover", "-o", str(out), "--drag", str(drag), "--duration", "1"]
    )
    assert res.exit_code == 0, res.output
    from quadlog.io import read_log

    true_d = read_log(out).meta.true_d
    assert true_d is not None
    assert abs(true_d[0] - 0.28) < 0.01 and 0.0 <= true_d[2] < 0.02
    bad = tmp_path / "bad.toml"
    bad.write_text("[drag]\nd = [0.3, -1, 0]\n")
    res = runner.invoke(
        app, ["sim", "hover", "-o", str(tmp_path / "x.parquet"), "--drag", str(bad)]
    )
    assert res.exit_code == 2 and "d must be from 0 to 10" in res.stderr


def test_huber_loss_resists_outliers_that_bias_least_squares() -> None:
    lg = _fly("excitation")
    rng = np.random.default_rng(1)
    cols = lg.to_dict()
    acc_x = cols["acc_x"].copy()
    idx = rng.choice(acc_x.size, 300, replace=False)
    acc_x[idx] += rng.choice([-1.0, 1.0], idx.size) * 8.0  # 5 % spikes of 8 m/s^2
    cols["acc_x"] = acc_x
    spiky = FlightLog(cols, lg.meta, source="spiky")
    ls = identify([spiky], IdentifyOptions(axes="xy", holdout=0.0))
    hub = identify([spiky], IdentifyOptions(axes="xy", holdout=0.0, loss="huber"))
    assert abs(_di(ls, 0) / 0.28 - 1) > 0.05  # least squares is pulled off by the spikes
    assert abs(_di(hub, 0) / 0.28 - 1) < 0.02
    lo, hi = hub.fit.ci95("d1")
    assert lo < 0.28 < hi + 0.002
    assert hub.to_dict()["model"]["solver"].startswith("cvxpy")


def test_nonneg_constraint_is_exact_and_said() -> None:
    lg = _fly("excitation")
    opts = IdentifyOptions(axes="xyz", holdout=0.0, thrust_source="thrust")
    free = identify([lg], opts)
    assert _di(free, 2) < 0  # commanded thrust lags the motors: d3 comes out negative
    con = identify([lg], dataclasses.replace(opts, nonneg=True))
    assert con.raw_d[2] == 0.0
    assert free.d[2] is None  # the gated answer: a negative d3 is no drag (not determined)
    np.testing.assert_allclose(
        [_di(con, 0), _di(con, 1)], [_di(free, 0), _di(free, 1)], rtol=1e-6
    )  # inactive constraints
    assert any("d3 is at its bound 0" in w for w in con.warnings)


def test_d3_from_measured_rotor_speeds() -> None:
    r = identify([_fly("excitation")], IdentifyOptions(axes="xyz", holdout=0.0))
    lo, hi = r.fit.ci95("d3")
    assert lo <= 0.0 <= hi and hi < 0.02  # truth d3 = 0, within a tight interval
    k_f_over_m = 4.0 * 9.80665 / (4 * 3000.0**2)  # 5-inch: TWR 4, 3000 rad/s
    assert r.fit.value("thrust_scale") == pytest.approx(k_f_over_m, rel=0.01)


def test_quadratic_model_recovers_the_bluff_body_term(tmp_path: Path) -> None:
    """identify's quadratic term is on the airspeed norm, ``c_a |u| u_a``: the simulator's
    ``quadratic_form = "norm"`` is the model it fits."""
    text = (ROOT / "datasets" / "scenarios" / "excitation.toml").read_text()
    p = tmp_path / "quad.toml"
    p.write_text(text + '\n[drag]\nquadratic = [0.05, 0.04, 0.0]\nquadratic_form = "norm"\n')
    lg = simulate(load_scenario(str(p)), "drag_utilization", seed=0).log
    r = identify([lg], IdentifyOptions(axes="xy", model="quadratic", holdout=0.0))
    q = r.to_dict()["quadratic"]
    assert q["c1"] == pytest.approx(0.05, abs=0.01) and q["c2"] == pytest.approx(0.04, abs=0.01)
    assert np.all(np.abs(np.array(r.d[:2]) / TRUE_D - 1) < 0.05)


def test_a_wind_left_out_of_the_fit_is_detected_and_named() -> None:
    windy = identify([_fly("excitation-wind", seed=3)], IdentifyOptions(axes="xy"))
    (c,) = windy.diagnostics["wind_check"]
    assert c["flag"] and c["rms_with"] < 0.5 * c["rms_without"]
    np.testing.assert_allclose(c["wind_m_s"][:2], [1.5, -1.0], atol=0.05)  # the scenario's wind
    (w,) = [w for w in windy.warnings if "fit a constant wind" in w]
    assert f"({c['wind_m_s'][0]:+.2f}, {c['wind_m_s'][1]:+.2f}) m/s" in w and "--wind" in w
    for scenario in ("excitation", "excitation-rotordrag"):  # calm air: nothing to report
        calm = identify([_fly(scenario, seed=3)], IdentifyOptions(axes="xy"))
        assert not calm.diagnostics["wind_check"][0]["flag"]
        assert not any("constant wind" in w for w in calm.warnings)
    fitted = identify([_fly("excitation-wind", seed=3)], IdentifyOptions(axes="xy", wind=True))
    assert "wind_check" not in fitted.diagnostics  # asked for: fitted, not checked


def test_the_wind_check_of_a_long_log_uses_strided_samples(monkeypatch: pytest.MonkeyPatch) -> None:
    from quadlog.identify import run

    monkeypatch.setattr(run, "WIND_CHECK_SAMPLES", 500)
    r = identify([_fly("excitation-wind", seed=3)], IdentifyOptions(axes="xy"))
    (c,) = r.diagnostics["wind_check"]
    n_train = r.to_dict()["n_samples"]
    assert c["samples"] <= 500 < n_train and c["samples"] >= 500 * 0.5
    assert c["flag"] and c["rms_with"] < 0.5 * c["rms_without"]
    np.testing.assert_allclose(c["wind_m_s"][:2], [1.5, -1.0], atol=0.1)
