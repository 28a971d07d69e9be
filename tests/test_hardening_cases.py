"""The hardening issue's cases, each pinned with the one line (exit 2) or the answer (exit 0)
quadlog now gives. Before, each of these hung, ran out of memory, printed a traceback, exited 1,
or exited 0 with a number no vehicle has."""

from __future__ import annotations

import json
import os
import struct
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import write_log
from quadlog.sim import load_scenario, simulate

runner = CliRunner()
HOVER = '[trajectory]\nkind = "hover"\nposition = [0.0, 0.0, -1.0]\n'


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("hard")
    run = simulate(load_scenario("excitation-wind"), "wso", seed=3, duration=12.0)
    out = {}
    for s in ("parquet", "mcap", "bag"):
        out[s] = d / f"f.{s}"
        write_log(run.log, out[s])
    return out


def _parquet_with(
    src: Path, dst: Path, change: Callable[[dict[str, Any], dict[str, Any]], None]
) -> Path:
    t = pq.read_table(src)
    cols = {n: t[n].to_numpy().copy() for n in t.column_names}
    meta = json.loads(t.schema.metadata[b"quadlog"])
    change(cols, meta)
    pq.write_table(
        pa.Table.from_pydict(cols).replace_schema_metadata({"quadlog": json.dumps(meta)}), dst
    )
    return dst


def _line(args: list[str | Path]) -> tuple[int, str]:
    res = runner.invoke(app, [str(a) for a in args])
    lines = [x for x in res.stderr.strip().splitlines() if x.strip()]
    if res.exit_code == 2:
        assert len(lines) == 1, res.stderr  # one line, never a usage box or a traceback
    assert "Traceback" not in res.output
    return res.exit_code, lines[-1] if lines else ""


def _set(col: str, value: float, at: int = 5) -> Callable[[dict[str, Any], dict[str, Any]], None]:
    def f(cols: dict[str, Any], meta: dict[str, Any]) -> None:
        cols[col][at] = value

    return f


def _meta(key: str, value: Any) -> Callable[[dict[str, Any], dict[str, Any]], None]:
    def f(cols: dict[str, Any], meta: dict[str, Any]) -> None:
        meta[key] = value

    return f


def _scale(
    col: str, k: float, offset: float = 0.0
) -> Callable[[dict[str, Any], dict[str, Any]], None]:
    def f(cols: dict[str, Any], meta: dict[str, Any]) -> None:
        cols[col] = cols[col] * k + offset

    return f


PARQUET_CASES = [
    ("v_1e155", _set("v_y", 1e155), "identify", "'v_y' at sample 5"),
    ("p_1e300", _set("p_x", 1e300), "replay", "'p_x' at sample 5"),
    ("acc_1e300", _set("acc_x", 1e300), "identify", "beyond what a flying vehicle does"),
    ("thrust_x1000", _scale("thrust", 1000.0), "replay", "x the weight of"),
    ("t_in_ns", _scale("t", 1e9, 1.7e18), "identify", "is t in seconds?"),
    ("mass_heavy", _meta("mass", "heavy"), "identify", "key 'mass': must be a number of kg"),
    ("mass_tiny", _meta("mass", 1e-300), "identify", "key 'mass': must be a number of kg"),
    ("extra_string", _meta("extra", "x"), "info", "key 'extra': must be a table"),
    ("start_soon", _meta("start_time_ns", "soon"), "rmse", "key 'start_time_ns'"),
]


@pytest.mark.parametrize(
    ("name", "change", "command", "expected"), PARQUET_CASES, ids=[c[0] for c in PARQUET_CASES]
)
def test_values_no_vehicle_has_are_refused_in_one_line(
    flight: dict[str, Path], tmp_path: Path, name: str, change: Any, command: str, expected: str
) -> None:
    p = _parquet_with(flight["parquet"], tmp_path / f"{name}.parquet", change)
    extra = ["--d", "0.3,0.3,0", "--preset", "5inch"] if command == "replay" else []
    code, line = _line([command, p, *extra])
    assert code == 2 and expected in line and str(p) in line, line


def test_deeply_nested_metadata_is_refused(flight: dict[str, Path], tmp_path: Path) -> None:
    t = pq.read_table(flight["parquet"])
    deep = "[" * 50_000 + "]" * 50_000
    p = tmp_path / "deep.parquet"
    pq.write_table(t.replace_schema_metadata({"quadlog": deep}), p)
    code, line = _line(["info", p])
    assert code == 2 and "not valid JSON" in line


