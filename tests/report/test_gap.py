"""The paper-gap score: magnitudes are exact ratios, and every ordering's verdict follows its
paired interval (agrees below zero, contradicts above, undetermined across it)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from quadlog.report.gap import gap_section, paper_gap
from quadlog.report.rmse import RmseRow, table_from_rows

PAPER = {"baseline": 0.10, "compensation": 0.08, "drag_utilization": 0.05, "do": 0.10}


def _rows(scenario: str, per_method: dict[str, list[float]]) -> list[RmseRow]:
    return [
        RmseRow("", scenario, None, m, s, x, "true", 0.0, 10.0)
        for m, xs in per_method.items()
        for s, x in enumerate(xs)
    ]


def test_magnitudes_and_orderings_against_the_paper() -> None:
    seeds = 8  # enough for a claim from the bootstrap alone
    # "a": the paper's ordering, at half its level; "b": compensation and drag-utilization
    # swapped (clearly), baseline and compensation within noise of each other
    a = {
        "baseline": [0.05 + 0.001 * k for k in range(seeds)],
        "compensation": [0.04 + 0.001 * k for k in range(seeds)],
        "drag_utilization": [0.025 + 0.001 * k for k in range(seeds)],
        "do": [0.05 + 0.001 * k for k in range(seeds)],
    }
    noise = [0.002, -0.002, 0.001, -0.001, 0.0015, -0.0015, 0.0005, -0.0005]
    b = {
        "baseline": [0.05] * seeds,
        "compensation": [0.05 + n for n in noise],
        "drag_utilization": [0.06 + 0.001 * k for k in range(seeds)],
        "do": [0.05] * seeds,
    }
    rows = _rows("t-a", a) + _rows("t-b", b)
    table = table_from_rows(rows)
    info = {
        "t-a": {"test": "t", "settings": {"drag_scale": 1.0}, "paper": PAPER},
        "t-b": {"test": "t", "settings": {"drag_scale": 1.5}, "paper": PAPER},
    }
    gap = paper_gap(table.rows, table.groups, info)
    ga, gb = (next(g for g in gap["groups"] if g["scenario"] == s) for s in ("t-a", "t-b"))
    med = {m: sorted(v)[seeds // 2 - 1 : seeds // 2 + 1] for m, v in a.items()}
    ratios = {m: (sum(med[m]) / 2) / PAPER[m] for m in PAPER}
    assert ga["ratio"] == pytest.approx(ratios)
    assert ga["scale"] == pytest.approx(math.exp(sum(math.log(r) for r in ratios.values()) / 4))
    assert ga["factor"] == pytest.approx(1 / ga["scale"])  # every ratio below 1
    assert ga["paper_ties"] == [["baseline", "do"]]  # the paper orders these two not at all
    verdicts = {o["paper"]: o["verdict"] for o in ga["orderings"]}
    assert len(verdicts) == 5 and set(verdicts.values()) == {"agrees"}
    verdicts = {o["paper"]: o["verdict"] for o in gb["orderings"]}
    assert verdicts["drag_utilization < compensation"] == "contradicts"
    assert verdicts["drag_utilization < baseline"] == "contradicts"
    assert verdicts["compensation < baseline"] == "undetermined"
    for o in gb["orderings"]:
        lo, hi = o["ci95_percent"]
        assert (o["verdict"] == "agrees") == (hi < 0)
        assert (o["verdict"] == "contradicts") == (lo > 0)
    best = gap["closest"][0]
    assert best["tests"] == ["t"] and best["by_ordering"] == "drag_scale 1"
    assert best["by_ordering_agreed"] == 5 and best["orderings_total"] == 5
    sec = gap_section(gap)
    assert len(sec["table"]["rows"]) == 2
    assert any("closest in ordering: drag_scale 1 (5 of 5 agreed" in n for n in sec["notes"])


def test_below_six_seeds_the_t_check_must_agree_too() -> None:
    """Three seeds that all agree in sign but scatter widely: the bootstrap interval excludes
    zero, the paired t-interval does not, so the ordering is undetermined."""
    rows = _rows(
        "s",
        {
            "baseline": [0.10, 0.10, 0.10],
            "compensation": [0.099, 0.05, 0.0999],
            "drag_utilization": [0.02, 0.021, 0.022],
            "do": [0.10, 0.10, 0.10],
        },
    )
    table = table_from_rows(rows)
    gap = paper_gap(table.rows, table.groups, {"s": {"test": "s", "settings": {}, "paper": PAPER}})
    o = {x["paper"]: x for x in gap["groups"][0]["orderings"]}
    assert o["compensation < baseline"]["ci95_percent"][1] < 0
    assert o["compensation < baseline"]["verdict"] == "undetermined"
    assert o["drag_utilization < baseline"]["verdict"] == "agrees"
    assert gap["groups"][0]["label"] == "as written"


def test_a_method_that_never_flew_leaves_its_combination_out_of_the_race() -> None:
    """Under "t-b" every drag-utilization run diverged: its pairs are "no run", the group is
    incomplete, and the combination is listed but not named closest, however near the rest."""
    good = {m: [PAPER[m] * (1 + 0.01 * k) for k in range(3)] for m in PAPER}
    rows = _rows("t-a", {m: [0.5 * x for x in v] for m, v in good.items()}) + _rows("t-b", good)
    rows = [
        dataclasses.replace(r, rmse_m=None, diverged=True)
        if r.scenario == "t-b" and r.method == "drag_utilization"
        else r
        for r in rows
    ]
    table = table_from_rows(rows)
    info = {
        "t-a": {"test": "t", "settings": {"drag_scale": 1.0}, "paper": PAPER},
        "t-b": {"test": "t", "settings": {"drag_scale": 1.5}, "paper": PAPER},
    }
    gap = paper_gap(table.rows, table.groups, info)
    gb = next(g for g in gap["groups"] if g["scenario"] == "t-b")
    assert gb["complete"] is False and gb["no_run"] == 3  # du below baseline, comp and do
    assert gb["factor"] == pytest.approx(1.01, rel=1e-9)  # the survivors match the paper
    (closest,) = gap["closest"]
    assert closest["by_magnitude"] == "drag_scale 1" and closest["left_out"] == ["drag_scale 1.5"]
