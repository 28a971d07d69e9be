"""Forms that tie in ``--model auto``'s selection travel with the chosen one: written in
``vehicle.toml`` (``[model.tied.FORM]``), each fitted on a new flight beside it, the chosen
form's interval widened to cover theirs (the model-form uncertainty the calibration could not
resolve), every tied form's wind in ``identify --drag vehicle.toml --wind``'s JSON and
console."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from quadlog.identify.calibrate import Calibration, model_to_toml
from quadlog.identify.dragfile import DragFileError, read_drag_model
from quadlog.identify.models import ModelData, fit_model, fit_wind, fit_wind_forms
from quadlog.io import write_log
from quadlog.model.flightlog import FlightLog
from quadlog.sim.scenario import load_scenario
from quadlog.sim.simulate import simulate
from quadlog.workflows.identify import run_identify
from quadlog.workflows.requests import IdentifyRequest
from tests.identify.cli import run
from tests.identify.test_models import _flight


def test_the_interval_is_the_smallest_symmetric_one_covering_every_tied_forms() -> None:
    cal = [_flight(1, (0.0, 0.0, 0.0), rotor=True), _flight(2, (8.0, 0.0, 0.0), rotor=True)]
    winds = [[0.0, 0, 0], [8.0, 0, 0]]
    g = ["g", "g"]  # one offset group (the flights' spread bounds its scatter)
    lin = fit_model(cal, "linear", winds, groups=g).for_group("g")
    quad = fit_model(cal, "quadratic", winds, groups=g).for_group("g")
    rot = fit_model(cal, "rotor", winds, groups=g).for_group("g")
    new = _flight(3, (12.0, 0.0, 0.0), rotor=True)
    alone = fit_wind_forms(lin, new)
    assert alone.fit is alone.own and not alone.tied
    fw = fit_wind_forms(dataclasses.replace(lin, tied=(quad, rot)), new)
    own = fit_wind(lin, new)
    assert np.array_equal(fw.own.wind, own.wind) and np.array_equal(fw.own.cov, own.cov)
    assert np.array_equal(fw.fit.wind, own.wind)  # the chosen form's wind is printed
    assert np.array_equal(fw.tied["rotor"].wind, fit_wind(rot, new).wind)
    nc = fw.fit.components
    ci, ci_own = fw.fit.ci95()[0, :nc], own.ci95()[0, :nc]
    reach = np.zeros(nc)
    for t in fw.tied.values():
        ct = t.ci95()[0, :nc]
        assert np.all(ci[:, 0] <= ct[:, 0] + 1e-12) and np.all(ci[:, 1] >= ct[:, 1] - 1e-12)
        reach = np.maximum(reach, np.abs(ct - own.wind[0, :nc, None]).max(axis=1))
    half = (ci[:, 1] - ci[:, 0]) / 2
    # the half-width is the farthest tied bound's distance, or the chosen form's own
    assert half == pytest.approx(np.maximum(reach, (ci_own[:, 1] - ci_own[:, 0]) / 2), rel=1e-12)
    # on rotor-scaled data the forms' 12 m/s north winds differ beyond linear's own interval
    assert half[0] > 1.5 * (ci_own[0, 1] - ci_own[0, 0]) / 2
    # the correlations are kept: the covariance is scaled by the sd ratios
    f = np.sqrt(np.diag(fw.fit.cov[0])[:nc] / np.diag(own.cov[0])[:nc])
    assert fw.fit.cov[0, :nc, :nc] == pytest.approx(own.cov[0, :nc, :nc] * np.outer(f, f))
    assert half == pytest.approx(fw.fit.quantile()[0, :nc] * np.sqrt(np.diag(fw.fit.cov[0])[:nc]))
    # the calibrated-range gate judges the widened interval's far end
    assert fw.fit.airspeed_p95_far is not None and own.airspeed_p95_far is not None
    assert fw.fit.airspeed_p95_far[0] > own.airspeed_p95_far[0]


def test_vehicle_toml_carries_the_tied_forms(tmp_path: Path) -> None:
    cal = [_flight(1, (0.0, 0.0, 0.0), rotor=True), _flight(2, (8.0, 0.0, 0.0), rotor=True)]
    winds = [[0.0, 0, 0], [8.0, 0, 0]]
    rot = fit_model(cal, "rotor", winds, axes=(0, 1, 2))
    quad = fit_model(cal, "quadratic", winds, axes=(0, 1, 2))
    m = dataclasses.replace(fit_model(cal, "linear", winds, axes=(0, 1, 2)), tied=(quad, rot))
    p = tmp_path / "vehicle.toml"
    p.write_text(model_to_toml(m, "thrust_normalized", 2.5, "v"))
    back = read_drag_model(p)[0]
    assert [t.form for t in back.tied] == ["quadratic", "rotor"]
    for b, t in zip(back.tied, m.tied, strict=True):
        for f in ("d", "c", "offset", "cov"):
            assert np.array_equal(getattr(b, f), getattr(t, f)), f
        assert b.rotor_ref == t.rotor_ref
    new = _flight(3, (4.0, 0.0, 0.0), rotor=True)
    a, b2 = fit_wind_forms(back, new), fit_wind_forms(m, new)
    assert np.array_equal(a.fit.cov, b2.fit.cov)
    # a tied table is checked as [model] is, and named
    p.write_text(
        p.read_text().replace(
            '[model.tied.rotor]\nform = "rotor"', '[model.tied.rotor]\nform = "cubic"'
        )
    )
    with pytest.raises(DragFileError, match=r"\[model\.tied\.rotor\] form must be one of"):
        read_drag_model(p)


def _flights(tmp: Path) -> dict[float, Path]:
    sc = load_scenario("calibration-study")
    out = {}
    for w in (0.0, 8.0, 4.0):
        s2 = dataclasses.replace(sc, wind_base=np.array([w, 0.0, 0.0, 0.0, 0.0]))
        log: FlightLog = simulate(s2, "baseline", seed=7, duration=20.0).log
        out[w] = tmp / f"w{w:g}.parquet"
        write_log(log, out[w])
    return out


def test_a_new_flights_json_and_console_hold_every_tied_forms_wind(tmp_path: Path) -> None:
    """A linear calibration with the rotor form tied to it (attached as the selection does):
    ``identify --drag vehicle.toml --wind`` prints the linear wind, the rotor form's beside
    it (the same as with the rotor form's own file) and an interval covering both."""
    files = _flights(tmp_path)
    from quadlog.io import open_log

    logs = [open_log(files[0.0]), open_log(files[8.0])]
    kw = ((0.0, 0.0, 0.0), (8.0, 0.0, 0.0))
    cals = {
        f: run_identify(logs, IdentifyRequest(model=f, known_wind=kw)) for f in ("linear", "rotor")
    }
    assert all(isinstance(c, Calibration) for c in cals.values())
    lin, rot = cals["linear"], cals["rotor"]
    assert isinstance(lin, Calibration) and isinstance(rot, Calibration)
    both = tmp_path / "both.toml"
    both.write_text(
        dataclasses.replace(lin, model=dataclasses.replace(lin.model, tied=(rot.model,))).to_toml()
    )
    alone = tmp_path / "rotor.toml"
    alone.write_text(rot.to_toml())
    res = run("identify", str(files[4.0]), "--drag", str(both), "--wind", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["model"]["tied_forms"] == ["rotor"]
    win = out["windows"][0]
    assert win["wind"] is not None, win["not_determined"]  # 4 m/s: inside the calibration
    forms = win["forms"]
    ref = json.loads(
        run("identify", str(files[4.0]), "--drag", str(alone), "--wind", "--json").stdout
    )
    assert forms["tied"]["rotor"]["wind"] == pytest.approx(
        ref["windows"][0]["raw"]["wind"], abs=1e-9
    )
    ci = win["raw"]["wind_ci95"][0]
    for e in (forms["chosen_own"], forms["tied"]["rotor"]):
        assert ci[0] <= e["wind_ci95"][0][0] + 1e-9 and ci[1] >= e["wind_ci95"][0][1] - 1e-9
    con = run("identify", str(files[4.0]), "--drag", str(both), "--wind")
    assert con.exit_code == 0, con.output
    assert "form rotor:" in con.output and "form linear alone:" in con.output


@pytest.mark.slow
def test_intervals_cover_over_repeated_seeds_with_students_t() -> None:
    """Three offset groups of two flights (calm, 8 m/s), each flight's offset its group's plus
    its own (0.1 m/s^2 sd), a new flight of group A at 4 m/s; 200 seeds. The new flight's
    offset variance comes from 2 degrees of freedom (6 flights less 3 offsets and d), so
    the normal quantile covers 158/200 (79 %); Student's t with the Satterthwaite degrees of
    freedom 179/200 (89.5 %, measured; the interval's variance itself matches the errors:
    RMS error 0.51 m/s against an RMS standard deviation of 0.48)."""
    from quadlog.identify.models import Z95

    groups = ["A", "A", "B", "B", "C", "C"]
    goff = {"A": (0.3, -0.2, 0.1), "B": (-0.3, 0.4, 0.0), "C": (0.1, 0.1, 0.0)}
    hit_t = hit_z = 0
    n = 200
    for rep in range(n):
        rng = np.random.default_rng(1000 + rep)

        def fl(seed: int, w: float, g: str, rng: np.random.Generator = rng) -> ModelData:
            off = np.array(goff[g]) + 0.1 * rng.standard_normal(3)
            return _flight(seed, (w, 0.0, 0.0), c=(0.0, 0.0, 0.0), offset=tuple(off), n=1500)

        pairs = zip([0.0, 8.0] * 3, groups, strict=True)
        cal = [fl(10 * rep + i, w, g) for i, (w, g) in enumerate(pairs)]
        m = fit_model(cal, "linear", [[w, 0, 0] for w in [0.0, 8.0] * 3], groups=groups)
        wf = fit_wind(m.for_group("A"), fl(10 * rep + 9, 4.0, "A"))
        lo, hi = wf.ci95()[0, 0]
        hit_t += lo <= 4.0 <= hi
        hit_z += abs(wf.wind[0, 0] - 4.0) <= Z95 * np.sqrt(wf.cov[0, 0, 0])
    assert hit_z < 0.85 * n <= hit_t, (hit_t, hit_z)