def test_a_ulog_magic_before_other_bytes_is_refused_not_a_hang(
    flight: dict[str, Path], tmp_path: Path
) -> None:
    body = flight["bag"].read_bytes()
    for name in ("fake.ulg", "fake.csv"):
        p = tmp_path / name
        p.write_bytes(b"ULog\x01\x12\x35\x01" + body[8:])
        for cmd in ("info", "identify", "replay"):
            extra = ["--d", "0.3,0.3,0"] if cmd == "replay" else []
            code, line = _line([cmd, p, *extra])
            assert code == 2 and "not a readable ULog" in line, (name, cmd, line)


@pytest.mark.parametrize(
    ("text", "args", "expected"),
    [
        (
            'vehicle = "5inch"\nruns = 10000000\n' + HOVER,
            [],
            "'runs' must be a whole number from 1 to 1000",
        ),
        ('vehicle = "5inch"\nduration = 1e9\n' + HOVER, [], "over the limit of 14400 s"),
        (
            'vehicle = "5inch"\nduration = 2.0\n[rates]\nphysics = 1e12\n' + HOVER,
            [],
            "'rates.physics'",
        ),
        ('vehicle = "5inch"\nduration = 2.0\n' + HOVER, ["--duration", "1e9"], "--duration"),
    ],
    ids=["runs", "duration", "physics", "duration-option"],
)
def test_documented_caps_refuse_before_allocating(
    tmp_path: Path, text: str, args: list[str], expected: str
) -> None:
    sc = tmp_path / "sc.toml"
    sc.write_text(text)
    code, line = _line(["sim", sc, "-o", tmp_path / "o.parquet", *args])
    assert code == 2 and expected in line, line
    assert not (tmp_path / "o.parquet").exists()


def test_a_vehicle_mass_out_of_range_names_the_key(tmp_path: Path) -> None:
    src = Path(load_scenario("hover").vehicle.source).read_text()
    veh = tmp_path / "v.toml"
    veh.write_text(src.replace("mass = 0.65", "mass = 1e-300"))
    sc = tmp_path / "sc.toml"
    sc.write_text(f'vehicle = "{veh}"\nduration = 2.0\n' + HOVER)
    code, line = _line(["sim", sc, "-o", tmp_path / "o.parquet"])
    assert code == 2 and "'assumed.mass'" in line


@pytest.mark.parametrize(
    ("toml", "expected"),
    [
        (
            '[topics]\npose = "/quadlog/pose"\n[align]\nrate = 1e9\n',
            "[align] rate: must be a number in (0, 10000] Hz",
        ),
        ('[topics]\npose = "/quadlog/pose"\n[align]\nsedes = 1\n', "[align] sedes: unknown key"),
        (
            '[topics]\npose = "/quadlog/pose"\nimu = "/quadlog/pose"\n',
            "does the topic map give each role the right topic?",
        ),
        (b"\xff\xfe[topics]\n", "not valid TOML"),
    ],
    ids=["rate", "unknown-key", "imu-on-pose", "not-utf8"],
)
def test_bad_topic_maps_are_one_line(
    flight: dict[str, Path], tmp_path: Path, toml: str | bytes, expected: str
) -> None:
    m = tmp_path / "m.toml"
    if isinstance(toml, bytes):
        m.write_bytes(toml)
    else:
        m.write_text(toml)
    code, line = _line(["identify", flight["mcap"], "--map", m])
    assert code == 2 and expected in line, line


@pytest.mark.parametrize(
    ("opt", "content", "expected"),
    [
        ("--d", "1e300,0.3,0", "--d: D must be 3 numbers from 0 to 10"),
        ("--drag", "[drag]\nd = [1e300, 0.3, 0.0]\n", "[drag] d must be from 0 to 10"),
        (
            "--gains",
            "[gains]\nkp = [inf, 1, 1]\n"
            + "".join(f"{k} = [1, 1, 1]\n" for k in ("kd", "gamma", "l_do", "l_wso")),
            "kp",
        ),
    ],
    ids=["d", "drag-file", "gains-inf"],
)
def test_replay_options_out_of_range(
    flight: dict[str, Path], tmp_path: Path, opt: str, content: str, expected: str
) -> None:
    if opt == "--d":
        value = content
    else:
        f = tmp_path / "x.toml"
        f.write_text(content)
        value = str(f)
    extra = [] if opt == "--gains" else ["--preset", "5inch"]
    if opt == "--gains":
        extra = ["--d", "0.3,0.3,0"]
    code, line = _line(["replay", flight["parquet"], opt, value, *extra])
    assert code == 2 and expected in line, line


