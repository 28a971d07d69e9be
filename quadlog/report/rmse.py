"""RMSE tables: the paper's eq. (28) per log, medians over repeats, and Fig. 7's improvement.

``mu = sqrt(mean ||p - p_d||^2)`` over the metric window (``quadlog.core.tracking``: ``start``
seconds from the log's first sample; the true position when a simulated log carries it, else
the logged one), per log; per group (scenario by default) and method the
median over repeats (as the paper keeps the median of three runs); and the improvement of the
proposed method over each compared one, ``(mu_proposed - mu_compared) / mu_compared * 100 %``
(negative = better).

Uncertainty: runs are paired by seed (a seed flies the same noise and gusts for every method).
Per group, a paired bootstrap resamples the seeds every method shares (with replacement,
``BOOTSTRAP_RESAMPLES`` times, RNG seed ``BOOTSTRAP_RNG_SEED``): each resample gives every
method's median and every improvement, and the 2.5 and 97.5 percentiles of these are the 95 %
intervals. Without shared seeds (recorded logs, uneven repeats) each method's runs are
resampled on their own (unpaired). One run: no interval. An improvement, or the gap between
the lowest median and another, is *distinguishable* only when its interval excludes zero.
Below ``MIN_SEEDS_FOR_A_CLAIM`` seeds the percentile bootstrap alone cannot carry that claim
(with ``n`` seeds every resample agrees in sign with probability ``2 * 0.5**n`` even when two
methods do not differ: 0.25 for the paper's three runs), so there the paired Student-t
interval of the per-seed relative differences must exclude zero too (exact for normal
differences at any ``n``; it weighs how consistent the seeds are, not only their signs);
unpaired runs that few are never called distinguishable.

A simulated run that diverged (its log's metadata says when and why) has no tracking RMSE: its
row keeps ``rmse_m`` null with the reason and the figure up to the divergence under
``raw_rmse_m``; the medians leave it out and each group counts such runs per method
(``diverged``). A method whose every run diverged has a null median.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal, TypedDict

import numpy as np
from numpy.typing import NDArray

from quadlog.core.tracking import metric_window, tracking_rmse
from quadlog.errors import InvalidValueError
from quadlog.model.flightlog import FlightLog

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "BOOTSTRAP_RNG_SEED",
    "MIN_SEEDS_FOR_A_CLAIM",
    "Bootstrap",
    "GroupIntervals",
    "Lowest",
    "RmseError",
    "RmseGroup",
    "RmseRow",
    "RmseTable",
    "bootstrap_group",
    "log_rmse",
    "log_row",
    "rmse_table",
    "table_from_rows",
]

_PROPOSED_ORDER = ("wso", "drag_utilization")
BOOTSTRAP_RESAMPLES = 4000
BOOTSTRAP_RNG_SEED = 28  # fixed: the same runs give the same intervals in any process
MIN_SEEDS_FOR_A_CLAIM = 6  # 2 * 0.5**6 = 0.031 < 0.05: the smallest n a sign can be trusted at
_T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571}  # Student t, 97.5 %, by dof


class RmseError(InvalidValueError):
    """Bad input to rmse: names the value or file and the reason."""


def log_rmse(log: FlightLog, start: float | None = None) -> tuple[float, str, float]:
    """``(rmse, position source, window start)`` for one log."""
    if not log.has("p_d"):
        raise RmseError(
            log.source or "log",
            "no setpoints (p_d_x, p_d_y, p_d_z): RMSE needs the desired trajectory",
        )
    s = start if start is not None else float(log.meta.extra.get("metric_start", 0.0) or 0.0)
    truth = "p_true_x" in log
    mu = tracking_rmse(log.t, log.vec("p_true") if truth else log.p, log.vec("p_d"), s)
    if mu is None:
        raise RmseError(
            log.source or "log", f"no samples at or after t = {s} s (it ends at {log.t[-1]:.2f} s)"
        )
    return mu, ("true" if truth else "logged"), s


GROUP_BY = ("scenario", "vehicle", "none")


@dataclasses.dataclass(frozen=True)
class RmseRow:
    """One log's eq. (28) RMSE (a per-run metric: computed where the log is).

    A run that diverged has ``rmse_m`` None, the reason in ``rmse_reason`` and the figure up
    to the divergence in ``raw_rmse_m``.
    """

    log: str | None
    scenario: str | None
    vehicle: str | None
    method: str
    seed: int | None
    rmse_m: float | None
    position: str
    window_start_s: float
    duration_s: float
    diverged: bool = False
    diverged_at_s: float | None = None
    divergence_cause: str | None = None
    rmse_reason: str | None = None
    raw_rmse_m: float | None = None

    def group_key(self, group_by: str) -> str:
        """The group this row falls in (``"all"`` when not grouped)."""
        if group_by == "none":
            return "all"
        return str((self.scenario if group_by == "scenario" else self.vehicle) or "unknown")

    def to_dict(self) -> dict[str, object]:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        if not self.diverged:  # the divergence's fields only where there was one
            for k in ("diverged_at_s", "divergence_cause", "rmse_reason", "raw_rmse_m"):
                del d[k]
        return d


@dataclasses.dataclass(frozen=True)
class Lowest:
    """The lowest median of a group and the methods it cannot be told apart from."""

    method: str
    gap_ci95_percent: dict[str, list[float] | None]
    not_distinguishable_from: list[str]


@dataclasses.dataclass(frozen=True)
class Bootstrap:
    """How a group's intervals were made."""

    level: float
    paired_by: str | None
    seeds: int | None
    resamples: int
    rng_seed: int
    min_seeds_for_a_claim: int
    too_few_seeds: bool
    method: str


