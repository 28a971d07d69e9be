"""What the RMSE table lets one say, as text for tables, the summary and the console: an
improvement with its interval ("not distinguishable" where it covers zero), how the intervals
were made, and one group's claim (a winner named only where the intervals allow)."""

from __future__ import annotations

from collections.abc import Sequence

from quadlog.report.figures import method_label
from quadlog.report.rmse import Bootstrap, RmseGroup

__all__ = ["bootstrap_text", "improvement_text", "summary_line"]


def improvement_text(
    imp: float | None, ci: Sequence[float] | None, distinguishable: bool | None
) -> str:
    """``-3.9 % [-4.2, -3.4]``, followed by "not distinguishable" unless it is."""
    if imp is None:
        return ""
    if ci is None:
        return f"{imp:+.1f} % (one run: no interval)"
    txt = f"{imp:+.1f} % [{ci[0]:+.1f}, {ci[1]:+.1f}]"
    if distinguishable:
        return txt
    covers = ci[0] <= 0 <= ci[1]
    return txt + " not distinguishable" + ("" if covers else " (the seeds disagree)")


def bootstrap_text(b: Bootstrap | None) -> str:
    if b is None:
        return ""
    how = (
        f"paired by seed over {b.seeds} seeds"
        if b.paired_by
        else "unpaired (the methods share no common set of seeds)"
    )
    txt = (
        f"95 % intervals: percentile bootstrap of the median, {how}, {b.resamples} "
        f"resamples, RNG seed {b.rng_seed}."
    )
    if b.too_few_seeds:
        n = b.min_seeds_for_a_claim
        txt += (
            f" Fewer than {n} seeds: a difference is called distinguishable only where the "
            "paired t-interval of the per-seed differences excludes zero too (with n seeds "
            "all bootstrap resamples agree in sign with probability 2 x 0.5^n even without a "
            "difference)."
        )
    return txt


def summary_line(g: RmseGroup, group_by: str) -> str:
    """One group's claim, only as strong as its intervals allow."""
    n = sum(g.runs.values())
    head = f"{group_by} {g.group} ({n} runs)"
    if not g.median_rmse_m:  # every run diverged: nothing to compare
        return f"{head}: every run diverged; no median RMSE, no winner"
    best, val = min(g.median_rmse_m.items(), key=lambda kv: kv[1])
    label = method_label(best)
    low = g.intervals.lowest
    if low is None or len(g.median_rmse_m) < 2:
        return f"{head}: median RMSE {val:.4f} m with {label}"
    if any(ci is None for ci in low.gap_ci95_percent.values()):
        return (
            f"{head}: lowest median RMSE {val:.4f} m with {label}; one run per method: no "
            "interval, so no winner is named"
        )
    tied = [method_label(m) for m in low.not_distinguishable_from]
    few = g.intervals.bootstrap.too_few_seeds
    if not tied:
        return (
            f"{head}: {label} has the lowest median RMSE ({val:.4f} m), distinguishable from "
            "every other method (95 % bootstrap" + (" and paired t)" if few else ")")
        )
    return (
        f"{head}: no winner: the lowest median RMSE ({val:.4f} m, {label}) is not "
        f"distinguishable from {', '.join(tied)} ("
        + (
            "95 % bootstrap or paired-t intervals cover zero"
            if few
            else "95 % bootstrap intervals cover zero"
        )
        + ")"
    )
