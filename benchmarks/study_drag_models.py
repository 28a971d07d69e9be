"""The drag-model study of issue 13, in simulation (``datasets/scenarios/wind-study.toml``).

A 2.5 kg vehicle (``datasets/vehicles/wind-2p5kg.toml``: linear drag plus a bluff-body term
on the airspeed norm, a normalised-thrust log whose map reads 3 % high) flies figure-eights at
constant heading in 0, 4, 8 and 12 m/s north winds. Printed:

1. leave-one-wind-out: each wind in turn held out, every model form calibrated on the other
   three with their known winds, the held-out wind estimated by ``identify`` (model held) and
   by the WSO on the same model; the error in % of the wind speed;
2. calibration on the calm and the 12 m/s flight, the 4 and 8 m/s winds by both;
3. the linear D calibrated on the calm flight alone: a second calm flight (inside its range)
   and the windy ones (outside it: not determined).

Usage: python benchmarks/study_drag_models.py [--duration S]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from quadlog.identify import IdentifyOptions
from quadlog.identify.calibrate import calibrate, wind_with_model
from quadlog.model.flightlog import FlightLog
from quadlog.replay import gains_from_file, replay
from quadlog.sim.scenario import load_scenario
from quadlog.sim.simulate import simulate

WINDS = (0.0, 4.0, 8.0, 12.0)
OPTS = IdentifyOptions(thrust_source="thrust")  # the z axis through the normalised-thrust map


def flights(duration: float, seed0: int = 10) -> list[FlightLog]:
    sc = load_scenario("wind-study")
    out = []
    for i, w in enumerate(WINDS):
        s2 = dataclasses.replace(sc, wind_base=np.array([w, 0.0, 0.0, 0.0, 0.0]))
        out.append(simulate(s2, "drag_utilization", seed=seed0 + i, duration=duration).log)
    return out


def estimates(
    cal_logs: list[FlightLog], cal_winds: list[float], form: str, target: FlightLog
) -> tuple[dict[str, object], float | None]:
    """(identify's wind entry, the WSO's last-5 s mean north wind) with ``form`` calibrated
    on ``cal_logs``."""
    cal = calibrate(
        cal_logs, dataclasses.replace(OPTS, model=form), [[w, 0.0, 0.0] for w in cal_winds]
    )
    win = wind_with_model([target], OPTS, cal.model, "calibration", cal.thrust_input)
    entry = win.to_dict()["windows"][0]
    gains = gains_from_file(_vehicle_file())
    rep = replay(
        target,
        np.clip(cal.model.d, 0, None),
        gains,
        estimators=["wso"],
        methods=[],
        model=cal.model,
        thrust_input=cal.thrust_input,
    )
    wso = rep.summary.wso
    north = None if wso is None else wso.v_w_hat_mean_last5s[0]
    return entry, north


def _vehicle_file() -> str:
    return load_scenario("wind-study").vehicle.source


def pct(est: float | None, true: float) -> str:
    if est is None:
        return "   n/d"
    if true == 0:
        return f"{est:+6.2f} m/s"
    return f"{100 * (est - true) / true:+6.1f} %"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=40.0)
    args = ap.parse_args()
    logs = flights(args.duration)
    print(f"flights: winds {WINDS} m/s north, {args.duration:g} s each")
    print("\n1. leave one wind out (calibrated on the other three): error of the held-out wind")
    print(f"{'form':10s} " + " ".join(f"{'w=' + str(int(w)):>22s}" for w in WINDS))
    print(f"{'':10s} " + " ".join(f"{'identify':>11s}{'wso':>11s}" for _ in WINDS))
    for form in ("linear", "quadratic", "rotor"):
        cells = []
        for k, w in enumerate(WINDS):
            others = [lg for i, lg in enumerate(logs) if i != k]
            ws = [x for i, x in enumerate(WINDS) if i != k]
            e, wso = estimates(others, ws, form, logs[k])
            raw = e["raw"]["wind"][0]  # type: ignore[index]
            tag = "" if e["wind"] is not None else "*"
            cells.append(f"{pct(raw, w) + tag:>11s}{pct(wso, w):>11s}")
        print(f"{form:10s} " + " ".join(cells))
    print("   (* not determined by identify: the raw figure; see the reason in its JSON)")
    sel = calibrate(logs, dataclasses.replace(OPTS, model="auto"), [[w, 0, 0] for w in WINDS])
    assert sel.selection is not None
    rms = {f: f"{sel.selection.mean_rms(f):.4f}" for f in sel.selection.forms}
    print(f"\nauto: chose {sel.selection.chosen}; mean held-out RMS (m/s^2) {rms}")
    print("\n2. calibrated on 0 and 12 m/s")
    for k in (1, 2):
        for form in ("linear", "quadratic"):
            e, wso = estimates([logs[0], logs[3]], [0.0, 12.0], form, logs[k])
            raw = e["raw"]["wind"][0]  # type: ignore[index]
            print(
                f"  {WINDS[k]:4.0f} m/s {form:9s}: identify {raw:6.3f} ({pct(raw, WINDS[k])}), "
                f"wso {wso if wso is None else round(wso, 3)} ({pct(wso, WINDS[k])})"
                + ("" if e["wind"] is not None else f"  [not determined: {e['not_determined']}]")
            )
    print("\n3. linear D calibrated on the calm flight only")
    calm2 = flights(args.duration, seed0=50)[0]
    for lg, w in ((calm2, 0.0), *zip(logs[1:], WINDS[1:], strict=True)):
        e, wso = estimates([logs[0]], [0.0], "linear", lg)
        raw = e["raw"]["wind"][0]  # type: ignore[index]
        verdict = (
            "determined" if e["wind"] is not None else f"not determined: {e['not_determined']}"
        )
        print(f"  {w:4.0f} m/s: raw {raw:6.2f} m/s ({pct(raw, w)}); {verdict}")


if __name__ == "__main__":
    main()