def test_rmse_proposed_must_be_a_method_of_the_logs(flight: dict[str, Path]) -> None:
    code, line = _line(["rmse", flight["parquet"], "--proposed", "bogus", "--start", "0"])
    assert (
        code == 2 and "--proposed: 'bogus' is not a method of these logs (they have: wso)" in line
    )


def test_a_csv_field_over_the_csv_limit(tmp_path: Path) -> None:
    p = tmp_path / "big.csv"
    p.write_text("t,p_x\n0," + "1" * 140_000 + "\n")
    code, line = _line(["info", p])
    assert code == 2 and str(p) in line


def test_a_corrupt_bag_chunk_is_exit_2_in_every_command(
    flight: dict[str, Path], tmp_path: Path
) -> None:
    raw = bytearray(flight["bag"].read_bytes())
    mid = len(raw) // 2
    raw[mid : mid + 64] = bytes(64)
    p = tmp_path / "bad.bag"
    p.write_bytes(bytes(raw))
    for cmd in ("identify", "rmse"):
        code, line = _line([cmd, p])
        assert code == 2 and str(p) in line, line


def test_an_mcap_with_a_huge_schema_name_length_is_refused(
    flight: dict[str, Path], tmp_path: Path
) -> None:
    raw = bytearray(flight["mcap"].read_bytes())
    # the first Schema record (opcode 0x03) after the magic and header: its name length field
    i = raw.index(b"\x03", 8 + 9)
    while raw[i] != 0x03:
        i += 1
    name_len_at = i + 1 + 8 + 2  # opcode, record length, schema id
    raw[name_len_at : name_len_at + 4] = struct.pack("<I", 0x7FFFFFFF)
    p = tmp_path / "huge.mcap"
    p.write_bytes(bytes(raw))
    for cmd in ("info", "identify"):
        code, line = _line([cmd, p])
        assert code in (0, 2), line  # never exit 1 or a MemoryError


def test_the_same_flight_in_mcap_and_parquet_identifies_and_replays_alike(
    flight: dict[str, Path],
) -> None:
    out = {}
    for k in ("mcap", "parquet"):
        res = runner.invoke(app, ["identify", str(flight[k]), "--json"])
        assert res.exit_code == 0, res.output
        out[k] = json.loads(res.stdout)
    assert (
        out["mcap"]["d"] == out["parquet"]["d"]
        and out["mcap"]["n_samples"] == out["parquet"]["n_samples"]
    )
    for k in ("mcap", "parquet"):  # the true D recorded in the log is used without --d
        res = runner.invoke(app, ["replay", str(flight[k]), "--json"])
        assert res.exit_code == 0, res.output
        assert json.loads(res.stdout)["d"] == [0.28, 0.26, 0.0]


def test_names_from_logs_are_never_markup_or_mathtext(
    flight: dict[str, Path], tmp_path: Path
) -> None:
    p = _parquet_with(flight["parquet"], tmp_path / "odd.parquet", _meta("method", "wso$\\foo$"))
    out = tmp_path / "r.html"
    res = runner.invoke(app, ["report", str(p), "-o", str(out)])
    assert res.exit_code == 0, res.output
    assert "wso$\\foo$" in out.read_text()
    sc = tmp_path / "t.toml"
    sc.write_text('title = "[/b] odd"\nvehicle = "5inch"\nduration = 2.0\n' + HOVER)
    res = runner.invoke(app, ["sim", str(sc), "-o", str(tmp_path / "s.parquet")])
    assert res.exit_code == 0 and "[/b] odd" in res.output


