"""A user's data is never lost, nothing is written outside where told, no stale or forged
result is served (the hardening issue's items 1-3). Each test here fails on the code before
that fix: ``-o`` onto an input overwrote it with exit 0, a scenario id ``../..`` wrote outside
``-o DIR``, a changed scenario file left a study "up to date", the cache trusted sampled blocks
and its own entries, and quadlog's MCAP attachment was restored without its CRC.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner, Result

from quadlog.cli import app
from quadlog.io import read_log, scan_raw, write_log
from quadlog.io.atomic import atomic_output, clean_stale_temporaries
from quadlog.io.cache import cache_key, fingerprint, load_cached, store_cached
from quadlog.io.errors import LogReadError
from quadlog.io.ingest import open_log
from quadlog.io.profiles import detect_profile
from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate
from tests.paths import SHARED_DATA

runner = CliRunner()
DATA = SHARED_DATA


def _run(*args: str | Path) -> Result:
    return runner.invoke(app, [str(a) for a in args])


def _sha(p: Path) -> str:
    if p.is_dir():
        return hashlib.sha256(
            b"".join(f.read_bytes() for f in sorted(p.rglob("*")) if f.is_file())
        ).hexdigest()
    return hashlib.sha256(p.read_bytes()).hexdigest()


def _last_line(res: Result) -> str:
    lines = [x for x in res.output.strip().splitlines() if x.strip()]
    return lines[-1] if lines else ""


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A short simulated flight with rotor drag and wind, as Parquet (the log a user has)."""
    d = tmp_path_factory.mktemp("flight")
    log = simulate(load_scenario("excitation-wind"), "wso", seed=0, duration=6.0).log
    p = d / "v.parquet"
    write_log(log, p)
    return p


# -- 1. an output over its own input -----------------------------------------------------------
@pytest.mark.parametrize(
    "cmd",
    [
        ["identify", "{log}", "-o", "{log}"],
        ["report", "{log}", "-o", "{log}"],
        ["replay", "{log}", "--d", "0.3,0.3,0", "--preset", "5inch", "-o", "{log}"],
        ["batch", "identify", "{log}", "-o", "{log}"],
        ["view", "{log}", "--save", "{log}"],
    ],
    ids=["identify", "report", "replay", "batch", "view"],
)
def test_output_onto_the_input_is_refused_and_the_input_kept(
    flight: Path, tmp_path: Path, cmd: list[str]
) -> None:
    log = tmp_path / flight.name
    shutil.copy(flight, log)
    before = _sha(log)
    res = _run(*(a.format(log=log) for a in cmd))
    assert res.exit_code == 2, res.output
    assert _sha(log) == before
    line = _last_line(res)
    assert str(log) in line and "refusing to overwrite an input" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == [log.name]  # not even a temporary


def test_output_through_a_link_or_inside_a_bag_directory_is_refused(
    flight: Path, tmp_path: Path
) -> None:
    log = tmp_path / "v.parquet"
    shutil.copy(flight, log)
    before = _sha(log)
    (tmp_path / "hard.parquet").hardlink_to(log)
    (tmp_path / "soft.parquet").symlink_to(log)
    for alias in ("hard.parquet", "soft.parquet"):
        res = _run("identify", log, "-o", tmp_path / alias)
        assert res.exit_code == 2, res.output
        assert "refusing to overwrite an input" in _last_line(res)
    assert _sha(log) == before
    # a rosbag2 directory: nothing may be written inside it
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {}\n")
    from quadlog.errors import OutputError
    from quadlog.io.atomic import check_output_path

    with pytest.raises(OutputError, match="inside the input directory"):
        check_output_path(bag / "drag.toml", [bag])


def test_sim_refuses_to_write_over_its_scenario_file(tmp_path: Path) -> None:
    sc = tmp_path / "mine.toml"
    sc.write_text(load_scenario("hover").toml_text)
    before = _sha(sc)
    res = _run("sim", sc, "-o", sc.with_suffix(".toml"), "--duration", "1")
    assert res.exit_code == 2
    assert _sha(sc) == before


