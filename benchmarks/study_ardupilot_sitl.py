"""EKF3's drag fusion on the DeLorean ArduPilot SITL logs: ``tune --autopilot ardupilot`` beside
the drag SITL's frame model implies (:mod:`quadlog.identify.sitl`), and the ``ardupilot_drag``
replica with the recommended values against the simulator's wind on the 10 m/s log.

Run: ``PYTHONPATH=. python benchmarks/study_ardupilot_sitl.py`` (needs ../shared/data/ardupilot).
Prints one table per question; nothing is timed.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from quadlog.identify.autopilot import tune
from quadlog.identify.sitl import sitl_frame_drag, sitl_implied_ekf3
from quadlog.io import open_log
from quadlog.replay.dragfusion import drag_fusion_replay

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ardupilot"
CALM = ("delorean_calm_01.BIN", "delorean_calm_92.BIN")
WINDY = "delorean_wind10_166.BIN"
HOME_AMSL = 584.09  # m: ORGN.Alt of the three logs
PARAMS = ("EK3_DRAG_MCOEF", "EK3_DRAG_BCOEF_X", "EK3_DRAG_BCOEF_Y", "EK3_DRAG_M_NSE")


def _fmt(row: dict[str, object]) -> str:
    ci = row.get("ci95")
    ci_s = f"{ci[0]:.4g} .. {ci[1]:.4g}" if isinstance(ci, list | tuple) else "-"
    rec = row.get("recommended")
    raw = row.get("raw")
    val = f"{rec:.4g}" if isinstance(rec, float) else "-"
    if not isinstance(rec, float) and isinstance(raw, float):
        val = f"({raw:.4g})"
    return f"{val:>10} [{ci_s:>17}] {row.get('action')}"


def main() -> int:
    if not all((DATA / n).is_file() for n in (*CALM, WINDY)):
        print(f"the DeLorean logs are not in {DATA}", file=sys.stderr)
        return 2
    logs = {n: open_log(DATA / n, cache=False) for n in (*CALM, WINDY)}
    current = logs[CALM[0]].meta.extra["parameters"]
    fits = {
        "3 logs: calm wind held 0, windy fitted": tune(
            [logs[n] for n in (*CALM, WINDY)],
            "ardupilot",
            current,
            known_wind=[(0.0, 0.0), (0.0, 0.0), None],
        ),
        "3 logs: calm wind held 0, windy one wind per height band": tune(
            [logs[n] for n in (*CALM, WINDY)],
            "ardupilot",
            current,
            known_wind=[(0.0, 0.0), (0.0, 0.0), None],
            wind_by_height=True,
        ),
        "2 calm logs, wind held 0": tune(
            [logs[n] for n in CALM], "ardupilot", current, known_wind=[(0.0, 0.0), (0.0, 0.0)]
        ),
        "3 logs, every wind fitted": tune([logs[n] for n in (*CALM, WINDY)], "ardupilot", current),
    }
    rho = float(np.median(logs[CALM[0]]["air_density"]))
    eas2tas = math.sqrt(1.225 / rho)
    drag = sitl_frame_drag(HOME_AMSL + 50.0)
    hover = sitl_implied_ekf3(drag, eas2tas, "sqrt_eas2tas", 0.0)
    tilt = sitl_implied_ekf3(drag, eas2tas, "sqrt_eas2tas", 30.0)
    print("EKF3 drag parameters (4.1: rho = 1.225 sqrt(EAS2TAS), EAS2TAS from the baro)")
    print(f"  SITL frame model at {HOME_AMSL + 50:.0f} m AMSL (rho_sim {drag.rho:.4f} kg/m^3):")
    print(
        f"    implied MCOEF {hover['EK3_DRAG_MCOEF']:.4f} (hover thrust) .. "
        f"{tilt['EK3_DRAG_MCOEF']:.4f} (30 deg tilt), BCOEF_X/Y {hover['EK3_DRAG_BCOEF_X']:.3f}"
    )
    print(
        f"    the firmware's own printed suggestion (its 45 deg, 15.08 m/s reference, EKF "
        f"density = true density): BCOEF {drag.suggested_bcoef:.3f}, "
        f"MCOEF {drag.suggested_mcoef:.4f}"
    )
    for what, res in fits.items():
        rows = {r["name"]: r for r in res.to_dict()["parameters"]}
        r2 = res.fit.r2
        print(f"  tune, {what}: R^2 x {r2[0]:.4f}, y {r2[1]:.3f}, {res.fit.n_samples} samples")
        for p in PARAMS:
            print(f"    {p:<17}{_fmt(rows[p])}")
    rec = {r.name: (r.recommended or 0.0) for r in fits["2 calm logs, wind held 0"].rows}
    log = logs[WINDY]
    cruise = (log.t > 20.0) & (log.t < 58.0)
    truth = np.stack([log["wind_x"], log["wind_y"]], axis=1)
    print("ardupilot_drag on the 10 m/s log with the calm logs' recommendation")
    print("  the simulator's wind: SIM_WIND_* at BARO.Alt, square law below 60 m")
    for nse in (0.2, 0.5, 1.0):
        params = {**log.meta.extra["parameters"], **rec, "EK3_WIND_P_NSE": nse}
        run = drag_fusion_replay(log, "ardupilot_drag", params)
        w = np.stack([run.columns[f"v_w_hat_ardupilot_drag_{c}"] for c in "xy"], axis=1)
        e = w[cruise] - truth[cruise]
        print(
            f"  EK3_WIND_P_NSE {nse:g}: cruise 20..58 s (15 -> 31 m), replica - simulator "
            f"mean N {e[:, 0].mean():+.3f} E {e[:, 1].mean():+.3f} m/s, "
            f"max |N| {np.abs(e[:, 0]).max():.3f}, simulator mean N {truth[cruise, 0].mean():.2f}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
