"""Headless Chromium for the report tests: render a self-contained HTML file, take a
screenshot and the DOM, and collect the console's errors."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def render(
    html: Path, tmp: Path, height: int, timeout: float
) -> tuple[NDArray[np.float64], str, list[str]]:
    """``(screenshot pixels, rendered DOM, console lines mentioning an error)``."""
    assert CHROMIUM is not None  # the callers skip without it
    png = tmp / f"{html.stem}.png"
    cmd = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tmp / 'profile'}",
        "--enable-logging=stderr",
        "--v=0",
        f"--window-size=1200,{height}",
        f"--screenshot={png}",
        html.as_uri(),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    assert png.is_file(), res.stderr[-2000:]
    console = [ln for ln in res.stderr.splitlines() if "CONSOLE" in ln]
    errors = [ln for ln in console if "error" in ln.lower()]
    from matplotlib.image import imread

    img: NDArray[np.float64] = np.asarray(imread(png), dtype=np.float64)
    dom = subprocess.run(
        [*cmd[:-2], "--dump-dom", html.as_uri()],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    ).stdout
    return img, dom, errors