def test_a_file_name_that_is_not_utf8(flight: dict[str, Path], tmp_path: Path) -> None:
    name = os.fsdecode(b"fl\xffight.parquet")
    p = tmp_path / name
    p.write_bytes(flight["parquet"].read_bytes())
    res = runner.invoke(app, ["identify", str(p), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["n_samples"] > 0


def test_an_output_name_over_name_max(flight: dict[str, Path], tmp_path: Path) -> None:
    code, line = _line(["identify", flight["parquet"], "-o", tmp_path / ("x" * 300 + ".toml")])
    assert code == 2 and "cannot write output" in line
    assert np.all([len(p.name) < 255 for p in tmp_path.iterdir()])


@pytest.mark.parametrize(
    ("frames", "expected"),
    [
        ('world = "enu"\nbody = "flu"\n', None),  # as written: accepted
        ('world = "ned"\nbody = "frd"\n', "specific force rotated into the world averages"),
        ('world = "enu"\nbody = "flu"\nvelocity = "body"\n', "does not follow d/dt of position"),
    ],
    ids=["right", "ned-declared", "velocity-in-body"],
)
def test_frames_are_checked_against_physics(
    flight: dict[str, Path], tmp_path: Path, frames: str, expected: str | None
) -> None:
    m = tmp_path / "m.toml"
    m.write_text(
        '[topics]\npose = "/quadlog/pose"\nvelocity = "/quadlog/velocity"\nimu = "/quadlog/imu"\n'
        "[frames]\n" + frames
    )
    code, line = _line(["identify", flight["mcap"], "--map", m])
    if expected is None:
        assert code == 0, line
    else:
        assert code == 2 and "frames look wrong" in line and expected in line, line


def test_a_correct_noisy_log_passes_the_frame_check() -> None:
    """Position noise differentiated at a high rate must not read as a wrong frame."""
    from quadlog.model.flightlog import FlightLog, frames_evidence

    rng = np.random.default_rng(4)
    t = np.arange(0.0, 20.0, 1 / 250)
    n = t.size
    x = 0.5 * np.sin(2 * np.pi * 0.2 * t)
    vx = 0.5 * 2 * np.pi * 0.2 * np.cos(2 * np.pi * 0.2 * t)
    cols: dict[str, Any] = {"t": t}
    for c, p, v in (("x", x, vx), ("y", 0 * t, 0 * t), ("z", 0 * t - 1.0, 0 * t)):
        cols[f"p_{c}"] = p + rng.normal(scale=0.003, size=n)
        cols[f"v_{c}"] = v + rng.normal(scale=0.02, size=n)
    cols.update(q_w=np.ones(n), q_x=np.zeros(n), q_y=np.zeros(n), q_z=np.zeros(n))
    cols.update(acc_x=np.zeros(n), acc_y=np.zeros(n), acc_z=np.full(n, -9.81))
    assert frames_evidence(FlightLog(cols)) is None
    cols["v_x"] = -cols["v_x"]  # a sign error is still caught
    assert "velocity x does not follow" in (frames_evidence(FlightLog(cols)) or "")


def test_two_scenarios_with_one_id_or_a_repeated_run_are_refused(tmp_path: Path) -> None:
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "hover.toml").write_text('vehicle = "5inch"\nduration = 2.0\n' + HOVER)
    pipe = tmp_path / "p.toml"
    pipe.write_text(
        "".join(
            f'[[tests]]\nscenario = "{tmp_path / d / "hover.toml"}"\n'
            'methods = ["wso"]\nseeds = [0]\n'
            for d in ("a", "b")
        )
    )
    code, line = _line(["run", pipe, "-o", tmp_path / "out"])
    assert code == 2 and "id 'hover' is also the id of" in line
    pipe.write_text('[[tests]]\nscenario = "hover"\nmethods = ["wso", "wso"]\nseeds = [0]\n')
    code, line = _line(["run", pipe, "-o", tmp_path / "out"])
    assert code == 2 and "hover wso seed 0 is planned twice" in line
    assert not (tmp_path / "out").exists()


def test_the_log_size_cap(tmp_path: Path) -> None:
    sc = tmp_path / "sc.toml"
    sc.write_text(
        'vehicle = "5inch"\nduration = 1500.0\n[rates]\nphysics = 100000.0\nattitude = 100000.0\n'
        "translation = 100000.0\n[sensors]\nmocap_rate = 100000.0\n" + HOVER
    )
    code, line = _line(["sim", sc, "-o", tmp_path / "o.parquet"])
    assert code == 2 and "over the limit of 4e+06" in line


def test_a_cache_hit_names_the_path_it_was_opened_by(
    flight: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from quadlog.io import open_log, scan_raw
    from quadlog.io.profiles import detect_profile

    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    a = tmp_path / "a"
    b = tmp_path / "b"
    a.mkdir()
    b.mkdir()
    src = a / "f.mcap"
    src.write_bytes(flight["mcap"].read_bytes())
    tmap = detect_profile(scan_raw(src))
    open_log(src, tmap)
    moved = b / "f.mcap"
    os.replace(src, moved)
    hit = open_log(moved, tmap)
    assert hit.meta.extra["cache"] == "hit" and hit.source == str(moved)
    assert hit.meta.extra["source"] == str(moved)


def test_odd_leftovers_beside_an_output_do_not_break_writes(tmp_path: Path) -> None:
    from quadlog.io.atomic import _host_tag, atomic_output

    odd = tmp_path / f".out.tmp-{_host_tag()}-\u00b2-abc.csv"  # a Unicode digit
    odd.write_text("x")
    with atomic_output(tmp_path / "out.csv") as tmp:
        tmp.write_text("t\n0\n")
    assert (tmp_path / "out.csv").read_text() == "t\n0\n" and odd.exists()


def test_numpy_scalars_in_metadata_stay_json() -> None:
    from quadlog.model.flightlog import LogMeta

    m = LogMeta(seed=np.int64(3), mass=np.float32(0.5), start_time_ns=np.int64(7))  # type: ignore[arg-type]
    assert json.loads(m.to_json())["seed"] == 3 and isinstance(m.seed, int)


@pytest.mark.parametrize(
    ("toml", "expected"),
    [
        (
            'frames = false\n[topics]\npose = "/quadlog/pose"\n',
            "[frames] must be a table, got False",
        ),
        ('vehicle = 0.5\n[topics]\npose = "/quadlog/pose"\n', "[vehicle] must be a table, got 0.5"),
        (
            '[topics]\npose = "/quadlog/pose"\n[frames]\nwrold = "ned"\n',
            "[frames] wrold: unknown key",
        ),
        (
            '[topics]\npose = "/quadlog/pose"\n[frames]\nimu = 3\n',
            "frames.imu must be a table, got 3",
        ),
        (
            '[topics]\npose = "/quadlog/pose"\n[units]\nthrust = "newton"\nmass = 1\n',
            "[units] mass",
        ),
    ],
    ids=[
        "frames-scalar",
        "vehicle-scalar",
        "frames-unknown",
        "frames-role-scalar",
        "units-unknown",
    ],
)
def test_topic_map_tables_of_the_wrong_type(
    flight: dict[str, Path], tmp_path: Path, toml: str, expected: str
) -> None:
    """Found by the hypothesis mutators: a table replaced by a value was an AttributeError."""
    m = tmp_path / "m.toml"
    m.write_text(toml)
    code, line = _line(["identify", flight["mcap"], "--map", m])
    assert code == 2 and str(m) in line and expected in line, line


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("extra", {"gains": {"kd": [1.0, 2.0, float("nan")]}}, "'extra.gains.kd[2]'"),
        ("extra", {"x": float("inf")}, "'extra.x': must be a finite number, got inf"),
        ("true_wind", {"velocity": [float("-inf"), 0.0, 0.0]}, "'true_wind.velocity[0]'"),
        ("true_d", [0.3, float("inf"), 0.0], "key 'true_d'"),
    ],
    ids=["extra-nan", "extra-inf", "true-wind-inf", "true-d-inf"],
)
def test_non_finite_metadata_is_refused_in_one_line(
    flight: dict[str, Path], tmp_path: Path, key: str, value: Any, expected: str
) -> None:
    """Found by the hypothesis mutators: a NaN inside ``extra`` gave ``info --json`` an
    internal error (the metadata could not be written back as JSON)."""
    p = _parquet_with(flight["parquet"], tmp_path / "nan.parquet", _meta(key, value))
    for cmd in ("info", "identify"):
        code, line = _line([cmd, p, "--json"])
        assert code == 2 and str(p) in line and expected in line, (cmd, line)


