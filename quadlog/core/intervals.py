"""Paired intervals over seeds: the rule ``quadlog rmse`` states its claims by
(:mod:`quadlog.report.rmse`, :mod:`quadlog.report.claims`), for numerics that may not import
the report (the closed-loop what-if's ranking).

Two methods flown on the same seeds (a seed flies the same noise and gusts for each) are
compared by the relative gap of their medians, ``100 (mu_a - mu_b) / mu_b``, with a 95 %
percentile-bootstrap interval that resamples the shared seeds with replacement
(``BOOTSTRAP_RESAMPLES`` times, RNG seed ``BOOTSTRAP_RNG_SEED``). The gap is
*distinguishable* only when that interval excludes zero and, below ``MIN_SEEDS_FOR_A_CLAIM``
seeds (where every resample agrees in sign with probability ``2 * 0.5**n`` even without a
difference), the paired Student-t interval of the per-seed relative differences excludes zero
too; unpaired runs that few are never called distinguishable. The constants are those of
``quadlog rmse``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

__all__ = [
    "BOOTSTRAP_RESAMPLES",
    "BOOTSTRAP_RNG_SEED",
    "MIN_SEEDS_FOR_A_CLAIM",
    "PairedGap",
    "paired_gap",
]

BOOTSTRAP_RESAMPLES = 4000
BOOTSTRAP_RNG_SEED = 28
MIN_SEEDS_FOR_A_CLAIM = 6
_T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571}  # Student t, 97.5 %, by dof


@dataclasses.dataclass(frozen=True)
class PairedGap:
    """``a`` against ``b``: the relative gap of the medians (%), its 95 % bootstrap interval
    (None: fewer than two runs each), the paired t-interval where it was needed, the seeds
    the two share and whether the gap is distinguishable."""

    gap_percent: float
    ci95_percent: list[float] | None
    paired_t_ci95_percent: list[float] | None
    seeds: int
    paired: bool
    distinguishable: bool


def _excludes_zero(ci: list[float] | None) -> bool:
    return ci is not None and bool(ci[0] > 0 or ci[1] < 0)


def paired_gap(
    a: Mapping[int, float],
    b: Mapping[int, float],
    resamples: int = BOOTSTRAP_RESAMPLES,
    rng_seed: int = BOOTSTRAP_RNG_SEED,
) -> PairedGap:
    """The gap of ``a``'s median over ``b``'s (runs by seed; both positive RMSEs), paired by
    the seeds they share where they share every one of their runs, else each resampled on its
    own (module docstring)."""
    va, vb = np.array(list(a.values()), float), np.array(list(b.values()), float)
    gap = 100.0 * (float(np.median(va)) - float(np.median(vb))) / float(np.median(vb))
    shared = sorted(set(a) & set(b))
    paired = len(shared) >= 2 and len(shared) == len(a) == len(b)
    rng = np.random.default_rng(rng_seed)
    ci = tci = None
    if paired:
        x = np.array([[a[s] for s in shared], [b[s] for s in shared]])
        idx = rng.integers(0, len(shared), size=(resamples, len(shared)))
        med = np.median(x[:, idx], axis=2)
        lo, hi = np.percentile(100.0 * (med[0] - med[1]) / med[1], [2.5, 97.5])
        ci = [float(lo), float(hi)]
        n = len(shared)
    elif va.size >= 2 and vb.size >= 2:
        ma = np.median(va[rng.integers(0, va.size, size=(resamples, va.size))], axis=1)
        mb = np.median(vb[rng.integers(0, vb.size, size=(resamples, vb.size))], axis=1)
        lo, hi = np.percentile(100.0 * (ma - mb) / mb, [2.5, 97.5])
        ci = [float(lo), float(hi)]
        n = min(va.size, vb.size)
    else:
        n = min(va.size, vb.size)
    sure = _excludes_zero(ci)
    if sure and n < MIN_SEEDS_FOR_A_CLAIM:
        if paired:
            d = 100.0 * (x[0] - x[1]) / x[1]
            half = _T975[d.size - 1] * float(np.std(d, ddof=1)) / np.sqrt(d.size)
            tci = [float(d.mean() - half), float(d.mean() + half)]
            sure = _excludes_zero(tci)
        else:
            sure = False
    return PairedGap(gap, ci, tci, len(shared), paired, sure)
