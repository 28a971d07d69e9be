"""The wind per height band (identify --wind) on real logs: no bands and no "changes with
height" where the constant wind is not determined (the ArduPilot 10 m/s SITL log fitted
without a calibration, the PX4 octocopter), and bands whose intervals carry the held D's and
offsets' uncertainty (a band holds a third of the samples and the same held parameters: its
interval cannot be far narrower than the constant wind's)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from tests.paths import SHARED_DATA


def _identify(rel: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> dict[str, object]:
    p = SHARED_DATA / rel
    if not p.is_file():
        pytest.skip(f"test data not available ({p} is absent; see ../shared/data/MANIFEST*.md)")
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    res = CliRunner().invoke(app, ["identify", str(p), "--wind", "--json"])
    assert res.exit_code == 0, res.output
    out: dict[str, object] = json.loads(res.stdout)
    return out


@pytest.mark.data
@pytest.mark.parametrize("rel", ["ardupilot/delorean_wind10_166.BIN", "ulog/fsyrh_octo_log61.ulg"])
def test_no_bands_where_the_constant_wind_is_not_determined(
    rel: str, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    d = _identify(rel, monkeypatch, tmp_path)
    assert d["wind"] == [None, None, None]
    warnings = d["warnings"]
    assert isinstance(warnings, list)
    assert not [w for w in warnings if "height" in w], warnings
    diag = d["diagnostics"]
    assert isinstance(diag, dict)
    for prof in (d["wind_by_height"], diag["wind_by_height"][0]):
        assert isinstance(prof, dict)
        assert "bands" not in prof and "verdict" not in prof, prof.keys()
        assert "constant wind is not determined" in prof["not_determined"]
        assert "bands" in prof["raw"]  # the figures kept apart


@pytest.mark.data
def test_band_intervals_carry_the_held_parameters(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """copter34: the constant wind's interval (+-1.5 m/s on x) is almost all the held
    offsets' (wind and offset alike at this heading span); each band's must carry it."""
    d = _identify("ardupilot/copter34_ekf2_gusbus.BIN", monkeypatch, tmp_path)
    prof = d["wind_by_height"]
    ci = d["wind_ci95"]
    assert isinstance(prof, dict) and isinstance(ci, list)
    assert len(prof["bands"]) == 3
    for b in prof["bands"]:
        for j in (0, 1):
            half = (b["ci95"][j][1] - b["ci95"][j][0]) / 2
            const = (ci[j][1] - ci[j][0]) / 2
            assert half > 0.8 * const, (b, const)
            assert half > 10 * b["raw"]["std_data_only"][j]  # the data's own part is small
    assert not prof["changes_with_height"]
    pr = prof["profile"]
    assert pr["alpha"] is None or pr["alpha_ci95"][1] - pr["alpha_ci95"][0] > 0.5


@pytest.mark.data
def test_calibrated_bands_are_widened_for_the_tied_forms(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """With a calibrated model (the calm SITL logs) the 10 m/s log's bands are fitted as the
    whole flight is (fit_wind_forms, the whole flight's components): each band's interval
    holds every tied form's interval of that band."""
    from quadlog.identify import calibrate as cal
    from quadlog.identify.models import FormsWind, fit_wind_forms

    ap = SHARED_DATA / "ardupilot"
    names = ("delorean_calm_01.BIN", "delorean_calm_92.BIN", "delorean_wind10_166.BIN")
    if not all((ap / n).is_file() for n in names):
        pytest.skip(f"ArduPilot test data not available in {ap} (see MANIFEST-ardupilot.md)")
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    veh = tmp_path / "veh.toml"
    res = CliRunner().invoke(
        app,
        ["identify", str(ap / names[0]), str(ap / names[1]), "--known-wind", "0,0,0",
         "--axes", "xy", "--model", "auto", "-o", str(veh)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    calls: list[tuple[int | None, FormsWind]] = []
    real = fit_wind_forms

    def record(*args: object, **kwargs: object) -> FormsWind:
        fw = real(*args, **kwargs)  # type: ignore[arg-type]
        comps = args[3] if len(args) > 3 else kwargs.get("components")
        calls.append((comps if isinstance(comps, int) else None, fw))
        return fw

    monkeypatch.setattr(cal, "fit_wind_forms", record)
    args = ["identify", str(ap / names[2]), "--drag", str(veh), "--wind", "--json"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    prof = json.loads(res.stdout)["wind_by_height"]
    bands = prof["bands"]
    assert len(calls) == 1 + len(bands)  # the whole flight, then each band
    whole = calls[0][1].fit
    for b, (comps, fw) in zip(bands, calls[1:], strict=True):
        assert comps == whole.components
        assert fw.tied  # the calm logs tie the aero form with the chosen quadratic one
        for tf in fw.tied.values():
            for j in range(whole.components):
                lo, hi = tf.ci95()[0, j]
                assert b["ci95"][j][0] <= lo + 1e-9 and hi - 1e-9 <= b["ci95"][j][1], (b, j)