@dataclasses.dataclass(frozen=True)
class GroupIntervals:
    """A group's 95 % intervals (:func:`bootstrap_group`)."""

    median_rmse_ci95: dict[str, list[float] | None]
    improvement_ci95: dict[str, list[float] | None] | None
    improvement_distinguishable: dict[str, bool | None] | None
    paired_t_ci95_percent: dict[str, dict[str, list[float]]] | None
    lowest: Lowest | None
    bootstrap: Bootstrap


@dataclasses.dataclass(frozen=True)
class RmseGroup:
    """One group of the table: per method the median over repeats, the runs and diverged runs
    counted, the improvement of the proposed method over each other one, and the intervals."""

    group: str
    median_rmse_m: dict[str, float]
    runs: dict[str, int]
    diverged: dict[str, int]
    proposed: str | None
    improvement_percent: dict[str, float] | None
    intervals: GroupIntervals

    def to_dict(self) -> dict[str, object]:
        """As rmse.json has it: the intervals' fields beside the group's own."""
        d = dataclasses.asdict(self)
        d.update(d.pop("intervals"))
        return d


@dataclasses.dataclass
class RmseTable:
    rows: list[RmseRow]  # one per log
    groups: list[RmseGroup]  # one per group: medians per method and improvements

    def to_dict(self) -> dict[str, Any]:
        return {
            "logs": [r.to_dict() for r in self.rows],
            "groups": [g.to_dict() for g in self.groups],
            "definition": "eq. (28): sqrt(mean ||p - p_d||^2) over the metric window; "
            "median over repeats; improvement (mu_pro - mu_com)/mu_com x 100; 95 % intervals: "
            "percentile bootstrap resampling the seeds (paired across methods); an "
            "improvement whose interval covers zero is not distinguishable",
        }

    def to_frame(self) -> pd.DataFrame:
        import pandas as pd

        return pd.DataFrame([r.to_dict() for r in self.rows])


