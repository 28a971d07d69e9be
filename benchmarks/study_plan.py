"""Issue 25's must-show: does ``quadlog plan`` give the flight that determines D, the wind and
the autopilot's drag parameters, as predicted?

For the 5-inch and ``rotorpy-hummingbird`` (RotorPy-class aerodynamics on, ``[plant]
rotor_drag = "from_d"``: the drag is each rotor's H-force, scaling with its speed, not the
linear D the fits assume), in a 30 x 30 x 10 m box with a (2, 1, 0) m/s wind, every flight is
simulated (seed 0, drag_utilization) and then fitted by ``identify --wind`` and ``tune
--autopilot px4`` exactly as the commands do (their workflows):

- ``plan``: ``quadlog plan --for all --box 30,30,10 --expected-wind 2,1,0 --noise 0.05``
  (the noise is the simulator's accelerometer noise, 0.05 m/s^2 white at 100 Hz: the residual
  a calibration of the simulated vehicle would measure), its scenario flown;
- ``excitation``: today's ``excitation`` scenario (the 60 s figure-eight with yaw) with the
  vehicle, wind and plant above;
- ``log61-like``: one heading, out and back at 1..8 m/s (:func:`quadlog.plan.patterns.one_heading`);
- ``drive-drift``: ArduPilot's drive-and-drift pattern (:func:`quadlog.plan.patterns.drive_and_drift`:
  a drift, then four drives at a 30 deg lean, each followed by a drift), in open space;
- ``plan calm``: the plan for calm air, flown in calm air (the pattern cannot run there).

Each row: flight time, whether the reference stays in the box, the D errors (%), the wind
error (m/s), what tune recommends for EKF2_MCOEF / BCOEF_X / BCOEF_Y, and for each quantity the
achieved 95 % half-width over the predicted one (the prediction of :func:`quadlog.plan.design.predict`
on the flight's reference, with the same noise). Runs in about 3 minutes on 2 cores.

    .venv/bin/python benchmarks/study_plan.py [--vehicles 5inch,rotorpy-hummingbird]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

WIND = (2.0, 1.0, 0.0)
BOX = (30.0, 30.0, 10.0)
NOISE = (0.05, 0.005)
PLANT = '[plant]\nrotor_drag = "from_d"\n'


def _excitation_text(vehicle: str, wind: tuple[float, float, float]) -> str:
    from quadlog.sim.scenario import find_scenario

    text = find_scenario("excitation").read_text()
    text = text.replace('vehicle = "5inch"', f'vehicle = "{vehicle}"')
    text = text.replace(
        '[wind]\nkind = "none"',
        "[wind]\n"
        + (
            f'kind = "constant"\nvelocity = [{wind[0]}, {wind[1]}, {wind[2]}]'
            if any(wind)
            else 'kind = "none"'
        ),
    )
    return text + "\n" + PLANT


def _table_of(sc_path: Path) -> NDArray[np.float64]:
    """The reference the simulator flies, as sample_knots rows at 20 Hz."""
    from quadlog.sim import load_scenario
    from quadlog.sim.fields import reference, reference_table

    sc = load_scenario(str(sc_path))
    t = np.arange(0.0, sc.duration, 0.05)
    rows = []
    for tk in t:
        r = (
            reference_table(sc.ref_table, tk)
            if sc.ref_table.shape[0]
            else reference(sc.traj_table, tk)
        )
        rows.append([tk, *r[0], *r[1], *r[2], *r[3], *r[4], r[5], r[6], r[7]])
    return np.asarray(rows)


def _fly(path: Path) -> object:
    from quadlog.sim import load_scenario, simulate

    sc = load_scenario(str(path))
    run = simulate(sc, "drag_utilization", seed=0)
    if run.diverged:
        print(f"  {path.name}: diverged at {run.diverged_at} s ({run.divergence_cause})")
    return run.log


def _hw(ci: object) -> float | None:
    if not isinstance(ci, list) or ci[0] is None or ci[1] is None:
        return None
    return (float(ci[1]) - float(ci[0])) / 2


MODEL = {"linear": "linear"}


def _fits(log: object) -> tuple[dict[str, object], list[dict[str, object]]]:
    from quadlog.errors import QuadlogError
    from quadlog.workflows.identify import identify
    from quadlog.workflows.requests import TuneRequest
    from quadlog.workflows.tune import tune_logs

    try:
        ident = identify([log], wind=True, model=MODEL["linear"]).to_dict()  # type: ignore[list-item]
    except QuadlogError as err:  # a flight identify refuses is a row, not a crash
        print(f"  identify refused: {err}")
        ident = {"d": [None] * 3, "d_ci95": [None] * 3, "wind": None, "wind_ci95": None}
    try:
        tune = tune_logs([log], TuneRequest("px4")).to_dict()  # type: ignore[list-item]
    except QuadlogError as err:
        print(f"  tune refused: {err}")
        return ident, []
    return ident, tune["parameters"]


def _row(
    vehicle: str,
    flight: str,
    d_true: tuple[float, float, float],
    wind: tuple[float, float, float],
    duration: float,
    inside: bool,
    ident: dict[str, object],
    params: list[dict[str, object]],
    pred: dict[str, float],
) -> dict[str, object]:
    d = ident["d"]
    assert isinstance(d, list)
    d_ci = ident["d_ci95"]
    assert isinstance(d_ci, list)
    err = [
        None if d[a] is None else 100 * (d[a] - d_true[a]) / d_true[a] if d_true[a] > 0 else None
        for a in range(3)
    ]
    w = ident["wind"]
    w_ci = ident["wind_ci95"]
    werr = None
    if isinstance(w, list) and w[0] is not None and w[1] is not None:
        werr = math.hypot(w[0] - wind[0], w[1] - wind[1])
    ratios: dict[str, float | None] = {}
    got: dict[str, float | None] = {}
    for a, name in enumerate(("d1", "d2", "d3")):
        h = _hw(d_ci[a])
        got[name] = h
        ratios[name] = None if h is None or name not in pred else h / pred[name]
    for a, name in enumerate(("wind_x", "wind_y")):
        h = _hw(w_ci[a]) if isinstance(w_ci, list) else None
        got[name] = h
        ratios[name] = None if h is None or name not in pred else h / pred[name]
    acts = {}
    for p in params:
        acts[str(p["name"])] = p
    mc = acts.get("EKF2_MCOEF", {})
    h = _hw(mc.get("ci95"))
    got["MCOEF"] = h
    ratios["MCOEF"] = None if h is None or "mcoef" not in pred else h / pred["mcoef"]
    bx = acts.get("EKF2_BCOEF_X", {})
    hb = _hw(bx.get("ci95"))
    got["BCOEF_X"] = hb
    ratios["BCOEF_X"] = None if hb is None or "bcoef_x" not in pred else hb / pred["bcoef_x"]
    tune_txt = "/".join(
        {"set": "set", "keep current": "keep", "disable (0)": "off"}.get(
            str(acts.get(n, {}).get("action")), "?"
        )
        for n in ("EKF2_MCOEF", "EKF2_BCOEF_X", "EKF2_BCOEF_Y")
    )
    return {
        "vehicle": vehicle,
        "flight": flight,
        "wind": "calm" if not any(wind) else "2,1,0",
        "s": duration,
        "box": inside,
        "d_err": err,
        "w_err": werr,
        "tune": tune_txt,
        "ratios": ratios,
        "got": got,
        "mcoef": mc.get("recommended"),
        "bcoef_x": bx.get("recommended"),
    }


def _pred_dict(preds: list[object]) -> dict[str, float]:
    out: dict[str, float] = {}
    for q in preds:
        name = q.name.replace("[0]", "")  # type: ignore[attr-defined]
        if q.note:  # type: ignore[attr-defined]
            continue
        out[name] = q.half_width  # type: ignore[attr-defined]
        if name == "k_x" and q.value > q.half_width:  # type: ignore[attr-defined]
            k, h = q.value, q.half_width  # type: ignore[attr-defined]
            out["bcoef_x"] = (1 / (k - h) - 1 / (k + h)) / 2
    return out


def study(vehicle: str, work: Path) -> list[dict[str, object]]:
    from quadlog.core.knots import sample_knots
    from quadlog.io.writers.mission import write_scenario
    from quadlog.plan.design import (
        evaluate,  # noqa: F401
        predict,
    )
    from quadlog.plan.flight import Limits, Space, join_legs
    from quadlog.plan.patterns import drive_and_drift, one_heading
    from quadlog.workflows.plan import PlanRequest, plan

    rows = []
    box = Space(*BOX)
    from quadlog.sim.scenario import load_vehicle

    MODEL["linear"] = "quadratic" if max(load_vehicle(vehicle).drag_quadratic[:2]) > 0 else "linear"
    print(f"{vehicle}: identify --wind --model {MODEL['linear']}")
    for wind in (WIND, (0.0, 0.0, 0.0)):
        t0 = time.perf_counter()
        ans = plan(
            PlanRequest(vehicle=vehicle, purpose="all", box=BOX, expected_wind=wind, noise=NOISE)
        )
        t_plan = time.perf_counter() - t0
        p = ans.plan
        v = p.vehicle
        d_true = v.d
        print(
            f"{vehicle} plan ({'calm' if not any(wind) else 'wind'}): {p.duration:.0f} s, "
            f"planned in {t_plan:.2f} s"
        )
        sc = work / f"{vehicle}-plan-{int(any(wind))}.toml"
        write_scenario(
            sc,
            scenario_id="plan",
            title="plan",
            vehicle=vehicle,
            knots=p.knots,
            wind=wind,
            extra=PLANT,
        )
        ident, params = _fits(_fly(sc))
        rows.append(
            _row(
                vehicle,
                "plan",
                d_true,
                wind,
                p.duration,
                p.outside == 0.0,
                ident,
                params,
                _pred_dict(p.predictions),
            )
        )
        if not any(wind):
            continue
        # today's excitation scenario
        sc = work / f"{vehicle}-excitation.toml"
        sc.write_text(_excitation_text(vehicle, wind))
        tab = _table_of(sc)
        ident, params = _fits(_fly(sc))
        rows.append(
            _row(
                vehicle,
                "excitation",
                d_true,
                wind,
                float(tab[-1, 0]),
                box.outside(tab[:, 1:4]) == 0.0,
                ident,
                params,
                _pred_dict(predict(v, tab, "all", wind)),
            )
        )
        lim = Limits(20.0, math.radians(35), 5.0, math.radians(90), wind)
        for name, legs in (
            ("log61-like", one_heading()),
            ("drive-drift", drive_and_drift(v, wind)),
        ):
            kn, _ = join_legs(legs, lim, legs[0].start, legs[0].yaw, 3.0)
            sc = work / f"{vehicle}-{name}.toml"
            write_scenario(
                sc, scenario_id=name, title=name, vehicle=vehicle, knots=kn, wind=wind, extra=PLANT
            )
            tab = sample_knots(kn, 20.0)
            ident, params = _fits(_fly(sc))
            rows.append(
                _row(
                    vehicle,
                    name,
                    d_true,
                    wind,
                    float(kn[-1, 0]),
                    box.outside(tab[:, 1:4] - np.r_[tab[0, 1:3], 0.0]) == 0.0,
                    ident,
                    params,
                    _pred_dict(predict(v, tab, "all", wind)),
                )
            )
    return rows


def _f(x: object, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", default="5inch,rotorpy-hummingbird")
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for veh in args.vehicles.split(","):
            rows += study(veh, Path(tmp))
    print()
    print("achieved / predicted: the 95 % half-width identify or tune reports over the planner's")
    head = (
        f"{'vehicle':20s} {'flight':12s} {'wind':5s} {'s':>5s} {'box':>4s} "
        f"{'d1 %':>6s} {'d2 %':>6s} {'d3 %':>6s} {'wind m/s':>8s} {'tune M/BX/BY':>13s} "
        f"{'MCOEF':>7s} {'BCOEF_X':>7s} | {'d1':>5s} {'d2':>5s} {'d3':>5s} {'wx':>5s} "
        f"{'wy':>5s} {'MCOEF':>5s} {'BC_X':>5s}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        e = r["d_err"]
        q = r["ratios"]
        assert isinstance(e, list) and isinstance(q, dict)
        print(
            f"{r['vehicle']:20s} {r['flight']:12s} {r['wind']:5s} {r['s']:5.0f} "
            f"{'yes' if r['box'] else 'no':>4s} {_f(e[0], '+6.2f')} {_f(e[1], '+6.2f')} "
            f"{_f(e[2], '+6.2f'):>6s} {_f(r['w_err'], '8.3f'):>8s} {r['tune']:>13s} "
            f"{_f(r['mcoef'], '7.4f'):>7s} {_f(r['bcoef_x'], '7.1f'):>7s} | "
            + " ".join(
                f"{_f(q.get(k), '5.2f'):>5s}"
                for k in ("d1", "d2", "d3", "wind_x", "wind_y", "MCOEF", "BCOEF_X")
            )
        )

    print()
    print("achieved 95 % half-widths (d 1/s, wind m/s, MCOEF 1/s, BCOEF_X kg/m^2)")
    for r in rows:
        g = r["got"]
        assert isinstance(g, dict)
        print(
            f"{r['vehicle']:20s} {r['flight']:12s} {r['wind']:5s} {r['s']:5.0f} s  "
            + " ".join(
                f"{k} {_f(g.get(k), '.4f')}" for k in ("d1", "d2", "wind_x", "wind_y", "MCOEF")
            )
            + f" BCOEF_X {_f(g.get('BCOEF_X'), '.1f')}"
        )


if __name__ == "__main__":
    main()
