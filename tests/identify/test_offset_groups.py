"""One accelerometer offset per vehicle configuration (``identify --offset-group``), the
selection by held-out wind error and the calibrated-range gate at the far end of the wind's
interval (quadlog.identify.models, quadlog.identify.calibrate), on synthetic flights made
from the models' own equations: exact identities and recovered parameters against truth."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from quadlog.identify import IdentifyOptions, Plausibility
from quadlog.identify.calibrate import Calibration, ModelWind, model_to_toml
from quadlog.identify.dragfile import DragFileError, read_drag_model
from quadlog.identify.models import (
    ModelData,
    ModelSelection,
    WindFit,
    fit_model,
    fit_wind,
    fold_winds,
    heldout_wind_rms,
    select_model,
)
from tests.identify.test_models import _flight

A_OFF = (0.4, -0.35, 0.3)
B_OFF = (-0.3, 0.45, -0.4)


def _group_flights() -> tuple[list[ModelData], list[tuple[float, float, float]], list[str]]:
    """Two configurations of one vehicle (its linear D 0.25 1/s), each with its own offset,
    each flown calm and in 8 m/s; noise 0.05 m/s^2 per sample."""
    winds = [(0.0, 0.0, 0.0), (8.0, 0.0, 0.0), (0.0, 0.0, 0.0), (8.0, 0.0, 0.0)]
    offs = [A_OFF, A_OFF, B_OFF, B_OFF]
    data = [
        _flight(40 + k, w, c=(0.0, 0.0, 0.0), offset=o)
        for k, (w, o) in enumerate(zip(winds, offs, strict=True))
    ]
    return data, winds, ["A", "A", "B", "B"]


def test_group_offsets_are_one_joint_least_squares_fit() -> None:
    """The shared-offset fit is the least-squares solution of the stacked design (d shared,
    one offset column per group, winds held): solved here independently, equal to 1e-10."""
    data, winds, groups = _group_flights()
    m = fit_model(data, "linear", winds, axes=(0, 1), groups=groups)
    for a in (0, 1):
        xs, ys = [], []
        for dd, w, g in zip(data, winds, groups, strict=True):
            u = np.einsum("nji,nj->ni", dd.r, dd.v - np.asarray(w))
            one = np.zeros((len(dd), 2))
            one[:, "AB".index(g)] = 1.0
            xs.append(np.column_stack([-u[:, a], one]))
            ys.append(dd.acc[:, a])
        beta = np.linalg.lstsq(np.concatenate(xs), np.concatenate(ys), rcond=None)[0]
        assert m.d[a] == pytest.approx(beta[0], rel=1e-10)
        assert m.group_offsets is not None
        assert m.group_offsets[:, a] == pytest.approx(beta[1:], rel=1e-10)
    assert m.offset_groups == ("A", "B") and m.flight_groups == tuple(groups)
    assert m.d[:2] == pytest.approx([0.25, 0.25], abs=0.005)
    assert m.group_offsets is not None
    assert m.group_offsets[:, :2] == pytest.approx(np.array([A_OFF, B_OFF])[:, :2], abs=0.01)
    # each flight's offset is its group's, not one of its own
    assert np.array_equal(m.offsets[0], m.offsets[1]) and np.array_equal(m.offsets[2], m.offsets[3])


def test_a_new_flight_holds_its_groups_offset() -> None:
    """A new flight of configuration B with B's offset held: its wind within 2 %, the 95 %
    interval covering; the per-flight calibration's mean offset (A's and B's averaged) puts
    B's wind off by (b_B - mean) / d = 0.35 / 0.25 = 1.4 m/s on x."""
    data, winds, groups = _group_flights()
    grouped = fit_model(data, "linear", winds, axes=(0, 1), groups=groups)
    per = fit_model(data, "linear", winds, axes=(0, 1))
    new = _flight(60, (4.0, 0.0, 0.0), c=(0.0, 0.0, 0.0), offset=B_OFF)
    wf = fit_wind(grouped.for_group("B"), new)
    assert wf.wind[0, :2] == pytest.approx([4.0, 0.0], abs=0.08)
    lo, hi = wf.ci95()[0, 0]
    assert lo < 4.0 < hi
    off = fit_wind(per, new).wind[0, 0]
    assert off - 4.0 == pytest.approx((B_OFF[0] - (A_OFF[0] + B_OFF[0]) / 2) / 0.25, abs=0.1)
    view = grouped.for_group("A")
    assert view.theta_names == ["d1", "d2", "offset_x", "offset_y"]
    assert view.theta().tolist() == pytest.approx([*grouped.d[:2], *grouped.group_offsets[0, :2]])  # type: ignore[index]
    with pytest.raises(ValueError, match="each of the groups A, B: name the new flight's"):
        grouped.for_group(None)
    with pytest.raises(ValueError, match="no offset group 'C'"):
        grouped.for_group("C")
    with pytest.raises(ValueError, match="no offset groups"):
        per.for_group("A")
    assert per.for_group(None) is per