def log_row(log: FlightLog, start: float | None = None) -> RmseRow:
    """The table's row for one log (a per-run metric: computed where the log is)."""
    ex = log.meta.extra
    m = log.meta
    if ex.get("diverged"):
        at = ex.get("diverged_at_s")
        when = f" at t = {float(at):.2f} s" if isinstance(at, int | float) else ""
        s = start if start is not None else float(ex.get("metric_start", 0.0) or 0.0)
        mu_raw: float | None = None
        src = "true" if "p_true_x" in log else "logged"
        if log.has("p_d") and bool(metric_window(log.t, s).any()):
            mu_raw = log_rmse(log, start)[0]  # up to the divergence: not a tracking figure
        cause = ex.get("divergence_cause")
        return RmseRow(
            log.source,
            m.scenario,
            m.vehicle,
            m.method or "logged",
            m.seed,
            None,
            src,
            s,
            log.duration,
            diverged=True,
            diverged_at_s=float(at) if isinstance(at, int | float) else None,
            divergence_cause=None if cause is None else str(cause),
            rmse_reason=f"the run diverged{when} ({cause})",
            raw_rmse_m=mu_raw,
        )
    mu, src, s = log_rmse(log, start)
    return RmseRow(
        log.source, m.scenario, m.vehicle, m.method or "logged", m.seed, mu, src, s, log.duration
    )


def rmse_table(
    logs: Sequence[FlightLog],
    group_by: str = "scenario",
    proposed: str | None = None,
    start: float | None = None,
) -> RmseTable:
    """RMSE of each log, and per group the median per method and the improvements."""
    _check_group_by(group_by)  # before any log is measured
    return table_from_rows([log_row(lg, start) for lg in logs], group_by, proposed)


def _check_group_by(group_by: str) -> None:
    if group_by not in GROUP_BY:
        raise RmseError("--group-by", f"must be scenario, vehicle or none, got {group_by!r}")


def table_from_rows(
    rows: Sequence[RmseRow], group_by: str = "scenario", proposed: str | None = None
) -> RmseTable:
    """The table from per-log rows (``log_row``), wherever they were computed."""
    _check_group_by(group_by)
    rows = list(rows)
    if proposed is not None:
        have = sorted({r.method for r in rows})
        if proposed not in have:
            raise RmseError(
                "--proposed",
                f"{proposed!r} is not a method of these logs (they have: {', '.join(have)})",
            )
    groups = []
    for key in sorted({r.group_key(group_by) for r in rows}):
        members = [r for r in rows if r.group_key(group_by) == key]
        by_method: dict[str, list[float]] = {}
        n_div: dict[str, int] = {}
        for r in members:
            runs = by_method.setdefault(r.method, [])
            n_div.setdefault(r.method, 0)
            if r.diverged or r.rmse_m is None:
                n_div[r.method] += 1
            else:
                runs.append(r.rmse_m)
        med = {m: float(np.median(v)) for m, v in by_method.items() if v}
        pro = proposed if proposed in med else next((m for m in _PROPOSED_ORDER if m in med), None)
        impr = None
        if pro is not None and len(med) > 1:
            impr = {m: 100.0 * (med[pro] - v) / v for m, v in med.items() if m != pro and v > 0}
        groups.append(
            RmseGroup(
                key,
                med,
                {m: len(v) for m, v in by_method.items()},
                n_div,
                pro,
                impr,
                bootstrap_group(members, pro if impr is not None else None),
            )
        )
    return RmseTable(rows, groups)


def _interval(x: NDArray[np.float64]) -> list[float]:
    lo, hi = np.percentile(x, [2.5, 97.5])
    return [float(lo), float(hi)]


def _excludes_zero(ci: list[float] | None) -> bool:
    return ci is not None and bool(ci[0] > 0 or ci[1] < 0)


def _paired_t(a: NDArray[np.float64], b: NDArray[np.float64]) -> list[float]:
    """95 % Student-t interval of the mean per-seed relative difference ``100 (a - b) / b``."""
    d = 100.0 * (a - b) / b
    half = _T975[d.size - 1] * float(np.std(d, ddof=1)) / np.sqrt(d.size)
    return [float(d.mean() - half), float(d.mean() + half)]


