"""Shared fixtures, and one thread for BLAS in the tests (set before numpy is first imported)."""

from __future__ import annotations

import os

# OpenBLAS runs a dot product or lstsq over a few thousand samples on every core, and its threads
# busy-wait for work: on a loaded machine (2 cores, load 8-10) that made tests/identify's model
# selection 5.5 s of CPU and 27 s of wall instead of 1.0 s and 7 s. The tests assert numbers,
# never speed (their tolerances hold for any summation order); children inherit it. A value
# already set wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from collections.abc import Callable, Iterator  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import typer  # noqa: E402
import typer.main  # noqa: E402
import typer.testing  # noqa: E402
from typer._click import Command  # noqa: E402  (typer vendors click: its Command)

from quadlog.model.flightlog import FlightLog, LogMeta  # noqa: E402
from tests.children import QuadlogServer  # noqa: E402
from tests.paths import SHARED_DATA  # noqa: E402

_QUADLOG_COMMAND: list[Command] = []


def _command_once(typer_instance: typer.Typer) -> Command:
    """The click command of quadlog's CLI, built once per run.

    ``CliRunner.invoke`` rebuilds the command tree from every command's signature on each call
    (typer's ``get_command``: 14 ms at load 10, over a thousand calls in the default run).
    quadlog's ``app`` is never changed after import, and a click command is made to be invoked
    any number of times (each call gets its own context); any other Typer app is built as
    before, on every call.
    """
    from quadlog.cli import app

    if typer_instance is not app:
        return typer.main.get_command(typer_instance)
    if not _QUADLOG_COMMAND:
        _QUADLOG_COMMAND.append(typer.main.get_command(app))
    return _QUADLOG_COMMAND[0]


typer.testing._get_command = _command_once  # type: ignore[attr-defined]


def pytest_runtest_setup(item: pytest.Item) -> None:
    """A test marked ``data`` needs ``../shared/data`` (real third-party logs, not shipped):
    skipped, saying so, where that folder is absent (as on a user's machine)."""
    if item.get_closest_marker("data") is not None and not SHARED_DATA.is_dir():
        pytest.skip(f"{SHARED_DATA} is absent (real third-party logs are not shipped)")


SCENARIO_TOML = '# test scenario\n[vehicle]\nname = "5-inch"\nmass = 0.75  # kg, "assumed"\n'


def synthetic_log(n: int = 500, seed: int = 0) -> FlightLog:
    """A random but valid, fully populated FlightLog at ~100 Hz (jittered time base).

    Attitudes are arbitrary (any quaternion, either sign), yaw_d spans several turns, and an
    extra column holds awkward floats (subnormal, huge, negative zero, many digits).
    """
    rng = np.random.default_rng(seed)
    cols: dict[str, np.ndarray] = {"t": np.cumsum(rng.uniform(0.009, 0.011, n)) - 0.01}
    cols["t"][0] = 0.0

    def vec(prefix: str, scale: float, names: str = "xyz") -> None:
        for s in names:
            cols[f"{prefix}_{s}"] = rng.normal(scale=scale, size=n)

    def quat(prefix: str) -> None:
        q = rng.normal(size=(n, 4))
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        for i, s in enumerate("wxyz"):
            cols[f"{prefix}_{s}"] = q[:, i]

    vec("p", 5.0)
    vec("v", 3.0)
    quat("q")
    vec("omega", 2.0)
    vec("acc", 9.0)
    cols["thrust"] = rng.uniform(0.0, 25.0, n)
    for i in range(4):
        cols[f"rotor_speed_{i + 1}"] = rng.uniform(500.0, 3000.0, n)
    vec("p_d", 5.0)
    vec("v_d", 3.0)
    vec("a_d", 2.0)
    cols["yaw_d"] = rng.uniform(-10.0, 10.0, n)
    vec("wind", 2.0)
    vec("p_true", 5.0)
    vec("v_true", 3.0)
    quat("q_true")
    vec("f_des", 8.0)
    vec("v_w_hat", 2.0)
    vec("dist_hat", 1.0)
    vec("d_hat", 0.3, "123")
    vec("obs", 1.0, "123")
    odd = rng.normal(size=n) * 10.0 ** rng.integers(-300, 300, n)
    odd[:4] = [5e-324, -0.0, 1.7976931348623157e308, 0.1 + 0.2]
    cols["custom_signal"] = odd
    meta = LogMeta(
        vehicle="5-inch",
        mass=0.75,
        method="wso",
        scenario="test3_fan_wind",
        seed=seed,
        true_d=[0.28, 0.26, 0.0],
        true_wind={"kind": "constant", "v": [1.5, -0.5, 0.0], "gust": None},
        start_time_ns=1_700_000_000_123_456_789,
        derived=[],
        extra={"scenario_toml": SCENARIO_TOML, "note": "ünïcode ✓"},
    )
    return FlightLog(cols, meta)


@pytest.fixture(scope="session")
def make_log() -> Callable[..., FlightLog]:
    """Factory for synthetic flight logs: ``make_log(n=500, seed=0)``."""
    return synthetic_log


@pytest.fixture(scope="session")
def quadlog_child() -> Iterator[QuadlogServer]:
    """``quadlog_child.run(*args)``: ``python -m quadlog ARGS`` in a child process of its own
    (exit code, stdout, stderr, peak resident memory), forked from one that imported the CLI
    once (``tests/children.py``)."""
    server = QuadlogServer()
    try:
        yield server
    finally:
        server.close()
