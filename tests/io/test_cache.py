"""The ingest cache: content fingerprints, round trips, damaged entries."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from quadlog.io.cache import cache_key, fingerprint, load_cached, store_cached
from quadlog.sim import load_scenario, simulate


@pytest.fixture
def cache_env(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    d = tmp_path / "cache"
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(d))
    return d


def test_fingerprint_follows_content_and_time(tmp_path: Path) -> None:
    a = tmp_path / "a.bin"
    big = os.urandom(5 * 1024 * 1024)
    a.write_bytes(big)
    f0 = fingerprint(a)
    os.utime(a, (0, 0))
    assert fingerprint(a) != f0  # the modification time is part of it (touch: read again)
    f0 = fingerprint(a)
    a.write_bytes(big[:-1] + bytes([big[-1] ^ 1]))  # last byte changed
    assert fingerprint(a) != f0
    a.write_bytes(big + b"x")  # appended
    assert fingerprint(a) != f0
    d = tmp_path / "bag"
    d.mkdir()
    (d / "metadata.yaml").write_text("x")
    g0 = fingerprint(d)
    (d / "part_1.db3").write_bytes(b"abc")
    assert fingerprint(d) != g0


def test_store_and_load_round_trip_and_settings_in_key(cache_env: Path, tmp_path: Path) -> None:
    log = simulate(load_scenario("hover"), "baseline", seed=0, duration=1.0).log
    src = tmp_path / "x.mcap"
    src.write_bytes(b"\x89MCAP0\r\n" + b"0" * 100)
    k1 = cache_key(src, {"mass": 1.0})
    k2 = cache_key(src, {"mass": 2.0})
    assert k1 != k2
    assert load_cached(k1) is None
    store_cached(k1, log)
    back = load_cached(k1)
    assert back is not None and back.equals(log)
    names = sorted(p.name for p in cache_env.iterdir())
    assert names == [f"{k1}.arrow", f"{k1}.arrow.xxh3"]  # the entry and its checksum only
    (cache_env / f"{k1}.arrow").write_bytes(b"garbage")
    assert load_cached(k1) is None  # a damaged entry is dropped, not an error
    assert not (cache_env / f"{k1}.arrow").exists()
