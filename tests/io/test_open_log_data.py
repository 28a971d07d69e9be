"""open_log end to end: the project's own ROS files and the real Blackbird flights."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from quadlog.conventions import G
from quadlog.core.rotations import quat_to_rot
from quadlog.io import scan_raw, write_bag, write_mcap
from quadlog.io.errors import LogReadError
from quadlog.io.ingest import open_log
from quadlog.io.profiles import detect_profile, load_map
from quadlog.model.flightlog import FlightLog
from quadlog.sim import load_scenario, simulate
from tests.paths import REPO

ROOT = REPO
DATA = ROOT.parent / "shared" / "data"
BLACKBIRD = DATA / "flights" / "blackbird" / "mcap"
needs_data = pytest.mark.data  # skipped without ../shared/data (conftest.py)


@pytest.fixture(autouse=True)
def _private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(tmp_path / "cache"))


@pytest.fixture(scope="module")
def simlog() -> FlightLog:
    return simulate(load_scenario("test3"), "wso", seed=5, duration=3.0).log


@pytest.mark.parametrize("writer", [write_mcap, write_bag], ids=["mcap", "ros1bag"])
def test_ros_round_trip_gives_the_ned_log(
    simlog: FlightLog, tmp_path: Path, writer: Callable[[FlightLog, Path], None]
) -> None:
    suffix = ".mcap" if writer is write_mcap else ".bag"
    path = tmp_path / f"f{suffix}"
    writer(simlog, path)
    # the exact restore (what open_log gives) and reading the topics through the profile and
    # the aligner give the same flight where they overlap
    exact = open_log(path, cache=False)
    assert exact.meta.to_dict() == simlog.meta.to_dict()
    lg = open_log(path, detect_profile(scan_raw(path)), cache=False)
    assert lg.meta.extra["profile"] == "quadlog-sim"
    assert len(lg) == len(simlog)
    np.testing.assert_allclose(lg.t, simlog.t, atol=1e-9)
    for c in ("p", "v", "omega", "acc", "p_d", "v_d", "a_d", "wind"):
        np.testing.assert_allclose(lg.vec(c), simlog.vec(c), atol=1e-9, err_msg=c)
    np.testing.assert_allclose(lg.q, simlog.q * np.sign(simlog.q[:, :1]), atol=1e-9)
    np.testing.assert_allclose(lg["thrust"], simlog["thrust"], atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (lg["yaw_d"] - simlog["yaw_d"]))), 0, atol=1e-9)
    for i in range(1, 5):
        np.testing.assert_allclose(lg[f"rotor_speed_{i}"], simlog[f"rotor_speed_{i}"], atol=1e-9)


def test_reopen_comes_from_the_cache(simlog: FlightLog, tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    write_mcap(simlog, path)
    tmap = detect_profile(scan_raw(path))  # through the profile: an exact restore is not cached
    a = open_log(path, tmap)
    b = open_log(path, tmap)
    assert b.meta.extra.get("cache") == "hit"
    for c in a.columns:
        np.testing.assert_array_equal(a[c], b[c])


def test_missing_topic_in_a_map_is_named(simlog: FlightLog, tmp_path: Path) -> None:
    path = tmp_path / "f.mcap"
    write_mcap(simlog, path)
    m = tmp_path / "m.toml"
    m.write_text('[topics]\npose = "/quadlog/pose"\nimu = "/drone/imu"\n')
    with pytest.raises(
        LogReadError, match=r"'/drone/imu' \(imu\) not in the log; topics: .*/quadlog/imu"
    ):
        open_log(path, load_map(m), cache=False)


@needs_data
@pytest.mark.parametrize("split", ["train", "val", "test"])
def test_blackbird_frames_and_units(split: str) -> None:
    path = BLACKBIRD / f"clover_yawForward_5p0_{split}_zstd"
    tmap = load_map(ROOT / "datasets" / "maps" / "blackbird.toml")
    lg = open_log(path, tmap, cache=False)
    n_expected = {"train": 9100, "val": 3000, "test": 3000}[split]
    assert len(lg) == n_expected
    # the velocity topic is world-frame: it matches the derivative of position
    dv = np.gradient(lg.p, lg.t, axis=0)
    assert np.median(np.linalg.norm(dv - lg.v, axis=1)) < 0.1
    assert 4.5 < np.max(np.linalg.norm(lg.v, axis=1)) < 5.5  # manifest: up to 5.1 m/s
    # body z-down: the accelerometer reads about -thrust/m along body z ...
    assert np.median(lg["acc_z"] + lg["thrust"] / 0.915) == pytest.approx(0.0, abs=0.5)
    # ... and R acc + g e3 is the world acceleration, which averages to about zero
    a_world = np.einsum("nij,nj->ni", quat_to_rot(lg.q), lg.vec("acc")) + np.array([0, 0, G])
    assert np.all(np.abs(a_world.mean(axis=0)) < 0.5)
    assert np.median(lg["thrust"]) == pytest.approx(0.915 * G, rel=0.15)