@dataclasses.dataclass(frozen=True)
class _Resampled:
    """One group's runs and the bootstrap draws of every method's median."""

    methods: list[str]
    runs: dict[str, list[float]]
    paired: bool
    vals: NDArray[np.float64]  # (methods, seeds) when paired
    draws: dict[str, NDArray[np.float64]]
    shared: set[Any]
    n_seeds: int


def _resample(members: Sequence[RmseRow], resamples: int, rng_seed: int) -> _Resampled:
    """The draws of :func:`bootstrap_group` (paired by seed where every method shares them)."""
    by_method: dict[str, dict[Any, float]] = {}
    runs: dict[str, list[float]] = {}
    for r in members:
        if r.rmse_m is None:  # a run that diverged has no tracking RMSE: not resampled
            continue
        by_method.setdefault(r.method, {})[r.seed] = float(r.rmse_m)
        runs.setdefault(r.method, []).append(float(r.rmse_m))
    methods = list(runs)
    shared = set.intersection(*(set(v) for v in by_method.values())) if by_method else set()
    paired = (
        None not in shared
        and len(shared) >= 2
        and all(len(runs[m]) == len(by_method[m]) == len(shared) for m in methods)
    )
    rng = np.random.default_rng(rng_seed)
    draws: dict[str, NDArray[np.float64]] = {}
    vals = np.zeros((len(methods), 0))
    if paired:
        seeds = sorted(shared)
        vals = np.array([[by_method[m][s] for s in seeds] for m in methods])
        idx = rng.integers(0, len(seeds), size=(resamples, len(seeds)))
        meds = np.median(vals[:, idx], axis=2)
        draws = {m: meds[i] for i, m in enumerate(methods)}
    else:
        for m in methods:  # unpaired: each method's runs on their own
            v = np.asarray(runs[m])
            if v.size >= 2:
                draws[m] = np.median(v[rng.integers(0, v.size, size=(resamples, v.size))], axis=1)
    n_seeds = len(shared) if paired else min((len(v) for v in runs.values()), default=0)
    return _Resampled(methods, runs, paired, vals, draws, shared, n_seeds)


class PairDifference(TypedDict):
    """One pair of :func:`pairwise_differences`: the relative gap of the medians (%), its
    bootstrap and paired-t 95 % intervals, and its sign where the data determine it."""

    gap_percent: float
    ci95_percent: list[float] | None
    paired_t_ci95_percent: list[float] | None
    sign: Literal["<", ">"] | None


def pairwise_differences(
    members: Sequence[RmseRow],
    pairs: Sequence[tuple[str, str]],
    resamples: int = BOOTSTRAP_RESAMPLES,
    rng_seed: int = BOOTSTRAP_RNG_SEED,
) -> dict[tuple[str, str], PairDifference]:
    """For each pair ``(a, b)``: the relative gap of the medians ``100 (mu_a - mu_b) / mu_b``
    with its 95 % interval from the same paired bootstrap as :func:`bootstrap_group`, and its
    sign where the data determine it (``"<"`` or ``">"``: the interval excludes zero, and below
    ``MIN_SEEDS_FOR_A_CLAIM`` seeds the paired t-interval too), else None. A pair with a method
    that has no run (every run diverged) is left out."""
    rs = _resample(members, resamples, rng_seed)
    med = {m: float(np.median(rs.runs[m])) for m in rs.methods}
    out: dict[tuple[str, str], PairDifference] = {}
    for a, b in pairs:
        if a not in med or b not in med or med[b] <= 0:
            continue
        gap = 100.0 * (med[a] - med[b]) / med[b]
        ci = None
        if a in rs.draws and b in rs.draws:
            ci = _interval(100.0 * (rs.draws[a] - rs.draws[b]) / rs.draws[b])
        sure = _excludes_zero(ci)
        tci = None
        if sure and rs.n_seeds < MIN_SEEDS_FOR_A_CLAIM:
            if rs.paired:
                tci = _paired_t(rs.vals[rs.methods.index(a)], rs.vals[rs.methods.index(b)])
                sure = _excludes_zero(tci)
            else:
                sure = False
        out[(a, b)] = {
            "gap_percent": gap,
            "ci95_percent": ci,
            "paired_t_ci95_percent": tci,
            "sign": ("<" if gap < 0 else ">") if sure else None,
        }
    return out