def test_batch_output_matched_by_its_own_glob_is_refused(flight: Path, tmp_path: Path) -> None:
    d = tmp_path / "flights"
    d.mkdir()
    shutil.copy(flight, d / "a.parquet")
    fleet = d / "fleet.parquet"
    shutil.copy(flight, fleet)  # an earlier table, now matched by "*.parquet"
    before = _sha(fleet)
    res = _run("batch", "identify", str(d / "*.parquet"), "-o", fleet)
    assert res.exit_code == 2
    assert _sha(fleet) == before and "refusing to overwrite an input" in _last_line(res)


# -- 2. writes outside -o DIR ------------------------------------------------------------------
@pytest.mark.parametrize("bad_id", ["../../../ESCAPED", "/tmp/quadlog-ESCAPED-abs", ".hidden", ""])
def test_a_scenario_id_cannot_name_a_path(tmp_path: Path, bad_id: str) -> None:
    base = tmp_path / "work"
    base.mkdir()
    text = load_scenario("hover").toml_text
    sc = base / "sc.toml"
    sc.write_text(f"id = {json.dumps(bad_id)}\n" + text.replace('id = "hover"', ""))
    pipe = base / "p.toml"
    pipe.write_text(f'[[tests]]\nscenario = "{sc}"\nmethods = ["wso"]\nseeds = [0]\n')
    out = base / "out"
    res = _run("run", pipe, "-o", out)
    assert res.exit_code == 2, res.output
    assert "'id'" in _last_line(res)
    # nothing anywhere but the two inputs (and no output directory at all)
    assert sorted(p.name for p in base.iterdir()) == ["p.toml", "sc.toml"]
    assert not (tmp_path / "ESCAPED").exists() and not Path("/tmp/quadlog-ESCAPED-abs").exists()


def test_run_refuses_inputs_inside_the_directories_it_writes(flight: Path, tmp_path: Path) -> None:
    out = tmp_path / "study"
    (out / "logs").mkdir(parents=True)
    mine = out / "logs" / "mine.parquet"
    shutil.copy(flight, mine)
    pipe = tmp_path / "p.toml"
    pipe.write_text(f'[logs]\npaths = ["{mine}"]\n')
    before = _sha(mine)
    res = _run("run", pipe, "-o", out)
    assert res.exit_code == 2
    assert str(mine) in _last_line(res) and "which this run writes" in _last_line(res)
    assert _sha(mine) == before


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("methods", '"wso"', "must be a list of method ids"),
        ("methods", '["w$o"]', "unknown method 'w$o'"),
        ("seeds", "[1.7]", "must be a list of whole numbers"),
    ],
)
def test_pipeline_tests_values_are_checked_before_any_stage(
    tmp_path: Path, field: str, value: str, message: str
) -> None:
    other = {"methods": '["wso"]', "seeds": "[0]"}
    other[field] = value
    pipe = tmp_path / "p.toml"
    pipe.write_text(
        '[[tests]]\nscenario = "hover"\n' + "".join(f"{k} = {v}\n" for k, v in other.items())
    )
    res = _run("run", pipe, "-o", tmp_path / "out")
    assert res.exit_code == 2
    assert message in _last_line(res) and f"tests[0] {field}" in _last_line(res)
    assert not (tmp_path / "out").exists()


