"""Caches that cannot be planted: the compile cache's fallback folder and the log cache are
used only as folders the user owns with mode 0700 (lstat: owner, mode, not a symlink)."""

from __future__ import annotations

import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from quadlog._private_dir import private_dir
from quadlog.io.cache import cache_key, load_cached, store_cached
from quadlog.sim import load_scenario, simulate
from tests.paths import REPO

pytestmark = pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX owners and modes")
ROOT = hasattr(os, "getuid") and os.getuid() == 0
OTHER_UID = 65534  # nobody


def _mode(p: Path) -> int:
    return stat.S_IMODE(os.lstat(p).st_mode)


def _planted(kind: str, where: Path) -> Path:
    """A folder another local user made or can write into (``kind``), at ``where``."""
    if kind == "symlink":
        real = where.parent / f"{where.name}-real"
        real.mkdir(mode=0o700)
        where.symlink_to(real, target_is_directory=True)
    elif kind == "writable":
        where.mkdir()
        where.chmod(0o777)
    elif kind == "group-writable":
        where.mkdir()
        where.chmod(0o770)
    elif kind == "other-owner":
        if not ROOT:
            pytest.skip("making a folder of another user needs root")
        where.mkdir(mode=0o700)
        os.chown(where, OTHER_UID, OTHER_UID)
    elif kind == "file":
        where.write_bytes(b"")
    return where


PLANTED = ["symlink", "writable", "group-writable", "other-owner", "file"]


def test_an_absent_folder_is_made_0700_and_a_readable_one_of_the_user_tightened(
    tmp_path: Path,
) -> None:
    made = tmp_path / "a" / "b"
    assert private_dir(made) and _mode(made) == 0o700
    assert not private_dir(tmp_path / "absent", create=False)
    assert not (tmp_path / "absent").exists()
    readable = tmp_path / "readable"
    readable.mkdir()
    readable.chmod(0o755)  # nobody else could write into it: kept, made private
    assert private_dir(readable) and _mode(readable) == 0o700


@pytest.mark.parametrize("kind", PLANTED)
def test_a_folder_others_made_or_can_write_is_not_used(kind: str, tmp_path: Path) -> None:
    where = _planted(kind, tmp_path / "cache")
    before = os.lstat(where)
    assert not private_dir(where)
    after = os.lstat(where)
    assert (after.st_mode, after.st_uid) == (before.st_mode, before.st_uid)  # left as found


@pytest.mark.parametrize("kind", PLANTED)
def test_a_log_cache_entry_planted_in_such_a_folder_is_not_loaded(
    kind: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = simulate(load_scenario("hover"), "wso", seed=0, duration=1.0).log
    src = tmp_path / "log.bin"
    src.write_bytes(b"the log a key is made for")
    key = cache_key(src, {})
    own = tmp_path / "own"
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(own))
    store_cached(key, log)
    hit = load_cached(key)
    assert hit is not None and hit.equals(log)  # the control: a private folder is used
    assert _mode(own) == 0o700

    planted = _planted(kind, tmp_path / "planted")
    if kind != "file":
        target = planted.resolve()
        if kind == "other-owner":
            os.chown(target, 0, 0)  # to copy the entry in, then back to the other user
        for f in own.iterdir():
            shutil.copy2(f, target / f.name)
        if kind == "other-owner":
            os.chown(target, OTHER_UID, OTHER_UID)
    monkeypatch.setenv("QUADLOG_CACHE_DIR", str(planted))
    assert load_cached(key) is None
    store_cached(key, log)  # nothing written there either
    if kind != "file":
        assert sorted(f.name for f in planted.resolve().iterdir()) == sorted(
            f.name for f in own.iterdir()
        )


_PROBE = textwrap.dedent(
    """
    import os, sys
    real = os.access
    # the package folder and ~/.cache not writable (an installed package, a read-only HOME)
    os.access = lambda p, m, **k: False if m & os.W_OK else real(p, m, **k)
    import quadlog.core.jit as jit
    os.access = real
    from quadlog.core.laws import lambda_times
    import numpy as np
    lambda_times(1.0, np.eye(3).ravel(), np.ones(3), np.ones(3))
    print(jit.CACHE, os.environ.get("NUMBA_CACHE_DIR", ""))
    """
)


def _probe(tmp: Path) -> list[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "XDG_"))}
    env |= {"TMPDIR": str(tmp), "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_the_compile_cache_falls_back_to_a_private_folder_it_makes(tmp_path: Path) -> None:
    """With the package folder and ~/.cache read-only, numba's cache goes to
    ``$TMPDIR/quadlog-numba-<uid>``: made 0700 and used when absent."""
    fallback = tmp_path / f"quadlog-numba-{os.getuid()}"
    assert _probe(tmp_path) == ["True", str(fallback)]
    assert _mode(fallback) == 0o700
    assert any(f.suffix == ".nbi" for f in fallback.rglob("*"))  # numba's index files


@pytest.mark.parametrize("kind", ["writable", "other-owner", "symlink"])
def test_a_compile_cache_fallback_others_planted_is_not_used(kind: str, tmp_path: Path) -> None:
    """When another user planted ``$TMPDIR/quadlog-numba-<uid>`` (or can write into it), it is
    not used at all: no disk cache, and nothing is written or read there (the folder it makes
    when absent: the test above, once, not once per kind)."""
    planted = _planted(kind, tmp_path / f"quadlog-numba-{os.getuid()}")
    assert _probe(tmp_path) == ["False"]  # no disk cache: compiled in memory
    assert not any(planted.resolve().rglob("*"))
