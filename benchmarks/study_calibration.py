"""The calibration study of issue 23, in simulation (``datasets/scenarios/calibration-study.toml``).

RotorPy's hummingbird with its per-rotor aerodynamics (the H-force equal to ``[drag] d`` in
hover, ``rotor_drag = "from_d"``, so that it grows with rotor speed; translational lift; the
parasitic drag on the airspeed norm) flies figure-eights at 1-2 m/s ground speed, heading north
+-6 deg, in 0, 4, 8 and 12 m/s north winds. Its log holds the collective thrust only: no rotor
speeds, no motor commands. Three controllers (baseline, drag_utilization, du_do) each fly as a
vehicle configuration of its own constant accelerometer offset (0.3-0.5 m/s^2 per axis, on top
of the simulator's per-flight bias of 0.05 m/s^2 sd): 12 flights.

The forms: linear, rotor, quadratic, aero (rotor-scaled H-force, parasitic drag on the airspeed
norm, translational lift on z: the plant's terms, see tests/identify/test_aero_form.py) and
auto (which carries the forms tied with its choice into vehicle.toml: a new flight's interval
covers theirs). Everything goes through the workflows the command line runs (``identify --known-wind ...
--offset-group NAME -o vehicle.toml``, ``identify --drag vehicle.toml --wind --offset-group
NAME``, ``replay --drag vehicle.toml --estimators wso``), each calibration through a written
and re-read ``vehicle.toml``. Printed:

1. calibrated on 0 + 8 m/s (six flights), the winds of the 4 and 12 m/s flights: what identify
   prints (``n/d``: not determined, the gate's reason below the table), its raw figure's error
   and whether its 95 % interval covers the truth; the WSO's last-5 s mean on the same file;
   for each form and for ``--offsets group`` (one offset per controller) beside ``--offsets
   per-flight`` (each calibration flight its own, a new flight their mean);
2. leave one wind out: each wind in turn held out, the other three calibrate, the held-out
   wind of each controller's flight; coverage of the 95 % intervals counted over every raw
   figure and over the printed ones.

Usage: python benchmarks/study_calibration.py [--duration S] [--forms F,...] [--axes A]
       [--quick] (20 s flights, rotor form only)
Set OPENBLAS_NUM_THREADS=1 on a shared machine (small matrix products; threads only contend).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import statistics
import tempfile
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from quadlog.model.flightlog import FlightLog
from quadlog.sim.scenario import load_scenario
from quadlog.sim.simulate import simulate
from quadlog.workflows.identify import run_identify
from quadlog.workflows.replay import replay_log
from quadlog.workflows.requests import IdentifyRequest, ReplayRequest

WINDS = (0.0, 4.0, 8.0, 12.0)
# each controller a configuration with its own accelerometer offset (m/s^2, body FRD)
CONFIGS: dict[str, tuple[float, float, float]] = {
    "baseline": (0.4, -0.35, 0.3),
    "drag_utilization": (-0.3, 0.45, -0.4),
    "du_do": (0.5, 0.3, 0.35),
}
FORMS = ("linear", "rotor", "quadratic", "aero", "auto")
MODES = ("group", "per-flight")
SCENARIO = "calibration-study"

Key = tuple[str, float]  # (configuration, wind)


def fly(duration: float, seed0: int = 100) -> dict[Key, FlightLog]:
    """The 12 flights: each configuration (its controller and accelerometer offset) in each
    wind (north, m/s), a seed of its own."""
    sc = load_scenario(SCENARIO)
    out = {}
    for ci, (method, offset) in enumerate(CONFIGS.items()):
        for wi, w in enumerate(WINDS):
            s2 = dataclasses.replace(
                sc,
                wind_base=np.array([w, 0.0, 0.0, 0.0, 0.0]),
                sensors=dataclasses.replace(sc.sensors, acc_offset=offset),
            )
            run = simulate(s2, method, seed=seed0 + 10 * ci + wi, duration=duration)
            assert not run.diverged, (method, w, run.divergence_cause)
            out[(method, w)] = run.log
    return out


def calibrate(
    logs: dict[Key, FlightLog],
    winds: Sequence[float],
    form: str,
    offsets: str,
    out: Path,
    axes: str = "auto",
) -> tuple[Path, Any]:
    """``identify --known-wind ... [--offset-group CONFIG ...] --model FORM -o vehicle.toml``
    on every configuration's flights at ``winds``; the file and the calibration."""
    keys = [(m, w) for m in CONFIGS for w in winds]
    req = IdentifyRequest(
        axes=axes,
        model=form,
        known_wind=tuple((w, 0.0, 0.0) for _, w in keys),
        offsets=offsets,
        offset_group=tuple(m for m, _ in keys) if offsets == "group" else (),
    )
    cal = run_identify([logs[k] for k in keys], req)
    path = out / f"vehicle-{form}-{offsets}-{'-'.join(f'{w:g}' for w in winds)}.toml"
    path.write_text(cal.to_toml())  # type: ignore[union-attr]
    return path, cal


