"""Calibrated-model wind fit on a one-hour 1 kHz log, beside the linear fit in the same run.

A synthetic log of the quadratic model (``identify/models.py``: linear drag plus ``c |u| u``
on the airspeed norm, constant 6 m/s wind, accelerometer noise and offsets, figure-eights at
constant heading) is fitted twice: the wind with a calibrated quadratic model held
(:func:`quadlog.identify.models.fit_wind`, Gauss-Newton, covariance with the calibration's
uncertainty) and the linear D with bias (:func:`quadlog.identify.fit.fit_drag`, the existing
closed-form path). Prints both times, their ratio, and the recovered wind.

Usage: python benchmarks/bench_model_wind.py [--seconds 3600] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from quadlog.core.rotations import quat_to_rot
from quadlog.identify.fit import DragData, fit_drag
from quadlog.identify.models import ModelData, fit_model, fit_wind

D = np.array([0.25, 0.25, 0.0])
C = np.array([0.03, 0.03, 0.0])
OFFSET = np.array([0.04, -0.08, 0.0])
WIND = np.array([6.0, 1.0, 0.0])


def make(n: int, wind: np.ndarray, seed: int) -> ModelData:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 1000.0
    roll = 0.15 * np.sin(0.9 * t)
    pitch = 0.2 * np.sin(0.7 * t) - 0.02 * wind[0]
    q = np.stack(
        [
            np.cos(roll / 2) * np.cos(pitch / 2),
            np.sin(roll / 2) * np.cos(pitch / 2),
            np.cos(roll / 2) * np.sin(pitch / 2),
            -np.sin(roll / 2) * np.sin(pitch / 2),
        ],
        axis=1,
    )
    r = quat_to_rot(q)
    v = np.stack([1.8 * np.cos(0.8 * t), 1.2 * np.cos(1.6 * t), 0.4 * np.sin(0.8 * t)], axis=1)
    u = np.einsum("nji,nj->ni", r, v - wind)
    acc = -(D * u + C * np.linalg.norm(u, axis=1)[:, None] * u) + OFFSET
    acc[:, 2] = -9.80665
    acc[:, :2] += rng.normal(0, 0.3, (n, 2))
    return ModelData(t, acc, v, r, name=f"synthetic {n}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3600.0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    say = (lambda s: print(s, file=sys.stderr)) if a.json else print
    n = int(a.seconds * 1000)
    cal = [make(60_000, np.zeros(3), 1), make(60_000, np.array([12.0, 0.0, 0.0]), 2)]
    model = fit_model(cal, "quadratic", [[0, 0, 0], [12, 0, 0]], axes=(0, 1))
    log = make(n, WIND, 3)
    say(f"synthetic log: {n:,} samples ({a.seconds / 3600:.2f} h at 1 kHz); shared machine")
    fit_wind(model, make(2 * 100_000 + 1, WIND, 4))  # warm-up: both passes (subsample, all)
    fit_drag([DragData(log.t[:5000], log.acc[:5000], log.v[:5000], log.r[:5000])])
    t0 = time.perf_counter()
    wf = fit_wind(model, log)
    t_wind = time.perf_counter() - t0
    t0 = time.perf_counter()
    lin = fit_drag([DragData(log.t, log.acc, log.v, log.r)], (0, 1), bias=True)
    t_lin = time.perf_counter() - t0
    sd = np.sqrt(np.diag(wf.cov[0]))[:2]
    say(
        f"calibrated quadratic model, wind fit: {t_wind:.2f} s ({wf.iterations} Gauss-Newton "
        f"iterations); wind {wf.wind[0, :2].round(4).tolist()} m/s (true {WIND[:2].tolist()}), "
        f"std {sd.round(4).tolist()}"
    )
    say(
        f"linear D with bias (closed form):     {t_lin:.2f} s; d {[round(lin.value('d1'), 4), round(lin.value('d2'), 4)]}"
    )
    say(f"ratio wind fit / linear fit: {t_wind / t_lin:.2f}")
    if a.json:
        print(
            json.dumps(
                {
                    "n": n,
                    "wind_fit_s": t_wind,
                    "linear_fit_s": t_lin,
                    "ratio": t_wind / t_lin,
                    "wind": wf.wind[0].tolist(),
                    "iterations": wf.iterations,
                }
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