def test_a_killed_writers_temporary_is_cleaned_by_the_next_write(tmp_path: Path) -> None:
    target = tmp_path / "big.mcap"
    # a writer killed by SIGKILL mid-write: its temporary stays behind
    code = (
        "import os, sys\n"
        "from quadlog.io.atomic import atomic_output\n"
        f"with atomic_output({str(target)!r}) as tmp:\n"
        "    tmp.write_bytes(b'half')\n"
        "    os.kill(os.getpid(), 9)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=False)
    left = [p for p in tmp_path.iterdir() if p.name.startswith(".big.tmp-")]
    assert len(left) == 1 and not target.exists()
    # a temporary of a writer that is still running (this process) is not touched
    with atomic_output(target) as mine:
        mine.write_bytes(b"x")
        assert clean_stale_temporaries(target) == []
        assert mine.exists()
    assert target.read_bytes() == b"x"
    assert [p.name for p in tmp_path.iterdir()] == ["big.mcap"]


# -- 3. stale and forged results ---------------------------------------------------------------
def _short_hover(duration: float) -> str:
    text = load_scenario("hover").toml_text
    assert "duration = 40.0" in text and "metric_start = 20.0" in text
    return text.replace("duration = 40.0", f"duration = {duration}").replace(
        "metric_start = 20.0", "metric_start = 0.5"
    )


STUDY = """
[[tests]]
scenario = "{sc}"
methods = ["drag_utilization"]
seeds = [0]
"""


def test_a_changed_scenario_file_reruns_its_stage(tmp_path: Path) -> None:
    from quadlog.pipeline import run_pipeline

    sc = tmp_path / "sc.toml"
    sc.write_text(_short_hover(2.0))
    pipe = tmp_path / "p.toml"
    pipe.write_text(STUDY.format(sc=sc))
    out = tmp_path / "out"
    s1 = run_pipeline(pipe, out)
    assert "tests" in s1["ran"]
    logf = next((out / "logs").rglob("*.parquet"))
    assert read_log(logf).duration == pytest.approx(2.0, abs=0.02)
    assert run_pipeline(pipe, out)["ran"] == []  # unchanged: nothing to do
    sc.write_text(sc.read_text().replace("duration = 2.0", "duration = 3.0"))
    s3 = run_pipeline(pipe, out)
    assert "tests" in s3["ran"] and "outputs" in s3["ran"]
    assert read_log(logf).duration == pytest.approx(3.0, abs=0.02)


def test_a_changed_vehicle_file_reruns_its_stage(tmp_path: Path) -> None:
    from quadlog.pipeline import run_pipeline

    veh_src = Path(load_scenario("hover").vehicle.source)
    veh = tmp_path / "myquad.toml"
    veh.write_text(veh_src.read_text())
    sc = tmp_path / "sc.toml"
    sc.write_text(_short_hover(1.0).replace('vehicle = "5inch"', f'vehicle = "{veh}"'))
    pipe = tmp_path / "p.toml"
    pipe.write_text(STUDY.format(sc=sc))
    out = tmp_path / "out"
    run_pipeline(pipe, out)
    assert run_pipeline(pipe, out)["ran"] == []
    veh.write_text(veh.read_text() + "\n# a comment changes the file\n")
    assert "tests" in run_pipeline(pipe, out)["ran"]


def test_fingerprint_reads_every_byte_and_the_time(tmp_path: Path) -> None:
    a = tmp_path / "a.bin"
    big = os.urandom(8 * 1024 * 1024)
    a.write_bytes(big)
    st = a.stat()
    f0 = fingerprint(a)
    # zero 313,873 bytes in the middle, outside the blocks the old sampler read; keep size and
    # modification time
    mid = bytearray(big)
    mid[3_000_000 : 3_000_000 + 313_873] = bytes(313_873)
    a.write_bytes(bytes(mid))
    os.utime(a, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert a.stat().st_size == st.st_size and a.stat().st_mtime_ns == st.st_mtime_ns
    f1 = fingerprint(a)
    assert f1 != f0
    os.utime(a, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))  # touch
    assert fingerprint(a) != f1


def _hover_bag(tmp_path: Path) -> tuple[Path, FlightLog]:
    log = simulate(load_scenario("hover"), "baseline", seed=0, duration=2.0).log
    p = tmp_path / "h.mcap"
    write_log(log, p)
    return p, log


def test_forged_cache_entries_are_not_served(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import pyarrow as pa

    cache = tmp_path / "cache"
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(cache))
    p, _ = _hover_bag(tmp_path)
    # read through its profile and the aligner (quadlog's own exact restore is never cached)
    tmap = detect_profile(scan_raw(p))
    first = open_log(p, tmap)
    entries = list(cache.glob("*.arrow"))
    assert len(entries) == 1 and (cache / (entries[0].name + ".xxh3")).is_file()
    again = open_log(p, tmap)
    assert again.meta.extra.get("cache") == "hit" and np.array_equal(again["acc_x"], first["acc_x"])
    for forge in ("x3", "nan"):
        table = pa.ipc.open_file(pa.memory_map(str(entries[0]))).read_all()
        cols = {n: table[n].to_numpy().copy() for n in table.column_names}
        if forge == "x3":
            cols["acc_x"] = cols["acc_x"] * 3.0
        else:
            cols["acc_x"][5] = np.nan
        forged = pa.Table.from_pydict(cols).replace_schema_metadata(table.schema.metadata)
        with pa.OSFile(str(entries[0]), "wb") as sink, pa.ipc.new_file(sink, forged.schema) as w:
            w.write_table(forged)
        back = open_log(p, tmap)
        assert back.meta.extra.get("cache") != "hit"
        assert np.array_equal(back["acc_x"], first["acc_x"])


def test_cache_entry_without_its_checksum_is_dropped(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "c"))
    log = simulate(load_scenario("hover"), "baseline", seed=0, duration=1.0).log
    src = tmp_path / "x.bin"
    src.write_bytes(b"0" * 100)
    k = cache_key(src, {})
    store_cached(k, log)
    assert load_cached(k) is not None
    (tmp_path / "c" / f"{k}.arrow.xxh3").unlink()
    assert load_cached(k) is None and not (tmp_path / "c" / f"{k}.arrow").exists()