@dataclasses.dataclass
class Estimate:
    """One flight's north wind: what identify prints (None: not determined), its raw figure,
    95 % interval and reason, and the WSO's last-5 s mean on the same vehicle file."""

    truth: float
    printed: float | None
    raw: float
    ci: tuple[float, float]
    reason: str | None
    wso: float | None

    @property
    def covered(self) -> bool:
        return self.ci[0] <= self.truth <= self.ci[1]

    def error(self, x: float | None) -> float | None:
        """% of the true wind (m/s where the truth is calm)."""
        if x is None:
            return None
        return x - self.truth if self.truth == 0 else 100.0 * (x - self.truth) / self.truth


def estimate(
    path: Path, log: FlightLog, config: str, offsets: str, truth: float, wso: bool = True
) -> Estimate:
    """``identify --drag vehicle.toml --wind [--offset-group CONFIG]`` and ``replay --drag
    vehicle.toml --estimators wso`` on one flight."""
    group = (config,) if offsets == "group" else ()
    res = run_identify([log], IdentifyRequest(drag=str(path), wind=True, offset_group=group))
    win = res.to_dict()["windows"][0]
    raw = win["raw"]["wind"][0]
    lo, hi = win["raw"]["wind_ci95"][0] or (math.nan, math.nan)
    north = None
    if wso:
        gains = load_scenario(SCENARIO).vehicle.source
        rep = replay_log(
            log,
            ReplayRequest(
                drag=str(path),
                estimators=("wso",),
                methods=(),
                gains=gains,
                offset_group=config if offsets == "group" else None,
            ),
        )
        w = rep.result.summary.wso
        north = None if w is None else w.v_w_hat_mean_last5s[0]
    printed = None if win["wind"] is None else win["wind"][0]
    return Estimate(truth, printed, raw, (lo, hi), win["not_determined"], north)


def _pct(e: Estimate, x: float | None) -> str:
    err = e.error(x)
    if err is None:
        return "n/a"
    return f"{err:+.2f} m/s" if e.truth == 0 else f"{err:+.1f} %"


def _cell(e: Estimate) -> str:
    """``+3.2 % c`` (raw error, c: the interval covers the truth, x: it does not; * not
    determined: the figure is raw, identify prints n/d)."""
    star = "" if e.printed is not None else "*"
    return f"{_pct(e, e.raw)}{star} {'c' if e.covered else 'x'}"


def calibration_table(
    logs: dict[Key, FlightLog], forms: Iterable[str], out: Path, axes: str
) -> dict[tuple[str, str], list[Estimate]]:
    """Table 1: calibrated on 0 + 8, the 4 and 12 m/s flights."""
    rows: dict[tuple[str, str], list[Estimate]] = {}
    print("\n1. calibrated on 0 + 8 m/s: the winds of the 4 and 12 m/s flights")
    print(
        f"{'form':10s} {'offsets':11s} {'config':17s} {'wind':>5s} {'identify':>9s} "
        f"{'raw error':>10s} {'95 % interval':>15s} {'WSO':>7s} {'WSO error':>10s}"
    )
    reasons: set[str] = set()
    for form in forms:
        for mode in MODES:
            path, cal = calibrate(logs, (0.0, 8.0), form, mode, out, axes)
            ests = []
            for m in CONFIGS:
                for w in (4.0, 12.0):
                    e = estimate(path, logs[(m, w)], m, mode, w)
                    ests.append(e)
                    shown = "n/d" if e.printed is None else f"{e.printed:.2f}"
                    if e.reason:
                        reasons.add(e.reason.split(":")[0])
                    wso = "-" if e.wso is None else f"{e.wso:.2f}"
                    print(
                        f"{form:10s} {mode:11s} {m:17s} {w:5.0f} {shown:>9s} "
                        f"{_pct(e, e.raw):>10s} {f'{e.ci[0]:.2f}..{e.ci[1]:.2f}':>15s} "
                        f"{wso:>7s} {_pct(e, e.wso):>10s}"
                    )
            chosen = cal.model.form
            d = ", ".join(f"{x:.3f}" for x in cal.model.d)
            tied = ", ".join(t.form for t in cal.model.tied)
            extra = f"; tied with {tied}: intervals cover theirs" if tied else ""
            if chosen == "aero":
                c = ", ".join(f"{x:.4f}" for x in cal.model.c)
                extra = f", c = [{c}] 1/m, lift k_L {cal.model.lift:.4f} 1/m" + extra
            print(f"{'':10s} {'':11s} (model {chosen}, d = [{d}] 1/s{extra})")
            rows[(form, mode)] = ests
    for r in sorted(reasons):
        print(f"  n/d: {r}")
    return rows


