"""The HTML report: numbers agree with `quadlog rmse`, log strings are escaped, and it renders
in a real headless browser with every figure, no console errors and no network requests."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from quadlog.cli import app
from quadlog.io import write_parquet
from quadlog.model.flightlog import FlightLog
from quadlog.report.figures import error_magnification, method_label
from quadlog.sim import load_scenario, simulate
from tests.report.browser import CHROMIUM, render


@pytest.fixture(scope="module")
def logs_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("runs")
    sc = load_scenario("test1")
    for m in ("baseline", "drag_utilization", "compensation"):
        for s in (0, 1):
            write_parquet(simulate(sc, m, seed=s, duration=12.0).log, d / f"{m}_{s}.parquet")
    return d


def _report(logs_dir: Path, out: Path) -> tuple[list[str], str]:
    paths = sorted(str(p) for p in logs_dir.glob("*.parquet"))
    res = CliRunner().invoke(app, ["report", *paths, "-o", str(out), "--title", "Test #1"])
    assert res.exit_code == 0, res.output
    return paths, out.read_text(encoding="utf-8")


def test_numbers_agree_with_rmse_json(logs_dir: Path, tmp_path: Path) -> None:
    paths, html = _report(logs_dir, tmp_path / "r.html")
    res = CliRunner().invoke(app, ["rmse", *paths, "--json"])
    d = json.loads(res.stdout)
    g = d["groups"][0]
    for m, v in g["median_rmse_m"].items():
        lo, hi = g["median_rmse_ci95"][m]
        assert f"<td>{method_label(m)}</td><td>{v:.4f}</td><td>{lo:.4f} .. {hi:.4f}</td>" in html
    for row in d["logs"]:
        assert f"{row['rmse_m']:.4f}" in html
    assert "0.0972" in html  # the paper's Table II beside the simulated numbers
    # tracking error, the magnified top view, RMSE bars, improvement chart (Fig. 7)
    assert html.count("<svg") == 4
    k = error_magnification(g["median_rmse_m"])
    assert k > 1 and f"with the error magnified {k:g} times" in html  # cm errors on a 1.8 m circle
    assert f"{len(paths)} log(s)" in html  # the header counts what it lists


def test_log_supplied_script_is_escaped(tmp_path: Path) -> None:
    lg = simulate(load_scenario("test1"), "baseline", seed=0, duration=11.0).log
    lg.meta.scenario = "<script>alert('x')</script>"
    lg.meta.extra["reader_warnings"] = ["<img src=x onerror=alert(1)>"]
    p = tmp_path / "evil.parquet"
    write_parquet(FlightLog(lg.to_dict(), lg.meta, source=str(p)), p)
    out = tmp_path / "r.html"
    res = CliRunner().invoke(app, ["report", str(p), "-o", str(out)])
    assert res.exit_code == 0, res.output
    html = out.read_text()
    assert "<script>alert" not in html and "&lt;script&gt;alert(&#39;x&#39;)&lt;/script&gt;" in html
    assert "<img src=x" not in html and "&lt;img src=x onerror=alert(1)&gt;" in html


def test_report_is_self_contained(logs_dir: Path, tmp_path: Path) -> None:
    _, html = _report(logs_dir, tmp_path / "r.html")
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    assert "@import" not in html and "url(http" not in html and "<script" not in html


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="no chromium on this machine (.ci/run installs it)")
def test_renders_in_headless_chromium(logs_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "r.html"
    _report(logs_dir, out)
    img, dom, errors = render(out, tmp_path, height=2400, timeout=120)
    assert not errors, errors
    assert img.shape[0] > 1000 and float(np.std(img[..., :3])) > 0.02  # not blank
    assert dom.count("<svg") == 4  # every figure is in the rendered document
