"""Start-up: a command imports what it uses and compiles only its kernels (issue 26).

Each check runs in a new interpreter (``sys.modules`` of this one holds whatever the other
tests imported) and reads that interpreter's ``sys.modules`` and numba dispatchers after the
command. Timing is the benchmarks' business (``benchmarks/bench_startup.py``): here only what
is loaded and what is compiled.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.paths import REPO, SHARED_DATA

ULOG = SHARED_DATA / "ulog" / "fsyrh_octo_log123.ulg"
HEAVY = ("numba", "scipy", "pandas", "pyarrow", "matplotlib", "dask", "distributed", "rerun")


def _child(code: str, env: dict[str, str] | None = None) -> dict[str, object]:
    """Run ``code`` in a new interpreter with this checkout first; it prints one JSON line."""
    base = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    res = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        cwd=REPO,
        env=base | {"PYTHONPATH": str(REPO)} | (env or {}),
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert res.returncode == 0, res.stderr[-3000:]
    out: dict[str, object] = json.loads(res.stdout.strip().splitlines()[-1])
    return out


_COMMAND = """
import json, runpy, sys
sys.argv = ["quadlog", *{args!r}]
import io, contextlib
buf = io.StringIO()
try:
    with contextlib.redirect_stdout(buf):
        runpy.run_module("quadlog", run_name="__main__")
except SystemExit as e:
    code = e.code
else:
    code = 0
tops = sorted({{m.split(".")[0] for m in sys.modules}})
print(json.dumps({{"code": code, "out": buf.getvalue(), "modules": tops}}))
"""


def _strs(value: object) -> set[str]:
    """A child's list of names, as a set."""
    assert isinstance(value, list) and all(isinstance(v, str) for v in value)
    return set(value)


def _command(*args: str) -> dict[str, object]:
    return _child(_COMMAND.format(args=list(args)))


def test_version_builds_no_command_line() -> None:
    """``quadlog --version`` prints the version without typer, rich, numpy or the commands."""
    got = _command("--version")
    assert got["code"] == 0
    from quadlog._version import software_version

    assert got["out"] == f"quadlog {software_version()}\n"
    loaded = _strs(got["modules"])
    assert not loaded & {"typer", "rich", "numpy", *HEAVY}


def test_the_io_facade_and_the_command_line_import_no_heavy_library() -> None:
    """``import quadlog.io`` (and its facade's modules) and building the command line load
    none of numba, scipy, pandas, pyarrow, matplotlib, dask or rerun."""
    got = _child(
        """
        import json, sys
        import quadlog, quadlog.io, quadlog.io.info, quadlog.io.ingest, quadlog.identify
        import quadlog.core.rotations, quadlog.sim, quadlog.report
        from quadlog.cli import app
        names = [c.name or c.callback.__name__ for c in app.registered_commands]
        print(json.dumps({"modules": sorted({m.split(".")[0] for m in sys.modules}),
                          "commands": sorted(names)}))
        """
    )
    assert not _strs(got["modules"]) & set(HEAVY)
    assert {"info", "identify", "demo", "report"} <= _strs(got["commands"])


@pytest.mark.data
@pytest.mark.skipif(not ULOG.is_file(), reason=f"shared ULog not found: {ULOG}")
def test_info_and_identify_on_a_ulog_load_no_numba() -> None:
    """``info`` on a ULog loads none of the heavy libraries (pyulog and numpy do the work);
    ``identify`` adds scipy (its fit) and pyarrow (the log cache's format), not pandas (which
    pyarrow's ``pa.array`` and ``to_numpy`` would import) and no numba."""
    info = _command("info", str(ULOG), "--json")
    assert info["code"] == 0
    assert json.loads(str(info["out"]))["format"] == "ulog"
    assert not _strs(info["modules"]) & set(HEAVY)
    ident = _command("identify", str(ULOG), "--json")
    assert ident["code"] == 0
    assert _strs(ident["modules"]) & set(HEAVY) == {"scipy", "pyarrow"}


