"""Atomic output: nothing half-written, clear errors for unwritable paths."""

from __future__ import annotations

import os
import pickle
from collections.abc import Callable
from pathlib import Path

import pytest

import quadlog.io.profiles.quadlog as ros_module
from quadlog.errors import OutputError
from quadlog.io import atomic_output, write_bag, write_csv, write_log, write_mcap, write_parquet
from quadlog.model.flightlog import FlightLog

MakeLog = Callable[..., FlightLog]
WRITERS = [write_mcap, write_bag, write_parquet, write_csv]
SUFFIX = {write_mcap: ".mcap", write_bag: ".bag", write_parquet: ".parquet", write_csv: ".csv"}


def test_success_replaces_target_via_hidden_temp(tmp_path: Path) -> None:
    target = tmp_path / "out.mcap"
    target.write_text("old")
    with atomic_output(target) as tmp:
        assert tmp.parent == tmp_path
        assert tmp.name.startswith(".out.tmp-")
        assert tmp.suffix == ".mcap"
        assert not tmp.exists()  # writers such as rosbags refuse to overwrite
        tmp.write_text("new")
        assert target.read_text() == "old"
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]


def test_exception_removes_temp_and_keeps_target(tmp_path: Path) -> None:
    target = tmp_path / "out.csv"
    target.write_text("old")
    seen: list[Path] = []

    def write_then_fail() -> None:
        with atomic_output(target) as tmp:
            tmp.write_text("partial")
            seen.append(tmp)
            raise RuntimeError("boom")

    with pytest.raises(RuntimeError, match="boom"):
        write_then_fail()
    assert seen
    assert not seen[0].exists()
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.csv"]


@pytest.mark.parametrize("writer", WRITERS, ids=lambda w: w.__name__)
def test_missing_directory(tmp_path: Path, make_log: MakeLog, writer: Callable[..., None]) -> None:
    target = tmp_path / "no" / "such" / f"out{SUFFIX[writer]}"
    with pytest.raises(OutputError) as exc:
        writer(make_log(n=5), target)
    assert "directory does not exist" in str(exc.value)
    assert exc.value.path == str(target)
    assert not (tmp_path / "no").exists()
    assert list(tmp_path.iterdir()) == []


def test_target_is_a_directory(tmp_path: Path, make_log: MakeLog) -> None:
    target = tmp_path / "taken.parquet"
    target.mkdir()
    with pytest.raises(OutputError, match="directory"):
        write_parquet(make_log(n=5), target)


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores permissions")
def test_read_only_directory(tmp_path: Path, make_log: MakeLog) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        with pytest.raises(OutputError, match="permission denied"):
            write_csv(make_log(n=5), ro / "x.csv")
    finally:
        ro.chmod(0o700)


def test_unwritable_directory_is_reported(
    tmp_path: Path, make_log: MakeLog, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("quadlog.io.atomic.os.access", lambda *_: False)
    with pytest.raises(OutputError, match="permission denied"):
        write_mcap(make_log(n=5), tmp_path / "x.mcap")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("writer", [write_mcap, write_bag], ids=lambda w: w.__name__)
def test_serializer_failure_leaves_nothing(
    tmp_path: Path, make_log: MakeLog, writer: Callable[..., None], monkeypatch: pytest.MonkeyPatch
) -> None:
    def fail(*_: object) -> bytes:
        raise RuntimeError("serializer exploded")

    monkeypatch.setattr(ros_module.Messages, "serialize", fail)
    with pytest.raises(RuntimeError, match="exploded"):
        writer(make_log(n=20), tmp_path / f"out{SUFFIX[writer]}")
    assert list(tmp_path.iterdir()) == []


def test_failure_mid_mcap_write_leaves_no_file(
    tmp_path: Path, make_log: MakeLog, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mcap.writer import Writer

    seen: list[Path] = []

    def fail(self: Writer, *args: object, **kwargs: object) -> None:
        seen.extend(tmp_path.iterdir())  # the temporary file exists and has data by now
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Writer, "add_attachment", fail)
    target = tmp_path / "out.mcap"
    target.write_bytes(b"previous content")
    with pytest.raises(OSError, match="no space left"):
        write_mcap(make_log(n=50), target)
    assert [p.name for p in seen if p.name.startswith(".out.tmp-")]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]
    assert target.read_bytes() == b"previous content"


def test_failure_mid_bag_write_leaves_no_file(
    tmp_path: Path, make_log: MakeLog, monkeypatch: pytest.MonkeyPatch
) -> None:
    from rosbags.rosbag1 import Writer

    original = Writer.write
    calls = {"n": 0}

    def flaky(self: Writer, *args: object, **kwargs: object) -> None:
        calls["n"] += 1
        if calls["n"] > 100:
            raise OSError(5, "Input/output error")
        original(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Writer, "write", flaky)
    with pytest.raises(OSError, match="Input/output"):
        write_bag(make_log(n=50), tmp_path / "out.bag")
    assert list(tmp_path.iterdir()) == []


def test_unknown_suffix(tmp_path: Path, make_log: MakeLog) -> None:
    target = tmp_path / "out.xyz"
    with pytest.raises(OutputError) as exc:
        write_log(make_log(n=5), target)
    assert "unknown output format '.xyz'; use .mcap, .bag, .parquet or .csv" in str(exc.value)
    with pytest.raises(OutputError, match="no format suffix"):
        write_log(make_log(n=5), tmp_path / "noext")
    assert list(tmp_path.iterdir()) == []


def test_output_error_pickles() -> None:
    err = OutputError("/a/b.mcap", "directory does not exist")
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == str(err)


def test_a_write_with_no_room_is_one_output_error_naming_the_file(tmp_path: Path) -> None:
    import errno

    from quadlog.errors import OutputError
    from quadlog.io.atomic import atomic_output

    target = tmp_path / "x.parquet"
    target.write_text("old")
    for code, words in ((errno.ENOSPC, "no space left"), (errno.EFBIG, "file-size limit")):
        def cut(code: int = code) -> None:
            with atomic_output(target) as tmp:
                tmp.write_text("partial")
                raise OSError(code, "cut")

        with pytest.raises(OutputError) as info:
            cut()
        assert str(target) in str(info.value) and words in str(info.value)
        assert target.read_text() == "old" and list(tmp_path.glob(".*")) == []
    def refused() -> None:
        with atomic_output(target):
            raise PermissionError(errno.EACCES, "no")

    with pytest.raises(PermissionError):  # not about room: the error as it was
        refused()