def test_the_flight_to_flight_scatter_widens_the_held_offset() -> None:
    """Six flights of one configuration whose offsets scatter by 0.1 m/s^2 (sd) about the
    configuration's: the scatter is estimated from the residual flight means, with the
    degrees of freedom the group offset and d take (6 - 2), within 25 % of the drawn
    offsets' own sample sd (measured 9-20 % over seeds 3-6), and a new flight's held offset
    carries it."""
    rng = np.random.default_rng(3)
    winds = [(0.0, 0.0, 0.0), (8.0, 0.0, 0.0)] * 3
    offs = np.asarray(A_OFF) + rng.normal(0.0, 0.1, (6, 3))
    data = [
        _flight(70 + k, w, c=(0.0, 0.0, 0.0), offset=tuple(o))
        for k, (w, o) in enumerate(zip(winds, offs, strict=True))
    ]
    m = fit_model(data, "linear", winds, axes=(0, 1), groups=["A"] * 6)
    assert m.offset_scatter is not None
    assert m.offset_scatter[:2] == pytest.approx(offs[:, :2].std(axis=0, ddof=1), rel=0.25)
    i = m.theta_names.index("offset_x[A]")
    assert m.cov[i, i] > m.offset_scatter[0] ** 2  # the fit's own variance plus the scatter
    assert not np.isfinite(m.offset_scatter[2])  # z not fitted


def test_vehicle_toml_round_trip_with_groups(tmp_path: Path) -> None:
    data, winds, groups = _group_flights()
    m = fit_model(data, "linear", winds, axes=(0, 1), groups=groups)
    folds, _, est, ci = fold_winds(data, "linear", winds, (0, 1), groups=groups)
    m = dataclasses.replace(m, heldout_wind_rms=heldout_wind_rms(folds, est, ci, winds))
    assert m.heldout_wind_rms is not None and np.isnan(m.heldout_wind_rms[2])
    p = tmp_path / "vehicle.toml"
    p.write_text(model_to_toml(m, None, 2.5, "v"))
    back, *_ = read_drag_model(p)
    assert back.offset_mode == "group" and back.offset_groups == ("A", "B")
    for f in ("d", "cov", "group_offsets", "offsets"):
        assert np.array_equal(getattr(back, f), getattr(m, f)), f
    assert back.theta_names == m.theta_names and back.flight_groups == m.flight_groups
    assert np.array_equal(back.heldout_wind_rms, m.heldout_wind_rms, equal_nan=True)  # type: ignore[arg-type]
    assert np.array_equal(back.offset_scatter, m.offset_scatter, equal_nan=True)  # type: ignore[arg-type]
    new = _flight(61, (4.0, 0.0, 0.0), c=(0.0, 0.0, 0.0), offset=A_OFF)
    a, b = fit_wind(back.for_group("A"), new), fit_wind(m.for_group("A"), new)
    assert np.array_equal(a.wind, b.wind) and np.array_equal(a.cov, b.cov)
    # a covariance name that is not one of the groups' offsets is refused, naming it
    p.write_text(p.read_text().replace('"offset_x[B]"', '"offset_x[Q]"'))
    with pytest.raises(DragFileError, match=r"offset_x\[Q\]"):
        read_drag_model(p)


def test_heldout_wind_error_floors_the_interval() -> None:
    """The calibration's leave-one-flight-out wind error is a floor on a new flight's wind
    variance: with the floor the interval's half-width is at least 1.96 x that RMS."""
    data, winds, groups = _group_flights()
    m = fit_model(data, "linear", winds, axes=(0, 1), groups=groups)
    new = _flight(62, (4.0, 0.0, 0.0), c=(0.0, 0.0, 0.0), offset=A_OFF)
    bare = fit_wind(m.for_group("A"), new)
    floor = np.array([3.0, 0.0, np.nan]) * np.sqrt(bare.cov[0, 0, 0])
    wide = fit_wind(dataclasses.replace(m, heldout_wind_rms=floor).for_group("A"), new)
    assert wide.cov[0, 0, 0] == pytest.approx(floor[0] ** 2, rel=1e-12)
    assert wide.cov[0, 1, 1] == bare.cov[0, 1, 1]  # a floor below the variance changes nothing
    assert np.array_equal(wide.wind, bare.wind)