def test_a_kernel_loads_numba_on_its_first_call() -> None:
    """Importing a module of kernels and using its numpy functions loads no numba; the first
    call of a kernel does, and compiles (or loads) exactly the signature it was called with."""
    got = _child(
        """
        import json, sys
        import numpy as np
        from quadlog.core import rotations
        rotations.quat_to_rot(np.array([[1.0, 0.0, 0.0, 0.0]]))
        before = "numba" in sys.modules
        r = rotations.quat_to_rot9(0.5, 0.5, 0.5, 0.5)
        print(json.dumps({"before": before, "after": "numba" in sys.modules, "r": list(r),
                          "sigs": [str(s) for s in rotations.quat_to_rot9.signatures],
                          "unused": len(rotations.rot9_to_quat.signatures)}))
        """
    )
    assert got["before"] is False
    assert got["after"] is True
    assert got["r"] == [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]  # x->y, y->z, z->x
    assert got["sigs"] == ["(float64, float64, float64, float64)"]
    assert got["unused"] == 0


_SIM = """
import gc, json
from numba.core.registry import CPUDispatcher
from quadlog.sim import load_scenario, simulate
from quadlog.sim import engine
run = simulate(load_scenario("test3"), "wso", seed=1, duration=1.0)
used = sorted(
    f"{o.py_func.__module__}.{o.py_func.__qualname__}"
    for o in gc.get_objects()
    if isinstance(o, CPUDispatcher) and o.signatures
)
print(json.dumps({
    "n": len(run.log),
    "kernel": [str(s) for s in engine.run_closed_loop.signatures],
    "used": used,
}))
"""
_AERO = {"quadlog.sim.engine._deriv_aero", "quadlog.sim.engine._rk4_aero"}


def test_a_default_flight_uses_the_kernel_without_the_rotor_aerodynamics() -> None:
    """A flight of the default plant runs the closed-loop kernel's specialisation whose
    ``rotor_aero`` is None (one signature), and calls no aerodynamic kernel."""
    got = _child(_SIM)
    assert got["n"] == 100
    (sig,) = _strs(got["kernel"])
    assert sig.endswith(", none)")
    assert "quadlog.sim.engine.run_closed_loop" in _strs(got["used"])
    assert not _AERO & _strs(got["used"])


@pytest.mark.slow
def test_compiling_the_default_kernel_compiles_no_aerodynamic_code(tmp_path: Path) -> None:
    """With an empty compile cache the default plant's kernel is compiled here, with every
    kernel it calls (the laws, the noise, the reference: they get signatures in this process),
    and the aerodynamic derivative and step are not among them (numba prunes the branches on
    ``rotor_aero is not None`` while compiling)."""
    got = _child(_SIM, {"NUMBA_CACHE_DIR": str(tmp_path / "numba")})
    used = _strs(got["used"])
    assert {"quadlog.sim.engine._normal3", "quadlog.core.laws.desired_force"} <= used
    assert not _AERO & used
    assert "quadlog.sim.engine._rotor_wrench" not in used


def test_a_log_from_the_cache_runs_the_kernel_compiled_for_a_fresh_one(tmp_path: Path) -> None:
    """The same flight replayed as simulated (writable arrays) and as the log cache gives it
    back (read-only views of the cache file) runs one compiled replay kernel, not one per
    origin, with the same estimates."""
    got = _child(
        """
        import json
        import quadlog
        from quadlog.core import laws
        from quadlog.io.cache import load_cached, store_cached
        run = quadlog.simulate(quadlog.load_scenario("test3"), "wso", seed=1, duration=2.0)
        store_cached("k" * 32, run.log)
        back = load_cached("k" * 32)
        a = quadlog.replay(run.log, d=(0.28, 0.26, 0.0)).to_dict()
        b = quadlog.replay(back, d=(0.28, 0.26, 0.0)).to_dict()
        print(json.dumps({"writable": [bool(run.log.t.flags.writeable),
                                       bool(back.t.flags.writeable)],
                          "sigs": len(laws.run_law_into.signatures),
                          "same": json.dumps(a["estimators"]) == json.dumps(b["estimators"])}))
        """,
        {"QUADLOG_CACHE_DIR": str(tmp_path / "cache")},
    )
    assert got["writable"] == [True, False]  # the two origins differ as numba sees them
    assert got["sigs"] == 1
    assert got["same"] is True