def lowo_table(
    logs: dict[Key, FlightLog], forms: Sequence[str], out: Path, axes: str, wso: bool = True
) -> dict[tuple[str, str], list[Estimate]]:
    """Table 2: leave one wind out."""
    table: dict[tuple[str, str], list[Estimate]] = {}
    for form in forms:
        for mode in MODES:
            ests = []
            for w in WINDS:
                path, _ = calibrate(logs, [x for x in WINDS if x != w], form, mode, out, axes)
                ests += [estimate(path, logs[(m, w)], m, mode, w, wso) for m in CONFIGS]
            table[(form, mode)] = ests
    return table


def print_lowo(table: dict[tuple[str, str], list[Estimate]]) -> None:
    cols = list(table)
    print("\n2. leave one wind out (calibrated on the other three): raw error of the held-out")
    print("   wind; c / x: its 95 % interval covers / misses the truth; * not determined")
    print(f"{'wind':>5s} {'config':17s} " + " ".join(f"{f + '/' + m:>19s}" for f, m in cols))
    keys = [(w, m) for w in WINDS for m in CONFIGS]
    for i, (w, m) in enumerate(keys):
        cells = " ".join(f"{_cell(table[c][i]):>19s}" for c in cols)
        print(f"{w:5.0f} {m:17s} {cells}")
    print()
    for c in cols:
        ests = table[c]
        printed = [e for e in ests if e.printed is not None]
        windy = [e for e in ests if e.truth > 0]
        within = sum(abs(e.error(e.raw) or 0.0) <= 10.0 for e in windy)
        med = statistics.median(abs(e.error(e.raw) or 0.0) for e in windy)
        wso = [e for e in windy if e.wso is not None]
        wso_txt = ""
        if wso:
            wso_med = statistics.median(abs(e.error(e.wso) or 0.0) for e in wso)
            wso_in = sum(abs(e.error(e.wso) or 0.0) <= 10.0 for e in wso)
            wso_txt = f"; WSO median {wso_med:.1f} %, {wso_in}/{len(wso)} within 10 %"
        print(
            f"{c[0] + '/' + c[1]:22s} intervals cover {sum(e.covered for e in ests)}/"
            f"{len(ests)} (printed: {sum(e.covered for e in printed)}/{len(printed)}); "
            f"windy: median error {med:.1f} %, {within}/{len(windy)} within 10 %{wso_txt}"
        )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--forms", default=",".join(FORMS))
    ap.add_argument("--axes", default="auto", choices=("auto", "xy", "xyz"))
    ap.add_argument("--quick", action="store_true", help="20 s flights, the rotor form only")
    args = ap.parse_args()
    duration = 20.0 if args.quick else args.duration
    forms = ["rotor"] if args.quick else args.forms.split(",")
    t0 = time.perf_counter()
    logs = fly(duration)
    print(
        f"{len(logs)} flights of {duration:g} s ({SCENARIO}: winds {WINDS} m/s north; offsets "
        + "; ".join(f"{m} {list(o)}" for m, o in CONFIGS.items())
        + f" m/s^2); --axes {args.axes}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        calibration_table(logs, forms, Path(tmp), args.axes)
        print_lowo(lowo_table(logs, forms, Path(tmp), args.axes))
    print(f"\n({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
