"""Column maps (``[columns]``): a lab's CSV or Parquet export with its own names, a z-up
world, scalar-last quaternions, list cells, world rates, no IMU and a scaled thrust setpoint,
read back into the FlightLog it was written from; and drag recovered from it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.conventions import B_FLU_FRD
from quadlog.core.signal import derive_specific_force
from quadlog.io import load_map, open_log, write_log
from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate
from tests.io.profiles.labexport import (
    SHIPPED_MAP,
    lab_columns,
    write_lab_csv,
    write_lab_parquet,
    write_map,
)

runner = CliRunner()


def _wind_flight(wind: float, seed: int) -> FlightLog:
    sc = load_scenario("wind-study")
    sc = dataclasses.replace(sc, wind_base=np.array([wind, 0.0, 0.0, 0.0, 0.0]))
    return simulate(sc, "drag_utilization", seed=seed, duration=40.0).log


@pytest.fixture(scope="module")
def flights() -> list[FlightLog]:
    """The wind-study vehicle (d 0.25, c 0.03 on the airspeed norm, normalised thrust) in
    calm air and in 8 m/s north wind."""
    return [_wind_flight(0.0, 21), _wind_flight(8.0, 22)]


@pytest.fixture(scope="module")
def lab_dir(tmp_path_factory: pytest.TempPathFactory, flights: list[FlightLog]) -> Path:
    d = tmp_path_factory.mktemp("lab")
    for i, lg in enumerate(flights):
        write_lab_csv(lg, d / f"f{i}.csv")
        write_lab_parquet(lg, d / f"f{i}.parquet")
        write_log(lg, d / f"orig{i}.parquet")
    return d


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_a_lab_export_reads_back_as_the_flight_it_was_written_from(
    fmt: str, flights: list[FlightLog], lab_dir: Path
) -> None:
    orig = flights[0]
    back = open_log(lab_dir / f"f0.{fmt}", load_map(SHIPPED_MAP))
    # positions and velocities: sign flips of the z-up world, bitwise
    for c in ("t", "p_x", "p_y", "p_z", "v_x", "v_y", "v_z"):
        np.testing.assert_array_equal(back[c], orig[c])
    # the attitude (scalar last, FLU in a z-up world) to rounding, up to the quaternion's sign
    sign = np.sign(np.sum(back.q * orig.q, axis=1))[:, None]
    np.testing.assert_allclose(back.q, sign * orig.q, rtol=0, atol=1e-15)
    assert np.all(back["q_w"] >= 0)
    # world-frame rates into body FRD rates
    np.testing.assert_allclose(back.vec("omega"), orig.vec("omega"), rtol=0, atol=1e-14)
    # the setpoint times its per-sample scale is the normalised thrust
    np.testing.assert_allclose(
        back["thrust_normalized"], orig["thrust_normalized"], rtol=1e-15, atol=0
    )
    # no IMU: the specific force from the velocity's derivative over the map's 0.1 s window,
    # marked derived and said in words
    np.testing.assert_allclose(
        back.vec("acc"), derive_specific_force(orig.t, orig.v, orig.q, 0.1), rtol=0, atol=1e-12
    )
    assert back.meta.derived == ["acc_x", "acc_y", "acc_z"]
    assert any("no accelerometer" in w for w in back.meta.extra["warnings"])
    assert back.meta.vehicle == "lab-quad" and back.meta.mass == 2.5
    assert "mode" not in back.columns and "rotor_speed_1" not in back.columns


def test_a_hover_throttle_and_other_units(tmp_path: Path, flights: list[FlightLog]) -> None:
    """Thrust as ``m g setpoint / hover_throttle`` newtons; time in ms with a unix origin;
    velocity absent (derived); an accelerometer given in FLU."""
    orig = flights[0].between(0.0, 5.0)
    cols = lab_columns(orig)
    hover = 0.42
    m = 2.5
    thrust_n = m * 9.80665 * (1.0 + 0.1 * np.sin(orig.t))
    t0 = 1_750_000_000.0
    acc_flu = orig.vec("acc") @ B_FLU_FRD
    rows = {
        "ms": (cols["time"] + t0) * 1e3,
        "px": cols["pos"][:, 0],
        "py": cols["pos"][:, 1],
        "pz": cols["pos"][:, 2],
        "quat": cols["quat"],
        "acc": acc_flu,
        "sp": thrust_n / (m * 9.80665) * hover,
    }
    path = tmp_path / "h.csv"
    with path.open("w") as fh:
        fh.write(",".join(rows) + "\n")
        for i in range(len(orig)):
            cells = []
            for a in rows.values():
                x = a[i]
                cells.append('"' + json.dumps(x.tolist()) + '"' if np.ndim(x) else repr(float(x)))
            fh.write(",".join(cells) + "\n")
    mp = tmp_path / "h.toml"
    mp.write_text(
        '[columns]\nt = "ms"\nposition = ["px", "py", "pz"]\nattitude = "quat"\n'
        'acceleration = "acc"\nthrust = "sp"\nhover_throttle = 0.42\n'
        '[frames]\nworld = "nwu"\nbody = "flu"\nquaternion = "xyzw"\n'
        '[units]\ntime = "ms"\ntime_origin = "unix"\n[vehicle]\nmass = 2.5\n'
    )
    back = open_log(path, load_map(mp))
    np.testing.assert_allclose(back.t, orig.t, rtol=0, atol=1e-6)  # ms through a unix epoch
    assert back.meta.start_time_ns == round(t0 * 1e9)
    np.testing.assert_allclose(back["thrust"], thrust_n, rtol=1e-14)
    np.testing.assert_array_equal(back.vec("acc"), orig.vec("acc"))  # FLU -> FRD: exact
    assert back.meta.derived == ["v_x", "v_y", "v_z"]


def _cli_json(*args: str) -> dict[str, object]:
    res = runner.invoke(app, list(args))
    assert res.exit_code == 0, res.output
    out: dict[str, object] = json.loads(res.stdout)
    return out


def test_identify_recovers_the_drag_model_from_lab_exports(lab_dir: Path) -> None:
    """Calibration with the winds known (0 and 8 m/s) on the two lab exports, no IMU: the
    simulator's d = 0.25 1/s and c = 0.03 1/m on x and y lie inside the 95 % intervals the fit
    reports (the criterion a user acts on; the derived specific force's filter scales the
    0.125 Hz figure-eight by 1 - 1.3e-4, far inside them), and identify says the accelerometer
    is derived. The same fit on the original logs (IMU) is the comparison."""
    args = ["--known-wind", "0,0,0", "--known-wind", "8,0,0", "--model", "quadratic", "--json"]
    lab = _cli_json(
        "identify",
        str(lab_dir / "f0.csv"),
        str(lab_dir / "f1.parquet"),
        "--map",
        str(SHIPPED_MAP),
        *args,
    )
    imu = _cli_json(
        "identify", str(lab_dir / "orig0.parquet"), str(lab_dir / "orig1.parquet"), *args
    )
    for res in (lab, imu):
        d, dci, c, sd = res["d"], res["d_ci95"], res["c"], res["std"]
        assert isinstance(d, list) and isinstance(dci, list)
        assert isinstance(c, list) and isinstance(sd, dict)
        for a in (0, 1):
            assert dci[a][0] <= 0.25 <= dci[a][1], (a, d[a], dci[a])
            half = 1.959963984540054 * sd[f"c{a + 1}"]
            assert abs(c[a] - 0.03) <= half, (a, c[a], half)
    warns = lab["warnings"]
    assert isinstance(warns, list)
    assert sum("accelerometer is derived" in w for w in warns) == 2
    assert not any("accelerometer is derived" in w for w in imu["warnings"])  # type: ignore[attr-defined]


def test_plain_identify_on_a_lab_export_of_a_linear_vehicle(tmp_path: Path) -> None:
    """The paper's 5-inch vehicle (linear D = 0.28, 0.26; thrust in newtons through the
    scale column): ``identify`` (D with bias) on its lab export puts the true d1, d2 inside
    its 95 % intervals and says the accelerometer is derived."""
    lg = simulate(load_scenario("excitation"), "drag_utilization", seed=7, duration=60.0).log
    write_lab_csv(lg, tmp_path / "x.csv")
    write_map(tmp_path / "m.toml", lg)
    res = _cli_json(
        "identify", str(tmp_path / "x.csv"), "--map", str(tmp_path / "m.toml"), "--json"
    )
    dci = res["d_ci95"]
    assert isinstance(dci, list)
    for a, true in ((0, 0.28), (1, 0.26)):
        assert dci[a][0] <= true <= dci[a][1], (a, res["d"], dci[a])
    assert any("accelerometer is derived" in w for w in res["warnings"])  # type: ignore[attr-defined]


def _one_line_exit_2(*args: str) -> str:
    res = runner.invoke(app, list(args))
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.output, res.output
    return lines[0]


@pytest.mark.parametrize("cmd", ["info", "identify"])
def test_bad_maps_and_bad_cells_are_one_line_refusals(
    cmd: str, tmp_path: Path, lab_dir: Path, flights: list[FlightLog]
) -> None:
    csv_path = str(lab_dir / "f0.csv")
    missing = tmp_path / "missing.toml"
    write_map(missing, flights[0], **{'attitude = "quat"': 'attitude = "orientation"'})
    line = _one_line_exit_2(cmd, csv_path, "--map", str(missing))
    assert "missing.toml" in line and "columns.attitude" in line and "'orientation'" in line
    frame = tmp_path / "frame.toml"
    write_map(frame, flights[0], **{'world = "nwu"': 'world = "zup"'})
    line = _one_line_exit_2(cmd, csv_path, "--map", str(frame))
    assert "frame.toml" in line and "frames.world" in line and "'zup'" in line
    wrong = tmp_path / "wrong.toml"
    write_map(wrong, flights[0], **{'position = "pos"': 'position = "quat"'})
    line = _one_line_exit_2(cmd, str(lab_dir / "f0.parquet"), "--map", str(wrong))
    assert "columns.position" in line and "lists of 4 numbers, where 3 are expected" in line
    # one cell of the quaternion column with three numbers
    rows = Path(csv_path).read_text().splitlines()
    header = rows[0].split(",")
    assert header[3] == "quat"
    cells = rows[7].split('"')
    quat_cell = next(c for c in cells if c.count(",") == 3)
    rows[7] = rows[7].replace(quat_cell, quat_cell.rsplit(",", 1)[0] + "]")
    ragged = tmp_path / "ragged.csv"
    ragged.write_text("\n".join(rows) + "\n")
    line = _one_line_exit_2(cmd, str(ragged), "--map", str(SHIPPED_MAP))
    assert "ragged.csv" in line and "'quat' at sample 6" in line and "list of 3 numbers" in line


def test_a_lab_export_without_a_column_map_says_how_to_read_it(lab_dir: Path) -> None:
    line = _one_line_exit_2("info", str(lab_dir / "f0.csv"))
    assert "column 'pos' is not numeric" in line and "--map with a [columns] table" in line


def test_the_wind_of_a_lab_export_with_a_model_calibrated_on_lab_exports(
    lab_dir: Path, tmp_path: Path
) -> None:
    """The wind-tunnel use: a quadratic model calibrated on the calm and 8 m/s lab exports
    (known winds, no IMU), then the wind of a 4 m/s flight's export with that model held:
    within the issue's 5 % of 4 m/s, and said to rest on a derived accelerometer."""
    veh = tmp_path / "vehicle.toml"
    res = runner.invoke(
        app,
        [
            "identify",
            str(lab_dir / "f0.csv"),
            str(lab_dir / "f1.parquet"),
            *("--map", str(SHIPPED_MAP)),
            *("--known-wind", "0,0,0", "--known-wind", "8,0,0", "--model", "quadratic"),
            *("-o", str(veh)),
        ],
    )
    assert res.exit_code == 0, res.output
    write_lab_csv(_wind_flight(4.0, 23), tmp_path / "f4.csv")
    out = _cli_json(
        "identify",
        str(tmp_path / "f4.csv"),
        "--map",
        str(SHIPPED_MAP),
        "--drag",
        str(veh),
        "--wind",
        "--json",
    )
    wind = out["wind"]
    assert isinstance(wind, list)
    assert abs(wind[0] - 4.0) <= 0.05 * 4.0 and abs(wind[1]) <= 0.05 * 4.0, wind
    assert any("accelerometer is derived" in w for w in out["warnings"])  # type: ignore[attr-defined]