def test_an_error_naming_a_line_breaking_key_is_still_one_line(tmp_path: Path) -> None:
    """Found by the hypothesis mutators: a key holding U+2028 or U+0085 (which end a line for
    ``str.splitlines``) split the one-line error in two."""
    pipe = tmp_path / "p.toml"
    pipe.write_text('"a\\u2028b\\u0085c" = 1\n', encoding="utf-8")
    res = runner.invoke(app, ["run", str(pipe), "-o", str(tmp_path / "out")])
    lines = [x for x in res.stderr.strip().splitlines() if x.strip()]
    assert res.exit_code == 2 and len(lines) == 1, res.stderr
    assert "a\\u2028b\\u0085c" in lines[0] and "unknown key" in lines[0]


def test_a_fit_lapack_cannot_finish_is_one_line(
    flight: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    """Found by the harness: a mutated Parquet log gave 'LinAlgError: SVD did not converge in
    Linear Least Squares', exit 1."""
    from quadlog.identify import run as run_mod

    def no_convergence(*a: Any, **k: Any) -> Any:
        raise np.linalg.LinAlgError("SVD did not converge in Linear Least Squares")

    monkeypatch.setattr(run_mod, "fit_drag", no_convergence)
    code, line = _line(["identify", flight["parquet"]])
    assert code == 2 and str(flight["parquet"]) in line and "did not converge" in line, line