def test_fit_wind_far_airspeed_is_the_worst_corner_of_the_interval() -> None:
    data, winds, groups = _group_flights()
    m = fit_model(data, "linear", winds, axes=(0, 1), groups=groups).for_group("A")
    new = _flight(63, (6.0, 2.0, 0.0), c=(0.0, 0.0, 0.0), offset=A_OFF, noise=0.5)
    wf = fit_wind(m, new)
    ci = wf.ci95()[0]
    p95, p5 = [], []
    for cx, cy in itertools.product(ci[0], ci[1]):
        air = np.linalg.norm(new.v - np.array([cx, cy, 0.0]), axis=1)
        p95.append(np.percentile(air, 95))
        p5.append(np.percentile(air, 5))
    assert wf.airspeed_p95_far is not None and wf.airspeed_p5_far is not None
    assert wf.airspeed_p95_far[0] == pytest.approx(max(p95), rel=1e-12)
    assert wf.airspeed_p5_far[0] == pytest.approx(min(p5), rel=1e-12)
    assert wf.airspeed_p95_far[0] > wf.airspeed_p95[0]


def _gate(p95: float, far: float, hi: float = 10.0) -> dict[str, Any]:
    data, winds, groups = _group_flights()
    m = dataclasses.replace(fit_model(data, "linear", winds, axes=(0, 1), groups=groups))
    m = dataclasses.replace(m, airspeed_range=(0.5, hi))
    wf = WindFit(
        wind=np.array([[9.0, 0.0, 0.0]]),
        cov=np.diag([0.25, 0.25, 0.0])[None],
        cov_data=np.diag([0.1, 0.1, 0.0])[None],
        windows=np.array([[0.0, 40.0]]),
        components=2,
        airspeed_p95=np.array([p95]),
        rmse=(0.05, 0.05),
        n_samples=np.array([4000]),
        iterations=1,
        airspeed_p95_far=np.array([far]),
        airspeed_p5_far=np.array([1.0]),
    )
    return ModelWind(m.for_group("A"), [wf], ["new"], "v.toml", [], Plausibility()).to_dict()


def test_the_calibrated_range_gate_is_judged_at_the_far_end_of_the_interval() -> None:
    """An airspeed of 12 m/s at the estimate passes the 25 % gate over a 10 m/s range; with
    the wind at the far end of its interval (13 m/s) it does not: the wind is null with the
    reason, the raw figure kept apart."""
    ok = _gate(12.0, 12.4)
    assert ok["wind"] == [9.0, 0.0, None] and ok["windows"][0]["airspeed_p95_far"] == 12.4
    far = _gate(12.0, 13.0)
    assert far["wind"] is None
    why = far["windows"][0]["not_determined"]
    assert "airspeed 13.0 m/s" in why and "far end of its 95 % interval" in why
    assert far["windows"][0]["raw"]["wind"] == [9.0, 0.0, None]


def test_selection_scores_the_held_out_wind_and_picks_the_generating_form() -> None:
    winds = [(0.0, 0.0, 0.0), (4.0, 0.0, 0.0), (8.0, 0.0, 0.0), (12.0, 0.0, 0.0)] * 2
    groups = ["A"] * 4 + ["B"] * 4
    offs = [A_OFF] * 4 + [B_OFF] * 4
    for form, c, rotor in (
        ("quadratic", (0.03, 0.03, 0.0), False),
        ("linear", (0.0, 0.0, 0.0), False),
        ("rotor", (0.0, 0.0, 0.0), True),
    ):
        data = [
            _flight(80 + k, w, c=c, rotor=rotor, offset=o, n=1500)
            for k, (w, o) in enumerate(zip(winds, offs, strict=True))
        ]
        sel = select_model(data, winds, axes=(0, 1), groups=groups)
        assert sel.score == "wind"
        assert sel.chosen == form, (form, {f: sel.mean_wind_error(f) for f in sel.forms})
        assert len(sel.folds) == 8
        # the wind errors are those of the folds' own winds
        k = sel.folds[3]
        est = sel.wind_estimate[form][3]
        assert sel.wind_error[form][3] == pytest.approx(
            float(np.hypot(est[0] - winds[k][0], est[1] - winds[k][1])), rel=1e-12
        )


