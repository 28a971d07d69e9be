"""Replay speed: every estimator over a one-hour, 1 kHz log, beside a plain-numpy per-step WSO
loop in the same run, and the wall time of the whole ``quadlog replay`` command from a cold
start (a new process: imports, reading the log, all estimators and methods, writing Parquet).

The log is synthetic with the columns a real one has (position, velocity, attitude sweeping
all headings, setpoints, thrust); the machine is shared and noisy, so read the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def make_log(n: int):
    from quadlog.model.flightlog import FlightLog, LogMeta

    t = np.arange(n) / 1000.0
    w = 2 * np.pi / 6.0
    p = np.stack([2 * np.sin(w * t), 1.5 * np.sin(2 * w * t) / 2, -1.2 + 0 * t], axis=1)
    v = np.stack([2 * w * np.cos(w * t), 1.5 * w * np.cos(2 * w * t), 0 * t], axis=1)
    a = np.stack([-2 * w * w * np.sin(w * t), -3 * w * w * np.sin(2 * w * t), 0 * t], axis=1)
    yaw = 0.05 * t
    q = np.stack([np.cos(yaw / 2), 0 * t, 0 * t, np.sin(yaw / 2)], axis=1)
    cols = {"t": t}
    for name, arr in (("p", p + 0.01), ("v", v), ("p_d", p), ("v_d", v), ("a_d", a)):
        for j, c in enumerate("xyz"):
            cols[f"{name}_{c}"] = arr[:, j]
    for j, c in enumerate("wxyz"):
        cols[f"q_{c}"] = q[:, j]
    cols["thrust"] = 0.65 * 9.80665 + 0.1 * np.sin(t)
    return FlightLog(
        cols, LogMeta(vehicle="5inch", mass=0.65, true_d=[0.28, 0.26, 0.0]), "synthetic"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3600.0)
    ap.add_argument("--n-numpy", type=int, default=20_000)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    say = (lambda s: print(s, file=sys.stderr)) if a.json else print
    from bench_sim import numpy_law

    from quadlog.core.laws import law_params, method_id, run_law_into
    from quadlog.io import write_parquet

    n = int(a.seconds * 1000)
    lg = make_log(n)
    say(f"synthetic log: {n:,} samples ({a.seconds / 3600:.2f} h at 1 kHz); shared, noisy machine")
    prm = law_params(
        0.65,
        [2.7, 2.6, 1.6],
        [10.8, 10.4, 6.4],
        [0.28, 0.26, 0.0],
        [0.07] * 3,
        [0.4] * 3,
        [0.4] * 3,
    )
    arrs = [
        np.ascontiguousarray(x)
        for x in (lg.t, lg.p, lg.v, lg.q, lg.vec("p_d"), lg.vec("v_d"), lg.vec("a_d"), lg["thrust"])
    ]
    bufs = [np.empty((n, 3)) for _ in range(3)]
    run_law_into(6, prm, *(x[:1000] for x in arrs), np.zeros(3), *(b[:1000] for b in bufs))
    out: dict[str, object] = {"samples": n, "estimators": {}}
    for name in ("adaptive", "do", "du_do", "wso"):
        ts = []
        for _ in range(3):
            t0 = time.perf_counter()
            run_law_into(method_id(name), prm, *arrs, np.zeros(3), *bufs)
            ts.append(time.perf_counter() - t0)
        rate = n / float(np.median(ts))
        out["estimators"][name] = rate  # type: ignore[index]
        say(
            f"  {name:9s} {rate / 1e6:6.1f} M samples/s  [{'PASS' if rate >= 1e7 else 'FAIL'} >= 10 M]"
        )
    k = a.n_numpy
    t0 = time.perf_counter()
    _fn, en, _xn = numpy_law(6, prm, *(x[:k] for x in arrs), np.zeros(3))
    np_rate = k / (time.perf_counter() - t0)
    run_law_into(6, prm, *(x[:k] for x in arrs), np.zeros(3), *(b[:k] for b in bufs))
    diff = float(np.max(np.abs(en - bufs[1][:k])))
    out["numpy_wso_per_s"] = np_rate
    out["numpy_max_diff"] = diff
    say(
        f"  plain-numpy WSO loop {np_rate / 1e3:.1f} k samples/s (same outputs to {diff:.1e}); "
        f"compiled WSO is {out['estimators']['wso'] / np_rate:.0f}x faster"
    )  # type: ignore[index]
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "hour.parquet"
        write_parquet(lg, src)
        del lg, arrs, bufs
        exe = Path(sys.executable).with_name("quadlog")
        env = {**os.environ, "QUADLOG_CACHE_DIR": str(Path(tmp) / "cache")}
        t0 = time.perf_counter()
        res = subprocess.run(
            [str(exe), "replay", str(src), "-o", str(Path(tmp) / "out.parquet"), "--json"],
            capture_output=True,
            text=True,
            env=env,
            check=False,
        )
        wall = time.perf_counter() - t0
        out["cli_cold_wall_s"] = wall
        out["cli_exit"] = res.returncode
        say(
            f"  quadlog replay (cold process, all estimators and methods, write Parquet): "
            f"{wall:.1f} s, exit {res.returncode}"
        )
        if res.returncode != 0:
            say(res.stderr[-2000:])
    if a.json:
        print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
