"""Identification speed: a one-hour, 1 kHz log fitted (linear model with bias) beside a
Nelder-Mead fit of the same model in the same run.

The log is synthetic but has the structure of a real one (attitude sweeping through all
headings, 0-5 m/s airspeed, accelerometer noise and bias, known D), so both fits must also
recover D; the printout gives the time of each, their ratio, and the recovered values.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from scipy.optimize import minimize

TRUE_D = np.array([0.28, 0.26])
BIAS = np.array([0.03, -0.05])


def make(n: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    from quadlog.core.rotations import quat_to_rot

    rng = np.random.default_rng(seed)
    t = np.arange(n) / 1000.0
    yaw = 0.05 * t + 0.5 * np.sin(0.3 * t)
    roll = 0.3 * np.sin(0.7 * t)
    pitch = 0.3 * np.sin(0.5 * t + 1.0)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    q = np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=1,
    )
    r = quat_to_rot(q)
    v = np.stack([4 * np.sin(0.2 * t), 3 * np.cos(0.13 * t), 0.5 * np.sin(0.4 * t)], axis=1)
    u = np.einsum("nji,nj->ni", r, v)
    acc = np.zeros((n, 3))
    acc[:, :2] = -TRUE_D * u[:, :2] + BIAS + rng.normal(0, 0.3, (n, 2))
    acc[:, 2] = -9.8
    return t, acc, v, r, u


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3600.0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    say = (lambda s: print(s, file=sys.stderr)) if a.json else print
    n = int(a.seconds * 1000)
    from quadlog.identify.fit import DragData, fit_drag

    t, acc, v, r, u = make(n)
    say(f"synthetic log: {n:,} samples ({a.seconds / 3600:.2f} h at 1 kHz); shared, noisy machine")
    fit_drag([DragData(t[:5000], acc[:5000], v[:5000], r[:5000])])  # warm-up
    t0 = time.perf_counter()
    f = fit_drag([DragData(t, acc, v, r)], (0, 1), bias=True)
    q_s = time.perf_counter() - t0
    d_q = [f.value("d1"), f.value("d2")]

    def cost(p: np.ndarray) -> float:
        ex = acc[:, 0] - (-p[0] * u[:, 0] + p[2])
        ey = acc[:, 1] - (-p[1] * u[:, 1] + p[3])
        return float(ex @ ex + ey @ ey)

    t0 = time.perf_counter()
    nm = minimize(
        cost,
        x0=[0.1, 0.1, 0.0, 0.0],
        method="Nelder-Mead",
        options={"xatol": 1e-6, "fatol": 1e-6, "maxiter": 4000},
    )
    nm_s = time.perf_counter() - t0
    out = {
        "samples": n,
        "quadlog_s": q_s,
        "nelder_mead_s": nm_s,
        "speedup": nm_s / q_s,
        "quadlog_d": d_q,
        "quadlog_d_ci95": [list(f.ci95("d1")), list(f.ci95("d2"))],
        "nelder_mead_d": nm.x[:2].tolist(),
        "nelder_mead_evals": int(nm.nfev),
        "cost_quadlog": f.rss,
        "cost_nelder_mead": float(nm.fun),
        "true_d": TRUE_D.tolist(),
        "target_s": 2.0,
        "pass": q_s < 2.0,
    }
    say(
        f"quadlog fit_drag (closed form + HAC intervals): {q_s:.2f} s  d = {d_q[0]:.4f}, {d_q[1]:.4f}"
    )
    say(
        f"Nelder-Mead on the same model ({nm.nfev} evaluations): {nm_s:.2f} s  "
        f"d = {nm.x[0]:.4f}, {nm.x[1]:.4f}"
    )
    say(f"ratio: quadlog is {nm_s / q_s:.0f}x faster; cost {f.rss:.6g} vs {nm.fun:.6g}")
    say(f"[{'PASS' if q_s < 2.0 else 'FAIL'}] one-hour 1 kHz log under 2 s")
    if a.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