def test_tied_forms_whose_winds_differ_are_all_reported() -> None:
    """Two forms with the same mean held-out wind error whose winds for a flight lie apart
    beyond both 95 % intervals: every tied form's wind goes into the JSON and a warning."""
    data, winds, groups = _group_flights()
    m = fit_model(data, "linear", winds, axes=(0, 1), groups=groups)
    ci_lin = [[[7.4, 7.8], [-0.2, 0.2], [np.nan, np.nan]]] * 2
    ci_quad = [[[8.2, 8.6], [-0.2, 0.2], [np.nan, np.nan]]] * 2
    sel = ModelSelection(
        chosen="linear",
        forms=("linear", "quadratic"),
        heldout_rms={"linear": [0.1, 0.1], "quadratic": [0.1, 0.1]},
        wind_error={"linear": [0.4, 0.4], "quadratic": [0.4, 0.4]},
        wind_estimate={"linear": [[7.6, 0.0, 0.0]] * 2, "quadratic": [[8.4, 0.0, 0.0]] * 2},
        skipped={},
        score="wind",
        wind_ci95={"linear": ci_lin, "quadratic": ci_quad},
        folds=(1, 3),
    )
    assert sel.tied() == ["linear", "quadratic"]
    assert sel.disagreements(sel.tied()) == [
        ("linear", "quadratic", 1, 0),
        ("linear", "quadratic", 3, 0),
    ]
    cal = Calibration(m, sel, None, 2.5, "v", ["a0", "a8", "b0", "b8"], [])
    out = cal.to_dict()["selection"]
    assert out["tied_winds_differ"] is True
    assert [e["wind"][0] for e in out["tied_winds"]["quadratic"]] == [8.4, 8.4]
    assert [e["flight"] for e in out["tied_winds"]["linear"]] == ["a8", "b8"]


def test_calibrate_refuses_bad_offset_groups() -> None:
    from quadlog.identify import IdentifyError
    from quadlog.identify.calibrate import offset_groups

    opt = IdentifyOptions(offset_group=("A", "B"))
    with pytest.raises(IdentifyError, match="given 2 times for 3 logs"):
        offset_groups(opt, 3)
    assert offset_groups(IdentifyOptions(offset_group=("A",)), 3) == ["A", "A", "A"]
    assert offset_groups(IdentifyOptions(), 2) == ["default", "default"]
    assert offset_groups(IdentifyOptions(offsets="per-flight"), 2) is None
    with pytest.raises(IdentifyError, match="not with --offsets per-flight"):
        offset_groups(IdentifyOptions(offsets="per-flight", offset_group=("A",)), 2)


def test_replay_holds_the_named_groups_offset_in_the_wso(tmp_path: Path) -> None:
    """``replay --drag vehicle.toml --offset-group G``: the WSO holds G's offset ``b`` as a force
    ``m R b``, so on a plant without it the observer settles at ``w - R D^-1 b``: two groups'
    WSO winds differ by the mean of ``-R D^-1 (b_A - b_B)`` over its window; a model of several
    groups with no group named, or an unknown group, is one line, exit 2."""
    import json

    from typer.testing import CliRunner

    from quadlog.cli import app
    from quadlog.core.rotations import quat_to_rot
    from quadlog.io import open_log, write_parquet
    from quadlog.sim import load_scenario, simulate

    data, winds, groups = _group_flights()
    m = fit_model(data, "linear", winds, axes=(0, 1), groups=groups)
    veh = tmp_path / "vehicle.toml"
    veh.write_text(model_to_toml(m, None, 2.5, "v"))
    log = tmp_path / "hover.parquet"
    write_parquet(simulate(load_scenario("hover"), "wso", seed=0, duration=40.0).log, log)
    run = CliRunner()

    def wso(*extra: str) -> list[float]:
        res = run.invoke(
            app, ["replay", str(log), "--drag", str(veh), "--estimators", "wso", *extra, "--json"]
        )
        assert res.exit_code == 0, res.output
        return list(json.loads(res.stdout)["estimators"]["wso"]["v_w_hat_mean_last5s_raw"])

    wa, wb = np.array(wso("--offset-group", "A")), np.array(wso("--offset-group", "B"))
    lg = open_log(log)
    last = lg.t >= lg.t[-1] - 5.0
    r = quat_to_rot(lg.q[last])
    back, *_ = read_drag_model(veh)
    dinv = np.array([1.0 / x if x > 0 else 0.0 for x in back.d])
    gap = np.asarray(back.for_group("A").offset) - np.asarray(back.for_group("B").offset)
    expect = -np.einsum("nij,j->ni", r, dinv * gap).mean(axis=0)
    np.testing.assert_allclose((wa - wb)[:2], expect[:2], rtol=0.1, atol=0.05)
    assert float(np.hypot(*expect[:2])) > 2.0  # the groups really differ here
    for extra, words in (([], "name the new flight's"), (["--offset-group", "Q"], "'Q'")):
        res = run.invoke(
            app, ["replay", str(log), "--drag", str(veh), "--estimators", "wso", *extra]
        )
        assert res.exit_code == 2, res.output
        lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and "--offset-group" in lines[0] and words in lines[0], lines
