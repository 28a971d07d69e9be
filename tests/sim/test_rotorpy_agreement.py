"""quadlog's plant against RotorPy's (``benchmarks/validate_rotorpy.py``) on a few states and
one short flight; skipped without the extra ``bench``."""

from __future__ import annotations

import importlib.util
from types import ModuleType

import numpy as np
import pytest

from tests.paths import REPO

pytestmark = pytest.mark.bench


def _validate() -> ModuleType:
    pytest.importorskip("rotorpy", reason="RotorPy (extra 'bench') is not installed")
    spec = importlib.util.spec_from_file_location(
        "validate_rotorpy", REPO / "benchmarks" / "validate_rotorpy.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize(
    ("vehicle", "k_flap"), [("hummingbird", None), ("crazyflie", None), ("hummingbird", 2e-4)]
)
def test_wrench_matches_rotorpy_with_matched_parameters(vehicle: str, k_flap: float | None) -> None:
    """The same formula in other frames: agreement to rounding (the target is 1 %), and the
    vehicle file's coefficients are RotorPy's (flapping, 0 in RotorPy's files, set in both)."""
    r = _validate().compare_wrench(vehicle, 25, seed=7, k_flap=k_flap)
    assert r["parameter_mismatches"] == []
    for comp, d in r["components"].items():
        assert d["max_rel_to_rms"] < 1e-8, (comp, d)
        assert d["rms_rotorpy"] > 0, comp
    assert r["pass"]


def test_one_second_flight_stays_with_rotorpy() -> None:
    """Hummingbird, RotorPy's controller on both plants: within 0.1 mm and 1 mm/s over the
    first second (RK4 at 1 kHz against tight RK45), while the plant with its options off is
    centimetres away."""
    r = _validate().compare_flight("hummingbird", 1.0, tight=True)
    row = r["per_second"][0]
    assert row["max_dp_m"] < 1e-4 and row["max_dv_m_s"] < 1e-3, row
    assert row["max_dp_options_off_m"] > 100 * row["max_dp_m"]
    assert np.isfinite(r["rotorpy_tracking_rmse_m"])
