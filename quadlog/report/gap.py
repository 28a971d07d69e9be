"""The paper's gap, measured: which plant and sensing assumptions bring the simulated RMSEs
closest to the paper's Table II, in magnitude and in ordering.

Per scenario (or sweep variant, :mod:`quadlog.sim.variants`) with the paper's values:

* **magnitude**: the ratio of each method's median RMSE to the paper's, their geometric mean
  (``scale``: 1 is the paper's level, 0.3 a third of it) and the geometric mean of the
  ratios' distance from 1 in either direction (``factor = exp(mean |log(ratio)|)``, >= 1);
* **orderings**: for every pair of methods the paper orders (``a`` below ``b`` in Table II;
  a tie in the paper orders nothing), the simulated gap ``100 (mu_a - mu_b) / mu_b`` with its
  95 % interval from the paired bootstrap of :mod:`quadlog.report.rmse`
  (:func:`~quadlog.report.rmse.pairwise_differences`): *agrees* when the interval lies below
  zero, *contradicts* when it lies above, *undetermined* otherwise (and, below six seeds, when
  the paired t-interval does not exclude zero too).

Combinations (the same settings across tests) are summed over the tests they cover: the
orderings agreed and contradicted, the mean ``|log(ratio)|``. The closest combination is named
twice, by ordering (agreed minus contradicted, then magnitude) and by magnitude, for each set
of tests: no weighting of one against the other is invented. A combination under which some
method diverged on every run of some test (its pairs: ``no run``) is listed but does not
compete: scored on the methods that happened to survive, it would look closer than it is.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, TypedDict

from quadlog.report.rmse import RmseGroup, RmseRow, pairwise_differences

if TYPE_CHECKING:
    from quadlog.report.sections.section import Section

__all__ = ["GapClosest", "gap_section", "paper_gap", "settings_label"]


class GapClosest(TypedDict):
    """The combinations closest to the paper for one set of tests (``paper_gap``'s
    ``closest``): in magnitude (with its factor) and in ordering (agreed, contradicted, of
    how many), and the combinations left out (a run diverged)."""

    tests: list[str]
    by_magnitude: str
    by_magnitude_factor: float
    by_ordering: str
    by_ordering_agreed: int
    by_ordering_contradicted: int
    orderings_total: int
    left_out: list[str]


def settings_label(settings: Mapping[str, object]) -> str:
    """The settings in one short line (``as written`` when a scenario is flown unchanged)."""
    if not settings:
        return "as written"
    return ", ".join(
        f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in settings.items()
    )


def _group_gap(
    members: Sequence[RmseRow], medians: Mapping[str, float], paper: Mapping[str, float]
) -> dict[str, object]:
    flown = {r.method for r in members}  # a method not planned here is not judged
    ordered = [m for m in paper if paper[m] > 0 and m in flown]
    methods = [m for m in ordered if medians.get(m) is not None and medians[m] > 0]
    ratios = {m: medians[m] / paper[m] for m in methods}
    logs = [math.log(r) for r in ratios.values()]
    pairs: list[tuple[str, str]] = []
    ties: list[list[str]] = []
    for i, a in enumerate(ordered):
        for b in ordered[i + 1 :]:
            if paper[a] < paper[b]:
                pairs.append((a, b))
            elif paper[b] < paper[a]:
                pairs.append((b, a))
            else:
                ties.append([a, b])
    diffs = pairwise_differences(members, pairs)
    rows = []
    for a, b in pairs:
        d = diffs.get((a, b))
        verdict = (
            "no run"  # a method every run of which diverged
            if d is None
            else {"<": "agrees", ">": "contradicts"}.get(d["sign"] or "", "undetermined")
        )
        rows.append(
            {
                "paper": f"{a} < {b}",
                "paper_gap_percent": 100.0 * (paper[a] - paper[b]) / paper[b],
                "sim_gap_percent": None if d is None else d["gap_percent"],
                "ci95_percent": None if d is None else d["ci95_percent"],
                "verdict": verdict,
            }
        )
    count = {v: sum(r["verdict"] == v for r in rows) for v in ("agrees", "contradicts", "no run")}
    return {
        "methods": methods,
        "complete": len(methods) == len(ordered),
        "ratio": ratios,
        "scale": math.exp(sum(logs) / len(logs)) if logs else None,
        "factor": math.exp(sum(abs(x) for x in logs) / len(logs)) if logs else None,
        "mean_abs_log_ratio": sum(abs(x) for x in logs) / len(logs) if logs else None,
        "orderings": rows,
        "agreed": count["agrees"],
        "contradicted": count["contradicts"],
        "undetermined": len(rows) - count["agrees"] - count["contradicts"] - count["no run"],
        "no_run": count["no run"],
        "paper_ties": ties,
    }


def paper_gap(
    rows: Sequence[RmseRow],
    groups: Sequence[RmseGroup],
    info: Mapping[str, Mapping[str, Any]],
) -> dict[str, Any]:
    """The gap per group and per combination. ``rows``/``groups``: an RMSE table's per-log
    rows and groups (by scenario); ``info``: by scenario id, ``test`` (the paper's test it
    stands for), ``settings`` (the sweep's) and ``paper`` (Table II's RMSE by method)."""
    per: list[dict[str, Any]] = []
    for g in groups:
        sid = g.group
        inf = info.get(sid)
        if inf is None or not inf.get("paper"):
            continue
        members = [r for r in rows if r.scenario == sid]
        gap = _group_gap(members, g.median_rmse_m, inf["paper"])
        per.append(
            {
                "scenario": sid,
                "test": inf["test"],
                "settings": dict(inf["settings"]),
                "label": settings_label(inf["settings"]),
                "median_rmse_m": {m: g.median_rmse_m.get(m) for m in inf["paper"]},
                "paper_rmse_m": dict(inf["paper"]),
                "diverged": {m: n for m, n in g.diverged.items() if n},
                **gap,
            }
        )
    combos: dict[str, dict[str, Any]] = {}
    for p in per:
        key = json.dumps(p["settings"], sort_keys=True)
        c = combos.setdefault(
            key,
            {
                "settings": p["settings"],
                "label": p["label"],
                "tests": [],
                "incomplete": [],
                "agreed": 0,
                "contradicted": 0,
                "undetermined": 0,
                "no_run": 0,
                "_logs": [],
            },
        )
        c["tests"].append(p["test"])
        if not p["complete"]:
            c["incomplete"].append(p["test"])
        for k in ("agreed", "contradicted", "undetermined", "no_run"):
            c[k] += p[k]
        c["_logs"] += [math.log(r) for r in p["ratio"].values()]
    table = []
    for c in combos.values():
        logs = c.pop("_logs")
        c["tests"] = sorted(c["tests"])
        c["scale"] = math.exp(sum(logs) / len(logs)) if logs else None
        c["factor"] = math.exp(sum(abs(x) for x in logs) / len(logs)) if logs else None
        table.append(c)
    table.sort(key=lambda c: (c["tests"], c["factor"] if c["factor"] is not None else math.inf))
    closest: list[GapClosest] = []
    for tests in sorted({tuple(c["tests"]) for c in table}):
        # only combinations that flew every method of every test compete: a test whose runs
        # diverged would otherwise be scored on the methods that happened to survive
        cand = [
            c
            for c in table
            if tuple(c["tests"]) == tests and c["factor"] is not None and not c["incomplete"]
        ]
        if not cand:
            continue
        by_mag = min(cand, key=lambda c: c["factor"])
        by_ord = min(cand, key=lambda c: (-(c["agreed"] - c["contradicted"]), c["factor"]))
        closest.append(
            {
                "tests": list(tests),
                "by_magnitude": by_mag["label"],
                "by_magnitude_factor": by_mag["factor"],
                "by_ordering": by_ord["label"],
                "by_ordering_agreed": by_ord["agreed"],
                "by_ordering_contradicted": by_ord["contradicted"],
                "orderings_total": by_ord["agreed"]
                + by_ord["contradicted"]
                + by_ord["undetermined"],
                "left_out": sorted(
                    c["label"]
                    for c in table
                    if tuple(c["tests"]) == tests and (c["incomplete"] or c["factor"] is None)
                ),
            }
        )
    return {
        "groups": per,
        "combinations": table,
        "closest": closest,
        "method": "magnitude: geometric mean of median RMSE / Table II (scale) and "
        "exp(mean |log ratio|) (factor); orderings: the paired bootstrap's 95 % interval of "
        "each gap the paper orders (agrees: below 0, contradicts: above 0, else undetermined; "
        "below 6 seeds the paired t-interval must exclude 0 too)",
    }


def gap_section(gap: Mapping[str, Any]) -> Section:
    """A report section (see :mod:`quadlog.report.sections`) of :func:`paper_gap`'s result:
    one row per combination, the closest ones in the notes, and for each closest combination
    its orderings with their intervals."""
    rows = []
    for c in gap["combinations"]:
        total = c["agreed"] + c["contradicted"] + c["undetermined"] + c["no_run"]
        rows.append(
            [
                ", ".join(c["tests"]),
                c["label"],
                "-" if c["scale"] is None else f"{c['scale']:.2f}",
                "-" if c["factor"] is None else f"{c['factor']:.2f}",
                f"{c['agreed']} / {c['contradicted']} / {c['undetermined']} of {total}"
                + (f" ({c['no_run']} with a method that never flew)" if c["no_run"] else ""),
            ]
        )
    notes = []
    for cl in gap["closest"]:
        notes.append(
            f"{', '.join(cl['tests'])}: closest in magnitude: {cl['by_magnitude']} (factor "
            f"{cl['by_magnitude_factor']:.2f}); closest in ordering: {cl['by_ordering']} "
            f"({cl['by_ordering_agreed']} of {cl['orderings_total']} agreed, "
            f"{cl['by_ordering_contradicted']} contradicted)"
            + (
                f"; left out, some method diverged on every run: {'; '.join(cl['left_out'])}"
                if cl["left_out"]
                else ""
            )
        )
        best = {cl["by_magnitude"], cl["by_ordering"]}
        for g in gap["groups"]:
            if g["label"] in best and g["test"] in cl["tests"]:
                for o in g["orderings"]:
                    ci = o["ci95_percent"]
                    sim = o["sim_gap_percent"]
                    notes.append(
                        f"  {g['scenario']}: paper {o['paper']} ({o['paper_gap_percent']:+.0f} "
                        "%), simulated "
                        + ("-" if sim is None else f"{sim:+.0f} %")
                        + ("" if ci is None else f" [{ci[0]:+.0f}, {ci[1]:+.0f}]")
                        + f": {o['verdict']}"
                    )
    return {
        "heading": "The paper's gap: which assumptions come closest to Table II",
        "table": {
            "header": [
                "tests",
                "settings",
                "scale (sim / paper)",
                "factor off",
                "orderings agreed / contradicted / undetermined",
            ],
            "rows": rows,
        },
        "notes": notes,
        "caption": gap["method"],
    }
