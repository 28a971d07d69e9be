"""The console shows the JSON's headline numbers: every held-out R^2, the quadratic
coefficients, and a warning for a negative one."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.cli.render import _quadratic_warnings
from quadlog.io import write_parquet
from quadlog.sim import load_scenario, simulate

runner = CliRunner()


@pytest.fixture(scope="module")
def two_flights(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("ex")
    sc = load_scenario("excitation")
    out = []
    for s in (0, 1):
        p = d / f"ex{s}.parquet"
        write_parquet(simulate(sc, "baseline", seed=s, duration=15.0).log, p)
        out.append(p)
    return out[0], out[1]


def test_identify_console_shows_validation_and_quadratic_terms(
    two_flights: tuple[Path, Path],
) -> None:
    a, b = two_flights
    args = ["identify", str(a), "--validate", str(b), "--model", "quadratic"]
    d = json.loads(runner.invoke(app, [*args, "--json"]).stdout)
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    text = res.stdout
    (val,) = d["validation"]["logs"]
    line = next(ln for ln in text.splitlines() if ln.startswith("held-out R^2 " + str(b)))
    for r2 in val["r2"]:
        assert f"{r2:.3f}" in line
    for k, c in d["quadratic"].items():  # a coefficient not determined is printed as "-"
        assert f"{k} {'-' if c is None else f'{c:.3e}'}" in text
    # a negative coefficient is no drag: the axis is not determined and the console says why
    raw = d["raw"]["quadratic"]
    assert ("is negative" in text) == any(c is not None and c < 0 for c in raw.values())
    for k, c in raw.items():
        assert (d["quadratic"][k] is None) == (c is not None and c < 0)


def test_identify_console_keeps_the_time_split_score(two_flights: tuple[Path, Path]) -> None:
    a, _ = two_flights
    d = json.loads(runner.invoke(app, ["identify", str(a), "--json"]).stdout)
    text = runner.invoke(app, ["identify", str(a)]).stdout
    ho = d["validation"]["holdout"]
    assert "held-out R^2 (" + ho["method"] + "): " + ", ".join(f"{x:.3f}" for x in ho["r2"]) in text


def test_a_negative_quadratic_coefficient_is_named() -> None:
    w = _quadratic_warnings({"quadratic": {"c1": -2.0e-3, "c2": 1.0e-3}})
    assert len(w) == 1 and "c1 = -2.000e-03" in w[0] and "negative" in w[0]
    assert _quadratic_warnings({"quadratic": None}) == []


def test_replay_console_shows_time_constants_and_convergence(tmp_path: Path) -> None:
    p = tmp_path / "t3.parquet"
    write_parquet(simulate(load_scenario("test3"), "wso", seed=0, duration=20.0).log, p)
    d = json.loads(runner.invoke(app, ["replay", str(p), "--json"]).stdout)
    text = runner.invoke(app, ["replay", str(p)]).stdout
    wso = d["estimators"]["wso"]
    taus = ", ".join("-" if x is None else f"{x:.1f}" for x in wso["time_constant_s"])
    assert f"time constant 1/(L d) [{taus}] s" in " ".join(text.split())
    for e in d["estimators"].values():
        conv = ", ".join("not" if x is None else f"{x:.1f}" for x in e["convergence_time_s"])
        assert f"converged after [{conv}] s" in text