def bootstrap_group(
    members: Sequence[RmseRow],
    proposed: str | None,
    resamples: int = BOOTSTRAP_RESAMPLES,
    rng_seed: int = BOOTSTRAP_RNG_SEED,
) -> GroupIntervals:
    """95 % bootstrap intervals of one group's medians and improvements (see the module
    docstring): ``median_rmse_ci95``, ``improvement_ci95`` (with ``improvement_distinguishable``),
    ``lowest`` (the lowest median and the methods it is not distinguishable from),
    ``paired_t_ci95_percent`` (below ``MIN_SEEDS_FOR_A_CLAIM`` seeds: the t-check, by method
    and compared method) and ``bootstrap`` (how: paired by seed or not, resamples, RNG seed,
    seeds)."""
    rs = _resample(members, resamples, rng_seed)
    methods, runs, paired, vals, draws, shared = (
        rs.methods,
        rs.runs,
        rs.paired,
        rs.vals,
        rs.draws,
        rs.shared,
    )
    med = {m: float(np.median(runs[m])) for m in methods}
    n_seeds = rs.n_seeds
    med_ci = {m: (_interval(draws[m]) if m in draws else None) for m in methods}
    small: dict[str, dict[str, list[float]]] = {}  # the paired t-check below MIN seeds

    def rel(a: str, b: str) -> list[float] | None:
        if a not in draws or b not in draws or med[b] <= 0:
            return None
        return _interval(100.0 * (draws[a] - draws[b]) / draws[b])

    def distinguishable(a: str, b: str, ci: list[float] | None) -> bool | None:
        if ci is None:
            return None
        if n_seeds >= MIN_SEEDS_FOR_A_CLAIM:
            return _excludes_zero(ci)
        if not paired:
            return False
        tci = _paired_t(vals[methods.index(a)], vals[methods.index(b)])
        small.setdefault(a, {})[b] = tci
        return _excludes_zero(ci) and _excludes_zero(tci)

    imp_ci = None
    imp_dist = None
    if proposed is not None:
        imp_ci = {m: rel(proposed, m) for m in methods if m != proposed and med[m] > 0}
        imp_dist = {m: distinguishable(proposed, m, ci) for m, ci in imp_ci.items()}
    best = min(med, key=lambda m: med[m]) if med else None
    lowest = None
    if best is not None and len(med) > 1:
        gaps = {m: rel(best, m) for m in methods if m != best}
        lowest = Lowest(
            best,
            gaps,
            sorted(m for m, ci in gaps.items() if not distinguishable(best, m, ci)),
        )
    return GroupIntervals(
        med_ci,
        imp_ci,
        imp_dist,
        small or None,
        lowest,
        Bootstrap(
            level=0.95,
            paired_by="seed" if paired else None,
            seeds=len(shared) if paired else None,
            resamples=resamples,
            rng_seed=rng_seed,
            min_seeds_for_a_claim=MIN_SEEDS_FOR_A_CLAIM,
            too_few_seeds=n_seeds < MIN_SEEDS_FOR_A_CLAIM,
            method="percentile bootstrap of the median, resampling "
            + (
                "the seeds all methods share (paired)"
                if paired
                else "each method's runs (unpaired)"
            ),
        ),
    )