def _attachment_span(p: Path) -> tuple[int, int]:
    from mcap.reader import make_reader

    with p.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None  # quadlog's MCAP files end with a summary section
    (idx,) = [a for a in summary.attachment_indexes if a.name == "flightlog.parquet"]
    return idx.offset, idx.length


def test_mcap_attachment_bit_flips_never_return_changed_data(tmp_path: Path) -> None:
    p, log = _hover_bag(tmp_path)
    off, length = _attachment_span(p)
    raw = p.read_bytes()
    rng = np.random.default_rng(7)
    positions = rng.integers(off + 9, off + length, 40)  # anywhere after opcode and length
    for i, pos in enumerate(positions):
        b = bytearray(raw)
        b[pos] ^= 1 << int(rng.integers(0, 8))
        q = tmp_path / f"flip{i}.mcap"
        q.write_bytes(bytes(b))
        # the CRC covers every byte of the record after its length: each flip is caught
        with pytest.raises(LogReadError, match=r"attachment 'flightlog\.parquet'") as info:
            read_log(q)
        assert str(q) in str(info.value)
    assert read_log(p).equals(log)


def test_mcap_chunk_damage_is_an_error_not_data(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    p, _ = _hover_bag(tmp_path)
    with p.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None  # quadlog's MCAP files end with a summary section
    chunks = summary.chunk_indexes
    assert chunks
    raw = bytearray(p.read_bytes())
    ci = chunks[0]
    if ci.compression == "":
        # an uncompressed chunk: change one byte of its records, the CRC must catch it
        raw[ci.chunk_start_offset + ci.chunk_length - 10] ^= 0x40
    else:
        raw[ci.chunk_start_offset + ci.chunk_length // 2] ^= 0x40
    q = tmp_path / "chunk.mcap"
    q.write_bytes(bytes(raw))
    from quadlog.io import flightlog_from_ros_topics

    with pytest.raises(LogReadError):
        flightlog_from_ros_topics(q)
    res = _run("info", q)
    assert res.exit_code in (0, 2)  # info reads the summary only; never a traceback
    assert "Traceback" not in res.output


@pytest.mark.data
def test_zeroed_ulog_copy_gives_the_fresh_answer(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    src = DATA / "ulog" / "fsyrh_octo_log61.ulg"
    if not src.is_file():
        pytest.skip(f"{src} is absent (../shared/data is not on this machine)")
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))
    log = tmp_path / "log61.ulg"
    shutil.copy2(src, log)
    st = log.stat()
    res = _run("identify", log, "--json")
    assert res.exit_code == 0, res.output
    b = bytearray(log.read_bytes())
    start = len(b) // 3
    b[start : start + 313_873] = bytes(313_873)
    log.write_bytes(bytes(b))
    os.utime(log, ns=(st.st_atime_ns, st.st_mtime_ns))
    cached = _run("identify", log, "--json")
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "fresh"))
    fresh = _run("identify", log, "--json")
    assert cached.exit_code == fresh.exit_code
    if fresh.exit_code == 0:
        assert json.loads(cached.stdout)["d"] == json.loads(fresh.stdout)["d"]
        assert json.loads(cached.stdout)["n_samples"] == json.loads(fresh.stdout)["n_samples"]
    else:
        assert _last_line(cached) == _last_line(fresh)
