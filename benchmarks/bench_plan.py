"""Planning time of ``quadlog plan --for all`` beside two peers, in one run.

The case of issue 25: the 5-inch in a 30 x 30 x 10 m box, a (2, 1, 0) m/s wind, px4. Timed in
this process (warm: one plan first, for numba's cache and imports):

1. quadlog's greedy design (:func:`quadlog.plan.design.design` through the workflow, no
   output written): every candidate leg's information, the greedy choice, the predictions;
2. a random search: ``--random`` designs of legs drawn from the same candidates, each filled
   to the greedy plan's flight time and evaluated exactly as a plan is
   (:func:`quadlog.plan.design.evaluate`), the best one kept (a brute force over orderings is
   out of reach: 150 candidates);
3. the drive-and-drift pattern's "design" (its fixed legs built and predicted): the time a
   fixed pattern needs, and how good its prediction is.

Printed: each time, the ratios to quadlog's, and the design objective ``sum (half-width /
target)^2`` over the requested quantities (lower is better; the greedy minimises it per second
of flight). Target (issue 25): the greedy plan under 5 s on 2 cores.

    .venv/bin/python benchmarks/bench_plan.py [--random 30] [--repeat 3]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np


def _objective(preds: list[object]) -> float:
    total = 0.0
    for q in preds:
        tg = q.target  # type: ignore[attr-defined]
        if math.isfinite(tg) and not q.note:  # type: ignore[attr-defined]
            total += (q.half_width / tg) ** 2  # type: ignore[attr-defined]
    return total


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--random", type=int, default=30, help="random designs to evaluate")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    from quadlog.plan.design import candidates, check_limits, evaluate, models_for, predict
    from quadlog.plan.flight import join_legs
    from quadlog.plan.patterns import drive_and_drift
    from quadlog.workflows.plan import PlanRequest, plan

    req = PlanRequest(
        vehicle="5inch", purpose="all", box=(30.0, 30.0, 10.0), expected_wind=(2.0, 1.0, 0.0)
    )
    plan(req)  # warm
    times = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        ans = plan(req)
        times.append(time.perf_counter() - t0)
    t_greedy = min(times)
    p = ans.plan
    v, sp, lim = p.vehicle, p.space, p.limits
    print(
        f"quadlog greedy --for all: {t_greedy:.3f} s (best of {args.repeat}), flight "
        f"{p.duration:.0f} s, {len(p.legs)} legs, objective {_objective(p.predictions):.3f}"
    )

    rng = np.random.default_rng(0)
    speeds = check_limits(v, sp, lim, False)
    models = models_for("all", v, "px4", True)
    start = np.array([0.0, 0.0, -sp.cruise])
    t0 = time.perf_counter()
    cands = candidates(v, sp, lim, speeds, v.z_axis)
    best = math.inf
    for _ in range(args.random):
        legs = []
        while True:
            legs.append(cands[int(rng.integers(len(cands)))])
            kn, _ = join_legs(legs, lim, start, 0.0, min(lim.max_speed, 3.0))
            if kn[-1, 0] >= p.duration:
                break
        best = min(best, _objective(evaluate(v, sp, lim, "all", models, legs, start).predictions))
    t_random = time.perf_counter() - t0
    print(
        f"random search, {args.random} designs of the same flight time: {t_random:.3f} s "
        f"(x{t_random / t_greedy:.1f} quadlog's), best objective {best:.3f} "
        f"(x{best / _objective(p.predictions):.1f} the greedy plan's)"
    )

    t0 = time.perf_counter()
    legs = drive_and_drift(v, lim.wind)
    kn, _ = join_legs(legs, lim, legs[0].start, legs[0].yaw, 3.0)
    from quadlog.core.knots import sample_knots

    tab = sample_knots(kn, 20.0)
    dd = predict(v, tab, "all", lim.wind)
    t_dd = time.perf_counter() - t0
    far = float(np.max(np.linalg.norm(tab[:, 1:3] - tab[0, 1:3], axis=1)))
    print(
        f"drive-and-drift pattern: {t_dd:.3f} s to build and predict (x{t_dd / t_greedy:.2f} "
        f"quadlog's), flight {kn[-1, 0]:.0f} s reaching {far:.0f} m from its start, "
        f"objective {_objective(dd):.3f} (x{_objective(dd) / _objective(p.predictions):.1f} "
        "the greedy plan's)"
    )
    print(f"target: quadlog under 5 s: {'met' if t_greedy < 5 else 'NOT met'} ({t_greedy:.2f} s)")


if __name__ == "__main__":
    main()
